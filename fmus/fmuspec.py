"""Variable specification of an FMU (fmus/<ModelIdentifier>/variables.toml): loading and validation.

The spec is the single source of truth for an FMU's interface; ``fmugen`` turns it into
modelDescription.xml, the C value-reference table, the GUID and the HTML documentation.
"""

from __future__ import annotations

import hashlib
import json
import re
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

#: Bump when the generated C layout or the GUID recipe changes (old FMU states become incompatible).
GENERATOR_VERSION = "2"

TYPES = ("Real", "Integer", "Boolean")
CAUSALITIES = ("parameter", "calculatedParameter", "input", "output", "local")
VARIABILITIES = ("constant", "fixed", "tunable", "discrete", "continuous")
INITIALS = ("exact", "approx", "calculated")

# FMI 2.0 section 2.2.7, the table of legal causality/variability combinations, with the allowed
# values of `initial` (first one = default; None = the attribute must not be given).
_LEGAL: dict[tuple[str, str], tuple[str | None, ...]] = {
    ("parameter", "fixed"): ("exact",),
    ("parameter", "tunable"): ("exact",),
    ("calculatedParameter", "fixed"): ("calculated", "approx"),
    ("calculatedParameter", "tunable"): ("calculated", "approx"),
    ("input", "discrete"): (None,),
    ("input", "continuous"): (None,),
    ("output", "constant"): ("exact",),
    ("output", "discrete"): ("calculated", "exact", "approx"),
    ("output", "continuous"): ("calculated", "exact", "approx"),
    ("local", "constant"): ("exact",),
    ("local", "fixed"): ("calculated", "approx"),
    ("local", "tunable"): ("calculated", "approx"),
    ("local", "discrete"): ("calculated", "exact", "approx"),
    ("local", "continuous"): ("calculated", "exact", "approx"),
}

_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\([A-Za-z_][A-Za-z0-9_]*\))?$")
_C_IDENT_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class SpecError(ValueError):
    """The variable spec is inconsistent; the message names the file and the offending entry."""


@dataclass
class Variable:
    name: str
    type: str
    causality: str
    variability: str
    vr: int
    field: str
    initial: str | None = None
    start: float | int | bool | None = None
    unit: str | None = None
    min: float | int | None = None
    max: float | int | None = None
    description: str = ""
    depends: list[str] | None = None
    initial_depends: list[str] | None = None
    derivative_of: str | None = None  # set for der(<state>)


@dataclass
class ModelSpec:
    path: Path
    model_identifier: str
    model_name: str
    description: str
    author: str
    version: str
    copyright: str
    license: str
    sources: list[str]
    headers: list[str]
    glue: str
    check_state: str | None
    cosimulation: dict[str, Any] | None
    model_exchange: dict[str, Any] | None
    states: list[str]
    number_of_event_indicators: int
    default_experiment: dict[str, float]
    variables: list[Variable] = field(default_factory=list)

    @property
    def dir(self) -> Path:
        return self.path.parent

    def var(self, name: str) -> Variable:
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(name)

    def index(self, name: str) -> int:
        """1-based position in ModelVariables (what ModelStructure refers to)."""
        for i, v in enumerate(self.variables, start=1):
            if v.name == name:
                return i
        raise KeyError(name)

    def guid(self) -> str:
        """A hash of the whole interface: any change of the spec gives a new GUID."""
        payload = {
            "generator": GENERATOR_VERSION,
            "model": {k: v for k, v in asdict(self).items() if k not in ("path", "variables")},
            "variables": [asdict(v) for v in self.variables],
        }
        digest = hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()
        return "{%s-%s-%s-%s-%s}" % (digest[0:8], digest[8:12], digest[12:16], digest[16:20], digest[20:32])


def _c_field(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", name).strip("_").replace("__", "_")


def _fail(path: Path, what: str) -> SpecError:
    return SpecError(f"{path}: {what}")


def load_spec(path: Path) -> ModelSpec:
    """Read and validate fmus/<Model>/variables.toml; raise SpecError naming the problem."""
    path = Path(path)
    with path.open("rb") as f:
        raw = tomllib.load(f)
    model = raw.get("model")
    if not isinstance(model, dict) or "modelIdentifier" not in model:
        raise _fail(path, "missing [model] table with modelIdentifier")
    mid = model["modelIdentifier"]
    if not _C_IDENT_RE.match(mid):
        raise _fail(path, f"modelIdentifier {mid!r} is not a C identifier")
    if path.parent.name != mid:
        raise _fail(path, f"modelIdentifier {mid!r} must equal the folder name {path.parent.name!r}")
    cs = raw.get("cosimulation")
    me = raw.get("modelExchange")
    if cs is None and me is None:
        raise _fail(path, "need a [cosimulation] and/or [modelExchange] table")
    states = list(me.get("states", [])) if me else []
    n_ind = int(me.get("numberOfEventIndicators", 0)) if me else 0
    if n_ind != 0:
        raise _fail(path, "event indicators are not supported by the shared layer yet (use time events)")
    de = raw.get("defaultExperiment", {})
    for key in ("startTime", "stopTime", "stepSize"):
        if key not in de:
            raise _fail(path, f"[defaultExperiment] needs {key}")
    spec = ModelSpec(
        path=path,
        model_identifier=mid,
        model_name=model.get("modelName", mid),
        description=model.get("description", ""),
        author=model.get("author", ""),
        version=model.get("version", "0.0.0"),
        copyright=model.get("copyright", ""),
        license=model.get("license", ""),
        sources=list(model.get("sources", [])),
        headers=list(model.get("headers", [])),
        glue=model.get("glue", ""),
        check_state=model.get("check_state"),
        cosimulation=dict(cs) if cs is not None else None,
        model_exchange=({k: v for k, v in me.items() if k not in ("states", "numberOfEventIndicators")}
                        if me is not None else None),
        states=states,
        number_of_event_indicators=n_ind,
        default_experiment={k: float(v) for k, v in de.items()},
    )
    if not spec.glue:
        raise _fail(path, "[model] glue = \"<file>.c\" is required")
    if spec.check_state is not None and not _C_IDENT_RE.match(spec.check_state):
        raise _fail(path, f"[model] check_state = {spec.check_state!r} is not a C function name")

    raw_vars = raw.get("variable", [])
    if not raw_vars:
        raise _fail(path, "no [[variable]] entries")
    names: set[str] = set()
    fields: set[str] = set()
    vrs: set[int] = set()
    for pos, rv in enumerate(raw_vars, start=1):
        where = f"variable #{pos} ({rv.get('name', '?')})"
        unknown = set(rv) - {"name", "type", "causality", "variability", "initial", "start", "unit", "min",
                             "max", "description", "field", "depends", "initial_depends", "vr"}
        if unknown:
            raise _fail(path, f"{where}: unknown keys {sorted(unknown)}")
        for key in ("name", "type", "causality", "variability"):
            if key not in rv:
                raise _fail(path, f"{where}: missing {key}")
        name = rv["name"]
        if not _NAME_RE.match(name):
            raise _fail(path, f"{where}: name must be a flat identifier (or der(identifier))")
        if name in names:
            raise _fail(path, f"{where}: duplicate name")
        names.add(name)
        typ, caus, var = rv["type"], rv["causality"], rv["variability"]
        if typ not in TYPES:
            raise _fail(path, f"{where}: type must be one of {TYPES}")
        if (caus, var) not in _LEGAL:
            raise _fail(path, f"{where}: causality={caus} with variability={var} is not legal in FMI 2.0")
        if var == "continuous" and typ != "Real":
            raise _fail(path, f"{where}: only Real variables can be continuous")
        allowed = _LEGAL[(caus, var)]
        initial = rv.get("initial", allowed[0])
        if initial not in allowed:
            raise _fail(path, f"{where}: initial={initial} not allowed (allowed: {allowed})")
        has_start = "start" in rv
        needs_start = caus == "input" or initial in ("exact", "approx")
        if needs_start and not has_start:
            raise _fail(path, f"{where}: needs a start value")
        if initial == "calculated" and has_start:
            raise _fail(path, f"{where}: initial=calculated must not have a start value")
        start = rv.get("start")
        if has_start:
            if typ == "Real":
                start = float(start)
            elif typ == "Integer":
                if isinstance(start, bool) or not isinstance(start, int):
                    raise _fail(path, f"{where}: Integer start must be an integer")
            elif not isinstance(start, bool):
                raise _fail(path, f"{where}: Boolean start must be true/false")
        if typ == "Boolean" and ("unit" in rv or "min" in rv or "max" in rv):
            raise _fail(path, f"{where}: Boolean has no unit/min/max")
        if typ == "Integer" and "unit" in rv:
            raise _fail(path, f"{where}: FMI 2.0 Integer has no unit")
        vmin, vmax = rv.get("min"), rv.get("max")
        if vmin is not None and vmax is not None and vmin > vmax:
            raise _fail(path, f"{where}: min > max")
        if has_start and typ != "Boolean":
            if (vmin is not None and start < vmin) or (vmax is not None and start > vmax):
                raise _fail(path, f"{where}: start outside [min, max]")
        vr = int(rv.get("vr", pos))
        if vr in vrs:
            raise _fail(path, f"{where}: value reference {vr} used twice")
        vrs.add(vr)
        fld = rv.get("field", _c_field(name))
        if not _C_IDENT_RE.match(fld) or fld in fields:
            raise _fail(path, f"{where}: C field {fld!r} invalid or duplicate")
        fields.add(fld)
        m = re.match(r"^der\((\w+)\)$", name)
        spec.variables.append(Variable(
            name=name, type=typ, causality=caus, variability=var, vr=vr, field=fld,
            initial=initial if caus != "input" else None, start=start if has_start else None,
            unit=rv.get("unit"), min=vmin, max=vmax, description=rv.get("description", ""),
            depends=list(rv["depends"]) if "depends" in rv else None,
            initial_depends=list(rv["initial_depends"]) if "initial_depends" in rv else None,
            derivative_of=m.group(1) if m else None,
        ))

    _check_structure(spec)
    return spec


def _check_structure(spec: ModelSpec) -> None:
    path = spec.path
    names = {v.name for v in spec.variables}
    for s in spec.states:
        if s not in names:
            raise _fail(path, f"state {s!r} is not a variable")
        sv = spec.var(s)
        if sv.type != "Real" or sv.variability != "continuous":
            raise _fail(path, f"state {s!r} must be a continuous Real")
        if f"der({s})" not in names:
            raise _fail(path, f"state {s!r} has no variable der({s})")
    for v in spec.variables:
        if v.derivative_of is not None and v.derivative_of not in spec.states:
            raise _fail(path, f"{v.name}: {v.derivative_of} is not listed in [modelExchange] states")
    inputs = {v.name for v in spec.variables if v.causality == "input"}
    knowns = inputs | set(spec.states)
    init_knowns = {v.name for v in spec.variables
                   if v.causality == "input" or (v.causality == "parameter") or v.initial == "exact"}
    for v in spec.variables:
        needs_deps = v.causality == "output" or v.derivative_of is not None
        if needs_deps and v.depends is None:
            raise _fail(path, f"{v.name}: outputs and derivatives need `depends` (use [] for no feedthrough)")
        for d in v.depends or []:
            if d not in knowns:
                raise _fail(path, f"{v.name}: depends on {d!r}, which is neither an input nor a state")
            # Co-Simulation importers (OMSimulator) draw an edge from every listed variable to the
            # output: a state listed for an output that is that state becomes a bogus self-loop.
            if v.causality == "output" and d not in inputs:
                raise _fail(path, f"{v.name}: an output's depends may list inputs only (direct feedthrough), "
                                  f"not the state {d!r}")
        for d in v.initial_depends or []:
            if d not in init_knowns:
                raise _fail(path, f"{v.name}: initial_depends on {d!r}, which is not known at initialization")


def find_specs(fmus_dir: Path) -> list[Path]:
    """Every fmus/<Model>/variables.toml, sorted by model name."""
    return sorted(p for p in Path(fmus_dir).glob("*/variables.toml"))
