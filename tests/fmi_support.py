"""Test support for the FMI-level tests (tests/test_fmi_*.py): load an FMU through fmpy with a
logger that records every message, and small helpers to drive it by variable name."""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import sys
import textwrap
import threading
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Model, FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

ROOT = Path(__file__).resolve().parents[1]
# ROV_FMU_DIR=build/sanitize runs the FMI tests against the ASan+UBSan build of
# `fmus/build.py --sanitize` (with the sanitizer runtime in LD_PRELOAD; see fmus/README.md).
BUILD = Path(os.environ.get("ROV_FMU_DIR", str(ROOT / "build"))).resolve()
DECLARED_CATEGORIES = {"logEvents", "logStatusWarning", "logStatusError", "logStatusFatal", "logAll"}
FMI_ERROR = 3

_libc = ctypes.CDLL(None)
_libc.calloc.restype = ctypes.c_void_p
_libc.calloc.argtypes = [ctypes.c_size_t, ctypes.c_size_t]
_libc.free.argtypes = [ctypes.c_void_p]


def fmu_path(model: str) -> Path:
    """build/<model>.fmu as made by bootstrap (`fmus/build.py --out build`), or from $ROV_FMU_DIR."""
    p = BUILD / f"{model}.fmu"
    if not p.exists():
        raise FileNotFoundError(f"{p} missing: build it with `.venv/bin/python fmus/build.py --out {BUILD}`")
    return p


def private_fmu_copies(directory: Path) -> tuple[Path, Path]:
    """(ROVPlant.fmu, ROVController.fmu) copied into ``directory``: other work may rebuild build/
    while the tests run."""
    plant, ctrl = (Path(shutil.copy(fmu_path(m), directory / f"{m}.fmu")) for m in ("ROVPlant", "ROVController"))
    return plant, ctrl


def is_sanitized(so: Path) -> bool:
    """The binary links the ASan runtime (fmus/build.py --sanitize)."""
    out = subprocess.run(["ldd", str(so)], capture_output=True, text=True).stdout
    return "libasan" in out


def extract(fmu: Path, dest: Path) -> Path:
    if dest.exists():
        shutil.rmtree(dest)
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(dest)
    return dest


@dataclass
class LogRecord:
    status: int
    category: str
    message: str
    instance: str


@dataclass
class LogCapture:
    """fmi2CallbackFunctions whose logger appends to `records`.

    fmpy's addLoggerProxy is not used: it keeps ONE global Python logger, so messages of several
    instances would end up in the last capture.  Our FMUs pass fully formatted messages with '%'
    and '#' doubled (the logger must treat the message as a format string), undone here."""
    records: list[LogRecord] = field(default_factory=list)

    def __post_init__(self) -> None:
        def logger(env: Any, instance: bytes | None, status: int, category: bytes | None, message: bytes | None) -> None:
            text = (message or b"").decode().replace("%%", "%").replace("##", "#")
            self.records.append(LogRecord(status, (category or b"").decode(), text, (instance or b"").decode()))

        # kept as attributes: ctypes callbacks must outlive every call into the FMU
        self._logger = fmi2CallbackLoggerTYPE(logger)
        self._alloc = fmi2CallbackAllocateMemoryTYPE(lambda n, size: _libc.calloc(n, size))
        self._free = fmi2CallbackFreeMemoryTYPE(lambda p: _libc.free(p))
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = self._logger
        self.callbacks.allocateMemory = self._alloc
        self.callbacks.freeMemory = self._free

    def errors(self) -> list[str]:
        return [r.message for r in self.records if r.status >= FMI_ERROR]

    def text(self) -> str:
        return "\n".join(f"[{r.status}/{r.category}] {r.message}" for r in self.records)

    def clear(self) -> None:
        self.records.clear()


class Instance:
    """One FMU instance driven by variable names, with every log message captured."""

    def __init__(self, unzipdir: Path, kind: str = "cs", name: str = "inst", logging_on: bool = True,
                 guid: str | None = None) -> None:
        self.md = read_model_description(str(unzipdir))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.log = LogCapture()
        cls = FMU2Slave if kind == "cs" else FMU2Model
        ident = (self.md.coSimulation if kind == "cs" else self.md.modelExchange).modelIdentifier
        self.fmu = cls(guid=guid or self.md.guid, unzipDirectory=str(unzipdir), modelIdentifier=ident,
                       instanceName=name)
        self.fmu.instantiate(callbacks=self.log.callbacks, loggingOn=logging_on)
        self.freed = False

    # -- values by name ------------------------------------------------------------------------
    def vr(self, name: str) -> int:
        return self.vars[name].valueReference

    def set(self, **values: float | int | bool) -> None:
        for name, value in values.items():
            t = self.vars[name].type
            if t == "Real":
                self.fmu.setReal([self.vr(name)], [float(value)])
            elif t == "Integer":
                self.fmu.setInteger([self.vr(name)], [int(value)])
            else:
                self.fmu.setBoolean([self.vr(name)], [bool(value)])

    def get(self, *names: str) -> list[float | int | bool]:
        out: list[float | int | bool] = []
        for name in names:
            t = self.vars[name].type
            if t == "Real":
                out += self.fmu.getReal([self.vr(name)])
            elif t == "Integer":
                out += self.fmu.getInteger([self.vr(name)])
            else:
                out += [bool(b) for b in self.fmu.getBoolean([self.vr(name)])]
        return out

    def get1(self, name: str) -> float | int | bool:
        return self.get(name)[0]

    # -- life cycle ----------------------------------------------------------------------------
    def init(self, start_time: float = 0.0, stop_time: float | None = None, **params: float | int) -> None:
        self.fmu.setupExperiment(startTime=start_time, stopTime=stop_time)
        self.fmu.enterInitializationMode()
        self.set(**params)
        self.fmu.exitInitializationMode()

    def free(self) -> None:
        if not self.freed:
            self.fmu.freeInstance()
            self.freed = True


def expect_error(log: LogCapture, fn, *args: Any, contains: str | None = None, **kwargs: Any) -> str:
    """Call fn, require fmi2Error (fmpy raises) and a logged error; return the error text."""
    log.clear()
    try:
        fn(*args, **kwargs)
    except FMICallException as e:
        assert e.status == FMI_ERROR, f"{e.function} returned {e.status}, expected fmi2Error"
    else:
        raise AssertionError(f"{getattr(fn, '__name__', fn)}{args} succeeded; expected fmi2Error")
    errs = log.errors()
    assert errs, f"fmi2Error without a log message; log was:\n{log.text()}"
    text = "\n".join(errs)
    if contains is not None:
        assert contains in text, f"expected {contains!r} in the error message, got:\n{text}"
    return text


def raw_call(fmu: Any, fname: str, *args: Any) -> int:
    """Call an fmi2 function fmpy does not bind for this interface type; returns the status."""
    f = getattr(fmu.dll, fname)
    f.restype = ctypes.c_int
    return f(*args)


def expect_raw_error(log: LogCapture, fmu: Any, fname: str, *args: Any, contains: str) -> str:
    log.clear()
    status = raw_call(fmu, fname, *args)
    assert status == FMI_ERROR, f"{fname} returned {status}, expected fmi2Error"
    text = "\n".join(log.errors())
    assert contains in text, f"expected {contains!r} in the error message, got:\n{text}"
    return text


def compile_c(src: Path, exe: Path, *flags: str) -> None:
    res = subprocess.run(["gcc", "-std=c99", "-O1", "-g", "-Wall", "-Wextra", "-Werror", str(src), "-o", str(exe),
                          *flags], capture_output=True, text=True)
    if res.returncode != 0:
        raise AssertionError(f"compiling {src.name} failed:\n{res.stderr}")


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal to the last bit (a restored state or another instance must replay exactly)."""
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def replay_in_another_process(unzipped: Path, state: bytes, tmp: Path, drive: str, k0: int, k1: int) -> np.ndarray:
    """A fresh instance in a new Python process, initialized with defaults, restored from the
    serialized ``state`` and driven by ``drive(inst, k0, k1)`` (``"module:function"``, a module
    of tests/); its outputs come back. Pointers inside the state bytes would fail here."""
    module, function = drive.split(":")
    (tmp / "state.bin").write_bytes(state)
    script = textwrap.dedent(f"""
        import sys
        import numpy as np
        from pathlib import Path
        sys.path.insert(0, {str(ROOT / 'tests')!r})
        from fmi_support import Instance
        from {module} import {function} as drive
        inst = Instance(Path({str(unzipped)!r}), name="elsewhere", logging_on=False)
        inst.init()
        s = inst.fmu.deSerializeFMUstate(Path({str(tmp / 'state.bin')!r}).read_bytes())
        inst.fmu.setFMUstate(s)
        inst.fmu.freeFMUstate(s)
        np.save({str(tmp / 'out.npy')!r}, drive(inst, {k0}, {k1}))
        inst.free()
    """)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return np.load(tmp / "out.npy")


def run_in_two_threads(unzipped: Path, init: Callable[[Instance], None],
                       drive: Callable[[Instance], np.ndarray]) -> list[np.ndarray]:
    """Two instances, each initialized and then driven in its own thread, the drives started
    together (ctypes releases the GIL, so the FMU calls really overlap); their outputs."""
    results: dict[int, np.ndarray] = {}
    errors: list[BaseException] = []
    barrier = threading.Barrier(2)

    def work(k: int) -> None:
        try:
            i = Instance(unzipped, name=f"thread{k}", logging_on=False)
            try:
                init(i)
                barrier.wait()
                results[k] = drive(i)
            finally:
                i.free()
        except BaseException as e:  # noqa: BLE001 - reported below
            barrier.abort()
            errors.append(e)

    threads = [threading.Thread(target=work, args=(k,)) for k in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    return [results[0], results[1]]


def solo_run(unzipped: Path, drive: Callable[[Instance], np.ndarray], **params: float | int) -> np.ndarray:
    """What one fresh instance, initialized with ``params`` and alone in the process, produces."""
    i = Instance(unzipped, name="solo", logging_on=False)
    try:
        i.init(**params)
        return drive(i)
    finally:
        i.free()


def copy_checkout(dest: Path, untracked: bool = False) -> Path:
    """The files of the checkout that a fresh clone has (git ls-files; ``untracked``: also the new,
    not ignored files of the working tree) copied to dest. Skips the test outside a git checkout."""
    import pytest
    cmd = ["git", "ls-files", "-z"] + (["--cached", "--others", "--exclude-standard"] if untracked else [])
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if p.returncode != 0:  # a copy without .git: what to copy is unknown
        pytest.skip("not a git checkout (the files a clone has come from git ls-files)")
    for name in filter(None, p.stdout.split("\0")):
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    return dest


def build_tree(dest: Path, model: str, spec: str, glue_name: str, glue: str) -> Path:
    """A copy of the parts of the repository fmus/build.py reads, plus a model of the test's own
    (fmus/<model>/variables.toml = spec, fmus/<model>/<glue_name> = glue); returns dest."""
    for d in ("fmus", "plant_c", "controller_c"):
        if (ROOT / d).exists():
            shutil.copytree(ROOT / d, dest / d, ignore=shutil.ignore_patterns("__pycache__", "*.o", "*.so"))
    (dest / "fmus" / model).mkdir()
    (dest / "fmus" / model / "variables.toml").write_text(spec)
    (dest / "fmus" / model / glue_name).write_text(glue)
    return dest


def run_build(tree: Path, *args: str) -> subprocess.CompletedProcess:
    """That tree's fmus/build.py with args (output captured, 300 s timeout)."""
    return subprocess.run([sys.executable, str(tree / "fmus" / "build.py"), *args], capture_output=True,
                          text=True, timeout=300)
