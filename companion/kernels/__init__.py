"""Per-scan kernels: the plain numpy code or the same arithmetic compiled with numba.

The work done for every sonar scan — the lattice points in view, the
simulated sonar's false contacts, the probability and status map updates over
the scan's footprint, the attribution of TARGET contacts to cells and the
suspect tracker's clustering — and at decisions (the revisit map's Eq. 21
steps, the tour's unseen points per segment) is many small numpy calls, so
its cost is interpreter and call overhead rather than arithmetic. Each of
those steps has a compiled twin in :mod:`companion.kernels.jit` that
does the same work in one call over the same arrays. The numpy code stays
where it always was (the geometry, the maps, the tracker, the sonar) and is
the reference: the compiled twins give the same discrete state (which points
are in view, which were seen, which cells are searched, cluster membership
and counts, the log-likelihoods ``L``, the sonar's contacts) exactly, and the
same floating-point values up to the last bits of ``exp``/``log`` (numpy's
vectorised versions and the C library's round a few values differently).

Which one runs is one process-wide choice, :func:`backend`:

* ``AUV_KERNELS=numpy`` or ``AUV_KERNELS=numba`` in the environment, read on
  first use;
* otherwise numba when it is installed (the optional ``fast`` extra), numpy
  when it is not;
* :func:`set_backend` changes it at run time (tests, benchmarks).

numba itself is imported only when the first compiled kernel is needed, so
importing the search core with the numpy backend never pays for it. The
kernels are compiled with ``cache=True``: the first process compiles them
once (a few seconds) and later processes load the machine code from numba's
cache (``NUMBA_CACHE_DIR`` when set and writable, else next to the source or
in the user's cache directory); when no cache location is writable they are
compiled in memory instead, with a warning, once per process.
"""

from __future__ import annotations

import importlib.util
import os
from types import ModuleType

__all__ = ["BACKENDS", "ENV", "backend", "compiled", "set_backend"]

#: The kernel implementations one can choose.
BACKENDS = ("numpy", "numba")
#: The environment variable that selects one.
ENV = "AUV_KERNELS"

_chosen: str | None = None


def _numba_installed() -> bool:
    try:
        return importlib.util.find_spec("numba") is not None
    except (ImportError, ValueError):  # an import hook refusing it, a broken install
        return False


def _check(name: str) -> str:
    if name not in BACKENDS:
        raise ValueError(f"kernel backend must be one of {', '.join(BACKENDS)} "
                         f"(environment variable {ENV}), got {name!r}")
    if name == "numba" and not _numba_installed():
        raise ValueError("the numba kernel backend needs numba: pip install "
                         f"'auv-perception-search[fast]', or set {ENV}=numpy")
    return name


def backend() -> str:
    """The kernel backend in use, ``"numpy"`` or ``"numba"`` (see the module docstring).

    Raises ValueError when ``AUV_KERNELS`` names no backend, or names numba and
    numba is not installed.
    """
    global _chosen
    if _chosen is None:
        env = os.environ.get(ENV, "").strip().lower()
        _chosen = _check(env) if env else ("numba" if _numba_installed() else "numpy")
    return _chosen


def set_backend(name: str) -> str:
    """Use backend ``name`` from now on in this process; returns the one used before.

    Raises ValueError, changing nothing, for an unknown name or numba when it
    is not installed.
    """
    global _chosen
    previous = backend()
    _chosen = _check(name)
    return previous


_jit: ModuleType | None = None


def compiled() -> ModuleType | None:
    """The compiled kernels (:mod:`companion.kernels.jit`), or None with the numpy backend.

    Called several times a step, so the module is looked up once.
    """
    global _jit
    if (_chosen or backend()) == "numpy":
        return None
    if _jit is None:
        from companion.kernels import jit

        _jit = jit
    return _jit
