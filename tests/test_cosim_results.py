"""summary.json numbers from recorded columns: windows, detection/isolation, false alarms, recovery."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cosim.master import RunResult
from cosim.results import summarize, write_summary
from cosim.run import simulate
from cosim.scenario import parse_scenario

ROOT = Path(__file__).resolve().parents[1]
HAVE_FMUS = (ROOT / "build" / "ROVPlant.fmu").is_file() and (ROOT / "build" / "ROVController.fmu").is_file()


def _result(t: np.ndarray, **cols: np.ndarray) -> RunResult:
    base = {"plant.x": np.ones_like(t), "plant.y": np.ones_like(t), "plant.phi": np.full_like(t, math.radians(30))}
    base.update({f"plant.{k}" if k in ("x", "y", "phi") else f"controller.{k}": v for k, v in cols.items()})
    return RunResult(t, base, len(t) - 1, len(t) - 1, "gauss-seidel", ["controller", "plant"], float(t[1] - t[0]),
                     0.5)


def test_windows_detection_and_recovery_from_columns() -> None:
    sc = parse_scenario('[fault]\nthruster = 3\ntype = "stuck"\ntime = 70.0\nvalue = 1000.0\n')
    t = np.round(np.arange(0, 15001) * 0.01, 10)
    x = np.ones_like(t)
    x[(t >= 70.0) & (t < 75.0)] = 1.05          # 5 cm excursion after the fault, back at 75 s
    x[t < 10.0] = 0.0                            # the approach is outside the pre-fault window
    det = np.where(t >= 70.05, 1, 0).astype(np.int32)
    r = _result(t, x=x, fault_detected=det, t_detect=np.where(t >= 70.05, 70.04, -1.0),
                t_isolate=np.where(t >= 70.2, 70.19, -1.0), fault_thruster=np.where(t >= 70.2, 3, 0).astype(np.int32))
    s = summarize(r, sc)
    assert s["errors_pre_fault"]["x_m"] == 0.0 and s["errors_pre_fault"]["window_s"] == [40.0, 70.0]
    assert s["errors_after_fault_peak"]["x_m"] == pytest.approx(0.05)
    assert s["errors_recovered"]["x_m"] == 0.0
    assert s["recovery_time_s"] == pytest.approx(75.0)
    assert s["detection"]["time_s"] == 70.04 and s["detection"]["delay_s"] == pytest.approx(0.04)
    assert s["isolation"]["thruster"] == 3 and s["isolation"]["delay_s"] == pytest.approx(0.19)
    assert s["checks"] == {"pre_fault_within_tolerance": True, "detected_within_deadline": True,
                           "isolated_correct_thruster": True, "recovered_within_tolerance": True,
                           "no_false_alarm": True}


def test_alarm_before_the_fault_is_a_false_alarm() -> None:
    sc = parse_scenario('[fault]\nthruster = 1\ntype = "dead"\ntime = 70.0\n')
    t = np.round(np.arange(0, 15001) * 0.01, 10)
    r = _result(t, fault_detected=np.where(t >= 50.0, 1, 0).astype(np.int32),
                t_detect=np.where(t >= 50.0, 50.0, -1.0), fault_thruster=np.zeros_like(t, dtype=np.int32))
    s = summarize(r, sc)
    assert s["detection"]["false_alarm"] and s["detection"]["first_alarm_s"] == 50.0
    assert s["checks"]["no_false_alarm"] is False and s["checks"]["detected_within_deadline"] is False
    assert s["checks"]["isolated_correct_thruster"] is False


def test_summary_is_strict_json(tmp_path: Path) -> None:
    sc = parse_scenario("")
    t = np.arange(0, 101) * 0.1
    r = _result(t, x=np.full_like(t, np.nan))
    p = write_summary(summarize(r, sc), tmp_path / "s.json")
    data = json.loads(p.read_text())   # NaN would be invalid JSON: missing numbers are null
    assert data["errors_pre_fault"]["x_m"] is None


@pytest.mark.skipif(not HAVE_FMUS, reason="FMUs not built")
def test_fault_free_run_raises_no_alarm() -> None:
    sc = parse_scenario('[fault]\ntype = "none"\n[experiment]\nstop = 100.0\n[perturbation]\nrelative = -0.1\n')
    r = simulate(sc, fmu_dir=ROOT / "build")   # not the cwd's build/
    s = summarize(r, sc.with_overrides(step=r.step_size))
    assert r.completed and s["fault"] is None
    assert s["detection"]["time_s"] is None and not s["detection"]["false_alarm"]
    assert s["isolation"]["thruster"] == 0
    assert s["errors_pre_fault"]["window_s"] == [40.0, 100.0]
    assert s["checks"]["pre_fault_within_tolerance"] is True and s["checks"]["no_false_alarm"] is True


def test_report_shows_only_the_figures_of_this_run(tmp_path: Path) -> None:
    from cosim.run import write_outputs
    sc = parse_scenario("")
    t = np.arange(0, 101) * 0.1
    first = write_outputs(_result(t), sc, tmp_path)
    assert len(first.figures) == 5 and all(f"]({f.name})" in first.report.read_text() for f in first.figures)
    again = write_outputs(_result(t), sc, tmp_path, plots=False)   # --no-plots: the old PNGs go
    assert again.figures == [] and not any(f.exists() for f in first.figures)
    assert "![" not in again.report.read_text()
    assert again.summary_data["outputs"] == {"csv": "results.csv", "csv_rows": 101, "csv_complete": True,
                                             "figures": [], "interrupted": False}
