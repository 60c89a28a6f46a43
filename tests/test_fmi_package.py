"""Every FMU built from fmus/*/variables.toml, as a package: validators, archive layout, binary
hygiene, the source FMU, and the single-source-of-truth guarantees (XML, C value-reference table,
GUID and documentation agree).  Parametrized over the models, so a new FMU is held to the same
standard as soon as its spec exists."""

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

from fmi_support import DECLARED_CATEGORIES, ROOT, Instance, expect_error, extract, fmu_path

sys.path.insert(0, str(ROOT / "fmus"))
import fmuspec  # noqa: E402

MODELS = [p.parent.name for p in fmuspec.find_specs(ROOT / "fmus")]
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


@pytest.fixture(scope="module", params=MODELS)
def model(request: pytest.FixtureRequest) -> str:
    return request.param


@pytest.fixture(scope="module")
def fmu(model: str) -> Path:
    return fmu_path(model)


@pytest.fixture(scope="module")
def unzipped(fmu: Path, model: str, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return extract(fmu, tmp_path_factory.mktemp(model) / "fmu")


@pytest.fixture(scope="module")
def so(unzipped: Path, model: str) -> Path:
    return unzipped / "binaries" / "linux64" / f"{model}.so"


def test_fmpy_validation_finds_no_problems(fmu: Path) -> None:
    assert validate_fmu(str(fmu)) == []


def test_fmutool_check_reports_no_error(fmu: Path) -> None:
    exe = Path(sys.executable).parent / "fmutool"
    res = subprocess.run([str(exe), "-input", str(fmu), "-check"], capture_output=True, text=True, timeout=120)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    assert "No semantic error" in out and "ERROR" not in out, out


def _source_files(fmu: Path, element: str) -> list[str]:
    with zipfile.ZipFile(fmu) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    el = root.find(element)
    return [] if el is None else [f.get("name") for f in el.find("SourceFiles")]


def test_archive_layout(fmu: Path, model: str) -> None:
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
    for n in names:
        assert "\\" not in n and not n.startswith(("./", "/")), n
    sources = {f"sources/{f}" for f in _source_files(fmu, "CoSimulation")}
    me_sources = {f"sources/{f}" for f in _source_files(fmu, "ModelExchange")}
    assert sources and (not me_sources or me_sources == sources)
    required = {"modelDescription.xml", f"binaries/linux64/{model}.so", "documentation/index.html",
                "sources/fmi2Functions.h", "sources/fmi2FunctionTypes.h", "sources/fmi2TypesPlatform.h",
                f"sources/{model}_vars.h", "sources/fmu_layer.h", "sources/fmu_config.h"} | sources
    assert required <= set(names), sorted(required - set(names))
    assert {n for n in names if n.endswith(".c")} == sources  # every shipped .c is compiled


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


def _default_run(fmu_or_dir: str) -> np.ndarray:
    """Outputs of a short default-experiment run (start values, default step)."""
    md = read_model_description(fmu_or_dir)
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    de = md.defaultExperiment
    res = simulate_fmu(fmu_or_dir, stop_time=float(de.startTime) + 200 * float(de.stepSize), output=outputs)
    return np.column_stack([res[n].astype(float) for n in outputs])


def test_source_fmu_compiles_to_the_same_results(unzipped: Path, model: str, fmu: Path, tmp_path: Path) -> None:
    """sources/ alone (no repo, no build flags) gives a binary that computes the same numbers."""
    copy = tmp_path / "fmu"
    shutil.copytree(unzipped, copy)
    src = copy / "sources"
    so = copy / "binaries" / "linux64" / f"{model}.so"
    so.unlink()
    cmd = ["gcc", "-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror", "-I", str(src),
           *[str(src / f) for f in _source_files(fmu, "CoSimulation")], "-o", str(so), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    np.testing.assert_array_equal(_default_run(str(copy)), _default_run(str(unzipped)))


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake not installed")
def test_source_fmu_builds_with_fmpy(unzipped: Path, model: str, tmp_path: Path) -> None:
    from fmpy.build import build_platform_binary
    copy = tmp_path / "fmu"
    shutil.copytree(unzipped, copy)
    (copy / "binaries" / "linux64" / f"{model}.so").unlink()
    (tmp_path / "cmake").mkdir()
    build_platform_binary(copy, build_dir=tmp_path / "cmake")
    assert (copy / "binaries" / "linux64" / f"{model}.so").exists()
    np.testing.assert_allclose(_default_run(str(copy)), _default_run(str(unzipped)), rtol=0, atol=1e-12)


def test_built_fmu_is_generated_from_the_committed_spec(fmu: Path, model: str) -> None:
    assert read_model_description(str(fmu)).guid == fmuspec.load_spec(ROOT / "fmus" / model / "variables.toml").guid()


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


def test_model_structure_is_complete_and_explicit(fmu: Path) -> None:
    with zipfile.ZipFile(fmu) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    variables = root.find("ModelVariables").findall("ScalarVariable")
    ms = root.find("ModelStructure")
    order = ["Outputs", "Derivatives", "InitialUnknowns"]
    tags = [c.tag for c in ms]
    assert tags == [t for t in order if t in tags]
    for unknown in ms.iter("Unknown"):
        assert unknown.get("dependencies") is not None, unknown.attrib
    inputs = {str(i) for i, v in enumerate(variables, start=1) if v.get("causality") == "input"}
    for unknown in ms.find("Outputs") or []:      # direct feedthrough from inputs only, never a self-loop
        assert set((unknown.get("dependencies") or "").split()) <= inputs, unknown.attrib
    assert {c.get("name") for c in root.find("LogCategories")} == DECLARED_CATEGORIES
    de = root.find("DefaultExperiment").attrib
    assert {"startTime", "stopTime", "stepSize"} <= set(de)
    inputs = [v for v in variables if v.get("causality") == "input"]
    assert all(v.get("initial") is None and v[0].get("start") is not None for v in inputs)
    units = {u.get("name") for u in root.find("UnitDefinitions") or []}
    assert {v[0].get("unit") for v in variables if v[0].get("unit")} <= units


def test_documentation_lists_every_variable_with_its_unit(unzipped: Path, model: str) -> None:
    doc = (unzipped / "documentation" / "index.html").read_text()
    md = read_model_description(str(unzipped))
    for v in md.modelVariables:
        row = re.search(r'<tr id="var-' + re.escape(v.name) + r'">(.*?)</tr>', doc)
        assert row, v.name
        if v.unit:
            assert f"<td>{v.unit}</td>" in row.group(1), (v.name, v.unit)
    fragment = ROOT / "fmus" / model / "description.html"
    if fragment.exists():
        first_line = next(line for line in fragment.read_text().splitlines() if line.strip())
        assert first_line in doc


_GLOBAL_LOAD_SCRIPT = """
import ctypes, sys, json
from pathlib import Path
sys.path.insert(0, {tests!r})
from fmi_support import Instance
others = {others!r}
for so in others:                      # loaded first and globally: their fmi2* would win a global lookup
    ctypes.CDLL(so, mode=ctypes.RTLD_GLOBAL)
foreign = []
for d in {other_dirs!r}:               # live instances of the other FMUs
    i = Instance(Path(d), name="other", logging_on=False)
    i.init()
    foreign.append(i)
inst = Instance(Path({unzipped!r}), name="me", logging_on=False)
inst.init()
out = []
h = float(inst.md.defaultExperiment.stepSize)
vr_out = [v.valueReference for v in inst.md.modelVariables if v.causality == "output" and v.type == "Real"]
for k in range(50):
    for f in foreign:
        f.fmu.doStep(k * h, h)
    inst.fmu.doStep(k * h, h)
    out.append(inst.fmu.getReal(vr_out))
refused = []                           # another FMU's component handed to this FMU's functions
for f in foreign:
    try:
        inst.fmu.fmi2DoStep(f.fmu.component, 50 * h, h, 1)
        refused.append(0)
    except Exception as e:
        refused.append(getattr(e, "status", -1))
print(json.dumps({{"out": out, "refused": refused}}))
"""


def test_fmus_loaded_together_with_global_symbols_do_not_interfere(unzipped: Path, model: str) -> None:
    """Reference-FMUs#215: two FMUs in one process, loaded RTLD_GLOBAL, must not run each other's code."""
    import json
    import subprocess
    others = [m for m in MODELS if m != model]
    if not others:
        pytest.skip("only one FMU")
    other_dirs = [str(extract(fmu_path(m), unzipped.parent / f"other-{m}")) for m in others]
    other_sos = [str(Path(d) / "binaries" / "linux64" / f"{m}.so") for d, m in zip(other_dirs, others)]

    def run(with_others: bool) -> list:
        script = _GLOBAL_LOAD_SCRIPT.format(tests=str(ROOT / "tests"), others=other_sos if with_others else [],
                                            other_dirs=other_dirs if with_others else [], unzipped=str(unzipped))
        res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr
        return json.loads(res.stdout)

    together, alone = run(True), run(False)
    assert together["out"] == alone["out"]
    assert together["refused"] == [3] * len(others)  # fmi2Error, and nothing ran
