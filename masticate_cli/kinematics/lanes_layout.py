"""The lane kernel's scratch layout: rows of ``LANES`` numbers in one flat array.

Row r, lane t is ``S[r * LANES + t]``. Shared by lanes.py and the generated
lanes_lu.py; every offset is a module constant, which numba compiles in.
"""

# Lanes per batch group: 16 frames, four AVX2 vectors (two AVX-512 ones) per row.
LANES = 16

# Rows of S (each nl numbers). The iteration:
_X, _L, _F, _J, _LU, _PIV, _STEP, _Y, _FY = 0, 6, 12, 18, 54, 90, 96, 102, 108
_R, _ANG, _QV, _SV, _NRM, _B = 114, 123, 129, 147, 165, 171  # R 9, angles 6, q 18, s 18, |s| 6, b 6
_MX, _PV, _INV, _FAC = 177, 178, 179, 180  # the LU's pivot search and elimination
# Per lane: the residual, the last one, iterations, the condition placeholder (NaN before
# the first LU, -1 after: the exact number is taken at the end), the residual's round-off
# floor, the runaway bound, busy, the verdict, the frame, its starting guess (6).
_RES, _PREV, _ITER, _COND, _FLOOR, _RUNAWAY, _BUSY, _VERDICT, _FRAME, _X0 = range(181, 191)
# The finishing queue (slots): pose, lengths, J, LU, pivots, condition placeholder,
# frame, iterations, final F, and the scratch of the condition number.
_QX, _QL, _QJ, _QLU, _QPIV, _QCOND, _QFRAME, _QITER, _QF, _QCOL = (
    196,
    202,
    208,
    244,
    280,
    286,
    287,
    288,
    289,
    295,
)
_QFLAG = 301
# The geometry, the same in every lane: per leg a_i then b_i (6 rows).
_GEO = 302
ROWS = 338
