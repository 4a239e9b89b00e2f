"""Progress bars: drawn on a terminal only, never into pipes, logs or captured output."""

import io

from masticate_cli.progress import progress_bar


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_no_bar_is_drawn_when_the_stream_is_not_a_terminal():
    stream = io.StringIO()
    with progress_bar("mastic bench", 10, stream=stream) as update:
        for i in range(10):
            update(i + 1, note=f"run {i}")
    assert stream.getvalue() == ""


def test_a_bar_is_drawn_on_a_terminal_with_its_label_count_and_note():
    stream = Terminal()
    with progress_bar("mastic train", None, stream=stream) as update:
        update(3, total=8, note="train MSE 1.0e-05")
    out = stream.getvalue()
    assert "mastic train" in out and "3/8" in out and "train MSE 1.0e-05" in out


def test_commands_write_no_bar_into_captured_output(run, tmp_path):
    result = run("train", "-o", tmp_path / "m.npz", "--samples", "40", "--hidden", "3",
                 "--algorithm", "lm-normal", "--max-nfev", "5")  # fmt: skip
    assert result.exit_code == 0, result.stderr
    assert result.stderr == "" and "\x1b[" not in result.stdout
