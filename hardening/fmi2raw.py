"""Raw FMI 2.0 calls over ctypes, for tests that must pass what no well-behaved wrapper passes:
NULL callbacks, NULL arrays, wrong GUIDs, unknown value references, NaN steps.

Every message the FMU logs is recorded with the componentEnvironment it came with, so a test can
check that the logger gets the environment first and only declared categories.  Memory the FMU
takes through allocateMemory is counted.  Calls are made through ctypes.CDLL, which releases the
GIL, so Python threads step instances truly in parallel.
"""
from __future__ import annotations

import ctypes
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending = range(6)
fmi2ModelExchange, fmi2CoSimulation = 0, 1
STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")

_c_vr = ctypes.c_uint
_Logger = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)
_Alloc = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_size_t, ctypes.c_size_t)
_Free = ctypes.CFUNCTYPE(None, ctypes.c_void_p)
_StepFinished = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int)


class CallbackFunctions(ctypes.Structure):
    _fields_ = [("logger", _Logger), ("allocateMemory", _Alloc), ("freeMemory", _Free),
                ("stepFinished", _StepFinished), ("componentEnvironment", ctypes.c_void_p)]


_libc = ctypes.CDLL(None)
_libc.calloc.restype = ctypes.c_void_p
_libc.calloc.argtypes = [ctypes.c_size_t, ctypes.c_size_t]
_libc.free.argtypes = [ctypes.c_void_p]


@dataclass
class LogRecord:
    env: int | None
    instance: str | None
    status: int
    category: str | None
    raw: str | None  # as passed: a printf format ('%%' for '%') with '##' for '#' (FMI 2.0 2.1.5)

    @property
    def message(self) -> str | None:
        """The message as an importer shows it (no arguments are ever passed with it here)."""
        if self.raw is None:
            return None
        return self.raw.replace("%%", "\0").replace("##", "#").replace("\0", "%")


@dataclass
class Callbacks:
    """Recording callbacks; keep the object alive as long as any instance made with it."""
    env_value: int = 0x5EED
    records: list[LogRecord] = field(default_factory=list)
    live_blocks: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def __post_init__(self) -> None:
        def logger(env, name, status, category, message):  # type: ignore[no-untyped-def]
            rec = LogRecord(env, name.decode(errors="replace") if name else None, status,
                            category.decode(errors="replace") if category else None,
                            message.decode(errors="replace") if message else None)
            with self._lock:
                self.records.append(rec)

        def alloc(n, size):  # type: ignore[no-untyped-def]
            p = _libc.calloc(n, size)
            if p:
                with self._lock:
                    self.live_blocks += 1
            return p

        def free(p):  # type: ignore[no-untyped-def]
            if p:
                with self._lock:
                    self.live_blocks -= 1
            _libc.free(p)

        self._logger, self._alloc, self._free = _Logger(logger), _Alloc(alloc), _Free(free)
        self.struct = CallbackFunctions(self._logger, self._alloc, self._free, _StepFinished(),
                                        ctypes.c_void_p(self.env_value))

    def errors(self) -> list[LogRecord]:
        return [r for r in self.records if r.status >= fmi2Error]

    def text(self) -> str:
        return "\n".join(f"[{r.category}] {STATUS_NAMES[r.status] if 0 <= r.status < 6 else r.status}: {r.message}"
                         for r in self.records)


class Library:
    """One FMU binary, loaded with RTLD_LOCAL (or RTLD_GLOBAL to mimic importers that do)."""

    def __init__(self, so: Path, global_symbols: bool = False) -> None:
        mode = ctypes.RTLD_GLOBAL if global_symbols else ctypes.RTLD_LOCAL
        self.path = Path(so)
        self.dll = ctypes.CDLL(str(so), mode=mode)
        d = self.dll
        P, I, D, S = ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_size_t
        sigs: dict[str, tuple[object, list[object]]] = {
            "fmi2GetTypesPlatform": (ctypes.c_char_p, []),
            "fmi2GetVersion": (ctypes.c_char_p, []),
            "fmi2SetDebugLogging": (I, [P, I, S, P]),
            "fmi2Instantiate": (P, [ctypes.c_char_p, I, ctypes.c_char_p, ctypes.c_char_p, P, I, I]),
            "fmi2FreeInstance": (None, [P]),
            "fmi2SetupExperiment": (I, [P, I, D, D, I, D]),
            "fmi2EnterInitializationMode": (I, [P]),
            "fmi2ExitInitializationMode": (I, [P]),
            "fmi2Terminate": (I, [P]),
            "fmi2Reset": (I, [P]),
            "fmi2GetReal": (I, [P, P, S, P]), "fmi2SetReal": (I, [P, P, S, P]),
            "fmi2GetInteger": (I, [P, P, S, P]), "fmi2SetInteger": (I, [P, P, S, P]),
            "fmi2GetBoolean": (I, [P, P, S, P]), "fmi2SetBoolean": (I, [P, P, S, P]),
            "fmi2GetString": (I, [P, P, S, P]), "fmi2SetString": (I, [P, P, S, P]),
            "fmi2GetFMUstate": (I, [P, P]), "fmi2SetFMUstate": (I, [P, P]), "fmi2FreeFMUstate": (I, [P, P]),
            "fmi2SerializedFMUstateSize": (I, [P, P, P]),
            "fmi2SerializeFMUstate": (I, [P, P, P, S]),
            "fmi2DeSerializeFMUstate": (I, [P, P, S, P]),
            "fmi2DoStep": (I, [P, D, D, I]),
            "fmi2CancelStep": (I, [P]),
            "fmi2GetStatus": (I, [P, I, P]), "fmi2GetRealStatus": (I, [P, I, P]),
            "fmi2GetIntegerStatus": (I, [P, I, P]), "fmi2GetBooleanStatus": (I, [P, I, P]),
            "fmi2GetStringStatus": (I, [P, I, P]),
            "fmi2GetDirectionalDerivative": (I, [P, P, S, P, S, P, P]),
            "fmi2SetRealInputDerivatives": (I, [P, P, S, P, P]),
            "fmi2GetRealOutputDerivatives": (I, [P, P, S, P, P]),
        }
        for name, (res, args) in sigs.items():
            if hasattr(d, name):
                f = getattr(d, name)
                f.restype, f.argtypes = res, args

    def instantiate(self, name: str | None, guid: str | None, resources: str | None,
                    callbacks: Callbacks | None, fmu_type: int = fmi2CoSimulation,
                    logging_on: bool = False, null_callbacks_struct: bool = False) -> "Instance | None":
        cb_ptr = None if (callbacks is None or null_callbacks_struct) else ctypes.byref(callbacks.struct)
        c = self.dll.fmi2Instantiate(None if name is None else name.encode(), fmu_type,
                                     None if guid is None else guid.encode(),
                                     None if resources is None else resources.encode(),
                                     cb_ptr, 0, int(logging_on))
        return None if not c else Instance(self, c, callbacks)


def _vrs(vrs: Sequence[int]) -> ctypes.Array:  # type: ignore[type-arg]
    return (_c_vr * max(1, len(vrs)))(*vrs)


class Instance:
    """An fmi2Component with thin methods that return the raw status (and values)."""

    def __init__(self, lib: Library, handle: int, callbacks: Callbacks | None) -> None:
        self.lib, self.c, self.callbacks = lib, ctypes.c_void_p(handle), callbacks
        self.freed = False

    def __getattr__(self, fmi_name: str):  # type: ignore[no-untyped-def]
        """inst.fmi2Foo(*args) calls the FMU's fmi2Foo(c, *args)."""
        if not fmi_name.startswith("fmi2"):
            raise AttributeError(fmi_name)
        f = getattr(self.lib.dll, fmi_name)
        return lambda *args: f(self.c, *args)

    def setup(self, start: float = 0.0, stop: float | None = None, tol: float | None = None) -> int:
        return self.fmi2SetupExperiment(int(tol is not None), tol or 0.0, start, int(stop is not None),
                                        0.0 if stop is None else stop)

    def initialize(self, start: float = 0.0, stop: float | None = None) -> None:
        for what, st in (("setup", self.setup(start, stop)), ("enter", self.fmi2EnterInitializationMode()),
                         ("exit", self.fmi2ExitInitializationMode())):
            if st != fmi2OK:
                raise RuntimeError(f"{what} returned {st}: {self.callbacks.text() if self.callbacks else ''}")

    def get_real(self, vrs: Sequence[int]) -> tuple[int, list[float]]:
        out = (ctypes.c_double * max(1, len(vrs)))()
        st = self.lib.dll.fmi2GetReal(self.c, _vrs(vrs), len(vrs), out)
        return st, list(out)[:len(vrs)]

    def set_real(self, vrs: Sequence[int], values: Sequence[float]) -> int:
        vals = (ctypes.c_double * max(1, len(values)))(*values)
        return self.lib.dll.fmi2SetReal(self.c, _vrs(vrs), len(vrs), vals)

    def get_integer(self, vrs: Sequence[int]) -> tuple[int, list[int]]:
        out = (ctypes.c_int * max(1, len(vrs)))()
        st = self.lib.dll.fmi2GetInteger(self.c, _vrs(vrs), len(vrs), out)
        return st, list(out)[:len(vrs)]

    def set_integer(self, vrs: Sequence[int], values: Sequence[int]) -> int:
        vals = (ctypes.c_int * max(1, len(values)))(*values)
        return self.lib.dll.fmi2SetInteger(self.c, _vrs(vrs), len(vrs), vals)

    def get_boolean(self, vrs: Sequence[int]) -> tuple[int, list[int]]:
        out = (ctypes.c_int * max(1, len(vrs)))()
        st = self.lib.dll.fmi2GetBoolean(self.c, _vrs(vrs), len(vrs), out)
        return st, list(out)[:len(vrs)]

    def set_boolean(self, vrs: Sequence[int], values: Sequence[int]) -> int:
        vals = (ctypes.c_int * max(1, len(values)))(*values)
        return self.lib.dll.fmi2SetBoolean(self.c, _vrs(vrs), len(vrs), vals)

    def do_step(self, t: float, h: float) -> int:
        return self.lib.dll.fmi2DoStep(self.c, t, h, 1)

    def get_state(self) -> tuple[int, ctypes.c_void_p]:
        s = ctypes.c_void_p()
        return self.lib.dll.fmi2GetFMUstate(self.c, ctypes.byref(s)), s

    def set_state(self, s: ctypes.c_void_p | None) -> int:
        return self.lib.dll.fmi2SetFMUstate(self.c, s)

    def free_state(self, s: ctypes.c_void_p) -> int:
        return self.lib.dll.fmi2FreeFMUstate(self.c, ctypes.byref(s))

    def serialize(self, s: ctypes.c_void_p) -> tuple[int, bytes]:
        size = ctypes.c_size_t()
        st = self.lib.dll.fmi2SerializedFMUstateSize(self.c, s, ctypes.byref(size))
        if st != fmi2OK:
            return st, b""
        buf = ctypes.create_string_buffer(size.value)
        st = self.lib.dll.fmi2SerializeFMUstate(self.c, s, buf, size.value)
        return st, buf.raw[:size.value]

    def deserialize(self, data: bytes) -> tuple[int, ctypes.c_void_p]:
        s = ctypes.c_void_p()
        buf = ctypes.create_string_buffer(data, len(data))
        return self.lib.dll.fmi2DeSerializeFMUstate(self.c, buf, len(data), ctypes.byref(s)), s

    def free(self) -> None:
        if not self.freed:
            self.lib.dll.fmi2FreeInstance(self.c)
            self.freed = True
