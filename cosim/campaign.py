"""Fault campaigns: the campaign file (TOML), its validation, and the per-run draws.

A campaign is a Monte Carlo over thruster faults (thruster 1-4; stuck, dead or incipient; magnitude
and sign; fault time), plant parameter errors (each of p1..p9 off its nominal value by up to a
fraction), sea current (magnitude and direction), with every ``fault_free_every``-th run fault-free
(false-alarm statistics).  Every run's draw depends only on ``(seed, run index)``, so a run can be
repeated alone, on any machine, in any order, and a campaign can be extended by raising ``runs``
without changing the runs already done.

The file is validated before anything runs: an unknown key, a wrong type or an impossible value is
a :class:`CampaignError` with one line naming the file, the key and what is wrong.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ScenarioError

__all__ = ["CampaignError", "CampaignSpec", "FaultSpace", "RunDraw", "load_campaign",
           "parse_campaign", "draw_run", "NOMINAL", "FAULT_KINDS", "SHIPPED_CAMPAIGN"]

SHIPPED_CAMPAIGN = Path(__file__).with_name("data") / "campaign.toml"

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
        return index % self.fault_free_every == 0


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
              "sign": (str, False), "time": (list, False), "tau": (list, False)},
    "parameters": {"perturbation": ((int, float), False)},
    "current": {"magnitude": (list, False), "direction": (list, False),
                "controller_knows_current": (bool, False)},
    "evaluation": {"settle": ((int, float), False)},
}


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

    def interval(self, key: str, value: Any, lo: float, hi: float | None = None,
                 allow_equal: bool = True) -> tuple[float, float]:
        if (not isinstance(value, list) or len(value) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            raise self.fail(key, f"expected [min, max] (two numbers), got {value!r}")
        a, b = float(value[0]), float(value[1])
        if not (math.isfinite(a) and math.isfinite(b)):
            raise self.fail(key, f"bounds must be finite, got {value!r}")
        if a > b or (not allow_equal and a == b):
            raise self.fail(key, f"min {a:g} is above max {b:g}")
        if a < lo or (hi is not None and b > hi):
            span = f"[{lo:g}, {hi:g}]" if hi is not None else f">= {lo:g}"
            raise self.fail(key, f"bounds must lie in {span}, got {value!r}")
        return a, b


def parse_campaign(data: dict[str, Any], source: str = "<campaign>") -> CampaignSpec:
    """Validates a parsed campaign TOML document; raises :class:`CampaignError`."""
    chk = _Checker(source)
    for section, body in data.items():
        if section not in _SCHEMA:
            raise chk.fail(section, f"unknown section (known: {', '.join(_SCHEMA)})")
        if not isinstance(body, dict):
            raise chk.fail(section, "must be a table ([section])")
        for key, value in body.items():
            if key not in _SCHEMA[section]:
                known = ", ".join(_SCHEMA[section])
                raise chk.fail(f"{section}.{key}", f"unknown key (known: {known})")
            typ, _ = _SCHEMA[section][key]
            types = typ if isinstance(typ, tuple) else (typ,)
            if isinstance(value, bool) and bool not in types or not isinstance(value, types):
                raise chk.fail(f"{section}.{key}",
                               f"expected {_type_name(typ)}, got {type(value).__name__} {value!r}")
    for section, keys in _SCHEMA.items():
        for key, (_, required) in keys.items():
            if required and key not in data.get(section, {}):
                raise chk.fail(f"{section}.{key}", "missing (required)")

    c = data.get("campaign", {})
    sim = data.get("simulation", {})
    flt = data.get("fault", {})
    par = data.get("parameters", {})
    cur = data.get("current", {})
    ev = data.get("evaluation", {})

    seed = c["seed"]
    if seed < 0:
        raise chk.fail("campaign.seed", f"must be >= 0, got {seed}")
    runs = c["runs"]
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
    if ftime[1] >= horizon:
        raise chk.fail("fault.time", f"latest fault time {ftime[1]:g} s is not before the horizon "
                       f"{horizon:g} s")
    tau = chk.interval("fault.tau", flt.get("tau", [2.0, 20.0]), 0.0)
    if tau[0] <= 0:
        raise chk.fail("fault.tau", f"time constants must be > 0, got {flt.get('tau')!r}")

    pert = float(par.get("perturbation", 0.10))
    if not (0.0 <= pert < 1.0):
        raise chk.fail("parameters.perturbation", f"must be in [0, 1) (a fraction), got {pert:g}")

    cmag = chk.interval("current.magnitude", cur.get("magnitude", [0.0, 0.2]), 0.0, 5.0)
    cdir_deg = chk.interval("current.direction", cur.get("direction", [0.0, 360.0]), -360.0, 720.0)
    knows = cur.get("controller_knows_current", True)

    settle = float(ev.get("settle", 40.0))
    if not (0.0 <= settle < horizon):
        raise chk.fail("evaluation.settle", f"must be in [0, horizon), got {settle:g}")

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
        faults=FaultSpace(tuple(thrusters), dict(kinds), magnitude, sign, ftime, tau),
        perturbation=pert, current_magnitude=cmag,
        current_direction=(math.radians(cdir_deg[0]), math.radians(cdir_deg[1])),
        controller_knows_current=knows, settle=settle,
        plant=fmu("plant"), controller=fmu("controller"), source=source)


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


def _register_cli() -> None:
    """``rov-cosim campaign`` (cosim.cli imports this module for its subcommands)."""
    import sys
    cli = sys.modules.get("cosim.cli")
    if cli is None:  # a worker process or a library user: no CLI to register with
        return

    @cli.command("campaign", help="run a Monte Carlo fault campaign and write FDI statistics",
                 description="Run a Monte Carlo fault campaign (TOML file with a seed) over "
                             "ROVPlant.fmu + ROVController.fmu; append one row per run to "
                             "DIR/runs.jsonl and write summary.json, summary.md and plots.")
    def _configure(p: Any) -> Any:
        import argparse

        from . import campaign_cli
        p.epilog = campaign_cli.EPILOG
        p.formatter_class = argparse.RawDescriptionHelpFormatter
        campaign_cli.add_arguments(p)
        return campaign_cli.command


_register_cli()
