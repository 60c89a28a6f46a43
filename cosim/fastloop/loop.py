"""ctypes binding of the compiled stepping loop (``_fastloop.c``)."""

from __future__ import annotations

import ctypes
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import numpy as np

from . import build as _build

log = logging.getLogger(__name__)

Kind = Literal["Real", "Integer", "Boolean"]

CALL_NAMES = {0: "none", 1: "fmi2SetReal", 2: "fmi2DoStep", 3: "fmi2GetReal",
              4: "fmi2GetInteger", 5: "fmi2GetBoolean", 6: "malloc"}


class FastLoopUnavailable(RuntimeError):
    """The fast loop cannot be used here (no compiler, or a system shape it does not handle)."""


class FastLoopError(RuntimeError):
    """An fmi2 call inside the fast loop returned fmi2Discard, fmi2Error or fmi2Fatal."""

    def __init__(self, fmu_index: int, function: str, status: int, step: int) -> None:
        self.fmu_index = fmu_index
        self.function = function
        self.status = status
        self.step = step
        super().__init__(f"FMU #{fmu_index}: {function} returned status {status} in step {step}")


@dataclass(frozen=True)
class Signal:
    """One variable of one FMU: index into the FMU list, FMI type, value reference."""

    fmu: int
    vr: int
    kind: Kind = "Real"


_u32p = ctypes.POINTER(ctypes.c_uint)
_sizep = ctypes.POINTER(ctypes.c_size_t)


class _FlFmu(ctypes.Structure):
    _fields_ = [
        ("component", ctypes.c_void_p),
        ("do_step", ctypes.c_void_p), ("get_real", ctypes.c_void_p), ("set_real", ctypes.c_void_p),
        ("get_integer", ctypes.c_void_p), ("get_boolean", ctypes.c_void_p),
        ("n_out_real", ctypes.c_size_t), ("out_real_vr", _u32p), ("out_real_off", ctypes.c_size_t),
        ("n_out_int", ctypes.c_size_t), ("out_int_vr", _u32p), ("out_int_off", ctypes.c_size_t),
        ("n_out_bool", ctypes.c_size_t), ("out_bool_vr", _u32p), ("out_bool_off", ctypes.c_size_t),
        ("n_in", ctypes.c_size_t), ("in_vr", _u32p), ("in_src", _sizep),
    ]


class _FlSystem(ctypes.Structure):
    _fields_ = [
        ("n_fmu", ctypes.c_size_t), ("fmus", ctypes.POINTER(_FlFmu)), ("order", _sizep),
        ("jacobi", ctypes.c_int), ("val", ctypes.POINTER(ctypes.c_double)),
        ("n_rec", ctypes.c_size_t), ("rec_src", _sizep), ("rec_every", ctypes.c_size_t),
        ("t0", ctypes.c_double), ("h", ctypes.c_double), ("no_set_prior", ctypes.c_int),
    ]


class _FlResult(ctypes.Structure):
    _fields_ = [("steps_done", ctypes.c_int64), ("rows", ctypes.c_int64), ("fmu", ctypes.c_int64),
                ("call", ctypes.c_int64), ("status", ctypes.c_int64)]


@lru_cache(maxsize=1)
def load_library() -> ctypes.CDLL:
    """The compiled loop, compiled on first use; raises :class:`FastLoopUnavailable`."""
    try:
        path = _build.build()
    except (_build.BuildError, OSError) as exc:
        raise FastLoopUnavailable(str(exc)) from exc
    lib = ctypes.CDLL(str(path))
    lib.fl_run.argtypes = [ctypes.POINTER(_FlSystem), ctypes.c_int64, ctypes.c_int64,
                           ctypes.POINTER(ctypes.c_double), ctypes.POINTER(_FlResult)]
    lib.fl_run.restype = ctypes.c_int
    lib.fl_read_outputs.argtypes = [ctypes.POINTER(_FlSystem), ctypes.POINTER(_FlResult)]
    lib.fl_read_outputs.restype = ctypes.c_int
    return lib


def library_path() -> Path:
    """Path of the compiled library (compiling it if needed)."""
    load_library()
    return _build.library_file()


def available() -> bool:
    """True if the fast loop can be compiled and loaded on this machine."""
    try:
        load_library()
    except FastLoopUnavailable as exc:
        log.warning("fast stepping loop unavailable, using the Python loop: %s", exc)
        return False
    return True


def _address(fmu: Any, name: str) -> int:
    func = getattr(fmu.dll, name)
    addr = ctypes.cast(func, ctypes.c_void_p).value
    if not addr:
        raise FastLoopUnavailable(f"{name} not found in {fmu.modelIdentifier}")
    return int(addr)


def _handle(fmu: Any) -> int:
    comp = fmu.component
    if isinstance(comp, ctypes.c_void_p):
        comp = comp.value
    if not comp:
        raise FastLoopUnavailable(f"{getattr(fmu, 'instanceName', 'FMU')} is not instantiated")
    return int(comp)


def _u32(values: Sequence[int]) -> ctypes.Array:
    return (ctypes.c_uint * max(len(values), 1))(*values)


def _sz(values: Sequence[int]) -> ctypes.Array:
    return (ctypes.c_size_t * max(len(values), 1))(*values)


class FastLoop:
    """Gauss-Seidel or Jacobi stepping of instantiated fmpy FMUs, in C.

    ``fmus``: instantiated, initialised ``fmpy.fmi2.FMU2Slave`` objects (or anything with ``dll``
    and ``component`` attributes).  ``order``: stepping order.  ``connections``: ``(source, (fmu,
    input vr))`` pairs, Real to Real.  ``record``: the recorded columns.  Step ``n`` advances
    every FMU from ``t0 + n*h`` to ``t0 + (n+1)*h``; in Gauss-Seidel mode each FMU's inputs are set
    from the latest outputs (those of FMUs earlier in ``order`` are already at the new time), in
    Jacobi mode all inputs are set from the outputs at the old time.

    fmpy's ``fmiCallLogger`` does not see calls made from C; FMU log messages still arrive through
    the FMU's logger callback as usual.
    """

    def __init__(self, fmus: Sequence[Any], order: Sequence[int],
                 connections: Sequence[tuple[Signal, tuple[int, int]]], record: Sequence[Signal],
                 t0: float, h: float, *, jacobi: bool = False, rec_every: int = 1,
                 no_set_prior: bool = True) -> None:
        if h <= 0:
            raise ValueError(f"step size must be positive, got {h!r}")
        if rec_every < 1:
            raise ValueError(f"rec_every must be >= 1, got {rec_every!r}")
        if sorted(order) != list(range(len(fmus))):
            raise ValueError(f"order {list(order)} is not a permutation of the {len(fmus)} FMUs")
        for src, (dst, _vr) in connections:
            if src.kind != "Real":
                raise FastLoopUnavailable(f"only Real connections are handled, not {src.kind}")
            if not (0 <= src.fmu < len(fmus) and 0 <= dst < len(fmus)):
                raise ValueError(f"connection {src} -> FMU #{dst} names an unknown FMU")
        self._lib = load_library()
        self.n_fmu = len(fmus)
        self.record = list(record)
        self.rec_every = rec_every

        # Value vector layout: per FMU, its read outputs grouped by kind, in first-use order.
        needed: list[dict[str, list[int]]] = [{"Real": [], "Integer": [], "Boolean": []}
                                              for _ in fmus]
        for sig in [src for src, _ in connections] + self.record:
            if not 0 <= sig.fmu < len(fmus):
                raise ValueError(f"{sig} names an unknown FMU")
            lst = needed[sig.fmu][sig.kind]
            if sig.vr not in lst:
                lst.append(sig.vr)
        self._index: dict[Signal, int] = {}
        off = 0
        layout = []
        for k, kinds in enumerate(needed):
            offs = {}
            for kind in ("Real", "Integer", "Boolean"):
                offs[kind] = off
                for vr in kinds[kind]:
                    self._index[Signal(k, vr, kind)] = off  # type: ignore[arg-type]
                    off += 1
            layout.append(offs)
        self.n_val = off
        self.val = np.zeros(max(off, 1), dtype=np.float64)

        self._keep: list[Any] = []  # ctypes arrays the C structs point into
        fl = (_FlFmu * len(fmus))()
        for k, fmu in enumerate(fmus):
            f = fl[k]
            f.component = _handle(fmu)
            f.do_step = _address(fmu, "fmi2DoStep")
            f.get_real = _address(fmu, "fmi2GetReal")
            f.set_real = _address(fmu, "fmi2SetReal")
            f.get_integer = _address(fmu, "fmi2GetInteger")
            f.get_boolean = _address(fmu, "fmi2GetBoolean")
            for kind, prefix in (("Real", "out_real"), ("Integer", "out_int"),
                                 ("Boolean", "out_bool")):
                arr = _u32(needed[k][kind])
                self._keep.append(arr)
                setattr(f, f"n_{prefix}", len(needed[k][kind]))
                setattr(f, f"{prefix}_vr", ctypes.cast(arr, _u32p))
                setattr(f, f"{prefix}_off", layout[k][kind])
            ins = [(vr, self._index[src]) for src, (dst, vr) in connections if dst == k]
            in_vr, in_src = _u32([v for v, _ in ins]), _sz([s for _, s in ins])
            self._keep += [in_vr, in_src]
            f.n_in = len(ins)
            f.in_vr = ctypes.cast(in_vr, _u32p)
            f.in_src = ctypes.cast(in_src, _sizep)
        order_arr = _sz(list(order))
        rec_arr = _sz([self._index[s] for s in self.record])
        self._keep += [fl, order_arr, rec_arr]
        self._sys = _FlSystem(
            n_fmu=len(fmus), fmus=ctypes.cast(fl, ctypes.POINTER(_FlFmu)),
            order=ctypes.cast(order_arr, _sizep), jacobi=int(jacobi),
            val=self.val.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
            n_rec=len(self.record), rec_src=ctypes.cast(rec_arr, _sizep), rec_every=rec_every,
            t0=float(t0), h=float(h), no_set_prior=int(no_set_prior))
        self._fmus = list(fmus)  # keep the libraries loaded while the pointers are in use

    def value(self, sig: Signal) -> float:
        """The latest value read of a connected or recorded signal."""
        return float(self.val[self._index[sig]])

    def read_outputs(self) -> None:
        """Reads every FMU's outputs (call once after initialisation, before :meth:`run`)."""
        res = _FlResult()
        if self._lib.fl_read_outputs(ctypes.byref(self._sys), ctypes.byref(res)) != 0:
            raise FastLoopError(int(res.fmu), CALL_NAMES.get(int(res.call), "?"), int(res.status), -1)

    def rows_for(self, n0: int, n_steps: int) -> int:
        """Number of rows :meth:`run` records for steps ``n0 .. n0+n_steps-1``."""
        e = self.rec_every
        return (n0 + n_steps) // e - n0 // e

    def run(self, n0: int, n_steps: int, out: np.ndarray) -> int:
        """Runs steps ``n0 .. n0+n_steps-1``, recording into ``out`` (rows x recorded columns).

        Returns the number of rows written.  On an FMU failure raises :class:`FastLoopError`
        (its ``step`` is the step that failed); the rows recorded before it are in ``out``,
        and ``rows_written`` on the exception says how many.
        """
        need = self.rows_for(n0, n_steps)
        if out.dtype != np.float64 or not out.flags.c_contiguous or out.ndim != 2 \
                or out.shape[1] != len(self.record) or out.shape[0] < need:
            raise ValueError(f"out must be a C-contiguous float64 array of at least "
                             f"({need}, {len(self.record)}), got {out.dtype} {out.shape}")
        res = _FlResult()
        buf = out.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        if self._lib.fl_run(ctypes.byref(self._sys), n0, n_steps, buf, ctypes.byref(res)) != 0:
            err = FastLoopError(int(res.fmu), CALL_NAMES.get(int(res.call), "?"),
                                int(res.status), n0 + int(res.steps_done))
            err.rows_written = int(res.rows)  # type: ignore[attr-defined]
            raise err
        return int(res.rows)
