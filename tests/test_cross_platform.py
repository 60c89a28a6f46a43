"""The non-native binaries of the FMUs compute the paper closed loop like the native linux64 one.

tests/c/cosim_driver.c is built for each target and run where that target runs: natively, under
wine (Windows x86_64) and under qemu-user (Linux aarch64).  One driver process per binary: all
outputs of both FMUs over 0..80 s (the fault is at 70 s).  Every signal must match the native
run to 1e-9 of its peak, and fault detection and isolation must happen at the same step.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import cross_support as cs
from fmi_support import BUILD, ROOT, is_sanitized
from test_fmi_package import FMI2_FUNCTIONS

sys.path.insert(0, str(ROOT / "fmus"))
import build as fmubuild  # noqa: E402  (fmus/build.py: the export and dependency readers)

MODELS = ("ROVPlant", "ROVController")
#: Relative to each signal's peak.  Measured: 1.9e-12 under wine, 1.2e-12 under qemu-aarch64, both
#: in the controller's disturbance estimate d_hat2 (it integrates last-bit differences of the C
#: runtimes' sin/cos/atan2: wine's msvcrt, glibc's aarch64 code vs its x86_64 FMA variants).
CROSS_RTOL = 1e-9
FAULT_TIME = 70.0  # the paper scenario (cosim/data/paper.toml)

CASES = [(2, cs.WIN64), (3, cs.WIN64), (3, cs.AARCH64)]
#: FMI 3.0 against FMI 2.0, the same cores behind two layers: measured 0 (bit-identical).
GENERATION_RTOL = 1e-12


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("cross")


def fmu_file(model: str, generation: int) -> Path:
    """build/<Model>.fmu (FMI 2.0) or build/fmi3/<Model>.fmu, as fmus/build.py writes them."""
    p = BUILD / f"{model}.fmu" if generation == 2 else BUILD / "fmi3" / f"{model}.fmu"
    if not p.exists():
        pytest.fail(f"{p} missing: build it with `.venv/bin/python fmus/build.py --out {BUILD}`")
    return p


_unpacked_cache: dict[int, tuple[cs.Unpacked, cs.Unpacked]] = {}


def _unpacked(work: Path, generation: int) -> tuple[cs.Unpacked, cs.Unpacked]:
    """(plant, controller), unpacked once per module: private copies, build/ may be rebuilt meanwhile."""
    if generation not in _unpacked_cache:
        p, c = (cs.unpack(fmu_file(m, generation), work / f"fmi{generation}" / m) for m in MODELS)
        _unpacked_cache[generation] = (p, c)
    return _unpacked_cache[generation]


_runs: dict[tuple[int, str], dict[str, np.ndarray]] = {}


def closed_loop(work: Path, generation: int, platform: cs.Platform) -> dict[str, np.ndarray]:
    """The driver's run on `platform` (once per module: wine and qemu start slowly)."""
    key = (generation, platform.name)
    if key not in _runs:
        missing = platform.available()
        if missing:
            pytest.skip(missing)
        plant, ctrl = _unpacked(work, generation)
        for u in (plant, ctrl):
            if not u.binary(platform).exists():
                pytest.skip(f"{u.model}.fmu has no {platform.name} binary (a --native-only build?)")
        exe = cs.build_driver(platform, work)
        plan = work / f"plan-{generation}-{platform.name}.txt"
        columns = cs.write_plan(plan, platform, plant, ctrl)
        _runs[key] = cs.run_driver(platform, exe, plan, work / f"out-{generation}-{platform.name}.csv",
                                   cs.runner_env(work), columns)
    return _runs[key]


def test_native_driver_runs_the_paper_scenario(work: Path) -> None:
    """The reference itself: the fault at 70 s is detected within the paper's 0.2 s and isolated."""
    ref = closed_loop(work, 2, cs.LINUX64)
    assert ref["t"][-1] == pytest.approx(cs.STOP_TIME)
    t_det = cs.first_time(ref, "controller.fault_detected")
    assert t_det is not None and FAULT_TIME < t_det <= FAULT_TIME + 0.2, t_det
    assert ref["controller.fault_thruster"][-1] == 2  # the stuck thruster of the scenario


@pytest.mark.parametrize("generation,platform", CASES, ids=[f"fmi{g}-{p.name}" for g, p in CASES])
def test_closed_loop_matches_native(work: Path, generation: int, platform: cs.Platform) -> None:
    ref = closed_loop(work, generation, cs.LINUX64)
    run = closed_loop(work, generation, platform)
    assert set(run) == set(ref) and np.array_equal(run["t"], ref["t"])
    worst, where = cs.worst_relative_difference(ref, run)
    assert worst <= CROSS_RTOL, f"{where}: {worst:.3g} of its peak"
    assert cs.first_time(run, "controller.fault_detected") == cs.first_time(ref, "controller.fault_detected")
    for k in ("controller.t_detect", "controller.t_isolate", "controller.fault_thruster"):
        assert run[k][-1] == ref[k][-1], k


def test_fmi3_closed_loop_matches_fmi2(work: Path) -> None:
    """Same cores, same variables.toml, two layers: the same trajectories (native binaries)."""
    ref = closed_loop(work, 2, cs.LINUX64)
    run = closed_loop(work, 3, cs.LINUX64)
    assert set(run) == set(ref) and np.array_equal(run["t"], ref["t"])
    worst, where = cs.worst_relative_difference(ref, run)
    assert worst <= GENERATION_RTOL, f"{where}: {worst:.3g} of its peak"
    assert cs.first_time(run, "controller.fault_detected") == cs.first_time(ref, "controller.fault_detected")


@pytest.mark.parametrize("model", MODELS)
def test_win64_dll_exports_the_fmi2_api_and_needs_system_dlls_only(work: Path, model: str) -> None:
    u = _unpacked(work, 2)[MODELS.index(model)]
    dll = u.binary(cs.WIN64)
    if not dll.exists():
        pytest.skip("no win64 binary (a --native-only build?)")
    if shutil.which("x86_64-w64-mingw32-objdump") is None:
        pytest.skip("x86_64-w64-mingw32-objdump not installed")
    assert fmubuild.exported_symbols(dll, fmubuild.WIN64) == FMI2_FUNCTIONS
    deps = {d.upper() for d in fmubuild.dependencies(dll, fmubuild.WIN64)}
    assert deps <= {"KERNEL32.DLL", "MSVCRT.DLL"}, deps


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")
@pytest.mark.parametrize("generation", [2, 3])
def test_native_closed_loop_is_clean_under_valgrind(work: Path, generation: int) -> None:
    """Both layers through a whole life cycle (instantiate, initialize, 300 steps, terminate, free):
    no invalid access, no definite or indirect leak (the FMI 2.0 error paths: test_fmi_memcheck)."""
    plant, ctrl = _unpacked(work, generation)
    if is_sanitized(plant.binary(cs.LINUX64)):
        pytest.skip("ASan build (ROV_FMU_DIR=build/sanitize): valgrind and ASan do not mix")
    exe = cs.build_driver(cs.LINUX64, work)
    plan = work / f"plan-vg-{generation}.txt"
    cs.write_plan(plan, cs.LINUX64, plant, ctrl, stop=3.0)
    res = subprocess.run(["valgrind", "-q", "--error-exitcode=9", "--leak-check=full",
                          "--errors-for-leak-kinds=definite,indirect", str(exe), str(plan),
                          str(work / f"out-vg-{generation}.csv")], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
