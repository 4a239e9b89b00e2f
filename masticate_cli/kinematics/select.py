"""``select(c, a, b)``: ``a if c else b`` as one LLVM select instruction (numba intrinsic).

The generated kernels (``lanes_lu.py``, ``lean.py``) make hundreds of per-lane or
per-frame choices: the pivot search and row swaps of the written-out LU. Written as
``a if c else b``, each is a branch with a merged variable in numba's own IR, and
numba's SSA and type passes pay for every one on a first run (the lane LU's 210 of
them cost 5-6 s of compile; measured in docs/performance.md). The intrinsic hands
LLVM the select itself: one call for numba to type, no branch, the same machine code.
"""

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
