"""Rewrite the generated regions of the documentation from the runs that produce their numbers.

A region is the text between ``<!-- begin generated: NAME -->`` and ``<!-- end generated: NAME -->``
in README.md and docs/*.md; its content is rendered here, never typed:

* ``paper-results`` (README.md), ``paper-run-results`` and ``paper-jacobi`` (docs/paper-run.md):
  the paper scenario run now with the built FMUs (Gauss-Seidel, Jacobi, and without
  reconfiguration; a few seconds);
* ``interface-tables`` (docs/importing.md): ``rov-cosim info --markdown`` of the built FMUs;
* ``campaign-readme`` (README.md), ``campaign-results`` (docs/campaign.md): the shipped campaign's
  ``summary.json`` and ``runs.jsonl`` kept in docs/campaign/ (with its figures). ``--campaign DIR``
  takes a new finished run of ``rov-cosim campaign shipped --out DIR`` and copies it there first.

    .venv/bin/python scripts/docs_numbers.py                          # rewrite the regions
    .venv/bin/python scripts/docs_numbers.py --campaign results/campaign   # ... after a new campaign
    .venv/bin/python scripts/docs_numbers.py --check                  # exit 1 and a diff if stale

``--check`` also re-runs a few runs of the shipped campaign and compares them with the stored rows,
so that a change of the FMUs that moves the campaign's results is caught without the 200 runs.
"""

from __future__ import annotations

import argparse
import difflib
import json
import math
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any, Callable

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
CAMPAIGN_DATA = ROOT / "docs" / "campaign"
REGION = re.compile(r"(<!-- begin generated: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- end generated: (?P=name) -->)",
                    re.S)
SPOT_RUNS = (0, 1, 2, 3)   # cheap runs of the shipped campaign re-run by --check (plus the extremes)


# ----------------------------------------------------------------------------- formatting
def e(v: float, digits: int = 2) -> str:
    """6.8e-6 rather than 6.8e-06."""
    s = f"{v:.{digits - 1}e}"
    mant, exp = s.split("e")
    return f"{mant}e{int(exp)}"


def g(v: float, digits: int = 2) -> str:
    return f"{v:.{digits}g}"


def pct(v: float | None) -> str:
    return "n/a" if v is None else f"{100 * v:.1f} %"


# ----------------------------------------------------------------------------- the runs
def cosim(*args: str) -> subprocess.CompletedProcess:
    p = subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True, text=True, cwd=ROOT)
    if p.returncode != 0:
        raise SystemExit(f"docs_numbers: rov-cosim {' '.join(args)} failed:\n{p.stderr}")
    return p


def paper_runs(tmp: Path) -> dict[str, Any]:
    from cosim.results import read_csv
    out: dict[str, Any] = {}
    noreconf = tmp / "noreconf.toml"
    noreconf.write_text((ROOT / "cosim" / "data" / "paper.toml").read_text()
                        + "\n[controller]\nreconfig_enabled = false\n")
    for name, extra in (("gs", []), ("jacobi", ["--exchange", "jacobi"]), ("noreconf", ["--scenario", str(noreconf)])):
        d = tmp / name
        cosim("run", "--out", str(d), "--no-plots", "-q", *extra)
        out[name] = (json.loads((d / "summary.json").read_text()), read_csv(d / "results.csv"))
    return out


def _int_pos_err(cols: dict[str, Any], t0: float, ref: tuple[float, float]) -> float:
    import numpy as np
    t = cols["time"]
    m = t >= t0 - 1e-9
    err = np.hypot(cols["plant.x"][m] - ref[0], cols["plant.y"][m] - ref[1])
    return float(np.trapezoid(err, t[m]))


def render_paper(runs: dict[str, Any], readme: bool) -> str:
    import numpy as np
    s, c = runs["gs"]
    det, iso, f = s["detection"], s["isolation"], s["fault"]
    pre, peak, rec = s["errors_pre_fault"], s["errors_after_fault_peak"], s["errors_recovered"]
    obs, surf = s["observation_errors"], s["sliding_surfaces"]
    deg = "°" if readme else " deg"
    t, step = c["time"], s["step_s"]
    T = np.column_stack([c[f"controller.T{j}"] for j in range(1, 5)])
    t_max = 3000.0
    at_max = np.flatnonzero(np.any(np.abs(T) >= t_max - 1e-9, axis=1))
    sat = f"{(at_max[-1] - at_max[0] + 1) * step:.1f} s" if at_max.size else "0 s"
    conf = float(c["controller.isolation_confidence"][-1]) if "controller.isolation_confidence" in c else None
    first = abs(det["delay_s"] - step) < 1e-9 if det["delay_s"] is not None else False
    rows = [
        ("fault detected", f"{det['time_s']:.2f} s ({det['delay_s']:.2f} s after the fault"
         + (": the first sample that sees it" if first else "") + ")"
         + ("; no alarm before" if not det["false_alarm"] else "; FALSE ALARM before the fault")),
        ("isolated thruster", f"T{iso['thruster']}, at {iso['time_s']:.2f} s; estimated actual thrust "
         f"{iso['fault_estimate_N']:.1f} N" + (f" (confidence {conf:.3f})" if conf is not None else "")),
        (f"max error {pre['window_s'][0]:g}–{pre['window_s'][1]:g} s (x, y, phi)",
         f"{e(pre['x_m'])} m, {e(pre['y_m'])} m, {e(pre['phi_deg'])}{deg}"),
        ("peak error after the fault (x, y, phi)",
         f"{g(100 * peak['x_m'])} cm, {g(100 * peak['y_m'])} cm, {peak['phi_deg']:.2f}{deg}"),
        (f"back within {100 * 0.01:g} cm / 0.5{deg}", f"from {s['recovery_time_s']:.2f} s on"),
        (f"max error {rec['window_s'][0]:g}–{rec['window_s'][1]:g} s (x, y, phi)",
         f"{e(rec['x_m'])} m, {e(rec['y_m'])} m, {e(rec['phi_deg'])}{deg}"),
        ("max observation error 40–70 s / peak after the fault",
         ", ".join(f"{e(obs[k]['pre_fault_max'])} / {g(obs[k]['after_fault_max'], 3)} {u}"
                   for k, u in (("e1", "m/s"), ("e2", "m/s"), ("e3", "rad/s")))),
        ("max \\|s\\| 40–70 s / peak after the fault",
         ", ".join(f"{k} {e(v['pre_fault_max'])} / {g(v['after_fault_peak'])}" for k, v in surf.items())),
        ("commanded thrust before the fault (T1..T4)",
         ", ".join(f"{s['thrust'][f'T{j}']['commanded_pre_fault_mean_N']:.0f}" for j in range(1, 5)).replace("-", "−")
         + " N"),
        ("peak commanded thrust", f"{s['peak_thrust_N']:.0f} N" + (f" (= T_max, for about {sat} after the fault)"
                                                                    if s["peak_thrust_N"] >= t_max - 1e-9 else "")),
    ]
    n, nc = runs["noreconf"]
    ref = (s["set_point"]["x_m"], s["set_point"]["y_m"])
    phi_end = math.degrees(float(nc["plant.phi"][-1]))
    rows.append(("without reconfiguration (`reconfig_enabled = false`)",
                 f"{n['errors_after_fault_peak']['x_m']:.2f} m off in x at worst, "
                 + ("the vehicle spins " if abs(phi_end) > 360 else "")
                 + f"(yaw {phi_end:.0f}{deg} at {n['t_end_s']:g} s); integrated position error "
                 f"{_int_pos_err(nc, f['time_s'], ref):.3g} m·s against {_int_pos_err(c, f['time_s'], ref):.2g} m·s"))
    lines = ["| quantity | value |", "|---|---|"] + [f"| {k} | {v} |" for k, v in rows]
    return "\n".join(lines) + "\n"


def render_jacobi(runs: dict[str, Any]) -> str:
    import numpy as np
    (s, c), (sj, cj) = runs["gs"], runs["jacobi"]
    same = (s["detection"]["time_s"] == sj["detection"]["time_s"] and
            s["isolation"]["thruster"] == sj["isolation"]["thruster"] and
            s["isolation"]["time_s"] == sj["isolation"]["time_s"])
    dpos = max(float(np.max(np.abs(c[f"plant.{v}"] - cj[f"plant.{v}"]))) for v in ("x", "y"))
    dphi = math.degrees(float(np.max(np.abs(c["plant.phi"] - cj["plant.phi"]))))
    return (f"With `--exchange jacobi` (one step of delay, as libcosim, ecos and fmpy's `simulate_ssp` exchange) the\n"
            f"detection and isolation times are {'the same' if same else 'different'} and the trajectories differ "
            f"by at most {1000 * dpos:.1f} mm / {dphi:.2f} deg.\n")


def render_interfaces() -> str:
    p = cosim("info", "--markdown", "build/ROVPlant.fmu", "build/ROVController.fmu")
    return p.stdout.rstrip("\n") + "\n"


# ----------------------------------------------------------------------------- the campaign
def campaign_data() -> tuple[dict[str, Any], list[dict[str, Any]]]:
    summary = json.loads((CAMPAIGN_DATA / "summary.json").read_text())
    rows = [json.loads(line) for line in (CAMPAIGN_DATA / "runs.jsonl").read_text().splitlines() if line.strip()]
    return summary, sorted(rows, key=lambda r: r["index"])


def render_campaign_doc() -> str:
    from cosim.campaign.stats import summary_markdown
    s, rows = campaign_data()
    md = summary_markdown(s).split("\n", 2)[2]   # without its "### title" line
    md = "".join(line for line in md.splitlines(True) if not line.startswith("Missed faults"))  # said below
    by = {r["index"]: r for r in rows}
    extra = [f"run {m['index']} ({m['fault_kind']} T{m['fault_thruster']} towards "
             f"{by[m['index']]['fault_value']:.1f} N, fault size {g(m['fault_size'])} N, largest position error "
             f"{g(by[m['index']]['max_pos_dev'] * 1e6)} µm)" for m in s["missed_runs"]]
    if extra:
        md += "\nMissed: " + "; ".join(extra) + ".\n"
    return md


def render_campaign_readme() -> str:
    s, rows = campaign_data()
    spec = s["campaign"]
    by = {r["index"]: r for r in rows}
    miss = "; ".join(f"missed: run {m['index']}, {m['fault_kind']} T{m['fault_thruster']} towards "
                     f"{by[m['index']]['fault_value']:.1f} N, a {g(m['fault_size'])} N fault"
                     for m in s["missed_runs"])
    dd, idl = s["detection_delay"], s["isolation_delay"]
    abrupt = [s["by_kind"][k] for k in ("stuck", "dead") if k in s["by_kind"]]
    w, y = s["worst_position_deviation_m"], s["worst_yaw_deviation_deg"]
    lines = [f"The shipped campaign (seed {spec['seed']}; {s['faulty_runs']} faulty and {s['fault_free_runs']} "
             f"fault-free runs of {spec['horizon']:g} s at {1000 * spec['step']:g} ms):", "",
             "| quantity | value |", "|---|---|",
             f"| detection rate | {pct(s['detection_rate'])}" + (f" ({miss})" if miss else "") + " |",
             f"| false-alarm rate (fault-free runs) | {pct(s['false_alarm_rate'])}; "
             f"{s['early_alarms_in_faulty_runs']} alarms before the fault in faulty runs |",
             f"| isolation accuracy (all faulty / detected) | {pct(s['isolation_accuracy'])} / "
             f"{pct(s['isolation_accuracy_of_detected'])} |",
             f"| detection delay median / p90 / max | {dd['median']:.2f} / {dd['p90']:.2f} / {dd['max']:.2f} s |",
             f"| isolation delay median / p90 / max | {idl['median']:.2f} / {idl['p90']:.2f} / {idl['max']:.2f} s |"]
    if abrupt:
        lines.append(f"| stuck and dead faults | {pct(min(k['detection_rate'] for k in abrupt))} detected within "
                     f"{max(k['detection_delay']['max'] for k in abrupt):.2f} s, isolated within "
                     f"{max(k['isolation_delay']['max'] for k in abrupt):.2f} s |")
    lines += [f"| worst deviation after a fault | {w['value']:.2g} m, {y['value']:.2g}° |", "",
              "| true \\ isolated | none | T1 | T2 | T3 | T4 |", "|---|---|---|---|---|---|"]
    for label, counts in zip(["none", "T1", "T2", "T3", "T4"], s["confusion_matrix"]["rows_true_cols_isolated"]):
        lines.append(f"| **{label}** | " + " | ".join(str(k) for k in counts) + " |")
    return "\n".join(lines) + "\n"


def take_campaign(src: Path) -> None:
    """Copy a finished shipped campaign (summary.json, runs.jsonl, figures) into docs/campaign/."""
    s = json.loads((src / "summary.json").read_text())
    from cosim.campaign import SHIPPED_CAMPAIGN, load_campaign
    if s.get("campaign") != json.loads(json.dumps(load_campaign(SHIPPED_CAMPAIGN).to_json())):
        raise SystemExit(f"docs_numbers: {src} is not a run of the shipped campaign")
    if s["runs"] != s["campaign"]["runs"]:
        raise SystemExit(f"docs_numbers: {src} holds {s['runs']} of {s['campaign']['runs']} runs: finish it (--resume)")
    CAMPAIGN_DATA.mkdir(parents=True, exist_ok=True)
    rows = sorted((json.loads(line) for line in (src / "runs.jsonl").read_text().splitlines() if line.strip()),
                  key=lambda r: r["index"])
    for r in rows:   # machine-dependent, not results
        r.pop("wall_time", None)
        r.pop("cpu_time", None)
    (CAMPAIGN_DATA / "runs.jsonl").write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in rows))
    s.pop("run_wall_time_s", None)
    (CAMPAIGN_DATA / "summary.json").write_text(json.dumps(s, indent=2) + "\n")
    for png in ("confusion.png", "delays.png", "deviation.png"):
        if (src / png).is_file():
            shutil.copyfile(src / png, CAMPAIGN_DATA / png)


def spot_check_campaign() -> list[str]:
    """Re-run a few stored runs of the shipped campaign (the first ones, the worst and the missed):
    the stored results must be those of the FMUs built now."""
    from cosim.campaign import SHIPPED_CAMPAIGN, load_campaign
    from cosim.campaign.case import RunTask, run_one
    s, rows = campaign_data()
    by = {r["index"]: r for r in rows}
    spec = load_campaign(SHIPPED_CAMPAIGN)
    picks = sorted({*SPOT_RUNS, s["worst_position_deviation_m"]["run"], *(m["index"] for m in s["missed_runs"])})
    from cosim.campaign.stats import summarize
    again = summarize(rows, s.get("campaign"))
    again.pop("run_wall_time_s", None)
    problems = [] if json.loads(json.dumps(again)) == s else \
        ["docs/campaign/summary.json is not the summary of docs/campaign/runs.jsonl"]
    for i in picks:
        new = run_one(RunTask(spec, i, str(ROOT / "build" / "ROVPlant.fmu"), str(ROOT / "build" / "ROVController.fmu")))
        old = by[i]
        for k in ("status", "detected", "isolated", "false_alarm", "t_detect", "t_isolate", "max_pos_dev",
                  "max_yaw_dev"):
            a, b = old.get(k), new.get(k)
            same = (a == b) if not isinstance(a, float) or not isinstance(b, float) else \
                math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-12)
            if not same:
                problems.append(f"campaign run {i}: {k} is {b!r} now, {a!r} in docs/campaign/runs.jsonl")
    return problems


# ----------------------------------------------------------------------------- regions
def renderers(tmp: Path) -> dict[str, Callable[[], str]]:
    cache: dict[str, Any] = {}

    def runs() -> dict[str, Any]:
        if "paper" not in cache:
            cache["paper"] = paper_runs(tmp)
        return cache["paper"]

    return {"paper-results": lambda: render_paper(runs(), readme=True),
            "paper-run-results": lambda: render_paper(runs(), readme=False),
            "paper-jacobi": lambda: render_jacobi(runs()),
            "interface-tables": render_interfaces,
            "campaign-readme": render_campaign_readme,
            "campaign-results": render_campaign_doc}


def rewrite(text: str, render: dict[str, Callable[[], str]], where: str) -> str:
    def sub(m: re.Match[str]) -> str:
        name = m.group("name")
        if name not in render:
            raise SystemExit(f"docs_numbers: {where}: unknown generated region {name!r}")
        return m.group(1) + render[name]() + m.group(4)
    return REGION.sub(sub, text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="scripts/docs_numbers.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="change nothing; exit 1 with a diff if a region is stale")
    ap.add_argument("--campaign", type=Path, metavar="DIR", help="a finished `rov-cosim campaign shipped --out DIR`")
    a = ap.parse_args(argv)
    if a.campaign and a.check:
        ap.error("--campaign rewrites docs/campaign/; not with --check")
    if a.campaign:
        take_campaign(a.campaign)
    stale: list[str] = []
    with tempfile.TemporaryDirectory(prefix="docs-numbers-") as tmp:
        render = renderers(Path(tmp))
        for doc in DOCS:
            old = doc.read_text(encoding="utf-8")
            new = rewrite(old, render, doc.name)
            if new == old:
                continue
            rel = doc.relative_to(ROOT)
            if a.check:
                stale.append("".join(difflib.unified_diff(old.splitlines(True), new.splitlines(True),
                                                          f"{rel} (committed)", f"{rel} (now)")))
            else:
                doc.write_text(new, encoding="utf-8")
                print(f"rewrote {rel}")
    if a.check:
        stale += spot_check_campaign()
        if stale:
            print("\n".join(stale))
            print("docs_numbers: stale; regenerate with .venv/bin/python scripts/docs_numbers.py "
                  "(after a new shipped campaign: --campaign DIR)", file=sys.stderr)
            return 1
        print("docs_numbers: every generated region is current")
    return 0


if __name__ == "__main__":
    sys.exit(main())
