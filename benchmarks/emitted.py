"""What numba emits for the FK kernels: vector or scalar arithmetic, reference counts.

Not part of `make test`. Run: `python benchmarks/emitted.py` (compiles into an empty
numba cache of its own, since code loaded from the cache cannot be inspected). Prints,
per kernel, the instructions, the packed double arithmetic (`v...pd`: 4 doubles in a
ymm register with AVX2), the scalar double arithmetic (`v...sd`) and the call sites of
numba's reference counting (NRT_incref / NRT_decref); docs/performance.md quotes it.
"""

from __future__ import annotations

import os
import re
import sys
import tempfile


def counts(asm: str) -> dict:
    """Count instructions, packed and scalar double arithmetic and refcount calls."""
    ops = re.findall(r"^\s+(v\w+)\s", asm, re.M)
    moves = ("vmov", "vbroadcast", "vunpck", "vshuf", "vperm", "vinsert", "vextract", "vmask")
    arith = [o for o in ops if not o.startswith(moves)]
    return {
        "instructions": len(re.findall(r"^\s+[a-z]", asm, re.M)),
        "packed arithmetic": sum(o.endswith("pd") for o in arith),
        "scalar arithmetic": sum(o.endswith("sd") for o in arith),
        "ymm registers used": len(set(re.findall(r"%ymm\d+", asm))),
        "refcount call sites": len(re.findall(r"NRT_(?:incref|decref)", asm)),
    }


def main() -> int:
    """Compile the kernels afresh and print what they emit."""
    os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="mastic-emitted-")
    from masticate_cli.kinematics import kernels, lanes, lanes_lu, lean
    from masticate_cli.kinematics.fk import warm_up

    # Every kernel, into the empty cache: the lanes, the scalar kernel, the warm start's.
    warm_up(scalar=True, sequential=True, step=True)
    rows = {
        "lanes.iterate (one iteration, 16 frames)": lanes.iterate,
        "lanes_lu.factor (LU, 16 frames)": lanes_lu.factor,
        "lanes_lu.solve (16 frames)": lanes_lu.solve,
        "lanes_lu.condition (16 frames)": lanes_lu.condition,
        "kernels._solve_frame (the scalar iteration, one frame)": kernels._solve_frame,
        "kernels.net_chunk (the network, a chunk of frames)": kernels.net_chunk,
        "lean.lean_frame (the warm start's solve, one frame)": lean.lean_frame,
        "kernels.solve_sequential (the warm start's loop)": kernels.solve_sequential,
        "kernels.step_packed (FKSolver.step's kernel)": kernels.step_packed,
    }
    print(f"{'kernel':56} {'instr':>6} {'packed':>7} {'scalar':>7} {'ymm':>4} {'NRT':>4}")
    for name, kernel in rows.items():
        c = counts(kernel.inspect_asm(kernel.signatures[0]))
        print(
            f"{name:56} {c['instructions']:6d} {c['packed arithmetic']:7d} "
            f"{c['scalar arithmetic']:7d} {c['ymm registers used']:4d} "
            f"{c['refcount call sites']:4d}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
