"""Compiled stepping loop: runs N co-simulation steps of fmpy-loaded FMUs in C.

The FMUs stay loaded and instantiated by fmpy (so loading, validation, logging and freeing are the
master's as always).  :class:`FastLoop` takes their fmi2 function pointers and ``fmi2Component``
handles and steps them from C, making the same fmi2 calls in the same order with the same values as
the Python loop, which is why the recorded trajectories are bit-identical (tests/test_fastloop*.py).

The C source ships next to this module and is compiled on first use (``cc``, or ``$CC``) into a
cache directory (``$ROV_COSIM_CACHE``, else ``$XDG_CACHE_HOME/rov-cosim``, else
``~/.cache/rov-cosim``), named after the hash of source, compiler and flags, so a changed source is
rebuilt and concurrent workers never see a half-written library.  :func:`available` says whether it
could be built; the master falls back to its Python loop when it cannot.
"""

from __future__ import annotations

from .loop import (
    FastLoop,
    FastLoopError,
    FastLoopUnavailable,
    Signal,
    available,
    library_path,
    load_library,
)

__all__ = ["FastLoop", "FastLoopError", "FastLoopUnavailable", "Signal", "available",
           "library_path", "load_library"]
