"""Scenarios in TOML, validated before anything is loaded.

A scenario says what the paper's Section V says (set point, current, parameter perturbation, fault,
step, horizon, exchange scheme) plus optional raw overrides by FMU variable name, and beyond the
paper: a waypoint mission (``[[waypoint]]``, ``[mission]``), a current schedule
(``[[current_change]]``), the plant's sensor model (``[sensor]``) and a recording interval
(``[experiment] record_every`` or ``record_interval``; cosim/mission.py says how missions switch).
Every problem is reported as one :class:`~cosim.errors.ScenarioError` line naming the file, the
table and the key.

The shipped default is ``cosim/data/paper.toml`` (DESIGN §6).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

from .errors import ScenarioError
from .mission import (DEFAULT_POSITION_TOLERANCE, DEFAULT_YAW_TOLERANCE_DEG, CurrentChange, MissionSupervisor,
                      Sensor, Waypoint)

__all__ = ["Scenario", "Fault", "Evaluation", "load_scenario", "parse_scenario", "default_scenario_path",
           "FAULT_TYPES", "PARAMETERS", "MAX_STEPS", "MAX_RECORDED_ROWS", "MAX_TIME_TO_STEP",
           "Waypoint", "CurrentChange", "Sensor"]

PARAMETERS = tuple(f"p{i}" for i in range(1, 10))
# scenario spelling -> plant fault_type code ("dead" is "stuck" at 0 N: Scenario.parameters forces the value)
FAULT_TYPES = {"none": 0, "stuck": 1, "dead": 1, "incipient": 2}
EXCHANGES = ("gauss-seidel", "jacobi")
# The master keeps every recorded row of a run in memory (about 0.5 kB per row for the ROV system's
# default recording) and writes each to results.csv (about 0.56 kB): 10^6 rows is ~0.5 GB of each.
# The steps themselves are not limited (the master steps through a window of a few thousand rows):
# an 8-hour mission at 10 ms is 2.9e6 steps, kept in bounded memory with record_every = 10 or more.
# More rows are refused before anything is allocated (a stop of 1e308 s asked for an infinite buffer).
MAX_RECORDED_ROWS = 1_000_000
MAX_STEPS = MAX_RECORDED_ROWS   # the former name: a run that records every step keeps one row per step
# t_n = start + n*step is a double: past |t|/step = 1e12 a step is resolved to worse than 2e-4 of
# itself, so the FMUs would be handed communication points that do not advance by the step.
MAX_TIME_TO_STEP = 1e12

Value = float | int | bool


@dataclass(frozen=True)
class Fault:
    thruster: int = 0            # 0 = no fault, 1..4
    type: str = "none"           # none | stuck (eq. 11) | dead (stuck at 0) | incipient (eq. 12)
    time: float = 70.0           # t_j [s]
    value: float = 0.0           # T-bar [N]
    tau: float = 1.0             # theta_j [s] (incipient only)

    @property
    def active(self) -> bool:
        return self.thruster != 0 and self.type != "none"


@dataclass(frozen=True)
class Evaluation:
    """Windows and tolerances of the numbers in summary.json (the controller issue's figures)."""

    settled_from: float = 40.0          # start of the pre-fault window [s]
    recovered_by: float = 100.0         # start of the post-fault window [s]
    position_tolerance: float = 0.01    # m
    yaw_tolerance_deg: float = 0.5
    detection_deadline: float = 0.2     # s after the fault


@dataclass(frozen=True)
class Scenario:
    name: str = "scenario"
    description: str = ""
    start: float = 0.0
    stop: float = 150.0
    step: float | None = None           # None: the controller FMU's DefaultExperiment stepSize
    exchange: str = "gauss-seidel"
    x_ref: float = 1.0
    y_ref: float = 1.0
    phi_ref_deg: float = 30.0
    Vcx: float = 0.1
    Vcy: float = 0.1
    initial: dict[str, float] = field(default_factory=dict)      # plant x0, y0, phi0, ...
    perturbation: float = 0.0           # relative change of the plant's p_i (controller keeps nominal)
    perturbed: tuple[str, ...] = PARAMETERS
    fault: Fault = Fault()
    evaluation: Evaluation = Evaluation()
    plant: dict[str, Value] = field(default_factory=dict)        # raw overrides by FMU variable name
    controller: dict[str, Value] = field(default_factory=dict)
    source: str = "<built-in>"
    waypoints: tuple[Waypoint, ...] = ()
    position_tolerance: float = DEFAULT_POSITION_TOLERANCE      # arrival at a waypoint [m]
    yaw_tolerance_deg: float = DEFAULT_YAW_TOLERANCE_DEG
    current_changes: tuple[CurrentChange, ...] = ()
    sensor: Sensor | None = None
    record_every: int | None = None     # keep every k-th communication point (default: all)
    record_interval: float | None = None  # or one row per this many seconds (a multiple of the step)

    def record_steps(self, step: float) -> int:
        """Keep every k-th communication point: k for the step ``step``."""
        if self.record_every is not None:
            return self.record_every
        if self.record_interval is not None:
            return max(1, round(self.record_interval / step))
        return 1

    def supervisor(self) -> MissionSupervisor | None:
        """The master's supervisor for the mission and the current schedule (None: neither)."""
        if not self.waypoints and not self.current_changes:
            return None
        return MissionSupervisor(self.waypoints, self.current_changes, self.set_point, (self.Vcx, self.Vcy),
                                 self.position_tolerance, self.yaw_tolerance_deg)

    def with_overrides(self, origin: str = "command line", **kw: Any) -> "Scenario":
        """A copy with experiment values replaced (CLI --step/--stop/--exchange), re-validated.

        ``origin`` says where the new values come from, in the error message of a refused one.
        """
        kw = {k: v for k, v in kw.items() if v is not None}
        new = replace(self, **kw)
        _check_experiment(new, f"{self.source} ({origin})")
        return new

    def parameters(self, plant_nominal: dict[str, float]) -> dict[str, dict[str, Value]]:
        """Values to set before initialization, per instance (``plant``, ``controller``).

        ``plant_nominal`` holds the plant FMU's start values of the perturbed parameters; the
        plant gets ``nominal * (1 + perturbation)``, the controller keeps its own nominal values.
        """
        plant: dict[str, Value] = {"Vcx": self.Vcx, "Vcy": self.Vcy}
        for k, v in self.initial.items():
            plant[k] = v
        for p in self.perturbed:
            if self.perturbation:
                # 12 significant digits: 3300 rather than 3300.0000000000005, so that every
                # importer parsing the SSP's decimal text gets the very same double
                plant[p] = float(f"{plant_nominal[p] * (1.0 + self.perturbation):.12g}")
                if not math.isfinite(plant[p]):
                    raise ScenarioError(f"scenario {self.source}: [perturbation] relative = {self.perturbation:g} "
                                        f"makes {p} = {plant_nominal[p]:g} * (1 + {self.perturbation:g}) overflow")
        f = self.fault
        plant["fault_thruster"] = f.thruster if f.active else 0
        plant["fault_type"] = FAULT_TYPES[f.type] if f.active else 0
        plant["fault_time"] = f.time
        plant["fault_value"] = 0.0 if f.type == "dead" else f.value
        if f.type == "incipient":
            plant["fault_tau"] = f.tau
        if self.sensor is not None:
            plant.update(self.sensor.parameters())
        plant.update(self.plant)
        sup = self.supervisor()
        x_ref, y_ref, phi_ref = sup.set_point_at_start(self.start) if sup is not None else self.set_point
        controller: dict[str, Value] = {"x_ref": x_ref, "y_ref": y_ref,
                                        "phi_ref": phi_ref, "Vcx": self.Vcx, "Vcy": self.Vcy}
        if self.sensor is not None and (self.sensor.sigma_xydot or self.sensor.sigma_phidot_deg):
            # the controller is told the measured velocity's noise, as from the sensor's datasheet
            # (velocity aiding; [controller] sigma_vel1..3 override it, and run drops them for a
            # controller without velocity aiding: it then runs position-only)
            controller.update(velocity_noise(self.sensor))
        controller.update(self.controller)
        return {"plant": plant, "controller": controller}

    @property
    def set_point(self) -> tuple[float, float, float]:
        return (self.x_ref, self.y_ref, math.radians(self.phi_ref_deg))


VELOCITY_NOISE_PARAMETERS = ("sigma_vel1", "sigma_vel2", "sigma_vel3")


def velocity_noise(sensor: Sensor) -> dict[str, Value]:
    """The controller's sigma_vel1..3 for a [sensor] with velocity noise (rad/s for the yaw rate)."""
    return dict(zip(VELOCITY_NOISE_PARAMETERS,
                    (sensor.sigma_xydot, sensor.sigma_xydot, math.radians(sensor.sigma_phidot_deg))))


# ---------------------------------------------------------------------- schema
_Num = (int, float)
_SCHEMA: dict[str, dict[str, tuple]] = {
    "": {"name": (str,), "description": (str,)},
    "experiment": {"start": _Num, "stop": _Num, "step": _Num, "exchange": (str,), "record_every": (int,),
                   "record_interval": _Num},
    "set_point": {"x": _Num, "y": _Num, "phi_deg": _Num},
    "current": {"Vcx": _Num, "Vcy": _Num},
    "initial": {k: _Num for k in ("x0", "y0", "phi0", "x_dot0", "y_dot0", "phi_dot0")},
    "perturbation": {"relative": _Num, "parameters": (list,)},
    "fault": {"thruster": (int,), "type": (str,), "time": _Num, "value": _Num, "tau": _Num},
    "evaluation": {"settled_from": _Num, "recovered_by": _Num, "position_tolerance": _Num,
                   "yaw_tolerance_deg": _Num, "detection_deadline": _Num},
    "mission": {"position_tolerance": _Num, "yaw_tolerance_deg": _Num},
    "sensor": {"sigma_xy": _Num, "sigma_phi_deg": _Num, "bias_x": _Num, "bias_y": _Num, "bias_phi_deg": _Num,
               "seed": (int,), "period": _Num, "sigma_xydot": _Num, "sigma_phidot_deg": _Num, "bias_xdot": _Num,
               "bias_ydot": _Num, "bias_phidot_deg": _Num},
    "plant": {},        # free: FMU variable names, checked against the FMU when it is loaded
    "controller": {},
}
# arrays of tables: [[waypoint]], [[current_change]]
_ARRAYS: dict[str, dict[str, tuple]] = {
    "waypoint": {"x": _Num, "y": _Num, "phi_deg": _Num, "hold": _Num, "at": _Num},
    "current_change": {"time": _Num, "Vcx": _Num, "Vcy": _Num, "ramp": _Num},
}
_REQUIRED = {"waypoint": ("x", "y", "phi_deg"), "current_change": ("time", "Vcx", "Vcy")}
_FLOAT_MAX = 1.7976931348623157e308
_TYPE_WORD = {str: "a string", list: "a list", int: "an integer", float: "a number", bool: "true/false"}
_INT32 = 2**31


def _check_entry(key: str, value: Any, types: tuple, err: Any, where: str) -> None:
    """Type and finiteness of one value (a bool is no number here)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > _FLOAT_MAX:
        raise err(where, f"{key} is too large ({len(str(abs(value)))} digits; at most {_FLOAT_MAX:.4g})")
    ok = isinstance(value, types) and not (isinstance(value, bool) and bool not in types)
    if not ok:
        word = "a number" if types == _Num else _TYPE_WORD[types[0]]
        raise err(where, f"{key} must be {word}, not {type(value).__name__} {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise err(where, f"{key} must be finite, not {value}")


def default_scenario_path() -> Path:
    return Path(str(resources.files("cosim") / "data" / "paper.toml"))


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Read and validate a scenario file (default: the paper's)."""
    p = Path(path) if path is not None else default_scenario_path()
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"scenario {p}: cannot read: {exc.strerror}") from None
    return parse_scenario(text, str(p))


def parse_scenario(text: str, source: str = "<string>") -> Scenario:
    try:
        data = tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer of more than 4300 digits
        raise ScenarioError(f"scenario {source}: not valid TOML: {exc}") from None

    def err(where: str, msg: str) -> ScenarioError:
        return ScenarioError(f"scenario {source}: {where}{msg}")

    for key, value in data.items():
        if key in _SCHEMA and key:
            if not isinstance(value, dict):
                raise err("", f"[{key}] must be a table")
        elif key in _ARRAYS:
            if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
                raise err("", f"{key} must be an array of tables ([[{key}]] entries)")
        elif key not in _SCHEMA[""]:
            raise err("", f"unknown key {key!r} (known: {', '.join(k for k in _SCHEMA if k)}, "
                          f"{', '.join(f'[[{k}]]' for k in _ARRAYS)}, name, description)")
    arrays: dict[str, list[dict[str, Any]]] = {k: data.get(k, []) for k in _ARRAYS}
    for aname, entries in arrays.items():
        for i, entry in enumerate(entries):
            where = f"[[{aname}]] #{i + 1} "
            for key, value in entry.items():
                if key not in _ARRAYS[aname]:
                    raise err(where, f"unknown key {key!r} (known: {', '.join(_ARRAYS[aname])})")
                _check_entry(key, value, _ARRAYS[aname][key], err, where)
            for key in _REQUIRED[aname]:
                if key not in entry:
                    raise err(where, f"{key} is missing")
    tables: dict[str, dict[str, Any]] = {"": {k: v for k, v in data.items() if k in _SCHEMA[""]}}
    for tname, schema in _SCHEMA.items():
        if not tname:
            continue
        tables[tname] = data.get(tname, {})
    for tname, table in tables.items():
        schema = _SCHEMA[tname]
        where = f"[{tname}] " if tname else ""
        for key, value in table.items():
            if isinstance(value, int) and not isinstance(value, bool) and abs(value) > _FLOAT_MAX:
                # TOML integers are unbounded in tomllib; float() of this one would raise OverflowError
                raise err(where, f"{key} is too large ({len(str(abs(value)))} digits; at most {_FLOAT_MAX:.4g})")
            if tname in ("plant", "controller"):
                if not isinstance(value, (bool, int, float)):
                    raise err(where, f"{key} must be a number or true/false, not {type(value).__name__}")
                if isinstance(value, float) and not math.isfinite(value):
                    raise err(where, f"{key} must be finite, not {value}")
                continue
            if key not in schema:
                raise err(where, f"unknown key {key!r} (known: {', '.join(schema)})")
            _check_entry(key, value, schema[key], err, where)

    exp, sp, cur, ini = tables["experiment"], tables["set_point"], tables["current"], tables["initial"]
    pert, flt, ev = tables["perturbation"], tables["fault"], tables["evaluation"]
    mis, sen = tables["mission"], tables["sensor"]
    waypoints = tuple(Waypoint(float(w["x"]), float(w["y"]), float(w["phi_deg"]),
                               hold=float(w["hold"]) if "hold" in w else None,
                               at=float(w["at"]) if "at" in w else None) for w in arrays["waypoint"])
    changes = tuple(CurrentChange(float(c["time"]), float(c["Vcx"]), float(c["Vcy"]), float(c.get("ramp", 0.0)))
                    for c in arrays["current_change"])
    sensor = None
    if "sensor" in data:
        sensor = Sensor(**{k: (int(v) if k == "seed" else float(v)) for k, v in sen.items()})
    perturbed = pert.get("parameters", list(PARAMETERS))
    for p in perturbed:
        if p not in PARAMETERS:
            raise err("[perturbation] ", f"parameters: {p!r} is not one of p1..p9")
    ftype = flt.get("type", "stuck" if flt else "none")
    if ftype not in FAULT_TYPES:
        raise err("[fault] ", f"type must be one of {', '.join(FAULT_TYPES)}, not {ftype!r}")
    fault = Fault(thruster=int(flt.get("thruster", 0 if ftype == "none" else 2)), type=ftype,
                  time=float(flt.get("time", 70.0)), value=float(flt.get("value", 0.0)),
                  tau=float(flt.get("tau", 1.0)))
    sc = Scenario(
        name=str(tables[""].get("name", Path(source).stem)),
        description=str(tables[""].get("description", "")),
        start=float(exp.get("start", 0.0)), stop=float(exp.get("stop", 150.0)),
        step=float(exp["step"]) if "step" in exp else None,
        exchange=str(exp.get("exchange", "gauss-seidel")),
        x_ref=float(sp.get("x", 1.0)), y_ref=float(sp.get("y", 1.0)), phi_ref_deg=float(sp.get("phi_deg", 30.0)),
        Vcx=float(cur.get("Vcx", 0.1)), Vcy=float(cur.get("Vcy", 0.1)),
        initial={k: float(v) for k, v in ini.items()},
        perturbation=float(pert.get("relative", 0.0)), perturbed=tuple(perturbed),
        fault=fault, evaluation=Evaluation(**{k: float(v) for k, v in ev.items()}),
        plant=dict(tables["plant"]), controller=dict(tables["controller"]), source=source,
        waypoints=waypoints, current_changes=changes, sensor=sensor,
        position_tolerance=float(mis.get("position_tolerance", DEFAULT_POSITION_TOLERANCE)),
        yaw_tolerance_deg=float(mis.get("yaw_tolerance_deg", DEFAULT_YAW_TOLERANCE_DEG)),
        record_every=int(exp["record_every"]) if "record_every" in exp else None,
        record_interval=float(exp["record_interval"]) if "record_interval" in exp else None)
    if "mission" in data and not waypoints:
        raise err("[mission] ", "needs [[waypoint]] entries")
    _check_values(sc, source)
    return sc


def _check_experiment(sc: Scenario, source: str) -> None:
    """Start, stop and step give a time grid the master can allocate and the FMUs can resolve."""
    def bad(msg: str) -> ScenarioError:
        return ScenarioError(f"scenario {source}: [experiment] {msg}")
    if sc.exchange not in EXCHANGES:
        raise bad(f"exchange must be one of {', '.join(EXCHANGES)}, not {sc.exchange!r}")
    for key in ("start", "stop", "step"):  # parse_scenario refuses these; with_overrides/replace may not
        v = getattr(sc, key)
        if v is not None and not math.isfinite(v):
            raise bad(f"{key} must be finite, not {v}")
    if sc.step is not None and not sc.step > 0:
        raise bad(f"step must be > 0 s, not {sc.step:g}")
    if not sc.stop > sc.start:
        raise bad(f"stop ({sc.stop:g} s) must be after start ({sc.start:g} s)")
    horizon = sc.stop - sc.start
    if not math.isfinite(horizon):
        raise bad(f"stop - start = {sc.stop:g} - ({sc.start:g}) s is not a finite number")
    if sc.record_every is not None and sc.record_interval is not None:
        raise bad("give record_every or record_interval, not both")
    if sc.record_every is not None and not 1 <= sc.record_every < _INT32:
        raise bad(f"record_every must be a whole number of steps >= 1, not {sc.record_every}")
    if sc.record_interval is not None and not (math.isfinite(sc.record_interval) and sc.record_interval > 0):
        raise bad(f"record_interval must be > 0 s, not {sc.record_interval:g}")
    if sc.step is None:
        return  # the FMU's step is known once it is loaded: run and validate check again with it
    if sc.step > horizon * (1 + 1e-9):
        raise bad(f"step ({sc.step:g} s) is longer than stop - start ({horizon:g} s)")
    if sc.record_interval is not None:
        k = sc.record_interval / sc.step
        if k < 1 - 1e-9 or abs(k - round(k)) > 1e-9 * max(1.0, k):
            raise bad(f"record_interval ({sc.record_interval:g} s) must be a whole number >= 1 of steps of "
                      f"{sc.step:g} s")
    n = horizon / sc.step
    every = sc.record_steps(sc.step)
    rows = n / every if math.isfinite(n) else n
    if not math.isfinite(rows) or rows > MAX_RECORDED_ROWS * (1 + 1e-9):
        def big(v: float) -> str:
            return (f"{v:.0f}" if v < 1e12 else f"{v:.3g}") if math.isfinite(v) else f"more than {_FLOAT_MAX:.2g}"
        kept = "" if every == 1 else f", {big(rows)} rows kept at every {every}th"
        raise bad(f"stop - start = {horizon:.10g} s needs {big(n)} steps of {sc.step:g} s{kept}; the limit is "
                  f"{MAX_RECORDED_ROWS} recorded rows (each is kept in memory and written to results.csv): "
                  f"set [experiment] record_every or record_interval (rov-cosim run --record-every)")
    if max(abs(sc.start), abs(sc.stop)) / sc.step > MAX_TIME_TO_STEP:
        raise bad(f"step ({sc.step:g} s) is too small to be resolved at t = {max(abs(sc.start), abs(sc.stop)):g} s "
                  f"(|t|/step must stay below {MAX_TIME_TO_STEP:g} in double precision)")
    if abs(n - round(n)) > 1e-9 * max(1.0, n):
        raise bad(f"stop - start = {horizon:g} s is not a whole number of steps of {sc.step:g} s")


def _check_values(sc: Scenario, source: str) -> None:
    def bad(msg: str) -> ScenarioError:
        return ScenarioError(f"scenario {source}: {msg}")
    _check_experiment(sc, source)
    f = sc.fault
    if not 0 <= f.thruster <= 4:
        raise bad(f"[fault] thruster must be 0 (none) or 1..4, not {f.thruster}")
    if f.type != "none" and f.thruster == 0:
        raise bad(f"[fault] type {f.type!r} needs a thruster 1..4")
    if f.active and not sc.start <= f.time:
        raise bad(f"[fault] time ({f.time:g} s) is before the start ({sc.start:g} s)")
    if f.type == "incipient" and not f.tau > 0:
        raise bad(f"[fault] tau must be > 0 s for an incipient fault, not {f.tau:g}")
    if f.type == "dead" and f.value != 0.0:
        raise bad("[fault] a dead thruster has value 0; use type = \"stuck\" for another value")
    if not sc.perturbation > -1.0:
        raise bad(f"[perturbation] relative must be > -1 (parameters stay positive), not {sc.perturbation:g}")
    ev = sc.evaluation
    if ev.position_tolerance <= 0 or ev.yaw_tolerance_deg <= 0 or ev.detection_deadline <= 0:
        raise bad("[evaluation] tolerances and the detection deadline must be > 0")
    _check_mission(sc, bad)
    _check_schedule(sc, bad)
    if sc.sensor is not None:
        _check_sensor(sc.sensor, bad)


def _check_mission(sc: Scenario, bad: Any) -> None:
    if not sc.position_tolerance > 0 or not sc.yaw_tolerance_deg > 0:
        raise bad(f"[mission] position_tolerance and yaw_tolerance_deg must be > 0, not "
                  f"{sc.position_tolerance:g} m / {sc.yaw_tolerance_deg:g} deg")
    last_at = None
    for i, w in enumerate(sc.waypoints):
        where = f"[[waypoint]] #{i + 1}"
        if (w.hold is None) == (w.at is None):
            raise bad(f"{where} needs either hold (s after arrival) or at (absolute time), "
                      f"{'not both' if w.hold is not None else 'one of them'}")
        if w.hold is not None and not w.hold >= 0:
            raise bad(f"{where} hold must be >= 0 s, not {w.hold:g}")
        if w.at is not None:
            if not sc.start <= w.at < sc.stop:
                raise bad(f"{where} at = {w.at:g} s must lie in [start, stop) = [{sc.start:g}, {sc.stop:g}) s")
            if last_at is not None and not w.at > last_at:
                raise bad(f"{where} at = {w.at:g} s must come after the previous waypoint's at = {last_at:g} s")
            last_at = w.at


def _check_schedule(sc: Scenario, bad: Any) -> None:
    prev_end = None
    for i, c in enumerate(sc.current_changes):
        where = f"[[current_change]] #{i + 1}"
        if not sc.start <= c.time < sc.stop:
            raise bad(f"{where} time = {c.time:g} s must lie in [start, stop) = [{sc.start:g}, {sc.stop:g}) s")
        if not c.ramp >= 0:
            raise bad(f"{where} ramp must be >= 0 s (0: a step), not {c.ramp:g}")
        if prev_end is not None and c.time < prev_end:
            raise bad(f"{where} time = {c.time:g} s is before the previous change ends ({prev_end:g} s): "
                      f"list changes in time order, without overlapping ramps")
        prev_end = c.time + c.ramp


def _check_sensor(s: Sensor, bad: Any) -> None:
    for key in ("sigma_xy", "sigma_phi_deg", "sigma_xydot", "sigma_phidot_deg"):
        if not getattr(s, key) >= 0:
            raise bad(f"[sensor] {key} must be >= 0, not {getattr(s, key):g}")
    if not s.period > 0:
        raise bad(f"[sensor] period must be > 0 s, not {s.period:g}")
    if not 0 <= s.seed < _INT32:
        raise bad(f"[sensor] seed must be a whole number in 0..{_INT32 - 1}, not {s.seed}")
