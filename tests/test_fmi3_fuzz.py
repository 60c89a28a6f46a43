"""Bounded libFuzzer runs of tests/c/fuzz_fmi3.c against the FMI 3.0 layer: each FMU's own
sources/ (as buildDescription.xml lists them) compiled with the harness under ASan + UBSan, a fixed
seed and number of executions.  That a run can fail at all is shown by the harness's planted
defect (-DFUZZ_SELFTEST), which must be found within the same budget.  Longer runs: the same
binary with -runs=N (300000 executions per FMU took 80 s here, nothing found)."""

from __future__ import annotations

import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from fmi3_support import fmu3_path
from fmi_support import ROOT

HARNESS = ROOT / "tests" / "c" / "fuzz_fmi3.c"
RUNS = 20000

pytestmark = pytest.mark.skipif(shutil.which("clang") is None, reason="clang (with libclang-rt-14-dev) not installed")


def build_harness(model: str, work: Path, *defines: str) -> Path:
    src = work / "fmu"
    with zipfile.ZipFile(fmu3_path(model)) as zf:
        zf.extractall(src)
    listed = [f.get("name") for f in ET.parse(src / "sources" / "buildDescription.xml").getroot().iter("SourceFile")]
    exe = work / "fuzz"
    res = subprocess.run(["clang", "-std=c99", "-g", "-O1", *defines, "-fsanitize=fuzzer,address,undefined",
                          "-fno-sanitize-recover=all", "-Wall", "-Wextra", "-Werror", "-I", str(src / "sources"),
                          *[str(src / "sources" / f) for f in listed], str(HARNESS), "-o", str(exe), "-lm"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return exe


def run(exe: Path, work: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(exe), f"-runs={RUNS}", "-seed=1", "-max_len=512", f"-artifact_prefix={work}/"],
                          capture_output=True, text=True, cwd=work, timeout=600)


@pytest.mark.parametrize("model", ["ROVPlant", "ROVController"])
def test_fuzzing_the_fmi3_layer_finds_nothing(model: str, tmp_path: Path) -> None:
    res = run(build_harness(model, tmp_path), tmp_path)
    assert res.returncode == 0, res.stderr[-4000:]
    assert f"Done {RUNS} runs" in res.stderr


def test_the_harness_finds_its_planted_defect(tmp_path: Path) -> None:
    res = run(build_harness("ROVPlant", tmp_path, "-DFUZZ_SELFTEST"), tmp_path)
    assert res.returncode != 0 and "heap-buffer-overflow" in res.stderr, res.stderr[-2000:]
