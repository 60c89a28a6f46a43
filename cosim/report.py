"""One Markdown page with the four figures and the summary numbers."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from .plots import FIGURES

__all__ = ["write_report"]


def _n(v: Any, fmt: str = ".4g", unit: str = "") -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return f"{v:{fmt}}{unit}"


def write_report(summary: dict[str, Any], out_dir: str | Path, figures: Sequence[str | Path] = (),
                 name: str = "report.md") -> Path:
    """report.md in ``out_dir`` with the numbers and the ``figures`` this run wrote (PNGs of an
    earlier run left in the directory are not shown as this run's)."""
    out = Path(out_dir)
    shown = {Path(f).name for f in figures}
    s = summary
    det, iso = s["detection"], s["isolation"]
    pre, rec, peak = s["errors_pre_fault"], s.get("errors_recovered") or {}, s.get("errors_after_fault_peak") or {}
    lines = [f"# Co-simulation report: {s['scenario']}", "",
             f"{s['stop_reason']}; step {s['step_s']:g} s, {s['exchange']} exchange (order: {', '.join(s['order'])}), "
             f"wall time {s['wall_time_s']:.2f} s ({_n(s['us_per_step'], '.2f')} us per step).", ""]
    o = s.get("outputs")
    if o and not o.get("csv_complete"):
        lines += [f"**Outputs incomplete** (interrupted while writing): {o['csv']} holds {o['csv_rows']} of the "
                  f"{s['steps'] + 1} rows recorded and ends with a `# partial:` line"
                  + ("" if o.get("figures") else "; no figures") + ".", ""]
    elif o and o.get("interrupted"):
        lines += [f"**Outputs incomplete** (interrupted while writing): {o['csv']} is complete; figures written: "
                  f"{', '.join(o['figures']) or 'none'}.", ""]
    if s.get("fault"):
        f = s["fault"]
        lines += [f"Fault: T{f['thruster']} {f['type']} at {f['time_s']:g} s, value {f['value_N']:g} N. "
                  f"Plant parameters perturbed by {100 * s['perturbation_relative']:+g} %.", ""]
    lines += ["| quantity | value |", "|---|---|",
              f"| detection time | {_n(det['time_s'], '.3f', ' s')} (delay {_n(det['delay_s'], '.3f', ' s')}) |",
              f"| false alarm before the fault | {_n(det['false_alarm'])} |",
              f"| isolated thruster | {('T' + str(iso['thruster'])) if iso['thruster'] else 'none'} at {_n(iso['time_s'], '.3f', ' s')} (delay {_n(iso['delay_s'], '.3f', ' s')}) |",
              f"| estimated actual thrust of the isolated thruster | {_n(iso['fault_estimate_N'], '.1f', ' N')} |",
              f"| max error {pre['window_s'][0]:g}-{pre['window_s'][1]:g} s (x, y, phi) | "
              f"{_n(pre['x_m'], '.2e', ' m')}, {_n(pre['y_m'], '.2e', ' m')}, {_n(pre['phi_deg'], '.2e', ' deg')} |"]
    if peak:
        lines.append(f"| peak error after the fault (x, y, phi) | {_n(peak['x_m'], '.2e', ' m')}, "
                     f"{_n(peak['y_m'], '.2e', ' m')}, {_n(peak['phi_deg'], '.3f', ' deg')} |")
    if rec:
        lines.append(f"| max error {rec['window_s'][0]:g}-{rec['window_s'][1]:g} s (x, y, phi) | "
                     f"{_n(rec['x_m'], '.2e', ' m')}, {_n(rec['y_m'], '.2e', ' m')}, {_n(rec['phi_deg'], '.2e', ' deg')} |")
    lines.append(f"| back within tolerance from | {_n(s.get('recovery_time_s'), '.2f', ' s')} |")
    lines.append(f"| peak commanded thrust | {_n(s['peak_thrust_N'], '.0f', ' N')} |")
    for k, e in s["observation_errors"].items():
        lines.append(f"| max observation error {k} before / after the fault | {_n(e['pre_fault_max'], '.2e')} / {_n(e['after_fault_max'], '.2e')} |")
    for k, e in s["sliding_surfaces"].items():
        lines.append(f"| max abs {k} before the fault / peak after | {_n(e['pre_fault_max'], '.2e')} / {_n(e['after_fault_peak'], '.2e')} |")
    lines += ["", "Checks: " + ", ".join(f"{k} = {_n(v)}" for k, v in s["checks"].items()), ""]
    for fname, caption in FIGURES.items():
        if fname in shown:
            lines += [f"## {caption}", "", f"![{caption}]({fname})", ""]
    p = out / name
    p.write_text("\n".join(lines), encoding="utf-8")
    return p
