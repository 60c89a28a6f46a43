"""Support for the cross-platform tests: build tests/c/cosim_driver.c for a target, write its plan
(the paper closed loop) from the FMUs' modelDescription.xml and the scenario, run it natively, under
wine or under qemu-user, and read its CSV.

The plan is derived, never written by hand: value references and types from the XML, parameter
values from :meth:`cosim.scenario.Scenario.parameters`, connections from
:data:`cosim.system.ROV_CONNECTIONS`, recorded columns = every output of both FMUs.  A variable added
to a variables.toml therefore reaches the comparison without a change here.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from fmpy import read_model_description

from cosim.scenario import load_scenario
from cosim.system import CONTROLLER, PLANT, ROV_CONNECTIONS

ROOT = Path(__file__).resolve().parents[1]
DRIVER_SRC = ROOT / "tests" / "c" / "cosim_driver.c"
#: The fault of the paper scenario is at 70 s: 80 s spans detection, isolation and the recovery's
#: start while keeping the emulated runs short.
STOP_TIME = 80.0


def fmi_headers() -> Path:
    import fmpy
    return Path(fmpy.__file__).parent / "c-code"


@dataclass(frozen=True)
class Platform:
    name: str                  # FMI 3.0 platform tuple
    fmi2_dir: str | None       # binaries/<dir> of an FMI 2.0 FMU
    cc: str
    suffix: str
    exe_suffix: str
    runner: tuple[str, ...]    # prefix of the command line that runs a binary of this platform
    libs: tuple[str, ...]

    def available(self) -> str | None:
        """None if this platform can be built and run here, else what is missing."""
        for tool in (self.cc, *self.runner[:1]):
            if shutil.which(tool) is None:
                return f"{tool} not installed (scripts/bootstrap.sh installs it)"
        return None

    def path_arg(self, p: Path) -> str:
        """A path as the driver on this platform sees it (wine maps Z: to /)."""
        return "Z:" + str(p).replace("/", "\\") if self.name.endswith("windows") else str(p)


LINUX64 = Platform("x86_64-linux", "linux64", "gcc", ".so", "", (), ("-ldl", "-lm"))
WIN64 = Platform("x86_64-windows", "win64", "x86_64-w64-mingw32-gcc", ".dll", ".exe", ("wine",), ("-lm",))
AARCH64 = Platform("aarch64-linux", None, "aarch64-linux-gnu-gcc", ".so", "",
                   ("qemu-aarch64-static", "-L", "/usr/aarch64-linux-gnu"), ("-ldl", "-lm"))


def build_driver(platform: Platform, out_dir: Path) -> Path:
    exe = out_dir / f"cosim_driver-{platform.name}{platform.exe_suffix}"
    cmd = [platform.cc, "-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror",
           "-I", str(fmi_headers()), str(DRIVER_SRC), "-o", str(exe), *platform.libs]
    if platform.name.endswith("windows"):
        cmd.insert(1, "-D__USE_MINGW_ANSI_STDIO=1")  # %.17g from the C99 printf, not msvcrt's
        cmd.append("-static-libgcc")
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"building the driver for {platform.name} failed:\n{res.stderr}")
    return exe


def runner_env(tmp: Path) -> dict[str, str]:
    """Environment for the emulators: a private wine prefix, no wine chatter or add-on installers."""
    env = dict(os.environ)
    env.update(WINEPREFIX=str(tmp / "wineprefix"), WINEDEBUG="-all", WINEDLLOVERRIDES="mscoree,mshtml=")
    return env


@dataclass
class Unpacked:
    model: str
    dir: Path
    generation: int
    token: str
    md: object

    def binary(self, platform: Platform) -> Path:
        plat = platform.fmi2_dir if self.generation == 2 else platform.name
        return self.dir / "binaries" / str(plat) / f"{self.model}{platform.suffix}"


def unpack(fmu: Path, dest: Path) -> Unpacked:
    dest.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(dest)
    md = read_model_description(str(dest))
    generation = 3 if md.fmiVersion.startswith("3") else 2
    model = (md.coSimulation or md.modelExchange).modelIdentifier
    token = md.instantiationToken if generation == 3 else md.guid
    return Unpacked(model, dest, generation, token, md)


_TYPE_CODE = {"Real": "R", "Float64": "R", "Integer": "I", "Int32": "I", "Boolean": "B"}


def _vars(u: Unpacked) -> dict[str, tuple[str, int, str]]:
    return {v.name: (_TYPE_CODE[v.type], v.valueReference, v.causality) for v in u.md.modelVariables}


def write_plan(plan: Path, platform: Platform, plant: Unpacked, controller: Unpacked,
               stop: float = STOP_TIME) -> list[str]:
    """The paper scenario as a driver plan; returns the recorded column names (``plant.x`` ...)."""
    scenario = load_scenario()
    pv, cv = _vars(plant), _vars(controller)
    nominal = {p: float(next(v.start for v in plant.md.modelVariables if v.name == p)) for p in scenario.perturbed}
    values = scenario.parameters(nominal)
    step = scenario.step or float(controller.md.defaultExperiment.stepSize)
    lines = [f"fmi {plant.generation}", f"step {step!r}", f"stop {stop!r}"]
    units = {PLANT: (plant, pv), CONTROLLER: (controller, cv)}
    for name, (u, _) in units.items():  # "-": no resource location (the models need none)
        lines.append(f"fmu {name} {platform.path_arg(u.binary(platform))} {u.token} -")
    for name, (u, table) in units.items():
        for var, value in values[name].items():
            code, vr, _ = table[var]
            lines.append(f"set {name} {code} {vr} {float(value)!r}")
    for c in ROV_CONNECTIONS:
        src_t, dst_t = units[c.src][1], units[c.dst][1]
        lines.append(f"link {c.src} {src_t[c.src_var][1]} {c.dst} {dst_t[c.dst_var][1]}")
    lines.append(f"order {CONTROLLER} {PLANT}")
    columns = []
    for name, (u, table) in units.items():
        for var, (code, vr, caus) in table.items():
            if caus == "output":
                lines.append(f"rec {name} {code} {vr}")
                columns.append(f"{name}.{var}")
    plan.write_text("\n".join(lines) + "\n")
    return columns


def run_driver(platform: Platform, exe: Path, plan: Path, out_csv: Path, env: dict[str, str],
               columns: list[str], timeout: float = 600.0) -> dict[str, np.ndarray]:
    cmd = [*platform.runner, str(exe), platform.path_arg(plan), platform.path_arg(out_csv)]
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    if res.returncode != 0:
        raise RuntimeError(f"driver on {platform.name} failed ({res.returncode}):\n{res.stderr[-3000:]}")
    data = np.loadtxt(out_csv, delimiter=",", ndmin=2)
    if data.shape[1] != len(columns) + 1:
        raise RuntimeError(f"{out_csv}: {data.shape[1]} columns, expected {len(columns) + 1}")
    return {"t": data[:, 0], **{c: data[:, i + 1] for i, c in enumerate(columns)}}


def worst_relative_difference(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> tuple[float, str]:
    """max over signals of max|a - b| / peak|a| (peak 0: the absolute difference)."""
    worst, where = 0.0, ""
    for k in a:
        peak = float(np.max(np.abs(a[k])))
        d = float(np.max(np.abs(a[k] - b[k]))) / (peak if peak > 0 else 1.0)
        if d > worst or not where:
            worst, where = d, k
    return worst, where


def first_time(run: dict[str, np.ndarray], column: str) -> float | None:
    """First communication point at which a Boolean output is true."""
    idx = np.flatnonzero(run[column] != 0)
    return float(run["t"][idx[0]]) if idx.size else None
