"""The compiled stepping loop gives bit-identical results to the master's Python loop.

Same FMUs, same scenario (a stuck thruster mid-run, so the FDI path is exercised), both exchange
schemes: every recorded column, Real and Integer/Boolean, must be equal bit for bit, and an FMU
failure in the middle of a run must stop both loops at the same step with the same record.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmi_support import private_fmu_copies

from cosim.fastloop import CompiledBackend, available, library_path
from cosim.fmu import FMUComponent
from cosim.master import Master, PythonBackend
from cosim.system import CONTROLLER, PLANT, ROV_CONNECTIONS


PARAMS = {PLANT: {"fault_thruster": 2, "fault_type": 1, "fault_time": 20.0, "fault_value": 2000.0,
                  "p1": 3300.0, "p2": 887.7, "Vcx": 0.1, "Vcy": 0.1},
          CONTROLLER: {"Vcx": 0.1, "Vcy": 0.1}}


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return private_fmu_copies(tmp_path_factory.mktemp("fmus"))


def run(fmus: tuple[Path, Path], backend, exchange: str, stop: float = 30.0, h: float = 0.01,
        progress=None):
    with FMUComponent(fmus[0], PLANT) as p, FMUComponent(fmus[1], CONTROLLER) as c:
        m = Master([p, c], ROV_CONNECTIONS, exchange=exchange, order=[CONTROLLER, PLANT],
                   backend=backend)
        return m, m.run(stop, h, parameters=PARAMS, progress=progress, chunk=500)


def test_the_compiled_loop_builds_here() -> None:
    assert available()
    assert library_path().is_file()


@pytest.mark.parametrize("exchange", ["gauss-seidel", "jacobi"])
def test_compiled_loop_is_bit_identical_to_the_python_loop(fmus, exchange: str) -> None:
    m_py, ref = run(fmus, PythonBackend(), exchange)
    m_c, res = run(fmus, CompiledBackend(), exchange)
    assert m_c.backend.active == "compiled"      # it really ran in C, no silent fallback
    assert ref.completed and res.completed
    assert ref.columns.keys() == res.columns.keys()
    assert len(ref.columns) > 20                 # every output of both FMUs is recorded
    for key in ref.columns:
        assert ref[key].dtype == res[key].dtype, key
        assert np.array_equal(ref[key], res[key]), f"{key} differs ({exchange})"
    np.testing.assert_array_equal(ref.time, res.time)
    # the run did what the scenario says: T2 stuck at 2000 N from 20 s, detected and isolated
    assert res[f"{CONTROLLER}.fault_thruster"][-1] == 2
    assert res[f"{PLANT}.T2_actual"][-1] == 2000.0


def test_fmu_failure_stops_both_loops_at_the_same_step_with_the_same_record(fmus) -> None:
    outcomes = []
    for backend in (PythonBackend(), CompiledBackend()):
        comps = {}

        def progress(done: int, total: int) -> None:
            if done == 1000:  # the plant leaves its stepping state: its next call is illegal
                comps["plant"]._raw("fmi2Terminate")

        with FMUComponent(fmus[0], PLANT) as p, FMUComponent(fmus[1], CONTROLLER) as c:
            comps["plant"] = p
            m = Master([p, c], ROV_CONNECTIONS, order=[CONTROLLER, PLANT], backend=backend)
            outcomes.append(m.run(30.0, 0.01, parameters=PARAMS, progress=progress, chunk=500))
    ref, res = outcomes
    assert not ref.completed and not res.completed
    assert ref.steps_done == res.steps_done == 1000
    assert ref.stopped_in == res.stopped_in == PLANT
    assert str(ref.error) == str(res.error)
    assert "fmi2Error" in str(res.error)
    for key in ref.columns:
        assert np.array_equal(ref[key], res[key]), key


def test_master_steps_fmus_through_the_compiled_loop_by_default(fmus) -> None:
    """The speed users get from `rov-cosim run` without options: "auto" is the compiled loop."""
    with FMUComponent(fmus[0], PLANT) as p, FMUComponent(fmus[1], CONTROLLER) as c:
        m = Master([p, c], ROV_CONNECTIONS, order=[CONTROLLER, PLANT])
        r = m.run(1.0, 0.01, parameters=PARAMS)
    assert r.completed
    assert m.backend.active == "compiled"
