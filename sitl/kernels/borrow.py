"""Borrowed arrays: a compiled kernel's view of an array it does not own, with no reference
count, so that passing it around costs no atomic operation.

numba counts references to every array (its meminfo) and increments and decrements that
count, with atomic instructions, each time an array is bound to a name in a function it
inlines or calls; numba's pruning removes the pairs within a basic block, not those across
a kernel's loops and branches. In the estimator blocks these were about 8 % of the time
(benchmarks/README.md). ``borrow(a)`` is ``a`` (the same buffer, shape and strides) without
its meminfo and parent: numba's increment and decrement of a null meminfo return at once.

Contract: a borrowed array is valid only while its owner (``a``, held by the caller) lives,
and is never returned to Python nor stored beyond that; the kernels borrow their arguments
and their own scratch arrays at entry and drop the borrowed names at exit.
"""

from __future__ import annotations

from numba.core import cgutils, types
from numba.extending import intrinsic
from numba.np.arrayobj import make_array


@intrinsic
def borrow(typingctx, a):  # pragma: no cover - compiled
    """The array a without its reference count (module docstring): same type, buffer,
    shape and strides."""
    if not isinstance(a, types.Array):
        return None

    def codegen(context, builder, signature, args):
        src = make_array(a)(context, builder, value=args[0])
        out = make_array(a)(context, builder)
        for name in ("nitems", "itemsize", "data", "shape", "strides"):
            setattr(out, name, getattr(src, name))
        out.meminfo = cgutils.get_null_value(out.meminfo.type)
        out.parent = cgutils.get_null_value(out.parent.type)
        return out._getvalue()

    return a(a), codegen


@intrinsic
def keep(typingctx, a):  # pragma: no cover - compiled
    """A use of the array a that emits no code: the owner of borrowed arrays passed here
    lives (numba frees an array after its last use) until this point."""
    def codegen(context, builder, signature, args):
        return context.get_dummy_value()

    return types.none(a), codegen
