"""Describe an FMI 2.0 FMU for the hardening tools: unpack it, read its modelDescription.xml and
write the C header that the fuzz harness and the C drivers are compiled against.

The harness is written against the standard FMI 2.0 API only, so everything FMU-specific it needs
(value references with type/causality/variability, GUID, log categories, capability flags, source
files) comes from here.  Usage::

    python hardening/fmu_info.py build/ROVPlant.fmu --unpack /tmp/x --header /tmp/x/fuzz_fmu_info.h
"""
from __future__ import annotations

import argparse
import logging
import math
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path

from fmpy import read_model_description

log = logging.getLogger(__name__)

_TYPE_CODE = {"Real": "R", "Integer": "I", "Enumeration": "I", "Boolean": "B", "String": "S"}
_CAUSALITY_CODE = {
    "parameter": "p", "calculatedParameter": "c", "input": "i", "output": "o", "local": "l",
    "independent": "n", "structuralParameter": "s",
}
_VARIABILITY_CODE = {"constant": "k", "fixed": "f", "tunable": "t", "discrete": "d", "continuous": "C"}


@dataclass(frozen=True)
class Var:
    name: str
    vr: int
    type: str          # Real, Integer, Boolean, String, Enumeration
    causality: str
    variability: str
    start: str | None
    initial: str | None = None
    min: float | None = None
    max: float | None = None


def _num(x: object) -> float | None:
    try:
        return None if x is None else float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None


@dataclass(frozen=True)
class FmuInfo:
    path: Path                 # the .fmu file
    unpacked: Path             # directory it was extracted to
    model_name: str
    guid: str
    cs_identifier: str | None  # modelIdentifier of CoSimulation, None if not offered
    me_identifier: str | None
    can_get_set_state: bool
    can_serialize: bool
    n_states: int
    n_event_indicators: int
    log_categories: tuple[str, ...]
    variables: tuple[Var, ...]
    source_files: tuple[str, ...]  # relative to unpacked/sources

    @property
    def identifier(self) -> str:
        ident = self.cs_identifier or self.me_identifier
        if ident is None:
            raise ValueError(f"{self.path}: neither CoSimulation nor ModelExchange declared")
        return ident

    @property
    def binary(self) -> Path:
        return self.unpacked / "binaries" / "linux64" / f"{self.identifier}.so"

    @property
    def resources_uri(self) -> str:
        return (self.unpacked / "resources").resolve().as_uri()

    def var(self, name: str) -> Var:
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(f"{self.model_name} has no variable {name!r}")

    def vars_where(self, *, type: str | None = None, causality: str | None = None,
                   variability: str | None = None) -> list[Var]:
        return [v for v in self.variables
                if (type is None or v.type == type)
                and (causality is None or v.causality == causality)
                and (variability is None or v.variability == variability)]


def describe(fmu: Path, unpack_to: Path) -> FmuInfo:
    """Extract `fmu` into `unpack_to` (replacing what is there) and read its interface."""
    fmu = Path(fmu)
    if not fmu.is_file():
        raise FileNotFoundError(f"no FMU at {fmu}")
    unpack_to.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(fmu) as z:
        z.extractall(unpack_to)
    md = read_model_description(str(unpack_to / "modelDescription.xml"), validate=False)
    cs, me = md.coSimulation, md.modelExchange
    iface = cs or me
    sources: list[str] = []
    if md.buildConfigurations:
        for sfs in md.buildConfigurations[0].sourceFileSets:
            sources += list(sfs.sourceFiles)
    elif iface is not None:
        sources = list(iface.sourceFiles)
    variables = tuple(
        Var(v.name, int(v.valueReference), v.type, v.causality or "local", v.variability or "continuous",
            None if v.start is None else str(v.start), v.initial, _num(v.min), _num(v.max))
        for v in md.modelVariables)
    return FmuInfo(
        path=fmu, unpacked=unpack_to, model_name=md.modelName, guid=md.guid,
        cs_identifier=cs.modelIdentifier if cs else None,
        me_identifier=me.modelIdentifier if me else None,
        can_get_set_state=bool(iface and iface.canGetAndSetFMUstate),
        can_serialize=bool(iface and iface.canSerializeFMUstate),
        n_states=md.numberOfContinuousStates, n_event_indicators=md.numberOfEventIndicators,
        log_categories=tuple(c.name for c in md.logCategories),
        variables=variables, source_files=tuple(sources))


def _c_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_start(v: Var) -> str:
    """Start value as a C double (0 when absent or not numeric); lets the fuzzer try near-real values."""
    if v.start is None:
        return "0.0"
    if v.type == "Boolean":
        return "1.0" if v.start.lower() in {"true", "1"} else "0.0"
    try:
        x = float(v.start)
    except ValueError:
        return "0.0"
    return repr(x) if math.isfinite(x) else "0.0"


def c_header(info: FmuInfo) -> str:
    """The FMU-specific table the harness and drivers compile against."""
    lines = [
        "/* Generated by hardening/fmu_info.py from " + info.path.name + "; do not edit. */",
        "#ifndef FUZZ_FMU_INFO_H", "#define FUZZ_FMU_INFO_H",
        f"#define FMU_MODEL_NAME {_c_str(info.model_name)}",
        f"#define FMU_IDENTIFIER {_c_str(info.identifier)}",
        f"#define FMU_GUID {_c_str(info.guid)}",
        f"#define FMU_HAS_CS {int(info.cs_identifier is not None)}",
        f"#define FMU_HAS_ME {int(info.me_identifier is not None)}",
        f"#define FMU_CAN_GET_SET_STATE {int(info.can_get_set_state)}",
        f"#define FMU_CAN_SERIALIZE {int(info.can_serialize)}",
        f"#define FMU_N_STATES {info.n_states}",
        f"#define FMU_N_EVENT_INDICATORS {info.n_event_indicators}",
        f"#define FMU_N_LOG_CATEGORIES {len(info.log_categories)}",
        f"#define FMU_N_VARS {len(info.variables)}",
        "typedef struct { unsigned vr; char type; char causality; char variability; double start;"
        " const char *name; } fz_var_info;",
        "static const char *const fz_log_categories[FMU_N_LOG_CATEGORIES + 1] = {",
        *[f"    {_c_str(c)}," for c in info.log_categories], "    0", "};",
        "static const fz_var_info fz_vars[FMU_N_VARS + 1] = {",
    ]
    for v in info.variables:
        lines.append(f"    {{{v.vr}u, '{_TYPE_CODE.get(v.type, '?')}', '{_CAUSALITY_CODE.get(v.causality, '?')}',"
                     f" '{_VARIABILITY_CODE.get(v.variability, '?')}', {_c_start(v)}, {_c_str(v.name)}}},")
    lines += ["    {0u, 0, 0, 0, 0.0, 0}", "};", "#endif", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("fmu", type=Path)
    ap.add_argument("--unpack", type=Path, required=True, help="directory to extract the FMU into")
    ap.add_argument("--header", type=Path, help="write the harness header here")
    ap.add_argument("--print", dest="what", choices=["sources", "identifier", "binary", "guid"],
                    help="print one fact (source files are printed as absolute paths, one a line)")
    args = ap.parse_args(argv)
    try:
        info = describe(args.fmu, args.unpack)
    except (OSError, zipfile.BadZipFile, ValueError) as e:
        print(f"fmu_info: {e}", file=sys.stderr)
        return 1
    if args.header:
        args.header.parent.mkdir(parents=True, exist_ok=True)
        args.header.write_text(c_header(info))
    if args.what == "sources":
        for s in info.source_files:
            print(info.unpacked / "sources" / s)
    elif args.what == "identifier":
        print(info.identifier)
    elif args.what == "binary":
        print(info.binary)
    elif args.what == "guid":
        print(info.guid)
    return 0


if __name__ == "__main__":
    sys.exit(main())
