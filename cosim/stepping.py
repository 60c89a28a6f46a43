"""The per-step work of the master and the loops that run it.

The master turns a run into a :class:`StepPlan`: a flat list of :class:`Op` (write inputs from the
record buffer, step, read outputs into it) and the buffers.  A :class:`SteppingBackend` runs N
steps of a plan; :class:`PythonBackend` compiles the list into one generated Python function
calling the ctypes function pointers directly, and :mod:`cosim.fastloop` runs the same plan in C.
Backends are selected by name through :mod:`cosim.backends`.  This module imports nothing of the
master's, so a backend can be written against it without importing the master.
"""

from __future__ import annotations

import ctypes
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .component import Component

__all__ = ["Op", "StepPlan", "StepOutcome", "SteppingBackend", "PythonBackend"]


@dataclass
class Op:
    """One per-step operation.

    ``action``: ``write`` (set the component's inputs from ``count`` float64 at the buffer address),
    ``read`` (get ``count`` values into the buffer: float64 in ``R`` or int32 in ``I``), ``step``.
    ``row`` is 0 for row ``n`` and 1 for row ``n+1``; ``offset`` is the column of the first value.
    ``fn`` is always a Python callable doing it (``fn(address)`` or ``fn(t, h)``, raising on failure);
    for FMU components ``function`` is also the exported symbol, ``component.handle`` the
    fmi2Component and ``vrs`` the value references, so a backend may call the FMU directly.
    """

    component: Component
    action: Literal["write", "read", "step"]
    function: str                     # FMI function name, for messages
    buffer: Literal["R", "I"] = "R"
    row: int = 0
    offset: int = 0
    count: int = 0
    fn: Callable | None = None
    vrs: ctypes.Array | None = None

    def native_function(self) -> Callable | None:
        """A fresh ctypes function object (restype int, no argtypes) for ``self.function`` if the
        component is a loaded FMU, else None. ``ctypes.cast(f, c_void_p).value`` is its address."""
        if self.fn is None or getattr(self.component, "handle", None) is None or self.function == "gather":
            return None
        dll = getattr(self.component, "dll", None)
        if dll is None:
            return None
        f = dll[self.function]
        f.restype = ctypes.c_int
        return f


@dataclass
class StepPlan:
    t0: float
    h: float
    R: np.ndarray                     # (rows, nR) float64, C-contiguous
    I: np.ndarray                     # (rows, nI) int32, C-contiguous (at least 1 column)
    ops: list[Op]


@dataclass
class StepOutcome:
    steps_done: int                   # rows 0..steps_done are complete
    failed_op: int | None = None      # index into plan.ops: a raw call's bad status, or the op that raised
    status: int = 0                   # fmi2 status of the failed raw call (0 if the op raised)
    error: BaseException | None = None
    interrupted: bool = False


class SteppingBackend(ABC):
    """Advances a :class:`StepPlan` from step ``n0`` to ``n1`` and records into its buffers.

    The buffers are a window on the run: row 0 holds step ``n0`` (the master puts it there), step
    ``n`` writes row ``n - n0 + 1``; ``n1 - n0`` must be below the number of rows. Time is still
    ``t0 + n*h`` from the absolute step counter, so the window changes no value.
    """

    name = "abstract"

    @abstractmethod
    def prepare(self, plan: StepPlan) -> None: ...

    @abstractmethod
    def advance(self, n0: int, n1: int) -> StepOutcome:
        """Run steps ``n0 .. n1-1``. Must not raise for FMU errors or Ctrl-C: report them, with
        the steps done, also for a KeyboardInterrupt that lands after the last step (the master
        keeps no row of a call that raises)."""


class PythonBackend(SteppingBackend):
    """Generates one Python function with all operations unrolled.

    FMU operations call the shared library's symbols through ctypes function objects *without*
    ``argtypes`` (argument conversion costs about 0.4 us per call here) with preallocated argument
    objects: the instance handle as ``c_void_p``, counts as ``c_size_t``, one mutable ``c_void_p``
    re-aimed at the buffer row and one mutable ``c_double`` for the communication point.
    """

    name = "python"

    def prepare(self, plan: StepPlan) -> None:
        self.plan = plan
        P = ctypes.c_void_p(0)
        T = ctypes.c_double(0.0)
        H = ctypes.c_double(plan.h)
        env: dict[str, object] = {"P": P, "T": T, "H": H}
        lines = ["def _advance(n0, n1, t0, h, bR, sR, bI, sI):",
                 "    n = n0",
                 "    k = -1",
                 "    try:",
                 "        for n in range(n0, n1):",
                 "            t = t0 + n * h",
                 "            T.value = t",
                 "            r = bR + (n - n0) * sR",
                 "            i = bI + (n - n0) * sI"]
        for k, op in enumerate(plan.ops):
            esz = 8 if op.buffer == "R" else 4
            stride = plan.R.strides[0] if op.buffer == "R" else plan.I.strides[0]
            base = "r" if op.buffer == "R" else "i"
            addr = f"{base} + {op.row * stride + op.offset * esz}"
            native = op.native_function()
            if native is not None:
                env[f"h{k}"] = ctypes.c_void_p(op.component.handle)  # type: ignore[attr-defined]
                env[f"f{k}"] = native
                if op.action == "step":
                    lines.append(f"            s = f{k}(h{k}, T, H, 1)")
                else:
                    env[f"v{k}"] = op.vrs
                    env[f"c{k}"] = ctypes.c_size_t(op.count)
                    lines.append(f"            P.value = {addr}")
                    lines.append(f"            s = f{k}(h{k}, v{k}, c{k}, P)")
                lines.append(f"            if s > 1: return n, {k}, s, None")
            else:
                env[f"p{k}"] = op.fn
                lines.append(f"            k = {k}")  # which op raised, to name its component
                lines.append(f"            p{k}(t, h)" if op.action == "step" else f"            p{k}({addr})")
        lines += ["        return n1, -1, 0, None",
                  "    except KeyboardInterrupt as e:",
                  "        return n, -2, 0, e",
                  "    except Exception as e:",
                  "        return n, -3, k, e"]
        self.source = "\n".join(lines)
        self._env = env  # keeps the ctypes argument objects alive
        exec(compile(self.source, "<cosim step loop>", "exec"), env)
        self._fn = env["_advance"]
        R, I = plan.R, plan.I
        self._args = (plan.t0, plan.h, R.ctypes.data, R.strides[0], I.ctypes.data, I.strides[0])

    def advance(self, n0: int, n1: int) -> StepOutcome:
        n, k, status, exc = self._fn(n0, n1, *self._args)
        try:
            return self._outcome(n1, n, k, status, exc)
        except KeyboardInterrupt as e:  # landed while the outcome was made: the steps taken stand
            if k == -1:
                n, k, exc = n1, -2, e
            return self._outcome(n1, n, k, status, exc)

    @staticmethod
    def _outcome(n1: int, n: int, k: int, status: int, exc: BaseException | None) -> StepOutcome:
        if k == -1:
            return StepOutcome(n1)
        if k == -2:
            return StepOutcome(n, interrupted=True, error=exc)
        if k == -3:  # a Python-side op raised; ``status`` carries its index (-1: none yet)
            return StepOutcome(n, failed_op=status if status >= 0 else None, error=exc)
        return StepOutcome(n, failed_op=k, status=status)
