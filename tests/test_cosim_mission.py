"""Missions and changing conditions in scenarios: waypoints, current schedule, sensor settings,
recording interval. Parsing and validation of every key, then runs of the closed loop over the
built FMUs (short horizons, both stepping backends)."""

from __future__ import annotations

import math
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from fmi_support import private_fmu_copies

from cosim.errors import ScenarioError
from cosim.fmu import FMUComponent
from cosim.master import Master
from cosim.mission import step_at
from cosim.run import simulate
from cosim.scenario import MAX_RECORDED_ROWS, parse_scenario
from cosim.system import CONTROLLER, PLANT, ROV_CONNECTIONS

MISSION = """
name = "mission"
[experiment]
stop = 45.0
step = 0.01
[mission]
position_tolerance = 0.1
yaw_tolerance_deg = 3.0
[[waypoint]]
x = 1.0
y = 1.0
phi_deg = 30.0
hold = 2.0
[[waypoint]]
x = 1.5
y = 0.5
phi_deg = 0.0
hold = 1.0
[[waypoint]]
x = 0.5
y = 0.5
phi_deg = 20.0
at = 33.0
[[current_change]]
time = 12.0
Vcx = -0.2
Vcy = 0.1
[[current_change]]
time = 20.0
Vcx = 0.05
Vcy = 0.25
ramp = 4.0
[fault]
type = "none"
"""


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return private_fmu_copies(tmp_path_factory.mktemp("fmus"))


def run(fmus, text: str, backend: str = "auto", **kw):
    return simulate(parse_scenario(text, "m.toml"), fmus[0], fmus[1], backend=backend, **kw)


# ---------------------------------------------------------------------------------- parsing

def test_every_new_key_is_read() -> None:
    sc = parse_scenario(MISSION + """
[sensor]
sigma_xy = 0.02
sigma_phi_deg = 0.1
bias_x = 0.01
bias_y = -0.02
bias_phi_deg = 0.5
seed = 7
period = 0.02
sigma_xydot = 0.01
sigma_phidot_deg = 0.2
bias_xdot = 0.003
bias_ydot = -0.004
bias_phidot_deg = -0.05
""", "m.toml")
    assert [(w.x, w.y, w.phi_deg, w.hold, w.at) for w in sc.waypoints] == [
        (1.0, 1.0, 30.0, 2.0, None), (1.5, 0.5, 0.0, 1.0, None), (0.5, 0.5, 20.0, None, 33.0)]
    assert (sc.position_tolerance, sc.yaw_tolerance_deg) == (0.1, 3.0)
    assert [(c.time, c.Vcx, c.Vcy, c.ramp) for c in sc.current_changes] == [(12.0, -0.2, 0.1, 0.0),
                                                                          (20.0, 0.05, 0.25, 4.0)]
    p = sc.parameters({})["plant"]
    assert p["sensor_sigma_x"] == p["sensor_sigma_y"] == 0.02
    assert p["sensor_sigma_phi"] == pytest.approx(math.radians(0.1), rel=1e-15)
    assert (p["sensor_bias_x"], p["sensor_bias_y"]) == (0.01, -0.02)
    assert p["sensor_bias_phi"] == pytest.approx(math.radians(0.5), rel=1e-15)
    assert (p["sensor_seed"], p["sensor_period"]) == (7, 0.02)
    assert p["sensor_sigma_xdot"] == p["sensor_sigma_ydot"] == 0.01
    assert p["sensor_sigma_phidot"] == pytest.approx(math.radians(0.2), rel=1e-15)
    assert (p["sensor_bias_xdot"], p["sensor_bias_ydot"]) == (0.003, -0.004)
    assert p["sensor_bias_phidot"] == pytest.approx(math.radians(-0.05), rel=1e-15)
    # position keys alone pass no velocity parameter (a plant without velocity channels still runs)
    pos_all = parse_scenario("[sensor]\nsigma_xy = 0.02\n", "m.toml").parameters({})
    pos = pos_all["plant"]
    assert pos["sensor_sigma_x"] == 0.02 and not any(k.endswith("dot") for k in pos)
    assert not any(k.startswith("sigma_vel") for k in pos_all["controller"])
    # velocity noise is told to the controller (sigma_vel1..3, rad/s for the yaw rate) ...
    ctl = sc.parameters({})["controller"]
    assert (ctl["sigma_vel1"], ctl["sigma_vel2"]) == (0.01, 0.01)
    assert ctl["sigma_vel3"] == pytest.approx(math.radians(0.2), rel=1e-15)
    # ... unless [controller] says otherwise (here: not used)
    mine = parse_scenario("[sensor]\nsigma_xydot = 0.01\n[controller]\nsigma_vel1 = 0.0\n", "m.toml")
    assert mine.parameters({})["controller"]["sigma_vel1"] == 0.0
    assert mine.parameters({})["controller"]["sigma_vel2"] == 0.01
    # the first waypoint is the controller's set point from the start; its nominal current stays
    c = sc.parameters({})["controller"]
    assert (c["x_ref"], c["y_ref"], c["Vcx"], c["Vcy"]) == (1.0, 1.0, 0.1, 0.1)


def test_defaults_and_recording_keys() -> None:
    sc = parse_scenario("[[waypoint]]\nx = 2.0\ny = 0.0\nphi_deg = 0.0\nhold = 0\n", "m.toml")
    assert (sc.position_tolerance, sc.yaw_tolerance_deg) == (0.1, 3.0)
    assert sc.sensor is None and "sensor_sigma_x" not in sc.parameters({})["plant"]
    assert sc.record_steps(0.01) == 1
    assert parse_scenario("[experiment]\nstep = 0.01\nrecord_every = 25\n").record_steps(0.01) == 25
    assert parse_scenario("[experiment]\nstep = 0.01\nrecord_interval = 0.5\n").record_steps(0.01) == 50
    # the step cap is gone: 8 h at 10 ms, one row per second
    sc = parse_scenario("[experiment]\nstep = 0.01\nstop = 28800.0\nrecord_interval = 1.0\n")
    assert sc.record_steps(0.01) == 100 and sc.stop == 28800.0


def test_a_scenario_without_the_new_tables_has_no_supervisor() -> None:
    assert parse_scenario("[experiment]\nstop = 10.0\n").supervisor() is None


WP = "[[waypoint]]\nx = 1.0\ny = 1.0\nphi_deg = 0.0\n"


@pytest.mark.parametrize("text, words", [
    (WP, ["[[waypoint]] #1", "either hold", "or at"]),
    (WP + "hold = 1.0\nat = 5.0\n", ["[[waypoint]] #1", "not both"]),
    (WP + "hold = -1.0\n", ["[[waypoint]] #1", "hold must be >= 0"]),
    (WP + "at = 200.0\n", ["[[waypoint]] #1", "at = 200 s", "[start, stop)"]),
    (WP + "at = 50.0\n" + WP + "at = 40.0\n", ["[[waypoint]] #2", "after the previous"]),
    ("[[waypoint]]\nx = 1.0\nphi_deg = 0.0\nhold = 1\n", ["[[waypoint]] #1", "y is missing"]),
    (WP + "hold = 1\nspeed = 2\n", ["[[waypoint]] #1", "unknown key 'speed'"]),
    (WP + "hold = true\n", ["[[waypoint]] #1", "hold must be a number", "bool"]),
    (WP + "hold = nan\n", ["[[waypoint]] #1", "hold must be finite"]),
    ("waypoint = 3\n", ["waypoint must be an array of tables"]),
    ("[waypoint]\nx = 1\n", ["waypoint must be an array of tables"]),
    ("[mission]\nposition_tolerance = 0.2\n", ["[mission]", "needs [[waypoint]]"]),
    (WP + "hold = 1\n[mission]\nposition_tolerance = 0\n", ["[mission]", "must be > 0"]),
    (WP + "hold = 1\n[mission]\nradius = 1\n", ["[mission]", "unknown key 'radius'"]),
    ("[[current_change]]\ntime = 10.0\nVcx = 0.1\n", ["[[current_change]] #1", "Vcy is missing"]),
    ("[[current_change]]\ntime = 10.0\nVcx = 0.1\nVcy = 0.0\nramp = -1\n", ["#1", "ramp must be >= 0"]),
    ("[[current_change]]\ntime = 160.0\nVcx = 0.1\nVcy = 0.0\n", ["#1", "time = 160 s", "[start, stop)"]),
    ("[[current_change]]\ntime = 10.0\nVcx = 0.1\nVcy = 0.0\nramp = 5\n"
     "[[current_change]]\ntime = 12.0\nVcx = 0.0\nVcy = 0.0\n", ["#2", "before the previous change ends (15 s)"]),
    ("[[current_change]]\ntime = 10.0\nVcx = '0.1'\nVcy = 0.0\n", ["#1", "Vcx must be a number", "str"]),
    ("[sensor]\nsigma_xy = -0.1\n", ["[sensor]", "sigma_xy must be >= 0"]),
    ("[sensor]\nsigma_phi_deg = -1\n", ["[sensor]", "sigma_phi_deg must be >= 0"]),
    ("[sensor]\nperiod = 0\n", ["[sensor]", "period must be > 0"]),
    ("[sensor]\nsigma_xydot = -0.01\n", ["[sensor]", "sigma_xydot must be >= 0"]),
    ("[sensor]\nsigma_phidot_deg = -0.5\n", ["[sensor]", "sigma_phidot_deg must be >= 0"]),
    ("[sensor]\nbias_ydot = nan\n", ["[sensor]", "bias_ydot must be finite"]),
    ("[sensor]\nbias_phidot_deg = \"1\"\n", ["[sensor]", "bias_phidot_deg must be a number"]),
    ("[sensor]\nseed = -3\n", ["[sensor]", "seed must be a whole number"]),
    ("[sensor]\nseed = 1.5\n", ["[sensor]", "seed must be an integer"]),
    ("[sensor]\nnoise = 1\n", ["[sensor]", "unknown key 'noise'"]),
    ("[experiment]\nrecord_every = 0\n", ["[experiment]", "record_every must be a whole number"]),
    ("[experiment]\nrecord_every = 2.5\n", ["[experiment]", "record_every must be an integer"]),
    ("[experiment]\nrecord_interval = -1.0\n", ["[experiment]", "record_interval must be > 0"]),
    ("[experiment]\nstep = 0.01\nrecord_interval = 0.015\n", ["[experiment]", "whole number >= 1 of steps"]),
    ("[experiment]\nstep = 0.01\nrecord_interval = 0.005\n", ["[experiment]", "whole number >= 1 of steps"]),
    ("[experiment]\nrecord_every = 2\nrecord_interval = 0.1\n", ["[experiment]", "not both"]),
    ("[experiment]\nstep = 0.01\nstop = 28800.0\n", ["[experiment]", "2880000 steps", "limit is 1000000 recorded rows",
                                                    "record_every"]),
    ("[experiment]\nstep = 0.01\nstop = 28800.0\nrecord_every = 2\n", ["1440000 rows kept at every 2th"]),
])
def test_invalid_mission_keys_name_the_problem(text: str, words: list[str]) -> None:
    with pytest.raises(ScenarioError) as ei:
        parse_scenario(text, "bad.toml")
    msg = str(ei.value)
    assert msg.startswith("scenario bad.toml: ") and "\n" not in msg
    for w in words:
        assert w in msg, msg


def test_recorded_row_cap_is_exact() -> None:
    k = 3
    stop = MAX_RECORDED_ROWS * k * 0.01
    sc = parse_scenario(f"[experiment]\nstep = 0.01\nstop = {stop!r}\nrecord_every = {k}\n", "long.toml")
    with pytest.raises(ScenarioError, match="limit is 1000000 recorded rows"):
        sc.with_overrides(stop=stop + 0.01 * k)


@pytest.mark.parametrize("value", ["0.5", "1", "0"])
def test_a_boolean_override_takes_only_true_or_false(fmus, value: str) -> None:
    """Issue 12 item 4: 0.5 (or 1) for a Boolean parameter was taken as true."""
    with pytest.raises(ScenarioError, match=r"\[controller\] fdi_enabled is a Boolean .* true or false, not"):
        run(fmus, f"[experiment]\nstop = 0.1\n[controller]\nfdi_enabled = {value}\n")


def test_a_boolean_override_true_false_runs(fmus) -> None:
    r = run(fmus, "[experiment]\nstop = 0.1\n[controller]\nfdi_enabled = false\n")
    assert r.completed


def test_sensor_settings_reach_the_plant_or_are_refused(fmus) -> None:
    """With the plant's sensor model the measured outputs carry the noise; an FMU without one is
    refused with the reason, not run noise-free."""
    text = "[experiment]\nstop = 1.0\n[sensor]\nsigma_xy = 0.02\nsigma_phi_deg = 0.1\nseed = 3\n"
    with FMUComponent(fmus[0], PLANT) as p:
        has_sensor = p.has_variable("sensor_sigma_x") and p.has_variable("x_meas")
    if not has_sensor:
        with pytest.raises(ScenarioError, match=r"\[sensor\] the plant FMU has no sensor model \(sensor_sigma_x"):
            run(fmus, text)
        return
    r = run(fmus, text)
    noise = r[f"{PLANT}.x_meas"] - r[f"{PLANT}.x"]
    assert 0.01 < float(np.std(noise[1:])) < 0.03
    # the velocity keys reach the velocity channels, and leave x_meas's noise as it was
    # (the controller told not to use them, so that the vehicle moves as in the first run)
    v = run(fmus, text + "sigma_xydot = 0.01\nsigma_phidot_deg = 0.5\nbias_ydot = 0.2\n"
            "[controller]\nsigma_vel1 = 0.0\nsigma_vel2 = 0.0\nsigma_vel3 = 0.0\n")
    assert np.array_equal(v[f"{PLANT}.x_meas"] - v[f"{PLANT}.x"], noise)
    assert 0.005 < float(np.std((v[f"{PLANT}.xdot_meas"] - v[f"{PLANT}.x_dot"])[1:])) < 0.015
    assert 0.5 * math.radians(0.5) < float(np.std((v[f"{PLANT}.phidot_meas"] - v[f"{PLANT}.phi_dot"])[1:])) \
        < 1.5 * math.radians(0.5)
    dy = (v[f"{PLANT}.ydot_meas"] - v[f"{PLANT}.y_dot"])[1:]  # sigma_xydot is on y_dot too; 5 standard errors:
    assert abs(float(np.mean(dy)) - 0.2) < 5 * 0.01 / math.sqrt(len(dy))


# ---------------------------------------------------------------------------------- missions

@pytest.fixture(scope="module")
def mission_runs(fmus):
    return {b: run(fmus, MISSION, backend=b) for b in ("auto", "python")}


def test_waypoints_switch_on_arrival_plus_hold_and_at(mission_runs) -> None:
    r = mission_runs["auto"]
    assert r.completed
    wps = r.supervision["waypoints"]
    t, h = r.time, r.step_size
    x, y, phi = r[f"{PLANT}.x"], r[f"{PLANT}.y"], r[f"{PLANT}.phi"]
    poses = [(1.0, 1.0, 30.0), (1.5, 0.5, 0.0), (0.5, 0.5, 20.0)]
    for i, (wx, wy, wphi) in enumerate(poses):
        assert wps[i]["activated_s"] is not None and wps[i]["arrived_s"] is not None, wps
        # arrival: the first recorded true pose within 0.1 m / 3 deg since the waypoint became active
        a = int(round(wps[i]["activated_s"] / h))
        inside = (np.hypot(x - wx, y - wy) <= 0.1) & (np.abs(phi - math.radians(wphi)) <= math.radians(3.0))
        first = a + int(np.flatnonzero(inside[a:])[0])
        assert wps[i]["arrived_s"] == pytest.approx(t[first], abs=1e-9)
    assert wps[0]["activated_s"] == 0.0
    assert wps[1]["activated_s"] == pytest.approx(wps[0]["arrived_s"] + 2.0, abs=1e-9)   # hold = 2 s
    assert wps[2]["activated_s"] == pytest.approx(33.0, abs=1e-9)                       # at = 33 s
    assert wps[1]["arrived_s"] + 1.0 < 33.0   # the `at` waypoint waited although waypoint 2's hold had ended
    # the controller received each waypoint as x_ref, y_ref, phi_ref (recorded row n: over step n-1 -> n)
    xr, yr, pr = (r[f"{CONTROLLER}.{v}"] for v in ("x_ref", "y_ref", "phi_ref"))
    for i, (wx, wy, wphi) in enumerate(poses):
        a = int(round(wps[i]["activated_s"] / h))
        b = int(round(wps[i + 1]["activated_s"] / h)) if i + 1 < len(poses) else len(t) - 1
        assert np.all(xr[a + 1:b + 1] == wx) and np.all(yr[a + 1:b + 1] == wy)
        assert np.allclose(pr[a + 1:b + 1], math.radians(wphi), rtol=0, atol=1e-15)


def test_current_steps_and_ramps_reach_the_plant(fmus, mission_runs) -> None:
    """Read back from the plant FMU (its Vcx, Vcy recorded every step): row n is the value used
    over step n-1 -> n."""
    r = mission_runs["auto"]
    t, vx, vy = r.time, r[f"{PLANT}.Vcx"], r[f"{PLANT}.Vcy"]

    def at(time: float) -> int:
        return int(round(time / r.step_size))
    assert np.all(vx[1:at(12.0) + 1] == 0.1) and np.all(vy[1:at(12.0) + 1] == 0.1)
    assert np.all(vx[at(12.0) + 1:at(20.0) + 1] == -0.2) and np.all(vy[at(12.0) + 1:at(20.0) + 1] == 0.1)
    mid = at(22.0) + 1          # the step from 22 s: halfway through the 4-s ramp
    assert vx[mid] == pytest.approx(-0.2 + 0.5 * 0.25, abs=1e-12)
    assert vy[mid] == pytest.approx(0.1 + 0.5 * 0.15, abs=1e-12)
    ramp = vx[at(20.0) + 1:at(24.0) + 1]
    assert np.all(np.diff(ramp) > 0)                      # monotone towards the target
    assert np.all(vx[at(24.0) + 1:] == 0.05) and np.all(vy[at(24.0) + 1:] == 0.25)   # exactly the target
    # and the plant moves differently from then on: the same mission without the schedule is the
    # same run bit for bit up to the first change, another one after it
    still = run(fmus, MISSION.split("[[current_change]]")[0] + "[fault]\ntype = \"none\"\n")
    n12 = at(12.0)
    assert np.array_equal(still[f"{PLANT}.x"][:n12 + 1], r[f"{PLANT}.x"][:n12 + 1])
    dev = np.hypot(still[f"{PLANT}.x"] - r[f"{PLANT}.x"], still[f"{PLANT}.y"] - r[f"{PLANT}.y"])
    assert dev[n12 + 1] > 0 and dev[at(14.0)] > 1e-4
    assert t[at(14.0)] == pytest.approx(14.0)


def test_mission_runs_are_bit_identical_between_backends(mission_runs) -> None:
    a, b = mission_runs["auto"], mission_runs["python"]
    assert a.completed and b.completed
    assert a.columns.keys() == b.columns.keys()
    for k in a.columns:
        assert np.array_equal(a[k], b[k]), k
    assert a.supervision == b.supervision


def test_jacobi_mission_is_bit_identical_between_backends(fmus) -> None:
    text = MISSION.replace("step = 0.01", "step = 0.01\nexchange = \"jacobi\"").replace("stop = 45.0", "stop = 35.0")
    a, b = run(fmus, text, "compiled"), run(fmus, text, "python")
    for k in a.columns:
        assert np.array_equal(a[k], b[k]), k


def test_a_hold_of_zero_switches_on_the_arrival_step(fmus) -> None:
    text = ("[experiment]\nstop = 25.0\nstep = 0.01\n[fault]\ntype = \"none\"\n"
            "[[waypoint]]\nx = 0.5\ny = 0.0\nphi_deg = 0.0\nhold = 0.0\n"
            "[[waypoint]]\nx = 0.5\ny = 0.5\nphi_deg = 10.0\nhold = 0.0\n")
    r = run(fmus, text)
    wps = r.supervision["waypoints"]
    assert wps[0]["arrived_s"] is not None
    assert wps[1]["activated_s"] == wps[0]["arrived_s"]


# ---------------------------------------------------------------------------------- recording

def test_kept_rows_equal_those_of_a_full_recording(fmus) -> None:
    base = MISSION.replace("stop = 45.0", "stop = 36.07")
    full = run(fmus, base)
    for key, k in (("record_every = 7", 7), ("record_interval = 0.07", 7)):
        part = run(fmus, base.replace("step = 0.01", f"step = 0.01\n{key}"))
        assert part.record_every == k
        idx = np.r_[np.arange(0, len(full.time), k), len(full.time) - 1]
        idx = np.unique(idx)
        np.testing.assert_array_equal(part.time, full.time[idx])
        for c in full.columns:
            assert np.array_equal(part[c], full[c][idx]), c
        assert part.supervision == full.supervision


def test_memory_is_bounded_by_the_kept_rows(fmus) -> None:
    """300 s at 10 ms: a full record is ~30000 rows x ~40 columns (~10 MB); with one row per
    10 s and a window of 500 rows the run allocates a small fraction of it."""
    with FMUComponent(fmus[0], PLANT) as p, FMUComponent(fmus[1], CONTROLLER) as c:
        m = Master([c, p], ROV_CONNECTIONS, order=[CONTROLLER, PLANT])
        tracemalloc.start()
        r = m.run(300.0, 0.01, chunk=500, record_every=1000)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    assert r.completed and len(r.time) == 31 and r.time[-1] == 300.0
    full_bytes = 30001 * 8 * len(r.columns)
    assert peak < full_bytes / 10, (peak, full_bytes)


def test_step_at_rounds_communication_points() -> None:
    assert step_at(0.3, 0.0, 0.01) == 30            # 0.3/0.01 = 29.999999999999996
    assert step_at(0.305, 0.0, 0.01) == 31
    assert step_at(-1.0, 0.0, 0.01) == 0


def test_run_results_show_the_mission_path(fmus, tmp_path: Path) -> None:
    from cosim.plots import waypoints_of
    from cosim.run import write_outputs
    text = MISSION.replace('[fault]\ntype = "none"', '[fault]\nthruster = 3\ntype = "stuck"\ntime = 15.0\nvalue = 1000.0')
    sc = parse_scenario(text, "m.toml")
    r = simulate(sc, fmus[0], fmus[1])
    assert [tuple(round(v, 9) for v in w) for w in waypoints_of(r.columns, sc.set_point)] == [
        (1.0, 1.0, round(math.radians(30.0), 9)), (1.5, 0.5, 0.0), (0.5, 0.5, round(math.radians(20.0), 9))]
    out = write_outputs(r, sc, tmp_path)
    path = tmp_path / "fig6_path.png"
    assert path in out.figures and path.stat().st_size > 10_000
    assert "fig6_path.png" in (tmp_path / "report.md").read_text()
    import json
    mission = json.loads((tmp_path / "summary.json").read_text())["mission"]
    assert [w["activated_s"] for w in mission["waypoints"]] == [w["activated_s"] for w in r.supervision["waypoints"]]


def test_the_shipped_mission_example_runs(fmus) -> None:
    from cosim.scenario import load_scenario, default_scenario_path
    sc = load_scenario(default_scenario_path().with_name("mission.toml"))
    assert len(sc.waypoints) == 4 and len(sc.current_changes) == 2 and sc.record_steps(0.01) == 5
    r = simulate(sc, fmus[0], fmus[1])
    assert r.completed and len(r.time) == 4001
    assert all(w["activated_s"] is not None for w in r.supervision["waypoints"])


def test_yaw_arrival_takes_the_short_way_round(fmus) -> None:
    """The controller wraps its yaw error: from 0 deg a waypoint at 350 deg is reached at -10 deg."""
    from cosim.mission import wrap_pi
    assert np.allclose(wrap_pi(np.array([math.radians(-370.0), math.pi, -math.pi])),
                       [math.radians(-10.0), math.pi, math.pi])
    text = ("[experiment]\nstop = 30.0\nstep = 0.01\n[fault]\ntype = \"none\"\n"
            "[[waypoint]]\nx = 0.3\ny = 0.0\nphi_deg = 350.0\nhold = 1.0\n"
            "[[waypoint]]\nx = 0.0\ny = 0.0\nphi_deg = 0.0\nhold = 1.0\n")
    r = run(fmus, text)
    wps = r.supervision["waypoints"]
    assert wps[0]["arrived_s"] is not None and wps[1]["activated_s"] is not None, wps
    k = int(round(wps[0]["arrived_s"] / r.step_size))
    assert abs(math.degrees(r[f"{PLANT}.phi"][k]) + 10.0) <= 3.0   # at -10 deg, not 350


@pytest.mark.parametrize("backend", ["compiled", "python"])
def test_the_stepping_window_changes_no_value(fmus, backend: str) -> None:
    """The master steps through a window of chunk + 1 rows: any window gives the same run."""
    out = []
    for chunk in (2000, 7, 1):
        with FMUComponent(fmus[0], PLANT) as p, FMUComponent(fmus[1], CONTROLLER) as c:
            m = Master([c, p], ROV_CONNECTIONS, order=[CONTROLLER, PLANT], backend=backend)
            out.append(m.run(3.0, 0.01, chunk=chunk, parameters={PLANT: {"fault_thruster": 1, "fault_type": 1,
                                                                           "fault_time": 1.5, "fault_value": 1500.0}}))
    for r in out[1:]:
        assert r.completed and len(r.time) == 301
        for k in out[0].columns:
            assert np.array_equal(out[0][k], r[k]), k


def test_a_run_that_fails_keeps_its_last_step_also_between_kept_rows(fmus) -> None:
    for backend in ("compiled", "python"):
        with FMUComponent(fmus[0], PLANT) as p, FMUComponent(fmus[1], CONTROLLER) as c:
            def progress(done: int, total: int) -> None:
                if done == 500:
                    p._raw("fmi2Terminate")
            m = Master([c, p], ROV_CONNECTIONS, order=[CONTROLLER, PLANT], backend=backend)
            r = m.run(10.0, 0.01, chunk=250, record_every=7, progress=progress)
        assert not r.completed and r.steps_done == 500 and r.stopped_in == PLANT
        assert r.time[-1] == pytest.approx(5.0) and r.time[-2] == pytest.approx(4.97)


def test_cli_record_every_keeps_a_long_run_in_bounded_rows(tmp_path: Path) -> None:
    import subprocess
    import sys
    root = Path(__file__).resolve().parents[1]
    cmd = [sys.executable, "-m", "cosim", "run", "--stop", "2000", "--no-plots", "--out", str(tmp_path)]
    refused = subprocess.run(cmd[:5] + ["20000"] + cmd[6:], capture_output=True, text=True, cwd=root)
    assert refused.returncode == 2 and "--record-every" in refused.stderr
    p = subprocess.run(cmd + ["--record-every", "100"], capture_output=True, text=True, cwd=root, timeout=300)
    assert p.returncode == 0, p.stderr
    lines = (tmp_path / "results.csv").read_text().splitlines()
    assert len(lines) == 1 + 2001 and lines[-1].startswith("2000")
