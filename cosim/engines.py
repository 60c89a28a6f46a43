"""Run an SSP archive in third-party engines: libcosim (libcosimpy), ecos (ecospy), fmpy's simulate_ssp.

Each driver runs in a child process (``python -m cosim.engines ENGINE SSP ...``) because a bad FMU
takes libcosim's or ecos' process down; :func:`run_engine` starts it, waits with a timeout and reads
the CSV it wrote. Rows are the communication points after each step (``t = h, 2h, ...``), columns
``<instance>.<variable>``.

What each engine does with the archive:

* libcosim: reads components, connections, bound parameter values and the OSP step annotation
  itself; Jacobi exchange; initial values propagated in initialization mode.
* ecos: reads the archive itself, parameter values through the named parameter set given to
  ``init``; Jacobi exchange. It goes on with zeros after a failed instantiate, so callers must
  check the values, not the exit code.
* fmpy ``simulate_ssp``: reads components and connections, **not** the bindings (passed here as its
  ``parameter_set``), sets every connector to 0.0 before the first step (no initial propagation),
  Jacobi exchange, time accumulated by ``t += h`` and labelled with the step's start.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import logging
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from .errors import CosimError

if TYPE_CHECKING:
    from .system import SystemSpec

__all__ = ["run_engine", "ENGINES", "DEFAULT_RECORD", "EngineError"]

DEFAULT_RECORD = ["plant.x", "plant.y", "plant.phi", "plant.x_dot", "plant.y_dot", "plant.phi_dot",
                  "plant.T1_actual", "plant.T2_actual", "plant.T3_actual", "plant.T4_actual",
                  "controller.T1", "controller.T2", "controller.T3", "controller.T4",
                  "controller.xi1", "controller.xi2", "controller.xi3", "controller.s1", "controller.s2",
                  "controller.s3", "controller.t_detect", "controller.t_isolate", "controller.fault_thruster",
                  "controller.fault_detected"]


class EngineError(CosimError):
    """A third-party engine failed (or its process died)."""


def _write(path: str, names: list[str], rows: list[list[float]]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time"] + names)
        for r in rows:
            w.writerow([repr(float(v)) for v in r])


def _split(name: str) -> tuple[str, str]:
    inst, _, var = name.partition(".")
    return inst, var


def drive_libcosim(ssp: str, stop: float, step: float | None, record: list[str], out: str) -> None:
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    ex = (CosimExecution.from_ssp_file(ssp) if step is None
          else CosimExecution.from_ssp_file(ssp, step_size=int(round(step * 1e9))))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    slaves = {i.name.decode(): i.index for i in ex.slave_infos()}
    refs = {}
    for name, idx in slaves.items():
        for v in ex.slave_variables(idx):
            refs[(name, v.name.decode())] = (idx, v.reference, v.type)
    # one observer call per slave and type and step: (slave, type) -> [(column, reference)]
    groups: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for col, r in enumerate(record):
        key = _split(r)
        if key not in refs:
            raise EngineError(f"libcosim: no variable {r}")
        idx, ref, ty = refs[key]
        groups.setdefault((idx, ty), []).append((col, ref))
    getters = {CosimVariableType.REAL.value: obs.last_real_values,
               CosimVariableType.INTEGER.value: obs.last_integer_values,
               CosimVariableType.BOOLEAN.value: obs.last_boolean_values}
    plan = [(getters[ty], idx, [c for c, _ in items], [r for _, r in items]) for (idx, ty), items in groups.items()]
    h_ns = int(round((step or _ssp_step(ssp)) * 1e9))
    n = int(round(stop * 1e9 / h_ns))
    rows = []
    for k in range(1, n + 1):
        if not ex.step(1):
            raise EngineError(f"libcosim: step {k} failed")
        row = [k * h_ns * 1e-9] + [0.0] * len(record)
        for get, idx, cols, rs in plan:
            for c, v in zip(cols, get(idx, rs)):
                row[c + 1] = float(v)
        rows.append(row)
    _write(out, record, rows)


def _ssp_step(ssp: str) -> float:
    from .ssp import read_ssp
    s = read_ssp(ssp).step_size
    if not s:
        raise EngineError(f"{ssp}: no step size (OSP annotation) and none given")
    return s


def drive_ecos(ssp: str, stop: float, step: float | None, record: list[str], out: str) -> None:
    from ecospy import EcosSimulation

    from .ssp import PARAMETER_SET, open_ssp

    h = step or _ssp_step(ssp)
    n = int(round(stop / h))
    rows = []
    with open_ssp(ssp) as spec, EcosSimulation(step_size=h, ssp_path=ssp) as sim:
        # ecos applies the bindings of the parameter set named here (write_ssp uses one name)
        if not sim.init(0.0, parameter_set=PARAMETER_SET):
            raise EngineError("ecos: init failed")
        idents = [r.replace(".", "::", 1) for r in record]
        kinds = _kinds(spec, record)
        for k in range(1, n + 1):
            sim.step(1)
            row = [k * h]
            for ident, kind in zip(idents, kinds):
                if kind == "Real":
                    row.append(sim.get_real(ident))
                elif kind == "Integer":
                    row.append(float(sim.get_integer(ident)))
                else:
                    row.append(float(sim.get_bool(ident)))
            rows.append(row)
        sim.terminate()
    _write(out, record, rows)


def _kinds(spec: SystemSpec, record: list[str]) -> list[str]:
    from fmpy.model_description import read_model_description
    cache: dict[str, dict[str, str]] = {}
    out = []
    for r in record:
        inst, var = _split(r)
        if inst not in cache:
            md = read_model_description(str(spec.component(inst).source), validate=False)
            cache[inst] = {v.name: v.type for v in md.modelVariables}
        out.append(cache[inst][var])
    return out


def drive_fmpy(ssp: str, stop: float, step: float | None, record: list[str], out: str) -> None:
    from fmpy.ssp.simulation import simulate_ssp

    from .ssp import fmpy_parameter_set, read_ssp

    h = step or _ssp_step(ssp)
    spec = read_ssp(ssp)
    res = simulate_ssp(ssp, stop_time=stop, step_size=h, parameter_set=fmpy_parameter_set(spec))
    names = res.dtype.names
    # fmpy labels each row with the time at the *start* of its step; shift to the end. Its loop
    # runs `while time < stop` on a time summed as t += h: 1000 steps of 0.01 s sum to
    # 9.99999999999998 s and it takes one step too many, dropped here
    n = min(res.shape[0], int(round(stop / h)))
    rows = []
    for k in range(n):
        row = [(k + 1) * h]
        for r in record:
            row.append(float(res[r][k]) if r in names else float("nan"))
        rows.append(row)
    _write(out, record, rows)


ENGINES: dict[str, Callable[[str, float, float | None, list[str], str], None]] = {
    "libcosim": drive_libcosim, "ecos": drive_ecos, "fmpy": drive_fmpy}
#: The Python package each engine's driver imports.
ENGINE_MODULES = {"libcosim": "libcosimpy", "ecos": "ecospy", "fmpy": "fmpy"}


def run_engine(engine: str, ssp: str | Path, stop: float, step: float | None = None,
               record: Sequence[str] = DEFAULT_RECORD, timeout: float = 300.0,
               csv_out: str | Path | None = None) -> dict[str, np.ndarray]:
    """Run ``engine`` on ``ssp`` in a child process; columns by name (``time`` included).

    ``csv_out``: also keep the CSV the child wrote there.
    """
    if engine not in ENGINES:
        raise EngineError(f"unknown engine {engine!r} (have {', '.join(ENGINES)})")
    module = ENGINE_MODULES[engine]
    try:
        missing = importlib.util.find_spec(module) is None
    except (ImportError, ValueError):
        missing = True
    if missing:
        raise EngineError(f"engine {engine} needs the Python package {module}, not installed here: it is in the "
                          f"[engines] extra (in the checkout: .venv/bin/python -m pip install \".[engines]\"; "
                          f"else: pip install {module})")
    from .results import read_csv
    # the child runs in its own temporary directory: a relative path means the caller's directory
    ssp = Path(ssp).resolve()
    if not ssp.is_file():
        raise EngineError(f"{engine}: no such SSP archive: {ssp}")
    with tempfile.TemporaryDirectory(prefix=f"rov-{engine}-") as tmp:
        out = os.path.join(tmp, "out.csv")
        cmd = [sys.executable, "-m", "cosim.engines", engine, str(ssp), "--stop", repr(stop), "--out", out,
               "--record", ",".join(record)]
        if step is not None:
            cmd += ["--step", repr(step)]
        env = dict(os.environ)
        pkg_root = str(Path(__file__).resolve().parents[1])  # the child finds this very package
        env["PYTHONPATH"] = pkg_root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=tmp, env=env)
        except subprocess.TimeoutExpired:
            raise EngineError(f"{engine}: no result within {timeout:g} s") from None
        if p.returncode != 0 or not os.path.exists(out):
            tail = (p.stderr or p.stdout).strip().splitlines()[-5:]
            raise EngineError(f"{engine}: process exited with {p.returncode}: " + " | ".join(tail))
        cols = read_csv(out)
        if csv_out is not None:
            Path(csv_out).parent.mkdir(parents=True, exist_ok=True)
            shutil.move(out, csv_out)
        return cols


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cosim.engines", description="run an SSP archive in one engine")
    ap.add_argument("engine", choices=sorted(ENGINES))
    ap.add_argument("ssp")
    ap.add_argument("--stop", type=float, required=True)
    ap.add_argument("--step", type=float)
    ap.add_argument("--record", default=",".join(DEFAULT_RECORD))
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(message)s")  # stderr, read back by run_engine
    try:
        ENGINES[a.engine](os.path.abspath(a.ssp), a.stop, a.step, a.record.split(","), a.out)
    except Exception as exc:  # the parent reports it; a crash in C shows as a signal exit instead
        logging.getLogger("cosim.engines").error("%s: %s: %s", a.engine, type(exc).__name__, exc)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
