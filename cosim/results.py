"""Results of a run: the CSV of recorded variables and the numbers of summary.json.

The summary holds what the paper's Figs 2-5 show, as numbers: errors against the set point before
and after the fault, detection and isolation (time, thruster, delay), observation errors, sliding
surfaces, peak thrusts, plus how the run went (steps, wall time, per-step cost, stop reason).
"""

from __future__ import annotations

import csv
import io
import json
import math
import warnings
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .master import RunResult
from .scenario import Scenario

__all__ = ["write_csv", "summarize", "write_summary", "read_csv", "write_csv_rows", "PARTIAL_MARK"]

_VEL = ("x_dot", "y_dot", "phi_dot")


#: First characters of the line that ends a CSV whose writing was interrupted (a comment line:
#: :func:`read_csv` and numpy's loadtxt skip it, a reader of the text sees it).
PARTIAL_MARK = "# partial:"
_CSV_CHUNK = 2000  # rows per write: how long an interrupt waits at most (~10 ms of formatting)


def write_csv(result: RunResult, path: str | Path) -> Path:
    """:func:`write_csv_rows` without interruption; returns the path."""
    write_csv_rows(result, path)
    return Path(path)


def write_csv_rows(result: RunResult, path: str | Path, stop_requested: Callable[[], bool] | None = None) -> int:
    """time plus every recorded column (``<instance>.<variable>``), one row per communication point;
    returns the number of data rows written.

    Written with what exists: a stopped run gives the rows up to the stop. If ``stop_requested``
    returns True between chunks of rows (Ctrl-C while writing), the file ends with a line starting
    with :data:`PARTIAL_MARK` that says how many of the rows it holds: a CSV is either complete or
    says that it is not.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(result.columns)
    data = [result.time] + [result.columns[n] for n in names]
    n = len(result.time)
    written = 0
    with path.open("w", newline="", encoding="utf-8") as fh:
        fh.write(",".join(["time"] + names) + "\n")
        if n:
            cols = np.column_stack([np.asarray(d, dtype=float) for d in data])
            int_cols = {k + 1 for k, c in enumerate(names) if result.columns[c].dtype.kind in "iub"}
            fmt = ["%d" if k in int_cols else "%.17g" for k in range(cols.shape[1])]
            while written < n:
                if stop_requested is not None and stop_requested():
                    fh.write(f"{PARTIAL_MARK} writing was interrupted; this file holds {written} of the "
                             f"{n} rows recorded\n")
                    break
                buf = io.StringIO()
                np.savetxt(buf, cols[written:written + _CSV_CHUNK], delimiter=",", fmt=fmt)
                fh.write(buf.getvalue())  # whole rows only: an interrupt lands between chunks
                written = min(n, written + _CSV_CHUNK)
    return written


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a CSV written by :func:`write_csv` (or by an engine driver) as float arrays."""
    with Path(path).open(newline="", encoding="utf-8") as fh:
        header = next(csv.reader(fh))
    with warnings.catch_warnings():  # a run stopped at once, or a CSV interrupted before its first row
        warnings.filterwarnings("ignore", "loadtxt: input contained no data", UserWarning)
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if data.size == 0:
        data = np.empty((0, len(header)))
    return {h.strip(): data[:, k] for k, h in enumerate(header)}


def _f(x: float | np.floating | None) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _max_abs(a: np.ndarray, mask: np.ndarray) -> float | None:
    return _f(np.max(np.abs(a[mask]))) if np.any(mask) else None


def _first_time(time: np.ndarray, cond: np.ndarray) -> float | None:
    idx = np.flatnonzero(cond)
    return float(time[idx[0]]) if idx.size else None


def summarize(result: RunResult, scenario: Scenario, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The numbers of summary.json from recorded columns ``plant.*`` and ``controller.*``.

    Also for a run that stopped at its first step or recorded values that are not finite: a
    figure that cannot be computed is None (JSON null), a check that cannot be decided is None.
    """
    # inf - inf, overflowing sums: such a figure comes out non-finite and is reported as None,
    # so numpy's RuntimeWarnings would only be noise on the user's terminal
    with np.errstate(over="ignore", invalid="ignore"):
        return _summarize(result, scenario, extra)


def _summarize(result: RunResult, scenario: Scenario, extra: dict[str, Any] | None) -> dict[str, Any]:
    c = result.columns
    t = result.time
    ev = scenario.evaluation
    f = scenario.fault
    xr, yr, phir = scenario.set_point
    tf = f.time if f.active else math.inf
    stop = float(t[-1]) if len(t) else scenario.start
    tol_pos, tol_yaw = ev.position_tolerance, math.radians(ev.yaw_tolerance_deg)
    err = {"x": c["plant.x"] - xr, "y": c["plant.y"] - yr, "phi": c["plant.phi"] - phir}
    eps = 1e-9
    pre = (t >= ev.settled_from - eps) & (t < tf - eps)
    post = (t >= ev.recovered_by - eps) if f.active else np.zeros_like(t, dtype=bool)
    after = (t >= tf - eps) if f.active else np.zeros_like(t, dtype=bool)

    def errors(mask: np.ndarray) -> dict[str, float | None]:
        return {"x_m": _max_abs(err["x"], mask), "y_m": _max_abs(err["y"], mask),
                "phi_deg": _f(math.degrees(v)) if (v := _max_abs(err["phi"], mask)) is not None else None}

    within = (np.abs(err["x"]) <= tol_pos) & (np.abs(err["y"]) <= tol_pos) & (np.abs(err["phi"]) <= tol_yaw)
    recovery: float | None = None
    if f.active and np.any(after):
        bad = np.flatnonzero(after & ~within)
        if bad.size == 0:
            recovery = tf
        elif bad[-1] + 1 < len(t):
            recovery = float(t[bad[-1] + 1])

    # detection / isolation, from the controller's own outputs
    t_det = _f(c["controller.t_detect"][-1]) if "controller.t_detect" in c else None
    if t_det is not None and t_det < 0:
        t_det = None
    if t_det is None and "controller.fault_detected" in c:
        t_det = _first_time(t, c["controller.fault_detected"] != 0)
    t_iso = _f(c["controller.t_isolate"][-1]) if "controller.t_isolate" in c else None
    if t_iso is not None and t_iso < 0:
        t_iso = None
    iso = int(c["controller.fault_thruster"][-1]) if "controller.fault_thruster" in c else 0
    first_alarm = _first_time(t, c["controller.fault_detected"] != 0) if "controller.fault_detected" in c else t_det
    false_alarm = first_alarm is not None and first_alarm < tf - eps

    obs: dict[str, Any] = {}
    for k, v in enumerate(_VEL, start=1):
        if f"plant.{v}" in c and f"controller.xi{k}" in c:
            e = c[f"plant.{v}"] - c[f"controller.xi{k}"]
            obs[f"e{k}"] = {"pre_fault_max": _max_abs(e, pre), "after_fault_max": _max_abs(e, after),
                            "max": _max_abs(e, np.ones_like(t, dtype=bool))}
    surf: dict[str, Any] = {}
    for k in (1, 2, 3):
        if f"controller.s{k}" in c:
            s = c[f"controller.s{k}"]
            surf[f"s{k}"] = {"pre_fault_max": _max_abs(s, pre), "after_fault_peak": _max_abs(s, after)}
    thrust = {}
    for j in range(1, 5):
        d = {}
        if f"controller.T{j}" in c:
            d["commanded_peak_N"] = _max_abs(c[f"controller.T{j}"], np.ones_like(t, dtype=bool))
            d["commanded_pre_fault_mean_N"] = _f(np.mean(c[f"controller.T{j}"][pre])) if np.any(pre) else None
        if f"plant.T{j}_actual" in c:
            d["actual_peak_N"] = _max_abs(c[f"plant.T{j}_actual"], np.ones_like(t, dtype=bool))
        thrust[f"T{j}"] = d
    peak = max((v.get("commanded_peak_N") or 0.0) for v in thrust.values())

    det_delay = (t_det - tf) if (t_det is not None and f.active) else None
    iso_delay = (t_iso - tf) if (t_iso is not None and f.active) else None
    pre_e, post_e = errors(pre), errors(post)

    def ok_window(e: dict[str, float | None]) -> bool | None:
        # None is an error that is not known: an empty window (the run stopped before it) or
        # values that are not finite (phi0 = 1e308 rad is inf in degrees). One known error beyond
        # its tolerance fails the window; else an unknown one leaves it undecided
        pairs = ((e["x_m"], tol_pos), (e["y_m"], tol_pos), (e["phi_deg"], ev.yaw_tolerance_deg))
        if any(v is not None and not v <= tol for v, tol in pairs):
            return False
        return None if any(v is None for v, _ in pairs) else True

    # a run that ended (stopped, or its horizon) before the fault plus the deadline has not failed
    # to detect it, and one that ended before the fault has not failed to isolate it: no verdict
    detected = det_delay is not None and -eps <= det_delay <= ev.detection_deadline + eps
    checks = {
        "pre_fault_within_tolerance": ok_window(pre_e),
        "detected_within_deadline": (detected if detected or stop >= tf + ev.detection_deadline - eps else None)
        if f.active else None,
        "isolated_correct_thruster": ((iso == f.thruster) if iso != 0 or stop >= tf - eps else None)
        if f.active else None,
        "recovered_within_tolerance": ok_window(post_e) if f.active else None,
        "no_false_alarm": not false_alarm,
    }
    summary: dict[str, Any] = {
        "scenario": scenario.name,
        "scenario_file": scenario.source,
        "completed": result.completed,
        "stop_reason": result.stop_message(),
        "stopped_in": result.stopped_in,
        "t_end_s": stop,
        "step_s": result.step_size,
        "steps": result.steps_done,
        "exchange": result.exchange,
        "order": result.order,
        "wall_time_s": result.wall_time,
        "us_per_step": result.wall_time / result.steps_done * 1e6 if result.steps_done else None,
        "set_point": {"x_m": xr, "y_m": yr, "phi_deg": scenario.phi_ref_deg},
        "fault": {"thruster": f.thruster, "type": f.type, "time_s": f.time, "value_N": f.value} if f.active else None,
        "perturbation_relative": scenario.perturbation,
        "detection": {"time_s": t_det, "delay_s": _f(det_delay), "false_alarm": false_alarm,
                      "first_alarm_s": first_alarm},
        "isolation": {"thruster": iso, "time_s": t_iso, "delay_s": _f(iso_delay),
                      "fault_estimate_N": _f(c["controller.fault_estimate"][-1]) if "controller.fault_estimate" in c else None},
        "errors_pre_fault": {"window_s": [ev.settled_from, min(tf, stop)], **pre_e},
        "errors_after_fault_peak": {"window_s": [tf, stop], **errors(after)} if f.active else None,
        "errors_recovered": {"window_s": [ev.recovered_by, stop], **post_e} if f.active else None,
        "recovery_time_s": recovery,
        "observation_errors": obs,
        "sliding_surfaces": surf,
        "thrust": thrust,
        "peak_thrust_N": _f(peak),
        "checks": checks,
    }
    if extra:
        summary.update(extra)
    return summary


def write_summary(summary: dict[str, Any], path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return path
