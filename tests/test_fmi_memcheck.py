"""Every FMU under valgrind memcheck: 1000 instantiate/use/free cycles (with error paths and FMU
state round trips, Model Exchange in every fourth cycle where offered) and one full run of the
default experiment (150 s), driven by a small C importer (tests/c/fmi2_driver.c, dlopen + the
standard fmi2 API).  Any memcheck error or definite/indirect leak fails through valgrind's exit
code."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import fmpy
import pytest
from fmpy import read_model_description

from fmi_support import ROOT, compile_c, extract, fmu_path, is_sanitized

sys.path.insert(0, str(ROOT / "fmus"))
import fmuspec  # noqa: E402

MODELS = [p.parent.name for p in fmuspec.find_specs(ROOT / "fmus")]
# Per model: inputs held during the run (default: start values) and two sets of parameters set in
# initialization mode: A for the full run and every other cycle, B for the other cycles.
SETUP: dict[str, dict] = {
    "ROVPlant": {  # A: the paper's T2 stuck at 2000 N at 70 s; B: incipient T3 fault inside a cycle
        "inputs": {"T1": 500.0, "T2": 100.0, "T3": 120.0, "T4": 600.0},
        "int": (["fault_thruster", "fault_type"], [2, 1], [3, 2]),
        "real": (["fault_time", "fault_value", "fault_tau"], [70.0, 2000.0, 0.5], [0.015, 0.0, 0.5]),
    },
}
VALGRIND = ["valgrind", "--tool=memcheck", "--error-exitcode=99", "--leak-check=full",
            "--errors-for-leak-kinds=definite,indirect", "--show-leak-kinds=definite,indirect",
            "--track-origins=no", "--quiet"]

pytestmark = pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")


def _c_array(values: list) -> str:
    return "{" + ", ".join(str(v) for v in values) + "}" if values else "{0}"


def driver_config(md, setup: dict) -> str:
    vr = {v.name: v.valueReference for v in md.modelVariables}
    inputs = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    outputs = [v for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    run_inputs = [float(setup.get("inputs", {}).get(v.name, v.start)) for v in inputs]
    int_names, int_a, int_b = setup.get("int", ([], [], []))
    real_names, real_a, real_b = setup.get("real", ([], [], []))
    n_states = len(md.derivatives)
    return "\n".join([
        f'#define FMU_GUID "{md.guid}"',
        f"#define HAS_ME {1 if md.modelExchange is not None and n_states > 0 else 0}",
        f"#define N_STATES {n_states}",
        f"#define N_IN {len(inputs)}",
        f"#define IN_VRS {_c_array([v.valueReference for v in inputs])}",
        f"#define RUN_INPUTS {_c_array([repr(x) for x in run_inputs])}",
        f"#define N_OUT {len(outputs)}",
        f"#define OUT_VRS {_c_array([v.valueReference for v in outputs])}",
        f"#define N_PAR_INT {len(int_names)}",
        f"#define PAR_INT_VRS {_c_array([vr[n] for n in int_names])}",
        f"#define PAR_INT_A {_c_array(int_a)}",
        f"#define PAR_INT_B {_c_array(int_b)}",
        f"#define N_PAR_REAL {len(real_names)}",
        f"#define PAR_REAL_VRS {_c_array([vr[n] for n in real_names])}",
        f"#define PAR_REAL_A {_c_array([repr(float(x)) for x in real_a])}",
        f"#define PAR_REAL_B {_c_array([repr(float(x)) for x in real_b])}",
        ""])


@pytest.fixture(scope="module", params=MODELS)
def driver(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, str, float, float]:
    """(driver executable, FMU binary, resource URI) for one model."""
    model = request.param
    tmp = tmp_path_factory.mktemp(f"memcheck-{model}")
    unzipped = extract(fmu_path(model), tmp / "fmu")
    md = read_model_description(str(unzipped))
    (tmp / "driver_config.h").write_text(driver_config(md, SETUP.get(model, {})))
    exe = tmp / "fmi2_driver"
    compile_c(ROOT / "tests" / "c" / "fmi2_driver.c", exe, "-I", str(tmp),
              "-I", str(Path(fmpy.__file__).parent / "c-code"), "-ldl", "-lm")
    so = unzipped / "binaries" / "linux64" / f"{model}.so"
    if is_sanitized(so):
        pytest.skip("valgrind and AddressSanitizer do not mix; the sanitizer checks this build itself")
    de = md.defaultExperiment
    return exe, so, (unzipped / "resources").as_uri(), float(de.stopTime), float(de.stepSize)


def _run(cmd: list[str], timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def test_driver_runs_clean_natively(driver: tuple[Path, Path, str, float, float]) -> None:
    exe, so, uri, _, _ = driver
    res = _run([str(exe), str(so), uri, "cycles", "200"], 60)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "failures 0" in res.stdout


def test_memcheck_1000_instantiate_free_cycles(driver: tuple[Path, Path, str, float, float]) -> None:
    exe, so, uri, _, _ = driver
    res = _run([*VALGRIND, str(exe), str(so), uri, "cycles", "1000"], 300)
    assert res.returncode == 0, f"exit {res.returncode}\n{res.stdout}\n{res.stderr[-4000:]}"
    assert re.search(r"cycles 1000 .* failures 0", res.stdout), res.stdout


def test_memcheck_full_default_experiment_run(driver: tuple[Path, Path, str, float, float]) -> None:
    exe, so, uri, stop, step = driver
    res = _run([*VALGRIND, str(exe), str(so), uri, "run", repr(stop), repr(step)], 600)
    assert res.returncode == 0, f"exit {res.returncode}\n{res.stdout}\n{res.stderr[-4000:]}"
    assert re.search(rf"run steps {round(stop / step)} .* failures 0", res.stdout), res.stdout
