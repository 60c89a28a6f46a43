"""Missions and sea conditions that change during a run: waypoints, a current schedule, sensor settings.

A :class:`MissionSupervisor` is the master's :class:`~cosim.master.Supervisor` for a scenario (or a
campaign run): it sends the active waypoint to the controller's set-point inputs ``x_ref``,
``y_ref``, ``phi_ref`` and the scheduled current to the plant's tunable ``Vcx``, ``Vcy``. The
controller's own ``Vcx``, ``Vcy`` are not touched: they are its nominal knowledge, and a current
change is exactly what it does not know.

Waypoint switching (all decided on step indices, so every backend splits the run identically):

* waypoint ``i`` with ``at`` becomes the set point at the first communication point ``t_n >= at``;
* otherwise it follows waypoint ``i-1``: ``hold`` seconds after the TRUE pose of the plant (``x``,
  ``y``, ``phi``) first came within the tolerance of waypoint ``i-1`` (a waypoint given by ``at``
  is left on arrival when the next one has no ``at``);
* the first waypoint is the set point from the start unless it has an ``at`` later than the start
  (then the scenario's ``[set_point]`` holds until then); the last one holds to the end.

The yaw error of the arrival test is ``phi - phi_ref`` wrapped to (-180, 180] deg, as the
controller takes it (it turns the short way: a waypoint at 170 deg from -170 deg is 20 deg away, and
the plant's unwrapped phi ends at -190 deg).

A current change moves (Vcx, Vcy) from its value at ``time`` to the target, at once (``ramp = 0``)
or linearly over ``ramp`` seconds; during a ramp the value is set before every step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .component import Component
from .master import Supervisor
from .system import CONTROLLER, PLANT

__all__ = ["Waypoint", "CurrentChange", "Sensor", "MissionSupervisor", "step_at", "wrap_pi",
           "DEFAULT_POSITION_TOLERANCE", "DEFAULT_YAW_TOLERANCE_DEG"]

DEFAULT_POSITION_TOLERANCE = 0.1   # m
DEFAULT_YAW_TOLERANCE_DEG = 3.0


@dataclass(frozen=True)
class Waypoint:
    x: float                     # m
    y: float                     # m
    phi_deg: float               # deg
    hold: float | None = None    # s held after arrival before the next waypoint
    at: float | None = None      # absolute time [s] it becomes the set point

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, math.radians(self.phi_deg))


@dataclass(frozen=True)
class CurrentChange:
    time: float                  # s
    Vcx: float                   # target [m/s]
    Vcy: float
    ramp: float = 0.0            # s; 0: a step


@dataclass(frozen=True)
class Sensor:
    """The plant's sensor model settings (ROVPlant sensor_* parameters): positions, and the
    world-frame velocities of a DVL-aided INS (same sample period, white noise of their own)."""

    sigma_xy: float = 0.0        # m, on x and on y
    sigma_phi_deg: float = 0.0
    bias_x: float = 0.0          # m
    bias_y: float = 0.0          # m
    bias_phi_deg: float = 0.0
    seed: int = 0
    period: float = 0.01         # s
    sigma_xydot: float = 0.0     # m/s, on x_dot and on y_dot
    sigma_phidot_deg: float = 0.0  # deg/s
    bias_xdot: float = 0.0       # m/s
    bias_ydot: float = 0.0       # m/s
    bias_phidot_deg: float = 0.0   # deg/s

    @property
    def has_velocity(self) -> bool:
        """Any velocity setting other than 0: only then are the velocity parameters passed, so a
        position-only [sensor] table still runs with a plant that has no velocity channels."""
        return any((self.sigma_xydot, self.sigma_phidot_deg, self.bias_xdot, self.bias_ydot, self.bias_phidot_deg))

    def parameters(self) -> dict[str, float | int]:
        out: dict[str, float | int] = {
            "sensor_sigma_x": self.sigma_xy, "sensor_sigma_y": self.sigma_xy,
            "sensor_sigma_phi": math.radians(self.sigma_phi_deg),
            "sensor_bias_x": self.bias_x, "sensor_bias_y": self.bias_y,
            "sensor_bias_phi": math.radians(self.bias_phi_deg),
            "sensor_seed": self.seed, "sensor_period": self.period}
        if self.has_velocity:
            out.update({"sensor_sigma_xdot": self.sigma_xydot, "sensor_sigma_ydot": self.sigma_xydot,
                        "sensor_sigma_phidot": math.radians(self.sigma_phidot_deg),
                        "sensor_bias_xdot": self.bias_xdot, "sensor_bias_ydot": self.bias_ydot,
                        "sensor_bias_phidot": math.radians(self.bias_phidot_deg)})
        return out


def wrap_pi(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi] (the controller's yaw error)."""
    return -np.remainder(np.pi - np.asarray(a, dtype=float), 2 * np.pi) + np.pi


def step_at(time: float, t0: float, h: float) -> int:
    """The first step n with t0 + n*h >= time (to 1e-9 of a step: 0.3 s is step 30 of 10 ms)."""
    return max(0, math.ceil((time - t0) / h - 1e-9))


class MissionSupervisor(Supervisor):
    """Waypoints to the controller, the current schedule to the plant (see the module text)."""

    def __init__(self, waypoints: tuple[Waypoint, ...] = (), changes: tuple[CurrentChange, ...] = (),
                 initial_set_point: tuple[float, float, float] = (1.0, 1.0, math.radians(30.0)),
                 initial_current: tuple[float, float] = (0.1, 0.1),
                 position_tolerance: float = DEFAULT_POSITION_TOLERANCE,
                 yaw_tolerance_deg: float = DEFAULT_YAW_TOLERANCE_DEG) -> None:
        self.waypoints = tuple(waypoints)
        self.changes = tuple(sorted(changes, key=lambda c: c.time))
        self.initial_set_point = initial_set_point
        self.initial_current = initial_current
        self.tol_pos = position_tolerance
        self.tol_yaw = math.radians(yaw_tolerance_deg)

    # ------------------------------------------------------------------ what holds at the start
    def set_point_at_start(self, start: float) -> tuple[float, float, float]:
        if self.waypoints and (self.waypoints[0].at is None or self.waypoints[0].at <= start):
            return self.waypoints[0].pose
        return self.initial_set_point

    def needs(self) -> dict[str, list[str]]:
        out: dict[str, list[str]] = {PLANT: ["x", "y", "phi"]}
        if self.changes:
            out[PLANT] += ["Vcx", "Vcy"]       # read back from the plant: what it really uses
        if self.waypoints:
            out[CONTROLLER] = ["x_ref", "y_ref", "phi_ref"]
        return out

    def bind(self, components: dict[str, Component], columns: dict[str, int], t0: float, h: float,
             n_steps: int) -> None:
        self.plant, self.controller = components[PLANT], components.get(CONTROLLER)
        self.t0, self.h, self.n_steps = t0, h, n_steps
        self.cx, self.cy, self.cphi = (columns[f"{PLANT}.{v}"] for v in ("x", "y", "phi"))
        self.cur = -1                          # active waypoint; -1: the initial set point
        self.scan_from: int | None = None      # first step whose pose is tested for arrival
        self.arrived: int | None = None        # step of arrival at the active waypoint
        self.activated: list[float | None] = [None] * len(self.waypoints)
        self.arrivals: list[float | None] = [None] * len(self.waypoints)
        self.sent_set_point: tuple[float, float, float] | None = None
        self.sent_current: tuple[float, float] | None = None
        self._at = [None if w.at is None else step_at(w.at, t0, h) for w in self.waypoints]
        self._hold = [0 if w.hold is None else step_at(t0 + w.hold, t0, h) for w in self.waypoints]
        self._starts = [step_at(c.time, t0, h) for c in self.changes]
        self._ends = [step_at(c.time + c.ramp, t0, h) for c in self.changes]

    # ------------------------------------------------------------------ when to stop
    def _switch_step(self) -> int | None:
        """The step at which the next waypoint becomes active, if known yet."""
        nxt = self.cur + 1
        if nxt >= len(self.waypoints):
            return None
        if self._at[nxt] is not None:
            return self._at[nxt]
        if self.cur < 0:
            return 0
        return None if self.arrived is None else self.arrived + self._hold[self.cur]

    def _next_change(self, n: int) -> int:
        nxt = self.n_steps
        for s, e in zip(self._starts, self._ends):
            if s <= n < e:
                return n + 1               # inside a ramp: a new value every step
            if s > n:
                nxt = min(nxt, s)
        return nxt

    def next_stop(self, n: int) -> int:
        stop = self._next_change(n)
        sw = self._switch_step()
        if sw is not None:
            stop = min(stop, max(sw, n + 1))
        elif self.cur + 1 < len(self.waypoints) and self.arrived is None:
            # arrival may come at step n + 1 at the earliest, the switch hold steps later
            stop = min(stop, n + 1 + self._hold[self.cur])
        return stop

    # ------------------------------------------------------------------ acting
    def _scan(self, n0: int, rows: np.ndarray) -> None:
        if self.cur < 0 or self.arrived is not None or self.scan_from is None:
            return
        j0 = max(0, self.scan_from - n0)
        if j0 >= len(rows):
            return
        x, y, phi = self.waypoints[self.cur].pose
        seg = rows[j0:]
        ok = ((np.hypot(seg[:, self.cx] - x, seg[:, self.cy] - y) <= self.tol_pos)
              & (np.abs(wrap_pi(seg[:, self.cphi] - phi)) <= self.tol_yaw))
        hit = np.flatnonzero(ok)
        if hit.size:
            self.arrived = n0 + j0 + int(hit[0])
            self.arrivals[self.cur] = self.t0 + self.arrived * self.h
        self.scan_from = n0 + len(rows)

    def update(self, n0: int, rows: np.ndarray) -> None:
        n1 = n0 + len(rows) - 1
        self._scan(n0, rows)
        while True:
            sw = self._switch_step()
            if sw is None or sw > n1:
                break
            self.cur += 1
            self.activated[self.cur] = self.t0 + n1 * self.h
            self.arrived, self.scan_from = None, n1
            self._scan(n1, rows[-1:])          # already there when it becomes the set point
        if self.cur >= 0 and self.controller is not None:
            sp = self.waypoints[self.cur].pose
            if sp != self.sent_set_point:
                for name, v in zip(("x_ref", "y_ref", "phi_ref"), sp):
                    self.controller.set_value(name, v)
                self.sent_set_point = sp
        if self.changes:
            vc = self.current_at(n1)
            if vc != self.sent_current and (self.sent_current is not None or vc != self.initial_current):
                self.plant.set_value("Vcx", vc[0])
                self.plant.set_value("Vcy", vc[1])
                self.sent_current = vc

    def current_at(self, n: int) -> tuple[float, float]:
        """The scheduled (Vcx, Vcy) over step n (from t_n): decided on step indices, so a ramp
        ends on its target exactly."""
        vx, vy = self.initial_current
        t = self.t0 + n * self.h
        for c, s, e in zip(self.changes, self._starts, self._ends):
            if n < s:
                break
            frac = 1.0 if n >= e else min(1.0, max(0.0, (t - c.time) / c.ramp))
            vx, vy = (c.Vcx, c.Vcy) if frac >= 1.0 else (vx + (c.Vcx - vx) * frac, vy + (c.Vcy - vy) * frac)
        return (vx, vy)

    def report(self) -> dict[str, Any]:
        """Per waypoint: when it became the set point and when the vehicle arrived (None: never)."""
        if not self.waypoints:
            return {}
        return {"waypoints": [{"x": w.x, "y": w.y, "phi_deg": w.phi_deg, "activated_s": a, "arrived_s": r}
                              for w, a, r in zip(self.waypoints, self.activated, self.arrivals)]}
