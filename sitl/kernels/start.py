"""numba's one-time start in a process, made cheaper without changing what it compiles or runs.

Two costs of a warm ``sitl run`` (benchmarks/README.md, "Whole processes") come from numba's
start rather than from the kernels:

- The cyclic garbage collector. Importing numba (about 33,000 objects) and setting up its CPU
  target (the first call of any compiled function, about 50,000 more) allocate objects that
  live as long as the process; the collections they trigger on the way, full ones over the
  whole heap among them, cost 0.05-0.09 s, and each later collection of the older
  generations walks them again. ``collector_paused`` turns the collector off for such a
  block and, with ``freeze``, moves every object it tracks to its permanent generation on
  leaving (``gc.freeze``, what Python's documentation suggests for objects made at start-up):
  they are never examined again. Done once per process for each of the two (the numba
  import is cached; the target is set up once), so what stays frozen is bounded by what was
  alive at those two instants, garbage or not; reference counting frees as always, and
  cyclic garbage made after them is collected as before.
- scipy.linalg. numba's target set-up imports ``numba.np.arraymath``, whose module-level BLAS
  probe imports ``scipy.linalg.cython_blas``, hence all of scipy.linalg (with scipy 1.17 also
  numpy.f2py, through its array-API shim): 0.15-0.2 s, for a flag (``_HAVE_BLAS``) that only
  decides whether numba compiles ``np.correlate``/``np.convolve`` with a BLAS dot product.
  ``first_dispatch`` makes that probe fail at once (a ``None`` entry in ``sys.modules``: the
  import stops there, scipy.linalg is not loaded), then sets the flag to what the probe would
  have found (scipy's cython_blas extension is installed: found by the import system's path
  finder, nothing imported). Every BLAS or LAPACK use numba compiles still goes through
  ``numba.np.linalg.ensure_blas``/``ensure_lapack`` at typing time, which import scipy.linalg
  (and check its integer width) then; compiled code that calls BLAS resolves scipy's
  functions when it first runs, as before. So the same functions compile to the same code,
  and a process that never uses BLAS never imports scipy.linalg. (One difference: a scipy
  whose BLAS integer width does not match numba's build makes numba's import fail at once;
  here it fails at the first BLAS use instead.)

Used by sitl.campaign.batch.kernels (the import) and sitl.kernels.ticks.ready (the first
dispatch of a ``sitl run``); tests/unit/test_kernel_run.py checks that the set-up loads no
scipy.linalg and leaves numba's flag as numba sets it.
"""

from __future__ import annotations

import contextlib
import gc
import importlib.machinery
import os
import sys
from collections.abc import Iterator

#: The module numba's BLAS probe imports (numba.np.linalg.ensure_blas).
BLAS_MODULE = "scipy.linalg.cython_blas"
#: The numba module whose import runs the probe (into its ``_HAVE_BLAS``).
PROBE_MODULE = "numba.np.arraymath"


@contextlib.contextmanager
def collector_paused(freeze: bool = False) -> Iterator[None]:
    """The cyclic garbage collector off within the block, its former state after; with
    ``freeze``, every object it tracks then moved to its permanent generation (gc.freeze:
    never examined again) on leaving. Freeze once per process only (module docstring)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if freeze:
            gc.freeze()
        if was:
            gc.enable()


def blas_installed() -> bool:
    """Whether scipy's ``cython_blas`` extension is installed, found without importing
    scipy.linalg (scipy itself is imported: numba imports it anyway)."""
    try:
        import scipy
    except ImportError:
        return False
    dirs = [os.path.join(d, "linalg") for d in scipy.__path__]
    return importlib.machinery.PathFinder.find_spec(BLAS_MODULE, dirs) is not None


@contextlib.contextmanager
def first_dispatch() -> Iterator[None]:
    """Around the first call of a compiled function in the process (numba's target set-up):
    the collector paused, what the set-up made frozen, and numba's BLAS probe answered
    without importing scipy.linalg (module docstring). Only the collector paused, nothing
    frozen or probed, once numba's target is set up (its probe module imported)."""
    if PROBE_MODULE in sys.modules:
        with collector_paused():
            yield
        return
    deferred = BLAS_MODULE not in sys.modules  # else scipy's BLAS is imported: no cost
    if deferred:
        sys.modules[BLAS_MODULE] = None  # type: ignore[assignment]  # the import fails at once
    try:
        with collector_paused(freeze=True):
            yield
    finally:
        if deferred:
            if BLAS_MODULE in sys.modules and sys.modules[BLAS_MODULE] is None:
                del sys.modules[BLAS_MODULE]
            probe = sys.modules.get(PROBE_MODULE)
            if probe is not None and hasattr(probe, "_HAVE_BLAS"):
                probe._HAVE_BLAS = blas_installed()
