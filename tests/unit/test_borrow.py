"""sitl.kernels.borrow: a borrowed array is the same memory as its owner (reads and writes
through either are seen by the other, same shape, strides and views), it carries no
reference count, and it refuses what is not an array."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from numba.core.errors import TypingError
from numba.extending import intrinsic

from sitl.kernels import compiled  # noqa: F401  (the kernels' numba set-up first)
from sitl.kernels.borrow import borrow, keep


@numba.njit
def _fill_borrowed(n):
    """An owner allocated here, filled through a borrowed view's row views; the owner's sum."""
    a0 = np.zeros((3, n))
    a = borrow(a0)
    r = a[1:]
    for j in range(n):
        r[0, j] = j
        r[1, j] = 2.0 * j
    s = a0.sum()
    keep(a0)
    return s


@numba.njit
def _write_through(a):
    b = borrow(a)
    b[0, 1] = 7.0
    return b.shape[0], b.shape[1], b.strides[0], b.strides[1], b[1, 0]


@numba.njit
def _meminfo_is_null(a):
    return _null(borrow(a)), _null(a)


@intrinsic
def _null(typingctx, a):
    """Whether the array a has no meminfo (no reference count)."""
    from numba.core import cgutils, types
    from numba.np.arrayobj import make_array

    def codegen(context, builder, signature, args):
        mi = make_array(a)(context, builder, value=args[0]).meminfo
        return builder.icmp_unsigned("==", mi, cgutils.get_null_value(mi.type))

    return types.boolean(a), codegen


def test_a_borrowed_array_is_its_owners_memory() -> None:
    a = np.arange(12.0).reshape(3, 4)
    assert _write_through(a) == (3, 4, 32, 8, 4.0)
    assert a[0, 1] == 7.0
    n = 50
    assert _fill_borrowed(n) == 3.0 * n * (n - 1) / 2.0


def test_a_borrowed_array_has_no_reference_count() -> None:
    assert _meminfo_is_null(np.zeros(4)) == (True, False)


def test_only_arrays_are_borrowed() -> None:
    @numba.njit
    def f(x):
        return borrow(x)

    with pytest.raises(TypingError):
        f(1.0)
