"""Stamp each FK kernel module with a hash of the kernel files it calls into.

Run: python tools/cache_stamps.py after any edit of a kernel module or of a
generator (tests/core/test_lean.py checks every stamp is current). It stamps trig.py,
runs the two generators (tools/lanes_lu.py, tools/lean_frame.py: each writes its
module's stamp, which covers trig.py), then stamps kernels.py and lanes.py.

Why: numba's cache keys a compiled function by the content of its own file only
(numba 0.68: a hash of the file's bytes). A kernel in kernels.py that calls
lean.lean_frame keeps its cached machine code when only lean.py changes, and then
runs the old lean solve: after a developer's edit, and after an upgrade of mastic in
which kernels.py happens not to change. A line in each module holding a hash of the
files it calls into makes any change there a change of the module's own bytes, so
numba compiles it again.
"""

from __future__ import annotations

import hashlib
import importlib.util
import re
import sys
from pathlib import Path

KERNELS = Path(__file__).resolve().parents[1] / "masticate_cli" / "kinematics"
# Each kernel module, and the modules whose compiled functions it calls (in an order
# where a module comes after those it depends on: its stamp covers theirs).
DEPENDS = {
    "trig.py": ("select.py",),
    "lanes_lu.py": ("select.py",),
    "lean.py": ("select.py", "trig.py"),
    "kernels.py": ("lean.py", "select.py", "trig.py"),
    "lanes.py": ("kernels.py", "lanes_lu.py", "select.py", "trig.py"),
}
# (the hash of the files this module calls into)
LINE = "# numba cache stamp (tools/cache_stamps.py): {}"
_PATTERN = re.compile(r"^# numba cache stamp \(tools/cache_stamps.py\): [0-9a-f]{16}$", re.M)


def stamp(module: str) -> str:
    """Return the stamp line for ``module`` (a key of DEPENDS), from the files on disk."""
    digest = hashlib.sha256()
    for name in DEPENDS[module]:
        digest.update(name.encode() + b"\0" + (KERNELS / name).read_bytes())
    return LINE.format(digest.hexdigest()[:16])


def current(module: str) -> str | None:
    """Return the stamp line in ``module``'s text, or None."""
    found = _PATTERN.search((KERNELS / module).read_text(encoding="utf-8"))
    return found.group(0) if found else None


def _generate(name: str) -> None:
    # Run tools/<name>'s main(): it writes its module, with its own stamp line.
    spec = importlib.util.spec_from_file_location(name[:-3], Path(__file__).with_name(name))
    generator = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(generator)
    generator.main()


def _restamp(module: str) -> bool:
    path = KERNELS / module
    text = path.read_text(encoding="utf-8")
    line = stamp(module)
    text, n = _PATTERN.subn(line, text, count=1)
    if n != 1:
        print(f"no stamp line in {path}", file=sys.stderr)
        return False
    path.write_text(text, encoding="utf-8")
    print(f"{module}: {line[-16:]}", file=sys.stderr)
    return True


def main() -> int:
    """Stamp the hand-written modules and run the generators, dependencies first."""
    if not _restamp("trig.py"):
        return 1
    _generate("lanes_lu.py")
    _generate("lean_frame.py")
    return 0 if _restamp("kernels.py") and _restamp("lanes.py") else 1


if __name__ == "__main__":
    raise SystemExit(main())
