"""An independent Python implementation of the ROV plant (DESIGN §3, paper eq. 1-2, 11-12) with the
ROVPlant.fmu interface (DESIGN §4), usable as a master component in place of the FMU.

It shares no code with ``plant_c/``: written from the equations, integrated with a classical RK4
of at most ``h_max`` per sub-step, the fault time splitting a step. It exists to show that the
controller FMU works against another implementation of the same interface (the swap test).
"""

from __future__ import annotations

import ctypes
import math
from typing import Callable

from .component import Component, Kind, StepFn, TransferFn
from .errors import FMUError

__all__ = ["PythonPlant", "NOMINAL"]

# DESIGN §3 "derived, not from the paper"
NOMINAL: dict[str, float] = {"p1": 3000.0, "p2": 807.0, "p3": 1345.0, "p4": 10.8, "p5": 923.0, "p6": 1000.0,
                             "p7": 738.0, "p8": 336.0, "p9": 50.0}
_PARAMS: dict[str, float | int] = {**NOMINAL, "Vcx": 0.1, "Vcy": 0.1, "d_a": 1.3 * math.sin(math.pi / 4), "T_max": 3000.0,
                                   "x0": 0.0, "y0": 0.0, "phi0": 0.0, "x_dot0": 0.0, "y_dot0": 0.0, "phi_dot0": 0.0,
                                   "fault_thruster": 0, "fault_type": 0, "fault_time": 0.0, "fault_value": 0.0,
                                   "fault_tau": 1.0}
_INTS = {"fault_thruster", "fault_type"}
_STATE = ("x", "y", "phi", "x_dot", "y_dot", "phi_dot")
# No sensor model here: the measured outputs (ROVPlant's x_meas ... phidot_meas with its sensor off) are
# the true ones, _MEASURED[c] = _STATE[c]: positions, then the world-frame velocities of a DVL-aided INS.
_MEASURED = ("x_meas", "y_meas", "phi_meas", "xdot_meas", "ydot_meas", "phidot_meas")
_OUTPUTS = _STATE + _MEASURED + ("T1_actual", "T2_actual", "T3_actual", "T4_actual", "fault_active")
_INPUTS = ("T1", "T2", "T3", "T4")
_A = math.pi / 4


class PythonPlant(Component):
    def __init__(self, name: str = "plant", h_max: float = 1e-3) -> None:
        self.name = name
        self.h_max = h_max
        self.failure: Exception | None = None
        self.default_step = None
        self.par: dict[str, float | int] = dict(_PARAMS)
        self.T = [0.0] * 4          # commanded, held over a step
        self.z = [0.0] * 6
        self.t = 0.0
        self.T_pre: float | None = None
        self._values: dict[str, float] = {}

    # ---------------------------------------------------------------- interface description
    @property
    def variable_names(self) -> list[str]:
        return list(_INPUTS) + list(_OUTPUTS) + list(self.par)

    def has_variable(self, name: str) -> bool:
        return name in _INPUTS or name in _OUTPUTS or name in self.par

    def kind(self, name: str) -> Kind:
        if name == "fault_active":
            return "Boolean"
        return "Integer" if name in _INTS else "Real"

    def causality(self, name: str) -> str:
        if name in _INPUTS:
            return "input"
        if name in _OUTPUTS:
            return "output"
        if name in self.par:
            return "parameter"
        raise FMUError(self.name, "variable lookup", detail=f"no variable named {name!r}")

    def start_value(self, name: str) -> float | int | None:
        return _PARAMS.get(name, 0.0 if name in _INPUTS else None)

    # ---------------------------------------------------------------- lifecycle
    def setup(self, start_time: float, stop_time: float | None, parameters: dict[str, float | int | bool],
              tolerance: float | None = None) -> None:
        self.t = start_time
        for k, v in parameters.items():
            self.set_value(k, v)

    def exit_initialization(self) -> None:
        p = self.par
        self.z = [float(p["x0"]), float(p["y0"]), float(p["phi0"]), float(p["x_dot0"]), float(p["y_dot0"]),
                  float(p["phi_dot0"])]
        self.T_pre = None

    def close(self) -> None:
        pass

    def set_value(self, name: str, value: float | int | bool) -> None:
        if name in _INPUTS:
            self.T[_INPUTS.index(name)] = float(value)
        elif name in self.par:
            self.par[name] = int(value) if name in _INTS else float(value)
        else:
            raise FMUError(self.name, f"set {name}", detail="not an input or parameter")

    def get_value(self, name: str) -> float | int:
        if name in _INPUTS:
            return self.T[_INPUTS.index(name)]
        if name in _STATE:
            return self.z[_STATE.index(name)]
        if name in _MEASURED:
            return self.z[_MEASURED.index(name)]
        if name == "fault_active":
            j, ftype, tf = int(self.par["fault_thruster"]), int(self.par["fault_type"]), float(self.par["fault_time"])
            return int(1 <= j <= 4 and ftype in (1, 2) and self.t >= tf - 1e-9 * max(1.0, abs(tf)))
        if name in _OUTPUTS:
            return self.actual(self.t)[int(name[1]) - 1]
        return self.par[name]

    # ---------------------------------------------------------------- model
    def actual(self, t: float) -> list[float]:
        """Thrust after saturation and fault (11)/(12) for the held commands at time t."""
        tm = float(self.par["T_max"])
        T = [min(max(c, -tm), tm) for c in self.T]
        j, ftype = int(self.par["fault_thruster"]), int(self.par["fault_type"])
        tf = float(self.par["fault_time"])
        if 1 <= j <= 4 and ftype in (1, 2) and t >= tf - 1e-9 * max(1.0, abs(tf)):
            Tbar = float(self.par["fault_value"])
            if ftype == 1:
                T[j - 1] = Tbar                                   # (11): stuck at T-bar
            else:
                pre = self.T_pre if self.T_pre is not None else T[j - 1]
                T[j - 1] = Tbar + (pre - Tbar) * math.exp(-(t - tf) / float(self.par["fault_tau"]))  # (12)
        return T

    def deriv(self, z: list[float], T: list[float]) -> list[float]:
        p = self.par
        x, y, phi, xd, yd, phid = z
        S = T[0] + T[1] + T[2] + T[3]
        B = -T[0] - T[1] + T[2] + T[3]
        C = -T[0] + T[1] - T[2] + T[3]
        c, s = math.cos(phi), math.sin(phi)
        Tx = c * S * math.cos(_A) - s * B * math.sin(_A)                  # (2)
        Ty = s * S * math.cos(_A) + c * B * math.sin(_A)
        Mz = C * float(p["d_a"])
        Vcx, Vcy = float(p["Vcx"]), float(p["Vcy"])
        Vx, Vy = xd - Vcx, yd - Vcy
        V = math.hypot(Vx, Vy)
        Vc = math.hypot(Vcx, Vcy)
        phic = math.atan2(Vcy, Vcx)
        xdd = (Tx - (p["p2"] * abs(c) + p["p3"] * abs(s)) * Vx * V - p["p4"] * x + p["p5"] * Vcx * Vc) / p["p1"]  # (1)
        ydd = (Ty - (p["p2"] * abs(s) + p["p3"] * abs(c)) * Vy * V - p["p4"] * y + p["p5"] * Vcy * Vc) / p["p1"]
        phidd = (Mz - p["p7"] * phid * abs(phid) - p["p8"] * Vc * Vc * math.sin((phi - phic) / 2) - p["p9"]) / p["p6"]
        return [xd, yd, phid, xdd, ydd, phidd]

    def _rk4(self, t: float, dt: float) -> None:
        # thrust at the sub-step midpoint: exact for constant thrust, second order for (12)
        T = self.actual(t + 0.5 * dt)
        z = self.z
        k1 = self.deriv(z, T)
        k2 = self.deriv([a + 0.5 * dt * b for a, b in zip(z, k1)], T)
        k3 = self.deriv([a + 0.5 * dt * b for a, b in zip(z, k2)], T)
        k4 = self.deriv([a + dt * b for a, b in zip(z, k3)], T)
        self.z = [a + dt / 6.0 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(z, k1, k2, k3, k4)]

    def _advance(self, t0: float, t1: float) -> None:
        n = max(1, math.ceil((t1 - t0) / self.h_max - 1e-9))
        dt = (t1 - t0) / n
        for i in range(n):
            self._rk4(t0 + i * dt, dt)

    def do_step(self, t: float, h: float) -> None:
        j, ftype, tf = int(self.par["fault_thruster"]), int(self.par["fault_type"]), float(self.par["fault_time"])
        if 1 <= j <= 4 and ftype == 2 and self.T_pre is None and t + h > tf:
            if t <= tf:
                # latch T_j(t_j^-) for (12): the saturated command held when the fault begins
                tm = float(self.par["T_max"])
                self.T_pre = min(max(self.T[j - 1], -tm), tm)
        if 1 <= j <= 4 and ftype in (1, 2) and t < tf < t + h:
            self._advance(t, tf)
            self._advance(tf, t + h)
        else:
            self._advance(t, t + h)
        self.t = t + h
        if not all(math.isfinite(v) for v in self.z):
            raise FMUError(self.name, "doStep", 3, t, "state is not finite")

    # ---------------------------------------------------------------- master fast-path interface
    def reader(self, names: list[str], kind: Kind = "Real") -> TransferFn:
        n = len(names)
        ctype = ctypes.c_double if kind == "Real" else ctypes.c_int32
        getters: list[Callable[[], float]] = [lambda nm=nm: self.get_value(nm) for nm in names]

        def read(address: int) -> None:
            arr = (ctype * n).from_address(address)
            for k, g in enumerate(getters):
                arr[k] = g()
        return read

    def writer(self, names: list[str]) -> TransferFn:
        n = len(names)

        def write(address: int) -> None:
            arr = (ctypes.c_double * n).from_address(address)
            for k, nm in enumerate(names):
                self.set_value(nm, arr[k])
        return write

    def stepper(self) -> StepFn:
        return self.do_step
