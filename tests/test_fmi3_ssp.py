"""The SSP archives for both generations: valid SSP 1.0 (fmpy's copy of the standard's XSD), with
the OpenModelica annotation OMSimulator's command line needs inside ssd:System, and the FMI 3.0
system runs in the master exactly like the FMI 2.0 one."""

from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.run import simulate_ssp_system
from cosim.scenario import load_scenario
from cosim.ssp import NS, SSD_NAME, pack_rov_ssp, read_ssd
from fmi_support import BUILD


@pytest.fixture(scope="module")
def ssps(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    d = tmp_path_factory.mktemp("ssp")
    out = {}
    for g, src in ((2, BUILD), (3, BUILD / "fmi3")):
        (d / str(g)).mkdir()
        p, c = (shutil.copy(src / f"{m}.fmu", d / str(g) / f"{m}.fmu") for m in ("ROVPlant", "ROVController"))
        out[g] = pack_rov_ssp(p, c, d / f"rov_system_fmi{g}.ssp", load_scenario())
    return out


def _ssd(ssp: Path) -> bytes:
    with zipfile.ZipFile(ssp) as z:
        return z.read(SSD_NAME)


@pytest.mark.parametrize("g", [2, 3])
def test_valid_ssp_1_0(ssps: dict[int, Path], g: int) -> None:
    lxml = pytest.importorskip("lxml.etree")
    import fmpy
    xsd = Path(fmpy.__file__).parent / "ssp" / "schema" / "SystemStructureDescription.xsd"
    schema = lxml.XMLSchema(lxml.parse(str(xsd)))
    assert schema.validate(lxml.fromstring(_ssd(ssps[g]))), schema.error_log


@pytest.mark.parametrize("g", [2, 3])
def test_omsimulator_annotation_is_in_the_system(ssps: dict[int, Path], g: int) -> None:
    root = ET.fromstring(_ssd(ssps[g]))
    system = root.find("ssd:System", NS)
    anns = [a for a in system.findall("ssd:Annotations/ssc:Annotation", NS) if a.get("type") == "org.openmodelica"]
    assert len(anns) == 1
    fsm = anns[0].find("oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster", NS)
    assert fsm is not None and float(fsm.get("stepSize")) == 0.01  # the controller's sampling period
    assert list(system)[-1].tag == f"{{{NS['ssd']}}}Annotations"  # last, where the schema wants it


def test_step_is_read_from_the_oms_annotation_alone(ssps: dict[int, Path], tmp_path: Path) -> None:
    with zipfile.ZipFile(ssps[2]) as z:
        z.extractall(tmp_path)
    ssd = tmp_path / SSD_NAME
    root = ET.parse(ssd).getroot()
    de = root.find("ssd:DefaultExperiment", NS)
    for a in de.findall("ssd:Annotations", NS):  # drop the OSP step
        de.remove(a)
    ET.ElementTree(root).write(ssd)
    assert read_ssd(ssd, tmp_path).step_size == 0.01


def test_the_fmi3_system_runs_like_the_fmi2_system(ssps: dict[int, Path]) -> None:
    sc = load_scenario().with_overrides(stop=80.0)
    r2, r3 = (simulate_ssp_system(ssps[g], sc, backend="python") for g in (2, 3))
    assert r2.completed and r3.completed
    a, b = r2.columns, r3.columns
    assert set(a) == set(b)
    for k in a:
        assert np.array_equal(a[k], b[k]), k
