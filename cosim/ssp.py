"""SSP 1.0 system description: write ``rov_system.ssp`` and read any SSP 1.0 archive back.

The archive holds ``SystemStructure.ssd`` at its root and the FMUs under ``resources/``. The SSD has
typed connectors (``ssc:Real``/``ssc:Integer``/``ssc:Boolean``) for every connected variable, the
outputs worth observing and every bound parameter; inline ``ParameterBindings`` (an
``ssv:ParameterSet`` per component; ``external_ssv=True`` writes ``resources/<component>.ssv``
files instead); the connection list; a ``DefaultExperiment`` with the OSP annotation
``osp:FixedStepAlgorithm baseStepSize`` that libcosim reads as its step size; and, in ``ssd:System``
(the standard's extension point, SSP 1.0 section 2.1), the OpenModelica annotation
``oms:SimulationInformation/oms:FixedStepMaster stepSize``: the OMSimulator command line picks the
system type from it ("Unable to add System" without it).  FMI 3.0 FMUs go in the same way
(Float64/Int32 variables are ssc:Real/ssc:Integer connectors).

Importer notes: fmpy's ``simulate_ssp`` ignores the parameter bindings (pass them as its
``parameter_set``, see :func:`fmpy_parameter_set`) and sets every connector to 0.0 before the first
step, so unconnected *inputs* are deliberately not declared as connectors (the set point inputs
keep their FMU start values there; libcosim and this package apply the bound values).
"""

from __future__ import annotations

import math
import shutil
import tempfile
import urllib.parse
import urllib.request
import xml.etree.ElementTree as ET
import zipfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

from fmpy.model_description import read_model_description

from .errors import SystemDescriptionError
from .scenario import Scenario
from .system import CONTROLLER, PLANT, ComponentSpec, Connection, SystemSpec, rov_connections

__all__ = ["write_ssp", "read_ssp", "open_ssp", "pack_rov_ssp", "fmpy_parameter_set", "check_connectors", "SSD_NAME",
           "NS"]

SSD_NAME = "SystemStructure.ssd"
NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
}
OSP_ANNOTATION = "com.opensimulationplatform"
OMS_ANNOTATION = "org.openmodelica"
PARAMETER_SET = "initialValues"
for _p, _u in NS.items():
    ET.register_namespace(_p, _u)

# Outputs declared as connectors although nothing is connected to them: what the figures need.
OBSERVED = {
    PLANT: ["x", "y", "phi", "x_dot", "y_dot", "phi_dot", "T1_actual", "T2_actual", "T3_actual", "T4_actual"],
    CONTROLLER: ["xi1", "xi2", "xi3", "s1", "s2", "s3", "fault_detected", "fault_thruster", "t_detect",
                 "t_isolate", "fault_estimate"],
}


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _fmt(v: float | int | bool, kind: str) -> str:
    if kind == "Boolean":
        return "true" if v else "false"
    if kind == "Integer":
        return str(int(v))
    return repr(float(v))


#: SSP 1.0 connector/parameter types of the FMI 2.0 and 3.0 variable types we use.
_SSC_KIND = {"Enumeration": "Integer", "Float64": "Real", "Int32": "Integer"}


@dataclass
class _Var:
    kind: str
    causality: str
    unit: str | None


def _interface(fmu: Path) -> dict[str, _Var]:
    md = read_model_description(str(fmu), validate=False)
    out = {}
    for v in md.modelVariables:
        if v.causality == "independent":  # FMI 3.0 time: not a connector
            continue
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None else None)
        kind = _SSC_KIND.get(v.type, v.type)
        out[v.name] = _Var(kind, v.causality, unit)
    return out


def write_ssp(spec: SystemSpec, path: str | Path, observed: dict[str, list[str]] | None = None,
              name: str = "rov_system", external_ssv: bool = False, parameter_set: str = PARAMETER_SET) -> Path:
    """Write ``spec`` as an SSP 1.0 archive; the FMUs are copied into ``resources/``.

    Every component's bindings carry the same ``ssv:ParameterSet`` name: libcosim and ecos group
    parameter sets by name across components and apply one of them (ecos: the one named at init).
    """
    path = Path(path)
    observed = OBSERVED if observed is None else observed
    ifaces = {c.name: _interface(c.source) for c in spec.components}
    root = ET.Element(_q("ssd", "SystemStructureDescription"), {"version": "1.0", "name": name,
                                                              "generationTool": "rov-cosim"})
    system = ET.SubElement(root, _q("ssd", "System"), {"name": name})
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    ssv_files: dict[str, bytes] = {}
    for comp in spec.components:
        iface = ifaces[comp.name]
        el = ET.SubElement(elements, _q("ssd", "Component"), {
            "name": comp.name, "type": "application/x-fmu-sharedlibrary", "source": f"resources/{comp.source.name}"})
        names: list[str] = []
        for c in spec.connections:
            if c.src == comp.name and c.src_var not in names:
                names.append(c.src_var)
            if c.dst == comp.name and c.dst_var not in names:
                names.append(c.dst_var)
        names += [n for n in observed.get(comp.name, []) if n in iface and n not in names]
        names += [n for n in comp.parameters if iface.get(n) and iface[n].causality == "parameter" and n not in names]
        conns = ET.SubElement(el, _q("ssd", "Connectors"))
        for n in names:
            if n not in iface:
                raise SystemDescriptionError(f"{comp.name}: {comp.source.name} has no variable {n!r}")
            v = iface[n]
            kind = {"input": "input", "output": "output", "parameter": "parameter"}.get(v.causality, "parameter")
            cn = ET.SubElement(conns, _q("ssd", "Connector"), {"name": n, "kind": kind})
            # no unit attribute: SSP 1.0 would need it declared in ssd:Units, and units are the FMUs' business
            ET.SubElement(cn, _q("ssc", v.kind))
        if comp.parameters:
            bindings = ET.SubElement(el, _q("ssd", "ParameterBindings"))
            pset = ET.Element(_q("ssv", "ParameterSet"), {"version": "1.0", "name": parameter_set})
            params = ET.SubElement(pset, _q("ssv", "Parameters"))
            for pname, value in comp.parameters.items():
                if pname not in iface:
                    raise SystemDescriptionError(f"{comp.name}: cannot bind {pname!r}: no such variable in {comp.source.name}")
                kind = iface[pname].kind
                p = ET.SubElement(params, _q("ssv", "Parameter"), {"name": pname})
                ET.SubElement(p, _q("ssv", kind), {"value": _fmt(value, kind)})
            if external_ssv:
                src = f"resources/{comp.name}.ssv"
                ET.SubElement(bindings, _q("ssd", "ParameterBinding"), {"source": src})
                ssv_files[src] = ET.tostring(pset, encoding="utf-8", xml_declaration=True)
            else:
                b = ET.SubElement(bindings, _q("ssd", "ParameterBinding"))
                pv = ET.SubElement(b, _q("ssd", "ParameterValues"))
                pv.append(pset)
    cx = ET.SubElement(system, _q("ssd", "Connections"))
    for c in spec.connections:
        ET.SubElement(cx, _q("ssd", "Connection"), {"startElement": c.src, "startConnector": c.src_var,
                                                    "endElement": c.dst, "endConnector": c.dst_var})
    if spec.step_size:  # last child of ssd:System, where the SSP 1.0 schema puts Annotations
        ann = ET.SubElement(ET.SubElement(system, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                            {"type": OMS_ANNOTATION})
        info = ET.SubElement(ET.SubElement(ann, _q("oms", "Annotations")), _q("oms", "SimulationInformation"))
        ET.SubElement(info, _q("oms", "FixedStepMaster"), {"description": "oms-ma", "stepSize": repr(spec.step_size)})
    de_attrs = {"startTime": repr(spec.start_time)}
    if spec.stop_time is not None:
        de_attrs["stopTime"] = repr(spec.stop_time)
    de = ET.SubElement(root, _q("ssd", "DefaultExperiment"), de_attrs)
    if spec.step_size:
        ann = ET.SubElement(ET.SubElement(de, _q("ssd", "Annotations")), _q("ssc", "Annotation"), {"type": OSP_ANNOTATION})
        alg = ET.SubElement(ann, _q("osp", "Algorithm"))
        ET.SubElement(alg, _q("osp", "FixedStepAlgorithm"), {"baseStepSize": repr(spec.step_size)})
    ET.indent(root, space="  ")
    ssd = ET.tostring(root, encoding="utf-8", xml_declaration=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(SSD_NAME, ssd)
        for comp in spec.components:
            z.write(comp.source, f"resources/{comp.source.name}")
        for name_, data in ssv_files.items():
            z.writestr(name_, data)
    tmp.replace(path)  # never leave a half-written archive where an engine could pick it up
    return path


def _value(el: ET.Element, source: str) -> tuple[str, float | int | bool]:
    for kind in ("Real", "Integer", "Boolean", "Enumeration"):
        v = el.find(f"ssv:{kind}", NS)
        if v is not None:
            text = v.get("value")
            if text is None:
                break
            if kind == "Real":
                return kind, float(text)
            if kind == "Boolean":
                return kind, text.strip().lower() in ("true", "1")
            return "Integer", int(text)
    raise SystemDescriptionError(f"{source}: parameter {el.get('name')!r} has no Real/Integer/Boolean value")


def _parameters(binding: ET.Element, base: Path, source: str) -> dict[str, float | int | bool]:
    src = binding.get("source")
    if src:
        f = base / src
        if not f.is_file():
            raise SystemDescriptionError(f"{source}: parameter binding source {src} is not in the archive")
        pset = ET.parse(f).getroot()
    else:
        pset = binding.find("ssd:ParameterValues/ssv:ParameterSet", NS)
        if pset is None:
            return {}
    prefix = binding.get("prefix") or ""
    out: dict[str, float | int | bool] = {}
    for p in pset.findall("ssv:Parameters/ssv:Parameter", NS):
        name = p.get("name") or ""
        out[name[len(prefix):] if prefix and name.startswith(prefix) else name] = _value(p, source)[1]
    return out


def _source_path(src: str, base: Path) -> Path:
    """A component's ``source``: a path relative to the archive root, taken as written (as fmpy
    does), or a ``file:`` URI (``file:/…``, ``file:///…``, ``file://localhost/…``), percent-decoded once."""
    if src.startswith("file:"):
        return Path(urllib.request.url2pathname(urllib.parse.urlparse(src).path))
    return base / src


def read_ssd(ssd_path: Path, base: Path) -> SystemSpec:
    """Parse an extracted SSD (``base`` is the archive root that ``source`` paths are relative to)."""
    source = str(ssd_path)
    try:
        root = ET.parse(ssd_path).getroot()
    except ET.ParseError as exc:
        raise SystemDescriptionError(f"{source}: not valid XML: {exc}") from None
    if root.tag != _q("ssd", "SystemStructureDescription"):
        raise SystemDescriptionError(f"{source}: not an SSP 1.0 SystemStructureDescription ({root.tag})")
    system = root.find("ssd:System", NS)
    if system is None:
        raise SystemDescriptionError(f"{source}: no ssd:System")
    comps: list[ComponentSpec] = []
    for el in system.findall("ssd:Elements/ssd:Component", NS):
        name, src = el.get("name"), el.get("source")
        if not name or not src:
            raise SystemDescriptionError(f"{source}: a component lacks name or source")
        fmu = _source_path(src, base)
        if not fmu.is_file():
            raise SystemDescriptionError(f"{source}: component {name}: {src} is not in the archive")
        params: dict[str, float | int | bool] = {}
        for b in el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            params.update(_parameters(b, base, source))
        connectors = [n for cn in el.findall("ssd:Connectors/ssd:Connector", NS) if (n := cn.get("name"))]
        comps.append(ComponentSpec(name, fmu, params, connectors))
    conns = [Connection(c.get("startElement", ""), c.get("startConnector", ""), c.get("endElement", ""),
                        c.get("endConnector", "")) for c in system.findall("ssd:Connections/ssd:Connection", NS)]
    names = {c.name for c in comps}
    for c in conns:
        if c.src not in names or c.dst not in names:
            raise SystemDescriptionError(f"{source}: connection {c} names a component that is not in the system")
    spec = SystemSpec(comps, conns)
    for ann in system.findall("ssd:Annotations/ssc:Annotation", NS):  # OMSimulator's step, if that is all
        fsm = ann.find("oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster", NS)
        if ann.get("type") == OMS_ANNOTATION and fsm is not None and fsm.get("stepSize"):
            spec.step_size = float(fsm.get("stepSize"))  # type: ignore[arg-type]
    de = root.find("ssd:DefaultExperiment", NS)
    if de is not None:
        spec.start_time = float(de.get("startTime", "0"))
        if de.get("stopTime") is not None:
            spec.stop_time = float(de.get("stopTime"))  # type: ignore[arg-type]
        for ann in de.findall("ssd:Annotations/ssc:Annotation", NS):
            if ann.get("type") == OSP_ANNOTATION:
                fs = ann.find("osp:Algorithm/osp:FixedStepAlgorithm", NS)
                if fs is not None and fs.get("baseStepSize"):
                    spec.step_size = float(fs.get("baseStepSize"))  # type: ignore[arg-type]
    return spec


def check_connectors(spec: SystemSpec, has_variable: dict[str, Callable[[str], bool]], source: str) -> None:
    """Every connector the SSD declares is a variable of its component's FMU (``has_variable`` per
    component name): an observed output that is connected to nothing (the plant's true ``x``) is
    not checked by the master's connection check, and would otherwise be missing only from the
    results."""
    for c in spec.components:
        test = has_variable.get(c.name)
        for n in c.connectors:
            if test is not None and not test(n):
                raise SystemDescriptionError(f"{source}: component {c.name}: connector {n!r} is not a variable of "
                                             f"{c.source.name}")


@contextmanager
def open_ssp(path: str | Path) -> Iterator[SystemSpec]:
    """Extract an archive to a temporary directory, yield its system, remove the directory."""
    path = Path(path)
    if not path.is_file():
        raise SystemDescriptionError(f"{path}: no such file")
    tmp = Path(tempfile.mkdtemp(prefix="rov-ssp-"))
    try:
        try:
            with zipfile.ZipFile(path) as z:
                z.extractall(tmp)
        except zipfile.BadZipFile:
            raise SystemDescriptionError(f"{path}: not a zip archive") from None
        ssd = tmp / SSD_NAME
        if not ssd.is_file():
            raise SystemDescriptionError(f"{path}: no {SSD_NAME} at the archive root")
        yield read_ssd(ssd, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def read_ssp(path: str | Path) -> SystemSpec:
    """The system of an archive; component sources point into a directory that is removed again,
    so use :func:`open_ssp` to run it. Good for inspection (components, connections, values)."""
    with open_ssp(path) as spec:
        return spec


def rov_parameters(scenario: Scenario, plant_fmu: Path) -> dict[str, dict[str, float | int | bool]]:
    md = read_model_description(str(plant_fmu), validate=False)
    starts = {v.name: v.start for v in md.modelVariables}
    nominal = {p: float(starts[p]) for p in scenario.perturbed if starts.get(p) is not None}
    missing = [p for p in scenario.perturbed if p not in nominal]
    if missing:
        raise SystemDescriptionError(f"{plant_fmu.name}: no start value for {', '.join(missing)}")
    return scenario.parameters(nominal)


def pack_rov_ssp(plant: str | Path, controller: str | Path, out: str | Path, scenario: Scenario,
                 step: float | None = None, external_ssv: bool = False) -> Path:
    """rov_system.ssp: both FMUs, the DESIGN §4 connections, the scenario's parameter values."""
    plant, controller = Path(plant), Path(controller)
    for f in (plant, controller):
        if not f.is_file():
            raise SystemDescriptionError(f"{f}: no such FMU (build it with: python fmus/build.py --out build)")
    if step is None:
        step = scenario.step
    if step is None:
        md = read_model_description(str(controller), validate=False)
        step = float(md.defaultExperiment.stepSize) if md.defaultExperiment and md.defaultExperiment.stepSize else 0.01
    params = rov_parameters(scenario, plant)
    ports = {inst: {(v.name, v.causality) for v in read_model_description(str(f), validate=False).modelVariables}
             for inst, f in ((PLANT, plant), (CONTROLLER, controller))}
    spec = SystemSpec([ComponentSpec(PLANT, plant, params[PLANT]), ComponentSpec(CONTROLLER, controller, params[CONTROLLER])],
                      rov_connections(lambda inst, var, caus: (var, caus) in ports[inst]), step_size=float(step),
                      start_time=scenario.start, stop_time=scenario.stop)
    if not math.isfinite(spec.step_size or math.nan):
        raise SystemDescriptionError("step size must be finite")
    return write_ssp(spec, out, external_ssv=external_ssv)


class _Param:
    def __init__(self, name: str, value: float | int | bool) -> None:
        self.name, self.value = name, value


class _ParamSet:
    def __init__(self, params: list[_Param]) -> None:
        self.parameters = params


def fmpy_parameter_set(spec: SystemSpec) -> _ParamSet:
    """The bound values in the shape fmpy's ``simulate_ssp(parameter_set=...)`` expects
    (``<component>.<variable>`` names), since fmpy does not read the bindings itself."""
    return _ParamSet([_Param(f"{c.name}.{k}", v) for c in spec.components for k, v in c.parameters.items()])
