"""FDI statistics of a campaign: rates, confusion matrix, delay distributions, worst deviation.

Definitions (docs/campaign.md repeats them for users):

* a **faulty run is detected** if the controller's ``t_detect`` is at or after the fault time;
  a detection before it is a **false alarm** (as is any detection in a fault-free run);
* **detection rate** = detected faulty runs / faulty runs; **false-alarm rate** = fault-free runs
  with a detection / fault-free runs (early detections in faulty runs are reported separately);
* the **confusion matrix** counts true thruster (``none`` for fault-free runs) against the
  isolated one at the end of the run (``none`` if the controller isolated nothing);
* **delays** are ``t_detect - fault_time`` and ``t_isolate - fault_time``;
* **deviation** is the largest position error ``hypot(x - x_ref, y - y_ref)`` (and yaw error)
  from the fault time on (fault-free runs: from ``evaluation.settle`` on).

Runs whose simulation failed (``status = "error"``) are counted and listed, not used in rates.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["summarize", "summary_markdown", "LABELS"]

LABELS = ["none", "1", "2", "3", "4"]


def _dist(values: Sequence[float]) -> dict[str, Any]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"n": 0, "median": None, "p90": None, "max": None, "mean": None}
    return {"n": int(v.size), "median": float(np.median(v)), "p90": float(np.percentile(v, 90)),
            "max": float(v.max()), "mean": float(v.mean())}


def _rate(k: int, n: int) -> float | None:
    return k / n if n else None


def summarize(rows: Sequence[dict[str, Any]], spec_json: dict[str, Any] | None = None) -> dict[str, Any]:
    """The campaign summary (``summary.json``) from result rows."""
    rows = sorted(rows, key=lambda r: r["index"])
    ok = [r for r in rows if r.get("status") == "ok"]
    errors = [r for r in rows if r.get("status") != "ok"]
    faulty = [r for r in ok if r.get("fault_thruster")]
    free = [r for r in ok if not r.get("fault_thruster")]

    detected = [r for r in faulty if r.get("detected")]
    early = [r for r in faulty if r.get("false_alarm")]
    free_alarms = [r for r in free if r.get("false_alarm")]
    correct = [r for r in faulty if r.get("correct_isolation")]

    confusion = [[0] * len(LABELS) for _ in LABELS]
    for r in ok:
        true = int(r.get("fault_thruster") or 0)
        iso = int(r.get("isolated") or 0)
        confusion[true][iso] += 1

    by_kind: dict[str, dict[str, Any]] = {}
    for kind in sorted({r["fault_kind"] for r in faulty}):
        rs = [r for r in faulty if r["fault_kind"] == kind]
        by_kind[kind] = {
            "runs": len(rs),
            "detection_rate": _rate(sum(bool(r.get("detected")) for r in rs), len(rs)),
            "isolation_accuracy": _rate(sum(bool(r.get("correct_isolation")) for r in rs), len(rs)),
            "detection_delay": _dist([r.get("detection_delay") for r in rs]),
            "isolation_delay": _dist([r.get("isolation_delay") for r in rs]),
        }

    def worst(key: str, pool: list[dict[str, Any]]) -> dict[str, Any]:
        vals = [r for r in pool if r.get(key) is not None]
        if not vals:
            return {"value": None, "run": None}
        r = max(vals, key=lambda r: r[key])
        return {"value": r[key], "run": r["index"], "fault_kind": r.get("fault_kind"),
                "fault_thruster": r.get("fault_thruster")}

    summary: dict[str, Any] = {
        "runs": len(rows),
        "completed": len(ok),
        "failed": len(errors),
        "failed_runs": [{"index": r["index"], "error": r.get("error")} for r in errors],
        "missed_runs": [{"index": r["index"], "fault_kind": r["fault_kind"],
                         "fault_thruster": r["fault_thruster"], "fault_size": r.get("fault_size")}
                        for r in faulty if not r.get("detected") and not r.get("false_alarm")],
        "misisolated_runs": [{"index": r["index"], "fault_kind": r["fault_kind"],
                              "fault_thruster": r["fault_thruster"], "isolated": r.get("isolated")}
                             for r in detected if not r.get("correct_isolation")],
        "faulty_runs": len(faulty),
        "fault_free_runs": len(free),
        "detection_rate": _rate(len(detected), len(faulty)),
        "false_alarm_rate": _rate(len(free_alarms), len(free)),
        "early_alarms_in_faulty_runs": len(early),
        "isolation_accuracy": _rate(len(correct), len(faulty)),
        "isolation_accuracy_of_detected": _rate(sum(bool(r.get("correct_isolation")) for r in detected),
                                                len(detected)),
        "confusion_matrix": {"labels": LABELS, "rows_true_cols_isolated": confusion},
        "detection_delay": _dist([r.get("detection_delay") for r in faulty]),
        "isolation_delay": _dist([r.get("isolation_delay") for r in faulty]),
        "by_kind": by_kind,
        "worst_position_deviation_m": worst("max_pos_dev", ok),
        "worst_yaw_deviation_deg": worst("max_yaw_dev", ok),
        "worst_position_deviation_fault_free_m": worst("max_pos_dev", free),
        "median_position_deviation_m": _dist([r.get("max_pos_dev") for r in faulty])["median"],
        "run_wall_time_s": _dist([r.get("wall_time") for r in rows]),
    }
    if spec_json is not None:
        summary["campaign"] = spec_json
    return summary


def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{100 * v:.1f} %"


def _s(v: float | None, unit: str = " s", digits: int = 2) -> str:
    return "n/a" if v is None else f"{v:.{digits}f}{unit}"


def summary_markdown(s: dict[str, Any], title: str = "Campaign summary") -> str:
    """The summary as Markdown tables (summary.md; docs/campaign.md embeds one)."""
    lines = [f"### {title}", ""]
    lines += ["| quantity | value |", "|---|---|",
              f"| runs (completed / failed) | {s['runs']} ({s['completed']} / {s['failed']}) |",
              f"| faulty / fault-free runs | {s['faulty_runs']} / {s['fault_free_runs']} |",
              f"| detection rate | {_pct(s['detection_rate'])} |",
              f"| false-alarm rate (fault-free runs) | {_pct(s['false_alarm_rate'])} |",
              f"| early alarms in faulty runs (before the fault) | {s['early_alarms_in_faulty_runs']} |",
              f"| isolation accuracy (all faulty / detected) | {_pct(s['isolation_accuracy'])} / "
              f"{_pct(s['isolation_accuracy_of_detected'])} |"]
    for key, name in (("detection_delay", "detection delay"), ("isolation_delay", "isolation delay")):
        d = s[key]
        lines.append(f"| {name} median / p90 / max (n) | {_s(d['median'])} / {_s(d['p90'])} / "
                     f"{_s(d['max'])} ({d['n']}) |")
    w, y = s["worst_position_deviation_m"], s["worst_yaw_deviation_deg"]
    wf = s["worst_position_deviation_fault_free_m"]
    if w["value"] is not None:
        lines.append(f"| worst position deviation | {w['value']:.3g} m (run {w['run']}, "
                     f"{w['fault_kind']} T{w['fault_thruster'] or '-'}) |")
    if y["value"] is not None:
        lines.append(f"| worst yaw deviation | {y['value']:.3g} deg (run {y['run']}) |")
    if wf["value"] is not None:
        lines.append(f"| worst position deviation, fault-free | {wf['value']:.3g} m (run {wf['run']}) |")
    lines += ["", "Isolation confusion matrix (rows: true faulty thruster, columns: isolated):", "",
              "| true \\ isolated | " + " | ".join(LABELS) + " |",
              "|---|" + "---|" * len(LABELS)]
    for label, counts in zip(LABELS, s["confusion_matrix"]["rows_true_cols_isolated"]):
        lines.append(f"| **{label}** | " + " | ".join(str(c) for c in counts) + " |")
    if s["by_kind"]:
        lines += ["", "| fault kind | runs | detected | isolated correctly | detection delay median / max | "
                  "isolation delay median / max |", "|---|---|---|---|---|---|"]
        for kind, k in s["by_kind"].items():
            dd, idl = k["detection_delay"], k["isolation_delay"]
            lines.append(f"| {kind} | {k['runs']} | {_pct(k['detection_rate'])} | "
                         f"{_pct(k['isolation_accuracy'])} | {_s(dd['median'])} / {_s(dd['max'])} | "
                         f"{_s(idl['median'])} / {_s(idl['max'])} |")
    def size(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.3g} N"
    if s["missed_runs"]:
        lines += ["", "Missed faults (run: kind, thruster, fault size |T-bar - T_j(t_f-)|): "
                  + ", ".join(f"{r['index']}: {r['fault_kind']} T{r['fault_thruster']} {size(r['fault_size'])}"
                              for r in s["missed_runs"][:10])]
    if s["misisolated_runs"]:
        lines += ["", "Detected but isolated wrongly (run: true -> isolated): "
                  + ", ".join(f"{r['index']}: T{r['fault_thruster']} -> "
                              f"{'none' if not r['isolated'] else 'T' + str(r['isolated'])}"
                              for r in s["misisolated_runs"][:10])]
    if s["failed_runs"]:
        lines += ["", "Failed runs: " + ", ".join(f"{r['index']} ({r['error']})" for r in s["failed_runs"][:10])]
    return "\n".join(lines) + "\n"
