"""The fixed-step master around the real plant FMU: exchange semantics, time, initial propagation,
failures and interruptions (partial results kept), FMU loading and log routing."""

from __future__ import annotations

import ctypes
import logging
import math
import zipfile
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

from cosim.component import Component, Kind, StepFn, TransferFn
from cosim.errors import CosimError, FMUError, SystemDescriptionError
from cosim.fmu import FMUComponent
from cosim.master import Master, PythonBackend
from cosim.results import read_csv, write_csv
from cosim.system import Connection, ROV_CONNECTIONS

ROOT = Path(__file__).resolve().parents[1]
PLANT_FMU = ROOT / "build" / "ROVPlant.fmu"

pytestmark = pytest.mark.skipif(not PLANT_FMU.is_file(), reason="build/ROVPlant.fmu not built (fmus/build.py)")


class LawController(Component):
    """A Python controller: T1 = law(t, x), T2..T4 = 0; outputs computed in doStep from the inputs
    held at the communication point (the decided CS semantics), and at initialization."""

    def __init__(self, law: Callable[[float, float], float], name: str = "controller") -> None:
        self.name = name
        self.law = law
        self.inp = {"x": 0.0, "y": 0.0, "phi": 0.0}
        self.out = {"T1": 0.0, "T2": 0.0, "T3": 0.0, "T4": 0.0}
        self.steps: list[tuple[float, float, float]] = []   # (t, h, x seen)
        self.closed = 0

    variable_names = property(lambda self: list(self.inp) + list(self.out))

    def has_variable(self, name: str) -> bool:
        return name in self.inp or name in self.out

    def kind(self, name: str) -> Kind:
        return "Real"

    def causality(self, name: str) -> str:
        return "input" if name in self.inp else "output"

    def setup(self, start_time, stop_time, parameters, tolerance=None) -> None:
        self.t0 = start_time

    def exit_initialization(self) -> None:
        self.out["T1"] = self.law(self.t0, self.inp["x"])

    def set_value(self, name, value) -> None:
        self.inp[name] = float(value)

    def get_value(self, name):
        return self.out.get(name, self.inp.get(name))

    def reader(self, names: list[str], kind: Kind = "Real") -> TransferFn:
        def read(addr: int) -> None:
            arr = (ctypes.c_double * len(names)).from_address(addr)
            for k, n in enumerate(names):
                arr[k] = self.get_value(n)
        return read

    def writer(self, names: list[str]) -> TransferFn:
        def write(addr: int) -> None:
            arr = (ctypes.c_double * len(names)).from_address(addr)
            for k, n in enumerate(names):
                self.inp[n] = arr[k]
        return write

    def stepper(self) -> StepFn:
        def step(t: float, h: float) -> None:
            self.steps.append((t, h, self.inp["x"]))
            self.out["T1"] = self.law(t, self.inp["x"])
        return step

    def close(self) -> None:
        self.closed += 1


def law(t: float, x: float) -> float:
    return 100.0 + 1000.0 * x


def _run(exchange: str, x0: float = 0.5, stop: float = 2.0, h: float = 0.01, start: float = 0.0,
         law_fn: Callable[[float, float], float] = law, **kw):
    ctrl = LawController(law_fn)
    with FMUComponent(PLANT_FMU, "plant") as plant, ctrl:
        m = Master([ctrl, plant], ROV_CONNECTIONS, exchange=exchange, order=["controller", "plant"], **kw)
        r = m.run(stop, h, start, {"plant": {"x0": x0}})
    return r, ctrl


def test_gauss_seidel_has_no_delay() -> None:
    r, ctrl = _run("gauss-seidel")
    assert r.completed and r.steps_done == 200
    x, T1 = r["plant.x"], r["plant.T1_actual"]
    # the plant integrates [t_n, t_n+1] with the command computed from x(t_n)
    np.testing.assert_allclose(T1[1:], law(0, x[:-1]), rtol=0, atol=1e-9)
    assert abs(x[-1] - x[0]) > 1e-3  # the loop really moved the plant


def test_jacobi_has_one_step_of_delay_and_propagates_initial_outputs() -> None:
    r, ctrl = _run("jacobi")
    assert r.completed
    x, T1 = r["plant.x"], r["plant.T1_actual"]
    # first step: the controller's initial output, computed from x0 before the first step
    assert T1[1] == pytest.approx(law(0, 0.5), abs=1e-9)
    assert ctrl.steps[0][2] == 0.5
    np.testing.assert_allclose(T1[2:], law(0, x[:-2]), rtol=0, atol=1e-9)


def test_exchange_schemes_differ_by_one_step_only() -> None:
    gs, _ = _run("gauss-seidel")
    ja, _ = _run("jacobi")
    d = np.max(np.abs(gs["plant.x"] - ja["plant.x"]))
    assert 0 < d < 1e-3


def test_time_comes_from_an_integer_counter() -> None:
    r, ctrl = _run("gauss-seidel", start=0.3, stop=2.3, h=0.1)
    n = np.arange(21)
    assert np.array_equal(r.time, 0.3 + n * 0.1)
    assert [t for t, _, _ in ctrl.steps] == list(0.3 + n[:-1] * 0.1)
    assert all(h == 0.1 for _, h, _ in ctrl.steps)


def test_stop_must_be_a_whole_number_of_steps() -> None:
    with pytest.raises(Exception, match="whole number of steps"):
        _run("gauss-seidel", stop=1.005, h=0.01)


def test_fmu_error_mid_run_keeps_partial_results(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    bad = lambda t, x: math.nan if t >= 0.5 - 1e-12 else law(t, x)  # noqa: E731
    caplog.set_level(logging.WARNING, logger="cosim.fmu")
    r, ctrl = _run("gauss-seidel", law_fn=bad)
    assert not r.completed and not r.interrupted
    assert r.stopped_in == "plant"
    assert isinstance(r.error, FMUError) and r.error.function == "fmi2SetReal" and r.error.status == 3
    assert r.error.time == pytest.approx(0.5)
    assert "plant" in r.stop_message() and "t=0.5" in r.stop_message()
    # rows up to the last complete communication point are kept, finite
    assert r.steps_done == 50 and len(r.time) == 51 and r.time[-1] == pytest.approx(0.5)
    assert np.all(np.isfinite(r["plant.x"]))
    # the plant's own message reached Python logging under its instance name
    assert any(rec.name == "cosim.fmu.plant" and rec.levelno == logging.ERROR for rec in caplog.records)
    assert ctrl.closed == 1
    p = write_csv(r, tmp_path / "partial.csv")
    cols = read_csv(p)
    assert len(cols["time"]) == 51 and cols["time"][-1] == pytest.approx(0.5)


@pytest.mark.parametrize("raised", [ValueError("law broke"), FMUError("controller", "law")])
def test_python_component_error_names_the_component_and_the_time(raised: Exception) -> None:
    def law_failing(t: float, x: float) -> float:
        if t >= 0.5 - 1e-12:
            raise raised
        return law(t, x)
    r, ctrl = _run("gauss-seidel", law_fn=law_failing)
    assert not r.completed and not r.interrupted and r.error is raised
    assert r.stopped_in == "controller" and r.steps_done == 50 and r.time[-1] == pytest.approx(0.5)
    assert "stopped in controller at t=0.5 s" in r.stop_message()
    if isinstance(raised, FMUError):        # raised without a time: the master fills it in, message too
        assert raised.time == pytest.approx(0.5) and "at t=0.5 s" in str(raised)
    assert ctrl.closed == 1


def test_fmu_error_survives_a_process_boundary() -> None:
    import pickle
    e = pickle.loads(pickle.dumps(FMUError("plant", "fmi2DoStep", 3, 70.01, "state is not finite")))
    assert (e.instance, e.function, e.status, e.time, e.detail) == ("plant", "fmi2DoStep", 3, 70.01,
                                                                    "state is not finite")
    assert str(e) == "plant: fmi2DoStep returned fmi2Error at t=70.01 s (state is not finite)"


def test_interrupt_keeps_partial_results() -> None:
    def law_interrupting(t: float, x: float) -> float:
        if t >= 1.0 - 1e-12:
            raise KeyboardInterrupt
        return law(t, x)
    r, _ = _run("gauss-seidel", law_fn=law_interrupting)
    assert r.interrupted and not r.completed
    assert r.steps_done == 100 and r.time[-1] == pytest.approx(1.0)
    assert "interrupted" in r.stop_message()


def test_failed_fmu_is_not_called_again_but_freed(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG, logger="cosim.fmu")
    plant = FMUComponent(PLANT_FMU, "plant")
    try:
        plant.setup(0.0, 1.0, {})
        plant.exit_initialization()
        with pytest.raises(FMUError) as ei:
            plant.set_value("T1", math.inf)
        assert plant.failure is ei.value and "fmi2SetReal" in str(ei.value)
        caplog.clear()
        with pytest.raises(FMUError, match="not called: the instance is failed earlier"):
            plant.set_value("T1", 1.0)
        assert caplog.records == []         # refused here: the FMU never saw the call
        assert plant.get_value("x") == 0.0  # getters stay allowed after fmi2Error (diagnostics)
    finally:
        plant.close()
    assert plant.handle is None
    plant.close()  # idempotent
    with pytest.raises(FMUError, match="not called: the instance is closed"):
        plant.get_value("x")                # the handle is gone: never handed to the FMU


def test_bad_connections_are_rejected() -> None:
    ctrl = LawController(law)
    with FMUComponent(PLANT_FMU, "plant") as plant:
        with pytest.raises(CosimError, match="no stepping backend 'turbo'"):
            Master([ctrl, plant], ROV_CONNECTIONS, backend="turbo")
        with pytest.raises(SystemDescriptionError, match="no variable"):
            Master([ctrl, plant], [Connection("plant", "nope", "controller", "x")])
        with pytest.raises(SystemDescriptionError, match="not an output"):
            Master([ctrl, plant], [Connection("plant", "T1", "controller", "x")])
        with pytest.raises(SystemDescriptionError, match="driven twice"):
            Master([ctrl, plant], [Connection("plant", "x", "controller", "x"),
                                   Connection("plant", "y", "controller", "x")])


def test_fmu_by_path_is_validated(tmp_path: Path) -> None:
    with pytest.raises(FMUError, match="no such file"):
        FMUComponent(tmp_path / "missing.fmu")
    broken = tmp_path / "broken.fmu"
    with zipfile.ZipFile(broken, "w") as z:
        z.writestr("modelDescription.xml", "<fmiModelDescription fmiVersion='2.0'")
    with pytest.raises(FMUError, match="modelDescription"):
        FMUComponent(broken)
    # modelDescription.xml reads fine, the binary is damaged: one FMUError, not a zlib/zipfile one
    damaged = tmp_path / "damaged.fmu"
    with zipfile.ZipFile(PLANT_FMU) as src, zipfile.ZipFile(damaged, "w", zipfile.ZIP_STORED) as dst:
        for item in src.infolist():
            dst.writestr(item.filename, src.read(item.filename))
        so = dst.getinfo("binaries/linux64/ROVPlant.so")
    data = bytearray(damaged.read_bytes())
    at = so.header_offset + 30 + len(so.filename) + 1000
    data[at] ^= 0xFF
    damaged.write_bytes(bytes(data))
    with pytest.raises(FMUError, match="extract failed"):
        FMUComponent(damaged, validate=False)


def test_variables_by_name() -> None:
    with FMUComponent(PLANT_FMU, "plant") as plant:
        assert plant.causality("x") == "output" and plant.kind("fault_thruster") == "Integer"
        assert plant.start_value("p1") == pytest.approx(3000.0)
        with pytest.raises(FMUError, match="no variable named 'p10'"):
            plant.variable("p10")
        plant.setup(0.0, 1.0, {"x0": 0.25, "fault_thruster": 3})
        plant.exit_initialization()
        assert plant.get_value("x") == 0.25 and plant.get_value("fault_thruster") == 3


def test_python_backend_loop_is_unrolled_native_calls() -> None:
    ctrl = LawController(law)
    with FMUComponent(PLANT_FMU, "plant") as plant, ctrl:
        m = Master([ctrl, plant], ROV_CONNECTIONS, order=["controller", "plant"], backend="python")
        m.run(0.1, 0.01)
        src = m.backend.source  # type: ignore[attr-defined]
    assert isinstance(m.backend, PythonBackend)
    # plant ops call the FMU's symbols directly: SetReal, DoStep, GetReal (+ Boolean) per step
    assert src.count("P.value =") >= 3 and "T, H, 1)" in src


def _probe_run(conns: list[Connection]):
    seen: list[tuple[float, float]] = []

    class Probe(LawController):
        def stepper(self):
            inner = super().stepper()

            def step(t: float, h: float) -> None:
                seen.append((self.inp["x"], self.inp["y"]))
                inner(t, h)
            return step

    ctrl = Probe(law)
    conns = conns + [Connection("plant", "phi", "controller", "phi")] + \
        [c for c in ROV_CONNECTIONS if c.src == "controller"]
    with FMUComponent(PLANT_FMU, "plant") as plant, ctrl:
        m = Master([ctrl, plant], conns, order=["controller", "plant"], backend="python")
        r = m.run(0.5, 0.01, 0.0, {"plant": {"x0": 0.5, "y0": -0.25}})
        functions = {op.function for op in m.backend.plan.ops}  # type: ignore[attr-defined]
    assert r.completed
    return r, np.array(seen), functions


def test_crossed_inputs_get_their_own_column_order() -> None:
    r, got, functions = _probe_run([Connection("plant", "y", "controller", "x"),
                                    Connection("plant", "x", "controller", "y")])
    assert "gather" not in functions  # the column layout follows the destination's input order
    np.testing.assert_array_equal(got[:, 0], r["plant.y"][:-1])
    np.testing.assert_array_equal(got[:, 1], r["plant.x"][:-1])


def test_one_output_driving_two_inputs_is_gathered() -> None:
    r, got, functions = _probe_run([Connection("plant", "x", "controller", "x"),
                                    Connection("plant", "x", "controller", "y")])
    assert "gather" in functions
    np.testing.assert_array_equal(got[:, 0], r["plant.x"][:-1])
    np.testing.assert_array_equal(got[:, 1], r["plant.x"][:-1])


def test_fmu_messages_after_another_instance_was_dropped_reach_their_logger() -> None:
    """fmpy's logger proxy keeps the last registered Python logger for the whole process: a logger
    owned by a dropped instance was called after it was freed (a segfault). Run in a child."""
    import subprocess
    import sys
    script = f"""
import gc, logging, math
logging.basicConfig(level=logging.WARNING, format="%(name)s|%(message)s")
from cosim.fmu import FMUComponent
a = FMUComponent({str(PLANT_FMU)!r}, "first")
a.setup(0.0, 1.0, {{}})
a.exit_initialization()
b = FMUComponent({str(PLANT_FMU)!r}, "second")
b.close()
del b
gc.collect()
junk = [bytearray(4096) for _ in range(20000)]   # reuse the memory a freed callback had
try:
    a.set_value("T1", math.inf)
except Exception as e:
    print(type(e).__name__)
a.close()
"""
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "FMUError"
    assert any(ln.startswith("cosim.fmu.first|") and "T1" in ln for ln in p.stderr.splitlines()), p.stderr


def test_fmu_messages_arrive_unescaped(caplog: pytest.LogCaptureFixture) -> None:
    """The FMU writes '%' as '%%' and '#' as '##' (FMI 2.0 section 2.1.5); the log shows them once."""
    caplog.set_level(logging.DEBUG, logger="cosim.fmu")
    with FMUComponent(PLANT_FMU, "p#1 100%", logging_on=True):
        pass
    texts = [r.getMessage() for r in caplog.records if r.name == "cosim.fmu.p#1 100%"]
    assert any("instance 'p#1 100%'" in t for t in texts), texts


@pytest.mark.parametrize("stop", [float("inf"), float("nan"), 1e308])
def test_a_horizon_that_is_no_number_of_steps_is_a_cosim_error(stop: float) -> None:
    """Library callers skip the scenario validation: the master itself refuses, before any buffer."""
    ctrl = LawController(law)
    with FMUComponent(PLANT_FMU, "plant") as plant, ctrl:
        m = Master([ctrl, plant], ROV_CONNECTIONS, order=["controller", "plant"])
        with pytest.raises(CosimError):
            m.run(stop, 1e-300 if stop == 1e308 else 0.01)


def test_a_failure_is_timed_from_the_start_time() -> None:
    """A run that starts at 10 s and fails at its 50th step failed at 10.5 s, not at 0.5 s."""
    raised = FMUError("controller", "law")

    def law_failing(t: float, x: float) -> float:
        if t >= 10.5 - 1e-12:
            raise raised
        return law(t, x)
    r, _ = _run("gauss-seidel", law_fn=law_failing, start=10.0, stop=12.0)
    assert not r.completed and r.steps_done == 50 and r.time[-1] == pytest.approx(10.5)
    assert raised.time == pytest.approx(10.5) and "at t=10.5 s" in r.stop_message()


@pytest.mark.parametrize("record_every", [0, -3, 2.5, True])
def test_a_recording_interval_that_is_no_whole_number_of_steps_is_refused(record_every: object) -> None:
    ctrl = LawController(law)
    with FMUComponent(PLANT_FMU, "plant") as plant, ctrl:
        m = Master([ctrl, plant], ROV_CONNECTIONS, order=["controller", "plant"])
        with pytest.raises(CosimError, match="record_every must be a whole number >= 1"):
            m.run(1.0, 0.01, record_every=record_every)  # type: ignore[arg-type]
