"""The master runs the FMI 3.0 pair (``rov-cosim run --fmi 3``, cosim.fmu3.FMU3Component) and gets
what it gets from the FMI 2.0 pair: the same results.csv, value for value, and the same summary."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.errors import FMUError
from cosim.fmu3 import FMU3Component
from cosim.results import read_csv
from fmi_support import BUILD, ROOT


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Private copies of both generations in DIR and DIR/fmi3 (build/ may be rebuilt meanwhile)."""
    d = tmp_path_factory.mktemp("fmus")
    (d / "fmi3").mkdir()
    for m in ("ROVPlant", "ROVController"):
        shutil.copy(BUILD / f"{m}.fmu", d / f"{m}.fmu")
        shutil.copy(BUILD / "fmi3" / f"{m}.fmu", d / "fmi3" / f"{m}.fmu")
    return d


def test_fmi3_run_equals_the_fmi2_run(fmus: Path, tmp_path: Path) -> None:
    runs = {}
    for g in ("2", "3"):
        out = tmp_path / f"fmi{g}"
        p = cli("run", "--fmi", g, "--fmus", str(fmus), "--out", str(out), "--no-plots")
        assert p.returncode == 0, p.stderr
        assert "detected at 70.0" in p.stdout and "isolated T2" in p.stdout
        runs[g] = (read_csv(out / "results.csv"), json.loads((out / "summary.json").read_text()))
    (c2, s2), (c3, s3) = runs["2"], runs["3"]
    assert list(c2) == list(c3)
    for k in c2:
        assert np.array_equal(np.asarray(c2[k]), np.asarray(c3[k])), k
    for k in ("detection", "isolation", "errors_pre_fault", "errors_recovered", "peak_thrust_N"):
        assert s2[k] == s3[k], k


def test_fmi3_component_refuses_an_fmi2_fmu_by_name(fmus: Path) -> None:
    with pytest.raises(FMUError, match="not an FMI 3.0 Co-Simulation FMU"):
        FMU3Component(fmus / "ROVPlant.fmu", "plant")


def test_fmi3_component_turns_a_refused_call_into_an_fmu_error(fmus: Path) -> None:
    with FMU3Component(fmus / "fmi3" / "ROVPlant.fmu", "plant") as p:
        p.setup(0.0, None, {})
        p.exit_initialization()
        with pytest.raises(FMUError, match="fmi3SetFloat64") as e:
            p.set_value("T1", float("nan"))
        assert "plant" in str(e.value)
        with pytest.raises(FMUError, match="not called"):  # failed: only getters from now on
            p.set_value("T1", 1.0)
        assert p.get_value("x") == 0.0
