"""Co-simulation speed of the ROV loop against its limit, and campaign throughput.

    .venv/bin/python benchmarks/bench.py [--plant build/ROVPlant.fmu] [--controller build/ROVController.fmu]
                                         [--sim-time-1ms 50] [--sim-time-10ms 150] [--repeats 3]
                                         [--campaign-runs 32] [--campaign-repeats 5] [--json out.json]

Prints one Markdown table: microseconds per co-simulation step (one macro step: controller and
plant each stepped once, their outputs exchanged and recorded) at h = 1 ms and 10 ms, for

* the C loop: benchmarks/cloop.c, the same FMUs' shared libraries dlopen'ed and their fmi2
  functions called directly, recording into a preallocated buffer - the limit;
* our master (cosim.master.Master) with the compiled stepping loop (the default) and with its
  Python loop;
* the naive fmpy loop: ``FMU2Slave.setReal/getReal`` with Python lists, recording into a list;
* libcosim (libcosimpy) with a time-series observer recording the same variables, in a
  subprocess pinned to one CPU: its fixed-step algorithm hands every FMU's step to a worker
  thread and waits for it, so on two shared cores an unpinned run measures thread wake-ups and
  scheduler noise rather than libcosim;

each with its ratio to the C loop; and the campaign throughput (runs/s of the shipped campaign's
runs, worker pool started before timing) with 1 and 2 workers and the speed-up, next to the speed-up
a pure CPU-bound Python loop gets from 2 processes at the same time: on a shared machine (other
jobs, shared vCPUs) that reference says what parallelism was there to be had.

Every engine records the seven connected variables (x, y, phi, T1..T4) every step.  Times are the
best of --repeats runs of the stepping loop alone (instantiation and initialisation excluded,
except for our master, whose figure is its whole ``run()``: setup, initialisation, stepping and
copying the record into the result).  The Gauss-Seidel engines (C loop, master, naive fmpy) run the
identical computation; the table's last line says whether their final states agree bit for bit.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import fmpy  # noqa: E402
from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402

PLANT_OUT = ["x", "y", "phi"]
PLANT_MEAS = ["x_meas", "y_meas", "phi_meas"]   # what the plant hands the controller (= x, y, phi, sensor off)
CTRL_OUT = ["T1", "T2", "T3", "T4"]


# ----------------------------------------------------------------------------- helpers

def vrs(md: Any, names: list[str]) -> list[int]:
    by_name = {v.name: v.valueReference for v in md.modelVariables}
    missing = [n for n in names if n not in by_name]
    if missing:
        raise SystemExit(f"bench: {md.modelName} lacks {missing}")
    return [by_name[n] for n in names]


def cpu_pin() -> int:
    """The CPU to pin single-threaded subprocesses to: the last one this process may use."""
    return max(os.sched_getaffinity(0))


# ----------------------------------------------------------------------------- (d) the C loop

def build_cloop(cache: Path) -> Path:
    src = ROOT / "benchmarks" / "cloop.c"
    inc = Path(fmpy.__file__).parent / "c-code"
    digest = hashlib.sha256(src.read_bytes()).hexdigest()[:16]
    exe = cache / f"cloop-{digest}"
    if not exe.exists():
        cache.mkdir(parents=True, exist_ok=True)
        tmp = exe.with_suffix(".tmp")
        cmd = [os.environ.get("CC", "cc"), "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror",
               f"-I{inc}", str(src), "-o", str(tmp), "-ldl"]
        subprocess.run(cmd, check=True)
        os.replace(tmp, exe)
    return exe


def write_cloop_spec(plant: Path, ctrl: Path, work: Path) -> Path:
    """The spec file of benchmarks/cloop.c for the ROV pair: both FMUs unpacked under work, the
    plant's measured outputs to the controller, its thrusts back, Gauss-Seidel controller first."""
    lines = []
    mds = []
    for k, fmu in enumerate((plant, ctrl)):
        md = read_model_description(str(fmu))
        d = Path(extract(str(fmu), unzipdir=str(work / f"c{k}")))
        mid = md.coSimulation.modelIdentifier
        so = d / "binaries" / "linux64" / f"{mid}.so"
        lines.append(f"fmu {so} {mid} {md.guid} {(d / 'resources').as_uri()}")
        mds.append(md)
    pmd, cmd_ = mds
    for src_vr, dst_vr in zip(vrs(pmd, PLANT_MEAS), vrs(cmd_, PLANT_OUT)):
        lines.append(f"conn 0 {src_vr} 1 {dst_vr}")
    for src_vr, dst_vr in zip(vrs(cmd_, CTRL_OUT), vrs(pmd, CTRL_OUT)):
        lines.append(f"conn 1 {src_vr} 0 {dst_vr}")
    lines += [f"rec 0 {v}" for v in vrs(pmd, PLANT_OUT)] + [f"rec 1 {v}" for v in vrs(cmd_, CTRL_OUT)]
    lines.append("order 1 0")  # Gauss-Seidel: controller on the fresh measurement, then plant
    spec = work / "cloop.spec"
    spec.write_text("\n".join(lines) + "\n")
    return spec


def c_loop(exe: Path, plant: Path, ctrl: Path, h: float, steps: int, repeats: int,
           work: Path) -> tuple[float, tuple[float, ...]]:
    spec = write_cloop_spec(plant, ctrl, work)
    out = subprocess.run([str(exe), str(spec), repr(h), str(steps), str(repeats)],
                         capture_output=True, text=True, check=True)
    fields = dict(kv.split("=") for kv in out.stdout.split())
    return float(fields["us_per_step"]), tuple(float(v) for v in fields["last"].split(","))


# ----------------------------------------------------------------------------- (a) our master

def master(plant: Path, ctrl: Path, h: float, steps: int, repeats: int,
           backend: str, record_all: bool = False) -> tuple[float, tuple[float, ...], str]:
    from cosim.fmu import FMUComponent
    from cosim.master import Master
    from cosim.system import CONTROLLER, PLANT, ROV_CONNECTIONS
    best = float("inf")
    last: tuple[float, ...] = ()
    active = backend
    for _ in range(repeats):
        with FMUComponent(plant, PLANT) as p, FMUComponent(ctrl, CONTROLLER) as c:
            if backend == "compiled":
                from cosim.fastloop import CompiledBackend
                be: Any = CompiledBackend()
            else:
                be = backend
            m = Master([p, c], ROV_CONNECTIONS, order=[CONTROLLER, PLANT],
                       record=None if record_all else {PLANT: PLANT_OUT, CONTROLLER: CTRL_OUT},
                       backend=be)
            t0 = time.perf_counter()
            r = m.run(steps * h, h)
            wall = time.perf_counter() - t0
            if not r.completed:
                raise SystemExit(f"bench: master run failed: {r.stop_message()}")
            active = getattr(m.backend, "active", m.backend.name)
        best = min(best, wall / steps * 1e6)
        last = tuple(float(r[f"{PLANT}.{v}"][-1]) for v in PLANT_OUT) + \
            tuple(float(r[f"{CONTROLLER}.{v}"][-1]) for v in CTRL_OUT)
    return best, last, active


# ----------------------------------------------------------------------------- (b) naive fmpy

def _slave(path: Path, name: str) -> tuple[FMU2Slave, Any, str]:
    md = read_model_description(str(path))
    d = extract(str(path))
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=name)
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    return s, md, d


def naive_fmpy(plant: Path, ctrl: Path, h: float, steps: int, repeats: int) -> tuple[float, tuple[float, ...]]:
    best = float("inf")
    last: tuple[float, ...] = ()
    for _ in range(repeats):
        p, pmd, pd = _slave(plant, "plant")
        c, cmd_, cd = _slave(ctrl, "controller")
        p_out, c_in = vrs(pmd, PLANT_MEAS), vrs(cmd_, PLANT_OUT)
        c_out, p_in = vrs(cmd_, CTRL_OUT), vrs(pmd, CTRL_OUT)
        p.enterInitializationMode()
        c.enterInitializationMode()
        for _ in range(2):  # as the master: propagate initial outputs to inputs
            c.setReal(c_in, p.getReal(p_out))
            p.setReal(p_in, c.getReal(c_out))
        p.exitInitializationMode()
        c.exitInitializationMode()
        c.setReal(c_in, p.getReal(p_out))
        p.setReal(p_in, c.getReal(c_out))
        x = p.getReal(p_out)
        record = []
        t_start = time.perf_counter()
        for n in range(steps):
            t = n * h
            c.setReal(c_in, x)
            c.doStep(t, h)
            T = c.getReal(c_out)
            p.setReal(p_in, T)
            p.doStep(t, h)
            x = p.getReal(p_out)
            record.append(x + T)
        best = min(best, (time.perf_counter() - t_start) / steps * 1e6)
        last = tuple(record[-1])
        for s, d in ((p, pd), (c, cd)):
            s.terminate()
            s.freeInstance()
            s.freeLibrary()
            shutil.rmtree(d, ignore_errors=True)
    return best, last


# ----------------------------------------------------------------------------- (c) libcosim

LIBCOSIM_CHILD = textwrap.dedent("""
    import json, os, sys, time
    os.sched_setaffinity(0, {{{cpu}}})      # before libcosim starts its worker threads
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)   # its default prints every FMU log line (trace)
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimEnums import CosimVariableType
    plant, ctrl, h_ns, steps, repeats = {plant!r}, {ctrl!r}, {h_ns}, {steps}, {repeats}
    p_out, c_in, c_out, p_in = {p_out}, {c_in}, {c_out}, {p_in}
    best = float("inf")
    for _ in range(repeats):
        ex = CosimExecution.from_step_size(step_size=h_ns)
        pi = ex.add_local_slave(CosimLocalSlave(fmu_path=plant, instance_name="plant"))
        ci = ex.add_local_slave(CosimLocalSlave(fmu_path=ctrl, instance_name="controller"))
        for a, b in zip(p_out, c_in):
            ex.connect_real_variables(pi, a, ci, b)
        for a, b in zip(c_out, p_in):
            ex.connect_real_variables(ci, a, pi, b)
        obs = CosimObserver.create_time_series(buffer_size=steps + 10)
        ex.add_observer(obs)
        for v in p_out:
            obs.start_time_series(pi, v, CosimVariableType.REAL)
        for v in c_out:
            obs.start_time_series(ci, v, CosimVariableType.REAL)
        ex.step(1)                          # initialisation and the first step, not timed
        t0 = time.perf_counter()
        ex.step(steps)
        best = min(best, (time.perf_counter() - t0) / steps * 1e6)
        del ex
    print(json.dumps({{"us_per_step": best}}))
""")


def libcosim(plant: Path, ctrl: Path, h: float, steps: int, repeats: int) -> float | None:
    pmd, cmd_ = read_model_description(str(plant)), read_model_description(str(ctrl))
    code = LIBCOSIM_CHILD.format(cpu=cpu_pin(), plant=str(plant), ctrl=str(ctrl),
                                 h_ns=int(round(h * 1e9)), steps=steps, repeats=repeats,
                                 p_out=vrs(pmd, PLANT_MEAS), c_in=vrs(cmd_, PLANT_OUT),
                                 c_out=vrs(cmd_, CTRL_OUT), p_in=vrs(pmd, CTRL_OUT))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=900)
    if proc.returncode != 0:
        print(f"bench: libcosim run failed (exit {proc.returncode}): {proc.stderr.strip()[-500:]}",
              file=sys.stderr)
        return None
    return float(json.loads(proc.stdout.strip().splitlines()[-1])["us_per_step"])


# ----------------------------------------------------------------------------- campaign throughput

def campaign_throughput(plant: Path, ctrl: Path, runs: int, workers: int) -> tuple[float, float, float]:
    """runs/s for ``runs`` runs of the shipped campaign on a warmed-up pool of ``workers``."""
    from cosim.campaign import SHIPPED_CAMPAIGN, load_campaign
    from cosim.campaign.case import RunTask, run_one
    from cosim.campaign.executors import LocalExecutor
    spec = load_campaign(SHIPPED_CAMPAIGN)
    tasks = [RunTask(spec, i, str(plant), str(ctrl)) for i in range(runs)]
    with LocalExecutor(workers) as ex:
        ex.warm_up()
        list(ex.map_unordered(run_one, tasks[:workers]))  # each worker builds/loads what it caches
        t0 = time.perf_counter()
        rows = list(ex.map_unordered(run_one, tasks))
        wall = time.perf_counter() - t0
    bad = [r for r in rows if r["status"] != "ok"]
    if bad:
        raise SystemExit(f"bench: campaign runs failed: {bad[0]['error']}")
    return runs / wall, wall, sum(r["cpu_time"] for r in rows) / runs


def _burn(_: int) -> float:
    t = time.perf_counter()
    s = 0
    for i in range(3_000_000):
        s += i
    return time.perf_counter() - t


def machine_parallelism(repeats: int) -> float:
    """Speed-up a pure CPU-bound task gets from 2 processes: what the machine gives (other load,
    shared or hyper-threaded vCPUs), against which the campaign speed-up is judged.  Best of
    ``repeats``, interleaved, as for the campaign."""
    from cosim.campaign.executors import LocalExecutor
    serial = parallel = float("inf")
    with LocalExecutor(2) as ex:
        ex.warm_up()
        list(ex.map_unordered(_burn, range(2)))
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(4):
                _burn(0)
            serial = min(serial, time.perf_counter() - t0)
            t0 = time.perf_counter()
            list(ex.map_unordered(_burn, range(8)))
            parallel = min(parallel, time.perf_counter() - t0)
    return serial * 2 / parallel


# ----------------------------------------------------------------------------- main

def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--plant", type=Path, default=ROOT / "build" / "ROVPlant.fmu")
    ap.add_argument("--controller", type=Path, default=ROOT / "build" / "ROVController.fmu")
    ap.add_argument("--sim-time-1ms", type=float, default=50.0, help="simulated seconds at h = 1 ms")
    ap.add_argument("--sim-time-10ms", type=float, default=150.0, help="simulated seconds at h = 10 ms")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--campaign-runs", type=int, default=32,
                    help="runs of the shipped campaign timed per worker count")
    ap.add_argument("--campaign-repeats", type=int, default=5,
                    help="interleaved repeats of the 1- and 2-worker campaign timing (best of)")
    ap.add_argument("--skip-libcosim", action="store_true")
    ap.add_argument("--json", type=Path, help="also write the figures as JSON")
    args = ap.parse_args(argv)
    for f in (args.plant, args.controller):
        if not f.is_file():
            print(f"bench: {f} not found (build: .venv/bin/python fmus/build.py --out build)", file=sys.stderr)
            return 2
    plant, ctrl = args.plant.resolve(), args.controller.resolve()
    load0 = os.getloadavg()[0]
    from cosim.fastloop.build import cache_dir
    exe = build_cloop(cache_dir())

    figures: dict[str, dict[str, float | None]] = {}
    checks: dict[str, dict[str, tuple[float, ...]]] = {}
    with tempfile.TemporaryDirectory(prefix="rov-bench-") as tmp:
        for label, h, sim in (("1 ms", 0.001, args.sim_time_1ms), ("10 ms", 0.01, args.sim_time_10ms)):
            steps = int(round(sim / h))
            print(f"bench: h = {label}, {steps} steps ...", file=sys.stderr)
            us_c, cs_c = c_loop(exe, plant, ctrl, h, steps, args.repeats, Path(tmp) / label.replace(" ", ""))
            us_mc, cs_mc, active = master(plant, ctrl, h, steps, args.repeats, "compiled")
            us_ma, _, _ = master(plant, ctrl, h, steps, args.repeats, "compiled", record_all=True)
            us_mp, cs_mp, _ = master(plant, ctrl, h, steps, args.repeats, "python")
            us_nf, cs_nf = naive_fmpy(plant, ctrl, h, steps, args.repeats)
            us_lc = None if args.skip_libcosim else libcosim(plant, ctrl, h, steps, args.repeats)
            figures[label] = {"c_loop": us_c, "master_compiled": us_mc, "master_compiled_all": us_ma,
                              "master_python": us_mp,
                              "naive_fmpy": us_nf, "libcosim_pinned": us_lc}
            checks[label] = {"c_loop": cs_c, "master_compiled": cs_mc, "master_python": cs_mp,
                             "naive_fmpy": cs_nf}
            if active != "compiled":
                print("bench: warning: the compiled loop fell back to Python", file=sys.stderr)

    print(f"bench: campaign throughput ({args.campaign_runs} runs) ...", file=sys.stderr)
    tp1 = tp2 = 0.0
    w1 = w2 = c1 = c2 = float("inf")
    for _ in range(args.campaign_repeats):  # interleaved, best of: load from elsewhere only slows
        t, w, c = campaign_throughput(plant, ctrl, args.campaign_runs, 1)
        tp1, w1, c1 = max(tp1, t), min(w1, w), min(c1, c)
        t, w, c = campaign_throughput(plant, ctrl, args.campaign_runs, 2)
        tp2, w2, c2 = max(tp2, t), min(w2, w), min(c2, c)
    par = machine_parallelism(args.campaign_repeats)

    n_outputs = sum(v.causality == "output" for f in (plant, ctrl)
                    for v in read_model_description(str(f)).modelVariables)
    rows = [("C loop: dlopen + direct fmi2 calls (the limit)", "c_loop"),
            ("rov-cosim master, compiled loop (campaign default)", "master_compiled"),
            (f"rov-cosim master, compiled loop, recording all {n_outputs} outputs", "master_compiled_all"),
            ("rov-cosim master, Python loop", "master_python"),
            ("naive fmpy loop (FMU2Slave.setReal/getReal, lists)", "naive_fmpy"),
            (f"libcosim 0.0.6 (libcosimpy), pinned to CPU {cpu_pin()}", "libcosim_pinned")]

    def cell(label: str, key: str) -> tuple[str, str]:
        v = figures[label][key]
        if v is None:
            return "n/a", "n/a"
        return f"{v:.3f}", f"{v / figures[label]['c_loop']:.2f}x"

    print()
    print("| µs per co-simulation step, recording every step | h = 1 ms | vs C loop | h = 10 ms | vs C loop |")
    print("|---|---:|---:|---:|---:|")
    for name, key in rows:
        a, ar = cell("1 ms", key)
        b, br = cell("10 ms", key)
        print(f"| {name} | {a} | {ar} | {b} | {br} |")
    print(f"| campaign throughput, 1 worker [runs/s, h = 10 ms, {args.campaign_runs} runs; "
          f"CPU {1e3 * c1:.0f} ms/run] | | | {tp1:.2f} | |")
    print(f"| campaign throughput, 2 workers [runs/s; CPU {1e3 * c2:.0f} ms/run] | | | {tp2:.2f} | "
          f"speed-up {tp2 / tp1:.2f}x |")
    print(f"| reference: a pure-Python CPU loop on 2 processes vs 1, measured now (what this machine gives) | | | | "
          f"speed-up {par:.2f}x |")
    agree = {label: len({v for v in checks[label].values()}) == 1 for label in checks}
    print()
    print("Gauss-Seidel engines' final states bit-identical: "
          + ", ".join(f"{k}: {'yes' if v else 'NO ' + str(checks[k])}" for k, v in agree.items())
          + f"; CPUs: {os.cpu_count()}, load average during the run {load0:.2f} -> {os.getloadavg()[0]:.2f}, "
          f"Python {sys.version.split()[0]}, fmpy {fmpy.__version__}")
    if args.json:
        args.json.write_text(json.dumps({"us_per_step": figures, "final_rows": checks,
                                         "campaign": {"runs": args.campaign_runs, "runs_per_s_1": tp1,
                                                      "runs_per_s_2": tp2, "speedup": tp2 / tp1,
                                                      "wall_1": w1, "wall_2": w2, "cpu_per_run_1": c1, "cpu_per_run_2": c2,
                                                      "machine_parallelism_2": par}}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
