"""The stepping backends the master can use, by name: the one place they are registered.

``python``: :class:`~cosim.stepping.PythonBackend`; ``compiled``/``auto``: the compiled C loop of
:mod:`cosim.fastloop` (which hands a plan it cannot run to a Python loop of its own).  The master
reads :data:`BACKENDS`; neither the master nor the backends import each other back.
"""

from __future__ import annotations

from typing import Callable

from .stepping import PythonBackend, SteppingBackend

__all__ = ["BACKENDS", "register_backend"]


def _compiled_backend() -> SteppingBackend:
    """The compiled C loop of cosim.fastloop (imported when first used: it builds a C library). It
    runs the same fmi2 calls in the same order as PythonBackend, bit-identically, and hands a plan
    it cannot run (a Python component, no C compiler) to a PythonBackend of its own."""
    from .fastloop import CompiledBackend
    return CompiledBackend()


# "auto" is the default: the compiled loop where it can run, else the Python loop (same results).
BACKENDS: dict[str, Callable[[], SteppingBackend]] = {
    "python": PythonBackend, "compiled": _compiled_backend, "auto": _compiled_backend}


def register_backend(name: str, factory: Callable[[], SteppingBackend]) -> None:
    """Make a stepping backend selectable by name in :class:`~cosim.master.Master`."""
    BACKENDS[name] = factory
