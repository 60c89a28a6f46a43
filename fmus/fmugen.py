"""Generators: from one ModelSpec to modelDescription.xml, the C variable table and the HTML docs.

Both the XML and the C table come from the same ModelSpec, so value references, types, causalities
and the GUID cannot drift apart.
"""

from __future__ import annotations

import html
import xml.etree.ElementTree as ET
from pathlib import Path

from fmuspec import ModelSpec, Variable

#: The shared layer's log categories (fmus/common/fmu_layer.c declares the same, in this order).
LOG_CATEGORIES = [
    ("logEvents", "Instantiation, resources, fault and other model events"),
    ("logStatusWarning", "Warnings (e.g. an unusable resource URI)"),
    ("logStatusError", "Errors: refused calls and arguments, model failures (always reported)"),
    ("logStatusFatal", "Fatal errors (always reported)"),
    ("logAll", "Everything above plus a trace of every fmi2 call"),
]

#: SI base-unit exponents of the units the specs use (FMI 2.0 BaseUnit attributes).
BASE_UNITS: dict[str, dict[str, int]] = {
    "m": {"m": 1},
    "s": {"s": 1},
    "kg": {"kg": 1},
    "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "kg/m": {"kg": 1, "m": -1},
    "N/m": {"kg": 1, "s": -2},
    "kg.m": {"kg": 1, "m": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "1/s": {"s": -1},
    "N.s": {"kg": 1, "m": 1, "s": -1},
    "m2/s5": {"m": 2, "s": -5},
    "rad2/s5": {"rad": 2, "s": -5},
    "1": {},
}

_C_TYPE = {"Real": "double", "Integer": "int", "Boolean": "int"}
_C_ENUM = {
    "type": {"Real": "FMU_REAL", "Integer": "FMU_INTEGER", "Boolean": "FMU_BOOLEAN"},
    "causality": {"parameter": "FMU_CAUS_PARAMETER", "calculatedParameter": "FMU_CAUS_CALCULATED_PARAMETER",
                  "input": "FMU_CAUS_INPUT", "output": "FMU_CAUS_OUTPUT", "local": "FMU_CAUS_LOCAL"},
    "variability": {"constant": "FMU_VAR_CONSTANT", "fixed": "FMU_VAR_FIXED", "tunable": "FMU_VAR_TUNABLE",
                    "discrete": "FMU_VAR_DISCRETE", "continuous": "FMU_VAR_CONTINUOUS"},
    "initial": {None: "FMU_INIT_NONE", "exact": "FMU_INIT_EXACT", "approx": "FMU_INIT_APPROX",
                "calculated": "FMU_INIT_CALCULATED"},
}


def _fmt(value: float | int | bool) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    return repr(float(value))  # shortest string that round-trips


def _c_literal(v: Variable) -> str:
    if v.type == "Real":
        s = repr(float(v.start))
        return s if any(ch in s for ch in ".eEn") else s + ".0"
    if v.type == "Boolean":
        return "1" if v.start else "0"
    return str(int(v.start))


def _unit_and_log_elements(root: ET.Element, units: list[str], generation: str) -> None:
    """UnitDefinitions (with SI base units) and LogCategories, the same in both generations but for
    the function prefix the categories' descriptions name."""
    if units:
        ud = ET.SubElement(root, "UnitDefinitions")
        for u in units:
            ue = ET.SubElement(ud, "Unit", {"name": u})
            base = BASE_UNITS.get(u)
            if base is not None:
                ET.SubElement(ue, "BaseUnit", {k: str(e) for k, e in base.items()})
    lc = ET.SubElement(root, "LogCategories")
    for name, desc in LOG_CATEGORIES:
        ET.SubElement(lc, "Category", {"name": name, "description": desc.replace("fmi2", generation)})


def _units(spec: ModelSpec) -> list[str]:
    return sorted({v.unit for v in spec.variables if v.unit})


# -------------------------------------------------------------------------------------------------
# modelDescription.xml
# -------------------------------------------------------------------------------------------------

def model_description(spec: ModelSpec, source_files: list[str]) -> str:
    """FMI 2.0 modelDescription.xml; source_files are the .c files shipped in sources/."""
    guid = spec.guid()
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0",
        "modelName": spec.model_name,
        "guid": guid,
        "description": spec.description,
        "author": spec.author,
        "version": spec.version,
        "copyright": spec.copyright,
        "license": spec.license,
        "generationTool": "rov-ftc-fmu fmus/build.py",
        "variableNamingConvention": "flat",
        "numberOfEventIndicators": str(spec.number_of_event_indicators),
    })

    def add_sources(parent: ET.Element) -> None:
        sf = ET.SubElement(parent, "SourceFiles")
        for name in source_files:
            ET.SubElement(sf, "File", {"name": name})

    def interface(tag: str, section: dict, own: dict[str, str]) -> None:
        """ModelExchange / CoSimulation element: the attributes both share, the interface's own ones."""
        el = ET.SubElement(root, tag, {
            "modelIdentifier": spec.model_identifier,
            "needsExecutionTool": "false",
            **own,
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canNotUseMemoryManagementFunctions": "false",
            "canGetAndSetFMUstate": _fmt(bool(section.get("canGetAndSetFMUstate", True))),
            "canSerializeFMUstate": _fmt(bool(section.get("canSerializeFMUstate", True))),
            "providesDirectionalDerivative": "false",
        })
        add_sources(el)

    if spec.model_exchange is not None:
        interface("ModelExchange", spec.model_exchange, {"completedIntegratorStepNotNeeded": "true"})
    if spec.cosimulation is not None:
        cs = spec.cosimulation
        interface("CoSimulation", cs, {
            "canHandleVariableCommunicationStepSize": _fmt(bool(cs.get("canHandleVariableCommunicationStepSize", True))),
            "canInterpolateInputs": "false",
            "maxOutputDerivativeOrder": "0",
            "canRunAsynchronuously": "false",
        })

    _unit_and_log_elements(root, _units(spec), "fmi2")

    de = spec.default_experiment
    ET.SubElement(root, "DefaultExperiment", {k: _fmt(de[k]) for k in
                                              ("startTime", "stopTime", "tolerance", "stepSize") if k in de})

    mv = ET.SubElement(root, "ModelVariables")
    for v in spec.variables:
        attrs = {"name": v.name, "valueReference": str(v.vr)}
        if v.description:
            attrs["description"] = v.description
        attrs["causality"] = v.causality
        attrs["variability"] = v.variability
        if v.initial is not None:
            attrs["initial"] = v.initial
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        tattrs: dict[str, str] = {}
        if v.start is not None:
            tattrs["start"] = _fmt(v.start)
        if v.unit:
            tattrs["unit"] = v.unit
        if v.min is not None:
            tattrs["min"] = _fmt(v.min)
        if v.max is not None:
            tattrs["max"] = _fmt(v.max)
        if v.derivative_of is not None:
            tattrs["derivative"] = str(spec.index(v.derivative_of))
        ET.SubElement(sv, v.type, tattrs)

    ms = ET.SubElement(root, "ModelStructure")

    def deps(names: list[str]) -> str:
        return " ".join(str(i) for i in sorted(spec.index(n) for n in names))

    outputs = [v for v in spec.variables if v.causality == "output"]
    if outputs:
        oe = ET.SubElement(ms, "Outputs")
        for v in outputs:
            ET.SubElement(oe, "Unknown", {"index": str(spec.index(v.name)), "dependencies": deps(v.depends or [])})
    ders = [spec.var(f"der({s})") for s in spec.states]
    if ders:
        de_el = ET.SubElement(ms, "Derivatives")
        for v in ders:
            ET.SubElement(de_el, "Unknown", {"index": str(spec.index(v.name)), "dependencies": deps(v.depends or [])})
    initial_unknowns = _initial_unknowns(spec)
    if initial_unknowns:
        iu = ET.SubElement(ms, "InitialUnknowns")
        for v in initial_unknowns:
            ET.SubElement(iu, "Unknown", {"index": str(spec.index(v.name)),
                                          "dependencies": deps(_initial_deps(spec, v))})

    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


#: FMI 3.0 names of the spec's types (Integer variables are 32-bit in the C table).
FMI3_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


def time_vr(spec: ModelSpec) -> int:
    """Value reference of FMI 3.0's independent variable `time`: 0 unless a spec variable has it."""
    used = {v.vr for v in spec.variables}
    return 0 if 0 not in used else max(used) + 1


def model_description_fmi3(spec: ModelSpec) -> str:
    """FMI 3.0 modelDescription.xml from the same spec (and GUID, as instantiationToken)."""
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0",
        "modelName": spec.model_name,
        "instantiationToken": spec.guid(),
        "description": spec.description,
        "author": spec.author,
        "version": spec.version,
        "copyright": spec.copyright,
        "license": spec.license,
        "generationTool": "rov-ftc-fmu fmus/build.py",
        "variableNamingConvention": "flat",
    })

    def interface(tag: str, section: dict, own: dict[str, str]) -> None:
        ET.SubElement(root, tag, {
            "modelIdentifier": spec.model_identifier,
            "needsExecutionTool": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canGetAndSetFMUState": _fmt(bool(section.get("canGetAndSetFMUstate", True))),
            "canSerializeFMUState": _fmt(bool(section.get("canSerializeFMUstate", True))),
            "providesDirectionalDerivatives": "false",
            "providesAdjointDerivatives": "false",
            "providesPerElementDependencies": "false",
            **own,
        })

    if spec.model_exchange is not None:
        interface("ModelExchange", spec.model_exchange, {"needsCompletedIntegratorStep": "false",
                                                         "providesEvaluateDiscreteStates": "false"})
    if spec.cosimulation is not None:
        cs = spec.cosimulation
        # no event mode: a fault is latched inside fmi3DoStep (the layer refuses eventModeUsed)
        interface("CoSimulation", cs, {
            "canHandleVariableCommunicationStepSize": _fmt(bool(cs.get("canHandleVariableCommunicationStepSize", True))),
            "maxOutputDerivativeOrder": "0",
            "providesIntermediateUpdate": "false",
            "mightReturnEarlyFromDoStep": "false",
            "canReturnEarlyAfterIntermediateUpdate": "false",
            "hasEventMode": "false",
            "providesEvaluateDiscreteStates": "false",
        })

    _unit_and_log_elements(root, sorted(set(_units(spec)) | {"s"}), "fmi3")  # "s": the unit of time

    de = spec.default_experiment
    ET.SubElement(root, "DefaultExperiment", {k: _fmt(de[k]) for k in
                                              ("startTime", "stopTime", "tolerance", "stepSize") if k in de})

    mv = ET.SubElement(root, "ModelVariables")
    # FMI 3.0 wants the independent variable declared; the layer answers fmi3GetFloat64 for it
    ET.SubElement(mv, "Float64", {"name": "time", "valueReference": str(time_vr(spec)),
                                  "description": "Simulation time", "causality": "independent",
                                  "variability": "continuous", "unit": "s"})
    for v in spec.variables:
        attrs = {"name": v.name, "valueReference": str(v.vr)}
        if v.description:
            attrs["description"] = v.description
        attrs["causality"] = v.causality
        attrs["variability"] = v.variability
        if v.initial is not None:
            attrs["initial"] = v.initial
        if v.start is not None:
            attrs["start"] = _fmt(v.start)
        if v.unit and v.type == "Real":
            attrs["unit"] = v.unit
        if v.min is not None:
            attrs["min"] = _fmt(v.min)
        if v.max is not None:
            attrs["max"] = _fmt(v.max)
        if v.derivative_of is not None:
            attrs["derivative"] = str(spec.var(v.derivative_of).vr)  # FMI 3.0: a value reference
        ET.SubElement(mv, FMI3_TYPE[v.type], attrs)

    ms = ET.SubElement(root, "ModelStructure")

    def unknown(tag: str, v: Variable, names: list[str]) -> None:
        ET.SubElement(ms, tag, {"valueReference": str(v.vr),
                                "dependencies": " ".join(str(spec.var(n).vr) for n in sorted(
                                    names, key=lambda n: spec.var(n).vr))})

    for v in spec.variables:
        if v.causality == "output":
            unknown("Output", v, v.depends or [])
    for st in spec.states:
        d = spec.var(f"der({st})")
        unknown("ContinuousStateDerivative", d, d.depends or [])
    for v in _initial_unknowns(spec):
        unknown("InitialUnknown", v, _initial_deps(spec, v))

    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def build_description(spec: ModelSpec, source_files: list[str]) -> str:
    """FMI 3.0 sources/buildDescription.xml: the .c files of sources/, compiled together as C99."""
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    bc = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": spec.model_identifier})
    fs = ET.SubElement(bc, "SourceFileSet", {"language": "C99"})
    for name in source_files:
        ET.SubElement(fs, "SourceFile", {"name": name})
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _initial_unknowns(spec: ModelSpec) -> list[Variable]:
    """FMI 2.0 section 2.2.8: outputs with initial approx/calculated, calculated parameters, and the
    states and derivatives with initial approx/calculated; in ModelVariables order."""
    want: set[str] = set()
    for v in spec.variables:
        if v.causality == "output" and v.initial in ("approx", "calculated"):
            want.add(v.name)
        if v.causality == "calculatedParameter":
            want.add(v.name)
    for s in spec.states:
        for v in (spec.var(s), spec.var(f"der({s})")):
            if v.initial in ("approx", "calculated"):
                want.add(v.name)
    return [v for v in spec.variables if v.name in want]


def _initial_deps(spec: ModelSpec, v: Variable) -> list[str]:
    """Declared initial_depends, else the safe superset: every input and every exact parameter."""
    if v.initial_depends is not None:
        return v.initial_depends
    return [w.name for w in spec.variables
            if w.causality == "input" or (w.causality == "parameter" and w.initial == "exact")]


# -------------------------------------------------------------------------------------------------
# C: fmu_config.h, <Model>_vars.h, <Model>_vars.c
# -------------------------------------------------------------------------------------------------

def _banner(spec: ModelSpec) -> str:
    return (f"/* GENERATED by fmus/build.py from fmus/{spec.model_identifier}/variables.toml: do not edit. */\n")


def c_config_h(spec: ModelSpec) -> str:
    mid = spec.model_identifier
    return (_banner(spec) +
            "#ifndef FMU_CONFIG_H\n#define FMU_CONFIG_H\n"
            f"#define FMU_MODEL_IDENTIFIER \"{mid}\"\n"
            f"/* the glue defines this fmu_model; prefixed so two FMUs never share a symbol */\n"
            f"#define FMU_MODEL_SYMBOL {mid}_fmu_model\n"
            f"/* FMI 3.0: value reference of the independent variable time (not in the variable table) */\n"
            f"#define FMU_TIME_VR {time_vr(spec)}u\n"
            "#endif\n")


def c_vars_h(spec: ModelSpec) -> str:
    mid = spec.model_identifier
    up = mid.upper()
    lines = [_banner(spec), f"#ifndef {up}_VARS_H", f"#define {up}_VARS_H", "",
             '#include "fmu_layer.h"', "",
             f'#define {up}_GUID "{spec.guid()}"', "",
             f"/* One member per FMI variable (Real: double, Integer and Boolean: int); the Real outputs",
             f" * first and adjacent, so that the layer's finiteness check after a step is one sum over",
             f" * one run of doubles (fmu_outputs_finite), the others in the spec's order. */",
             "typedef struct {"]
    real_out = [v for v in spec.variables if v.type == "Real" and v.causality == "output"]
    for v in real_out + [v for v in spec.variables if not (v.type == "Real" and v.causality == "output")]:
        unit = f" [{v.unit}]" if v.unit else ""
        lines.append(f"    {_C_TYPE[v.type]} {v.field}; /* vr {v.vr}: {v.name}, {v.causality}{unit} */")
    lines += [f"}} {mid}_vars;", "", f"enum {mid}_vr {{"]
    for v in spec.variables:
        lines.append(f"    {mid}_VR_{v.field} = {v.vr},")
    lines += ["};", "",
              f"#define {up}_N_VARS {len(spec.variables)}",
              f"#define {up}_N_STATES {len(spec.states)}", ""]
    if spec.states:
        lines.append(f"/* Model Exchange state order: {', '.join(spec.states)} */")
    lines += [f"extern const fmu_model_desc {mid}_desc;", "", f"#endif", ""]
    return "\n".join(lines)


def c_vars_c(spec: ModelSpec) -> str:
    mid = spec.model_identifier
    up = mid.upper()
    rows = []
    for v in sorted(spec.variables, key=lambda w: w.vr):
        has_min = "1" if v.min is not None else "0"
        has_max = "1" if v.max is not None else "0"
        vmin = repr(float(v.min)) if v.min is not None else "0.0"
        vmax = repr(float(v.max)) if v.max is not None else "0.0"
        rows.append(
            f"    {{{v.vr}u, \"{v.name}\", {_C_ENUM['type'][v.type]}, {_C_ENUM['causality'][v.causality]}, "
            f"{_C_ENUM['variability'][v.variability]}, {_C_ENUM['initial'][v.initial]}, "
            f"offsetof({mid}_vars, {v.field}), {has_min}, {has_max}, {vmin}, {vmax}}},")
    starts = [f"    p->{v.field} = {_c_literal(v)};" for v in spec.variables if v.start is not None]
    return "\n".join([
        _banner(spec),
        "#include <stddef.h>",
        "#include <string.h>",
        f'#include "{mid}_vars.h"', "",
        f"/* sorted by value reference (the layer indexes it by vr; binary search for any other numbering) */",
        f"static const fmu_var_info {mid}_var_table[{up}_N_VARS] = {{",
        *rows,
        "};", "",
        f"/* Start values of modelDescription.xml; calculated variables start at 0. */",
        f"static void {mid}_set_start(void *vars) {{",
        f"    {mid}_vars *p = ({mid}_vars *)vars;",
        "    memset(p, 0, sizeof *p);",
        *starts,
        "}", "",
        *([f"/* defined in the glue: checks a model block restored from an FMU state */",
           f"int {spec.check_state}(const void *model, char *msg, size_t msg_len);", ""]
          if spec.check_state else []),
        f"const fmu_model_desc {mid}_desc = {{",
        f'    "{mid}",',
        f"    {up}_GUID,",
        f"    {mid}_var_table,",
        f"    {up}_N_VARS,",
        f"    sizeof({mid}_vars),",
        f"    {mid}_set_start,",
        f"    {1 if spec.cosimulation is not None else 0}, /* Co-Simulation */",
        f"    {1 if spec.model_exchange is not None else 0}, /* Model Exchange */",
        f"    {up}_N_STATES,",
        f"    {spec.number_of_event_indicators},",
        f"    {spec.check_state or 'NULL'}",
        "};", ""])


# -------------------------------------------------------------------------------------------------
# documentation/index.html
# -------------------------------------------------------------------------------------------------

#: FMI 2.0 function names in the generated documentation and their FMI 3.0 counterparts.
_DOC_FMI3 = {"fmi2DoStep": "fmi3DoStep", "fmi2SetupExperiment": "fmi3EnterInitializationMode",
             "fmi2ExitInitializationMode": "fmi3ExitInitializationMode", "fmi2Reset": "fmi3Reset",
             "fmi2GetFMUstate": "fmi3GetFMUState", "fmi2SetFMUstate": "fmi3SetFMUState", "fmi2Error": "fmi3Error"}


def documentation(spec: ModelSpec, generation: int = 2) -> str:
    text = _documentation(spec, generation)
    if generation == 3:
        for old, new in _DOC_FMI3.items():
            text = text.replace(old, new)
    return text


def _documentation(spec: ModelSpec, generation: int) -> str:
    e = html.escape
    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{e(spec.model_name)}</title>",
        "<style>body{font-family:sans-serif;max-width:70em;margin:1em auto;padding:0 1em}"
        "table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:2px 6px;text-align:left}"
        "th{background:#eee}code{background:#f4f4f4}</style></head><body>",
        f"<h1>{e(spec.model_name)}</h1>",
        f"<p>{e(spec.description)}</p>",
        f"<p>FMI {generation}.0, " + ", ".join(
            k for k, on in (("Co-Simulation", spec.cosimulation is not None),
                            ("Model Exchange", spec.model_exchange is not None)) if on) +
        f". {'instantiationToken' if generation == 3 else 'GUID'} <code>{e(spec.guid())}</code>, version {e(spec.version)}, license {e(spec.license)}.</p>",
    ]
    de = spec.default_experiment
    parts.append("<p>Default experiment: " + ", ".join(f"{k} = {_fmt(v)}" for k, v in de.items()) + ".</p>")
    if spec.states:
        parts.append("<p>Model Exchange continuous states (in order): " +
                     ", ".join(f"<code>{e(s)}</code>" for s in spec.states) + ".</p>")
    fragment = spec.dir / "description.html"
    if fragment.exists():
        parts.append('<div class="model-description">')
        parts.append(fragment.read_text(encoding="utf-8"))
        parts.append("</div>")
    groups = [("Inputs", "input"), ("Outputs", "output"), ("Parameters", "parameter"),
              ("Calculated parameters", "calculatedParameter"), ("Local variables", "local")]
    for title, caus in groups:
        vs = [v for v in spec.variables if v.causality == caus]
        if not vs:
            continue
        parts.append(f"<h2>{title}</h2><table><tr><th>name</th><th>vr</th><th>type</th><th>variability</th>"
                     "<th>start</th><th>unit</th><th>range</th><th>description</th></tr>")
        for v in vs:
            rng = ""
            if v.min is not None or v.max is not None:
                rng = f"[{_fmt(v.min) if v.min is not None else '-inf'}, {_fmt(v.max) if v.max is not None else 'inf'}]"
            parts.append(
                f'<tr id="var-{e(v.name)}"><td><code>{e(v.name)}</code></td>'
                f"<td>{v.vr}</td><td>{v.type}</td><td>{v.variability}</td>"
                f"<td>{e(_fmt(v.start)) if v.start is not None else ''}</td><td>{e(v.unit or '')}</td>"
                f"<td>{e(rng)}</td><td>{e(v.description)}</td></tr>")
        parts.append("</table>")
    parts.append("<h2>FMI behaviour (shared layer)</h2><ul>")
    behaviour = [
        "Co-Simulation: inputs are held constant over a communication step; <code>fmi2DoStep</code> needs "
        "<code>h &gt; 0</code> and a <code>currentCommunicationPoint</code> equal to the FMU time within a "
        "relative tolerance of 1e-9 (accumulated rounding such as 0.30000000000000004 is fine; a skipped or "
        "repeated step is refused). A stop time given to <code>fmi2SetupExperiment</code> is enforced.",
        "Every refused call (wrong state, bad argument, unknown value reference, wrong type, a variable that "
        "cannot be set now, NaN/Inf, a value outside min/max) returns <code>fmi2Error</code> with the reason "
        "logged and changes nothing. Invalid parameters at <code>fmi2ExitInitializationMode</code> or a "
        "failing step move the instance to the Error state; <code>fmi2Reset</code> or "
        "<code>fmi2SetFMUstate</code> recover it. Outputs are never returned non-finite.",
        "FMU state: <code>fmi2GetFMUstate</code>/<code>fmi2SetFMUstate</code> are deep copies; serialized "
        "states are plain bytes with a versioned, checksummed header, restorable in another process.",
        "Errors are always reported through the logger; other messages only when debug logging enables their "
        "category.",
    ]
    parts += [f"<li>{b}</li>" for b in behaviour] + ["</ul>"]
    parts.append("<h2>Log categories</h2><ul>")
    for name, desc in LOG_CATEGORIES:
        parts.append(f"<li><code>{name}</code>: {e(desc)}</li>")
    parts.append("</ul>")
    parts.append("</body></html>\n")
    return "\n".join(parts)


def markdown_interface(spec: ModelSpec) -> str:
    """The interface as Markdown tables (for README.md): inputs, outputs, parameters."""
    lines = [f"### {spec.model_identifier}", "", spec.description + ".", ""]
    for title, caus in (("Inputs", "input"), ("Outputs", "output"), ("Parameters", "parameter")):
        vs = [v for v in spec.variables if v.causality == caus]
        if not vs:
            continue
        lines += [f"**{title}**", "", "| name | type | unit | start | description |", "|---|---|---|---|---|"]
        for v in vs:
            start = _fmt(v.start) if v.start is not None else ""
            if caus == "parameter" and v.variability == "tunable":
                start += " (tunable)"
            desc = v.description.replace("|", "\\|")
            lines.append(f"| `{v.name}` | {v.type} | {v.unit or ''} | {start} | {desc} |")
        lines.append("")
    return "\n".join(lines)


def write_if_changed(path: Path, text: str) -> bool:
    """Write text unless the file already holds it (keeps mtimes stable for incremental builds)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists() and path.read_text(encoding="utf-8") == text:
        return False
    path.write_text(text, encoding="utf-8")
    return True
