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

A campaign of families adds ``families`` (one entry per family and ``all``; :func:`family_stats`):

* **false alarms**: fault-free runs with an alarm (n_alarms > 0), and separately fault-free runs
  in which a thruster was declared faulty; faulty runs with an alarm before the fault time;
* **fault size** ``|T-bar - T_cmd(t_f)|``: only faults of at least 1000 N count for detected %,
  the detection delay (median / p90 of the abrupt ones: stuck and dead), isolated-correctly % and
  the post-fault deviation; smaller ones are reported apart;
* **loss of control**: a position error > 1 m or a yaw error > 45 deg in the last 10 s;
* **station-keeping RMS** of the true position and yaw error once settled (station and current
  families), and the **saturation fraction** of the commanded thrust, in fault-free runs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["summarize", "summary_markdown", "family_stats", "families_markdown", "LABELS"]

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
    if any(r.get("family") for r in rows):
        summary["families"] = family_stats(rows)
        summary["by_noise"] = dimension_stats(rows, "noise")
        summary["by_step"] = dimension_stats(rows, "step")
    if spec_json is not None:
        summary["campaign"] = spec_json
    return summary


def _count(rs: Sequence[dict[str, Any]], key: str) -> int:
    return sum(bool(r.get(key)) for r in rs)


def _max(values: Sequence[Any]) -> float | None:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return max(v) if v else None


def _group(rs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The figures of one family (or of all runs)."""
    ok = [r for r in rs if r.get("status") == "ok"]
    free = [r for r in ok if not r.get("fault_thruster")]
    faulty = [r for r in ok if r.get("fault_thruster")]
    big = [r for r in faulty if r.get("significant")]
    small = [r for r in faulty if not r.get("significant")]
    abrupt_big = [r for r in big if r.get("abrupt")]
    sk = [r for r in free if r.get("sk_rms_pos") is not None]
    sat = [r for r in free if r.get("saturation_fraction") is not None]
    lost = [r for r in ok if r.get("loss_of_control")]
    return {
        "runs": len(rs), "completed": len(ok), "failed": len(rs) - len(ok),
        "noise": sorted({_noise_level(r) for r in ok if r.get("sigma_xy") is not None}),
        "steps": sorted({r["step"] for r in ok if r.get("step") is not None}),
        "fault_free_runs": len(free),
        "false_alarms": _count(free, "false_alarm"),
        "false_alarm_runs": [r["index"] for r in free if r.get("false_alarm")],
        "declared_in_fault_free": _count(free, "declared_fault_free"),
        "faulty_runs": len(faulty),
        "alarms_before_fault": _count(faulty, "false_alarm"),
        "significant_faults": len(big),
        "detected": _rate(_count(big, "detected"), len(big)),
        "detection_delay_abrupt": _dist([r.get("detection_delay") for r in abrupt_big if r.get("detected")]),
        "isolated_correctly": _rate(_count(big, "correct_isolation"), len(big)),
        "missed_runs": [r["index"] for r in big if not r.get("detected")],
        "misisolated_runs": [r["index"] for r in big if not r.get("correct_isolation")],
        "post_fault_pos_dev_max_m": _max([r.get("post_fault_pos_dev") for r in big]),
        "post_fault_yaw_dev_max_deg": _max([r.get("post_fault_yaw_dev") for r in big]),
        "post_fault_pos_dev": _dist([r.get("post_fault_pos_dev") for r in big]),
        "small_faults": {"runs": len(small), "detected": _rate(_count(small, "detected"), len(small)),
                         "isolated_correctly": _rate(_count(small, "correct_isolation"), len(small)),
                         "fault_size": _dist([r.get("fault_size") for r in small])},
        "loss_of_control": len(lost),
        "loss_of_control_runs": [r["index"] for r in lost],
        "sk_rms_pos_m": _dist([r.get("sk_rms_pos") for r in sk]),
        "sk_rms_yaw_deg": _dist([r.get("sk_rms_yaw_deg") for r in sk]),
        "saturation_fraction": _dist([r.get("saturation_fraction") for r in sat]),
        "saturating_runs": sum((r.get("saturation_fraction") or 0) > 0 for r in sat),
    }


def family_stats(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per family (in order of first appearance) and ``all``: see the module text."""
    names: list[str] = []
    for r in sorted(rows, key=lambda r: r["index"]):
        f = r.get("family")
        if f and f not in names:
            names.append(f)
    out = {f: _group([r for r in rows if r.get("family") == f]) for f in names}
    out["all"] = _group(list(rows))
    return out


def _noise_level(r: dict[str, Any]) -> tuple[float, ...]:
    """(sigma_xy, sigma_phi_deg), with (sigma_xydot, sigma_phidot_deg) after them when the run has
    velocity noise."""
    pos = (r.get("sigma_xy"), r.get("sigma_phi_deg"))
    if r.get("sigma_xydot") is None and r.get("sigma_phidot_deg") is None:
        return pos
    return (*pos, r.get("sigma_xydot") or 0.0, r.get("sigma_phidot_deg") or 0.0)


def _noise_label(r: dict[str, Any]) -> str:
    label = f"{r.get('sigma_xy') or 0:g} m / {r.get('sigma_phi_deg') or 0:g} deg"
    if r.get("sigma_xydot") is None and r.get("sigma_phidot_deg") is None:
        return label
    return label + f" + {r.get('sigma_xydot') or 0:g} m/s / {r.get('sigma_phidot_deg') or 0:g} deg/s"


def dimension_stats(rows: Sequence[dict[str, Any]], dimension: str) -> dict[str, dict[str, Any]]:
    """The family figures grouped by a drawn dimension instead: ``noise`` (sigma_xy / sigma_phi)
    or ``step`` (the communication step), over all families."""
    key = _noise_label if dimension == "noise" else (lambda r: f"{r.get('step') or 0:g} s")
    order = sorted({key(r) for r in rows if r.get("family")}, key=lambda k: (float(k.split()[0]), k))
    return {k: _group([r for r in rows if r.get("family") and key(r) == k]) for k in order}


def _m(v: float | None, digits: int = 3) -> str:
    return "n/a" if v is None else f"{v:.{digits}g}"


def families_markdown(fams: dict[str, dict[str, Any]], title: str = "Per family",
                      detail: bool = True, column: str = "family") -> str:
    """The per-family tables of a family campaign (or, with ``title``, per drawn dimension)."""
    lines = [f"#### {title}", "",
             f"| {column} | runs (failed) | fault-free: false alarms / thruster declared | faulty: alarms before "
             "the fault | faults >= 1000 N | detected | delay median / p90 (abrupt) | isolated correctly | "
             "post-fault deviation max | loss of control |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, g in fams.items():
        d = g["detection_delay_abrupt"]
        lines.append(
            f"| {'**all**' if name == 'all' else name} | {g['runs']} ({g['failed']}) | "
            f"{g['false_alarms']} / {g['declared_in_fault_free']} of {g['fault_free_runs']} | "
            f"{g['alarms_before_fault']} of {g['faulty_runs']} | {g['significant_faults']} | "
            f"{_pct(g['detected'])} | {_s(d['median'])} / {_s(d['p90'])} | {_pct(g['isolated_correctly'])} | "
            f"{_m(g['post_fault_pos_dev_max_m'])} m / {_m(g['post_fault_yaw_dev_max_deg'])} deg | "
            f"{g['loss_of_control']} |")
    if not detail:
        return "\n".join(lines) + "\n"
    lines += ["", "| family | noise (sigma_xy m / sigma_phi deg [/ sigma_xydot m/s / sigma_phidot deg/s]) | steps [s] | station-keeping RMS max: position / yaw | "
              "thrust saturation (fault-free): runs / max fraction | faults < 1000 N: runs, detected, isolated |",
              "|---|---|---|---|---|---|"]
    for name, g in fams.items():
        sm = g["small_faults"]
        noise = ", ".join("/".join(f"{v:g}" for v in level) for level in g["noise"]) or "-"
        lines.append(
            f"| {'**all**' if name == 'all' else name} | {noise} | {', '.join(f'{h:g}' for h in g['steps'])} | "
            f"{_m(g['sk_rms_pos_m']['max'])} m / {_m(g['sk_rms_yaw_deg']['max'])} deg | "
            f"{g['saturating_runs']} / {_m(g['saturation_fraction']['max'])} | "
            f"{sm['runs']}, {_pct(sm['detected'])}, {_pct(sm['isolated_correctly'])} |")
    problems = []
    for name, g in fams.items():
        if name == "all":
            continue
        for key, what in (("false_alarm_runs", "false alarms"), ("missed_runs", "missed"),
                          ("misisolated_runs", "isolated wrongly"), ("loss_of_control_runs", "lost control")):
            if g[key]:
                problems.append(f"{name}: {what} in runs {', '.join(map(str, g[key][:12]))}"
                                + (" ..." if len(g[key]) > 12 else ""))
    if problems:
        lines += ["", "Runs to look at: " + "; ".join(problems) + "."]
    return "\n".join(lines) + "\n"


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
    text = "\n".join(lines) + "\n"
    if s.get("families"):
        text += "\n" + families_markdown(s["families"])
        for key, title, column in (("by_noise", "Per noise level", "noise (sigma_xy / sigma_phi [+ velocity])"),
                                   ("by_step", "Per communication step", "step")):
            if len(s.get(key) or {}) > 1:
                text += "\n" + families_markdown({**s[key], "all": s["families"]["all"]}, title, detail=False,
                                                  column=column)
    return text
