"""Fixed-step co-simulation master: Gauss-Seidel (default) or Jacobi exchange.

Time is ``t0 + n*h`` from an integer step counter. Row ``n`` of the record buffer holds every
recorded output at ``t_n`` in the FMI sense: row 0 the values after initialization, row ``n+1``
what each component reports after its step from ``t_n`` to ``t_{n+1}``.

Exchange schemes, for components stepped in ``order`` (default: the order given; for the ROV
system ``controller, plant``):

* ``gauss-seidel``: components step one after the other; a component's inputs come from a source
  that already stepped in this macro step (row ``n+1``) or, if the source steps later, from row
  ``n``. With the controller first: controller gets ``z_p(t_n)``, computes the thrust it holds over
  ``[t_n, t_{n+1}]``, the plant integrates with that thrust: no delay.
* ``jacobi``: every input comes from row ``n``; all components step on values of ``t_n``: the
  plant uses the command computed from ``z_p(t_{n-1})``: one step of delay, as in libcosim, ecos and
  fmpy's ``simulate_ssp``.

Before the first step the initial outputs are propagated to the inputs (in initialization mode,
one pass per component, then again after ``fmi2ExitInitializationMode``).

Per-step work is a flat list of operations (write inputs from the buffer, step, read outputs into
the buffer) executed by a :class:`SteppingBackend`. :class:`PythonBackend` compiles the list into
one generated Python function calling the ctypes function pointers directly; a compiled backend
can take the same :class:`StepPlan` (its ops carry the raw function pointers, instance handles,
value-reference arrays and buffer offsets).
"""

from __future__ import annotations

import logging
import math
import time as _time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Callable, Literal, Sequence

import numpy as np

from .component import Component, Kind
from .errors import CosimError, FMUError, SystemDescriptionError
from .system import Connection
# the stepping interface and the backend registry live apart so that backends need not import the master
from .backends import BACKENDS, register_backend
from .stepping import Op, PythonBackend, StepOutcome, StepPlan, SteppingBackend

__all__ = ["Master", "RunResult", "StepPlan", "Op", "SteppingBackend", "PythonBackend", "Supervisor",
           "Exchange", "EXCHANGES", "register_backend", "BACKENDS"]

log = logging.getLogger(__name__)

Exchange = Literal["gauss-seidel", "jacobi"]
EXCHANGES: tuple[str, ...] = ("gauss-seidel", "jacobi")


class Supervisor(ABC):
    """Acts between macro steps on what the run recorded: set-point changes of a mission,
    a schedule of tunable parameters. The master splits the stepping at the steps it names, so
    both backends see the very same calls (its actions are plain fmi2Set* between two steps).
    """

    def needs(self) -> dict[str, list[str]]:
        """Variables per instance the supervisor reads (added to the record buffers)."""
        return {}

    @abstractmethod
    def bind(self, components: dict[str, Component], columns: dict[str, int], t0: float, h: float,
             n_steps: int) -> None:
        """Called once after initialization; ``columns`` maps ``"<instance>.<variable>"`` to its
        column of the Real buffer."""

    @abstractmethod
    def next_stop(self, n: int) -> int:
        """The latest step (> ``n``) the loop may reach before it must call :meth:`update`."""

    @abstractmethod
    def update(self, n0: int, rows: np.ndarray) -> None:
        """``rows[k]`` is the Real record of step ``n0 + k``; set what holds from the last one on.

        Called with ``n0 = 0`` and the initial row before the first step."""

    def report(self) -> dict[str, Any]:
        """What the supervisor did, for the run's summary (RunResult.supervision)."""
        return {}


@dataclass
class RunResult:
    """What a run produced, also when it stopped early."""

    time: np.ndarray                  # (steps_done+1,)
    columns: dict[str, np.ndarray]    # "<instance>.<variable>" -> values, same length as time
    steps_done: int
    steps_planned: int
    exchange: str
    order: list[str]
    step_size: float
    wall_time: float
    error: BaseException | None = None
    stopped_in: str | None = None     # instance that failed
    interrupted: bool = False
    record_every: int = 1             # rows are every k-th communication point (and the last one)
    supervision: dict[str, Any] = field(default_factory=dict)   # Supervisor.report()

    @property
    def completed(self) -> bool:
        return self.error is None and not self.interrupted and self.steps_done == self.steps_planned

    @property
    def stop_time(self) -> float:
        return float(self.time[-1]) if len(self.time) else float("nan")

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]

    def stop_message(self) -> str:
        if self.completed:
            return f"completed {self.steps_done} steps to t={self.stop_time:g} s"
        where = f" in {self.stopped_in}" if self.stopped_in else ""
        if self.interrupted:
            return f"interrupted{where} at t={self.stop_time:g} s after {self.steps_done} of {self.steps_planned} steps"
        return f"stopped{where} at t={self.stop_time:g} s after {self.steps_done} of {self.steps_planned} steps: {self.error}"


class _Stop(Exception):
    def __init__(self, n_done: int, error: BaseException | None, stopped_in: str | None,
                 interrupted: bool = False) -> None:
        super().__init__()
        self.n_done, self.error, self.stopped_in, self.interrupted = n_done, error, stopped_in, interrupted


@dataclass
class _Block:
    """Columns of one component in the record buffers."""
    reals: list[str] = field(default_factory=list)
    ints: list[str] = field(default_factory=list)   # Integer outputs
    bools: list[str] = field(default_factory=list)  # Boolean outputs
    r0: int = 0
    i0: int = 0

    def reads(self) -> list[tuple[list[str], Kind, Literal["R", "I"], int]]:
        """(names, kind, buffer, first column) of each fmi2Get* call that records this block."""
        out: list[tuple[list[str], Kind, Literal["R", "I"], int]] = []
        if self.reals:
            out.append((self.reals, "Real", "R", self.r0))
        if self.ints:
            out.append((self.ints, "Integer", "I", self.i0))
        if self.bools:
            out.append((self.bools, "Boolean", "I", self.i0 + len(self.ints)))
        return out


class _Keeper:
    """The kept rows of a run: steps 0, k, 2k, ... and the last step reached."""

    def __init__(self, R: np.ndarray, I: np.ndarray, every: int) -> None:
        self.R, self.I, self.every = R, I, every
        self.steps = np.zeros(R.shape[0], dtype=np.int64)
        self.count = 0
        self._last: tuple[int, np.ndarray, np.ndarray] | None = None

    def add(self, n: int, r: np.ndarray, i: np.ndarray) -> None:
        if self.count and self.steps[self.count - 1] == n:
            return
        self.R[self.count] = r
        self.I[self.count] = i
        self.steps[self.count] = n
        self.count += 1

    def take(self, n0: int, R: np.ndarray, I: np.ndarray) -> None:
        """Rows ``R[j]`` of steps ``n0 + j``, j >= 1: keep those on the grid not kept yet.

        Taking the same window again keeps nothing twice, so a take that a Ctrl-C cut short
        (before ``count`` moved on) is completed by taking the window again."""
        k = self.every
        after = max(n0, int(self.steps[self.count - 1])) if self.count else n0
        first = (after // k + 1) * k       # the first grid step after the last one kept
        last = n0 + len(R) - 1
        if first > last:
            return
        j = np.arange(first - n0, last - n0 + 1, k)
        c = self.count
        self.R[c:c + len(j)] = R[j]
        self.I[c:c + len(j)] = I[j]
        self.steps[c:c + len(j)] = n0 + j
        self.count += len(j)

    def last(self, n: int, r: np.ndarray, i: np.ndarray) -> None:
        self._last = (n, r.copy(), i.copy())

    @property
    def reached(self) -> int:
        """The last step whose row is kept or held for :meth:`finish` (-1: none)."""
        if self._last is not None:
            return self._last[0]
        return int(self.steps[self.count - 1]) if self.count else -1

    def finish(self) -> None:
        if self._last is not None:
            self.add(*self._last)


def _real_columns(blocks: dict[str, _Block]) -> dict[str, int]:
    """``"<instance>.<variable>"`` -> its column in the Real record buffer."""
    return {f"{n}.{v}": b.r0 + i for n, b in blocks.items() for i, v in enumerate(b.reals)}


class Master:
    """Fixed-step master over named components and connections.

    ``order`` is the Gauss-Seidel stepping order (default: the order of ``components``).
    """

    def __init__(self, components: Sequence[Component], connections: Sequence[Connection],
                 exchange: Exchange = "gauss-seidel", order: Sequence[str] | None = None,
                 record: dict[str, list[str]] | None = None, backend: str | SteppingBackend = "auto") -> None:
        if exchange not in EXCHANGES:
            raise CosimError(f"exchange must be one of {', '.join(EXCHANGES)}, not {exchange!r}")
        self.components = {c.name: c for c in components}
        if len(self.components) != len(components):
            raise SystemDescriptionError("component instance names must be unique")
        self.order = list(order) if order is not None else [c.name for c in components]
        if sorted(self.order) != sorted(self.components):
            raise SystemDescriptionError(f"order {self.order} must name each component once: {list(self.components)}")
        self.connections = list(connections)
        self.exchange = exchange
        self._check_connections()
        self.record = self._default_record(record)
        if isinstance(backend, str) and backend not in BACKENDS:
            raise CosimError(f"no stepping backend {backend!r} (have {', '.join(sorted(BACKENDS))})")
        self.backend = BACKENDS[backend]() if isinstance(backend, str) else backend

    # ------------------------------------------------------------------ checks and layout
    def _check_connections(self) -> None:
        seen: dict[tuple[str, str], Connection] = {}
        for c in self.connections:
            for inst, var, role in ((c.src, c.src_var, "source"), (c.dst, c.dst_var, "destination")):
                if inst not in self.components:
                    raise SystemDescriptionError(f"connection {c}: no component {inst!r}")
                comp = self.components[inst]
                if not comp.has_variable(var):
                    raise SystemDescriptionError(f"connection {c}: {inst} has no variable {var!r}")
                if comp.kind(var) != "Real":
                    raise SystemDescriptionError(f"connection {c}: only Real connections are supported ({var} is {comp.kind(var)})")
            if self.components[c.src].causality(c.src_var) != "output":
                raise SystemDescriptionError(f"connection {c}: {c.src}.{c.src_var} is not an output")
            if self.components[c.dst].causality(c.dst_var) != "input":
                raise SystemDescriptionError(f"connection {c}: {c.dst}.{c.dst_var} is not an input")
            key = (c.dst, c.dst_var)
            if key in seen:
                raise SystemDescriptionError(f"{c.dst}.{c.dst_var} is driven twice: {seen[key]} and {c}")
            seen[key] = c

    def _default_record(self, record: dict[str, list[str]] | None) -> dict[str, list[str]]:
        out: dict[str, list[str]] = {}
        for name, comp in self.components.items():
            if record is not None and name in record:
                names = list(record[name])
                for n in names:
                    if not comp.has_variable(n):
                        raise SystemDescriptionError(f"cannot record {name}.{n}: no such variable")
            else:
                names = [n for n in comp.variable_names if comp.causality(n) == "output"]
            out[name] = names
        return out

    def _layout(self, extra: dict[str, list[str]] | None = None) -> tuple[dict[str, _Block], list[str], list[str]]:
        """Column plan: per source, connected outputs grouped by destination in the destination's
        order, so that each destination's inputs are one contiguous slice (one fmi2SetReal).
        ``extra`` names variables recorded in addition (a supervisor's needs)."""
        record = {n: list(v) for n, v in self.record.items()}
        for name, names in (extra or {}).items():
            if name not in self.components:
                raise SystemDescriptionError(f"supervisor reads unknown component {name!r}")
            for v in names:
                if not self.components[name].has_variable(v):
                    raise SystemDescriptionError(f"supervisor reads {name}.{v}: no such variable")
                if v not in record[name]:
                    record[name].append(v)
        blocks: dict[str, _Block] = {}
        rcols: list[str] = []
        icols: list[str] = []
        for name in self.order:
            comp = self.components[name]
            b = _Block(r0=len(rcols), i0=len(icols))
            for c in self.connections:
                if c.src == name and c.src_var not in b.reals:
                    b.reals.append(c.src_var)
            for v in record[name]:
                k = comp.kind(v)
                if k == "Real" and v not in b.reals:
                    b.reals.append(v)
                elif k == "Integer":
                    b.ints.append(v)
                elif k == "Boolean":
                    b.bools.append(v)
            rcols += [f"{name}.{v}" for v in b.reals]
            icols += [f"{name}.{v}" for v in b.ints + b.bools]
            blocks[name] = b
        return blocks, rcols, icols

    # ------------------------------------------------------------------ plan
    def _ops(self, blocks: dict[str, _Block], R: np.ndarray, source_row: Callable[[str, str], int]) -> list[Op]:
        ops: list[Op] = []
        col = _real_columns(blocks)
        for name in self.order:
            comp = self.components[name]
            ins = [c for c in self.connections if c.dst == name]
            by_src: dict[str, list[Connection]] = {}
            for c in ins:
                by_src.setdefault(c.src, []).append(c)
            for src, cs in by_src.items():
                cols = [col[f"{src}.{c.src_var}"] for c in cs]
                row = source_row(src, name)
                dst_vars = [c.dst_var for c in cs]
                if cols == list(range(cols[0], cols[0] + len(cols))):
                    ops.append(self._write_op(comp, dst_vars, row, cols[0]))
                else:
                    ops.append(self._gather_op(comp, dst_vars, row, cols, R))
            ops.append(self._step_op(comp))
            for names, kind, buf, offset in blocks[name].reads():
                ops.append(self._read_op(comp, names, kind, buf, offset))
        return ops

    def _write_op(self, comp: Component, names: list[str], row: int, offset: int) -> Op:
        fn = comp.writer(names)
        return Op(comp, "write", "fmi2SetReal", "R", row, offset, len(names), fn, getattr(fn, "vrs", None))

    def _gather_op(self, comp: Component, names: list[str], row: int, cols: list[int], R: np.ndarray) -> Op:
        staging = np.zeros(len(names))
        idx = np.asarray(cols)
        write = comp.writer(names)
        base, stride = R.ctypes.data, R.strides[0]
        sp = staging.ctypes.data

        def gather(address: int) -> None:
            staging[:] = R[(address - base) // stride, idx]  # address is that of the source row
            write(sp)
        # offset 0: gather() receives the row address and picks its columns itself
        return Op(comp, "write", "gather", "R", row, 0, len(names), gather)

    def _step_op(self, comp: Component) -> Op:
        return Op(comp, "step", "fmi2DoStep", fn=comp.stepper())

    def _read_op(self, comp: Component, names: list[str], kind: Kind, buf: Literal["R", "I"], offset: int) -> Op:
        fn = comp.reader(names, kind)
        return Op(comp, "read", f"fmi2Get{kind}", buf, 1, offset, len(names), fn, getattr(fn, "vrs", None))

    # ------------------------------------------------------------------ run
    def run(self, stop_time: float, step_size: float, start_time: float = 0.0,
            parameters: dict[str, dict[str, float | int | bool]] | None = None,
            progress: Callable[[int, int], None] | None = None, chunk: int = 2000,
            record_every: int = 1, supervisor: Supervisor | None = None) -> RunResult:
        """Initialize, step to ``stop_time`` and return what was recorded (also on failure).

        The result keeps every ``record_every``-th communication point and the last one; the
        stepping itself goes through a window of ``chunk + 1`` rows, so memory is bounded by the
        kept rows, not the steps. A ``supervisor`` acts between steps (missions, schedules).
        The components are not closed here: the caller owns them (use them as context managers).
        """
        if not step_size > 0:
            raise CosimError(f"step size must be > 0, not {step_size}")
        steps = (stop_time - start_time) / step_size
        if not math.isfinite(steps):
            raise CosimError(f"(stop - start) / step = ({stop_time:g} - {start_time:g}) / {step_size:g} is not finite")
        n_steps = int(round(steps))
        if n_steps < 1 or abs(steps - n_steps) > 1e-9 * max(1.0, steps):
            raise CosimError(f"(stop - start) = {stop_time - start_time:g} s is not a positive whole number "
                             f"of steps of {step_size:g} s")
        if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
            raise CosimError(f"record_every must be a whole number >= 1, not {record_every!r}")
        if chunk < 1:
            raise CosimError(f"chunk must be >= 1, not {chunk}")
        parameters = parameters or {}
        blocks, rcols, icols = self._layout(supervisor.needs() if supervisor is not None else None)
        window = min(chunk, n_steps) + 1
        W = np.full((window, max(len(rcols), 1)), np.nan)
        WI = np.zeros((window, max(len(icols), 1)), dtype=np.int32)
        n_keep = n_steps // record_every + 2  # every k-th row, and the last one
        K = np.full((n_keep, W.shape[1]), np.nan)
        KI = np.zeros((n_keep, WI.shape[1]), dtype=np.int32)
        keep = _Keeper(K, KI, record_every)
        rank = {n: k for k, n in enumerate(self.order)}
        if self.exchange == "jacobi":
            source_row = lambda src, dst: 0  # noqa: E731
        else:
            source_row = lambda src, dst: 1 if rank[src] < rank[dst] else 0  # noqa: E731
        wall0 = _time.perf_counter()
        error: BaseException | None = None
        stopped_in: str | None = None
        interrupted = False
        done = -1                         # steps 0..done are complete (0 once initialized)
        try:
            self._initialize(blocks, W, WI, start_time, stop_time, parameters)
            done = 0
            keep.add(0, W[0], WI[0])
            if supervisor is not None:
                supervisor.bind(self.components, _real_columns(blocks), start_time, step_size, n_steps)
                self._supervise(supervisor, 0, W[:1])
            ops = self._ops(blocks, W, source_row)
            self.backend.prepare(StepPlan(start_time, step_size, W, WI, ops))
            log.info("initialized; stepping %d steps of %g s (%s, order %s, %s backend)", n_steps, step_size,
                     self.exchange, ", ".join(self.order), self.backend.name)
            done = self._loop(n_steps, chunk, progress, ops, start_time, step_size, W, WI, keep, supervisor)
        except _Stop as stop:
            done, error, stopped_in, interrupted = stop.n_done, stop.error, stop.stopped_in, stop.interrupted
        except KeyboardInterrupt as exc:  # in initialization, before the first chunk or after the last
            error, interrupted = exc, True
            done = max(done, keep.reached)
        except FMUError as exc:           # in initialization
            error, stopped_in = exc, exc.instance

        def result(error: BaseException | None, interrupted: bool) -> RunResult:
            # made again if a Ctrl-C cuts it short: every step of it may be repeated
            wall = _time.perf_counter() - wall0
            if not keep.count:   # initialization failed or was interrupted: row 0 shows what it left
                keep.add(0, W[0], WI[0])
            keep.finish()
            rows = keep.count
            time = start_time + keep.steps[:rows].astype(np.float64) * step_size
            columns: dict[str, np.ndarray] = {c: K[:rows, k].copy() for k, c in enumerate(rcols)}
            for k, c in enumerate(icols):
                columns[c] = KI[:rows, k].copy()
            if error is not None and not interrupted:
                log.debug("run stopped: %s", error)
            report: dict[str, Any] = {}
            if supervisor is not None:
                try:
                    report = supervisor.report()
                except AttributeError:   # never bound: initialization failed
                    report = {}
            return RunResult(time, columns, max(done, 0), n_steps, self.exchange, list(self.order), step_size,
                             wall, error, stopped_in, interrupted, record_every, report)

        try:
            return result(error, interrupted)
        except KeyboardInterrupt as exc:   # in the last moment: what was recorded is still returned
            return result(error or exc, True)

    def _supervise(self, supervisor: Supervisor, n0: int, rows: np.ndarray) -> None:
        try:
            supervisor.update(n0, rows)
        except FMUError as exc:
            raise _Stop(n0 + len(rows) - 1, exc, exc.instance) from None

    def _loop(self, n_steps: int, chunk: int, progress: Callable[[int, int], None] | None,
              ops: list[Op], start_time: float, step_size: float, W: np.ndarray, WI: np.ndarray,
              keep: "_Keeper", supervisor: Supervisor | None) -> int:
        """Advance in segments of at most ``chunk`` steps, each ending where the supervisor must
        act; keep the rows to record; progress after each chunk's worth. Returns the steps done;
        raises _Stop with what happened."""
        n_done = 0
        reported = 0
        # What the window holds: rows 0..m are steps n0..n0+m. It changes by one assignment only,
        # once the rows are there, so a KeyboardInterrupt landing anywhere in this loop (a SIGINT
        # is raised at a function's start or once a call into C returns: in the keeper, numpy, a
        # callback) finds it true and keeps exactly those rows: none lost, none mislabelled.
        window = (0, 0)
        try:
            while n_done < n_steps:
                n1 = min(n_steps, n_done + chunk)
                if supervisor is not None:
                    n1 = min(n1, max(n_done + 1, supervisor.next_stop(n_done)))
                out = self.backend.advance(n_done, n1)
                window = (n_done, out.steps_done - n_done)
                n0, m = window
                n_done = n0 + m
                keep.take(n0, W[:m + 1], WI[:m + 1])
                if progress is not None and (n_done - reported >= chunk or n_done == n_steps or m < n1 - n0):
                    reported = n_done
                    progress(n_done, n_steps)
                t = start_time + n_done * step_size
                if out.interrupted:
                    keep.last(n_done, W[m], WI[m])
                    raise _Stop(n_done, out.error, None, interrupted=True)
                op = ops[out.failed_op] if out.failed_op is not None else None
                if out.error is not None:      # a Python-side op raised
                    keep.last(n_done, W[m], WI[m])
                    err = out.error
                    if isinstance(err, FMUError) and err.time is None:
                        err.time = t
                    where = getattr(err, "instance", None) or (op.component.name if op is not None else None)
                    raise _Stop(n_done, err, where)
                if op is not None:             # a raw fmi2 call returned a bad status
                    keep.last(n_done, W[m], WI[m])
                    fail = getattr(op.component, "fail", None)
                    error = (fail(op.function, out.status, t) if fail
                             else FMUError(op.component.name, op.function, out.status, t))
                    raise _Stop(n_done, error, op.component.name)
                if supervisor is not None:
                    try:
                        self._supervise(supervisor, n0, W[:m + 1])
                    except _Stop:
                        keep.last(n_done, W[m], WI[m])
                        raise
                if m:   # the window's last row is the next segment's row 0
                    W[0] = W[m]
                    WI[0] = WI[m]
                    window = (n_done, 0)
            keep.last(n_done, W[0], WI[0])
            return n_done
        except KeyboardInterrupt as exc:   # anywhere above: in the keeper, a progress callback, the supervisor
            n0, m = window
            keep.take(n0, W[:m + 1], WI[:m + 1])   # what an interrupted take had not kept yet
            keep.last(n0 + m, W[m], WI[m])
            raise _Stop(n0 + m, exc, None, interrupted=True) from None

    def _initialize(self, blocks: dict[str, _Block], R: np.ndarray, I: np.ndarray, start: float, stop: float,
                    parameters: dict[str, dict[str, float | int | bool]]) -> None:
        for name in parameters:
            if name not in self.components:
                raise SystemDescriptionError(f"parameters given for unknown component {name!r}")
        for name in self.order:
            self.components[name].setup(start, stop, parameters.get(name, {}))
        # row 0 of the record buffers: addresses of each read and of each connection's source value
        reads = [(self.components[name].reader(names, kind),
                  R.ctypes.data + offset * 8 if buf == "R" else I.ctypes.data + offset * 4)
                 for name in self.order for names, kind, buf, offset in blocks[name].reads()]
        col = _real_columns(blocks)
        writes = [(self.components[c.dst].writer([c.dst_var]), R.ctypes.data + col[f"{c.src}.{c.src_var}"] * 8)
                  for c in self.connections]

        def read_outputs() -> None:
            for read, address in reads:
                read(address)

        def propagate() -> None:
            read_outputs()
            for write, address in writes:
                write(address)

        # In initialization mode: one pass per component settles any chain of feedthrough.
        for _ in range(len(self.order)):
            propagate()
        for name in self.order:
            self.components[name].exit_initialization()
        propagate()
        read_outputs()  # after the last writes: row 0 shows the outputs the first step starts from
