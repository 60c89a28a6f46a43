"""ROVPlant.fmu as a package: validators, archive layout, binary hygiene, source FMU, and the
single-source-of-truth guarantees (XML, C value-reference table, GUID and docs agree)."""

from __future__ import annotations

import math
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

from fmi_support import ROOT, Instance, expect_error, extract, fmu_path

sys.path.insert(0, str(ROOT / "fmus"))
import fmuspec  # noqa: E402

MODEL = "ROVPlant"
SPEC = ROOT / "fmus" / MODEL / "variables.toml"

# Every function of the FMI 2.0 API (common, Model Exchange, Co-Simulation): all must be exported.
FMI2_FUNCTIONS = {
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate", "fmi2FreeInstance",
    "fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
    "fmi2Reset", "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal",
    "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
    "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative",
    "fmi2EnterEventMode", "fmi2NewDiscreteStates", "fmi2EnterContinuousTimeMode",
    "fmi2CompletedIntegratorStep", "fmi2SetTime", "fmi2SetContinuousStates", "fmi2GetDerivatives",
    "fmi2GetEventIndicators", "fmi2GetContinuousStates", "fmi2GetNominalsOfContinuousStates",
    "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives", "fmi2DoStep", "fmi2CancelStep",
    "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus",
    "fmi2GetStringStatus",
}


@pytest.fixture(scope="module")
def fmu() -> Path:
    return fmu_path(MODEL)


@pytest.fixture(scope="module")
def unzipped(fmu: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return extract(fmu, tmp_path_factory.mktemp("plant") / "fmu")


@pytest.fixture(scope="module")
def so(unzipped: Path) -> Path:
    return unzipped / "binaries" / "linux64" / f"{MODEL}.so"


# ---- validators -------------------------------------------------------------------------------

def test_fmpy_validation_finds_no_problems(fmu: Path) -> None:
    assert validate_fmu(str(fmu)) == []


def test_fmutool_check_reports_no_error(fmu: Path) -> None:
    exe = Path(sys.executable).parent / "fmutool"
    res = subprocess.run([str(exe), "-input", str(fmu), "-check"], capture_output=True, text=True, timeout=120)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    assert "No semantic error" in out and "ERROR" not in out, out


# ---- archive ----------------------------------------------------------------------------------

def _source_files(fmu: Path, element: str) -> list[str]:
    with zipfile.ZipFile(fmu) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    return [f.get("name") for f in root.find(element).find("SourceFiles")]


def test_archive_layout(fmu: Path) -> None:
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
    for n in names:
        assert "\\" not in n and not n.startswith(("./", "/")), n
    sources = {f"sources/{f}" for f in _source_files(fmu, "CoSimulation")}
    assert sources == {f"sources/{f}" for f in _source_files(fmu, "ModelExchange")}
    required = {"modelDescription.xml", f"binaries/linux64/{MODEL}.so", "documentation/index.html",
                "sources/fmi2Functions.h", "sources/fmi2FunctionTypes.h", "sources/fmi2TypesPlatform.h",
                f"sources/{MODEL}_vars.h", "sources/fmu_layer.h", "sources/rov_plant.h"} | sources
    assert required <= set(names), sorted(required - set(names))
    assert {n for n in names if n.startswith("sources/")} >= {n for n in names if n.endswith(".c")}


def test_exports_exactly_the_fmi2_api(so: Path) -> None:
    out = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True, check=True).stdout
    exported = {line.split()[2] for line in out.splitlines() if len(line.split()) >= 3}
    assert exported == FMI2_FUNCTIONS, (sorted(exported - FMI2_FUNCTIONS), sorted(FMI2_FUNCTIONS - exported))


def test_binary_is_self_contained(so: Path) -> None:
    ldd = subprocess.run(["ldd", str(so)], capture_output=True, text=True, check=True).stdout
    libs = {re.split(r"\s", line.strip())[0] for line in ldd.splitlines() if line.strip()}
    allowed = {"linux-vdso.so.1", "libm.so.6", "libc.so.6", "/lib64/ld-linux-x86-64.so.2"}
    assert libs <= allowed, ldd
    dump = subprocess.run(["objdump", "-T", str(so)], capture_output=True, text=True, check=True).stdout
    versions = {tuple(int(x) for x in v.split(".")) for v in re.findall(r"GLIBC_([0-9.]+)", dump)}
    # 2.17 (2012) is what manylinux2014 promises; FMPy#818 was an FMU needing a newer glibc
    assert max(versions) <= (2, 17), sorted(versions)


def _run_open_loop(fmu_or_dir: str) -> np.ndarray:
    inp = np.array([(0.0, 500.0, 2500.0, -700.0, 800.0)],
                   dtype=[("time", float), ("T1", float), ("T2", float), ("T3", float), ("T4", float)])
    res = simulate_fmu(fmu_or_dir, stop_time=3.0, output_interval=0.05, input=inp,
                       start_values={"fault_thruster": 3, "fault_type": 2, "fault_time": 1.234, "fault_tau": 0.5},
                       output=["x", "y", "phi", "x_dot", "y_dot", "phi_dot", "T3_actual"])
    return np.column_stack([res[n] for n in res.dtype.names])


def test_source_fmu_compiles_to_the_same_results(unzipped: Path, tmp_path: Path) -> None:
    """sources/ alone (no repo, no build flags) gives a binary that computes the same numbers."""
    copy = tmp_path / "fmu"
    shutil.copytree(unzipped, copy)
    src = copy / "sources"
    so = copy / "binaries" / "linux64" / f"{MODEL}.so"
    so.unlink()
    cmd = ["gcc", "-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror", "-I", str(src),
           *[str(src / f) for f in _source_files(fmu_path(MODEL), "CoSimulation")], "-o", str(so), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    np.testing.assert_array_equal(_run_open_loop(str(copy)), _run_open_loop(str(unzipped)))


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake not installed")
def test_source_fmu_builds_with_fmpy(unzipped: Path, tmp_path: Path) -> None:
    from fmpy.build import build_platform_binary
    copy = tmp_path / "fmu"
    shutil.copytree(unzipped, copy)
    (copy / "binaries" / "linux64" / f"{MODEL}.so").unlink()
    (tmp_path / "cmake").mkdir()
    build_platform_binary(copy, build_dir=tmp_path / "cmake")
    assert (copy / "binaries" / "linux64" / f"{MODEL}.so").exists()
    got, want = _run_open_loop(str(copy)), _run_open_loop(str(unzipped))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


# ---- one source of truth --------------------------------------------------------------------

def test_built_fmu_is_generated_from_the_committed_spec(fmu: Path) -> None:
    assert read_model_description(str(fmu)).guid == fmuspec.load_spec(SPEC).guid()


def test_guid_changes_with_the_interface(tmp_path: Path) -> None:
    base = SPEC.read_text()
    guid = fmuspec.load_spec(SPEC).guid()
    edits = [
        base.replace('start = 3000.0\nunit = "kg"', 'start = 3001.0\nunit = "kg"'),            # a start value
        base.replace('unit = "kg/m"', 'unit = "kg.m-1"', 1),                                     # a unit
        base + '\n[[variable]]\nname = "extra"\ntype = "Real"\ncausality = "parameter"\n'
               'variability = "fixed"\nstart = 1.0\n',                                           # a new variable
        base.replace('variability = "tunable"', 'variability = "fixed"', 1),                     # variability
    ]
    d = tmp_path / MODEL
    d.mkdir()
    seen = {guid}
    for text in edits:
        assert text != base
        (d / "variables.toml").write_text(text)
        g = fmuspec.load_spec(d / "variables.toml").guid()
        assert g not in seen
        seen.add(g)


def test_every_declared_variable_is_in_the_binary_table(unzipped: Path) -> None:
    """Each XML variable is readable with its vr and type, refused with another type, and its start
    value in the binary equals the XML's: the two generated artefacts agree."""
    inst = Instance(unzipped, logging_on=False)
    try:
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        getters = {"Real": inst.fmu.getReal, "Integer": inst.fmu.getInteger, "Boolean": inst.fmu.getBoolean}
        for v in inst.md.modelVariables:
            value = getters[v.type]([v.valueReference])[0]
            if v.start is not None:
                want = {"Real": float, "Integer": int, "Boolean": lambda s: s in ("true", "1", True)}[v.type](v.start)
                assert value == want, (v.name, value, want)
            other = "Integer" if v.type != "Integer" else "Real"
            expect_error(inst.log, getters[other], [v.valueReference], contains=v.name)
        unknown = max(v.valueReference for v in inst.md.modelVariables) + 1
        expect_error(inst.log, inst.fmu.getReal, [unknown], contains=f"unknown value reference {unknown}")
    finally:
        inst.free()


def test_model_structure_dependencies_are_explicit(fmu: Path) -> None:
    with zipfile.ZipFile(fmu) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    variables = root.find("ModelVariables").findall("ScalarVariable")
    name_of = {str(i): v.get("name") for i, v in enumerate(variables, start=1)}
    ms = root.find("ModelStructure")
    assert [c.tag for c in ms] == ["Outputs", "Derivatives", "InitialUnknowns"]
    for unknown in ms.iter("Unknown"):
        assert unknown.get("dependencies") is not None, name_of[unknown.get("index")]
    outputs = {name_of[u.get("index")]: (u.get("dependencies") or "").split() for u in ms.find("Outputs")}
    # positions and velocities have no direct feedthrough from the thrust inputs
    for s in ("x", "y", "phi", "x_dot", "y_dot", "phi_dot"):
        assert [name_of[i] for i in outputs[s]] == [s]
    for j in range(1, 5):
        assert [name_of[i] for i in outputs[f"T{j}_actual"]] == [f"T{j}"]
    assert outputs["fault_active"] == []
    cats = {c.get("name") for c in root.find("LogCategories")}
    assert cats == {"logEvents", "logStatusWarning", "logStatusError", "logStatusFatal", "logAll"}
    de = root.find("DefaultExperiment").attrib
    assert {"startTime", "stopTime", "stepSize"} <= set(de)
    inputs = [v for v in variables if v.get("causality") == "input"]
    assert inputs and all(v.get("initial") is None and v[0].get("start") == "0.0" for v in inputs)


def test_documentation_lists_every_variable_with_its_unit(unzipped: Path) -> None:
    doc = (unzipped / "documentation" / "index.html").read_text()
    md = read_model_description(str(unzipped))
    for v in md.modelVariables:
        row = re.search(r'<tr id="var-' + re.escape(v.name) + r'">(.*?)</tr>', doc)
        assert row, v.name
        if v.unit:
            assert f"<td>{v.unit}</td>" in row.group(1), (v.name, v.unit)
    fragment = ROOT / "fmus" / MODEL / "description.html"
    if fragment.exists():
        first_line = next(line for line in fragment.read_text().splitlines() if line.strip())
        assert first_line in doc


@pytest.mark.parametrize("patch, complaint", [
    ('name = "T1"\ntype = "Real"\ncausality = "input"\nvariability = "continuous"\n',
     'name = "T1"\ntype = "Real"\ncausality = "input"\nvariability = "continuous"\ninitial = "exact"\n'),
    ('name = "x"\ntype = "Real"\ncausality = "output"\nvariability = "continuous"\ninitial = "calculated"\n',
     'name = "x"\ntype = "Real"\ncausality = "output"\nvariability = "continuous"\ninitial = "calculated"\nstart = 0.0\n'),
    ('name = "fault_active"\ntype = "Boolean"\ncausality = "output"\nvariability = "discrete"\n',
     'name = "fault_active"\ntype = "Boolean"\ncausality = "output"\nvariability = "continuous"\n'),
    ('depends = ["T1"]', 'depends = ["p1"]'),
    ('name = "T2"\n', 'name = "T1"\n'),
])
def test_spec_errors_are_refused(tmp_path: Path, patch: str, complaint: str) -> None:
    text = SPEC.read_text()
    assert patch in text
    d = tmp_path / MODEL
    d.mkdir()
    (d / "variables.toml").write_text(text.replace(patch, complaint, 1))
    with pytest.raises(fmuspec.SpecError):
        fmuspec.load_spec(d / "variables.toml")


def test_default_experiment_runs_with_fmpy(fmu: Path) -> None:
    res = simulate_fmu(str(fmu), stop_time=1.0)  # default step size from the XML
    assert res["time"][-1] == pytest.approx(1.0) and all(math.isfinite(v) for v in res["x"])
