"""Fault and robustness campaigns on the C closed-loop harness (controller_c/sim_main.c).

Compiles the harness (plant_c + controller_c, no FMI) into a private directory and runs cases in
a process pool.  This is the design/tuning tool behind the figures in controller_c/README.md; the
pytest suite checks the same properties through the FMUs.

    .venv/bin/python controller_c/campaign.py matrix   [--h 0.01] [--scheme gs|jacobi]
    .venv/bin/python controller_c/campaign.py random   [--n 100]
    .venv/bin/python controller_c/campaign.py paper
"""

from __future__ import annotations

import argparse
import logging
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
log = logging.getLogger("campaign")

#: (label, fault_type, fault_value): issue 3's four fault kinds
FAULT_KINDS = [
    ("stuck+2000", 1, 2000.0),
    ("stuck-2000", 1, -2000.0),
    ("dead", 1, 0.0),
    ("incipient2000", 2, 2000.0),
]


def build_harness(out_dir: Path) -> Path:
    """Compile the harness; returns the executable's path."""
    exe = out_dir / "rov_sim"
    cmd = [
        "cc", "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror",
        f"-I{ROOT / 'plant_c'}", f"-I{ROOT / 'controller_c'}",
        str(ROOT / "controller_c" / "sim_main.c"), str(ROOT / "controller_c" / "rov_controller.c"),
        str(ROOT / "plant_c" / "rov_plant.c"), "-lm", "-o", str(exe),
    ]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"harness build failed: {' '.join(cmd)}\n{res.stderr}")
    return exe


def run_case(exe: Path, **opts: object) -> dict[str, float]:
    """One 150 s closed-loop run; returns the harness's name=value figures."""
    args = [str(exe)] + [f"{k}={v}" for k, v in opts.items()]
    res = subprocess.run(args, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"harness run failed: {' '.join(args)}\n{res.stderr}")
    out: dict[str, float] = {}
    for item in res.stdout.split():
        name, _, value = item.partition("=")
        out[name] = float(value)
    return out


def run_many(exe: Path, cases: list[dict[str, object]]) -> list[dict[str, float]]:
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 2) as pool:
        return list(pool.map(lambda c: run_case(exe, **c), cases))


def matrix(exe: Path, h: float, scheme: str, extra: dict[str, object]) -> int:
    cases = []
    for k in range(1, 5):
        for label, ftype, fval in FAULT_KINDS:
            for pert in (1, -1):
                cases.append(dict(h=h, scheme=scheme, pert=pert, ft=k, ftype=ftype, fval=fval,
                                  ftau=5.0, ftime=70.0, tend=110.0, **extra))
    res = run_many(exe, cases)
    bad = 0
    print(f"{'thr':>3} {'fault':>14} {'pert':>4} {'detect[s]':>9} {'isolate[s]':>10} {'got':>3} "
          f"{'conf':>6} {'est[N]':>8} {'dxy[m]':>7} {'dphi[deg]':>9}")
    for c, r in zip(cases, res):
        label = next(lbl for lbl, t, v in FAULT_KINDS if t == c["ftype"] and v == c["fval"])
        ok = int(r["thruster"]) == c["ft"]
        bad += not ok
        print(f"{c['ft']:>3} {label:>14} {c['pert']:>4} {r['t_detect'] - 70:9.3f} "
              f"{r['t_isolate'] - 70:10.3f} {int(r['thruster']):>3} {r['conf']:6.3f} "
              f"{r['estimate']:8.1f} {max(r['post_dx'], r['post_dy']):7.4f} "
              f"{r['post_dphi_deg']:9.3f}{'' if ok else '  WRONG'}")
    print(f"wrong isolations: {bad} of {len(cases)}")
    return 1 if bad else 0


def random_runs(exe: Path, n: int, h: float, scheme: str, extra: dict[str, object]) -> int:
    cases = [dict(h=h, scheme=scheme, seed=s, ft=0, tend=150.0, **extra) for s in range(n)]
    res = run_many(exe, cases)
    det = [c["seed"] for c, r in zip(cases, res) if r["t_detect"] >= 0]
    env = [max(r[f"s_env{i}"] for r in res) for i in (1, 2, 3)]
    arm = max(r["t_armed"] for r in res)
    err = max(max(r["pre_dx"], r["pre_dy"]) for r in res)
    dmax = [max(r[f"d{i}"] for r in res) for i in (1, 2, 3)]
    ddot = [max(r[f"ddot{i}"] for r in res) for i in (1, 2, 3)]
    emax = [max(r[f"es{i}"] for r in res) for i in (1, 2, 3)]
    print(f"{n} seeded fault-free runs: detections in seeds {det or 'none'}; surface envelope "
          f"after arming |s| <= {env[0]:.3e} {env[1]:.3e} {env[2]:.3e}; armed by {arm:.2f} s; "
          f"max |x-1|,|y-1| over 40-70 s {err:.2e} m\n  after arming: |d| <= "
          f"{dmax[0]:.3e} {dmax[1]:.3e} {dmax[2]:.3e}, |d_dot| <= {ddot[0]:.3e} {ddot[1]:.3e} "
          f"{ddot[2]:.3e}, |e| <= {emax[0]:.3e} {emax[1]:.3e} {emax[2]:.3e}")
    return 1 if det else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("what", choices=["matrix", "random", "paper"])
    ap.add_argument("--h", type=float, default=0.01)
    ap.add_argument("--scheme", default="gs", choices=["gs", "jacobi"])
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--set", action="append", default=[], help="controller parameter name=value")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    extra = dict(item.split("=", 1) for item in args.set)
    with tempfile.TemporaryDirectory() as tmp:
        exe = build_harness(Path(tmp))
        if args.what == "matrix":
            return matrix(exe, args.h, args.scheme, extra)
        if args.what == "random":
            return random_runs(exe, args.n, args.h, args.scheme, extra)
        for scheme in ("gs", "jacobi"):
            for h in (0.01, 0.001):
                for pert in (1, -1):
                    r = run_case(exe, h=h, scheme=scheme, pert=pert, ft=2, ftype=1, fval=2000.0,
                                 **extra)
                    print(f"{scheme:6} h={h:<5} pert={pert:+d} " + " ".join(
                        f"{k}={v:.4g}" for k, v in r.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
