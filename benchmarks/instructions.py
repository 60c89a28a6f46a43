"""Instructions per co-simulation step of the ROV pair: a count, not a time, so it does not move
with the machine's load (issue 10).

    .venv/bin/python benchmarks/instructions.py [--plant F] [--controller F] [--steps-1ms N]
                                               [--steps-10ms N] [--top 15] [--json out.json]

The C loop of benchmarks/cloop.c (the FMUs' shared libraries dlopen'ed, fmi2 functions called
directly) runs under valgrind's callgrind for N and for 2N communication steps; the difference of
the two counts divided by N is the cost of a step with start-up (loading, instantiation,
initialisation, the first moves of the paper scenario) cancelled.  Printed per FMU (its own
functions plus the libm/libc calls they make), the FMI layer's share, the loop itself, and per
function (exclusive cost, the top entries), at h = 1 ms and 10 ms.  A command, not a test.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench  # noqa: E402

ROOT = bench.ROOT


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


def measure(exe: Path, spec: Path, h: float, n: int, work: Path) -> dict[str, object]:
    runs = [parse(callgrind(exe, spec, h, steps, work, f"{h:g}-{steps}")) for steps in (n, 2 * n)]
    excl = per_step(runs[0][0], runs[1][0], n)
    ext = {k: (runs[1][1].get(k, 0) - runs[0][1].get(k, 0)) / n for k in set(runs[0][1]) | set(runs[1][1])}
    total = sum(excl.values())
    fmus = {obj: sum(v for (o, _), v in excl.items() if o == obj) + ext.get(obj, 0.0)
            for obj in {o for o, _ in excl} if obj.startswith("ROV") and obj.endswith(".so")}
    # the shared FMI layer's own work (fmu_layer.c, fmu_core.c, the generated tables) per FMU
    layer = {obj: sum(v for (o, f), v in excl.items() if o == obj and f.startswith(("fmi2", "fmu_")))
             for obj in fmus}
    top = sorted(((v, f"{func} [{obj}]") for (obj, func), v in excl.items() if v > 0), reverse=True)
    return {"h": h, "steps": n, "instructions_per_step": total, "per_fmu": fmus, "fmi_layer": layer,
            "top": top}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plant", type=Path, default=ROOT / "build" / "ROVPlant.fmu")
    ap.add_argument("--controller", type=Path, default=ROOT / "build" / "ROVController.fmu")
    ap.add_argument("--steps-1ms", type=int, default=2000)
    ap.add_argument("--steps-10ms", type=int, default=500)
    ap.add_argument("--top", type=int, default=15)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    if shutil.which("valgrind") is None or shutil.which("callgrind_annotate") is None:
        print("instructions: valgrind (with callgrind_annotate) is not installed", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="rov-instr-") as tmp:
        work = Path(tmp)
        exe = bench.build_cloop(work / "cache")
        spec = bench.write_cloop_spec(a.plant, a.controller, work)
        results = [measure(exe, spec, h, n, work) for h, n in ((0.001, a.steps_1ms), (0.01, a.steps_10ms))]
    for r in results:
        total = float(r["instructions_per_step"])
        print(f"\n### h = {r['h'] * 1000:g} ms: {total:,.0f} instructions per communication step "
              f"(callgrind, steps {r['steps']} to {2 * int(r['steps'])})\n")
        print("| part | instructions per step | share |\n|---|---|---|")
        fmus, layer = r["per_fmu"], r["fmi_layer"]
        for obj, v in sorted(fmus.items()):
            print(f"| {obj} (with the libm/libc calls it makes) | {v:,.0f} | {100 * v / total:.1f} % |")
        print(f"| of which the FMI layer (fmi2*, fmu_* functions) | {sum(layer.values()):,.0f} | "
              f"{100 * sum(layer.values()) / total:.1f} % |")
        print(f"| the loop itself (cloop.c, outside the FMUs) | {total - sum(fmus.values()):,.0f} | "
              f"{100 * (total - sum(fmus.values())) / total:.1f} % |")
        print(f"\n| function (exclusive) | instructions per step | share |\n|---|---|---|")
        for v, name in r["top"][:a.top]:
            print(f"| {name} | {v:,.0f} | {100 * v / total:.1f} % |")
    if a.json:
        a.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
