"""ROVPlant.fmu under valgrind memcheck: 1000 instantiate/use/free cycles (with error paths and FMU
state round trips) and one full 150 s Co-Simulation run, driven by a small C importer
(tests/c/fmi2_driver.c, dlopen + the standard fmi2 API).  Any memcheck error or definite/indirect
leak fails the test through valgrind's exit code."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import fmpy
import pytest
from fmpy import read_model_description

from fmi_support import ROOT, compile_c, extract, fmu_path

MODEL = "ROVPlant"
DRIVER_VARS = ["T1", "T2", "T3", "T4", "x", "y", "phi", "x_dot", "y_dot", "phi_dot", "fault_thruster",
               "fault_type", "fault_time", "fault_value", "fault_tau", "fault_active"]
VALGRIND = ["valgrind", "--tool=memcheck", "--error-exitcode=99", "--leak-check=full",
            "--errors-for-leak-kinds=definite,indirect", "--show-leak-kinds=definite,indirect",
            "--track-origins=no", "--quiet"]

pytestmark = pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")


@pytest.fixture(scope="module")
def driver(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, str]:
    """(driver executable, FMU binary, resource URI)."""
    tmp = tmp_path_factory.mktemp("memcheck")
    unzipped = extract(fmu_path(MODEL), tmp / "fmu")
    md = read_model_description(str(unzipped))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    lines = [f'#define FMU_GUID "{md.guid}"'] + [f"#define VR_{n} {vr[n]}u" for n in DRIVER_VARS]
    (tmp / "driver_config.h").write_text("\n".join(lines) + "\n")
    exe = tmp / "fmi2_driver"
    compile_c(ROOT / "tests" / "c" / "fmi2_driver.c", exe, "-I", str(tmp),
              "-I", str(Path(fmpy.__file__).parent / "c-code"), "-ldl", "-lm")
    so = unzipped / "binaries" / "linux64" / f"{MODEL}.so"
    return exe, so, (unzipped / "resources").as_uri()


def _run(cmd: list[str], timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def test_driver_runs_clean_natively(driver: tuple[Path, Path, str]) -> None:
    exe, so, uri = driver
    res = _run([str(exe), str(so), uri, "cycles", "200"], 60)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "failures 0" in res.stdout


def test_memcheck_1000_instantiate_free_cycles(driver: tuple[Path, Path, str]) -> None:
    exe, so, uri = driver
    res = _run([*VALGRIND, str(exe), str(so), uri, "cycles", "1000"], 300)
    assert res.returncode == 0, f"exit {res.returncode}\n{res.stdout}\n{res.stderr[-4000:]}"
    assert re.search(r"cycles 1000 .* failures 0", res.stdout), res.stdout


def test_memcheck_full_150s_run(driver: tuple[Path, Path, str]) -> None:
    exe, so, uri = driver
    res = _run([*VALGRIND, str(exe), str(so), uri, "run", "150", "0.01"], 600)
    assert res.returncode == 0, f"exit {res.returncode}\n{res.stdout}\n{res.stderr[-4000:]}"
    assert re.search(r"run steps 15000 .* failures 0", res.stdout), res.stdout
