"""Do two builds of the FMU pair compute the same thing?  Trajectories and FDI events, case by case.

    .venv/bin/python benchmarks/compare_builds.py --baseline REV [--plant FMU] [--controller FMU]
                                                  [--cases paper,n01,...] [--tolerance 1e-9] [--list]

The "old" pair is built from git revision REV (benchmarks/baseline.py: git archive into a
temporary directory, that revision's own fmus/build.py; the checkout and its build/ are not
touched).  The "new" pair is --plant/--controller (default: build/ of this checkout; relative
paths are taken from the working directory, so the command works from anywhere).  Each case is
one rov-cosim run (cosim.run.simulate: fmpy, the master's default loop, every output of both FMUs
recorded at every communication step) with each pair: the paper scenario (noise-free) at its
default step and at 1 ms, six runs of the shipped campaign (through cosim.campaign, its recording),
and noisy cases -- sensor noise 2 cm / 0.1 deg and 5 cm / 0.5 deg,
station keeping and waypoint missions, current steps and ramps, stuck / dead / incipient faults on
every thruster, steps of 1, 10 and 25 ms.

Per case it prints the worst |new - old| / peak(|old|) over all recorded outputs (and which one),
and whether the FDI events -- t_detect, t_isolate, the isolated thruster, n_alarms at the end --
are identical.  Exit status 1 if a case exceeds the tolerance, an event differs or a run of either
build does not complete; 2 if the baseline cannot be built.  A command, not a test.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

from baseline import BaselineError, build_revision  # noqa: E402
from cosim.master import RunResult  # noqa: E402
from cosim.run import simulate  # noqa: E402
from cosim.scenario import Scenario, load_scenario, parse_scenario  # noqa: E402

EVENTS = ("t_detect", "t_isolate", "fault_thruster", "n_alarms")
TOLERANCE = 1e-9

_MISSION = """
[mission]
position_tolerance = 0.1
yaw_tolerance_deg = 3.0
[[waypoint]]
x = 1.0
y = 1.0
phi_deg = 30.0
hold = 5.0
[[waypoint]]
x = 2.0
y = -0.5
phi_deg = -30.0
hold = 5.0
[[waypoint]]
x = -1.0
y = 0.5
phi_deg = 90.0
hold = 5.0
"""


@dataclass(frozen=True)
class Case:
    name: str
    what: str
    toml: str | None     # None: the shipped paper scenario (or a campaign run, below)
    campaign_run: int | None = None   # a run of the shipped campaign, through its own machinery


def _case(name: str, step: float, sigma: tuple[float, float], fault: str, *, mission: bool = False,
          current: str = "", stop: float = 100.0, seed: int = 1, what: str = "") -> Case:
    text = f"""
name = "{name}"
[experiment]
stop = {stop}
step = {step}
[set_point]
x = 1.0
y = 1.0
phi_deg = 30.0
[current]
Vcx = 0.1
Vcy = 0.05
[perturbation]
relative = 0.10
[sensor]
sigma_xy = {sigma[0]}
sigma_phi_deg = {sigma[1]}
seed = {seed}
period = {max(step, 0.01)}
{fault}
{_MISSION if mission else ""}
{current}
"""
    label = (f"{step * 1000:g} ms, {sigma[0] * 100:g} cm/{sigma[1]:g} deg, "
             f"{'mission' if mission else 'station'}, {what}")
    return Case(name, label, text)


def _fault(thruster: int, kind: str, at: float, value: float = 0.0, tau: float = 1.0) -> str:
    if kind == "none":
        return ""
    return f"[fault]\nthruster = {thruster}\ntype = \"{kind}\"\ntime = {at}\nvalue = {value}\ntau = {tau}\n"


def _current(*changes: tuple[float, float, float, float]) -> str:
    return "".join(f"[[current_change]]\ntime = {t}\nVcx = {vx}\nVcy = {vy}\nramp = {r}\n" for t, vx, vy, r in changes)


LOW, HIGH = (0.02, 0.1), (0.05, 0.5)
CASES: list[Case] = [
    Case("paper", "the shipped paper scenario (noise-free, its default step)", None),
    Case("paper-1ms", "the paper scenario at 1 ms (noise-free)",
         (ROOT / "cosim" / "data" / "paper.toml").read_text().replace("[experiment]", "[experiment]\nstep = 0.001")),
    _case("n01", 0.01, LOW, _fault(1, "stuck", 30.0, 2000.0), current=_current((20.0, -0.2, 0.1, 0.0)),
          what="T1 stuck +2000 N at 30 s, current step at 20 s"),
    _case("n02", 0.01, HIGH, _fault(3, "dead", 40.0), what="T3 dead at 40 s", seed=7),
    _case("n03", 0.01, LOW, _fault(2, "incipient", 22.0, -2000.0, 5.0), mission=True,
          current=_current((15.0, 0.2, -0.1, 0.0), (60.0, 0.0, 0.25, 10.0)),
          what="T2 incipient -> -2000 N (tau 5 s) at 22 s, current step + ramp"),
    _case("n04", 0.01, HIGH, _fault(4, "stuck", 35.0, -1000.0), mission=True, seed=3,
          what="T4 stuck -1000 N at 35 s"),
    _case("n05", 0.001, LOW, _fault(4, "incipient", 20.0, 2000.0, 2.0), stop=60.0,
          current=_current((10.0, 0.0, 0.2, 0.0)), what="T4 incipient -> +2000 N (tau 2 s) at 20 s, current step"),
    _case("n06", 0.001, HIGH, _fault(1, "dead", 25.0), mission=True, stop=60.0, seed=11,
          what="T1 dead at 25 s"),
    _case("n07", 0.025, LOW, _fault(2, "stuck", 30.0, 2000.0), current=_current((50.0, -0.15, -0.15, 0.0)),
          what="T2 stuck +2000 N at 30 s, current step at 50 s"),
    _case("n08", 0.025, HIGH, _fault(3, "incipient", 28.0, 2000.0, 8.0), mission=True, seed=5,
          what="T3 incipient -> +2000 N (tau 8 s) at 28 s"),
    _case("n09", 0.01, LOW, "", mission=True, current=_current((25.0, -0.2, 0.1, 0.0), (50.0, 0.1, 0.25, 15.0)),
          what="fault-free, current step + ramp"),
    _case("n10", 0.025, LOW, _fault(1, "incipient", 45.0, -2000.0, 1.0), seed=9,
          what="T1 incipient -> -2000 N (tau 1 s) at 45 s"),
    _case("n11", 0.001, LOW, _fault(3, "stuck", 18.0, -2000.0), stop=40.0, mission=True, seed=2,
          what="T3 stuck -2000 N at 18 s"),
    _case("n12", 0.01, HIGH, "", current=_current((30.0, 0.25, 0.0, 0.0)), seed=4,
          what="fault-free, current step at 30 s"),
    _case("n13", 0.01, LOW, _fault(4, "dead", 50.0), mission=True, seed=6,
          current=_current((40.0, -0.1, -0.2, 5.0)), what="T4 dead at 50 s, current ramp at 40 s"),
    _case("n14", 0.025, HIGH, _fault(2, "dead", 15.0), current=_current((60.0, 0.0, -0.2, 0.0)), seed=8,
          what="T2 dead at 15 s, current step at 60 s"),
] + [
    # Runs of the shipped campaign (cosim/data/campaign.toml: faults at 70-100 s, parameter
    # perturbations, currents; 150 s at 10 ms) whose detection comes one or two steps after an
    # abrupt fault: there the controller's response is so steep that a last-ulp difference of the
    # plant's state moves the trajectory after the fault or the detection by a step (issue 10).
    Case(f"camp-{i}", f"shipped campaign run {i} ({what})", None, campaign_run=i)
    for i, what in ((2, "T3 stuck at 78.59 s"), (59, "T2 dead at 94.42 s"), (79, "T4 dead at 82.78 s"),
                    (143, "T4 stuck at 96.39 s"), (167, "T3 dead at 93.00 s"), (0, "fault-free"))
]


def scenario_of(case: Case) -> Scenario:
    return load_scenario() if case.toml is None else parse_scenario(case.toml, f"<case {case.name}>")


def run(case: Case, plant: Path, controller: Path) -> RunResult:
    if case.campaign_run is not None:
        from cosim.campaign import SHIPPED_CAMPAIGN, load_campaign
        from cosim.campaign.case import RunTask
        from cosim.campaign.case import simulate as campaign_simulate
        return campaign_simulate(RunTask(load_campaign(SHIPPED_CAMPAIGN), case.campaign_run, str(plant),
                                         str(controller)))[1]
    return simulate(scenario_of(case), plant, controller)


def events(r: RunResult) -> dict[str, float | int | None]:
    out: dict[str, float | int | None] = {}
    for e in EVENTS:
        col = r.columns.get(f"controller.{e}")
        out[e] = None if col is None or not len(col) else col[-1].item()
    return out


def worst_difference(old: RunResult, new: RunResult) -> tuple[float, str]:
    """max over the outputs recorded by both of max|new - old| / max|old| (inf where old is all
    zero and new is not, or where the time grids differ)."""
    if old.time.shape != new.time.shape or not np.array_equal(old.time, new.time):
        return math.inf, "time (the runs' time grids differ)"
    worst, where = 0.0, "-"
    for key in sorted(set(old.columns) | set(new.columns)):
        if key not in old.columns or key not in new.columns:
            return math.inf, f"{key} (recorded by one build only)"
        a = np.asarray(old.columns[key], dtype=float)
        b = np.asarray(new.columns[key], dtype=float)
        diff = np.abs(b - a)
        nan_mismatch = np.isnan(a) != np.isnan(b)
        if nan_mismatch.any():
            return math.inf, f"{key} (NaN in one build only)"
        d = float(np.nanmax(diff)) if diff.size and not np.isnan(diff).all() else 0.0
        peak = float(np.nanmax(np.abs(a))) if a.size and not np.isnan(a).all() else 0.0
        rel = d / peak if peak > 0 else (math.inf if d > 0 else 0.0)
        if rel > worst:
            worst, where = rel, key
    return worst, where


def _fmt(e: dict[str, float | int | None]) -> str:
    def v(x: float | int | None) -> str:
        return "-" if x is None else f"{x:.6g}"
    return f"det {v(e['t_detect'])} iso {v(e['t_isolate'])} T{v(e['fault_thruster'])} alarms {v(e['n_alarms'])}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", required=True, metavar="REV", help="git revision of the old pair")
    ap.add_argument("--plant", type=Path, default=ROOT / "build" / "ROVPlant.fmu")
    ap.add_argument("--controller", type=Path, default=ROOT / "build" / "ROVController.fmu")
    ap.add_argument("--cases", default="", help="comma-separated case names (default: all; --list shows them)")
    ap.add_argument("--tolerance", type=float, default=TOLERANCE)
    ap.add_argument("--list", action="store_true", help="list the cases and exit")
    a = ap.parse_args(argv)
    if a.list:
        for c in CASES:
            print(f"{c.name:10s} {c.what}")
        return 0
    cases = CASES
    if a.cases:
        wanted = [n.strip() for n in a.cases.split(",") if n.strip()]
        unknown = [n for n in wanted if n not in {c.name for c in CASES}]
        if unknown:
            ap.error(f"unknown case(s) {', '.join(unknown)} (known: {', '.join(c.name for c in CASES)})")
        cases = [c for c in CASES if c.name in wanted]
    new = (a.plant.resolve(), a.controller.resolve())
    for f in new:
        if not f.is_file():
            ap.error(f"{f}: no such FMU")
    try:
        old = build_revision(a.baseline)
    except BaselineError as exc:
        print(exc, file=sys.stderr)
        return 2
    print(f"old: {a.baseline} -> {old[0].parent}\nnew: {new[0]}, {new[1]}\ntolerance {a.tolerance:g} "
          f"(worst |new - old| / peak |old| over every recorded output)\n")
    print("| case | conditions | worst rel. difference | in | FDI events (old) | events identical | verdict |")
    print("|---|---|---|---|---|---|---|")
    failed = 0
    t0 = time.perf_counter()
    for c in cases:
        r_old, r_new = run(c, *old), run(c, *new)
        problems = []
        for tag, r in (("old", r_old), ("new", r_new)):
            if not r.completed:
                problems.append(f"{tag} run: {r.stop_message()}")
        worst, where = worst_difference(r_old, r_new)
        e_old, e_new = events(r_old), events(r_new)
        same = e_old == e_new
        ok = not problems and same and worst <= a.tolerance
        failed += not ok
        ev = "yes" if same else f"NO: new {_fmt(e_new)}"
        print(f"| {c.name} | {c.what} | {worst:.3g} | {where} | {_fmt(e_old)} | {ev} | "
              f"{'ok' if ok else 'FAIL'}{'; ' + '; '.join(problems) if problems else ''} |", flush=True)
    print(f"\n{len(cases) - failed} of {len(cases)} cases within {a.tolerance:g} with identical FDI events "
          f"({time.perf_counter() - t0:.0f} s)")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
