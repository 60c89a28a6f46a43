"""One campaign run: draw, simulate the closed loop, reduce to one result row.

:func:`run_one` is what executors ship to workers: it takes a :class:`RunTask`, never raises for
a failed simulation (the row says ``status = "error"`` and why) and returns a flat, JSON-ready dict.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .campaign import NOMINAL, CampaignSpec, RunDraw, draw_run

__all__ = ["RunTask", "run_one", "simulate", "reduce_run", "ROW_FIELDS", "PLANT_RECORD",
           "CONTROLLER_RECORD"]

log = logging.getLogger(__name__)

PLANT_RECORD = ["x", "y", "phi", "T1_actual", "T2_actual", "T3_actual", "T4_actual"]
CONTROLLER_RECORD = ["T1", "T2", "T3", "T4", "fault_detected", "fault_thruster", "t_detect",
                     "t_isolate", "fault_estimate"]

#: Columns of a result row, in file order.
ROW_FIELDS = [
    "index", "status", "error", "fault_kind", "fault_thruster", "fault_type", "fault_time",
    "fault_value", "fault_tau", "current_speed", "current_direction_deg", "Vcx", "Vcy",
    *NOMINAL, "detected", "t_detect", "detection_delay", "false_alarm", "isolated",
    "t_isolate", "isolation_delay", "correct_isolation", "fault_estimate", "fault_actual_end",
    "fault_size", "max_pos_dev", "max_yaw_dev", "final_pos_err", "wall_time", "cpu_time",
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
        from .fastloop import CompiledBackend
        return CompiledBackend()
    return name


def parameters_for(spec: CampaignSpec, draw: RunDraw) -> dict[str, dict[str, float | int]]:
    """Start values per component for one run (names of DESIGN.md section 4)."""
    from .system import CONTROLLER, PLANT
    plant: dict[str, float | int] = dict(draw.plant_parameters)
    plant.update(Vcx=draw.Vcx, Vcy=draw.Vcy, fault_thruster=draw.fault_thruster,
                 fault_type=draw.fault_type, fault_time=draw.fault_time,
                 fault_value=draw.fault_value, fault_tau=draw.fault_tau)
    x_ref, y_ref, phi_ref = spec.set_point
    ctrl: dict[str, float | int] = {"x_ref": x_ref, "y_ref": y_ref, "phi_ref": phi_ref}
    if spec.controller_knows_current:
        ctrl.update(Vcx=draw.Vcx, Vcy=draw.Vcy)
    return {PLANT: plant, CONTROLLER: ctrl}


def simulate(task: RunTask) -> tuple[RunDraw, Any]:
    """Runs one draw through the master; returns the draw and the master's RunResult."""
    from .fmu import FMUComponent
    from .master import Master
    from .system import CONTROLLER, PLANT, ROV_CONNECTIONS

    spec = task.spec
    draw = draw_run(spec, task.index)
    with FMUComponent(task.plant, PLANT, validate=task.validate) as plant, \
            FMUComponent(task.controller, CONTROLLER, validate=task.validate) as ctrl:
        master = Master([plant, ctrl], ROV_CONNECTIONS, order=[CONTROLLER, PLANT],
                        record={PLANT: PLANT_RECORD, CONTROLLER: CONTROLLER_RECORD},
                        backend=_backend(task.backend))
        result = master.run(spec.horizon, spec.step, parameters=parameters_for(spec, draw))
    return draw, result


def _last(result: Any, key: str) -> float:
    return float(result[key][-1])


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def reduce_run(spec: CampaignSpec, draw: RunDraw, result: Any) -> dict[str, Any]:
    """The result row of a run (see ROW_FIELDS and docs/campaign.md for the definitions)."""
    from .system import CONTROLLER, PLANT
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


def run_one(task: RunTask) -> dict[str, Any]:
    """Simulates and reduces one run; failures become an error row, never an exception."""
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    try:
        draw, result = simulate(task)
        if result.interrupted:  # not a result: the run must be done again on --resume
            raise KeyboardInterrupt
        row = reduce_run(task.spec, draw, result)
    except Exception as exc:  # a run that cannot even start must not end the campaign
        log.error("run %d failed: %s", task.index, exc)
        row = {k: None for k in ROW_FIELDS}
        row.update(index=task.index, status="error", error=f"{type(exc).__name__}: {exc}")
    row["wall_time"] = time.perf_counter() - wall0
    row["cpu_time"] = time.process_time() - cpu0
    return row


def default_fmus(spec: CampaignSpec, cwd: Path | None = None) -> tuple[Path, Path]:
    """The campaign's FMUs: from the file, else ``build/`` of the working directory, else of the
    source checkout this package lives in."""
    candidates = [(cwd or Path.cwd()) / "build", Path(__file__).resolve().parents[1] / "build"]
    def pick(given: Path | None, name: str) -> Path:
        if given is not None:
            return given
        for c in candidates:
            if (c / name).is_file():
                return (c / name).resolve()
        return candidates[0] / name
    return pick(spec.plant, "ROVPlant.fmu"), pick(spec.controller, "ROVController.fmu")
