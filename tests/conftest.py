"""Shared set-up of the test suite.

Tests are grouped by layer: ``tests/unit`` (no sockets between processes), ``tests/integration``
(real fcu and plant processes over UDP/TCP on 127.0.0.1) and ``tests/hardening`` (faults,
fuzzing, signing, crash safety). Helpers for real processes live in ``tests/support.py``.

Every test run gets its own per-user state folder (``XDG_STATE_HOME``), set before any test
module is imported, so that an fcu started without ``--param-store`` (whose default store
lives there) never reads or writes the real user's state; and its own cache folder
(``XDG_CACHE_HOME``: the design cache of sitl.design_cache starts empty, then warms over the
run), except for numba's: ``NUMBA_CACHE_DIR`` is pinned to the user's compiled-kernel cache
(sitl.kernels.compiled's default) so that the kernels are not compiled again on every run.
"""

from __future__ import annotations

import os
import shutil
import tempfile

import pytest

_STATE: list[str] = []


def pytest_configure(config: pytest.Config) -> None:
    state = tempfile.mkdtemp(prefix="so3-tests-state-")
    _STATE.append(state)
    os.environ["XDG_STATE_HOME"] = state
    if not os.environ.get("NUMBA_CACHE_DIR"):  # before XDG_CACHE_HOME moves (compiled.py)
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"),
                                                                ".cache")
        os.environ["NUMBA_CACHE_DIR"] = os.path.join(base, "so3_attitude", "numba")
    cache = tempfile.mkdtemp(prefix="so3-tests-cache-")
    _STATE.append(cache)
    os.environ["XDG_CACHE_HOME"] = cache


def pytest_unconfigure(config: pytest.Config) -> None:
    for d in _STATE:
        shutil.rmtree(d, ignore_errors=True)


@pytest.fixture()
def cache_home() -> str:
    """The per-run user cache folder (``XDG_CACHE_HOME``) that the suite runs under."""
    return os.environ["XDG_CACHE_HOME"]


@pytest.fixture()
def state_home() -> str:
    """The per-run user state folder (``XDG_STATE_HOME``) that the suite runs under."""
    return os.environ["XDG_STATE_HOME"]
