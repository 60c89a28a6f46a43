"""A small ctypes harness for the FMI 3.0 binaries (tests/test_fmi3_*.py): load the library of
build/fmi3/<Model>.fmu, instantiate with arbitrary arguments, capture every log message per
instance, and set/get variables by name.  fmpy's FMU3 classes are not used for the misuse tests:
they raise before the call on some bad arguments and share one global logger."""

from __future__ import annotations

import ctypes
import shutil
import zipfile
from ctypes import POINTER, byref, c_bool, c_char_p, c_double, c_int, c_int32, c_size_t, c_uint32, c_void_p
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fmpy import read_model_description

from fmi_support import BUILD

FMI3_OK, FMI3_WARNING, FMI3_DISCARD, FMI3_ERROR = 0, 1, 2, 3
LOGGER = ctypes.CFUNCTYPE(None, c_void_p, c_int, c_char_p, c_char_p)


def fmu3_path(model: str) -> Path:
    p = BUILD / "fmi3" / f"{model}.fmu"
    if not p.exists():
        raise FileNotFoundError(f"{p} missing: build it with `.venv/bin/python fmus/build.py --out {BUILD}`")
    return p


def extract3(model: str, dest: Path) -> Path:
    if dest.exists():
        shutil.rmtree(dest)
    with zipfile.ZipFile(fmu3_path(model)) as zf:
        zf.extractall(dest)
    return dest


@dataclass
class Log:
    records: list[tuple[int, str, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        def cb(env: Any, status: int, category: bytes | None, message: bytes | None) -> None:
            self.records.append((status, (category or b"").decode(), (message or b"").decode()))
        self.callback = LOGGER(cb)  # kept: must outlive every call into the FMU

    def errors(self) -> list[str]:
        return [m for s, _, m in self.records if s >= FMI3_ERROR]

    def text(self) -> str:
        return "\n".join(f"[{s}/{c}] {m}" for s, c, m in self.records)


class Library:
    """The FMI 3.0 binary of an unpacked FMU, loaded once."""

    def __init__(self, unzipped: Path) -> None:
        self.dir = unzipped
        self.md = read_model_description(str(unzipped))
        iface = self.md.coSimulation or self.md.modelExchange
        self.model = iface.modelIdentifier
        self.token = self.md.instantiationToken
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.dll = ctypes.CDLL(str(unzipped / "binaries" / "x86_64-linux" / f"{self.model}.so"))
        for name in ("fmi3InstantiateCoSimulation", "fmi3InstantiateModelExchange",
                     "fmi3InstantiateScheduledExecution"):
            getattr(self.dll, name).restype = c_void_p
        self.dll.fmi3InstantiateCoSimulation.argtypes = [c_char_p, c_char_p, c_char_p, c_bool, c_bool, c_bool, c_bool,
                                                         c_void_p, c_size_t, c_void_p, LOGGER, c_void_p]
        self.dll.fmi3InstantiateModelExchange.argtypes = [c_char_p, c_char_p, c_char_p, c_bool, c_bool, c_void_p,
                                                          LOGGER]
        self.dll.fmi3FreeInstance.argtypes = [c_void_p]
        self.dll.fmi3FreeInstance.restype = None

    def call(self, fname: str, *args: Any) -> int:
        f = getattr(self.dll, fname)
        f.restype = c_int
        return f(*args)


class Inst:
    """One instance, driven by variable names, with its own log."""

    def __init__(self, lib: Library, kind: str = "cs", name: str = "inst", logging_on: bool = True,
                 token: str | None = None, event_mode: bool = False) -> None:
        self.lib, self.log = lib, Log()
        tok = (token if token is not None else lib.token).encode()
        if kind == "cs":
            self.h = lib.dll.fmi3InstantiateCoSimulation(name.encode(), tok, None, False, logging_on, event_mode,
                                                         False, None, 0, None, self.log.callback, None)
        else:
            self.h = lib.dll.fmi3InstantiateModelExchange(name.encode(), tok, None, False, logging_on, None,
                                                          self.log.callback)

    def __call__(self, fname: str, *args: Any) -> int:
        return self.lib.call(fname, c_void_p(self.h), *args)

    def free(self) -> None:
        if self.h:
            self.lib.dll.fmi3FreeInstance(c_void_p(self.h))
            self.h = None

    def vr(self, name: str) -> int:
        return self.lib.vars[name].valueReference

    def _arrays(self, name: str, value: Any = None, n: int = 1) -> tuple[str, Any, Any]:
        t = self.lib.vars[name].type
        ctype = {"Float64": c_double, "Int32": c_int32, "Boolean": c_bool}[t]
        vrs = (c_uint32 * 1)(self.vr(name))
        vals = (ctype * n)() if value is None else (ctype * n)(value)
        return t, vrs, vals

    def set(self, name: str, value: Any) -> int:
        t, vrs, vals = self._arrays(name, value)
        return self(f"fmi3Set{t}", vrs, c_size_t(1), vals, c_size_t(1))

    def get(self, name: str) -> Any:
        t, vrs, vals = self._arrays(name)
        status = self(f"fmi3Get{t}", vrs, c_size_t(1), vals, c_size_t(1))
        if status != FMI3_OK:
            raise AssertionError(f"fmi3Get{t}({name}) returned {status}:\n{self.log.text()}")
        return vals[0]

    def init(self, start: float = 0.0, stop: float | None = None, **params: Any) -> None:
        st = self("fmi3EnterInitializationMode", c_bool(False), c_double(0.0), c_double(start),
                  c_bool(stop is not None), c_double(stop if stop is not None else 0.0))
        assert st == FMI3_OK, self.log.text()
        for k, v in params.items():
            assert self.set(k, v) == FMI3_OK, self.log.text()
        assert self("fmi3ExitInitializationMode") == FMI3_OK, self.log.text()

    def step(self, t: float, h: float) -> int:
        ev, term, early, last = c_bool(), c_bool(), c_bool(), c_double()
        return self("fmi3DoStep", c_double(t), c_double(h), c_bool(True), byref(ev), byref(term), byref(early),
                    byref(last))

    def expect_error(self, status: int, contains: str) -> str:
        """The call returned fmi3Error and logged a message with `contains`; the message text."""
        text = "\n".join(self.log.errors())
        assert status == FMI3_ERROR, f"status {status}, expected fmi3Error; log:\n{self.log.text()}"
        assert contains in text, f"expected {contains!r} in the error log, got:\n{text}"
        self.log.records.clear()
        return text


DOUBLE_P = POINTER(c_double)
