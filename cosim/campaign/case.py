"""One campaign run: draw, simulate the closed loop, reduce to one result row.

:func:`run_one` is what executors ship to workers: it takes a :class:`RunTask`, never raises for
a failed simulation (the row says ``status = "error"`` and why) and returns a flat, JSON-ready dict.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from .shipping import resolve
from .spec import NOMINAL, CampaignSpec, RunDraw, draw_run, family_of_draw
from ..mission import wrap_pi

__all__ = ["RunTask", "run_one", "simulate", "reduce_run", "reduce_family_run", "ROW_FIELDS", "PLANT_RECORD",
           "CONTROLLER_RECORD", "CONTROLLER_OPTIONAL", "SIGNIFICANT_FAULT", "LOSS_WINDOW"]

log = logging.getLogger(__name__)

PLANT_RECORD = ["x", "y", "phi", "T1_actual", "T2_actual", "T3_actual", "T4_actual"]
CONTROLLER_RECORD = ["T1", "T2", "T3", "T4", "fault_detected", "fault_thruster", "t_detect",
                     "t_isolate", "fault_estimate"]

#: Recorded in family campaigns when the controller FMU has them (the realistic-conditions
#: controller): its reference trajectory and the FDI state.
CONTROLLER_OPTIONAL = ["x_d", "y_d", "phi_d", "ref_arrived", "fdi_state", "n_alarms", "n_unexplained"]

#: Faults whose size |T-bar - T_cmd(t_f)| is at least this count for detection and isolation [N].
SIGNIFICANT_FAULT = 1000.0
#: Loss of control is looked for over the last this many seconds of a run.
LOSS_WINDOW = 10.0
LOSS_POSITION = 1.0          # m
LOSS_YAW_DEG = 45.0

#: Columns of a result row, in file order.
ROW_FIELDS = [
    "index", "status", "error", "fault_kind", "fault_thruster", "fault_type", "fault_time",
    "fault_value", "fault_tau", "current_speed", "current_direction_deg", "Vcx", "Vcy",
    *NOMINAL, "detected", "t_detect", "detection_delay", "false_alarm", "isolated",
    "t_isolate", "isolation_delay", "correct_isolation", "fault_estimate", "fault_actual_end",
    "fault_size", "max_pos_dev", "max_yaw_dev", "final_pos_err", "wall_time", "cpu_time",
    # family campaigns
    "family", "kind", "step", "sigma_xy", "sigma_phi_deg", "n_waypoints", "waypoints_reached",
    "change_time", "change_ramp", "Vcx_after", "Vcy_after", "n_alarms", "n_unexplained", "alarms_before_fault",
    "declared_fault_free", "significant", "abrupt", "post_fault_pos_dev", "post_fault_yaw_dev",
    "loss_of_control", "last_pos_err_max", "last_yaw_err_max", "sk_rms_pos", "sk_rms_yaw_deg",
    "saturation_fraction", "reference",
    # velocity channels of the sensor (a DVL-aided INS; None when the run has no velocity noise)
    "sigma_xydot", "sigma_phidot_deg",
]


@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run (picklable)."""

    spec: CampaignSpec
    index: int
    plant: str
    controller: str
    backend: str = "auto"     # "auto" (compiled loop if it builds), "compiled" or "python"
    validate: bool = False    # the parent validated the FMUs once already


def _backend(name: str) -> Any:
    if name in ("auto", "compiled"):
        from ..fastloop import CompiledBackend
        return CompiledBackend()
    return name


def parameters_for(spec: CampaignSpec, draw: RunDraw) -> dict[str, dict[str, float | int]]:
    """Start values per component for one run (names of DESIGN.md section 4)."""
    from ..system import CONTROLLER, PLANT
    plant: dict[str, float | int] = dict(draw.plant_parameters)
    plant.update(Vcx=draw.Vcx, Vcy=draw.Vcy, fault_thruster=draw.fault_thruster,
                 fault_type=draw.fault_type, fault_time=draw.fault_time,
                 fault_value=draw.fault_value, fault_tau=draw.fault_tau)
    x_ref, y_ref, phi_ref = spec.set_point
    ctrl: dict[str, float | int] = {"x_ref": x_ref, "y_ref": y_ref, "phi_ref": phi_ref}
    if spec.controller_knows_current:
        ctrl.update(Vcx=draw.Vcx, Vcy=draw.Vcy)
    return {PLANT: plant, CONTROLLER: ctrl}


def family_parameters(spec: CampaignSpec, draw: RunDraw, plant_has_sensor: bool,
                      plant_has_velocity: bool | None = None,
                      controller_has_velocity: bool = False) -> dict[str, dict[str, float | int]]:
    """Start values of a family run: the old-style ones, the set point the run starts with and the
    sensor model (refused on a plant without one when the run has noise; velocity noise, refused on
    a plant without velocity channels, is passed only when the run has some).  A controller with
    velocity aiding is told the measured velocity's noise (sigma_vel1..3), as its user would set it
    from the sensor's datasheet; one without runs position-only."""
    from ..system import CONTROLLER, PLANT
    params = parameters_for(spec, draw)
    fam = family_of_draw(spec, draw)
    assert fam is not None
    x_ref, y_ref, phi_ref = draw.waypoints[0].pose if draw.waypoints else (draw.set_point or spec.set_point)
    params[CONTROLLER].update(x_ref=x_ref, y_ref=y_ref, phi_ref=phi_ref)
    velocity = bool(draw.sigma_xydot or draw.sigma_phidot_deg)
    if draw.sigma_xy or draw.sigma_phi_deg or velocity:
        if not plant_has_sensor:
            raise RuntimeError(f"the plant FMU has no sensor model (sensor_sigma_x missing): run {draw.index} "
                               f"needs sensor noise {draw.sigma_xy:g} m / {draw.sigma_phi_deg:g} deg")
        params[PLANT].update(sensor_sigma_x=draw.sigma_xy, sensor_sigma_y=draw.sigma_xy,
                             sensor_sigma_phi=math.radians(draw.sigma_phi_deg), sensor_seed=draw.sensor_seed,
                             sensor_period=fam.conditions.sensor_period)
    if velocity:
        if not (plant_has_sensor if plant_has_velocity is None else plant_has_velocity):
            raise RuntimeError(f"the plant FMU has no velocity channels (sensor_sigma_xdot missing): run {draw.index} "
                               f"needs velocity noise {draw.sigma_xydot:g} m/s / {draw.sigma_phidot_deg:g} deg/s")
        params[PLANT].update(sensor_sigma_xdot=draw.sigma_xydot, sensor_sigma_ydot=draw.sigma_xydot,
                             sensor_sigma_phidot=math.radians(draw.sigma_phidot_deg))
        if controller_has_velocity:
            params[CONTROLLER].update(sigma_vel1=draw.sigma_xydot, sigma_vel2=draw.sigma_xydot,
                                      sigma_vel3=math.radians(draw.sigma_phidot_deg))
    return params


def _simulate_family(task: RunTask, draw: RunDraw) -> tuple[RunDraw, Any]:
    from ..fmu import FMUComponent
    from ..master import Master
    from ..mission import MissionSupervisor
    from ..system import CONTROLLER, PLANT, connections_of

    spec = task.spec
    fam = family_of_draw(spec, draw)
    assert fam is not None and draw.step is not None and draw.horizon is not None
    c = fam.conditions
    with FMUComponent(task.plant, PLANT, validate=task.validate) as plant, \
            FMUComponent(task.controller, CONTROLLER, validate=task.validate) as ctrl:
        record = {PLANT: list(PLANT_RECORD),
                  CONTROLLER: CONTROLLER_RECORD + [v for v in CONTROLLER_OPTIONAL if ctrl.has_variable(v)]}
        if draw.sigma_xy or draw.sigma_phi_deg:
            record[PLANT] += [v for v in ("x_meas", "y_meas", "phi_meas") if plant.has_variable(v)]
        if draw.sigma_xydot or draw.sigma_phidot_deg:
            record[PLANT] += [v for v in ("xdot_meas", "ydot_meas", "phidot_meas") if plant.has_variable(v)]
        sup = None
        if draw.waypoints or draw.changes:
            sup = MissionSupervisor(draw.waypoints, draw.changes, draw.set_point or spec.set_point,
                                    (draw.Vcx, draw.Vcy), c.position_tolerance, c.yaw_tolerance_deg)
        params = family_parameters(spec, draw, plant.has_variable("sensor_sigma_x"),
                                   plant.has_variable("sensor_sigma_xdot"), ctrl.has_variable("sigma_vel1"))
        comps = {PLANT: plant, CONTROLLER: ctrl}
        conns = connections_of(comps)
        master = Master([plant, ctrl], conns, order=[CONTROLLER, PLANT], record=record,
                        backend=_backend(task.backend))
        every = max(1, int(round(c.record_interval / draw.step)))
        result = master.run(draw.horizon, draw.step, parameters=params, record_every=every, supervisor=sup)
        t_max = ctrl.start_value("T_max")
        result.supervision["T_max"] = float(t_max) if t_max is not None else None
    return draw, result


def simulate(task: RunTask) -> tuple[RunDraw, Any]:
    """Runs one draw through the master; returns the draw and the master's RunResult."""
    from ..fmu import FMUComponent
    from ..master import Master
    from ..system import CONTROLLER, PLANT, connections_of

    spec = task.spec
    draw = draw_run(spec, task.index)
    if spec.families:
        return _simulate_family(task, draw)
    with FMUComponent(task.plant, PLANT, validate=task.validate) as plant, \
            FMUComponent(task.controller, CONTROLLER, validate=task.validate) as ctrl:
        comps = {PLANT: plant, CONTROLLER: ctrl}
        master = Master([plant, ctrl], connections_of(comps),
                        order=[CONTROLLER, PLANT], record={PLANT: PLANT_RECORD, CONTROLLER: CONTROLLER_RECORD},
                        backend=_backend(task.backend))
        result = master.run(spec.horizon, spec.step, parameters=parameters_for(spec, draw))
    return draw, result


def _last(result: Any, key: str) -> float:
    return float(result[key][-1])


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def reduce_run(spec: CampaignSpec, draw: RunDraw, result: Any) -> dict[str, Any]:
    """The result row of a run (see ROW_FIELDS and docs/campaign.md for the definitions)."""
    from ..system import CONTROLLER, PLANT
    row: dict[str, Any] = {k: None for k in ROW_FIELDS}
    row.update(index=draw.index, fault_kind=draw.fault_kind, fault_thruster=draw.fault_thruster,
               fault_type=draw.fault_type, fault_time=draw.fault_time if draw.fault_thruster else None,
               fault_value=draw.fault_value if draw.fault_thruster else None,
               fault_tau=draw.fault_tau if draw.fault_kind == "incipient" else None,
               current_speed=draw.current_speed,
               current_direction_deg=math.degrees(draw.current_direction) % 360.0,
               Vcx=draw.Vcx, Vcy=draw.Vcy, **draw.plant_parameters)
    row["status"] = "ok" if result.completed else "error"
    row["error"] = None if result.completed else result.stop_message()
    row["wall_time"] = result.wall_time
    t = result.time
    if len(t) < 2:
        return row
    faulty = draw.fault_thruster != 0
    t_detect = _last(result, f"{CONTROLLER}.t_detect")
    t_isolate = _last(result, f"{CONTROLLER}.t_isolate")
    detected = bool(result[f"{CONTROLLER}.fault_detected"][-1]) or t_detect >= 0
    isolated = int(result[f"{CONTROLLER}.fault_thruster"][-1])
    row["t_detect"] = t_detect if t_detect >= 0 else None
    row["t_isolate"] = t_isolate if t_isolate >= 0 else None
    row["isolated"] = isolated
    if faulty:
        # A detection before the fault happened is a false alarm, not a detection of this fault.
        early = detected and t_detect < draw.fault_time
        row["false_alarm"] = early
        row["detected"] = detected and not early
        if row["detected"]:
            row["detection_delay"] = t_detect - draw.fault_time
        if isolated and t_isolate >= draw.fault_time:
            row["isolation_delay"] = t_isolate - draw.fault_time
        row["correct_isolation"] = isolated == draw.fault_thruster
        j = draw.fault_thruster
        actual = result[f"{PLANT}.T{j}_actual"]
        # Size of the step the fault makes in thruster j's actual thrust: T-bar minus the thrust
        # just before the fault (for incipient faults the size it converges to).
        k_before = max(0, min(len(t) - 1, int(math.floor((draw.fault_time - t[0]) / spec.step))))
        row["fault_size"] = abs(draw.fault_value - float(actual[k_before]))
        row["fault_actual_end"] = float(actual[-1])
        if isolated:
            row["fault_estimate"] = _finite_or_none(_last(result, f"{CONTROLLER}.fault_estimate"))
        t_from = draw.fault_time
    else:
        row["false_alarm"] = detected
        row["detected"] = False
        row["correct_isolation"] = isolated == 0
        row["fault_size"] = 0.0
        t_from = spec.settle
    x_ref, y_ref, phi_ref = spec.set_point
    sel = t >= t_from
    if np.any(sel):
        ex = result[f"{PLANT}.x"][sel] - x_ref
        ey = result[f"{PLANT}.y"][sel] - y_ref
        ephi = result[f"{PLANT}.phi"][sel] - phi_ref
        row["max_pos_dev"] = _finite_or_none(float(np.max(np.hypot(ex, ey))))
        row["max_yaw_dev"] = _finite_or_none(math.degrees(float(np.max(np.abs(ephi)))))
        row["final_pos_err"] = _finite_or_none(float(np.hypot(ex[-1], ey[-1])))
    return row


def _first(mask: np.ndarray) -> int | None:
    hit = np.flatnonzero(mask)
    return int(hit[0]) if hit.size else None


Series = tuple[np.ndarray, np.ndarray, np.ndarray]


def _references(spec: CampaignSpec, draw: RunDraw, result: Any) -> tuple[str, Series]:
    """The reference a run is judged against, per recorded row: the controller's reference
    trajectory (x_d, y_d, phi_d) when it has one, else the active set point (the recorded
    x_ref, y_ref, phi_ref of a mission, else the constant set point)."""
    from ..system import CONTROLLER
    if all(f"{CONTROLLER}.{v}_d" in result.columns for v in ("x", "y", "phi")):
        x, y, phi = (np.asarray(result[f"{CONTROLLER}.{v}_d"], dtype=float) for v in ("x", "y", "phi"))
        return "trajectory", (x, y, phi)
    return "set point", _set_points(spec, draw, result)


def _set_points(spec: CampaignSpec, draw: RunDraw, result: Any) -> Series:
    from ..system import CONTROLLER
    if all(f"{CONTROLLER}.{v}_ref" in result.columns for v in ("x", "y", "phi")):
        x, y, phi = (np.asarray(result[f"{CONTROLLER}.{v}_ref"], dtype=float) for v in ("x", "y", "phi"))
        return x, y, phi
    n = len(result.time)
    x0, y0, phi0 = draw.set_point or spec.set_point
    return np.full(n, x0), np.full(n, y0), np.full(n, phi0)


def reduce_family_run(spec: CampaignSpec, draw: RunDraw, result: Any) -> dict[str, Any]:
    """The result row of a family run (docs/campaign.md gives the definitions).

    Alarms are counted from the controller's n_alarms series when it has one (else from its
    fault_detected series), so an alarm that was raised and cleared is still a (false) alarm;
    the fault size is |T-bar - T_cmd(t_f)| with the command recorded over the step of t_f.
    """
    from ..system import CONTROLLER, PLANT
    row = reduce_run(spec, draw, result)
    fam = family_of_draw(spec, draw)
    c = fam.conditions if fam is not None else None
    ch = draw.changes[0] if draw.changes else None
    row.update(family=draw.family, kind=draw.kind, step=draw.step, sigma_xy=draw.sigma_xy,
               sigma_phi_deg=draw.sigma_phi_deg, n_waypoints=len(draw.waypoints) or None,
               change_time=ch.time if ch else None, change_ramp=ch.ramp if ch else None,
               Vcx_after=ch.Vcx if ch else None, Vcy_after=ch.Vcy if ch else None)
    if draw.sigma_xydot or draw.sigma_phidot_deg:
        row.update(sigma_xydot=draw.sigma_xydot, sigma_phidot_deg=draw.sigma_phidot_deg)
    for k in ("fault_size", "max_pos_dev", "max_yaw_dev", "final_pos_err"):
        row[k] = None    # the old-style definitions (against a fixed set point) do not apply
    t = result.time
    if len(t) < 2 or row["status"] != "ok":
        return row
    if draw.waypoints:
        wps = result.supervision.get("waypoints", [])
        row["waypoints_reached"] = sum(w.get("arrived_s") is not None for w in wps)
    faulty = draw.fault_thruster != 0
    tf = draw.fault_time if faulty else None
    cols = result.columns
    isolated_series = np.asarray(result[f"{CONTROLLER}.fault_thruster"])
    if f"{CONTROLLER}.n_alarms" in cols:
        alarms = np.asarray(result[f"{CONTROLLER}.n_alarms"], dtype=np.int64)
    else:   # a controller without the counter: rising edges of fault_detected
        fd = np.asarray(result[f"{CONTROLLER}.fault_detected"], dtype=np.int64) != 0
        alarms = np.cumsum(np.r_[fd[0], fd[1:] & ~fd[:-1]])
    row["n_alarms"] = int(alarms[-1])
    if f"{CONTROLLER}.n_unexplained" in cols:   # alarms cleared as "not a single-thruster fault"
        row["n_unexplained"] = int(result[f"{CONTROLLER}.n_unexplained"][-1])
    if not faulty:
        row["false_alarm"] = bool(alarms[-1] > 0)
        row["declared_fault_free"] = bool(np.any(isolated_series != 0))
        row["detected"] = False
    else:
        before = t < tf
        n_before = int(alarms[before][-1]) if np.any(before) else 0
        row["alarms_before_fault"] = n_before
        row["false_alarm"] = n_before > 0
        after = ~before
        k_alarm = _first(after & (alarms > n_before))
        row["detected"] = k_alarm is not None
        row["detection_delay"] = float(t[k_alarm] - tf) if k_alarm is not None else None
        k_iso = _first(after & (isolated_series == draw.fault_thruster))
        row["isolation_delay"] = float(t[k_iso] - tf) if k_iso is not None else None
        row["correct_isolation"] = int(isolated_series[-1]) == draw.fault_thruster
        # the command over the step containing t_f: the first row after t_f (row n+1 holds what
        # the controller commanded from t_n)
        k_f = min(len(t) - 1, int(np.searchsorted(t, tf, side="right")))
        t_cmd = float(result[f"{CONTROLLER}.T{draw.fault_thruster}"][k_f])
        row["fault_size"] = abs(draw.fault_value - t_cmd)
        row["significant"] = row["fault_size"] >= SIGNIFICANT_FAULT
        row["abrupt"] = draw.fault_kind in ("stuck", "dead")
    ref_name, (xr, yr, pr) = _references(spec, draw, result)
    row["reference"] = ref_name
    x, y, phi = (np.asarray(result[f"{PLANT}.{v}"], dtype=float) for v in ("x", "y", "phi"))
    pos_err = np.hypot(x - xr, y - yr)
    yaw_err = np.degrees(np.abs(wrap_pi(phi - pr)))   # as the controller takes it: the short way round
    if faulty:
        sel = t >= tf
        if np.any(sel):
            row["post_fault_pos_dev"] = _finite_or_none(float(np.max(pos_err[sel])))
            row["post_fault_yaw_dev"] = _finite_or_none(float(np.max(yaw_err[sel])))
    # loss of control: against where the vehicle is meant to be. The controller's reference
    # trajectory is planned from its own reference state, never from the vehicle, so it does not
    # follow a vehicle that drifts off; a mission still under way at the end is not a loss.
    sx, sy, sphi = _set_points(spec, draw, result)
    last = t >= t[-1] - LOSS_WINDOW
    lp = float(np.max(pos_err[last]))
    ly = float(np.max(yaw_err[last]))
    row["last_pos_err_max"], row["last_yaw_err_max"] = _finite_or_none(lp), _finite_or_none(ly)
    row["loss_of_control"] = not (lp <= LOSS_POSITION and ly <= LOSS_YAW_DEG)
    if not draw.waypoints and c is not None:
        sk = t >= c.settle
        if faulty:
            sk &= t < tf
        if np.count_nonzero(sk) >= 2:
            e = np.hypot(x[sk] - sx[sk], y[sk] - sy[sk])
            row["sk_rms_pos"] = _finite_or_none(float(np.sqrt(np.mean(e * e))))
            ey = np.degrees(wrap_pi(phi[sk] - sphi[sk]))
            row["sk_rms_yaw_deg"] = _finite_or_none(float(np.sqrt(np.mean(ey * ey))))
    t_max = result.supervision.get("T_max")
    if not faulty and t_max:
        T = np.column_stack([np.asarray(result[f"{CONTROLLER}.T{j}"], dtype=float) for j in range(1, 5)])[1:]
        row["saturation_fraction"] = float(np.mean(np.any(np.abs(T) >= t_max * (1 - 1e-9), axis=1)))
    return row


def run_one(task: RunTask) -> dict[str, Any]:
    """Simulates and reduces one run; failures become an error row, never an exception."""
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    try:
        # FMUs shipped to this Dask worker: the worker's own copies
        task = replace(task, plant=resolve(task.plant), controller=resolve(task.controller))
        draw, result = simulate(task)
        if result.interrupted:  # not a result: the run must be done again on --resume
            raise KeyboardInterrupt
        row = (reduce_family_run if task.spec.families else reduce_run)(task.spec, draw, result)
    except Exception as exc:  # a run that cannot even start must not end the campaign
        log.error("run %d failed: %s", task.index, exc)
        row = {k: None for k in ROW_FIELDS}
        row.update(index=task.index, status="error", error=f"{type(exc).__name__}: {exc}")
    row["wall_time"] = time.perf_counter() - wall0
    row["cpu_time"] = time.process_time() - cpu0
    return row
