"""Compile and run the C unit tests of the plant core (plant_c/rov_plant.c).

The C test (tests/c/test_plant_core.c) checks eq. (1)-(2) against hand-derived values, the
thruster map's null space, saturation, faults (11)/(12) and their latching, the exact fault-time
split, the sub-step count, parameter-check messages and non-finite detection.  It is built with
the project's warning flags (any warning fails the build) and once more with AddressSanitizer and
UndefinedBehaviorSanitizer.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PLANT_DIR = ROOT / "plant_c"
TEST_SOURCE = ROOT / "tests" / "c" / "test_plant_core.c"
STRICT_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]


def _build(compiler: str, out: Path, extra_flags: list[str]) -> Path:
    cmd = [
        compiler,
        *STRICT_FLAGS,
        *extra_flags,
        f"-I{PLANT_DIR}",
        str(TEST_SOURCE),
        str(PLANT_DIR / "rov_plant.c"),
        "-lm",
        "-o",
        str(out),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, f"{' '.join(cmd)} failed:\n{proc.stdout}{proc.stderr}"
    return out


def _run(exe: Path) -> str:
    proc = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60, check=False)
    report = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"{exe.name} reported failures:\n{report}"
    assert " 0 failed" in proc.stdout, report
    return report


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_plant_core_c_unit_tests(compiler: str, tmp_path: Path) -> None:
    if compiler == "clang" and shutil.which("clang") is None:
        pytest.skip("clang not installed (gcc is required, clang is a second opinion)")
    exe = _build(compiler, tmp_path / f"test_plant_core_{compiler}", ["-O2"])
    _run(exe)


def test_plant_core_under_sanitizers(tmp_path: Path) -> None:
    exe = _build(
        "gcc",
        tmp_path / "test_plant_core_asan",
        ["-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"],
    )
    _run(exe)
