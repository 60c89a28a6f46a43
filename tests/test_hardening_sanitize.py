"""Both FMUs rebuilt from their sources with AddressSanitizer + UndefinedBehaviorSanitizer
(hardening/sanbuild.py), then driven by
* the C driver hardening/fmu_loop.c (same sanitizer runtime): instantiate/initialise/free cycles and
  a 150 s closed loop, with LeakSanitizer at exit;
* the checklist misuse suite tests/test_hardening_misuse.py, in a Python with the ASan runtime
  preloaded.
Any sanitizer report fails.  The full set (other FMU suites, TSan, valgrind) is the command
`bash hardening/sanitize.sh`.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "hardening"))
import closed_loop  # noqa: E402
import sanbuild  # noqa: E402
from testsupport import ROOT, defined_models, fmu_dir  # noqa: E402

pytestmark = [
    pytest.mark.skipif(shutil.which("clang") is None, reason="clang (with libclang-rt-14-dev) not installed"),
    pytest.mark.skipif(not {"ROVPlant", "ROVController"} <= set(defined_models()), reason="needs both FMUs"),
]

SANITIZER_REPORT = ("ERROR: AddressSanitizer", "ERROR: LeakSanitizer", "runtime error:")


@pytest.fixture(scope="module")
def asan(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("asan")
    for m in ("ROVPlant", "ROVController"):
        sanbuild.sanitized_fmu(fmu_dir() / f"{m}.fmu", "asan", out)
    sanbuild.driver("asan", out)
    return out / "asan"


def test_closed_loop_and_cycles_are_clean_under_asan_ubsan(asan: Path) -> None:
    ctrl = closed_loop.describe(asan / "ROVController.fmu", asan / "ROVController.unpacked")
    plant = closed_loop.describe(asan / "ROVPlant.fmu", asan / "ROVPlant.unpacked")
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:halt_on_error=1",
               UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1")
    dt = closed_loop.default_step(ctrl)
    r = closed_loop.run(asan / "fmu_loop", closed_loop.loop_args(ctrl, plant) +
                        ["--cycles", "100", "--steps", str(round(150 / dt)), "--dt", repr(dt)], env=env, timeout=600)
    assert not any(s in r.stderr for s in SANITIZER_REPORT), r.stderr[-6000:]
    r.check("asan closed loop")
    assert "cycles 100 ok" in r.stdout
    assert r.hashes[(0, "solo")]


def test_misuse_suite_passes_against_the_asan_builds(asan: Path) -> None:
    env = sanbuild.asan_env()
    env["HARDENING_FMU_DIR"] = str(asan)
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-x",
                        str(ROOT / "tests" / "test_hardening_misuse.py"),
                        # packaging checks of the shipped binary say nothing about a rebuilt one
                        "-k", "not test_binary_is_self_contained and not test_no_writable_globals"],
                       capture_output=True, text=True, env=env, timeout=600, cwd=ROOT)
    out = p.stdout + p.stderr
    assert not any(s in out for s in SANITIZER_REPORT), out[-6000:]
    assert p.returncode == 0, out[-6000:]
    assert " passed" in p.stdout.splitlines()[-1]
