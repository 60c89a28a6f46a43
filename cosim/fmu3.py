"""One FMI 3.0 Co-Simulation FMU as a master component (``rov-cosim run --fmi 3``).

The FMI 3.0 counterpart of :class:`cosim.fmu.FMUComponent`, with the same contract: loading and
validation through fmpy, calls through ctypes function objects of the FMU's own library, every
status above fmi3Warning turned into an :class:`~cosim.errors.FMUError` in :meth:`fail`.
Differences the master does not see: ``fmi3EnterInitializationMode`` carries the experiment,
value arrays come with their length, Booleans are C ``bool`` (copied to the master's int32
buffer), Integer variables are Int32.  The instance has no ``handle``: the master steps it through
the Python callables (the compiled loop calls fmi2 functions only).
"""

from __future__ import annotations

import ctypes
import itertools
import logging
import shutil
from ctypes import byref, c_bool, c_double, c_int, c_int32, c_size_t, c_uint32, c_void_p
from pathlib import Path

import fmpy
import fmpy.fmi3 as fmi3
from fmpy.model_description import ModelDescription, read_model_description
from fmpy.validation import validate_fmu

from .component import Component, Kind, StepFn, TransferFn
from .errors import FMUError
from .fmu import FMU_LOG, VariableTable, _proto, _Var

__all__ = ["FMU3Component", "load_model_description3"]

_LEVELS = {0: logging.DEBUG, 1: logging.WARNING, 2: logging.WARNING, 3: logging.ERROR, 4: logging.CRITICAL}
_KIND: dict[str, Kind] = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean"}
_ENV_NAMES: dict[int, str] = {}
_ENV_IDS = itertools.count(1)


def _route_log(env: int | None, status: int, category: bytes | None, message: bytes | None) -> None:
    # FMI 3.0 messages are plain text (no format string, no '#' escapes)
    name = _ENV_NAMES.get(env or 0, "unknown")
    FMU_LOG.getChild(name).log(_LEVELS.get(status, logging.ERROR), "[%s] %s", (category or b"").decode(
        "utf-8", "replace"), (message or b"").decode("utf-8", "replace"))


# one process-wide callback, never freed: an instance's own would be called after its collection
_LOGGER = fmi3.fmi3LogMessageCallback(_route_log)


def load_model_description3(path: str | Path, validate: bool = True) -> ModelDescription:
    """modelDescription.xml of an FMI 3.0 CS FMU (fmpy's checks with ``validate``); FMUError otherwise."""
    path = Path(path)
    if not path.is_file():
        raise FMUError(path.name, "load", detail=f"no such file: {path} (build the FMUs with: python fmus/build.py "
                                                 "--out build; FMI 3.0 ones are in build/fmi3/)")
    try:
        md = read_model_description(str(path), validate=validate)
    except Exception as exc:  # fmpy raises bare Exception / ValidationError with a useful text
        raise FMUError(path.name, "read modelDescription.xml", detail=str(exc).strip()) from exc
    if validate:
        problems = validate_fmu(str(path))
        if problems:
            raise FMUError(path.name, "fmpy.validation", detail="; ".join(p.strip() for p in problems[:5]))
    if not md.fmiVersion.startswith("3.") or md.coSimulation is None:
        raise FMUError(path.name, "load", detail=f"not an FMI 3.0 Co-Simulation FMU (fmiVersion {md.fmiVersion})")
    return md


class FMU3Component(VariableTable, Component):
    """An instance of an FMI 3.0 CS FMU, addressed by variable names (context manager or :meth:`close`)."""

    def __init__(self, path: str | Path, instance_name: str | None = None, validate: bool = True,
                 logging_on: bool = False) -> None:
        self.path = Path(path)
        self.md = load_model_description3(self.path, validate=validate)
        self.name = instance_name or self.md.coSimulation.modelIdentifier
        self.log = FMU_LOG.getChild(self.name)
        self._vars: dict[str, _Var] = {}
        for v in self.md.modelVariables:
            if v.causality != "independent":
                self._vars[v.name] = _Var(v.name, v.valueReference, _KIND.get(v.type, v.type), v.causality,
                                          v.variability, v.start)
        de = self.md.defaultExperiment
        self.default_step = float(de.stepSize) if de is not None and de.stepSize else None
        self._unzipdir: str | None = None
        self._slave: fmi3.FMU3Slave | None = None
        self._c: int | None = None
        self._state = "loaded"
        self.failure: FMUError | None = None
        self.time = 0.0
        self._instantiate(logging_on)

    def _instantiate(self, logging_on: bool) -> None:
        try:
            self._unzipdir = fmpy.extract(str(self.path))
        except Exception as exc:
            raise FMUError(self.name, "extract", detail=f"{type(exc).__name__}: {exc}") from exc
        ident = self.md.coSimulation.modelIdentifier
        try:
            self._slave = fmi3.FMU3Slave(guid=self.md.instantiationToken, unzipDirectory=self._unzipdir,
                                         modelIdentifier=ident, instanceName=self.name)
        except Exception as exc:
            self._cleanup_files()
            raise FMUError(self.name, "load shared library", detail=str(exc)) from exc
        self._env = next(_ENV_IDS)
        _ENV_NAMES[self._env] = self.name
        dll = self._slave.dll
        vp, sz = c_void_p, c_size_t
        self._get = {k: _proto(dll, f"fmi3Get{t}", c_int, vp, vp, sz, vp, sz) for t, k in _KIND.items()}
        self._set = {k: _proto(dll, f"fmi3Set{t}", c_int, vp, vp, sz, vp, sz) for t, k in _KIND.items()}
        self._doStep = _proto(dll, "fmi3DoStep", c_int, vp, c_double, c_double, c_bool, vp, vp, vp, vp)
        self._enter = _proto(dll, "fmi3EnterInitializationMode", c_int, vp, c_bool, c_double, c_double, c_bool,
                             c_double)
        self._simple = {f: _proto(dll, f, c_int, vp) for f in ("fmi3ExitInitializationMode", "fmi3Terminate")}
        self._free = _proto(dll, "fmi3FreeInstance", None, vp)
        inst = _proto(dll, "fmi3InstantiateCoSimulation", vp, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p,
                      c_bool, c_bool, c_bool, c_bool, vp, sz, vp, fmi3.fmi3LogMessageCallback, vp)
        self._c = inst(self.name.encode(), self.md.instantiationToken.encode(),
                       (str(Path(self._unzipdir) / "resources") + "/").encode(), False, logging_on, False, False,
                       None, 0, self._env, _LOGGER, None)
        if not self._c:
            self._slave.freeLibrary()
            self._slave = None
            self._cleanup_files()
            _ENV_NAMES.pop(self._env, None)
            raise FMUError(self.name, "fmi3InstantiateCoSimulation", detail="returned NULL; see the FMU's log above")
        self._flags = (c_bool(), c_bool(), c_bool(), c_double())  # DoStep's outputs, reused every step
        self._state = "instantiated"

    def _cleanup_files(self) -> None:
        if self._unzipdir:
            shutil.rmtree(self._unzipdir, ignore_errors=True)
            self._unzipdir = None

    def fail(self, function: str, status: int, time: float | None = None) -> FMUError:
        """The single place where a bad status turns into an exception (which it returns)."""
        err = FMUError(self.name, function, status, self.time if time is None else time)
        if status >= 2 and self.failure is None:
            self.failure = err
            self._state = {2: "discarded", 3: "failed", 4: "fatal"}.get(status, "failed")
        return err

    def _refuse_if_unusable(self, function: str, diagnostic: bool = False) -> None:
        if self._state in ("freed", "fatal") or (self._state in ("failed", "discarded") and not diagnostic):
            what = "closed" if self._state == "freed" else f"{self._state} earlier ({self.failure})"
            raise FMUError(self.name, function, time=self.time, detail=f"not called: the instance is {what}")

    def _check(self, function: str, status: int) -> None:
        if status > 1:
            raise self.fail(function, status)

    # ------------------------------------------------------------------ lifecycle
    def setup(self, start_time: float, stop_time: float | None, parameters: dict[str, float | int | bool],
              tolerance: float | None = None) -> None:
        """fmi3EnterInitializationMode (with the experiment), then parameters and start values.

        FMI 3.0 sets them in initialization mode: the experiment is an argument of entering it."""
        if self._state != "instantiated":
            raise FMUError(self.name, "setup", detail=f"called in state {self._state}, not right after instantiation")
        self.time = start_time
        self._check("fmi3EnterInitializationMode",
                    self._enter(self._c, tolerance is not None, float(tolerance or 0.0), float(start_time),
                                stop_time is not None, float(stop_time if stop_time is not None else 0.0)))
        self._state = "initializing"
        for name, value in parameters.items():
            self.set_value(name, value)

    def exit_initialization(self) -> None:
        self._refuse_if_unusable("fmi3ExitInitializationMode")
        self._check("fmi3ExitInitializationMode", self._simple["fmi3ExitInitializationMode"](self._c))
        self._state = "initialized"

    def close(self) -> None:
        if self._slave is None:
            return
        try:
            if self._state in ("initialized", "discarded"):
                st = self._simple["fmi3Terminate"](self._c)
                if st > 1:
                    self.log.error("%s: fmi3Terminate returned %s", self.name, st)
            if self._state != "fatal" and self._c:
                self._free(self._c)
            else:
                self.log.error("%s: not freed: fmi3Fatal forbids any further call", self.name)
        finally:
            self._c = None
            self._state = "freed"
            _ENV_NAMES.pop(self._env, None)
            try:
                self._slave.freeLibrary()
            except Exception:  # pragma: no cover - unloading is best effort
                self.log.debug("could not unload %s", self.path)
            self._slave = None
            self._cleanup_files()

    @staticmethod
    def _ctype(kind: Kind) -> type:
        return {"Real": c_double, "Integer": c_int32, "Boolean": c_bool}[kind]

    def set_value(self, name: str, value: float | int | bool) -> None:
        v = self.variable(name)
        fname = f"fmi3Set{dict((k, t) for t, k in _KIND.items())[v.kind]}"
        self._refuse_if_unusable(f"{fname}({name})")
        ct = self._ctype(v.kind)
        buf = (ct * 1)(float(value) if v.kind == "Real" else (bool(value) if v.kind == "Boolean" else int(value)))
        st = self._set[v.kind](self._c, (c_uint32 * 1)(v.vr), 1, buf, 1)
        if st > 1:
            raise self.fail(f"{fname}({name}={value!r})", st)

    def get_value(self, name: str) -> float | int | bool:
        v = self.variable(name)
        fname = f"fmi3Get{dict((k, t) for t, k in _KIND.items())[v.kind]}"
        self._refuse_if_unusable(f"{fname}({name})", diagnostic=True)
        buf = (self._ctype(v.kind) * 1)()
        self._check(f"{fname}({name})", self._get[v.kind](self._c, (c_uint32 * 1)(v.vr), 1, buf, 1))
        return buf[0]

    # ------------------------------------------------------------------ fast path for the master
    def _vr_array(self, names: list[str], kind: Kind) -> ctypes.Array:
        for n in names:
            if self.kind(n) != kind:
                raise FMUError(self.name, "transfer", detail=f"{n} is {self.kind(n)}, not {kind}")
        return (c_uint32 * len(names))(*[self.variable(n).vr for n in names])

    def reader(self, names: list[str], kind: Kind = "Real") -> TransferFn:
        """``read(address)``: the named values at ``address`` (float64 for Real, int32 otherwise)."""
        vrs = self._vr_array(names, kind)
        n = len(names)
        get = self._get[kind]
        fname = f"fmi3Get{dict((k, t) for t, k in _KIND.items())[kind]}"
        comp = self
        if kind == "Boolean":  # C bool (1 byte) -> the master's int32 column
            tmp = (c_bool * n)()

            def read_bool(address: int) -> None:
                st = get(comp._c, vrs, n, tmp, n)
                if st > 1:
                    raise comp.fail(fname, st)
                (c_int32 * n).from_address(address)[:] = [int(b) for b in tmp]
            return read_bool

        def read(address: int) -> None:
            st = get(comp._c, vrs, n, address, n)
            if st > 1:
                raise comp.fail(fname, st)
        return read

    def writer(self, names: list[str]) -> TransferFn:
        vrs = self._vr_array(names, "Real")
        n = len(names)
        setR = self._set["Real"]
        comp = self

        def write(address: int) -> None:
            st = setR(comp._c, vrs, n, address, n)
            if st > 1:
                raise comp.fail("fmi3SetFloat64", st)
        return write

    def stepper(self) -> StepFn:
        do = self._doStep
        comp = self
        ev, term, early, last = (byref(x) for x in self._flags)
        flags = self._flags

        def step(t: float, h: float) -> None:
            st = do(comp._c, t, h, True, ev, term, early, last)
            if st > 1:
                raise comp.fail("fmi3DoStep", st, t)
            if flags[1].value:
                raise FMUError(comp.name, "fmi3DoStep", time=t, detail="the FMU asked to terminate the simulation")
            comp.time = t + h
        return step

    handle = None  # no fmi2Component: the compiled loop does not drive FMI 3.0 instances
    dll = None
