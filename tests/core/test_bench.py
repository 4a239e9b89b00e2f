"""mastic bench: every method at every level, and means that recompute from the frames."""

import numpy as np
import pandas as pd
import pytest

from masticate_cli.analysis.bench import (
    METHODS,
    PAPER_TABLE1,
    TOLERANCES,
    table1,
    table2,
    track_names,
)
from masticate_cli.formats.tables import read_metadata, read_pose_table
from masticate_cli.kinematics.fk import solve_fk
from masticate_cli.kinematics.legs import leg_lengths
from masticate_cli.kinematics.network import load_model
from masticate_cli.resources import data_path, default_model_path, paper_model_path

from .conftest import one_line_error


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    from typer.testing import CliRunner

    from masticate_cli.cli import app

    out = tmp_path_factory.mktemp("bench")
    result = CliRunner().invoke(app, ["bench", "--quick", "-o", str(out)])
    assert result.exit_code == 0, result.stderr
    return out, result


def test_quick_bench_has_every_method_at_every_level(quick):
    out, _ = quick
    df = pd.read_parquet(out / "bench.parquet")
    for track in ("chewing", "opening"):
        got = set(zip(df[df.track == track].method, df[df.track == track].tol, strict=True))
        assert got == {(m.name, tol) for m in METHODS for tol in TOLERANCES}
    for col in (
        "track",
        "method",
        "order",
        "guess",
        "tol",
        "frames",
        "iterations_mean",
        "iterations_max",
        "not_converged",
        "max_error_mm",
        "max_error_deg",
        "time_per_frame_us",
        "total_time_s",
    ):
        assert col in df.columns
    assert pd.read_csv(out / "bench.csv").shape == df.shape


def test_bench_csv_reads_plainly_with_its_csvw_sidecar(quick):
    # The bench's row of tests/cli/test_csv_outputs.py, on the bench run here anyway.
    from masticate_cli.formats.csvw import read_csv_provenance

    from ..helpers import check_plain_csv, check_sidecar

    out, _ = quick
    check_sidecar(out / "bench.csv", check_plain_csv(out / "bench.csv"))
    assert read_csv_provenance(out / "bench.csv")["command"] == "mastic bench"


def test_iteration_means_recompute_from_the_per_frame_results(quick):
    out, _ = quick
    summary = pd.read_parquet(out / "bench.parquet")
    frames = pd.read_parquet(out / "bench_frames.parquet")
    again = frames.groupby(["track", "method", "tol"]).agg(
        mean=("iterations", "mean"),
        max=("iterations", "max"),
        n=("iterations", "size"),
        bad=("converged", lambda c: int((~c).sum())),
        err=("error_mm", "max"),
    )
    s = summary.set_index(["track", "method", "tol"]).loc[again.index]
    np.testing.assert_allclose(s.iterations_mean, again["mean"], rtol=0, atol=1e-12)
    assert (s.iterations_max == again["max"]).all() and (s.frames == again["n"]).all()
    assert (s.not_converged == again["bad"]).all()
    np.testing.assert_allclose(s.max_error_mm, again["err"])


def test_hybrid_methods_recover_the_truth(quick):
    out, _ = quick
    df = pd.read_parquet(out / "bench.parquet")
    tight = df[(df.tol <= 1e-10) & df.method.isin(["NR", "SOH", "TOH", "O5"])]
    assert (tight.max_error_mm < 1e-6).all() and (tight.max_error_deg < 1e-6).all()


def test_tables_in_the_papers_layout_keep_the_papers_figures_apart(quick):
    out, result = quick
    summary = pd.read_parquet(out / "bench.parquet")
    t1 = table1(summary, "chewing")
    assert list(t1.stop) == list(TOLERANCES)
    np.testing.assert_allclose(t1["paper TOH N"], [PAPER_TABLE1[t]["TOH"][0] for t in TOLERANCES])
    s = summary[(summary.track == "chewing")].set_index(["tol", "method"])
    np.testing.assert_allclose(
        t1["TOH N"], [s.loc[(t, "TOH"), "iterations_mean"] for t in TOLERANCES]
    )
    t2 = table2(summary, "chewing")
    row = t2[(t2.method == "TOH") & (t2.stop == 1e-10)].iloc[0]
    n_nr, n = s.loc[(1e-10, "NR"), "iterations_mean"], s.loc[(1e-10, "TOH"), "iterations_mean"]
    assert row["N: N_NR/N-1 %"] == pytest.approx(100 * (n_nr / n - 1))
    assert row["N: 1-N/N_NR %"] == pytest.approx(100 * (1 - n / n_nr))
    assert "Table 1" in result.stdout and "paper TOH N" in result.stdout


def test_metadata_records_machine_and_settings(quick, jaw):
    out, _ = quick
    meta = read_metadata(out / "bench.parquet")
    assert meta["bench"]["quick"] is True and meta["machine"]["cpus"] >= 1
    assert "numpy" in meta["machine"]
    assert meta["model"]["hidden"] == list(load_model(default_model_path(), geometry=jaw).hidden)
    assert meta["bench"]["paper_network"]["hidden"] == [15, 20]
    assert (out / "bench.md").read_text().startswith("# mastic bench")


def test_speedup_over_scipy_is_the_ratio_of_per_frame_times(quick):
    out, result = quick
    df = pd.read_parquet(out / "bench.parquet")
    base = df[df.method == "scipy-root"].set_index(["track", "tol"]).time_per_frame_us
    expect = base.loc[list(zip(df.track, df.tol, strict=True))].to_numpy() / df.time_per_frame_us
    np.testing.assert_allclose(df.x_scipy, expect, rtol=1e-12)
    np.testing.assert_allclose(df[df.method == "scipy-root"].x_scipy, 1.0)
    # and the per-frame time is the total over the frames
    np.testing.assert_allclose(df.time_per_frame_us, df.total_time_s / df.frames * 1e6)
    assert "x_scipy" in result.stdout and "x_scipy" in pd.read_csv(out / "bench.csv").columns


def test_toh_paper_is_order_3_from_the_papers_network(quick, jaw):
    # Recomputed here: the paper network's guess, order 3, on every 10th frame (--quick).
    out, result = quick
    frames = pd.read_parquet(out / "bench_frames.parquet")
    X = read_pose_table(data_path("sample_tracks/chewing_truth.csv")).pose[::10]
    L = leg_lengths(X, jaw.skull, jaw.mandible)
    for method, path in (("TOH-paper", paper_model_path()), ("TOH", default_model_path())):
        guess = load_model(path, geometry=jaw).predict(L)
        for tol in (1e-3, 1e-10):
            r = solve_fk(L, jaw.skull, jaw.mandible, guess, order=3, tol=tol)
            got = frames[(frames.track == "chewing") & (frames.method == method)]
            got = got[got.tol == tol].iterations.to_numpy()
            np.testing.assert_array_equal(got, r.iterations)
    t1 = table1(pd.read_parquet(out / "bench.parquet"), "chewing")
    assert "TOH-paper N" in t1.columns and "TOH-paper" in result.stdout


def test_track_names_tell_apart_files_with_the_same_stem():
    assert track_names(["x/chewing_truth.csv", "y/opening.csv"]) == ["chewing", "opening"]
    assert track_names(["a/t.csv", "b/t.parquet", "c.csv"]) == ["a/t", "b/t", "c"]
    assert track_names(["a/t.csv", "a/t.csv"]) == ["a/t", "a/t-2"]


def test_bench_keeps_two_tracks_with_the_same_stem_apart(run, tmp_path):
    poses = pd.read_csv(data_path("sample_tracks/chewing_truth.csv")).iloc[:40]
    for folder, rows in (("a", slice(0, 20)), ("b", slice(20, 40))):
        (tmp_path / folder).mkdir()
        poses.iloc[rows].to_csv(tmp_path / folder / "t.csv", index=False)
    result = run(
        "bench", "--quick", "--track", tmp_path / "a" / "t.csv",
        "--track", tmp_path / "b" / "t.csv", "-o", tmp_path / "out",
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    got = pd.read_parquet(tmp_path / "out" / "bench.parquet")
    assert set(got.track) == {"a/t", "b/t"} and (got.frames == 2).all()
    assert "Track `a/t`" in result.stdout and "Track `b/t`" in result.stdout


def test_bench_on_an_all_invalid_track_is_one_line_exit_1(run, tmp_path):
    poses = pd.read_csv(data_path("sample_tracks/chewing_truth.csv")).iloc[:30]
    poses["valid"] = False
    poses.to_csv(tmp_path / "bad.csv", index=False)
    line = one_line_error(
        run("bench", "--quick", "--track", tmp_path / "bad.csv", "-o", tmp_path / "out"), 1
    )
    assert "no valid frame" in line and "bad.csv" in line
    assert not (tmp_path / "out").exists()


def test_bench_help_names_the_track_argument_and_says_what_no_output_means(run):
    result = run("bench", "--help")
    assert result.exit_code == 0
    text = " ".join(result.stdout.split())
    assert "list[Path]" not in text and "--track <path>" in text
    assert "Without -o nothing is written" in text


def test_bench_on_a_users_lengths_table(run, tmp_path, jaw):
    from masticate_cli.kinematics.legs import leg_lengths
    from masticate_cli.kinematics.workspace import sample_poses

    L = leg_lengths(sample_poses(jaw, 40, np.random.default_rng(0)), jaw.skull, jaw.mandible)
    df = pd.DataFrame(L * 1000, columns=[f"{m}_mm" for m in jaw.muscles])
    df.insert(0, "time_s", np.arange(40) / 250)
    df.to_parquet(tmp_path / "mine.parquet")
    result = run("bench", "--quick", "--track", tmp_path / "mine.parquet", "-o", tmp_path / "b")
    assert result.exit_code == 0, result.stderr
    got = pd.read_parquet(tmp_path / "b" / "bench.parquet")
    assert set(got.track) == {"mine"} and got.max_error_mm.isna().all()  # no truth given
