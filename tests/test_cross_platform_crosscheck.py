"""The FMI Cross-Check package (fmus/crosscheck.py): the vendor tree of every generation, interface
and platform, clean for fmpy's vendor-repository validator, and every _ref.csv reproduced by fmpy
within the rules' tolerance (fmpy.cross_check.validate_result) when it simulates the FMU from the
_in.csv and _ref.opt alone, as an importing tool does."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import fmpy
import pytest
from fmpy.cross_check import validate_result
from fmpy.cross_check.validate_vendor_repo import validate_test_fmu
from fmpy.util import read_csv, read_ref_opt_file

from fmi_support import BUILD, ROOT

# fmpy.cross_check imports scipy.ndimage.filters, deprecated in SciPy: not ours to fix
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

MODELS = ("ROVPlant", "ROVController")
EXPECTED = {  # (generation, interface, platform) per model, from what the FMUs ship
    "ROVPlant": {(g, i, p) for g, ps in (("2.0", ("linux64", "win64")),
                                         ("3.0", ("x86_64-linux", "aarch64-linux", "x86_64-windows")))
                 for p in ps for i in ("cs", "me")},
    "ROVController": {(g, "cs", p) for g, ps in (("2.0", ("linux64", "win64")),
                                                 ("3.0", ("x86_64-linux", "aarch64-linux", "x86_64-windows")))
                      for p in ps},
}


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("xc")
    fmus = d / "built"
    (fmus / "fmi3").mkdir(parents=True)
    for m in MODELS:  # private copies: build/ may be rebuilt meanwhile
        shutil.copy(BUILD / f"{m}.fmu", fmus / f"{m}.fmu")
        shutil.copy(BUILD / "fmi3" / f"{m}.fmu", fmus / "fmi3" / f"{m}.fmu")
    out = d / "vendor"
    res = subprocess.run([sys.executable, str(ROOT / "fmus" / "crosscheck.py"), "--fmus", str(fmus), "--out", str(out)],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert res.returncode == 0, res.stderr
    return out


def _model_dirs(tree: Path) -> list[Path]:
    return sorted(Path(r) for r, _, files in os.walk(tree / "fmus") if any(f.endswith(".fmu") for f in files))


def test_the_tree_has_every_generation_interface_and_platform(tree: Path) -> None:
    found: dict[str, set] = {m: set() for m in MODELS}
    for d in _model_dirs(tree):
        gen, iface, platform, tool, _version, model = d.relative_to(tree / "fmus").parts
        assert tool == "rov-ftc-fmu"
        found[model].add((gen, iface, platform))
        for suffix in (".fmu", "_in.csv", "_ref.csv", "_ref.opt", "_cc.sh"):
            assert (d / f"{model}{suffix}").is_file(), d / f"{model}{suffix}"
        assert (d / "ReadMe.md").is_file() and (d / "LICENSE.txt").is_file()
    assert found == EXPECTED


def test_fmpy_vendor_repo_validator_reports_no_problem(tree: Path) -> None:
    res = subprocess.run([sys.executable, "-m", "fmpy.cross_check.validate_vendor_repo", str(tree)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "0 problems found" in res.stdout, res.stdout + res.stderr
    # the command validates FMI 1.0/2.0 directories only: the same checks on the FMI 3.0 ones
    for d in _model_dirs(tree):
        assert validate_test_fmu(str(d)) == [], d


def test_fmpy_reproduces_every_reference_within_the_rules_tolerance(tree: Path) -> None:
    """What `python -m fmpy.cross_check --simulate` does per FMU (its simulate(): the _ref.opt
    step and stop, the _in.csv, the _ref.csv outputs), judged by the rules' validate_result."""
    for d in _model_dirs(tree):
        model = d.name
        opt = read_ref_opt_file(str(d / f"{model}_ref.opt"))
        ref = read_csv(str(d / f"{model}_ref.csv"))
        res = fmpy.simulate_fmu(str(d / f"{model}.fmu"), validate=False, step_size=opt["StepSize"],
                                stop_time=opt["StopTime"], input=read_csv(str(d / f"{model}_in.csv")),
                                output=list(ref.dtype.names[1:]),
                                fmi_type="ModelExchange" if d.parts[-5] == "me" else "CoSimulation")
        problem = validate_result(result=res, reference=ref, t_start=opt["StartTime"], t_stop=opt["StopTime"])
        assert problem is None, f"{d.relative_to(tree)}: {problem}"


def test_the_plant_reference_shows_the_stuck_thruster(tree: Path) -> None:
    d = next(p for p in _model_dirs(tree) if p.name == "ROVPlant")
    ref = read_csv(str(d / "ROVPlant_ref.csv"))
    t = ref["time"]
    assert (ref["T2_actual"][t >= 70.0] == 2000.0).all() and (ref["T2_actual"][t < 69.9] != 2000.0).all()
