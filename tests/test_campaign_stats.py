"""FDI statistics from result rows: rates, confusion matrix, delays, worst deviation."""

from __future__ import annotations

from typing import Any

import pytest

from cosim.campaign.stats import summarize, summary_markdown


def row(index: int, thruster: int, kind: str, *, detected: bool = False, false_alarm: bool = False,
        isolated: int = 0, dd: float | None = None, idl: float | None = None, dev: float = 0.01,
        status: str = "ok") -> dict[str, Any]:
    return {"index": index, "status": status, "error": None if status == "ok" else "boom",
            "fault_thruster": thruster, "fault_kind": kind, "detected": detected,
            "false_alarm": false_alarm, "isolated": isolated,
            "correct_isolation": isolated == thruster, "detection_delay": dd,
            "isolation_delay": idl, "max_pos_dev": dev, "max_yaw_dev": 0.1, "fault_size": 1000.0,
            "wall_time": 0.1}


ROWS = [
    row(0, 0, "none"),
    row(1, 2, "stuck", detected=True, isolated=2, dd=0.2, idl=1.0, dev=0.05),
    row(2, 3, "dead", detected=True, isolated=4, dd=0.6, idl=2.0, dev=0.30),   # wrong isolation
    row(3, 1, "incipient", dev=0.02),                                          # missed
    row(4, 4, "stuck", detected=True, isolated=4, dd=0.4, idl=3.0, dev=0.10),
    row(5, 0, "none", false_alarm=True, isolated=1),                           # false alarm
    row(6, 2, "stuck", status="error"),                                        # failed run
    row(7, 1, "stuck", false_alarm=True, isolated=1, dev=0.2),                 # alarm before fault
]


def test_rates_count_faulty_and_fault_free_runs_separately() -> None:
    s = summarize(ROWS)
    assert (s["runs"], s["completed"], s["failed"]) == (8, 7, 1)
    assert (s["faulty_runs"], s["fault_free_runs"]) == (5, 2)
    assert s["detection_rate"] == pytest.approx(3 / 5)
    assert s["false_alarm_rate"] == pytest.approx(1 / 2)
    assert s["early_alarms_in_faulty_runs"] == 1
    assert s["isolation_accuracy"] == pytest.approx(3 / 5)   # runs 1, 4 and 7 (isolated T1 = true)
    assert s["isolation_accuracy_of_detected"] == pytest.approx(2 / 3)
    assert s["failed_runs"] == [{"index": 6, "error": "boom"}]
    assert [r["index"] for r in s["missed_runs"]] == [3]
    assert [(r["index"], r["isolated"]) for r in s["misisolated_runs"]] == [(2, 4)]


def test_confusion_matrix_rows_true_columns_isolated_with_none() -> None:
    m = summarize(ROWS)["confusion_matrix"]["rows_true_cols_isolated"]
    assert sum(map(sum, m)) == 7                      # failed runs are not in it
    assert m[0][0] == 1 and m[0][1] == 1              # fault-free: one clean, one alarm on T1
    assert m[2][2] == 1 and m[3][4] == 1 and m[1][0] == 1 and m[4][4] == 1 and m[1][1] == 1


def test_delay_distributions_and_worst_deviation() -> None:
    s = summarize(ROWS)
    d = s["detection_delay"]
    assert d["n"] == 3 and d["median"] == pytest.approx(0.4) and d["max"] == pytest.approx(0.6)
    assert d["p90"] == pytest.approx(0.56)             # linear interpolation between 0.4 and 0.6
    assert s["isolation_delay"]["median"] == pytest.approx(2.0)
    w = s["worst_position_deviation_m"]
    assert w["value"] == pytest.approx(0.30) and w["run"] == 2 and w["fault_kind"] == "dead"
    assert s["by_kind"]["stuck"]["runs"] == 3
    assert s["by_kind"]["stuck"]["detection_rate"] == pytest.approx(2 / 3)


def test_markdown_table_shows_the_numbers() -> None:
    md = summary_markdown(summarize(ROWS))
    assert "| detection rate | 60.0 % |" in md
    assert "| false-alarm rate (fault-free runs) | 50.0 % |" in md
    assert "| **3** | 0 | 0 | 0 | 0 | 1 |" in md
    assert "0.40 s / 0.56 s / 0.60 s (3)" in md
    assert "Missed faults (run: kind, thruster, fault size |T-bar - T_j(t_f-)|): 3: incipient T1 1e+03 N" in md
    assert "isolated wrongly (run: true -> isolated): 2: T3 -> T4" in md


def test_empty_campaign_has_no_rates_rather_than_zero() -> None:
    s = summarize([])
    assert s["detection_rate"] is None and s["false_alarm_rate"] is None
    assert "n/a" in summary_markdown(s)
