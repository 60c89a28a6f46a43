"""ROVPlant.fmu specifics of the generated interface: the spec refuses what FMI 2.0 forbids, the
GUID follows every interface change, the plant's ModelStructure states its real feedthrough.
(Package-level checks for every FMU: test_fmi_package.py.)"""

from __future__ import annotations

import math
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest
from fmpy import simulate_fmu

from fmi_support import ROOT, fmu_path

sys.path.insert(0, str(ROOT / "fmus"))
import fmuspec  # noqa: E402

MODEL = "ROVPlant"
SPEC = ROOT / "fmus" / MODEL / "variables.toml"


@pytest.fixture(scope="module")
def fmu() -> Path:
    return fmu_path(MODEL)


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
    # positions and velocities have no direct feedthrough from the thrust inputs (listing the state
    # itself would be a self-loop for CS importers such as OMSimulator)
    for s in ("x", "y", "phi", "x_dot", "y_dot", "phi_dot"):
        assert outputs[s] == []
    for j in range(1, 5):
        assert [name_of[i] for i in outputs[f"T{j}_actual"]] == [f"T{j}"]
    assert outputs["fault_active"] == []
    cats = {c.get("name") for c in root.find("LogCategories")}
    assert cats == {"logEvents", "logStatusWarning", "logStatusError", "logStatusFatal", "logAll"}
    de = root.find("DefaultExperiment").attrib
    assert {"startTime", "stopTime", "stepSize"} <= set(de)
    inputs = [v for v in variables if v.get("causality") == "input"]
    assert inputs and all(v.get("initial") is None and v[0].get("start") == "0.0" for v in inputs)


@pytest.mark.parametrize("patch, complaint, reason", [
    ('name = "T1"\ntype = "Real"\ncausality = "input"\nvariability = "continuous"\n',
     'name = "T1"\ntype = "Real"\ncausality = "input"\nvariability = "continuous"\ninitial = "exact"\n',
     r"\(T1\): initial=exact not allowed"),
    ('name = "x"\ntype = "Real"\ncausality = "output"\nvariability = "continuous"\ninitial = "calculated"\n',
     'name = "x"\ntype = "Real"\ncausality = "output"\nvariability = "continuous"\ninitial = "calculated"\nstart = 0.0\n',
     r"\(x\): initial=calculated must not have a start value"),
    ('name = "fault_active"\ntype = "Boolean"\ncausality = "output"\nvariability = "discrete"\n',
     'name = "fault_active"\ntype = "Boolean"\ncausality = "output"\nvariability = "continuous"\n',
     r"\(fault_active\): only Real variables can be continuous"),
    ('depends = ["T1"]', 'depends = ["p1"]', "depends on 'p1', which is neither an input nor a state"),
    ('name = "T2"\n', 'name = "T1"\n', r"\(T1\): duplicate name"),
])
def test_spec_errors_are_refused(tmp_path: Path, patch: str, complaint: str, reason: str) -> None:
    text = SPEC.read_text()
    assert patch in text
    d = tmp_path / MODEL
    d.mkdir()
    (d / "variables.toml").write_text(text.replace(patch, complaint, 1))
    with pytest.raises(fmuspec.SpecError, match=reason):   # refused for this reason, not another
        fmuspec.load_spec(d / "variables.toml")


def test_default_experiment_runs_with_fmpy(fmu: Path) -> None:
    res = simulate_fmu(str(fmu), stop_time=1.0)  # default step size from the XML
    assert res["time"][-1] == pytest.approx(1.0) and all(math.isfinite(v) for v in res["x"])


def test_committed_interface_tables_are_current() -> None:
    """fmus/INTERFACE.md (the README's interface tables) is regenerated, not edited by hand."""
    sys.path.insert(0, str(ROOT / "fmus"))
    import fmugen
    text = (ROOT / "fmus" / "INTERFACE.md").read_text()
    want = fmugen.markdown_interface(fmuspec.load_spec(SPEC))
    assert want in text, "stale: run `.venv/bin/python fmus/build.py --out build --interface-md fmus/INTERFACE.md`"
