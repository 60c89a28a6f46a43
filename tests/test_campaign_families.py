"""Campaigns of families: the shipped design and realistic specs, deterministic draws covering the
stated ranges, the per-run reduction and the per-family statistics on hand-built results, and a
small family campaign end to end through the CLI with worker processes."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fmi_support import private_fmu_copies

from cosim.campaign import (DESIGN_CAMPAIGN, NOMINAL, REALISTIC_CAMPAIGN, SHIPPED_CAMPAIGN, CampaignError,
                            draw_run, load_campaign, parse_campaign)
from cosim.campaign.case import reduce_family_run
from cosim.campaign.stats import family_stats, summarize, summary_markdown
from cosim.master import RunResult
from cosim.system import CONTROLLER, PLANT

ROOT = Path(__file__).resolve().parents[1]


def doc(path: Path) -> dict:
    return tomllib.loads(path.read_text())


# ---------------------------------------------------------------------------------- specs and draws

def test_the_shipped_specs_differ_in_seed_and_the_old_one_is_unchanged() -> None:
    design, real, old = (load_campaign(p) for p in (DESIGN_CAMPAIGN, REALISTIC_CAMPAIGN, SHIPPED_CAMPAIGN))
    assert design.seed != real.seed
    assert old.runs == 200 and not old.families
    assert real.runs >= 300
    assert {f.kind for f in real.families} == {"station", "waypoints", "current-step", "current-ramp"}
    assert {f.kind for f in design.families} == {"station", "waypoints", "current-step", "current-ramp"}


def test_realistic_draws_are_at_the_design_point_plus_named_neighbours() -> None:
    """The report campaign: its unsuffixed families at the design point (2 cm / 0.1 deg, 10 ms),
    each neighbour (noise level, step) in families whose names say which, and at least the 300
    runs issue 9 asks for at the design point's noise."""
    spec = load_campaign(REALISTIC_CAMPAIGN)
    draws = [draw_run(spec, i) for i in range(spec.runs)]
    noise_of = {"5cm": (0.05, 0.5), "5mm": (0.005, 0.05), "noise-free": (0.0, 0.0)}
    step_of = {"1ms": 0.001, "25ms": 0.025}
    for d in draws:
        noise = next((v for k, v in noise_of.items() if d.family.endswith(k)), (0.02, 0.1))
        step = next((v for k, v in step_of.items() if d.family.endswith(k)), 0.01)
        assert (d.sigma_xy, d.sigma_phi_deg, d.step) == (*noise, step), (d.index, d.family)
    assert {(d.sigma_xy, d.sigma_phi_deg) for d in draws} == {(0.0, 0.0), (0.005, 0.05), (0.02, 0.1), (0.05, 0.5)}
    assert {d.step for d in draws} == {0.001, 0.01, 0.025}
    assert sum(1 for d in draws if d.sigma_xy == 0.02) >= 300
    faulty = [d for d in draws if d.fault_thruster]
    assert {d.fault_thruster for d in faulty} == {1, 2, 3, 4}
    assert {abs(d.fault_value) for d in faulty if d.fault_kind == "stuck"} == {1000.0, 2000.0}
    assert {abs(d.fault_value) for d in faulty if d.fault_kind == "incipient"} == {2000.0}
    assert all(d.fault_value == 0.0 for d in faulty if d.fault_kind == "dead")
    assert {d.fault_value > 0 for d in faulty if d.fault_kind != "dead"} == {True, False}
    for d in faulty:
        if d.fault_kind == "incipient":
            assert 1.0 <= d.fault_tau <= 10.0
    # every family has fault-free runs and faulty ones
    for f in spec.families:
        kinds = {d.fault_kind for d in draws if d.family == f.name}
        assert "none" in kinds and len(kinds) > 1, f.name


def test_design_draws_cover_noise_levels_steps_currents_waypoints_and_fault_times() -> None:
    spec = load_campaign(DESIGN_CAMPAIGN)
    draws = [draw_run(spec, i) for i in range(spec.runs)]
    assert {(d.sigma_xy, d.sigma_phi_deg) for d in draws} == {(0.0, 0.0), (0.005, 0.05), (0.02, 0.1), (0.05, 0.5)}
    assert {d.step for d in draws} == {0.001, 0.01, 0.025}
    for d in draws:
        fam = spec.families[spec.family_of(d.index)[0]]
        c = fam.conditions
        assert d.family == fam.name and d.kind == fam.kind and d.horizon == c.horizon
        assert math.hypot(d.Vcx, d.Vcy) <= 0.3 + 1e-12
        for name, nominal in NOMINAL.items():
            assert 0.9 * nominal <= d.plant_parameters[name] <= 1.1 * nominal
        if d.fault_thruster:
            assert 1.0 <= d.fault_time <= c.fault_window[1] < c.horizon
        if fam.kind in ("current-step", "current-ramp"):
            (ch,) = d.changes
            assert 0.1 - 1e-12 <= math.hypot(ch.Vcx - d.Vcx, ch.Vcy - d.Vcy) <= 0.3 + 1e-12
            assert math.hypot(ch.Vcx, ch.Vcy) <= 0.3 + 1e-12
            assert c.change_time[0] <= ch.time <= c.change_time[1]
            assert (ch.ramp == 0.0) == (fam.kind == "current-step")
            if ch.ramp:
                assert c.ramp[0] <= ch.ramp <= c.ramp[1]
        else:
            assert d.changes == ()
        if fam.kind == "waypoints":
            assert c.waypoints[0] <= len(d.waypoints) <= c.waypoints[1]
            for w in d.waypoints:
                assert abs(w.x) <= c.radius and abs(w.y) <= c.radius and -180 <= w.phi_deg <= 180
                assert c.hold[0] <= w.hold <= c.hold[1] and w.at is None
        else:
            assert d.waypoints == ()
    # fault times spread over the whole window, early ones included (also during the first moves)
    times = np.array([d.fault_time for d in draws if d.fault_thruster and d.kind == "station"])
    assert times.min() < 10.0 and times.max() > 70.0
    steps = [abs(math.hypot(d.changes[0].Vcx - d.Vcx, d.changes[0].Vcy - d.Vcy)) for d in draws if d.changes]
    assert min(steps) < 0.15 and max(steps) > 0.25


def test_family_draws_depend_only_on_seed_and_index() -> None:
    spec = load_campaign(DESIGN_CAMPAIGN)
    a = draw_run(spec, 37)
    assert draw_run(spec, 37) == a
    assert draw_run(replace(spec, runs=1000), 37) == a           # a longer campaign keeps its runs
    assert draw_run(replace(spec, seed=spec.seed + 1), 37) != a
    assert draw_run(spec, 38) != a


def test_families_are_interleaved_so_a_prefix_covers_them_all() -> None:
    spec = load_campaign(REALISTIC_CAMPAIGN)
    first = [draw_run(spec, i).family for i in range(12)]
    assert set(first) == {f.name for f in spec.families}
    counts = {f.name: 0 for f in spec.families}
    for i in range(spec.runs):
        counts[draw_run(spec, i).family] += 1
    assert counts == {f.name: f.runs for f in spec.families}
    free = sum(draw_run(spec, i).fault_kind == "none" for i in range(spec.runs))
    assert free == sum(sum(f.fault_free(k) for k in range(f.runs)) for f in spec.families)
    assert 0.3 * spec.runs <= free <= 0.4 * spec.runs        # fault_free_fraction = 0.34


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["family"][0].update(kind="loop"), "family[0] (station).kind: expected one of"),
    (lambda d: d["family"][0].update(runs=0), "family[0] (station).runs: must be >= 1"),
    (lambda d: d["family"][0].pop("name"), "family[0].name: missing"),
    (lambda d: d["family"][1].update(name="station"), "name: used twice"),
    (lambda d: d["family"][0].update(speed=1), "family[0] (station).speed: unknown key"),
    (lambda d: d["family"][0].update(fault_free_fraction=1.5), "fault_free_fraction: must be in [0, 1]"),
    (lambda d: d["conditions"].update(step=[0.01, -0.01]), "conditions.step: values must be finite and > 0"),
    (lambda d: d["conditions"].update(step=[0.007]), "conditions.horizon: 100 s is not a whole number of 0.007 s"),
    (lambda d: d["conditions"].update(noise=[0.02, 0.1]), "conditions.noise: expected a list of"),
    (lambda d: d["conditions"].update(noise=[[0.02, -0.1]]), "conditions.noise: values must be >= 0"),
    (lambda d: d["conditions"].update(noise=[[0.02, 0.1, 0.01]]), "conditions.noise: a noise level is [sigma_xy"),
    (lambda d: d["conditions"].update(noise=[[0.02, 0.1, -0.01, 0.2]]),
     "conditions.noise: values must be finite and >= 0"),
    (lambda d: d["conditions"].update(noise=[[0.02, 0.1, 0.01, math.inf]]),
     "conditions.noise: values must be finite and >= 0"),
    (lambda d: d["conditions"].update(current=[0.0, 0.5]), "conditions.current: initial currents up to 0.5"),
    (lambda d: d["conditions"].update(fault_time=[1.0, 200.0]), "conditions.fault_time: the fault window"),
    (lambda d: d["conditions"].update(waypoints=[2.5, 4]), "conditions.waypoints: expected [min, max] whole"),
    (lambda d: d["conditions"].update(radius=-1.0), "conditions.radius: must be a positive number"),
    (lambda d: d["conditions"].update(hold=[5.0, 1.0]), "conditions.hold: min 5 is above max 1"),
    (lambda d: d["fault"].update(stuck_magnitudes=[]), "fault.stuck_magnitudes: expected a list of numbers"),
    (lambda d: d.update(family={}), "family: must be an array of tables"),
])
def test_invalid_family_campaign_gives_one_line_naming_the_key(edit, message) -> None:
    data = doc(DESIGN_CAMPAIGN)
    edit(data)
    with pytest.raises(CampaignError) as info:
        parse_campaign(data, "my.toml")
    text = str(info.value)
    assert "\n" not in text and text.startswith("my.toml: ") and message in text, text


def test_a_noise_level_may_carry_velocity_noise_and_reaches_the_plant() -> None:
    """[sigma_xy, sigma_phi, sigma_xydot, sigma_phidot]: the draw carries the velocity sigmas and
    the run's plant parameters set the velocity channels (deg/s in the file, rad/s in the FMU), and
    a controller with velocity aiding is told the same noise (sigma_vel1..3);
    a two-number level in the same list draws no velocity noise and passes no velocity parameter.
    Adding the velocity numbers changes no other draw of the run."""
    from cosim.campaign.case import family_parameters
    data = tomllib.loads(SPEC_TEXT)
    data["conditions"]["noise"] = [[0.02, 0.1, 0.01, 0.2], [0.02, 0.1]]
    spec = parse_campaign(data, "v.toml")
    plain = parse_campaign({**data, "conditions": {**data["conditions"], "noise": [[0.02, 0.1], [0.02, 0.1]]}}, "p.toml")
    seen = set()
    for i in range(spec.runs):
        d, p = draw_run(spec, i), draw_run(plain, i)
        assert replace(d, sigma_xydot=0.0, sigma_phidot_deg=0.0) == p
        seen.add((d.sigma_xydot, d.sigma_phidot_deg))
        both = family_parameters(spec, d, plant_has_sensor=True)
        par = both["plant"]
        assert par["sensor_sigma_x"] == 0.02 and par["sensor_seed"] == d.sensor_seed
        # a position-only controller is not told anything; one with velocity aiding its sensor's noise
        assert not any(k.startswith("sigma_vel") for k in both["controller"])
        told = family_parameters(spec, d, plant_has_sensor=True, controller_has_velocity=True)["controller"]
        if d.sigma_xydot:
            assert par["sensor_sigma_xdot"] == par["sensor_sigma_ydot"] == 0.01
            assert par["sensor_sigma_phidot"] == pytest.approx(math.radians(0.2), rel=1e-15)
            assert (told["sigma_vel1"], told["sigma_vel2"], told["sigma_vel3"]) == (
                0.01, 0.01, par["sensor_sigma_phidot"])
            with pytest.raises(RuntimeError, match="no velocity channels"):
                family_parameters(spec, d, plant_has_sensor=True, plant_has_velocity=False)
        else:
            assert not any(k.startswith("sensor_sigma_") and k.endswith("dot") for k in par)
            assert not any(k.startswith("sigma_vel") for k in told)
    assert seen == {(0.01, 0.2), (0.0, 0.0)}
    assert plain.fingerprint() != spec.fingerprint()


def test_conditions_without_families_are_refused() -> None:
    data = doc(SHIPPED_CAMPAIGN)
    data["conditions"] = {"noise": [[0.02, 0.1]]}
    with pytest.raises(CampaignError, match="conditions: needs"):
        parse_campaign(data, "my.toml")


# ---------------------------------------------------------------------------------- reduction

SPEC_TEXT = """
[campaign]
seed = 1
[simulation]
step = 0.01
horizon = 40.0
set_point = [1.0, 1.0, 30.0]
[fault]
stuck_magnitudes = [2000.0]
[conditions]
fault_time = [5.0, 20.0]
settle = 10.0
[[family]]
name = "station"
kind = "station"
runs = 10
fault_free_fraction = 0.5
"""


def synthetic(spec, draw, *, n_alarms: list[tuple[float, int]], fault_thruster: list[tuple[float, int]],
              T2: float = 500.0, offset: float = 0.0, spin_from: float | None = None, T_sat: bool = False):
    """A hand-built result at 10 ms: the vehicle on the set point (+ offset in x), alarm counter and
    isolated thruster stepping at the given times."""
    t = np.round(np.arange(0, 4001) * 0.01, 10)
    sp = spec.set_point
    x = np.full_like(t, sp[0] + offset)
    y = np.full_like(t, sp[1])
    phi = np.full_like(t, sp[2])
    if spin_from is not None:
        phi = np.where(t >= spin_from, sp[2] + (t - spin_from) * 1.0, phi)
    def steps(events: list[tuple[float, int]]) -> np.ndarray:
        v = np.zeros(len(t), dtype=np.int32)
        for when, value in events:
            v[t >= when] = value
        return v
    cols = {f"{PLANT}.x": x, f"{PLANT}.y": y, f"{PLANT}.phi": phi,
            f"{CONTROLLER}.n_alarms": steps(n_alarms), f"{CONTROLLER}.fault_thruster": steps(fault_thruster),
            f"{CONTROLLER}.fault_detected": (steps(n_alarms) > 0).astype(np.int32),
            f"{CONTROLLER}.t_detect": np.full_like(t, -1.0), f"{CONTROLLER}.t_isolate": np.full_like(t, -1.0),
            f"{CONTROLLER}.fault_estimate": np.zeros_like(t)}
    for j in range(1, 5):
        cols[f"{CONTROLLER}.T{j}"] = np.full_like(t, 3000.0 if (T_sat and j == 1) else 100.0 * j)
        cols[f"{PLANT}.T{j}_actual"] = cols[f"{CONTROLLER}.T{j}"]
    cols[f"{CONTROLLER}.T2"] = np.full_like(t, T2)
    if T_sat:
        cols[f"{CONTROLLER}.T1"][2001:2401] = 3000.0 * (1 - 1e-12)   # counts as saturated
        cols[f"{CONTROLLER}.T1"][:2001] = 100.0
        cols[f"{CONTROLLER}.T1"][2401:] = 100.0
    return RunResult(t, cols, 4000, 4000, "gauss-seidel", [CONTROLLER, PLANT], 0.01, 0.1,
                     supervision={"T_max": 3000.0})


@pytest.fixture(scope="module")
def spec():
    return parse_campaign(tomllib.loads(SPEC_TEXT), "s.toml")


def faulty_draw(spec, time: float = 12.0):
    d = next(draw_run(spec, i) for i in range(10) if draw_run(spec, i).fault_thruster)
    return replace(d, fault_thruster=2, fault_kind="stuck", fault_type=1, fault_value=2000.0, fault_time=time)


def free_draw(spec):
    return next(draw_run(spec, i) for i in range(10) if not draw_run(spec, i).fault_thruster)


def test_a_known_false_alarm_in_a_fault_free_run(spec) -> None:
    d = free_draw(spec)
    res = synthetic(spec, d, n_alarms=[(20.0, 1)], fault_thruster=[])
    res.columns[f"{CONTROLLER}.n_unexplained"] = np.where(res.time >= 20.3, 1, 0).astype(np.int32)
    r = reduce_family_run(spec, d, res)
    assert r["false_alarm"] is True and r["n_alarms"] == 1 and r["declared_fault_free"] is False
    assert r["n_unexplained"] == 1          # raised, then cleared as not a thruster fault: still a false alarm
    r = reduce_family_run(spec, d, synthetic(spec, d, n_alarms=[(20.0, 1)], fault_thruster=[(20.5, 3), (22.0, 0)]))
    assert r["declared_fault_free"] is True          # declared and cleared later: still declared
    r = reduce_family_run(spec, d, synthetic(spec, d, n_alarms=[], fault_thruster=[]))
    assert r["false_alarm"] is False and r["declared_fault_free"] is False and not r["loss_of_control"]


def test_a_known_delay_and_correct_isolation(spec) -> None:
    d = faulty_draw(spec, 12.0)
    r = reduce_family_run(spec, d, synthetic(spec, d, n_alarms=[(12.25, 1)], fault_thruster=[(12.4, 2)]))
    assert r["detected"] is True and r["false_alarm"] is False and r["alarms_before_fault"] == 0
    assert r["detection_delay"] == pytest.approx(0.25, abs=1e-9)
    assert r["isolation_delay"] == pytest.approx(0.40, abs=1e-9)
    assert r["correct_isolation"] is True
    assert r["fault_size"] == pytest.approx(1500.0) and r["significant"] and r["abrupt"]   # |2000 - 500|


def test_an_alarm_before_the_fault_is_counted_and_is_no_detection(spec) -> None:
    d = faulty_draw(spec, 12.0)
    r = reduce_family_run(spec, d, synthetic(spec, d, n_alarms=[(8.0, 1)], fault_thruster=[(8.5, 1)]))
    assert r["alarms_before_fault"] == 1 and r["false_alarm"] is True
    assert r["detected"] is False and r["detection_delay"] is None and r["correct_isolation"] is False
    # re-armed after the false alarm: a second alarm after the fault is its detection
    r = reduce_family_run(spec, d, synthetic(spec, d, n_alarms=[(8.0, 1), (12.1, 2)],
                                             fault_thruster=[(12.3, 2)]))
    assert r["alarms_before_fault"] == 1 and r["detected"] is True
    assert r["detection_delay"] == pytest.approx(0.1, abs=1e-9)


def test_fault_size_uses_the_command_at_the_fault_time(spec) -> None:
    d = faulty_draw(spec, 12.0)
    r = reduce_family_run(spec, d, synthetic(spec, d, n_alarms=[], fault_thruster=[], T2=1500.0))
    assert r["fault_size"] == pytest.approx(500.0) and r["significant"] is False and r["detected"] is False


def test_loss_of_control_deviation_rms_and_saturation(spec) -> None:
    d = faulty_draw(spec, 12.0)
    r = reduce_family_run(spec, d, synthetic(spec, d, n_alarms=[(12.1, 1)], fault_thruster=[(12.2, 2)],
                                             spin_from=20.0))
    assert r["loss_of_control"] is True and r["last_yaw_err_max"] > 45.0
    assert 179.0 < r["post_fault_yaw_dev"] <= 180.0      # spinning: the wrapped error goes all the way round
    d0 = free_draw(spec)
    r = reduce_family_run(spec, d0, synthetic(spec, d0, n_alarms=[], fault_thruster=[], offset=0.02, T_sat=True))
    assert r["sk_rms_pos"] == pytest.approx(0.02, rel=1e-9) and r["sk_rms_yaw_deg"] == pytest.approx(0.0, abs=1e-12)
    assert r["saturation_fraction"] == pytest.approx(400 / 4000)
    assert not r["loss_of_control"]
    r = reduce_family_run(spec, d0, synthetic(spec, d0, n_alarms=[], fault_thruster=[], offset=1.5))
    assert r["loss_of_control"] is True and r["last_pos_err_max"] == pytest.approx(1.5)


def test_family_statistics_on_hand_built_rows(spec) -> None:
    d, d0 = faulty_draw(spec, 12.0), free_draw(spec)
    rows = [
        reduce_family_run(spec, d0, synthetic(spec, d0, n_alarms=[], fault_thruster=[])),
        reduce_family_run(spec, replace(d0, index=100), synthetic(spec, d0, n_alarms=[(30.0, 1)], fault_thruster=[])),
        reduce_family_run(spec, d, synthetic(spec, d, n_alarms=[(12.2, 1)], fault_thruster=[(12.3, 2)])),
        reduce_family_run(spec, replace(d, index=101), synthetic(spec, d, n_alarms=[(12.4, 1)],
                                                                 fault_thruster=[(12.5, 4)])),
        reduce_family_run(spec, replace(d, index=102), synthetic(spec, d, n_alarms=[], fault_thruster=[])),
        reduce_family_run(spec, replace(d, index=103), synthetic(spec, d, n_alarms=[], fault_thruster=[], T2=1500.0)),
    ]
    fams = family_stats(rows)
    g = fams["station"]
    assert (g["fault_free_runs"], g["false_alarms"], g["false_alarm_runs"]) == (2, 1, [100])
    assert (g["faulty_runs"], g["significant_faults"]) == (4, 3)
    assert g["detected"] == pytest.approx(2 / 3) and g["isolated_correctly"] == pytest.approx(1 / 3)
    assert g["detection_delay_abrupt"]["median"] == pytest.approx(0.3, abs=1e-9)
    assert g["missed_runs"] == [102] and sorted(g["misisolated_runs"]) == [101, 102]
    assert g["small_faults"]["runs"] == 1 and g["small_faults"]["detected"] == 0.0
    assert fams["all"]["runs"] == 6
    md = summary_markdown(summarize(rows))
    assert "#### Per family" in md and "| station | 6 (0) | 1 / 0 of 2 |" in md
    # grouped by the drawn dimensions too: two noise levels here
    noisy = [dict(r, sigma_xy=0.05, sigma_phi_deg=0.5) if r["index"] in (100, 101) else r for r in rows]
    s = summarize(noisy)
    assert list(s["by_noise"]) == ["0 m / 0 deg", "0.05 m / 0.5 deg"]
    assert s["by_noise"]["0.05 m / 0.5 deg"]["false_alarms"] == 1 and s["by_noise"]["0 m / 0 deg"]["false_alarms"] == 0
    assert s["by_noise"]["0.05 m / 0.5 deg"]["misisolated_runs"] == [101]
    assert "#### Per noise level" in summary_markdown(s) and "#### Per communication step" not in summary_markdown(s)
    # a level with velocity noise is a level of its own, named with it; rows without keep their names
    vel = [dict(r, sigma_xydot=0.01, sigma_phidot_deg=0.2) if r["index"] == 100 else r for r in noisy]
    sv = summarize(vel)
    assert list(sv["by_noise"]) == ["0 m / 0 deg", "0.05 m / 0.5 deg", "0.05 m / 0.5 deg + 0.01 m/s / 0.2 deg/s"]
    assert sv["by_noise"]["0.05 m / 0.5 deg + 0.01 m/s / 0.2 deg/s"]["false_alarm_runs"] == [100]
    assert sv["families"]["station"]["noise"] == [(0.0, 0.0), (0.05, 0.5), (0.05, 0.5, 0.01, 0.2)]
    assert "0.05/0.5/0.01/0.2" in summary_markdown(sv)
    json.dumps(summarize(rows))                     # summary.json is plain JSON


# ---------------------------------------------------------------------------------- end to end

@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return private_fmu_copies(tmp_path_factory.mktemp("fmus"))


def test_a_small_family_campaign_runs_in_worker_processes(fmus, tmp_path: Path) -> None:
    text = SPEC_TEXT.replace("runs = 10", "runs = 2") + f"""
[[family]]
name = "wp"
kind = "waypoints"
runs = 2
radius = 1.0
hold = [1.0, 2.0]
[[family]]
name = "cs"
kind = "current-step"
runs = 2
change_time = [10.0, 20.0]
"""
    text = text.replace("[simulation]", f'[simulation]\nplant = "{fmus[0]}"\ncontroller = "{fmus[1]}"')
    f = tmp_path / "fam.toml"
    f.write_text(text)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "cosim", "campaign", str(f), "--out", str(out), "--workers", "2",
                           "--no-progress"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    rows = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert sorted(r["index"] for r in rows) == list(range(6))
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    assert {r["family"] for r in rows} == {"station", "wp", "cs"}
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["families"]) == {"station", "wp", "cs", "all"}
    assert summary["families"]["all"]["runs"] == 6
    assert "#### Per family" in (out / "summary.md").read_text()
    for png in ("family_rates.png", "family_faults.png", "confusion.png"):
        assert (out / png).stat().st_size > 5000
    wp = [r for r in rows if r["family"] == "wp"]
    assert all(r["n_waypoints"] >= 2 and r["waypoints_reached"] is not None for r in wp)
    cs = [r for r in rows if r["family"] == "cs"]
    assert all(10.0 <= r["change_time"] <= 20.0 for r in cs)


def test_design_conditions_run_at_every_step_and_noise_level(fmus) -> None:
    """One short run per communication step (1, 10, 25 ms) and per noise level of the design
    campaign, in every family: each completes with its row filled in, or - a noisy run on a plant
    without the sensor model - is an error row saying so, never a silently noise-free run."""
    from cosim.campaign import Conditions
    from cosim.campaign.case import RunTask, run_one
    spec = load_campaign(DESIGN_CAMPAIGN)
    short = tuple(replace(f, conditions=replace(f.conditions, horizon=12.0, fault_time=(1.0, 6.0), settle=6.0,
                                                 change_time=(2.0, 5.0), ramp=(1.0, 3.0), hold=(0.5, 1.0),
                                                 radius=0.5))
                  for f in spec.families)
    spec = replace(spec, families=short)
    assert all(isinstance(f.conditions, Conditions) for f in spec.families)
    from cosim.fmu import FMUComponent
    with FMUComponent(fmus[0], PLANT) as p:
        has_sensor = p.has_variable("sensor_sigma_x")
    wanted: dict[tuple, int] = {}
    for i in range(4 * spec.runs):     # past spec.runs the family pattern repeats with new draws
        d = draw_run(spec, i)
        wanted.setdefault(("noise", d.sigma_xy), i)
        if has_sensor or not d.sigma_xy:   # every family at every step, runnable on this plant
            wanted.setdefault((d.kind, d.step, d.fault_kind == "none"), i)
    assert {k[1] for k in wanted if k[0] == "noise"} == {0.0, 0.005, 0.02, 0.05}
    assert {(k[0], k[1]) for k in wanted if k[0] != "noise"} == {
        (kind, h) for kind in ("station", "waypoints", "current-step", "current-ramp") for h in (0.001, 0.01, 0.025)}
    for i in sorted(set(wanted.values())):
        d = draw_run(spec, i)
        row = run_one(RunTask(spec, i, str(fmus[0]), str(fmus[1])))
        if d.sigma_xy and not has_sensor:
            assert row["status"] == "error" and "no sensor model" in row["error"], row
            continue
        assert row["status"] == "ok", row["error"]
        assert row["family"] == d.family and row["step"] == d.step and row["loss_of_control"] is not None
        if d.fault_thruster:
            assert row["fault_size"] is not None and row["alarms_before_fault"] is not None
        else:
            assert row["saturation_fraction"] is not None and row["declared_fault_free"] is not None


def test_the_reference_trajectory_is_the_reference_when_the_controller_has_one(spec) -> None:
    """With x_d, y_d, phi_d recorded the post-fault deviation is measured against them (a fault
    during a move is not charged the distance still to go), and so is loss of control (a mission
    still under way at the end is not lost)."""
    d = faulty_draw(spec, 12.0)
    res = synthetic(spec, d, n_alarms=[(12.1, 1)], fault_thruster=[(12.2, 2)], offset=0.3)
    sp = spec.set_point
    res.columns[f"{CONTROLLER}.x_d"] = np.full_like(res.time, sp[0] + 0.25)
    res.columns[f"{CONTROLLER}.y_d"] = np.full_like(res.time, sp[1])
    res.columns[f"{CONTROLLER}.phi_d"] = np.full_like(res.time, sp[2] + 2 * math.pi)   # wrapped: no error
    r = reduce_family_run(spec, d, res)
    assert r["reference"] == "trajectory"
    assert r["post_fault_pos_dev"] == pytest.approx(0.05, abs=1e-12)
    assert r["post_fault_yaw_dev"] == pytest.approx(0.0, abs=1e-9)
    assert r["last_pos_err_max"] == pytest.approx(0.05, abs=1e-12) and not r["loss_of_control"]
