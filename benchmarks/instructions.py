"""Instructions per co-simulation step of the ROV pair: a count, not a time, so it does not move
with the machine's load (issue 10).

    .venv/bin/python benchmarks/instructions.py [--plant F] [--controller F] [--steps-1ms N]
                                               [--steps-10ms N] [--top 15] [--json out.json]
                                               [--baseline REV [--campaign-runs 12]
                                                [--campaign-repeats 3]]

The C loop of benchmarks/cloop.c (the FMUs' shared libraries dlopen'ed, fmi2 functions called
directly) runs under valgrind's callgrind for N and for 2N communication steps; the difference of
the two counts divided by N is the cost of a step with start-up (loading, instantiation,
initialisation, the first moves of the paper scenario) cancelled.  Printed per FMU (its own
functions plus the libm/libc calls they make), the FMI layer's share (the fmi2* and fmu_*
functions), each FMU's model without the layer, the loop itself, and per function (exclusive
cost, the top entries), at h = 1 ms and 10 ms.

--baseline REV builds that git revision's two FMUs outside the checkout (benchmarks/baseline.py:
git archive into a temporary directory, built by that revision's own fmus/build.py) and counts
them in the same run: every table then has a before (REV) and an after (--plant/--controller)
column and their ratio.  It also times campaign throughput before and after: runs per second on
one worker (one core) of the same fixed runs of the shipped realistic campaign
(cosim/data/campaign-realistic.toml: sensor noise, missions, current changes, faults of every
kind) with every run's horizon 150 s at its 10 ms step, through the campaign machinery
(cosim.campaign: run_one on a LocalExecutor), best of --campaign-repeats interleaved repeats.
A command, not a test.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench  # noqa: E402

ROOT = bench.ROOT
MODELS = ("ROVPlant.so", "ROVController.so")


def callgrind(exe: Path, spec: Path, h: float, steps: int, work: Path, tag: str) -> Path:
    out = work / f"callgrind.{tag}.out"
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", str(exe), str(spec), repr(h),
                    str(steps), "1"], check=True, capture_output=True, text=True)
    return out


def parse(out: Path) -> tuple[dict[tuple[str, str], int], dict[str, int]]:
    """Exclusive instructions per (object, function), and per object the instructions of the calls
    it makes into other objects (libm, libc), from a callgrind output file.  callgrind_annotate
    would merge the two FMUs' functions of the same name (the shared FMI layer is in both)."""
    names: dict[str, dict[str, str]] = {"ob": {}, "fn": {}}
    excl: dict[tuple[str, str], int] = defaultdict(int)
    external: dict[str, int] = defaultdict(int)
    ob = fn = cob = ""
    after_calls = False

    def name(kind: str, value: str) -> str:
        m = re.match(r"\((\d+)\)\s*(.*)", value)
        if not m:
            return value
        if m[2]:
            names[kind][m[1]] = m[2]
        return names[kind].get(m[1], m[1])

    for raw in out.read_text(errors="replace").splitlines():
        if not raw or raw[0] == "#":
            continue
        key, sep, value = raw.partition("=")
        if sep and key in ("ob", "fn", "cob", "cfn", "calls", "fl", "fi", "fe", "cfi", "cfl"):
            if key == "ob":
                ob = Path(name("ob", value)).name
            elif key == "fn":
                fn = name("fn", value)
                cob = ob
            elif key == "cob":
                cob = Path(name("ob", value)).name
            elif key == "cfn":
                name("fn", value)
            elif key == "calls":
                after_calls = True
            continue
        if raw[0].isdigit() or raw[0] in "+-*":
            parts = raw.split()
            if len(parts) < 2:
                continue
            cost = int(parts[1])
            if after_calls:
                if cob != ob:
                    external[ob] += cost
                after_calls = False
                cob = ob
            else:
                excl[(ob, fn)] += cost
    return excl, external


def per_step(a: dict[tuple[str, str], int], b: dict[tuple[str, str], int], n: int) -> dict[tuple[str, str], float]:
    return {k: (b.get(k, 0) - a.get(k, 0)) / n for k in set(a) | set(b)}


def is_layer(func: str) -> bool:
    """The shared FMI layer's functions (fmu_layer.c, fmu3_layer.c, fmu_core.c): their prefixes."""
    return func.startswith(("fmi2", "fmi3", "fmu_"))


def measure(exe: Path, spec: Path, h: float, n: int, work: Path) -> dict[str, Any]:
    runs = [parse(callgrind(exe, spec, h, steps, work, f"{h:g}-{steps}")) for steps in (n, 2 * n)]
    excl = per_step(runs[0][0], runs[1][0], n)
    ext = {k: (runs[1][1].get(k, 0) - runs[0][1].get(k, 0)) / n for k in set(runs[0][1]) | set(runs[1][1])}
    total = sum(excl.values())
    fmus = {obj: sum(v for (o, _), v in excl.items() if o == obj) + ext.get(obj, 0.0)
            for obj in {o for o, _ in excl} if obj.startswith("ROV") and obj.endswith(".so")}
    # the shared FMI layer's own work (fmu_layer.c, fmu_core.c, the generated tables) per FMU
    layer = {obj: sum(v for (o, f), v in excl.items() if o == obj and is_layer(f)) for obj in fmus}
    top = sorted(((v, f"{func} [{obj}]") for (obj, func), v in excl.items() if v > 0), reverse=True)
    return {"h": h, "steps": n, "instructions_per_step": total, "per_fmu": fmus, "fmi_layer": layer,
            "top": top}


def count(exe: Path, plant: Path, controller: Path, work: Path, steps: tuple[int, int]) -> list[dict[str, Any]]:
    work.mkdir(parents=True, exist_ok=True)
    spec = bench.write_cloop_spec(plant, controller, work)
    return [measure(exe, spec, h, n, work) for h, n in zip((0.001, 0.01), steps)]


def parts(r: dict[str, Any]) -> list[tuple[str, float]]:
    """The rows of the parts table: per FMU (with libm), its model without the layer, the layer."""
    total = float(r["instructions_per_step"])
    fmus, layer = r["per_fmu"], r["fmi_layer"]
    rows: list[tuple[str, float]] = [("all (per communication step)", total)]
    for obj in MODELS:
        if obj in fmus:
            rows.append((f"{obj} (with the libm/libc calls it makes)", fmus[obj]))
            rows.append((f"{obj}: model without the FMI layer", fmus[obj] - layer.get(obj, 0.0)))
            rows.append((f"{obj}: FMI layer (fmi2*, fmu_* functions)", layer.get(obj, 0.0)))
    rows.append(("FMI layer, both FMUs", sum(layer.values())))
    rows.append(("the loop itself (cloop.c, outside the FMUs)", total - sum(fmus.values())))
    return rows


def print_single(results: list[dict[str, Any]], top: int) -> None:
    for r in results:
        total = float(r["instructions_per_step"])
        print(f"\n### h = {r['h'] * 1000:g} ms: {total:,.0f} instructions per communication step "
              f"(callgrind, steps {r['steps']} to {2 * int(r['steps'])})\n")
        print("| part | instructions per step | share |\n|---|---|---|")
        for label, v in parts(r)[1:]:
            print(f"| {label} | {v:,.0f} | {100 * v / total:.1f} % |")
        print("\n| function (exclusive) | instructions per step | share |\n|---|---|---|")
        for v, name in r["top"][:top]:
            print(f"| {name} | {v:,.0f} | {100 * v / total:.1f} % |")


def _ratio(before: float, after: float) -> str:
    if before <= 0:
        return "new" if after > 0 else "-"
    return f"{after / before:.2f}"


def print_compare(old: list[dict[str, Any]], new: list[dict[str, Any]], rev: str, top: int) -> None:
    for a, b in zip(old, new):
        print(f"\n### h = {a['h'] * 1000:g} ms: {float(a['instructions_per_step']):,.0f} -> "
              f"{float(b['instructions_per_step']):,.0f} instructions per communication step "
              f"(callgrind, steps {a['steps']} to {2 * int(a['steps'])}; before = {rev})\n")
        print("| part | before | after | after / before |\n|---|---|---|---|")
        for (label, va), (_, vb) in zip(parts(a), parts(b)):
            print(f"| {label} | {va:,.0f} | {vb:,.0f} | {_ratio(va, vb)} |")
        fa = {name: v for v, name in a["top"]}
        fb = {name: v for v, name in b["top"]}
        names = sorted(set(fa) | set(fb), key=lambda k: -max(fa.get(k, 0.0), fb.get(k, 0.0)))[:top]
        print("\n| function (exclusive) | before | after | after / before |\n|---|---|---|---|")
        for k in names:
            print(f"| {k} | {fa.get(k, 0.0):,.0f} | {fb.get(k, 0.0):,.0f} | {_ratio(fa.get(k, 0.0), fb.get(k, 0.0))} |")


# ----------------------------------------------------------------------------- campaign throughput

THROUGHPUT_HORIZON = 150.0


def throughput_spec() -> Any:
    """The shipped realistic campaign with every run 150 s long (the families of 120 s stretched;
    their fault windows stay where they were)."""
    from cosim.campaign import REALISTIC_CAMPAIGN
    from cosim.campaign.spec import parse_campaign
    import tomllib
    data = tomllib.loads(REALISTIC_CAMPAIGN.read_text())
    data["simulation"]["horizon"] = THROUGHPUT_HORIZON
    for fam in data.get("family", []):
        fam["horizon"] = THROUGHPUT_HORIZON
    return parse_campaign(data, f"{REALISTIC_CAMPAIGN} (horizon {THROUGHPUT_HORIZON:g} s)")


def throughput_indices(spec: Any, runs: int) -> list[int]:
    """A fixed set of runs spread over the campaign (all families, faulty and fault-free)."""
    total = sum(f.runs for f in spec.families) if spec.families else spec.runs
    stride = max(1, total // runs)
    return list(range(0, stride * runs, stride))[:runs]


def campaign_rate(plant: Path, controller: Path, spec: Any, indices: list[int]) -> tuple[float, float]:
    """(runs per wall second, runs per CPU second) of these runs on a warmed-up pool of one worker."""
    from cosim.campaign.case import RunTask, run_one
    from cosim.campaign.executors import LocalExecutor
    tasks = [RunTask(spec, i, str(plant), str(controller)) for i in indices]
    with LocalExecutor(1) as ex:
        ex.warm_up()
        list(ex.map_unordered(run_one, tasks[:1]))  # the worker builds/loads what it caches
        t0 = time.perf_counter()
        rows = list(ex.map_unordered(run_one, tasks))
        wall = time.perf_counter() - t0
    bad = [r for r in rows if r["status"] != "ok"]
    if bad:
        raise SystemExit(f"instructions: campaign run {bad[0].get('index')} failed with {plant.name}, "
                         f"{controller.name}: {bad[0]['error']}")
    return len(rows) / wall, len(rows) / sum(r["cpu_time"] for r in rows)


def print_throughput(old: tuple[Path, Path], new: tuple[Path, Path], rev: str, runs: int,
                     repeats: int) -> dict[str, Any]:
    spec = throughput_spec()
    idx = throughput_indices(spec, runs)
    best: dict[str, list[float]] = {"before": [0.0, 0.0], "after": [0.0, 0.0]}
    for _ in range(repeats):  # interleaved, best of: load from elsewhere only slows a repeat down
        for tag, pair in (("before", old), ("after", new)):
            wall, cpu = campaign_rate(*pair, spec, idx)
            best[tag] = [max(best[tag][0], wall), max(best[tag][1], cpu)]
    print(f"\n### Campaign throughput: {len(idx)} runs of the realistic campaign (runs {idx[0]}..{idx[-1]} "
          f"every {idx[1] - idx[0] if len(idx) > 1 else 1}), {THROUGHPUT_HORIZON:g} s at 10 ms, one worker, "
          f"best of {repeats}\n")
    print("| | before | after | after / before |\n|---|---|---|---|")
    print(f"| runs per second (one worker = one core) | {best['before'][0]:.2f} | {best['after'][0]:.2f} | "
          f"{best['after'][0] / best['before'][0]:.2f} |")
    print(f"| runs per CPU second | {best['before'][1]:.2f} | {best['after'][1]:.2f} | "
          f"{best['after'][1] / best['before'][1]:.2f} |")
    return {"runs": idx, "before": best["before"], "after": best["after"], "baseline": rev}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plant", type=Path, default=ROOT / "build" / "ROVPlant.fmu")
    ap.add_argument("--controller", type=Path, default=ROOT / "build" / "ROVController.fmu")
    ap.add_argument("--steps-1ms", type=int, default=2000)
    ap.add_argument("--steps-10ms", type=int, default=500)
    ap.add_argument("--top", type=int, default=15)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--baseline", metavar="REV", default=None,
                    help="git revision whose FMUs are counted beside these (before/after tables and throughput)")
    ap.add_argument("--campaign-runs", type=int, default=12,
                    help="with --baseline: runs of the throughput comparison (0: none)")
    ap.add_argument("--campaign-repeats", type=int, default=3)
    a = ap.parse_args(argv)
    if shutil.which("valgrind") is None or shutil.which("callgrind_annotate") is None:
        print("instructions: valgrind (with callgrind_annotate) is not installed", file=sys.stderr)
        return 2
    new = (a.plant.resolve(), a.controller.resolve())
    for f in new:
        if not f.is_file():
            ap.error(f"{f}: no such FMU")
    old = None
    if a.baseline is not None:
        from baseline import BaselineError, build_revision
        try:
            old = build_revision(a.baseline)
        except BaselineError as exc:
            print(exc, file=sys.stderr)
            return 2
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="rov-instr-") as tmp:
        work = Path(tmp)
        exe = bench.build_cloop(work / "cache")
        steps = (a.steps_1ms, a.steps_10ms)
        results = count(exe, *new, work / "after", steps)
        out["after"] = results
        if old is not None:
            before = count(exe, *old, work / "before", steps)
            out["before"] = before
            print_compare(before, results, a.baseline or "", a.top)
        else:
            print_single(results, a.top)
    if old is not None and a.campaign_runs > 0:
        out["throughput"] = print_throughput(old, new, a.baseline or "", a.campaign_runs, a.campaign_repeats)
    if a.json:
        a.json.write_text(json.dumps(out if old is not None else results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
