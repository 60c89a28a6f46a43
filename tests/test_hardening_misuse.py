"""The importer trap list (shared/FMU-CHECKLIST.md) as tests, for every FMU the repository defines.

Driven by the modelDescription only (no model-specific values), through raw ctypes calls
(hardening/fmi2raw.py) so that NULL callbacks, NULL arrays, wrong GUIDs and wrong types can be
passed.  The plant-specific misuse tests live in tests/test_fmi_misuse.py; these apply the same
rules to each FMU.  With HARDENING_FMU_DIR set they run against other builds (sanitizers).
"""
from __future__ import annotations

import ctypes
import math
import os
import re
import shutil
import subprocess
import sys
import threading
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "hardening"))
import fmi2raw as F  # noqa: E402
from fmi2raw import Callbacks, Instance, Library  # noqa: E402
from fmu_info import FmuInfo  # noqa: E402
from testsupport import defined_models, private_copy  # noqa: E402

MODELS = defined_models()

CS_FUNCTIONS = """fmi2GetTypesPlatform fmi2GetVersion fmi2SetDebugLogging fmi2Instantiate fmi2FreeInstance
fmi2SetupExperiment fmi2EnterInitializationMode fmi2ExitInitializationMode fmi2Terminate fmi2Reset
fmi2GetReal fmi2GetInteger fmi2GetBoolean fmi2GetString fmi2SetReal fmi2SetInteger fmi2SetBoolean
fmi2SetString fmi2GetFMUstate fmi2SetFMUstate fmi2FreeFMUstate fmi2SerializedFMUstateSize
fmi2SerializeFMUstate fmi2DeSerializeFMUstate fmi2GetDirectionalDerivative fmi2SetRealInputDerivatives
fmi2GetRealOutputDerivatives fmi2DoStep fmi2CancelStep fmi2GetStatus fmi2GetRealStatus
fmi2GetIntegerStatus fmi2GetBooleanStatus fmi2GetStringStatus""".split()


@pytest.fixture(scope="module", params=MODELS)
def info(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> FmuInfo:
    return private_copy(request.param, tmp_path_factory.mktemp(request.param))


@pytest.fixture(scope="module")
def lib(info: FmuInfo) -> Library:
    return Library(info.binary)


@pytest.fixture(scope="module")
def step(info: FmuInfo) -> float:
    md = read_model_description(str(info.unpacked / "modelDescription.xml"), validate=False)
    return float(md.defaultExperiment.stepSize)


def new(lib: Library, info: FmuInfo, logging_on: bool = False, name: str = "inst",
        resources: str | None = None) -> tuple[Instance, Callbacks]:
    cb = Callbacks()
    inst = lib.instantiate(name, info.guid, resources, cb, logging_on=logging_on)
    assert inst is not None, cb.text()
    return inst, cb


def refused(cb: Callbacks, status: int, n_before: int, contains: str | None = None) -> None:
    """fmi2Error, and a reason in the log (from n_before on), in a declared category."""
    new_recs = cb.records[n_before:]
    assert status == F.fmi2Error, f"status {status}; log:\n{cb.text()}"
    errors = [r for r in new_recs if r.status >= F.fmi2Error]
    assert errors, f"fmi2Error without a logged reason; log:\n{cb.text()}"
    if contains is not None:
        assert any(contains in (r.message or "") for r in errors), f"no error mentions {contains!r}:\n{cb.text()}"


def values(inst: Instance, info: FmuInfo, causality: str | None = None) -> tuple[list[float], list[int], list[int]]:
    re_ = [v.vr for v in info.vars_where(type="Real", causality=causality)]
    in_ = [v.vr for v in info.vars_where(type="Integer", causality=causality)]
    bo_ = [v.vr for v in info.vars_where(type="Boolean", causality=causality)]
    s1, r = inst.get_real(re_)
    s2, i = inst.get_integer(in_)
    s3, b = inst.get_boolean(bo_)
    assert (s1, s2, s3) == (F.fmi2OK,) * 3
    return r, i, b


# ---- packaging and loading -----------------------------------------------------------------------

def test_every_cs_function_is_exported(lib: Library) -> None:
    missing = [f for f in CS_FUNCTIONS if not hasattr(lib.dll, f)]
    assert not missing


def test_only_fmi2_symbols_are_exported_and_none_is_called_through_the_plt(info: FmuInfo) -> None:
    """Reference-FMUs#215: with internal symbols exported, or exported ones called internally via
    the PLT, an importer that loads two FMUs globally makes one run the other's code."""
    nm = subprocess.run(["nm", "-D", "--defined-only", str(info.binary)], capture_output=True, text=True, check=True)
    exported = [ln.split()[-1] for ln in nm.stdout.splitlines() if ln.split()[-2] in "TDBRW"]
    assert exported and all(s.startswith("fmi2") for s in exported), [s for s in exported if not s.startswith("fmi2")]
    rel = subprocess.run(["readelf", "-rW", str(info.binary)], capture_output=True, text=True, check=True)
    self_calls = [ln for ln in rel.stdout.splitlines() if "JUMP_SLO" in ln and " fmi2" in ln]
    assert not self_calls


def test_binary_is_self_contained(info: FmuInfo) -> None:
    ldd = subprocess.run(["ldd", str(info.binary)], capture_output=True, text=True, check=True).stdout
    libs = {ln.split()[0] for ln in ldd.splitlines() if ln.strip()}
    allowed = re.compile(r"^(linux-vdso\.so\.1|libc\.so\.6|libm\.so\.6|libdl\.so\.2|libpthread\.so\.0|"
                         r"/lib64/ld-linux-x86-64\.so\.2)$")
    assert all(allowed.match(x) for x in libs), libs


def test_no_writable_globals(info: FmuInfo, tmp_path: Path) -> None:
    """No mutable globals: .data/.bss no larger than those of an empty shared object from the same
    compiler (what crt adds)."""
    def sizes(so: Path) -> int:
        out = subprocess.run(["size", "-A", str(so)], capture_output=True, text=True, check=True).stdout
        rows = [ln.split() for ln in out.splitlines()]
        return sum(int(r[1]) for r in rows if len(r) >= 2 and r[0] in (".data", ".bss"))
    empty = tmp_path / "empty.c"
    empty.write_text("int fmi2_empty_probe(void) { return 0; }\n")
    base = tmp_path / "empty.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O2", str(empty), "-o", str(base)], check=True)
    assert sizes(info.binary) <= sizes(base)


def test_archive_layout(info: FmuInfo) -> None:
    with zipfile.ZipFile(info.path) as z:
        names = z.namelist()
    assert all("\\" not in n and not n.startswith(("./", "/")) for n in names), names
    assert f"binaries/linux64/{info.identifier}.so" in names
    assert "modelDescription.xml" in names
    assert info.source_files and all(f"sources/{s}" in names for s in info.source_files)


def test_model_description_items(info: FmuInfo) -> None:
    md = read_model_description(str(info.unpacked / "modelDescription.xml"), validate=False)
    vrs = [v.valueReference for v in md.modelVariables]
    assert len(vrs) == len(set(vrs)), "value references must be unique across types"
    assert all(re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*(\([A-Za-z_][A-Za-z0-9_]*\))?", v.name) for v in md.modelVariables)
    de = md.defaultExperiment
    assert de is not None and None not in (de.startTime, de.stopTime, de.stepSize)
    outputs = {v.name for v in md.modelVariables if v.causality == "output"}
    assert {u.variable.name for u in md.outputs} == outputs
    xml = (info.unpacked / "modelDescription.xml").read_text()
    unknowns = re.findall(r"<Unknown\b[^>]*>", xml)
    assert unknowns and all("dependencies=" in u for u in unknowns), "always write dependencies"
    inputs = re.findall(r'<ScalarVariable[^>]*causality="input"[^>]*>\s*<\w+[^>]*>', xml)
    assert all("start=" in x and "initial=" not in x for x in inputs), inputs
    assert set(info.log_categories) >= {"logStatusError"}


# ---- instantiation, logging, resources ---------------------------------------------------------

def test_version_and_platform(lib: Library) -> None:
    assert lib.dll.fmi2GetVersion() == b"2.0"
    assert lib.dll.fmi2GetTypesPlatform() == b"default"


@pytest.mark.parametrize("case", ["null name", "empty name", "null guid", "wrong guid", "guid prefix",
                                  "fmuType 7", "model exchange if not offered"])
def test_instantiate_refuses_with_a_message(lib: Library, info: FmuInfo, case: str) -> None:
    name, guid, kind = "inst", info.guid, F.fmi2CoSimulation
    if case == "null name":
        name = None
    elif case == "empty name":
        name = ""
    elif case == "null guid":
        guid = None
    elif case == "wrong guid":
        guid = "{00000000-0000-0000-0000-000000000000}"
    elif case == "guid prefix":
        guid = info.guid[:-2]
    elif case == "fmuType 7":
        kind = 7
    elif info.me_identifier is None:
        kind = F.fmi2ModelExchange
    else:
        pytest.skip(f"{info.model_name} offers Model Exchange")
    cb = Callbacks()
    assert lib.instantiate(name, guid, None, cb, fmu_type=kind) is None
    errs = cb.errors()
    assert errs and all(r.env == cb.env_value and r.category in info.log_categories for r in errs), cb.text()


@pytest.mark.parametrize("missing", ["struct", "logger", "allocateMemory", "freeMemory"])
def test_instantiate_without_usable_callbacks_returns_null(lib: Library, info: FmuInfo, missing: str) -> None:
    cb = Callbacks()
    if missing == "struct":
        assert lib.instantiate("inst", info.guid, None, cb, null_callbacks_struct=True) is None
        return
    setattr(cb.struct, missing, type(getattr(cb.struct, missing))())  # a NULL function pointer
    assert lib.instantiate("inst", info.guid, None, cb) is None
    if missing != "logger":
        assert cb.errors(), "the logger was there: say why"


@pytest.fixture(scope="module")
def spaced_copy(info: FmuInfo, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The unpacked FMU under a directory whose name has a space and a literal '%41'."""
    d = tmp_path_factory.mktemp("res") / "my fmus %41" / info.identifier
    shutil.copytree(info.unpacked, d)
    (d / "resources").mkdir(exist_ok=True)
    (d / "resources" / "readme.txt").write_text("resources must not be written\n")
    return d


@pytest.mark.parametrize("form", ["file:///p", "file:///p/", "file:////p"])
def test_resource_uri_forms_with_spaces(lib: Library, info: FmuInfo, spaced_copy: Path, form: str, step: float) -> None:
    res = (spaced_copy / "resources").resolve()
    uri = res.as_uri()                      # file:///.../my%20fmus%20%2541/...
    assert "%20" in uri and "%2541" in uri
    if form == "file:///p/":
        uri += "/"
    elif form == "file:////p":
        uri = "file:////" + uri[len("file:///"):]
    before = sorted((p.name, p.stat().st_mtime_ns) for p in res.iterdir())
    cb = Callbacks()
    inst = lib.instantiate("inst", info.guid, uri, cb, logging_on=True)
    assert inst is not None, cb.text()
    try:
        events = [r.message or "" for r in cb.records if r.category == "logEvents"]
        # decoded exactly once: the space back, '%2541' -> '%41' (not 'A')
        want = str(res) + ("/" if form == "file:///p/" else "")
        assert any(f"'{want}'" in m for m in events), cb.text()
        assert not cb.errors()
        inst.initialize()
        assert inst.do_step(0.0, step) == F.fmi2OK
        assert inst.fmi2Terminate() == F.fmi2OK
    finally:
        inst.free()
    assert sorted((p.name, p.stat().st_mtime_ns) for p in res.iterdir()) == before


def _session(inst: Instance, info: FmuInfo, step: float) -> None:
    """A normal session with a few refused calls in it."""
    inst.initialize()
    for k in range(5):
        assert inst.do_step(k * step, step) == F.fmi2OK
    inst.do_step(100.0, step)                          # refused: wrong communication point
    inst.set_real([info.vars_where(causality="output", type="Real")[0].vr], [1.0])  # refused
    inst.get_real([10 ** 9])                            # refused: unknown vr
    inst.fmi2Terminate()


def test_logger_gets_environment_first_and_declared_categories_only(lib: Library, info: FmuInfo, step: float) -> None:
    inst, cb = new(lib, info, logging_on=True, name="probe")
    try:
        _session(inst, info, step)
    finally:
        inst.free()
    assert cb.records and len(cb.errors()) >= 3
    assert {r.env for r in cb.records} == {cb.env_value}
    assert {r.category for r in cb.records} <= set(info.log_categories)
    assert {r.instance for r in cb.records} == {"probe"}


def test_logging_off_reports_errors_only(lib: Library, info: FmuInfo, step: float) -> None:
    inst, cb = new(lib, info, logging_on=False)
    try:
        _session(inst, info, step)
    finally:
        inst.free()
    assert len(cb.errors()) >= 3
    assert all(r.status >= F.fmi2Error for r in cb.records), cb.text()


def test_set_debug_logging_enables_only_the_named_category(lib: Library, info: FmuInfo, step: float) -> None:
    """Our modelDescriptions document logAll as 'everything plus a trace of every fmi2 call'."""
    assert {"logEvents", "logAll"} <= set(info.log_categories)
    inst, cb = new(lib, info, logging_on=False)
    try:
        cats = (ctypes.c_char_p * 1)(b"logEvents")
        assert inst.fmi2SetDebugLogging(1, 1, cats) == F.fmi2OK
        n = len(cb.records)
        inst.initialize()
        inst.do_step(0.0, step)
        infos = [r for r in cb.records[n:] if r.status < F.fmi2Warning]
        assert all(r.category == "logEvents" for r in infos), cb.text()   # no call trace
        cats = (ctypes.c_char_p * 1)(b"logAll")
        assert inst.fmi2SetDebugLogging(1, 1, cats) == F.fmi2OK
        n = len(cb.records)
        inst.do_step(step, step)
        assert any(r.category == "logAll" and "fmi2DoStep" in (r.message or "") for r in cb.records[n:]), cb.text()
        bad = (ctypes.c_char_p * 2)(b"logAll", b"logNoSuchCategory")
        n = len(cb.records)
        refused(cb, inst.fmi2SetDebugLogging(1, 2, bad), n, contains="logNoSuchCategory")
        n = len(cb.records)
        refused(cb, inst.fmi2SetDebugLogging(1, 2, None), n)
        assert inst.fmi2SetDebugLogging(0, 0, None) == F.fmi2OK
        n = len(cb.records)
        inst.do_step(2 * step, step)
        assert all(r.status >= F.fmi2Warning for r in cb.records[n:])
    finally:
        inst.free()


# ---- state machine and stepping ----------------------------------------------------------------

def test_second_terminate_and_free_without_terminate(lib: Library, info: FmuInfo, step: float) -> None:
    inst, cb = new(lib, info)
    inst.initialize()
    assert inst.do_step(0.0, step) == F.fmi2OK
    assert inst.fmi2Terminate() == F.fmi2OK
    n = len(cb.records)
    refused(cb, inst.fmi2Terminate(), n)
    inst.free()
    assert cb.live_blocks == 0
    # free in every other state, without terminate: nothing left behind
    for stop_in in ("instantiated", "initialization", "stepping", "error"):
        inst, cb = new(lib, info)
        if stop_in != "instantiated":
            assert inst.setup() == F.fmi2OK and inst.fmi2EnterInitializationMode() == F.fmi2OK
        if stop_in in ("stepping", "error"):
            assert inst.fmi2ExitInitializationMode() == F.fmi2OK
            assert inst.do_step(0.0, step) == F.fmi2OK
        if stop_in == "error":
            inst.do_step(step, math.nan)
        inst.free()
        assert cb.live_blocks == 0, stop_in


def test_reentering_initialization_is_an_illegal_call_sequence(lib: Library, info: FmuInfo) -> None:
    inst, cb = new(lib, info)
    try:
        n = len(cb.records)
        refused(cb, inst.fmi2ExitInitializationMode(), n)          # exit before enter
        assert inst.setup() == F.fmi2OK
        assert inst.fmi2EnterInitializationMode() == F.fmi2OK
        n = len(cb.records)
        refused(cb, inst.fmi2EnterInitializationMode(), n)         # enter twice
        assert inst.fmi2ExitInitializationMode() == F.fmi2OK
        for fn in (inst.fmi2EnterInitializationMode, inst.fmi2ExitInitializationMode, lambda: inst.setup()):
            n = len(cb.records)
            refused(cb, fn(), n)
        assert any("illegal call sequence" in (r.message or "") for r in cb.errors()), cb.text()
    finally:
        inst.free()


def test_reset_mid_run_restores_start_values_and_time(lib: Library, info: FmuInfo, step: float) -> None:
    inst, cb = new(lib, info)
    try:
        changed = info.vars_where(type="Real", causality="parameter", variability="tunable") + \
            info.vars_where(type="Real", causality="input")
        inst.initialize()
        fresh = values(inst, info)  # start values, and outputs computed from them
        run1 = []
        for k in range(50):
            assert inst.do_step(k * step, step) == F.fmi2OK
            run1.append(values(inst, info, "output"))
        for v in changed:  # inputs and tunable parameters changed mid-run
            assert inst.set_real([v.vr], [float(v.start) * 1.01 + 0.01]) == F.fmi2OK, cb.text()
        assert inst.fmi2Reset() == F.fmi2OK
        inst.initialize()
        assert values(inst, info) == fresh
        n = len(cb.records)
        refused(cb, inst.do_step(50 * step, step), n)               # time went back to 0 too
        run2 = []
        for k in range(50):
            assert inst.do_step(k * step, step) == F.fmi2OK
            run2.append(values(inst, info, "output"))
        assert run1 == run2
    finally:
        inst.free()


def test_jittered_communication_points_are_accepted(lib: Library, info: FmuInfo, step: float) -> None:
    """Importers accumulate t += h (0.30000000000000004 for 0.3); the results must not change."""
    exact, _ = new(lib, info)
    jitter, cb = new(lib, info)
    try:
        exact.initialize()
        jitter.initialize()
        t = 0.0
        for k in range(1000):
            assert exact.do_step(k * step, step) == F.fmi2OK
            assert jitter.do_step(t, step) == F.fmi2OK, cb.text()
            t += step
        assert t != 1000 * step  # the accumulation did drift
        a, b = values(exact, info, "output")[0], values(jitter, info, "output")[0]
        assert all(abs(x - y) <= 1e-9 * (1 + abs(x)) for x, y in zip(a, b))
        n = len(cb.records)
        refused(cb, jitter.do_step(t + 0.5 * step, step), n)  # a gap is not jitter
        n = len(cb.records)
        refused(cb, jitter.do_step(t - step, step), n)        # nor a repeated step
    finally:
        exact.free()
        jitter.free()


@pytest.mark.parametrize("h", [0.0, -1e-3, math.nan, math.inf, -math.inf])
def test_bad_step_sizes_are_refused_and_change_nothing(lib: Library, info: FmuInfo, step: float, h: float) -> None:
    inst, cb = new(lib, info)
    try:
        inst.initialize()
        assert inst.do_step(0.0, step) == F.fmi2OK
        before = values(inst, info)
        n = len(cb.records)
        refused(cb, inst.do_step(step, h), n)
        assert values(inst, info) == before
        assert inst.do_step(step, step) == F.fmi2OK
    finally:
        inst.free()


def test_setup_experiment_variants(lib: Library, info: FmuInfo, step: float) -> None:
    # stopTimeDefined false with a NaN stop time (libcosim#267), a tolerance, a non-zero start
    inst, cb = new(lib, info)
    try:
        assert inst.fmi2SetupExperiment(1, 1e-6, 100.0, 0, math.nan) == F.fmi2OK, cb.text()
        assert inst.fmi2EnterInitializationMode() == F.fmi2OK
        assert inst.fmi2ExitInitializationMode() == F.fmi2OK
        n = len(cb.records)
        refused(cb, inst.do_step(0.0, step), n)
        assert inst.do_step(100.0, step) == F.fmi2OK
    finally:
        inst.free()
    # a defined stop time is honoured (FMI 2.0 section 2.1.6)
    inst, cb = new(lib, info)
    try:
        inst.initialize(stop=3 * step)
        for k in range(3):
            assert inst.do_step(k * step, step) == F.fmi2OK
        n = len(cb.records)
        refused(cb, inst.do_step(3 * step, step), n)
    finally:
        inst.free()


def test_outputs_are_valid_right_after_initialization(lib: Library, info: FmuInfo) -> None:
    inst, _ = new(lib, info)
    try:
        inst.initialize()
        r, _, b = values(inst, info, "output")
        assert all(math.isfinite(x) for x in r)
        assert all(x in (0, 1) for x in b)
    finally:
        inst.free()


def test_setting_outputs_and_non_settable_variables_is_refused(lib: Library, info: FmuInfo, step: float) -> None:
    inst, cb = new(lib, info)
    try:
        inst.initialize()
        assert inst.do_step(0.0, step) == F.fmi2OK
        outs = info.vars_where(type="Real", causality="output")
        before = values(inst, info, "output")
        for v in outs:
            n = len(cb.records)
            refused(cb, inst.set_real([v.vr], [1.0]), n, contains=v.name)
        for v in info.vars_where(causality="calculatedParameter") + info.vars_where(variability="constant") + \
                info.vars_where(causality="local"):
            n = len(cb.records)
            st = inst.set_real([v.vr], [1.0]) if v.type == "Real" else inst.set_integer([v.vr], [1])
            refused(cb, st, n)
        assert values(inst, info, "output") == before
    finally:
        inst.free()


def test_fixed_parameters_only_before_initialization_ends(lib: Library, info: FmuInfo, step: float) -> None:
    fixed = [v for v in info.vars_where(causality="parameter", variability="fixed") if v.type in ("Real", "Integer")]
    tunable = info.vars_where(causality="parameter", variability="tunable", type="Real")
    assert fixed
    inst, cb = new(lib, info)
    try:
        inst.initialize()
        for v in fixed:
            n = len(cb.records)
            st = inst.set_real([v.vr], [float(v.start)]) if v.type == "Real" else inst.set_integer([v.vr], [int(v.start)])
            refused(cb, st, n, contains=v.name)
        for v in tunable:
            assert inst.set_real([v.vr], [float(v.start)]) == F.fmi2OK, cb.text()
        assert inst.do_step(0.0, step) == F.fmi2OK
    finally:
        inst.free()


def test_unknown_value_references_wrong_types_and_null_arrays(lib: Library, info: FmuInfo) -> None:
    inst, cb = new(lib, info)
    try:
        inst.initialize()
        real = info.vars_where(type="Real", causality="output")[0]
        integer = (info.vars_where(type="Integer") or [None])[0]
        unknown = max(v.vr for v in info.variables) + 1000
        d = (ctypes.c_double * 1)()
        i = (ctypes.c_int * 1)()
        vr = (ctypes.c_uint * 1)(real.vr)
        calls = [
            lambda: inst.get_real([unknown]),
            lambda: inst.get_integer([real.vr]),                      # a Real read as Integer
            lambda: inst.get_boolean([real.vr]),
            lambda: inst.fmi2GetReal(None, 1, d),
            lambda: inst.fmi2GetReal(vr, 1, None),
            lambda: inst.fmi2SetInteger(None, 1, i),
            lambda: inst.fmi2GetString(vr, 1, (ctypes.c_char_p * 1)()),
        ]
        if integer is not None:
            calls.append(lambda: inst.get_real([integer.vr]))
        for call in calls:
            n = len(cb.records)
            out = call()
            refused(cb, out[0] if isinstance(out, tuple) else out, n)
        assert inst.fmi2GetReal(None, 0, None) == F.fmi2OK        # nothing asked, nothing wrong
    finally:
        inst.free()


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_inputs_are_refused_naming_the_variable(lib: Library, info: FmuInfo, step: float, bad: float) -> None:
    inst, cb = new(lib, info)
    try:
        inst.initialize()
        for v in info.vars_where(type="Real", causality="input"):
            _, (old,) = inst.get_real([v.vr])
            n = len(cb.records)
            refused(cb, inst.set_real([v.vr], [bad]), n, contains=v.name)
            assert inst.get_real([v.vr])[1] == [old]
        assert inst.do_step(0.0, step) == F.fmi2OK
    finally:
        inst.free()


def test_declared_ranges_are_enforced(lib: Library, info: FmuInfo) -> None:
    ranged = [v for v in info.variables if v.causality in ("parameter", "input") and v.variability != "constant"
              and (v.min is not None or v.max is not None)]
    if not ranged:
        pytest.skip(f"{info.model_name} declares no min/max on settable variables")
    inst, cb = new(lib, info)
    try:
        for v in ranged:
            for bad in ([v.min - 1] if v.min is not None else []) + ([v.max + 1] if v.max is not None else []):
                n = len(cb.records)
                st = inst.set_real([v.vr], [bad]) if v.type == "Real" else inst.set_integer([v.vr], [int(bad)])
                refused(cb, st, n, contains=v.name)
    finally:
        inst.free()


def test_functions_not_offered_answer_with_an_error(lib: Library, info: FmuInfo, step: float) -> None:
    md = read_model_description(str(info.unpacked / "modelDescription.xml"), validate=False)
    cs = md.coSimulation
    inst, cb = new(lib, info)
    try:
        inst.initialize()
        assert inst.do_step(0.0, step) == F.fmi2OK
        out = info.vars_where(type="Real", causality="output")[0]
        inp = (info.vars_where(type="Real", causality="input") or [out])[0]
        vr_o, vr_i = (ctypes.c_uint * 1)(out.vr), (ctypes.c_uint * 1)(inp.vr)
        one, order, res = (ctypes.c_double * 1)(1.0), (ctypes.c_int * 1)(1), (ctypes.c_double * 1)()
        checks = []
        if not cs.providesDirectionalDerivative:
            checks.append(lambda: inst.fmi2GetDirectionalDerivative(vr_o, 1, vr_i, 1, one, res))
        if not cs.canInterpolateInputs:
            checks.append(lambda: inst.fmi2SetRealInputDerivatives(vr_i, 1, order, one))
        if not cs.maxOutputDerivativeOrder:
            checks.append(lambda: inst.fmi2GetRealOutputDerivatives(vr_o, 1, order, res))
        if not cs.canRunAsynchronuously:
            checks.append(lambda: inst.fmi2CancelStep())
        assert checks
        for call in checks:
            n = len(cb.records)
            refused(cb, call(), n)
        assert inst.fmi2DoStep(step, step, 1) == F.fmi2OK  # still usable
    finally:
        inst.free()


# ---- FMU state -----------------------------------------------------------------------------------

def test_fmu_state_is_a_deep_copy_and_travels_between_instances(lib: Library, info: FmuInfo, step: float) -> None:
    a, cb = new(lib, info)
    b, _ = new(lib, info)
    try:
        a.initialize()
        b.initialize()
        for k in range(20):
            assert a.do_step(k * step, step) == F.fmi2OK
        st, s = a.get_state()
        assert st == F.fmi2OK
        at_20 = values(a, info)
        for k in range(20, 40):
            assert a.do_step(k * step, step) == F.fmi2OK
        at_40 = values(a, info)
        st, data = a.serialize(s)
        assert st == F.fmi2OK and data
        assert a.set_state(s) == F.fmi2OK and values(a, info) == at_20
        st, s2 = b.deserialize(data)
        assert st == F.fmi2OK and b.set_state(s2) == F.fmi2OK
        for inst in (a, b):
            for k in range(20, 40):
                assert inst.do_step(k * step, step) == F.fmi2OK
            assert values(inst, info) == at_40
        for bad in (data[: len(data) // 2], b"\0" * len(data), data[:-1]):
            n = len(cb.records)
            refused(cb, a.deserialize(bad)[0], n)
        a.free_state(s)
        b.free_state(s2)
    finally:
        a.free()
        b.free()
    assert cb.live_blocks == 0


def test_fmu_state_of_another_model_is_refused(info: FmuInfo, lib: Library,
                                                tmp_path_factory: pytest.TempPathFactory) -> None:
    others = [m for m in MODELS if m != info.model_name]
    if not others:
        pytest.skip("one FMU only")
    other = private_copy(others[0], tmp_path_factory.mktemp("other"))
    olib = Library(other.binary)
    src = olib.instantiate("src", other.guid, None, Callbacks())
    assert src is not None
    src.initialize()
    _, s = src.get_state()
    _, data = src.serialize(s)
    src.free_state(s)
    src.free()
    inst, cb = new(lib, info)
    try:
        inst.initialize()
        n = len(cb.records)
        refused(cb, inst.deserialize(data)[0], n)
    finally:
        inst.free()


def test_two_fmus_loaded_with_global_symbols_keep_their_own_code(tmp_path: Path) -> None:
    """An importer that dlopens FMUs with RTLD_GLOBAL (Reference-FMUs#215) in one process."""
    if len(MODELS) < 2:
        pytest.skip("one FMU only")
    infos = [private_copy(m, tmp_path / m) for m in MODELS]
    script = tmp_path / "both.py"
    script.write_text(
        "import sys\n"
        f"sys.path.insert(0, {str(Path(__file__).resolve().parents[1] / 'hardening')!r})\n"
        "import fmi2raw as F\n"
        f"pairs = {[(str(i.binary), i.guid) for i in infos]!r}\n"
        "libs = [F.Library(so, global_symbols=True) for so, _ in pairs]\n"
        "for lib, (so, guid) in zip(libs, pairs):\n"
        "    cb = F.Callbacks()\n"
        "    inst = lib.instantiate('x', guid, None, cb)\n"
        "    assert inst is not None, (so, cb.text())\n"
        "    inst.initialize()\n"
        "    inst.free()\n"
        "    assert cb.live_blocks == 0\n"
        "print('ok')\n")
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60, env=os.environ.copy())
    assert p.returncode == 0 and p.stdout.strip() == "ok", p.stdout + p.stderr


def test_instantiate_free_cycles_give_all_memory_back(lib: Library, info: FmuInfo, step: float) -> None:
    cb = Callbacks()
    for k in range(200):
        inst = lib.instantiate(f"i{k}", info.guid, None, cb)
        assert inst is not None
        inst.initialize()
        assert inst.do_step(0.0, step) == F.fmi2OK
        _, s = inst.get_state()
        inst.free_state(s)
        inst.free()
    assert cb.live_blocks == 0


def test_serialized_state_restores_in_another_process(lib: Library, info: FmuInfo, step: float,
                                                      tmp_path: Path) -> None:
    """Serialized bytes are pointer-free: a second process continues bit-identically
    (Reference-FMUs#635 crashed there)."""
    a, _ = new(lib, info)
    try:
        a.initialize()
        for k in range(30):
            assert a.do_step(k * step, step) == F.fmi2OK
        _, s = a.get_state()
        st, data = a.serialize(s)
        assert st == F.fmi2OK
        a.free_state(s)
        for k in range(30, 60):
            assert a.do_step(k * step, step) == F.fmi2OK
        here = [x.hex() for x in values(a, info, "output")[0]]
    finally:
        a.free()
    (tmp_path / "state.bin").write_bytes(data)
    outs = [v.vr for v in info.vars_where(type="Real", causality="output")]
    script = tmp_path / "restore.py"
    script.write_text(
        "import sys\n"
        f"sys.path.insert(0, {str(Path(__file__).resolve().parents[1] / 'hardening')!r})\n"
        "import fmi2raw as F\n"
        f"lib = F.Library({str(info.binary)!r})\n"
        "cb = F.Callbacks()\n"
        f"i = lib.instantiate('other', {info.guid!r}, None, cb)\n"
        "i.initialize()\n"
        f"st, s = i.deserialize(open({str(tmp_path / 'state.bin')!r}, 'rb').read())\n"
        "assert st == F.fmi2OK and i.set_state(s) == F.fmi2OK, cb.text()\n"
        f"for k in range(30, 60):\n    assert i.do_step(k * {step!r}, {step!r}) == F.fmi2OK, cb.text()\n"
        f"st, y = i.get_real({outs!r})\n"
        "print(' '.join(x.hex() for x in y))\n")
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60, env=os.environ.copy())
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == here


def _drive(lib: Library, info: FmuInfo, step: float, variant: int, steps: int,
           barrier: "threading.Barrier | None" = None) -> list[list[str]]:
    """One instance fed a deterministic input sequence of its own; outputs of every step (hex)."""
    inst, cb = new(lib, info, name=f"v{variant}")
    try:
        inst.initialize()
        inputs = info.vars_where(type="Real", causality="input")
        if barrier is not None:
            barrier.wait()
        trace = []
        for k in range(steps):
            vals = [float(v.start or 0.0) + (1 + variant) * 0.1 * math.sin(0.01 * k + j) for j, v in enumerate(inputs)]
            assert inst.set_real([v.vr for v in inputs], vals) == F.fmi2OK, cb.text()
            assert inst.do_step(k * step, step) == F.fmi2OK, cb.text()
            trace.append([x.hex() for x in values(inst, info, "output")[0]])
        return trace
    finally:
        inst.free()


def test_two_instances_in_two_threads_match_their_solo_runs(lib: Library, info: FmuInfo, step: float) -> None:
    """ctypes releases the GIL during the calls, so the two instances really run at the same time."""
    steps = 1500
    solo = [_drive(lib, info, step, v, steps) for v in (0, 1)]
    assert solo[0] != solo[1]
    barrier = threading.Barrier(2)
    results: dict[int, list[list[str]]] = {}
    errors: list[BaseException] = []

    def worker(v: int) -> None:
        try:
            results[v] = _drive(lib, info, step, v, steps, barrier)
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [threading.Thread(target=worker, args=(v,)) for v in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert results[0] == solo[0] and results[1] == solo[1]
