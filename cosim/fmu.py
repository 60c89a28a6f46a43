"""One FMI 2.0 Co-Simulation FMU as a master component.

Loading goes through fmpy (extract, read and validate modelDescription.xml, load the shared
library); stepping goes through the raw ctypes function pointers of the FMU's own library, with
argument types chosen here (value arrays as plain addresses) so that the master can hand the
FMU a pointer straight into its numpy record buffer: no Python lists, no per-step allocation.

Every fmi2 status above fmi2Warning becomes an :class:`~cosim.errors.FMUError` in exactly one
place, :meth:`FMUComponent.fail`, which also records that the instance must not be called again.
"""

from __future__ import annotations

import ctypes
import itertools
import logging
import shutil
from ctypes import byref, c_double, c_int, c_size_t, c_uint, c_void_p
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import fmpy
import fmpy.fmi2 as fmi2
from fmpy.model_description import ModelDescription, read_model_description
from fmpy.validation import validate_fmu

from .component import Component, Kind, StepFn, TransferFn
from .errors import FMUError

__all__ = ["FMUComponent", "load_model_description", "FMU_LOG"]

FMU_LOG = logging.getLogger("cosim.fmu")
"""Parent logger of FMU messages: each instance logs to ``cosim.fmu.<instance>``."""

_LEVELS = {0: logging.DEBUG, 1: logging.WARNING, 2: logging.WARNING, 3: logging.ERROR, 4: logging.CRITICAL,
           5: logging.INFO}
_KIND_OF_TYPE: dict[str, Kind] = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "Enumeration": "Integer"}

# fmpy's variadic-formatting proxy (fmpy.logging.addLoggerProxy) keeps ONE Python logger per
# process: the last one registered gets every FMU's messages. A logger owned by an instance would
# be called after that instance was garbage collected (a segfault), so there is one logger for the
# process, never freed, routing by the componentEnvironment each instance registers (its name).
_ENV_NAMES: dict[int, str] = {}
_ENV_IDS = itertools.count(1)
# The last error an instance logged (status fmi2Discard and worse), by componentEnvironment: the
# FMU says *why* in its log, the status says only *that*; FMUComponent.fail puts the why into the
# FMUError, so that the one-line message (and a campaign's runs.jsonl) carries it.
_LAST_ERROR: dict[int, str] = {}


def _route_log(env: int | None, instance: bytes | None, status: int, category: bytes | None,
               message: bytes | None) -> None:
    name = _ENV_NAMES.get(env or 0) or (instance or b"").decode("utf-8", "replace") or "unknown"
    # fmpy's proxy has undone '%%'; FMI 2.0 (2.1.5) escapes a literal '#' as '##' (#r12# names a variable)
    text = (message or b"").decode("utf-8", "replace").replace("##", "#")
    cat = (category or b"").decode("utf-8", "replace")
    if status >= 2 and env:
        _LAST_ERROR[env] = text
    FMU_LOG.getChild(name).log(_LEVELS.get(status, logging.ERROR), "[%s] %s", cat, text)


_LOGGER = fmi2.fmi2CallbackLoggerTYPE(_route_log)


def load_model_description(path: str | Path, validate: bool = True) -> ModelDescription:
    """Read modelDescription.xml of an FMU; with ``validate``, also run fmpy's static checks.

    Raises :class:`FMUError` naming the file and the first problems found.
    """
    path = Path(path)
    if not path.is_file():
        from .locate import BUILD_HINT
        hint = f"; {BUILD_HINT}" if path.name in ("ROVPlant.fmu", "ROVController.fmu") else ""
        raise FMUError(path.name, "load", detail=f"no such file: {path}{hint}")
    try:
        md = read_model_description(str(path), validate=validate)
    except Exception as exc:  # fmpy raises bare Exception / ValidationError with a useful text
        raise FMUError(path.name, "read modelDescription.xml", detail=str(exc).strip()) from exc
    if validate:
        problems = validate_fmu(str(path))
        if problems:
            raise FMUError(path.name, "fmpy.validation", detail="; ".join(p.strip() for p in problems[:5]))
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise FMUError(path.name, "load", detail=f"not an FMI 2.0 Co-Simulation FMU (fmiVersion {md.fmiVersion})")
    return md


def _proto(dll: ctypes.CDLL, name: str, restype: type | None, *argtypes: type) -> Callable:
    # dll[name] returns a fresh function object: our argtypes do not disturb fmpy's copy.
    f = dll[name]
    f.restype = restype
    f.argtypes = list(argtypes)
    return f


@dataclass
class _Var:
    name: str
    vr: int
    kind: Kind
    causality: str
    variability: str
    start: str | None


class VariableTable:
    """The variable lookups both FMI generations' components answer from their ``_vars`` table
    (name -> :class:`_Var`, read from modelDescription.xml)."""

    name: str
    _vars: dict[str, _Var]

    def variable(self, name: str) -> _Var:
        try:
            return self._vars[name]
        except KeyError:
            raise FMUError(self.name, "variable lookup", detail=f"no variable named {name!r}") from None

    def has_variable(self, name: str) -> bool:
        return name in self._vars

    def kind(self, name: str) -> Kind:
        return self.variable(name).kind

    def causality(self, name: str) -> str:
        return self.variable(name).causality

    @property
    def variable_names(self) -> list[str]:
        return list(self._vars)

    def start_value(self, name: str) -> float | int | bool | None:
        v = self.variable(name)
        if v.start is None:
            return None
        if v.kind == "Real":
            return float(v.start)
        if v.kind == "Boolean":
            return str(v.start).lower() in ("true", "1")
        return int(v.start)


class FMUComponent(VariableTable, Component):
    """An instance of an FMI 2.0 CS FMU, addressed by variable names.

    Use as a context manager or call :meth:`close`: the instance is terminated (if it got that far
    and did not fail) and always freed, the library unloaded and the extraction removed.
    """

    def __init__(self, path: str | Path, instance_name: str | None = None, validate: bool = True,
                 logging_on: bool = False) -> None:
        self.path = Path(path)
        self.md = load_model_description(self.path, validate=validate)
        self.name = instance_name or self.md.coSimulation.modelIdentifier
        self.log = FMU_LOG.getChild(self.name)
        self._vars: dict[str, _Var] = {}
        for v in self.md.modelVariables:
            self._vars[v.name] = _Var(v.name, v.valueReference, _KIND_OF_TYPE.get(v.type, v.type),
                                      v.causality, v.variability, v.start)
        de = self.md.defaultExperiment
        self.default_step = float(de.stepSize) if de is not None and de.stepSize else None
        self._unzipdir: str | None = None
        self._slave: fmi2.FMU2Slave | None = None
        self._c: int | None = None
        self._state = "loaded"      # loaded -> instantiated -> initialized -> terminated/failed -> freed
        self.failure: FMUError | None = None
        self._logging_on = logging_on
        self.time = 0.0             # last communication point reached, for error messages
        self._instantiate()

    # ------------------------------------------------------------------ lifecycle
    def _instantiate(self) -> None:
        try:
            self._unzipdir = fmpy.extract(str(self.path))
        except Exception as exc:  # a damaged archive (with --no-validate), a full disk
            raise FMUError(self.name, "extract", detail=f"{type(exc).__name__}: {exc}") from exc
        try:
            self._slave = fmi2.FMU2Slave(guid=self.md.guid, unzipDirectory=self._unzipdir,
                                         modelIdentifier=self.md.coSimulation.modelIdentifier,
                                         instanceName=self.name)
        except Exception as exc:
            self._cleanup_files()
            raise FMUError(self.name, "load shared library", detail=str(exc)) from exc
        self._env = next(_ENV_IDS)
        _ENV_NAMES[self._env] = self.name
        try:
            dll = self._slave.dll
            self._getR = _proto(dll, "fmi2GetReal", c_int, c_void_p, c_void_p, c_size_t, c_void_p)
            self._setR = _proto(dll, "fmi2SetReal", c_int, c_void_p, c_void_p, c_size_t, c_void_p)
            self._getI = _proto(dll, "fmi2GetInteger", c_int, c_void_p, c_void_p, c_size_t, c_void_p)
            self._setI = _proto(dll, "fmi2SetInteger", c_int, c_void_p, c_void_p, c_size_t, c_void_p)
            self._getB = _proto(dll, "fmi2GetBoolean", c_int, c_void_p, c_void_p, c_size_t, c_void_p)
            self._setB = _proto(dll, "fmi2SetBoolean", c_int, c_void_p, c_void_p, c_size_t, c_void_p)
            self._doStep = _proto(dll, "fmi2DoStep", c_int, c_void_p, c_double, c_double, c_int)
            # The callbacks struct (with its memory callbacks) must outlive the instance: keep it.
            cbs = fmi2.fmi2CallbackFunctions()
            cbs.logger = _LOGGER
            cbs.allocateMemory = fmi2.fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
            cbs.freeMemory = fmi2.fmi2CallbackFreeMemoryTYPE(fmpy.free)
            cbs.componentEnvironment = self._env
            from fmpy.logging import addLoggerProxy  # formats the variadic message in C
            addLoggerProxy(byref(cbs))
            self._callbacks = cbs
            self._slave.instantiate(callbacks=cbs, loggingOn=self._logging_on)
        except Exception as exc:    # nothing instantiated: unload, remove the extraction
            self._slave.freeLibrary()
            self._slave = None
            self._cleanup_files()
            _ENV_NAMES.pop(self._env, None)
            if "Failed to instantiate" in str(exc):
                raise FMUError(self.name, "fmi2Instantiate", detail="returned NULL; see the FMU's log above") from exc
            raise FMUError(self.name, "load", detail=f"{type(exc).__name__}: {exc}") from exc
        self._c = self._slave.component
        self._state = "instantiated"

    def _cleanup_files(self) -> None:
        if self._unzipdir:
            shutil.rmtree(self._unzipdir, ignore_errors=True)
            self._unzipdir = None

    def fail(self, function: str, status: int, time: float | None = None) -> FMUError:
        """The single place where a bad status turns into an exception (which it returns).

        After fmi2Discard the instance may still be terminated; after fmi2Error only freed;
        after fmi2Fatal the standard allows no further call at all.
        """
        reason = _LAST_ERROR.pop(getattr(self, "_env", 0), "")
        err = FMUError(self.name, function, status, self.time if time is None else time, detail=reason)
        if status >= 2 and self.failure is None:
            self.failure = err
            self._state = {2: "discarded", 3: "failed", 4: "fatal"}.get(status, "failed")
        return err

    def _refuse_if_unusable(self, function: str, diagnostic: bool = False) -> None:
        """Stop a call the instance's state forbids before it reaches the FMU: nothing after
        fmi2Fatal or after close (the handle is gone), only getters after fmi2Error/fmi2Discard."""
        if self._state in ("freed", "fatal") or (self._state in ("failed", "discarded") and not diagnostic):
            what = "closed" if self._state == "freed" else f"{self._state} earlier ({self.failure})"
            raise FMUError(self.name, function, time=self.time, detail=f"not called: the instance is {what}")

    def _check(self, function: str, status: int) -> None:
        if status > 1:
            raise self.fail(function, status)

    def setup(self, start_time: float, stop_time: float | None, parameters: dict[str, float | int | bool],
              tolerance: float | None = None) -> None:
        """fmi2SetupExperiment, set parameters/start values, enter initialization mode."""
        if self._state != "instantiated":
            raise FMUError(self.name, "setup", detail=f"called in state {self._state}, not right after fmi2Instantiate")
        self.time = start_time
        self._check("fmi2SetupExperiment", self._raw_setup(start_time, stop_time, tolerance))
        for name, value in parameters.items():
            self.set_value(name, value)
        self._check("fmi2EnterInitializationMode", self._raw("fmi2EnterInitializationMode"))
        self._state = "initializing"

    def _raw_setup(self, start_time: float, stop_time: float | None, tolerance: float | None) -> int:
        f = self._slave._functions["fmi2SetupExperiment"]
        return f(self._c, int(tolerance is not None), float(tolerance or 0.0), float(start_time),
                 int(stop_time is not None), float(stop_time if stop_time is not None else 0.0))

    def _raw(self, fname: str) -> int:
        return self._slave._functions[fname](self._c)

    def exit_initialization(self) -> None:
        self._refuse_if_unusable("fmi2ExitInitializationMode")
        self._check("fmi2ExitInitializationMode", self._raw("fmi2ExitInitializationMode"))
        self._state = "initialized"

    def close(self) -> None:
        """Terminate if legal, free always (except after fmi2Fatal), unload, delete the extraction."""
        if self._slave is None:
            return
        try:
            if self._state in ("initialized", "discarded"):
                st = self._raw("fmi2Terminate")
                if st > 1:
                    self.log.error("%s: fmi2Terminate returned %s", self.name, st)
            if self._state != "fatal" and self._c:
                self._slave._functions["fmi2FreeInstance"](self._c)
            else:
                self.log.error("%s: not freed: fmi2Fatal forbids any further call", self.name)
        finally:
            self._c = None
            self._state = "freed"
            _ENV_NAMES.pop(self._env, None)
            _LAST_ERROR.pop(self._env, None)
            try:
                self._slave.freeLibrary()
            except Exception:  # pragma: no cover - unloading is best effort
                self.log.debug("could not unload %s", self.path)
            self._slave = None
            self._cleanup_files()

    def set_value(self, name: str, value: float | int | bool) -> None:
        v = self.variable(name)
        self._refuse_if_unusable(f"fmi2Set{v.kind}({name})")
        vr = (c_uint * 1)(v.vr)
        if v.kind == "Real":
            buf: ctypes.Array = (c_double * 1)(float(value))
            st = self._setR(self._c, vr, 1, buf)
        elif v.kind == "Integer":
            buf = (c_int * 1)(int(value))
            st = self._setI(self._c, vr, 1, buf)
        elif v.kind == "Boolean":
            buf = (c_int * 1)(1 if value else 0)
            st = self._setB(self._c, vr, 1, buf)
        else:
            raise FMUError(self.name, "set", detail=f"{name}: type {v.kind} not supported")
        if st > 1:
            raise self.fail(f"fmi2Set{v.kind}({name}={value!r})", st)

    def get_value(self, name: str) -> float | int | bool:
        v = self.variable(name)
        self._refuse_if_unusable(f"fmi2Get{v.kind}({name})", diagnostic=True)
        vr = (c_uint * 1)(v.vr)
        if v.kind == "Real":
            buf: ctypes.Array = (c_double * 1)()
            st = self._getR(self._c, vr, 1, buf)
        else:
            buf = (c_int * 1)()
            st = (self._getI if v.kind == "Integer" else self._getB)(self._c, vr, 1, buf)
        self._check(f"fmi2Get{v.kind}({name})", st)
        return buf[0] if v.kind != "Boolean" else bool(buf[0])

    # ------------------------------------------------------------------ fast path for the master
    def _vr_array(self, names: list[str], kind: Kind) -> ctypes.Array:
        for n in names:
            if self.kind(n) != kind:
                raise FMUError(self.name, "transfer", detail=f"{n} is {self.kind(n)}, not {kind}")
        return (c_uint * len(names))(*[self.variable(n).vr for n in names])

    def reader(self, names: list[str], kind: Kind = "Real") -> TransferFn:
        """A callable ``read(address)`` that stores the named values (float64 for Real, int32 for
        Integer/Boolean) contiguously at ``address``. Bound once; called every step."""
        vrs = self._vr_array(names, kind)
        n = len(names)
        get = {"Real": self._getR, "Integer": self._getI, "Boolean": self._getB}[kind]
        fname = f"fmi2Get{kind}"
        comp = self

        def read(address: int) -> None:
            st = get(comp._c, vrs, n, address)
            if st > 1:
                raise comp.fail(fname, st)
        read.vrs = vrs  # type: ignore[attr-defined]  # kept alive with the closure; for compiled loops
        return read

    def writer(self, names: list[str]) -> TransferFn:
        """A callable ``write(address)`` that sets the named Real inputs from float64 at ``address``."""
        vrs = self._vr_array(names, "Real")
        n = len(names)
        setR = self._setR
        comp = self

        def write(address: int) -> None:
            st = setR(comp._c, vrs, n, address)
            if st > 1:
                raise comp.fail("fmi2SetReal", st)
        write.vrs = vrs  # type: ignore[attr-defined]
        return write

    def stepper(self) -> StepFn:
        """A callable ``step(t, h)`` around fmi2DoStep (noSetFMUStatePriorToCurrentPoint = true)."""
        do = self._doStep
        comp = self

        def step(t: float, h: float) -> None:
            st = do(comp._c, t, h, 1)
            if st > 1:
                raise comp.fail("fmi2DoStep", st, t)
            comp.time = t + h
        return step

    @property
    def handle(self) -> int | None:
        """The fmi2Component pointer (for a compiled stepping loop)."""
        return self._c

    @property
    def dll(self) -> ctypes.CDLL | None:
        return self._slave.dll if self._slave else None
