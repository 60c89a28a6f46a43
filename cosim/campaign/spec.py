"""Fault campaigns: the campaign file (TOML), its validation, and the per-run draws.

A campaign is a Monte Carlo over thruster faults (thruster 1-4; stuck, dead or incipient; magnitude
and sign; fault time), plant parameter errors (each of p1..p9 off its nominal value by up to a
fraction), sea current (magnitude and direction), with every ``fault_free_every``-th run fault-free
(false-alarm statistics).  Every run's draw depends only on ``(seed, run index)``, so a run can be
repeated alone, on any machine, in any order, and a campaign can be extended by raising ``runs``
without changing the runs already done.

A campaign with ``[[family]]`` tables is a campaign of *families* instead: station keeping
(``station``), waypoint missions (``waypoints``), current steps (``current-step``) and ramps
(``current-ramp``), each with its number of runs and its share of fault-free runs, drawing the
conditions of ``[conditions]`` (overridable per family): the communication step and the sensor
noise level from lists (a level is ``[sigma_xy m, sigma_phi deg]``, or with the velocity channels of
the plant's DVL-aided INS ``[sigma_xy, sigma_phi, sigma_xydot m/s, sigma_phidot deg/s]``), the initial current, the current change (a step of up to
``current_step`` to a current of at most ``current_max``), the waypoints (``waypoints`` of them
within ``radius`` of the origin, random yaw, a hold after each), and the fault time over the whole
run (``fault_time``, from 1 s, also during moves). The families' runs are interleaved, so the first
N runs of a campaign cover every family in proportion (``--runs N``).

The file is validated before anything runs: an unknown key, a wrong type or an impossible value is
a :class:`CampaignError` with one line naming the file, the key and what is wrong.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScenarioError
from ..mission import CurrentChange, Waypoint

__all__ = ["CampaignError", "CampaignSpec", "FaultSpace", "RunDraw", "Conditions", "Family", "load_campaign",
           "parse_campaign", "draw_run", "NOMINAL", "FAULT_KINDS", "FAMILY_KINDS", "SHIPPED_CAMPAIGN",
           "DESIGN_CAMPAIGN", "REALISTIC_CAMPAIGN", "SHIPPED_CAMPAIGNS"]

SHIPPED_CAMPAIGN = Path(__file__).parent.parent / "data" / "campaign.toml"
DESIGN_CAMPAIGN = Path(__file__).parent.parent / "data" / "campaign-design.toml"
REALISTIC_CAMPAIGN = Path(__file__).parent.parent / "data" / "campaign-realistic.toml"
DVL_CAMPAIGN = Path(__file__).parent.parent / "data" / "campaign-dvl.toml"
#: names the campaign command accepts for FILE
SHIPPED_CAMPAIGNS = {"shipped": SHIPPED_CAMPAIGN, "design": DESIGN_CAMPAIGN, "realistic": REALISTIC_CAMPAIGN,
                     "dvl": DVL_CAMPAIGN}
FAMILY_KINDS = ("station", "waypoints", "current-step", "current-ramp")

#: DESIGN.md section 3, "derived, not from the paper": the controller keeps these, the plant's
#: "true" values are drawn around them.
NOMINAL: dict[str, float] = {"p1": 3000.0, "p2": 807.0, "p3": 1345.0, "p4": 10.8, "p5": 923.0,
                             "p6": 1000.0, "p7": 738.0, "p8": 336.0, "p9": 50.0}

#: Campaign fault kinds and the plant's fault_type (DESIGN.md section 4): a dead thruster is a
#: stuck one at 0 N.
FAULT_KINDS: dict[str, int] = {"stuck": 1, "dead": 1, "incipient": 2}


class CampaignError(ScenarioError):
    """The campaign file is invalid; the message is one line naming the file and the key."""


@dataclass(frozen=True)
class FaultSpace:
    """What faulty runs draw from."""

    thrusters: tuple[int, ...] = (1, 2, 3, 4)
    kinds: dict[str, float] = field(default_factory=lambda: {"stuck": 0.4, "dead": 0.2,
                                                             "incipient": 0.4})
    magnitude: tuple[float, float] = (500.0, 2500.0)  # |T-bar| [N], stuck and incipient
    sign: str = "both"                                 # "positive", "negative", "both"
    time: tuple[float, float] = (40.0, 90.0)           # fault time window [s]
    tau: tuple[float, float] = (2.0, 20.0)             # incipient time constant theta_j [s]
    stuck_magnitudes: tuple[float, ...] = ()           # listed |T-bar| of stuck faults (else: magnitude)
    incipient_magnitudes: tuple[float, ...] = ()       # listed |T-bar| of incipient faults


@dataclass(frozen=True)
class Conditions:
    """What the runs of a family draw (``[conditions]``, overridden per ``[[family]]``)."""

    horizon: float = 120.0
    settle: float = 40.0                                   # station-keeping error measured from here [s]
    step: tuple[float, ...] = (0.01,)                      # communication steps to draw from [s]
    # (sigma_xy [m], sigma_phi [deg]) or (sigma_xy, sigma_phi, sigma_xydot [m/s], sigma_phidot [deg/s]) to
    # draw from; a level of two numbers has no velocity noise (kept as two: the fingerprint stays)
    noise: tuple[tuple[float, ...], ...] = ((0.0, 0.0),)
    sensor_period: float = 0.01                            # [s]
    current: tuple[float, float] = (0.0, 0.3)              # |Vc| at the start [m/s]
    current_max: float = 0.3                               # |Vc| after a change [m/s]
    current_step: tuple[float, float] = (0.1, 0.3)         # |change of Vc| [m/s]
    change_time: tuple[float, float] = (20.0, 60.0)        # [s]
    ramp: tuple[float, float] = (5.0, 20.0)                # ramp duration [s] (current-ramp)
    waypoints: tuple[int, int] = (2, 4)                    # number of waypoints
    radius: float = 3.0                                    # waypoints within [-radius, radius]^2 [m]
    hold: tuple[float, float] = (5.0, 15.0)                # hold after arrival [s]
    yaw: tuple[float, float] = (-180.0, 180.0)             # waypoint yaw [deg]
    fault_time: tuple[float, float] | None = None          # None: [1, horizon - 15] s
    record_interval: float = 0.01                          # recorded rows [s] (every step if longer)
    position_tolerance: float = 0.1                        # waypoint arrival [m]
    yaw_tolerance_deg: float = 3.0

    @property
    def fault_window(self) -> tuple[float, float]:
        return self.fault_time if self.fault_time is not None else (1.0, self.horizon - 15.0)


@dataclass(frozen=True)
class Family:
    name: str
    kind: str                                  # one of FAMILY_KINDS
    runs: int
    fault_free_fraction: float                 # share of fault-free runs, evenly spread
    conditions: Conditions

    def fault_free(self, k: int) -> bool:
        """Run k of the family: fault-free for k = 0 and then evenly (ceil of the running share)."""
        f = self.fault_free_fraction
        return math.ceil((k + 1) * f - 1e-9) > math.ceil(k * f - 1e-9)


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign file."""

    name: str
    seed: int
    runs: int
    fault_free_every: int                    # run i is fault-free when i % fault_free_every == 0
    step: float                              # communication step [s]
    horizon: float                           # stop time [s]
    set_point: tuple[float, float, float]    # x [m], y [m], phi [rad]
    faults: FaultSpace
    perturbation: float                      # relative half-width for p1..p9
    current_magnitude: tuple[float, float]   # |Vc| [m/s]
    current_direction: tuple[float, float]   # direction of Vc [rad], from the x axis
    controller_knows_current: bool           # controller's Vcx, Vcy := the drawn current
    settle: float                            # deviation of fault-free runs measured from here [s]
    plant: Path | None = None                # FMU paths; None: the built ones (build/)
    controller: Path | None = None
    source: str = "<campaign>"
    families: tuple[Family, ...] = ()        # a campaign of families (see the module text)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        for k in ("plant", "controller"):
            d[k] = None if d[k] is None else str(d[k])
        return d

    def fingerprint(self) -> str:
        """Hash of everything that decides the runs' draws and results (not of ``runs``: a
        campaign may be extended and resumed)."""
        d = self.to_json()
        d.pop("runs")
        d.pop("source")
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]

    def fault_free(self, index: int) -> bool:
        if self.families:
            f, k = self.family_of(index)
            return self.families[f].fault_free(k)
        return index % self.fault_free_every == 0

    def family_of(self, index: int) -> tuple[int, int]:
        """(family number, run number within the family) of run ``index``: the families' runs
        interleaved in proportion; past their total the pattern repeats."""
        seq = _sequence(tuple(f.runs for f in self.families))
        total = len(seq)
        f, k = seq[index % total]
        return f, k + (index // total) * self.families[f].runs


def _sequence(counts: tuple[int, ...]) -> list[tuple[int, int]]:
    keys = sorted(((k + 0.5) / n, f, k) for f, n in enumerate(counts) for k in range(n))
    return [(f, k) for _, f, k in keys]


@dataclass(frozen=True)
class RunDraw:
    """One run's parameters, a pure function of (seed, index)."""

    index: int
    fault_kind: str            # "none", "stuck", "dead", "incipient"
    fault_thruster: int        # 0 = none
    fault_type: int            # plant fault_type
    fault_time: float
    fault_value: float         # T-bar [N]
    fault_tau: float
    current_speed: float
    current_direction: float   # rad
    plant_parameters: dict[str, float]
    # runs of a family campaign (the defaults are an old-style run's)
    family: str | None = None
    kind: str = "station"
    step: float | None = None              # None: the campaign's step
    horizon: float | None = None
    sigma_xy: float = 0.0                  # m
    sigma_phi_deg: float = 0.0
    sensor_seed: int = 0
    sigma_xydot: float = 0.0               # m/s, on the measured x_dot and y_dot
    sigma_phidot_deg: float = 0.0          # deg/s
    set_point: tuple[float, float, float] | None = None   # station set point (None: the campaign's)
    waypoints: tuple[Waypoint, ...] = ()
    changes: tuple[CurrentChange, ...] = ()

    @property
    def Vcx(self) -> float:  # noqa: N802 - the FMU's name
        return self.current_speed * math.cos(self.current_direction)

    @property
    def Vcy(self) -> float:  # noqa: N802
        return self.current_speed * math.sin(self.current_direction)


# ----------------------------------------------------------------------------- validation

_SCHEMA: dict[str, dict[str, tuple[type | tuple[type, ...], bool]]] = {
    # section -> key -> (type, required)
    "campaign": {"name": (str, False), "seed": (int, True), "runs": (int, True),
                 "fault_free_every": (int, False)},
    "simulation": {"step": ((int, float), False), "horizon": ((int, float), False),
                   "set_point": (list, False), "plant": (str, False), "controller": (str, False)},
    "fault": {"thrusters": (list, False), "kinds": (dict, False), "magnitude": (list, False),
              "sign": (str, False), "time": (list, False), "tau": (list, False),
              "stuck_magnitudes": (list, False), "incipient_magnitudes": (list, False)},
    "parameters": {"perturbation": ((int, float), False)},
    "current": {"magnitude": (list, False), "direction": (list, False),
                "controller_knows_current": (bool, False)},
    "evaluation": {"settle": ((int, float), False)},
    "conditions": {},   # checked by _conditions
    "family": {},       # an array of tables, checked by _families
}
_NUM = (int, float)
_CONDITION_KEYS: dict[str, Any] = {
    "horizon": _NUM, "settle": _NUM, "step": (list, int, float), "noise": (list,), "sensor_period": _NUM,
    "current": (list,), "current_max": _NUM, "current_step": (list,), "change_time": (list,), "ramp": (list,),
    "waypoints": (list,), "radius": _NUM, "hold": (list,), "yaw": (list,), "fault_time": (list,),
    "record_interval": _NUM, "position_tolerance": _NUM, "yaw_tolerance_deg": _NUM,
}
_FAMILY_KEYS = {"name": (str,), "kind": (str,), "runs": (int,), "fault_free_fraction": _NUM}


def _type_name(t: type | tuple[type, ...]) -> str:
    names = {int: "integer", float: "number", str: "string", list: "array", dict: "table",
             bool: "boolean"}
    if isinstance(t, tuple):
        return "number" if set(t) == {int, float} else " or ".join(names[x] for x in t)
    return names[t]


class _Checker:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, what: str) -> CampaignError:
        return CampaignError(f"{self.source}: {key}: {what}")

    def values(self, key: str, value: Any, lo: float, positive: bool = False) -> tuple[float, ...]:
        """A non-empty list of finite numbers >= lo (> 0 with ``positive``)."""
        if (not isinstance(value, list) or not value
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            raise self.fail(key, f"expected a list of numbers, got {value!r}")
        out = tuple(float(v) for v in value)
        if not all(math.isfinite(v) and v >= lo and (v > 0 or not positive) for v in out):
            raise self.fail(key, f"values must be finite and {'> 0' if positive else f'>= {lo:g}'}, got {value!r}")
        return out

    def interval(self, key: str, value: Any, lo: float, hi: float | None = None,
                 allow_equal: bool = True, ordered: bool = True) -> tuple[float, float]:
        if (not isinstance(value, list) or len(value) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            raise self.fail(key, f"expected [min, max] (two numbers), got {value!r}")
        a, b = float(value[0]), float(value[1])
        if not (math.isfinite(a) and math.isfinite(b)):
            raise self.fail(key, f"bounds must be finite, got {value!r}")
        if ordered and (a > b or (not allow_equal and a == b)):
            raise self.fail(key, f"min {a:g} is above max {b:g}")
        if not ordered:
            if min(a, b) < lo:
                raise self.fail(key, f"values must be >= {lo:g}, got {value!r}")
            return a, b
        if a < lo or (hi is not None and b > hi):
            span = f"[{lo:g}, {hi:g}]" if hi is not None else f">= {lo:g}"
            raise self.fail(key, f"bounds must lie in {span}, got {value!r}")
        return a, b


def _noise_level(chk: _Checker, key: str, value: list[Any]) -> tuple[float, ...]:
    """[sigma_xy, sigma_phi_deg], or with the velocity channels [.., sigma_xydot, sigma_phidot_deg]."""
    if len(value) == 4:
        return chk.values(key, value, 0.0)
    if len(value) != 2:
        raise chk.fail(key, f"a noise level is [sigma_xy m, sigma_phi deg] or [sigma_xy m, sigma_phi deg, "
                            f"sigma_xydot m/s, sigma_phidot deg/s], got {value!r}")
    return chk.interval(key, value, 0.0, allow_equal=True, ordered=False)


def parse_campaign(data: dict[str, Any], source: str = "<campaign>") -> CampaignSpec:
    """Validates a parsed campaign TOML document; raises :class:`CampaignError`."""
    chk = _Checker(source)
    for section, body in data.items():
        if section not in _SCHEMA:
            raise chk.fail(section, f"unknown section (known: {', '.join(_SCHEMA)})")
        if section == "family":
            if not isinstance(body, list) or not body or not all(isinstance(b, dict) for b in body):
                raise chk.fail(section, "must be an array of tables ([[family]] entries)")
            continue
        if not isinstance(body, dict):
            raise chk.fail(section, "must be a table ([section])")
        if section == "conditions":
            continue
        for key, value in body.items():
            if key not in _SCHEMA[section]:
                known = ", ".join(_SCHEMA[section])
                raise chk.fail(f"{section}.{key}", f"unknown key (known: {known})")
            typ, _ = _SCHEMA[section][key]
            types = typ if isinstance(typ, tuple) else (typ,)
            if isinstance(value, bool) and bool not in types or not isinstance(value, types):
                raise chk.fail(f"{section}.{key}",
                               f"expected {_type_name(typ)}, got {type(value).__name__} {value!r}")
    has_families = "family" in data
    for section, keys in _SCHEMA.items():
        for key, (_, required) in keys.items():
            if required and key not in data.get(section, {}) and not (has_families and key == "runs"):
                raise chk.fail(f"{section}.{key}", "missing (required)")
    if "conditions" in data and not has_families:
        raise chk.fail("conditions", "needs [[family]] entries")

    c = data.get("campaign", {})
    sim = data.get("simulation", {})
    flt = data.get("fault", {})
    par = data.get("parameters", {})
    cur = data.get("current", {})
    ev = data.get("evaluation", {})

    seed = c["seed"]
    if seed < 0:
        raise chk.fail("campaign.seed", f"must be >= 0, got {seed}")
    runs = c.get("runs", 1)
    if runs < 1:
        raise chk.fail("campaign.runs", f"must be >= 1, got {runs}")
    every = c.get("fault_free_every", 5)
    if every < 1:
        raise chk.fail("campaign.fault_free_every", f"must be >= 1, got {every}")

    step = float(sim.get("step", 0.01))
    horizon = float(sim.get("horizon", 120.0))
    if not (math.isfinite(step) and step > 0):
        raise chk.fail("simulation.step", f"must be a positive number of seconds, got {step:g}")
    if not (math.isfinite(horizon) and horizon > step):
        raise chk.fail("simulation.horizon", f"must exceed the step ({step:g} s), got {horizon:g}")
    n = horizon / step
    if abs(n - round(n)) > 1e-9 * max(1.0, n):
        raise chk.fail("simulation.horizon", f"{horizon:g} s is not a whole number of {step:g} s steps")
    sp = sim.get("set_point", [1.0, 1.0, 30.0])
    if (not isinstance(sp, list) or len(sp) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in sp)):
        raise chk.fail("simulation.set_point", f"expected [x m, y m, phi deg], got {sp!r}")
    set_point = (float(sp[0]), float(sp[1]), math.radians(float(sp[2])))

    thrusters = flt.get("thrusters", [1, 2, 3, 4])
    if (not thrusters or not all(isinstance(j, int) and not isinstance(j, bool) for j in thrusters)
            or not set(thrusters) <= {1, 2, 3, 4} or len(set(thrusters)) != len(thrusters)):
        raise chk.fail("fault.thrusters", f"expected distinct thrusters out of 1..4, got {thrusters!r}")
    kinds = flt.get("kinds", {"stuck": 0.4, "dead": 0.2, "incipient": 0.4})
    for k, w in kinds.items():
        if k not in FAULT_KINDS:
            raise chk.fail(f"fault.kinds.{k}", f"unknown fault kind (known: {', '.join(FAULT_KINDS)})")
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not (w >= 0 and math.isfinite(w)):
            raise chk.fail(f"fault.kinds.{k}", f"weight must be a number >= 0, got {w!r}")
    if not kinds or sum(kinds.values()) <= 0:
        raise chk.fail("fault.kinds", "needs at least one kind with a positive weight")
    magnitude = chk.interval("fault.magnitude", flt.get("magnitude", [500.0, 2500.0]), 0.0)
    sign = flt.get("sign", "both")
    if sign not in ("positive", "negative", "both"):
        raise chk.fail("fault.sign", f"expected \"positive\", \"negative\" or \"both\", got {sign!r}")
    ftime = chk.interval("fault.time", flt.get("time", [40.0, 90.0]), 0.0)
    if ftime[1] >= horizon and not has_families:
        raise chk.fail("fault.time", f"latest fault time {ftime[1]:g} s is not before the horizon "
                       f"{horizon:g} s")
    tau = chk.interval("fault.tau", flt.get("tau", [2.0, 20.0]), 0.0)
    if tau[0] <= 0:
        raise chk.fail("fault.tau", f"time constants must be > 0, got {flt.get('tau')!r}")
    listed = {k: chk.values(f"fault.{k}", flt[k], 0.0) for k in ("stuck_magnitudes", "incipient_magnitudes")
              if k in flt}

    pert = float(par.get("perturbation", 0.10))
    if not (0.0 <= pert < 1.0):
        raise chk.fail("parameters.perturbation", f"must be in [0, 1) (a fraction), got {pert:g}")

    cmag = chk.interval("current.magnitude", cur.get("magnitude", [0.0, 0.2]), 0.0, 5.0)
    cdir_deg = chk.interval("current.direction", cur.get("direction", [0.0, 360.0]), -360.0, 720.0)
    knows = cur.get("controller_knows_current", True)

    settle = float(ev.get("settle", 40.0 if not has_families else min(40.0, horizon / 2)))
    if not (0.0 <= settle < horizon):
        raise chk.fail("evaluation.settle", f"must be in [0, horizon), got {settle:g}")
    families: tuple[Family, ...] = ()
    if has_families:
        base_cond = Conditions(horizon=horizon, settle=settle, step=(step,))
        base_cond = _conditions(chk, "conditions", data.get("conditions", {}), base_cond)
        families = _families(chk, data["family"], base_cond)
        runs = c.get("runs", sum(f.runs for f in families))
        if runs < 1:
            raise chk.fail("campaign.runs", f"must be >= 1, got {runs}")

    base = Path(source).parent if source and not source.startswith("<") else Path.cwd()

    def fmu(key: str) -> Path | None:
        v = sim.get(key)
        if v is None:
            return None
        p = Path(v)
        return p if p.is_absolute() else (base / p).resolve()

    return CampaignSpec(
        name=c.get("name", Path(source).stem if not source.startswith("<") else "campaign"),
        seed=seed, runs=runs, fault_free_every=every, step=step, horizon=horizon,
        set_point=set_point,
        faults=FaultSpace(tuple(thrusters), dict(kinds), magnitude, sign, ftime, tau,
                          listed.get("stuck_magnitudes", ()), listed.get("incipient_magnitudes", ())),
        perturbation=pert, current_magnitude=cmag,
        current_direction=(math.radians(cdir_deg[0]), math.radians(cdir_deg[1])),
        controller_knows_current=knows, settle=settle,
        plant=fmu("plant"), controller=fmu("controller"), source=source, families=families)


def _conditions(chk: "_Checker", where: str, table: dict[str, Any], base: Conditions) -> Conditions:
    """``base`` with the keys of ``table`` (a [conditions] or [[family]] table) replaced, checked."""
    kw: dict[str, Any] = {}
    for key, value in table.items():
        if key in _FAMILY_KEYS and where != "conditions":
            continue
        if key not in _CONDITION_KEYS:
            known = ", ".join(list(_CONDITION_KEYS) + (list(_FAMILY_KEYS) if where != "conditions" else []))
            raise chk.fail(f"{where}.{key}", f"unknown key (known: {known})")
        types = _CONDITION_KEYS[key]
        if isinstance(value, bool) or not isinstance(value, types):
            raise chk.fail(f"{where}.{key}", f"expected {_type_name(types if len(types) > 1 else types[0])}, "
                           f"got {type(value).__name__} {value!r}")
        k = f"{where}.{key}"
        if key == "step":
            kw[key] = chk.values(k, value if isinstance(value, list) else [value], 0.0, positive=True)
        elif key == "noise":
            if not value or not all(isinstance(v, list) for v in value):
                raise chk.fail(k, f"expected a list of [sigma_xy m, sigma_phi deg] pairs (or [sigma_xy, sigma_phi, "
                               f"sigma_xydot m/s, sigma_phidot deg/s]), got {value!r}")
            kw[key] = tuple(_noise_level(chk, k, v) for v in value)
        elif key in ("current", "current_step", "change_time", "ramp", "hold", "fault_time"):
            kw[key] = chk.interval(k, value, 0.0)
        elif key == "yaw":
            kw[key] = chk.interval(k, value, -720.0, 720.0)
        elif key == "waypoints":
            lo, hi = chk.interval(k, value, 1.0, 1000.0)
            if lo != int(lo) or hi != int(hi):
                raise chk.fail(k, f"expected [min, max] whole numbers of waypoints, got {value!r}")
            kw[key] = (int(lo), int(hi))
        else:
            v = float(value)
            if not (math.isfinite(v) and (v > 0 or (key == "settle" and v >= 0))):
                raise chk.fail(k, f"must be a {'number >= 0' if key == 'settle' else 'positive number'}, got {value!r}")
            kw[key] = v
    cond = replace(base, **kw)
    for h in cond.step:
        n = cond.horizon / h
        if abs(n - round(n)) > 1e-9 * max(1.0, n) or n < 1:
            raise chk.fail(f"{where}.horizon", f"{cond.horizon:g} s is not a whole number of {h:g} s steps")
    if not cond.settle < cond.horizon:
        raise chk.fail(f"{where}.settle", f"must be before the horizon ({cond.horizon:g} s), got {cond.settle:g}")
    lo, hi = cond.fault_window
    if not (0.0 <= lo <= hi < cond.horizon):
        raise chk.fail(f"{where}.fault_time", f"the fault window [{lo:g}, {hi:g}] s must lie in [0, horizon = "
                       f"{cond.horizon:g} s)")
    if cond.current[1] > cond.current_max:
        raise chk.fail(f"{where}.current", f"initial currents up to {cond.current[1]:g} m/s exceed current_max "
                       f"= {cond.current_max:g} m/s")
    if cond.current_step[0] > cond.current[1] + cond.current_max:
        raise chk.fail(f"{where}.current_step", f"a change of {cond.current_step[0]:g} m/s cannot end within "
                       f"current_max = {cond.current_max:g} m/s")
    return cond


def _families(chk: "_Checker", entries: list[dict[str, Any]], base: Conditions) -> tuple[Family, ...]:
    out: list[Family] = []
    names: set[str] = set()
    for i, entry in enumerate(entries):
        where = f"family[{i}]"
        for key, types in _FAMILY_KEYS.items():
            if key in entry and (isinstance(entry[key], bool) or not isinstance(entry[key], types)):
                raise chk.fail(f"{where}.{key}", f"expected {_type_name(types if len(types) > 1 else types[0])}, "
                               f"got {type(entry[key]).__name__} {entry[key]!r}")
        for key in ("name", "kind", "runs"):
            if key not in entry:
                raise chk.fail(f"{where}.{key}", "missing (required)")
        name = entry["name"]
        where = f"family[{i}] ({name})"
        if name in names:
            raise chk.fail(f"{where}.name", "used twice: family names must be distinct")
        names.add(name)
        if entry["kind"] not in FAMILY_KINDS:
            raise chk.fail(f"{where}.kind", f"expected one of {', '.join(FAMILY_KINDS)}, got {entry['kind']!r}")
        if entry["runs"] < 1:
            raise chk.fail(f"{where}.runs", f"must be >= 1, got {entry['runs']}")
        frac = float(entry.get("fault_free_fraction", 0.25))
        if not 0.0 <= frac <= 1.0:
            raise chk.fail(f"{where}.fault_free_fraction", f"must be in [0, 1], got {frac:g}")
        cond = _conditions(chk, where, entry, base)
        out.append(Family(name, entry["kind"], entry["runs"], frac, cond))
    return tuple(out)


def load_campaign(path: str | Path) -> CampaignSpec:
    """Reads and validates a campaign file; raises :class:`CampaignError`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CampaignError(f"{path}: cannot read campaign file: {exc.strerror or exc}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{path}: not valid TOML: {exc}") from exc
    return parse_campaign(data, str(path))


# ----------------------------------------------------------------------------- draws

def _uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    lo, hi = lo_hi
    return float(lo if lo == hi else rng.uniform(lo, hi))


def draw_run(spec: CampaignSpec, index: int) -> RunDraw:
    """The parameters of run ``index``: a pure function of ``(spec.seed, index)`` and the spec.

    The draws always happen in the same order and all of them happen for every run (a fault-free
    run draws a fault and discards it), so the parameter and current draws of run i do not depend
    on whether it is faulty.
    """
    if index < 0:
        raise ValueError(f"run index must be >= 0, got {index}")
    if spec.families:
        return _draw_family_run(spec, index)
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, index]))
    f = spec.faults
    # Always draw in this order (see docstring).
    factors = rng.uniform(1.0 - spec.perturbation, 1.0 + spec.perturbation, size=len(NOMINAL))
    speed = _uniform(rng, spec.current_magnitude)
    direction = _uniform(rng, spec.current_direction)
    thruster = int(f.thrusters[rng.integers(len(f.thrusters))])
    names = sorted(f.kinds)
    weights = np.array([f.kinds[k] for k in names], dtype=float)
    kind = names[int(rng.choice(len(names), p=weights / weights.sum()))]
    magnitude = _uniform(rng, f.magnitude)
    positive = {"positive": True, "negative": False}.get(f.sign, bool(rng.integers(2)))
    ftime = _uniform(rng, f.time)
    tau = _uniform(rng, f.tau)

    params = {name: nominal * float(k) for (name, nominal), k in zip(NOMINAL.items(), factors)}
    if spec.perturbation == 0.0:
        params = dict(NOMINAL)
    if spec.fault_free(index):
        return RunDraw(index, "none", 0, 0, 0.0, 0.0, 1.0, speed, direction, params)
    value = 0.0 if kind == "dead" else (magnitude if positive else -magnitude)
    return RunDraw(index, kind, thruster, FAULT_KINDS[kind], ftime, value,
                   tau if kind == "incipient" else 1.0, speed, direction, params)


def _fault_draw(spec: CampaignSpec, rng: np.random.Generator, window: tuple[float, float]
                ) -> tuple[int, str, float, float, float]:
    """(thruster, kind, T-bar, time, tau), always with the same draws in the same order."""
    f = spec.faults
    thruster = int(f.thrusters[rng.integers(len(f.thrusters))])
    names = sorted(f.kinds)
    weights = np.array([f.kinds[k] for k in names], dtype=float)
    kind = names[int(rng.choice(len(names), p=weights / weights.sum()))]
    interval = _uniform(rng, f.magnitude)
    pick = float(rng.random())
    listed = f.stuck_magnitudes if kind == "stuck" else f.incipient_magnitudes if kind == "incipient" else ()
    magnitude = listed[min(len(listed) - 1, int(pick * len(listed)))] if listed else interval
    positive = {"positive": True, "negative": False}.get(f.sign, bool(rng.integers(2)))
    ftime = _uniform(rng, window)
    tau = _uniform(rng, f.tau)
    value = 0.0 if kind == "dead" else (magnitude if positive else -magnitude)
    return thruster, kind, value, ftime, tau


def _current_change(rng: np.random.Generator, c: Conditions, v0: tuple[float, float]) -> tuple[float, float]:
    """A change of |dV| in current_step to a current of at most current_max (rejection: the
    target is drawn again until it fits; after 64 tries the change points back towards zero)."""
    for _ in range(64):
        mag = _uniform(rng, c.current_step)
        ang = float(rng.uniform(0.0, 2 * math.pi))
        vx, vy = v0[0] + mag * math.cos(ang), v0[1] + mag * math.sin(ang)
        if math.hypot(vx, vy) <= c.current_max:
            return vx, vy
    speed = math.hypot(*v0)
    mag = c.current_step[0]
    if speed == 0.0:
        return (min(mag, c.current_max), 0.0)
    k = (speed - mag) / speed      # along the current, shortened (or reversed) by mag
    return (v0[0] * k, v0[1] * k)


def _draw_family_run(spec: CampaignSpec, index: int) -> RunDraw:
    """Run ``index`` of a family campaign. Independent streams per aspect (parameters and fault,
    sensor, current change, waypoints), each a pure function of (seed, index)."""
    fi, k = spec.family_of(index)
    fam = spec.families[fi]
    c = fam.conditions
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, index]))
    factors = rng.uniform(1.0 - spec.perturbation, 1.0 + spec.perturbation, size=len(NOMINAL))
    speed = _uniform(rng, c.current)
    direction = float(rng.uniform(0.0, 2 * math.pi))
    thruster, kind, value, ftime, tau = _fault_draw(spec, rng, c.fault_window)
    params = {name: nominal * float(f) for (name, nominal), f in zip(NOMINAL.items(), factors)}
    if spec.perturbation == 0.0:
        params = dict(NOMINAL)

    srng = np.random.default_rng(np.random.SeedSequence([spec.seed, index, 1]))
    step = c.step[int(srng.integers(len(c.step)))]
    level = c.noise[int(srng.integers(len(c.noise)))]
    sigma_xy, sigma_phi = level[0], level[1]
    sigma_xydot, sigma_phidot = (level[2], level[3]) if len(level) == 4 else (0.0, 0.0)
    sensor_seed = int(srng.integers(2**31 - 1))

    v0 = (speed * math.cos(direction), speed * math.sin(direction))
    changes: tuple[CurrentChange, ...] = ()
    if fam.kind in ("current-step", "current-ramp"):
        crng = np.random.default_rng(np.random.SeedSequence([spec.seed, index, 2]))
        when = _uniform(crng, c.change_time)
        ramp = _uniform(crng, c.ramp) if fam.kind == "current-ramp" else 0.0
        vx, vy = _current_change(crng, c, v0)
        changes = (CurrentChange(when, vx, vy, ramp),)

    waypoints: tuple[Waypoint, ...] = ()
    if fam.kind == "waypoints":
        wrng = np.random.default_rng(np.random.SeedSequence([spec.seed, index, 3]))
        n = int(wrng.integers(c.waypoints[0], c.waypoints[1] + 1))
        waypoints = tuple(Waypoint(float(wrng.uniform(-c.radius, c.radius)), float(wrng.uniform(-c.radius, c.radius)),
                                   _uniform(wrng, c.yaw), hold=_uniform(wrng, c.hold)) for _ in range(n))

    common = dict(family=fam.name, kind=fam.kind, step=step, horizon=c.horizon, sigma_xy=sigma_xy,
                  sigma_phi_deg=sigma_phi, sensor_seed=sensor_seed, sigma_xydot=sigma_xydot,
                  sigma_phidot_deg=sigma_phidot, set_point=spec.set_point,
                  waypoints=waypoints, changes=changes)
    if fam.fault_free(k):
        return RunDraw(index, "none", 0, 0, 0.0, 0.0, 1.0, speed, direction, params, **common)  # type: ignore[arg-type]
    return RunDraw(index, kind, thruster, FAULT_KINDS[kind], ftime, value,  # type: ignore[arg-type]
                   tau if kind == "incipient" else 1.0, speed, direction, params, **common)


def family_of_draw(spec: CampaignSpec, draw: RunDraw) -> Family | None:
    """The family a draw belongs to (None in an old-style campaign)."""
    if not spec.families:
        return None
    return spec.families[spec.family_of(draw.index)[0]]
