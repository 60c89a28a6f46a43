"""SSP 1.0 archives: what pack_rov_ssp writes (layout, typed connectors, bindings, OSP step) reads
back as the same system, inline or with .ssv files; a description that does not match the FMUs is
rejected with a message naming the connection."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from cosim.errors import SystemDescriptionError
from cosim.fmu import FMUComponent
from cosim.master import Master
from cosim.scenario import load_scenario
from cosim.ssp import NS, PARAMETER_SET, open_ssp, pack_rov_ssp, read_ssp, rov_parameters
from cosim.system import ROV_CONNECTIONS, VELOCITY_CONNECTIONS

ROOT = Path(__file__).resolve().parents[1]
PLANT, CTRL = ROOT / "build" / "ROVPlant.fmu", ROOT / "build" / "ROVController.fmu"
pytestmark = pytest.mark.skipif(not (PLANT.is_file() and CTRL.is_file()), reason="FMUs not built (fmus/build.py)")


@pytest.mark.parametrize("external", [False, True])
def test_round_trip(tmp_path: Path, external: bool) -> None:
    sc = load_scenario()
    path = pack_rov_ssp(PLANT, CTRL, tmp_path / "rov_system.ssp", sc, step=0.01, external_ssv=external)
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        ssd = ET.fromstring(z.read("SystemStructure.ssd"))
    assert {"SystemStructure.ssd", "resources/ROVPlant.fmu", "resources/ROVController.fmu"} <= names
    assert (("resources/plant.ssv" in names) and ("resources/controller.ssv" in names)) == external
    assert ssd.get("version") == "1.0"
    fs = ssd.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
    assert fs is not None and float(fs.get("baseStepSize")) == 0.01
    # connectors are typed with the FMU's types
    kinds = {(c.get("name"), c.get("kind")): [e.tag.split("}")[1] for e in c]
             for c in ssd.iter(f"{{{NS['ssd']}}}Connector")}
    assert kinds[("x", "output")] == ["Real"] and kinds[("T1", "input")] == ["Real"]
    assert kinds[("fault_detected", "output")] == ["Boolean"] and kinds[("fault_thruster", "output")] == ["Integer"]

    spec = read_ssp(path)
    assert [c.name for c in spec.components] == ["plant", "controller"]
    assert spec.connections == ROV_CONNECTIONS + VELOCITY_CONNECTIONS  # both FMUs have velocity aiding
    assert spec.step_size == 0.01 and spec.start_time == 0.0 and spec.stop_time == 150.0
    want = rov_parameters(sc, PLANT)
    assert spec.component("plant").parameters == want["plant"]
    assert spec.component("controller").parameters == want["controller"]
    assert spec.component("plant").parameters["p1"] == 3300.0
    assert isinstance(spec.component("plant").parameters["fault_thruster"], int)


def test_every_binding_belongs_to_one_named_parameter_set(tmp_path: Path) -> None:
    path = pack_rov_ssp(PLANT, CTRL, tmp_path / "s.ssp", load_scenario())
    with zipfile.ZipFile(path) as z:
        ssd = ET.fromstring(z.read("SystemStructure.ssd"))
    sets = {ps.get("name") for ps in ssd.iter(f"{{{NS['ssv']}}}ParameterSet")}
    assert sets == {PARAMETER_SET}


def _rewrite_ssd(src: Path, dst: Path, old: str, new: str) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "SystemStructure.ssd":
                text = data.decode()
                assert old in text
                data = text.replace(old, new).encode()
            zout.writestr(item, data)


def test_description_not_matching_the_fmu_is_rejected(tmp_path: Path) -> None:
    good = pack_rov_ssp(PLANT, CTRL, tmp_path / "good.ssp", load_scenario())
    bad = tmp_path / "bad.ssp"
    _rewrite_ssd(good, bad, 'endElement="controller" endConnector="phi"', 'endElement="controller" endConnector="psi"')
    with open_ssp(bad) as spec, FMUComponent(spec.component("plant").source, "plant") as p, \
            FMUComponent(spec.component("controller").source, "controller") as c:
        with pytest.raises(SystemDescriptionError, match=r"plant.phi_meas -> controller.psi: controller has no variable 'psi'"):
            Master([c, p], spec.connections)
    r = subprocess.run([sys.executable, "-m", "cosim", "run", "--ssp", str(bad), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "controller has no variable 'psi'" in lines[0]


def test_archive_problems_are_named(tmp_path: Path) -> None:
    junk = tmp_path / "junk.ssp"
    junk.write_bytes(b"nope")
    with pytest.raises(SystemDescriptionError, match="not a zip archive"):
        read_ssp(junk)
    empty = tmp_path / "empty.ssp"
    with zipfile.ZipFile(empty, "w") as z:
        z.writestr("readme.txt", "no ssd here")
    with pytest.raises(SystemDescriptionError, match="no SystemStructure.ssd at the archive root"):
        read_ssp(empty)
    good = pack_rov_ssp(PLANT, CTRL, tmp_path / "good.ssp", load_scenario())
    missing = tmp_path / "missing.ssp"
    _rewrite_ssd(good, missing, 'source="resources/ROVPlant.fmu"', 'source="resources/Other.fmu"')
    with pytest.raises(SystemDescriptionError, match="resources/Other.fmu is not in the archive"):
        read_ssp(missing)


def test_component_source_as_a_file_uri(tmp_path: Path) -> None:
    good = pack_rov_ssp(PLANT, CTRL, tmp_path / "good.ssp", load_scenario())
    where = tmp_path / "my fmus"
    where.mkdir()
    plant = where / "ROVPlant.fmu"
    plant.write_bytes(PLANT.read_bytes())
    for uri in (plant.as_uri(), "file://localhost" + plant.as_uri()[len("file://"):]):
        assert "%20" in uri
        out = tmp_path / "uri.ssp"
        _rewrite_ssd(good, out, 'source="resources/ROVPlant.fmu"', f'source="{uri}"')
        assert read_ssp(out).component("plant").source == plant, uri
