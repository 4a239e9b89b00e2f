"""sin, cos and the rotation of Eq. 2 in compiled code (numba), shared by every FK kernel.

The scalar kernel (``kernels.py``), the warm start's lean solve (``lean.py``) and, in its
own vector form, the lane kernel (``lanes.py``) evaluate the rotation with these
polynomials, so the three compute the same numbers. A module of its own so that the
generated ``lean.py`` needs nothing from ``kernels.py`` (which calls it).
"""

# numba cache stamp (tools/cache_stamps.py): 6b9ed756b344436a

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit
from numba.core import types
from numba.extending import intrinsic

from .select import fma, fms, fnma

# sin and cos on |r| <= pi/4: Taylor to x^17 and x^18 (truncation below 1e-19).
_SIN_TAYLOR_D = tuple((-1) ** k / math.factorial(2 * k + 1) for k in range(9))
_COS_TAYLOR_D = tuple((-1) ** k / math.factorial(2 * k) for k in range(10))
_TWO_OVER_PI = 0.6366197723675814
# pi/2 in three parts (fdlibm's pio2_1, pio2_2, pio2_3): k * part is exact for the k here.
_PIO2_1 = 1.57079632673412561417
_PIO2_2 = 6.07710050650619224932e-11
_PIO2_3 = 2.02226624871116645580e-21
_REDUCE_MAX = 1e4  # beyond this (and for inf, NaN) the libm functions


# sin and cos (and the angle wrap) are plain compiled functions, not inline="always":
# numba's own inlining of their polynomials into every residual and Jacobian was most
# of the first run's compile time (profiled: copying and re-typing the IR at each call
# site), and they take and return numbers, so a call costs no reference counts. The
# rotation stays inlined (a few lines: three calls and the products), because LLVM
# did not inline it as a call (checked in the emitted code) and the call cost 5-10 %
# of a batch. Every multiply-add here and in the rotation is written out as fma
# (select.py), as in the lanes' copy of these lines (lanes._trig, lanes._residual),
# so none is left for LLVM to fuse: the functions here are compiled without
# contraction, and the rotation, inlined into the scalar kernel (which is compiled
# with it), has no product feeding a sum of its own. So all of them give the same
# numbers.
@njit(cache=True, error_model="numpy")
def _sincos_reduced(r):
    # cos r, sin r for |r| <= pi/4: the two polynomials in r^2, side by side (Horner).
    s1, s2, s3, s4, s5, s6, s7, s8 = _SIN_TAYLOR_D[1:]
    c1, c2, c3, c4, c5, c6, c7, c8, c9 = _COS_TAYLOR_D[1:]
    z = r * r
    s = fma(fma(fma(fma(fma(fma(fma(s8, z, s7), z, s6), z, s5), z, s4), z, s3), z, s2), z, s1)
    c = fma(fma(fma(fma(fma(fma(c9, z, c8), z, c7), z, c6), z, c5), z, c4), z, c3)
    return fma(fma(fma(c, z, c2), z, c1), z, 1.0), fma(s * z, r, r)


@njit(cache=True, error_model="numpy")
def _sincos(x):
    """Return (cos x, sin x), within 2 ulps of libm.

    Written out because the residual and the Jacobian spent most of their time in
    libm's sin and cos (three pairs per evaluation, 13-19 ns a pair; about 0.2 us
    of a batch frame, README Speed). Jaw angles are within pi/4 (k = 0); larger
    ones are reduced by multiples k of pi/2 (Cody-Waite).
    """
    # One return and no early exits: numba inlines this into the iteration, where
    # branches returning tuples cost more than the reduction they would skip.
    k = math.floor(fma(x, _TWO_OVER_PI, 0.5))
    c, s = _sincos_reduced(fnma(k, _PIO2_3, fnma(k, _PIO2_2, fnma(k, _PIO2_1, x))))
    if not abs(x) < _REDUCE_MAX:
        k = 0.0
        c, s = math.cos(x), math.sin(x)
    quadrant = np.int64(k) & 3
    if quadrant & 1:
        c, s = -s, c
    if quadrant & 2:
        c, s = -c, -s
    return c, s


@intrinsic
def _sincos_call(typingctx, x):
    # _sincos(x) as a call that LLVM does not inline (the call's noinline attribute).
    # Its multiply-adds written as fma made it cheap in LLVM's inlining cost, and LLVM
    # then inlined its nine calls into the lean solve: 0.928-0.930 us a warm-started
    # frame against 0.895-0.909 with the calls (measured alternately, three runs each).
    if not isinstance(x, types.Float):
        return None
    dispatcher = typingctx.resolve_value_type(_sincos)
    sig = dispatcher.get_call_type(typingctx, (types.float64,), {})  # compiles _sincos

    def codegen(context, builder, signature, args):
        block, n = builder.block, len(builder.block.instructions)
        result = context.get_function(dispatcher, signature)(builder, args)
        for instr in block.instructions[n:]:
            if isinstance(instr, ir.CallInstr):
                instr.attributes.add("noinline")
        return result

    return sig, codegen


@njit(cache=True, error_model="numpy", inline="always")
def _rotation(gamma, beta, alpha):
    # Eq. 2, the same expressions as rotation.euler_to_matrix.
    cg, sg = _sincos_call(gamma)
    cb, sb = _sincos_call(beta)
    ca, sa = _sincos_call(alpha)
    cgsb, sgsb = cg * sb, sg * sb
    return (
        cg * cb,
        fms(cgsb, sa, sg * ca),
        fma(cgsb, ca, sg * sa),
        sg * cb,
        fma(sgsb, sa, cg * ca),
        fms(sgsb, ca, cg * sa),
        -sb,
        cb * sa,
        cb * ca,
        cg,
        sg,
        cb,
        sb,
    )
