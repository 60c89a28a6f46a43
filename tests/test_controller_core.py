"""Compile and run the C unit tests of the controller core (controller_c/rov_controller.c).

tests/c/test_controller_core.c checks parameter checks, the thrust map, allocation and saturation,
the step contract, the observer against a model integrated in the test itself, and detection,
isolation and reconfiguration of every thruster, and what each term of eq. (6)-(7), the filter, the
detector, the isolation and the reference model is for, against the design values of
controller_c/README.md (docs/mutation.md lists the single-term mutants they kill).  It is built with the project's warning flags
(any warning fails the build), with gcc and clang, and once more under AddressSanitizer and
UndefinedBehaviorSanitizer; valgrind runs it too when installed.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CTRL_DIR = ROOT / "controller_c"
TEST_SOURCE = ROOT / "tests" / "c" / "test_controller_core.c"
STRICT_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]


def _build(compiler: str, out: Path, extra_flags: list[str]) -> Path:
    cmd = [compiler, *STRICT_FLAGS, *extra_flags, f"-I{CTRL_DIR}", str(TEST_SOURCE),
           str(CTRL_DIR / "rov_controller.c"), "-lm", "-o", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}"
    return out


def _run(cmd: list[str]) -> str:
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    report = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"{' '.join(cmd)} reported failures:\n{report}"
    assert " 0 failed" in proc.stdout, report
    return report


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_controller_core_c_unit_tests(compiler: str, tmp_path: Path) -> None:
    if shutil.which(compiler) is None:
        pytest.skip(f"{compiler} not installed")
    _run([str(_build(compiler, tmp_path / f"test_controller_core_{compiler}", ["-O2"]))])


def test_controller_core_under_sanitizers(tmp_path: Path) -> None:
    exe = _build("gcc", tmp_path / "test_controller_core_asan",
                 ["-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"])
    _run([str(exe)])


def test_controller_core_under_valgrind(tmp_path: Path) -> None:
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind not installed")
    exe = _build("gcc", tmp_path / "test_controller_core_vg", ["-O1", "-g"])
    _run(["valgrind", "--error-exitcode=9", "--leak-check=full", "-q", str(exe), "quick"])
