#!/usr/bin/env python3
"""The FMI Cross-Check package of the built FMUs (modelica/fmi-cross-check's layout for exporters).

    .venv/bin/python fmus/crosscheck.py [--fmus build] [--out build/cross-check]

writes ``<out>/fmus/<2.0|3.0>/<cs|me>/<platform>/rov-ftc-fmu/<version>/<Model>/`` for every
generation, interface and platform the FMUs ship, each with ``<Model>.fmu``, ``<Model>_in.csv``,
``<Model>_ref.csv``, ``<Model>_ref.opt``, ``<Model>_cc.sh`` (the compliance-checker command of the
rules; ``_cc.log``/``_cc.csv`` too when ``fmuCheck.linux64`` is installed), ``ReadMe.md`` and
``LICENSE.txt``.  Then ``python -m fmpy.cross_check.validate_vendor_repo <out>`` checks the tree
and ``python -m fmpy.cross_check --fmus_dir <out>/fmus --simulate`` re-simulates it.

The inputs come from the paper closed loop (cosim, the fault at 70 s): the controller gets the
recorded positions x, y, phi and the set point over 0..10 s at its 0.01 s period; the plant gets
the recorded thrust commands over 0..80 s every 0.08 s with T2 held at 2000 N from 70 s on -- the
scenario's stuck thruster, as an input, because a cross-check run can set inputs only (the plant's
own fault parameters keep their defaults).  Both experiments have 1000 steps: fmpy's importing
cross-check doubles the communication step of a Co-Simulation run until there are at most 1000,
and the controller refuses steps above its h_comm_max (25 ms).  The references are the FMUs' own
responses to these inputs, stepped here through cosim's FMI 2.0 / 3.0 components (not fmpy's loop,
which the cross-check runs), at every communication point.
"""

from __future__ import annotations

import argparse
import logging
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

from cosim.component import Component  # noqa: E402
from cosim.fmu import FMUComponent  # noqa: E402
from cosim.fmu3 import FMU3Component  # noqa: E402
from cosim.run import simulate  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402

log = logging.getLogger("fmus.crosscheck")

TOOL = "rov-ftc-fmu"
MODELS = ("ROVPlant", "ROVController")
#: FMI 2.0 platform names of the cross-check rules; FMI 3.0 ones are the standard's tuples.
PLATFORMS = {("2.0", "linux64"): "binaries/linux64", ("2.0", "win64"): "binaries/win64",
             ("3.0", "x86_64-linux"): "binaries/x86_64-linux", ("3.0", "aarch64-linux"): "binaries/aarch64-linux",
             ("3.0", "x86_64-windows"): "binaries/x86_64-windows"}
STUCK_THRUSTER, STUCK_VALUE = "T2", 2000.0
#: (StopTime, StepSize) per model: 1000 steps each (see the module docstring).
EXPERIMENTS = {"ROVController": (10.0, 0.01), "ROVPlant": (80.0, 0.08)}


@dataclass
class Signals:
    time: np.ndarray
    columns: dict[str, np.ndarray]


def closed_loop_inputs(fmus: Path) -> dict[str, Signals]:
    """Per model, its input signals at the communication points of its experiment."""
    stop = max(s for s, _ in EXPERIMENTS.values())
    sc = load_scenario().with_overrides(stop=stop)
    r = simulate(sc, fmu_dir=fmus, backend="python", validate=False)
    if not r.completed:
        raise RuntimeError(f"the closed loop stopped early: {r.stop_message()}")
    t = r.time
    x_ref, y_ref, phi_ref = sc.set_point
    ctrl = {"x": r["plant.x"], "y": r["plant.y"], "phi": r["plant.phi"],
            "x_ref": np.full_like(t, x_ref), "y_ref": np.full_like(t, y_ref), "phi_ref": np.full_like(t, phi_ref)}
    # row n+1 holds the command the controller computed on z(t_n): what the plant gets over [t_n, t_n+1]
    plant = {}
    for j in range(1, 5):
        cmd = np.append(r[f"controller.T{j}"][1:], r[f"controller.T{j}"][-1])
        plant[f"T{j}"] = cmd
    plant[STUCK_THRUSTER] = np.where(t >= sc.fault.time - 1e-9, STUCK_VALUE, plant[STUCK_THRUSTER])
    h = float(t[1] - t[0])
    out = {}
    for model, cols in (("ROVController", ctrl), ("ROVPlant", plant)):
        m_stop, m_step = EXPERIMENTS[model]
        every, n = int(round(m_step / h)), int(round(m_stop / h))
        # the held value over a long step is the command at its start, as in the closed loop
        out[model] = Signals(t[:n + 1:every], {k: v[:n + 1:every] for k, v in cols.items()})
    return out


def reference(comp: Component, inputs: Signals) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The component's outputs under the inputs, at every communication point."""
    outputs = [n for n in comp.variable_names if comp.causality(n) == "output"]
    t = inputs.time
    h = float(t[1] - t[0])
    comp.setup(float(t[0]), float(t[-1]), {})
    for name, col in inputs.columns.items():
        comp.set_value(name, float(col[0]))
    comp.exit_initialization()
    step = comp.stepper()
    rows, times = [], []
    for n in range(len(t)):
        for name, col in inputs.columns.items():
            comp.set_value(name, float(col[n]))
        times.append(t[n])
        rows.append([float(comp.get_value(o)) for o in outputs])
        if n < len(t) - 1:
            step(float(t[n]), h)
    data = np.array(rows)
    return np.array(times), {o: data[:, k] for k, o in enumerate(outputs)}


def _held(time: np.ndarray, cols: dict[str, np.ndarray]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Piecewise-constant signals as the cross-check rules write them: every change is a repeated
    time with the value before and after, so an importer that interpolates (Model Exchange,
    fmpy.Input) sees the same held values as a Co-Simulation master, and ME solvers get an event
    at each change instead of a kink to integrate through (CVode fails on the interpolated ones)."""
    t = np.repeat(time, 2)[1:]
    return t, {k: np.repeat(v, 2)[:-1] for k, v in cols.items()}


def _csv(path: Path, time: np.ndarray, cols: dict[str, np.ndarray]) -> None:
    names = ["time", *cols]
    with path.open("w", encoding="utf-8") as f:
        f.write(",".join(f'"{n}"' for n in names) + "\n")
        for i in range(len(time)):
            f.write(",".join([repr(float(time[i]))] + [f"{float(c[i]):.12g}" for c in cols.values()]) + "\n")


README = """# {model} ({fmi} {iface}, {platform})

Exported by rov-ftc-fmu {version} (fmus/build.py), the FMUs of a fault-tolerant ROV controller
(Corradini et al.); generated with `python fmus/crosscheck.py`.

- `{model}.fmu`: the FMU as shipped (binaries for every platform it supports, `sources/`).
- `{model}_in.csv`: {inputs}
- `{model}_ref.csv`: the FMU's outputs under these inputs (fixed communication step {step} s),
  stepped by the project's own master (cosim), start values otherwise.
- `{model}_ref.opt`: the experiment. `{model}_cc.sh`: the FMU Compliance Checker command of the
  cross-check rules.{cc_note}
"""

INPUTS = {
    "ROVController": "the positions x, y, phi recorded over the first 10 s of the paper's closed loop (set "
                     "point 1 m, 1 m, 30 deg) and the set point, at the controller's period of 0.01 s.",
    "ROVPlant": "the thrust commands T1..T4 of the paper's closed loop over 80 s, every 0.08 s, with T2 held "
                "at 2000 N from 70 s (the stuck-thruster fault of the paper, given as an input).",
}


def write_model_dir(d: Path, fmu: Path, model: str, fmi: str, iface: str, platform: str, version: str,
                    inputs: Signals, ref: tuple[np.ndarray, dict[str, np.ndarray]], step: float, stop: float) -> None:
    d.mkdir(parents=True, exist_ok=True)
    shutil.copy(fmu, d / f"{model}.fmu")
    _csv(d / f"{model}_in.csv", *_held(inputs.time, inputs.columns))
    _csv(d / f"{model}_ref.csv", *ref)
    (d / f"{model}_ref.opt").write_text(f"StepSize,{step!r}\nStartTime,0.0\nStopTime,{stop!r}\nRelTol,1e-06\n")
    checker = "fmuCheck.linux64" if platform in ("linux64", "x86_64-linux") else \
        "fmuCheck.win64" if "win" in platform else "fmuCheck.aarch64"
    flag = "-m" if iface == "me" else ""
    cc = (f"#!/bin/sh\n# FMU Compliance Checker run of the cross-check rules\n"
          f"{checker} {flag + ' ' if flag else ''}-h {step!r} -s {stop!r} -l 4 -e {model}_cc.log -o {model}_cc.csv "
          f"-i {model}_in.csv {model}.fmu\n")
    (d / f"{model}_cc.sh").write_text(cc)
    ran = ""
    if shutil.which(checker) and fmi == "2.0":
        subprocess.run(["sh", f"{model}_cc.sh"], cwd=d, check=False)
        ran = " Its log and output are `_cc.log` and `_cc.csv`."
    else:
        ran = (f" `{checker}` was not available where this tree was generated, so `_cc.log`/`_cc.csv` are "
               "not included; the FMU was checked with fmpy's validation and re-simulated instead.")
    (d / "ReadMe.md").write_text(README.format(model=model, fmi=f"FMI {fmi}", iface={"cs": "Co-Simulation",
                                 "me": "Model Exchange"}[iface], platform=platform, version=version,
                                 inputs=INPUTS[model], step=step, cc_note=ran))
    shutil.copy(ROOT / "LICENSE", d / "LICENSE.txt")


def generate(fmus: Path, out: Path) -> list[Path]:
    inputs = closed_loop_inputs(fmus)
    written: list[Path] = []
    if (out / "fmus").exists():
        shutil.rmtree(out / "fmus")  # nothing stale
    for fmi, sub, cls in (("2.0", "", FMUComponent), ("3.0", "fmi3", FMU3Component)):
        for model in MODELS:
            fmu = fmus / sub / f"{model}.fmu"
            sig = inputs[model]
            stop, step = EXPERIMENTS[model]
            with cls(fmu, model, validate=False) as comp:
                ref = reference(comp, sig)
            with zipfile.ZipFile(fmu) as zf:
                names = set(zf.namelist())
                md = ET.fromstring(zf.read("modelDescription.xml"))
            version = md.get("version", "0")
            ifaces = ["cs"] + (["me"] if md.find("ModelExchange") is not None else [])
            for (gen, platform), prefix in PLATFORMS.items():
                if gen != fmi or not any(n.startswith(prefix + "/") for n in names):
                    continue
                for iface in ifaces:
                    d = out / "fmus" / fmi / iface / platform / TOOL / version / model
                    write_model_dir(d, fmu, model, fmi, iface, platform, version, sig, ref, step, stop)
                    written.append(d)
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="fmus/crosscheck.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--fmus", type=Path, default=ROOT / "build", help="built FMUs (DIR and DIR/fmi3; default: build)")
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "cross-check", help="vendor tree to write")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    for d in generate(args.fmus, args.out):
        log.info("wrote %s", d)
    return 0


if __name__ == "__main__":
    sys.exit(main())
