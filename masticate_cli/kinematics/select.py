"""numba intrinsics, each one LLVM instruction: ``select``, and ``fma``, ``fms``, ``fnma``.

``select(c, a, b)`` is ``a if c else b``. The generated kernels (``lanes_lu.py``,
``lean.py``) make hundreds of per-lane or per-frame choices: the pivot search and row
swaps of the written-out LU. Written as ``a if c else b``, each is a branch with a
merged variable in numba's own IR, and numba's SSA and type passes pay for every one
on a first run (the lane LU's 210 of them cost 5-6 s of compile; measured in
docs/performance.md). The intrinsic hands LLVM the select itself: one call for numba
to type, no branch, the same machine code.

``fma(a, b, c)`` is a * b + c rounded once (LLVM's ``llvm.fma.f64``: one vfmadd on
this machine's AVX2); ``fms(a, b, c)`` is a * b - c and ``fnma(a, b, c)`` is c - a * b,
the same instruction with a negated operand, which LLVM folds into it (vfmsub,
vfnmadd). The kinematics, the LU, its solves and the condition number of all three FK
kernels (the scalar kernel, the lanes, the lean solve) write their multiply-adds with
them, in the same places, and the lanes and the lean solve are compiled without
contraction, so that LLVM fuses nothing on its own there. Where it may fuse
(``fastmath={"contract"}``), which product of ``a * b + c * d`` it fuses depends on the
code around it: it chose differently in the lanes' vector loops, the lean solve's
straight-line code and the scalar kernel's loops over arrays, and the same frame from
the same start ended an ulp or a few apart (within 1e-14 to 2e-14, and at a tolerance's
edge one iteration apart). Written out, the three compute the same numbers, bit for
bit (tests/core/test_lanes.py, test_lean.py).

Which operand is negated matters to the speed, not to the numbers (a product is exact
before its one rounding either way): a negation LLVM cannot fold stays an instruction,
and one of a value computed before a loop and used in it was kept in a register
across the loop. So the solves negate their right-hand side (computed there), not the
LU factors (computed before): negating the factors left 30 negations and about 180
register moves more in the lean solve's machine code (counted).
"""

from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic


@intrinsic
def select(typingctx, cond, a, b):
    """Return ``a`` where ``cond`` (a bool) holds, else ``b``; a and b of one type."""
    if not isinstance(cond, types.Boolean) or a != b:
        return None

    def codegen(context, builder, signature, args):
        return builder.select(args[0], args[1], args[2])

    return a(cond, a, b), codegen


def _fused(negate_product: bool, negate_addend: bool):
    # The codegen of +-(a * b) +- c with one rounding: llvm.fma with the negations on
    # its operands, where LLVM folds them into the instruction (vfnmadd, vfmsub).
    def codegen(context, builder, signature, args):
        f64 = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [f64], ir.FunctionType(f64, [f64] * 3))
        x, y, z = (
            context.cast(builder, v, t, types.float64)
            for v, t in zip(args, signature.args, strict=True)
        )
        x = builder.fneg(x) if negate_product else x
        z = builder.fneg(z) if negate_addend else z
        return builder.call(fn, [x, y, z])

    return codegen


def _numbers(*args) -> bool:
    return all(isinstance(x, types.Float | types.Integer) for x in args)


@intrinsic
def fma(typingctx, a, b, c):
    """Return a * b + c (float64) with one rounding."""
    return (types.float64(a, b, c), _fused(False, False)) if _numbers(a, b, c) else None


@intrinsic
def fms(typingctx, a, b, c):
    """Return a * b - c (float64) with one rounding."""
    return (types.float64(a, b, c), _fused(False, True)) if _numbers(a, b, c) else None


@intrinsic
def fnma(typingctx, a, b, c):
    """Return c - a * b (float64) with one rounding."""
    return (types.float64(a, b, c), _fused(True, False)) if _numbers(a, b, c) else None
