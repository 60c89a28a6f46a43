"""The compiled stepping backend: executes the master's :class:`~cosim.master.StepPlan` in C."""

from __future__ import annotations

import ctypes
import logging
from functools import lru_cache
from pathlib import Path

from ..stepping import PythonBackend, StepOutcome, StepPlan, SteppingBackend
from . import build as _build

log = logging.getLogger(__name__)

_ACTIONS = {("write", "fmi2SetReal"): 0, ("read", "fmi2GetReal"): 1,
            ("read", "fmi2GetInteger"): 2, ("read", "fmi2GetBoolean"): 2, ("step", "fmi2DoStep"): 3}


class FastLoopUnavailable(RuntimeError):
    """The compiled loop cannot run here (no C compiler) or cannot run this plan."""


class _FlOp(ctypes.Structure):
    _fields_ = [("action", ctypes.c_int64), ("row", ctypes.c_int64), ("offset", ctypes.c_int64),
                ("count", ctypes.c_int64), ("fn", ctypes.c_void_p), ("component", ctypes.c_void_p),
                ("vrs", ctypes.c_void_p)]


@lru_cache(maxsize=1)
def load_library() -> ctypes.CDLL:
    """The compiled loop (compiled on first use); raises :class:`FastLoopUnavailable`."""
    try:
        path = _build.build()
    except (_build.BuildError, OSError) as exc:
        raise FastLoopUnavailable(str(exc)) from exc
    lib = ctypes.CDLL(str(path))
    i64, i64p = ctypes.c_int64, ctypes.POINTER(ctypes.c_int64)
    lib.fl_advance.argtypes = [ctypes.POINTER(_FlOp), i64, ctypes.c_double, ctypes.c_double,
                               ctypes.c_void_p, i64, ctypes.c_void_p, i64, i64, i64, i64p, i64p, i64p]
    lib.fl_advance.restype = i64
    return lib


def library_path() -> Path:
    """Path of the compiled library, compiling it if needed."""
    load_library()
    return _build.library_file()


def available() -> bool:
    """True if the compiled loop can be built and loaded here (logs why not, once)."""
    try:
        load_library()
    except FastLoopUnavailable as exc:
        log.warning("compiled stepping loop unavailable, the master uses its Python loop: %s", exc)
        return False
    return True


def compile_plan(plan: StepPlan) -> tuple[ctypes.Array, list[object]]:
    """The plan as a C array of operations, plus the objects that must stay alive with it.

    Raises :class:`FastLoopUnavailable` for an operation that is not a plain fmi2 call on an
    FMU (a Python component, a gathered write).
    """
    ops = (_FlOp * max(len(plan.ops), 1))()
    keep: list[object] = [plan.R, plan.I]
    for k, op in enumerate(plan.ops):
        action = _ACTIONS.get((op.action, op.function))
        native = op.native_function()
        if action is None or native is None:
            raise FastLoopUnavailable(
                f"operation {k} ({op.action} {op.function} on {op.component.name}) is not a "
                "direct fmi2 call")
        if action != 3 and (op.vrs is None or len(op.vrs) != op.count):
            raise FastLoopUnavailable(f"operation {k} ({op.function} on {op.component.name}) has "
                                      "no value-reference array of its count")
        if (action == 0 and op.buffer != "R") or (action == 1 and op.buffer != "R") \
                or (action == 2 and op.buffer != "I"):
            raise FastLoopUnavailable(f"operation {k}: {op.function} into buffer {op.buffer}")
        keep += [native, op.vrs]
        c = ops[k]
        c.action, c.row, c.offset, c.count = action, op.row, op.offset, op.count
        c.fn = ctypes.cast(native, ctypes.c_void_p).value
        c.component = op.component.handle  # type: ignore[attr-defined]
        c.vrs = ctypes.addressof(op.vrs) if op.vrs is not None else None
    return ops, keep


class CompiledBackend(SteppingBackend):
    """Runs the plan's operations in C; plans it cannot run go to :class:`PythonBackend`.

    Results are bit-identical to :class:`PythonBackend` (same calls, same values, same order;
    tests/test_fastloop.py).  fmpy's ``fmiCallLogger`` does not see the calls made from C; FMU log
    messages arrive through the FMU's logger callback as always.
    """

    name = "compiled"

    def __init__(self) -> None:
        self._fallback: PythonBackend | None = None

    @property
    def active(self) -> str:
        """Which loop runs the prepared plan: ``compiled`` or ``python``."""
        return "python" if self._fallback is not None else "compiled"

    def prepare(self, plan: StepPlan) -> None:
        self.plan = plan
        self._fallback = None
        try:
            self._lib = load_library()
            self._ops, self._keep = compile_plan(plan)
        except FastLoopUnavailable as exc:
            log.info("compiled stepping loop not used: %s", exc)
            self._fallback = PythonBackend()
            self._fallback.prepare(plan)
            return
        for buf in (plan.R, plan.I):
            if not buf.flags.c_contiguous:
                raise ValueError("record buffers must be C-contiguous")
        self._args = (self._ops, len(plan.ops), plan.t0, plan.h, plan.R.ctypes.data,
                      plan.R.strides[0], plan.I.ctypes.data, plan.I.strides[0])
        self._failed = ctypes.c_int64()
        self._status = ctypes.c_int64()
        self._next = ctypes.c_int64()

    def advance(self, n0: int, n1: int) -> StepOutcome:
        if self._fallback is not None:
            return self._fallback.advance(n0, n1)
        rows = self.plan.R.shape[0]
        if not (0 <= n0 <= n1 and n1 - n0 < rows):
            return StepOutcome(n0, error=ValueError(f"steps {n0}..{n1} do not fit the window of {rows} rows"))
        self._failed.value, self._status.value, self._next.value = -1, 0, n0
        interrupted: KeyboardInterrupt | None = None
        try:
            self._lib.fl_advance(*self._args, n0, n1, ctypes.byref(self._failed),
                                 ctypes.byref(self._status), ctypes.byref(self._next))
        except KeyboardInterrupt as exc:  # raised once the C call has returned: its results stand
            interrupted = exc
        try:
            return self._outcome(interrupted)
        except KeyboardInterrupt as exc:  # landed while the outcome was made: the C loop's results still stand
            return self._outcome(exc)

    def _outcome(self, interrupted: KeyboardInterrupt | None) -> StepOutcome:
        """What the last fl_advance call did, from what it stored (its return value may be lost)."""
        n = int(self._next.value)
        if self._failed.value >= 0:
            return StepOutcome(n, failed_op=int(self._failed.value), status=int(self._status.value))
        if self._status.value != 0:
            return StepOutcome(n, error=RuntimeError("fl_advance rejected its arguments"))
        if interrupted is not None:
            return StepOutcome(n, interrupted=True, error=interrupted)
        return StepOutcome(n)
