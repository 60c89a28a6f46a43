"""Compiled stepping loop for the co-simulation master.

The FMUs stay loaded and instantiated by fmpy (loading, validation, logging and freeing stay the
master's); :class:`CompiledBackend` takes their fmi2 function pointers and ``fmi2Component``
handles from the master's :class:`~cosim.stepping.StepPlan` and runs N Gauss-Seidel or Jacobi steps
in C, recording into the master's preallocated numpy buffers, with the same calls in the same order
as the Python loop: bit-identical trajectories (tests/test_fastloop.py).

The C source ships next to this module and is compiled on first use (``$CC``, else cc/gcc/clang)
into a cache directory (``$ROV_COSIM_CACHE``, else ``$XDG_CACHE_HOME/rov-cosim``, else
``~/.cache/rov-cosim``) under a name hashed from source, compiler and flags: a changed source is
rebuilt, and parallel workers never load a half-written library.  Without a compiler
:func:`available` is False and the master keeps its Python loop.  It is selectable by name
(``Master(..., backend="compiled")``) through :mod:`cosim.backends`, which imports it when used.
"""

from __future__ import annotations

from .backend import CompiledBackend, FastLoopUnavailable, available, library_path, load_library

__all__ = ["CompiledBackend", "FastLoopUnavailable", "available", "library_path", "load_library"]

