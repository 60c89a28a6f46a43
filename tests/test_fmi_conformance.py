"""FMI 2.0 contract of every FMU built from fmus/*/variables.toml, derived from its
modelDescription.xml alone: instantiation refusals, set permissions for every variable, NaN/Inf on
every Real input, call sequence, communication points, FMU state (get/set, serialize, another
process), reset, independent instances, logging.  Model-specific cases: test_fmi_misuse.py and
test_fmi_state.py (plant), the controller's own tests."""

from __future__ import annotations

import ctypes
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2CoSimulation

from fmi_support import (DECLARED_CATEGORIES, FMI_ERROR, ROOT, Instance, LogCapture, expect_error, extract, fmu_path,
                         replay_in_another_process, run_in_two_threads, same_bits, solo_run)

sys.path.insert(0, str(ROOT / "fmus"))
import fmuspec  # noqa: E402

MODELS = [p.parent.name for p in fmuspec.find_specs(ROOT / "fmus")]
N_STEPS, SNAP = 60, 20


@pytest.fixture(scope="module", params=MODELS)
def unzipped(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return extract(fmu_path(request.param), tmp_path_factory.mktemp(f"conf-{request.param}") / "fmu")


@pytest.fixture
def inst(unzipped: Path):
    i = Instance(unzipped, name="conf")
    yield i
    i.free()


def step_size(inst: Instance) -> float:
    return float(inst.md.defaultExperiment.stepSize)


def real_inputs(inst: Instance) -> list:
    return [v for v in inst.md.modelVariables if v.causality == "input" and v.type == "Real"]


def drive(inst: Instance, k0: int, k1: int) -> np.ndarray:
    """Steps k0..k1 with inputs varying around their start values; all Real outputs after each."""
    h = step_size(inst)
    ins = real_inputs(inst)
    vr_in = [v.valueReference for v in ins]
    vr_out = [v.valueReference for v in inst.md.modelVariables if v.causality == "output" and v.type == "Real"]
    rows = []
    for k in range(k0, k1):
        u = [float(v.start) + 0.05 * math.sin(0.3 * k + i) * max(1.0, abs(float(v.start)))
             for i, v in enumerate(ins)]
        if vr_in:
            inst.fmu.setReal(vr_in, u)
        inst.fmu.doStep(k * h, h)
        rows.append(inst.fmu.getReal(vr_out))
    return np.array(rows)


# ---- instantiation ----------------------------------------------------------------------------

def test_instantiate_refusals_return_null_with_a_message(unzipped: Path) -> None:
    md = read_model_description(str(unzipped))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipped), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="raw")
    log = LogCapture()
    cb = ctypes.byref(log.callbacks)
    uri = (unzipped / "resources").as_uri().encode()
    try:
        cases = [(b"i", fmi2CoSimulation, b"{not-the-guid}", "GUID"), (b"i", fmi2CoSimulation, None, "GUID"),
                 (None, fmi2CoSimulation, md.guid.encode(), "instanceName"),
                 (b"", fmi2CoSimulation, md.guid.encode(), "instanceName"),
                 (b"i", 42, md.guid.encode(), "fmuType 42")]
        if md.modelExchange is None:
            cases.append((b"i", 0, md.guid.encode(), "fmuType 0"))
        for name, kind, guid, expect in cases:
            log.clear()
            assert fmu.fmi2Instantiate(name, kind, guid, uri, cb, 0, 0) is None
            assert any(expect in m for m in log.errors()), (expect, log.text())
        assert fmu.fmi2Instantiate(b"i", fmi2CoSimulation, md.guid.encode(), uri, None, 0, 0) is None
        c = fmu.fmi2Instantiate(b"i", fmi2CoSimulation, md.guid.encode(), b"file:////tmp/with%20space/", cb, 0, 1)
        assert c is not None
        assert any("resources at '/tmp/with space/'" in r.message for r in log.records), log.text()
        fmu.fmi2FreeInstance(c)
    finally:
        fmu.freeLibrary()


# ---- values -------------------------------------------------------------------------------------

def test_every_real_input_refuses_nan_and_inf_by_name(inst: Instance) -> None:
    inst.init()
    for v in real_inputs(inst):
        before = inst.get1(v.name)
        for bad in (math.nan, math.inf, -math.inf):
            msg = expect_error(inst.log, inst.fmu.setReal, [v.valueReference], [bad])
            assert v.name in msg and "non-finite" in msg, msg
        assert inst.get1(v.name) == before
    inst.fmu.doStep(0.0, step_size(inst))


def test_set_permissions_of_every_variable(inst: Instance) -> None:
    setters = {"Real": inst.fmu.setReal, "Integer": inst.fmu.setInteger, "Boolean": inst.fmu.setBoolean}

    def value_of(v):
        return {"Real": float, "Integer": int, "Boolean": lambda s: s in ("true", "1")}[v.type](v.start) \
            if v.start is not None else {"Real": 0.0, "Integer": 0, "Boolean": False}[v.type]

    inst.fmu.setupExperiment(startTime=0.0)
    for v in inst.md.modelVariables:   # Instantiated: parameters and inputs yes, calculated no
        if v.causality in ("output", "local", "calculatedParameter") and v.initial in (None, "calculated"):
            expect_error(inst.log, setters[v.type], [v.valueReference], [value_of(v)], contains=v.name)
        elif v.causality in ("parameter", "input"):
            setters[v.type]([v.valueReference], [value_of(v)])
    inst.fmu.enterInitializationMode()
    inst.fmu.exitInitializationMode()
    for v in inst.md.modelVariables:   # after initialization: inputs and tunable parameters only
        settable = v.causality == "input" or (v.causality == "parameter" and v.variability == "tunable")
        if settable:
            setters[v.type]([v.valueReference], [value_of(v)])
        else:
            expect_error(inst.log, setters[v.type], [v.valueReference], [value_of(v)], contains=v.name)
    inst.fmu.doStep(0.0, step_size(inst))


def test_declared_ranges_are_enforced(inst: Instance) -> None:
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    checked = 0
    for v in inst.md.modelVariables:
        if v.causality != "parameter" or v.type not in ("Real", "Integer"):
            continue
        setter = inst.fmu.setReal if v.type == "Real" else inst.fmu.setInteger
        for bound, delta in ((v.max, 1), (v.min, -1)):
            if bound is not None:
                bad = float(bound) + delta if v.type == "Real" else int(bound) + delta
                expect_error(inst.log, setter, [v.valueReference], [bad], contains="outside its declared range")
                checked += 1
    inst.fmu.exitInitializationMode()
    if checked == 0:
        pytest.skip("no parameter declares min/max")


# ---- call sequence and stepping -----------------------------------------------------------------

def test_call_sequence_is_enforced(inst: Instance) -> None:
    f, log, h = inst.fmu, inst.log, step_size(inst)
    expect_error(log, f.doStep, 0.0, h, contains="illegal call sequence")
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    expect_error(log, f.enterInitializationMode, contains="illegal call sequence")
    f.exitInitializationMode()
    f.doStep(0.0, h)
    f.terminate()
    expect_error(log, f.terminate, contains="illegal call sequence")
    expect_error(log, f.doStep, h, h, contains="illegal call sequence")
    f.reset()
    inst.init()
    f.doStep(0.0, h)   # the fixture frees without terminate


def test_communication_points(inst: Instance) -> None:
    inst.init()
    h = step_size(inst)
    t = 0.0
    for _ in range(10):
        inst.fmu.doStep(t, h)
        t += h                                   # accumulated, as fmpy and others do
    assert t != 10 * h                           # so the two spellings of t_10 really differ (by ulps)
    inst.fmu.doStep(10 * h, h)                   # the counter's spelling is accepted as well
    for bad_h in (0.0, -h, math.nan):
        expect_error(inst.log, inst.fmu.doStep, 11 * h, bad_h, contains="communicationStepSize")
    expect_error(inst.log, inst.fmu.doStep, 12 * h, h, contains="does not match the FMU time")
    expect_error(inst.log, inst.fmu.doStep, 10 * h, h, contains="does not match the FMU time")
    inst.fmu.doStep(11 * h, h)


# ---- state, reset, instances --------------------------------------------------------------------

def test_fmu_state_and_serialization_continue_bit_identically(inst: Instance, unzipped: Path,
                                                              tmp_path: Path) -> None:
    inst.init()
    drive(inst, 0, SNAP)
    state = inst.fmu.getFMUstate()
    data = inst.fmu.serializeFMUstate(state)
    want = drive(inst, SNAP, N_STEPS)
    inst.fmu.setFMUstate(state)
    inst.fmu.freeFMUstate(state)
    assert same_bits(drive(inst, SNAP, N_STEPS), want)
    restored = inst.fmu.deSerializeFMUstate(data)
    inst.fmu.setFMUstate(restored)
    inst.fmu.freeFMUstate(restored)
    assert same_bits(drive(inst, SNAP, N_STEPS), want)
    assert same_bits(replay_in_another_process(unzipped, data, tmp_path, "test_fmi_conformance:drive",
                                               SNAP, N_STEPS), want)


def test_reset_restores_start_values_and_time(inst: Instance, unzipped: Path) -> None:
    want = solo_run(unzipped, lambda i: drive(i, 0, 30))
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    for v in inst.md.modelVariables:            # move every tunable/fixed Real parameter a little
        if v.causality == "parameter" and v.type == "Real" and v.start is not None and float(v.start) != 0.0:
            if v.max is None or float(v.start) * 1.01 <= float(v.max):
                inst.fmu.setReal([v.valueReference], [float(v.start) * 1.01])
    inst.fmu.exitInitializationMode()
    drive(inst, 0, 40)
    inst.fmu.reset()
    inst.init()
    assert same_bits(drive(inst, 0, 30), want)


def test_two_interleaved_instances_equal_their_solo_runs(unzipped: Path) -> None:
    want = solo_run(unzipped, lambda i: drive(i, 0, 30))
    a = Instance(unzipped, name="a", logging_on=False)
    b = Instance(unzipped, name="b", logging_on=False)
    try:
        a.init()
        b.init()
        b.fmu.doStep(0.0, step_size(b))          # b one step ahead all the time
        rows = []
        for k in range(30):
            rows.append(drive(a, k, k + 1)[0])
            drive(b, k + 1, k + 2)
        assert same_bits(np.array(rows), want)
    finally:
        a.free()
        b.free()


def test_logging_uses_declared_categories_and_honours_logging_off(unzipped: Path) -> None:
    on = Instance(unzipped, name="on", logging_on=True)
    off = Instance(unzipped, name="off", logging_on=False)
    try:
        for i in (on, off):
            i.init()
            drive(i, 0, 5)
            with pytest.raises(FMICallException) as e:     # not expect_error: it clears the log
                i.fmu.doStep(1e6, step_size(i))
            assert e.value.status == FMI_ERROR
        assert on.log.records and {r.category for r in on.log.records} <= DECLARED_CATEGORIES
        assert {r.instance for r in on.log.records} == {"on"}
        assert off.log.records and all(r.status >= 3 for r in off.log.records)
    finally:
        on.free()
        off.free()


@pytest.mark.parametrize("extreme", [1.7976931348623157e308, -1.7976931348623157e308, 1e200])
def test_extreme_finite_inputs_never_give_non_finite_outputs_with_ok(unzipped: Path, extreme: float) -> None:
    """Hardening finding H3: DBL_MAX in an input gave NaN outputs with fmi2OK.  Either the outputs
    are finite, or the call that would expose them fails with fmi2Error and names the output."""
    md = read_model_description(str(unzipped))
    outputs = [v for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    for v in [w for w in md.modelVariables if w.causality == "input" and w.type == "Real"]:
        inst = Instance(unzipped, name="extreme", logging_on=False)
        try:
            inst.fmu.setupExperiment(startTime=0.0)
            inst.fmu.enterInitializationMode()
            inst.fmu.setReal([v.valueReference], [extreme])
            try:
                inst.fmu.exitInitializationMode()
                inst.fmu.doStep(0.0, float(md.defaultExperiment.stepSize))
                values = inst.fmu.getReal([o.valueReference for o in outputs])
            except FMICallException as e:
                assert e.status == 3
                assert any("not finite" in m or "non-finite" in m or "outside" in m for m in inst.log.errors()), \
                    inst.log.text()
            else:
                assert all(math.isfinite(x) for x in values), (v.name, values)
        finally:
            inst.free()


def test_instances_stepped_from_two_threads_at_once_equal_the_solo_run(unzipped: Path) -> None:
    want = solo_run(unzipped, lambda i: drive(i, 0, N_STEPS))
    for got in run_in_two_threads(unzipped, lambda i: i.init(), lambda i: drive(i, 0, N_STEPS)):
        assert same_bits(got, want)
