"""Bounded runs of the libFuzzer harness hardening/fuzz_fmu.c (ASan+UBSan, FMU compiled from its
sources/): the stored corpus hardening/corpus/<Model>/ replayed plus a fixed number of new
executions per FMU, with a fixed seed.  The long campaign (>= 10^6 executions per FMU) is the
command `bash hardening/fuzz.sh --runs 1000000 --campaign`.

That the harness can fail at all is shown on SelfTest (hardening/selftest/), a tiny FMU built clean
(nothing may be found) and with one planted defect per case (it must be found).
"""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "hardening"))
from testsupport import ROOT, defined_models, fmu_dir  # noqa: E402

FUZZ = ROOT / "hardening" / "fuzz.sh"
SELFTEST = ROOT / "hardening" / "selftest"

# Harness knobs (-D... of fuzz_fmu.c) for findings still open in /work/notes/hardening-findings.md,
# by model; H1-H3 are fixed, so none.  Add one here only with its finding's id.
OPEN_FINDING_FLAGS: dict[str, str] = {}

pytestmark = pytest.mark.skipif(shutil.which("clang") is None, reason="clang (with libclang-rt-14-dev) not installed")


def fuzz(fmu: Path, work: Path, *args: str) -> tuple[subprocess.CompletedProcess[str], str]:
    p = subprocess.run(["bash", str(FUZZ), "--work", str(work), *args, str(fmu)], capture_output=True, text=True,
                       timeout=600)
    logs = "".join(f.read_text(errors="replace") for f in work.glob("*/fuzz.log"))
    return p, logs


def executions(stdout: str) -> int:
    m = re.search(r"executions=(\d+)", stdout)
    assert m, stdout
    return int(m[1])


@pytest.mark.parametrize("model", defined_models())
def test_bounded_fuzz_run_finds_nothing(model: str, tmp_path: Path) -> None:
    fmu = tmp_path / f"{model}.fmu"
    shutil.copyfile(fmu_dir() / f"{model}.fmu", fmu)
    corpus = ROOT / "hardening" / "corpus" / model
    stored = len(list(corpus.glob("*"))) if corpus.is_dir() else 0
    runs = stored + 20000
    p, logs = fuzz(fmu, tmp_path / "work", "--runs", str(runs), "--seed", "1",
                   "--cflags", OPEN_FINDING_FLAGS.get(model, ""))
    assert p.returncode == 0, p.stdout + p.stderr + logs[-6000:]
    assert "result=ok" in p.stdout
    assert executions(p.stdout) >= runs


def selftest_fmu(tmp: Path, defect: int) -> Path:
    src = tmp / "selftest"
    (src / "sources").mkdir(parents=True)
    shutil.copyfile(SELFTEST / "modelDescription.xml", src / "modelDescription.xml")
    shutil.copyfile(SELFTEST / "selftest.c", src / "sources" / "selftest.c")
    (src / "sources" / "selftest_defect.h").write_text(f"#define SELFTEST_DEFECT {defect}\n")
    fmu = tmp / "SelfTest.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        for f in sorted(src.rglob("*")):
            if f.is_file():
                z.write(f, f.relative_to(src).as_posix())
    return fmu


@pytest.mark.parametrize("defect, evidence", [
    (0, None),
    (1, "heap-buffer-overflow"),
    (2, "is not declared in modelDescription LogCategories"),
    (3, "fmi2Instantiate accepted"),
    (4, "without logging a reason"),
])
def test_harness_finds_planted_defects_and_nothing_else(tmp_path: Path, defect: int, evidence: str | None) -> None:
    fmu = selftest_fmu(tmp_path, defect)
    p, logs = fuzz(fmu, tmp_path / "work", "--runs", "30000", "--seed", "1", "--corpus", str(tmp_path / "corpus"))
    if evidence is None:
        assert p.returncode == 0 and "result=ok" in p.stdout, p.stdout + p.stderr + logs[-4000:]
    else:
        assert p.returncode != 0 and "result=FAILED" in p.stdout, p.stdout + p.stderr
        assert evidence in logs, logs[-4000:]
        assert list((tmp_path / "work" / "SelfTest").glob("crash-*")), "the reproducer is kept"
