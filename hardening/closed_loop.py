"""Closed loop of ROVController and ROVPlant in the C driver hardening/fmu_loop.c (no Python in
the stepping process): the long run with its memory figures, the threads check, leak cycles.

    python hardening/closed_loop.py longrun [--steps 1000000] [--kind shipped|plain|asan]
    python hardening/closed_loop.py threads [--steps 3000] [--kind plain|asan|tsan]
    python hardening/closed_loop.py cycles  [--cycles 1000] [--kind asan]

The controller is stepped first on the fresh measurement (Gauss-Seidel), as the master does.
"""
from __future__ import annotations

import argparse
import logging
import re
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from fmu_info import FmuInfo, describe  # noqa: E402
import sanbuild  # noqa: E402

log = logging.getLogger(__name__)

ROOT = HERE.parent
MEASURED = ("x", "y", "phi")           # plant -> controller
COMMANDS = ("T1", "T2", "T3", "T4")    # controller -> plant

# Per-copy settings for the threads check: different enough that a shared global would show.
# (fmu, name, value); a name the FMU does not have is skipped with a log line.
VARIANTS: tuple[tuple[tuple[str, str, float], ...], ...] = (
    (("plant", "fault_thruster", 2), ("plant", "fault_type", 1), ("plant", "fault_time", 5.0),
     ("plant", "fault_value", 2000.0)),
    (("plant", "p1", 3300.0), ("plant", "Vcx", -0.15), ("plant", "fault_thruster", 3),
     ("plant", "fault_type", 2), ("plant", "fault_time", 3.0), ("plant", "fault_tau", 5.0),
     ("plant", "fault_value", 1500.0), ("controller", "x_ref", -0.5), ("controller", "phi_ref", -0.3)),
)


@dataclass
class LoopResult:
    returncode: int
    stdout: str
    stderr: str
    hashes: dict[tuple[int, str], str] = field(default_factory=dict)  # (copy, solo|threaded) -> hash
    rss_kb: list[tuple[int, int]] = field(default_factory=list)       # (step, kB)
    finals: dict[tuple[int, str], float] = field(default_factory=dict)  # (copy, "fmu:vr") -> value

    @property
    def threads_identical(self) -> bool:
        return "threads identical" in self.stdout

    def check(self, what: str) -> None:
        if self.returncode != 0:
            raise RuntimeError(f"fmu_loop {what} failed with exit code {self.returncode}:\n"
                               f"{self.stdout[-2000:]}\n{self.stderr[-4000:]}")


def parse(p: subprocess.CompletedProcess[str]) -> LoopResult:
    r = LoopResult(p.returncode, p.stdout, p.stderr)
    for m in re.finditer(r"^copy (\d+) (solo|threaded) hash (\w+)", p.stdout, re.M):
        r.hashes[(int(m[1]), m[2])] = m[3]
    for m in re.finditer(r"^rss_kb step (\d+) (\d+)", p.stdout, re.M):
        r.rss_kb.append((int(m[1]), int(m[2])))
    for m in re.finditer(r"^copy (\d+) final (\S+) (\S+)", p.stdout, re.M):
        r.finals[(int(m[1]), m[2])] = float(m[3])
    return r


def loop_args(controller: FmuInfo, plant: FmuInfo, variants: bool = False) -> list[str]:
    """fmu_loop arguments: FMU 0 = controller, FMU 1 = plant, connected by name."""
    args = ["--fmu", str(controller.binary), controller.guid, controller.resources_uri,
            "--fmu", str(plant.binary), plant.guid, plant.resources_uri]
    for name in MEASURED:
        args += ["--connect", f"1:{plant.var(name).vr}:0:{controller.var(name).vr}"]
    for name in COMMANDS:
        args += ["--connect", f"0:{controller.var(name).vr}:1:{plant.var(name).vr}"]
    for idx, info in ((0, controller), (1, plant)):
        for v in info.vars_where(type="Real", causality="output"):
            args += ["--record", f"{idx}:{v.vr}"]
    if variants:
        fmus = {"controller": (0, controller), "plant": (1, plant)}
        for copy, settings in enumerate(VARIANTS):
            for which, name, value in settings:
                idx, info = fmus[which]
                try:
                    v = info.var(name)
                except KeyError:
                    log.warning("variant %d: %s has no %s; skipped", copy, info.model_name, name)
                    continue
                code = {"Real": "r", "Integer": "i", "Enumeration": "i", "Boolean": "b"}[v.type]
                args += ["--set", f"{copy}:{idx}:{code}:{v.vr}={value!r}"]
    return args


def default_step(controller: FmuInfo) -> float:
    from fmpy import read_model_description
    md = read_model_description(str(controller.unpacked / "modelDescription.xml"), validate=False)
    de = md.defaultExperiment
    return float(de.stepSize) if de is not None and de.stepSize else 0.01


def prepare(kind: str, work: Path, build: Path = ROOT / "build") -> tuple[Path, FmuInfo, FmuInfo]:
    """The driver and both FMUs: `shipped` binaries as they are in the archives (driver built with
    gcc), or rebuilt from their sources with the `kind` flags of sanbuild."""
    if kind == "shipped":
        ctrl = describe(build / "ROVController.fmu", work / kind / "ROVController.unpacked")
        plant = describe(build / "ROVPlant.fmu", work / kind / "ROVPlant.unpacked")
        return sanbuild.driver("plain", work / kind), ctrl, plant
    ctrl = sanbuild.sanitized_fmu(build / "ROVController.fmu", kind, work)
    plant = sanbuild.sanitized_fmu(build / "ROVPlant.fmu", kind, work)
    return sanbuild.driver(kind, work), ctrl, plant


def run(exe: Path, args: list[str], timeout: float = 1800, env: dict[str, str] | None = None) -> LoopResult:
    p = subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=timeout, env=env)
    return parse(p)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("what", choices=["longrun", "threads", "cycles"])
    ap.add_argument("--kind", choices=["shipped", *sorted(sanbuild.FLAGS)], default=None,
                    help="binaries: shipped (as in the archives; default for longrun), or rebuilt from sources "
                         "plain/asan/tsan (default tsan for threads, asan for cycles)")
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--cycles", type=int, default=1000)
    ap.add_argument("--build", type=Path, default=ROOT / "build", help="where ROVPlant.fmu and ROVController.fmu are")
    ap.add_argument("--work", type=Path, default=Path("/tmp/hardening-loop"))
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="closed_loop: %(message)s")
    kind = a.kind or {"longrun": "shipped", "threads": "tsan", "cycles": "asan"}[a.what]
    exe, ctrl, plant = prepare(kind, a.work, a.build)
    dt = default_step(ctrl)
    base = loop_args(ctrl, plant, variants=a.what == "threads")
    if a.what == "longrun":
        steps = a.steps or 1_000_000
        t0 = time.perf_counter()
        r = run(exe, base + ["--steps", str(steps), "--dt", repr(dt), "--rss-every", str(max(1, steps // 10))])
        wall = time.perf_counter() - t0
        r.check("longrun")
        print(f"longrun: {steps} steps of {dt} s ({kind} build), {wall:.1f} s wall")
        for step, kb in r.rss_kb:
            print(f"  rss after {step:>8} steps: {kb} kB")
        first_after_warmup = r.rss_kb[1][1] if len(r.rss_kb) > 1 else r.rss_kb[0][1]
        print(f"  growth after the first tenth: {r.rss_kb[-1][1] - first_after_warmup} kB")
    elif a.what == "threads":
        steps = a.steps or 3000
        r = run(exe, base + ["--steps", str(steps), "--dt", repr(dt), "--copies", str(len(VARIANTS)), "--threads"])
        r.check("threads")
        print(r.stdout.strip())
    else:
        r = run(exe, base + ["--steps", "15000", "--dt", repr(dt), "--cycles", str(a.cycles)])
        r.check("cycles")
        print(r.stdout.strip().splitlines()[0])
        print(f"cycles: {a.cycles} instantiate/initialise/free cycles and one {15000 * dt:g} s run, {kind} build: clean")
    return 0


if __name__ == "__main__":
    sys.exit(main())
