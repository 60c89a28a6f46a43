"""The FMI 3.0 FMUs (build/fmi3/<Model>.fmu) as an importer receives them: valid for fmpy, one
binary per platform exporting exactly the FMI 3.0 API and needing only the system libraries,
sources/ with buildDescription.xml that compile to the same numbers, and the same trajectories as
the FMI 2.0 FMU of the same spec (fmpy runs both)."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from fmi3_support import extract3, fmu3_path
from fmi_support import ROOT, fmu_path

sys.path.insert(0, str(ROOT / "fmus"))
import build as fmubuild  # noqa: E402  (the export and dependency readers, and the targets)

MODELS = ("ROVPlant", "ROVController")
#: FMI 3.0 against FMI 2.0 through fmpy: the same cores, so bit-identical (measured 0).
GENERATION_ATOL = 1e-12


def fmi3_api() -> set[str]:
    """Every function fmi3Functions.h declares (the standard's complete list)."""
    text = (fmubuild.fmi_header_dir(3) / "fmi3Functions.h").read_text()
    return set(re.findall(r"FMI3_Export\s+fmi3\w+TYPE\s+(fmi3\w+);", text))


@pytest.fixture(scope="module", params=MODELS)
def model(request: pytest.FixtureRequest) -> str:
    return request.param


@pytest.fixture(scope="module")
def unzipped(model: str, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return extract3(model, tmp_path_factory.mktemp("pkg3") / model)


def test_fmpy_validates_the_fmu(model: str) -> None:
    assert validate_fmu(str(fmu3_path(model))) == []


def test_same_interface_and_token_as_the_fmi2_fmu(model: str) -> None:
    md2, md3 = read_model_description(str(fmu_path(model))), read_model_description(str(fmu3_path(model)))
    assert md3.instantiationToken == md2.guid
    v2 = {v.name: (v.valueReference, v.causality, v.variability) for v in md2.modelVariables}
    v3 = {v.name: (v.valueReference, v.causality, v.variability) for v in md3.modelVariables
          if v.causality != "independent"}
    assert v3 == v2
    assert (md3.modelExchange is not None) == (md2.modelExchange is not None)
    assert md3.coSimulation is not None


def test_archive_layout_and_build_description(unzipped: Path, model: str) -> None:
    with zipfile.ZipFile(fmu3_path(model)) as zf:
        names = set(zf.namelist())
    binaries = {f"binaries/{t.name}/{model}{t.suffix}" for t in fmubuild.TARGETS[3]}
    assert binaries <= names, sorted(binaries - names)
    assert {"modelDescription.xml", "sources/buildDescription.xml", "documentation/index.html",
            "sources/fmi3Functions.h", "sources/fmi3FunctionTypes.h", "sources/fmi3PlatformTypes.h"} <= names
    bd = ET.parse(unzipped / "sources" / "buildDescription.xml").getroot()
    listed = {f.get("name") for f in bd.iter("SourceFile")}
    assert bd.find("BuildConfiguration").get("modelIdentifier") == model
    assert listed == {n[len("sources/"):] for n in names if n.startswith("sources/") and n.endswith(".c")}
    assert "fmu_layer.c" not in listed and "fmu3_layer.c" in listed  # the FMI 3.0 layer only


@pytest.mark.parametrize("target", fmubuild.TARGETS[3], ids=lambda t: t.name)
def test_every_binary_exports_exactly_the_fmi3_api_and_needs_system_libraries_only(
        unzipped: Path, model: str, target: fmubuild.Target) -> None:
    if shutil.which(target.tool_prefix + "objdump") is None:
        pytest.skip(f"{target.tool_prefix}objdump not installed")
    so = unzipped / "binaries" / target.name / f"{model}{target.suffix}"
    assert fmubuild.exported_symbols(so, target) == fmi3_api()
    deps = {d.lower() for d in fmubuild.dependencies(so, target)}
    if target.suffix == ".dll":
        assert deps <= {"kernel32.dll", "msvcrt.dll"}, deps
    else:
        assert deps <= {"libc.so.6", "libm.so.6"}, deps
        versions = {tuple(int(x) for x in v.split(".")) for v in fmubuild.glibc_versions(so, target)}
        assert max(versions) <= (2, 17), sorted(versions)  # manylinux2014 (x86_64 and aarch64)


def _fault_run_args(model: str) -> dict:
    if model == "ROVPlant":  # the plant alone: constant thrust, T2 stuck from 2 s
        return {"start_values": {"T1": 100.0, "T2": -50.0, "T3": 80.0, "T4": 20.0, "fault_thruster": 2,
                                 "fault_type": 1, "fault_time": 2.0, "fault_value": 2000.0}}
    return {"start_values": {"x_ref": 0.5, "y_ref": -0.3}}


@pytest.mark.parametrize("model_, fmi_type", [("ROVPlant", "CoSimulation"), ("ROVPlant", "ModelExchange"),
                                              ("ROVController", "CoSimulation")])
def test_fmpy_simulates_it_like_the_fmi2_fmu(model_: str, fmi_type: str) -> None:
    model = model_
    kw = dict(stop_time=4.0, fmi_type=fmi_type, **_fault_run_args(model))
    if fmi_type == "ModelExchange":
        kw.update(solver="Euler", step_size=1e-3, output_interval=0.01)
    r2 = simulate_fmu(str(fmu_path(model)), **kw)
    r3 = simulate_fmu(str(fmu3_path(model)), **kw)
    assert r2.dtype.names == r3.dtype.names and len(r2) == len(r3)
    for n in r2.dtype.names:
        np.testing.assert_allclose(r3[n].astype(float), r2[n].astype(float), rtol=0, atol=GENERATION_ATOL, err_msg=n)
    if model == "ROVPlant":  # the fault acted at 2 s (ME: the time event of fmi3UpdateDiscreteStates)
        t = r3["time"]
        assert not r3["fault_active"][t < 1.99].any() and r3["fault_active"][t > 2.01].all()
        assert r3["T2_actual"][-1] == 2000.0 and r3["T2_actual"][0] == -50.0


def test_sources_alone_compile_to_the_same_results(unzipped: Path, model: str, tmp_path: Path) -> None:
    """sources/ with buildDescription.xml is enough: compile what it lists, no repo, no build flags."""
    copy = tmp_path / "fmu"
    shutil.copytree(unzipped, copy)
    src = copy / "sources"
    listed = [f.get("name") for f in ET.parse(src / "buildDescription.xml").getroot().iter("SourceFile")]
    so = copy / "binaries" / "x86_64-linux" / f"{model}.so"
    so.unlink()
    res = subprocess.run(["gcc", "-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror", "-I", str(src),
                          *[str(src / f) for f in listed], "-o", str(so), "-lm"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    kw = dict(stop_time=2.0, **_fault_run_args(model))
    a, b = simulate_fmu(str(copy), **kw), simulate_fmu(str(unzipped), **kw)
    for n in a.dtype.names:
        np.testing.assert_array_equal(a[n], b[n], err_msg=n)
