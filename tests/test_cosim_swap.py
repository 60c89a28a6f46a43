"""Swap test: the plant FMU replaced by an independent Python implementation of the same interface
(cosim.pyplant, written from DESIGN §3); the closed loop with ROVController.fmu still meets the
paper-scenario figures of the controller issue."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cosim.fmu import FMUComponent
from cosim.pyplant import PythonPlant
from cosim.results import summarize
from cosim.run import simulate
from cosim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
PLANT, CTRL = ROOT / "build" / "ROVPlant.fmu", ROOT / "build" / "ROVController.fmu"


@pytest.mark.skipif(not PLANT.is_file(), reason="build/ROVPlant.fmu not built")
@pytest.mark.parametrize("fault_type, tol", [(1, 1e-9), (2, 1e-5)])
def test_python_plant_matches_the_fmu_open_loop(fault_type: int, tol: float) -> None:
    """Same inputs, same parameters: the two implementations agree (so swapping is meaningful)."""
    par = {"fault_thruster": 3, "fault_type": fault_type, "fault_time": 1.005, "fault_value": -1500.0,
           "fault_tau": 0.5, "p1": 3300.0, "p7": 800.0, "Vcx": 0.2, "Vcy": -0.1, "phi0": 0.3}
    traj = {}
    for kind in ("fmu", "python"):
        comp = FMUComponent(PLANT, "plant") if kind == "fmu" else PythonPlant()
        with comp:
            comp.setup(0.0, 5.0, par)
            for j, v in enumerate((400.0, -200.0, 300.0, 3500.0), start=1):  # T4 above T_max: saturated
                comp.set_value(f"T{j}", v)
            comp.exit_initialization()
            step = comp.stepper()
            rows = []
            for n in range(300):
                step(n * 0.01, 0.01)
                rows.append([comp.get_value(v) for v in ("x", "y", "phi", "x_dot", "phi_dot", "T3_actual",
                                                         "T4_actual")])
            traj[kind] = np.array(rows)
    assert np.max(np.abs(traj["fmu"] - traj["python"])) < tol * 3000
    assert np.max(np.abs(traj["fmu"][:, :5] - traj["python"][:, :5])) < tol
    assert traj["python"][-1, 6] == 3000.0           # saturation
    if fault_type == 1:
        assert traj["python"][-1, 5] == -1500.0      # stuck thruster (11)


@pytest.mark.skipif(not PLANT.is_file(), reason="build/ROVPlant.fmu not built")
def test_python_plant_has_the_fmus_measured_outputs() -> None:
    """Every measured output of the FMU (positions and the velocity channels) exists in the Python
    plant and, the sensor being off there, equals the true state it measures, as the FMU's does."""
    with FMUComponent(PLANT, "plant") as fmu:
        measured = [n for n in fmu.variable_names if n.endswith("_meas")]
    true = {"x_meas": "x", "y_meas": "y", "phi_meas": "phi", "xdot_meas": "x_dot", "ydot_meas": "y_dot",
            "phidot_meas": "phi_dot"}
    assert sorted(measured) == sorted(true)
    p = PythonPlant()
    with p:
        p.setup(0.0, 1.0, {"x_dot0": 0.2, "phi_dot0": -0.1})
        p.set_value("T1", 800.0)
        p.exit_initialization()
        p.stepper()(0.0, 0.05)
        for m, t in true.items():
            assert p.causality(m) == "output" and p.get_value(m) == p.get_value(t)
        assert p.get_value("ydot_meas") != 0.0


@pytest.mark.skipif(not CTRL.is_file(), reason="build/ROVController.fmu not built")
def test_controller_fmu_with_python_plant_meets_paper_figures() -> None:
    sc = load_scenario()
    r = simulate(sc, controller=CTRL, plant_factory=lambda: PythonPlant(h_max=2e-3))
    assert r.completed, r.stop_message()
    t = r.time
    x, y, phi = r["plant.x"], r["plant.y"], r["plant.phi"]
    pre = (t >= 40.0) & (t < 70.0)
    post = t >= 100.0
    for mask in (pre, post):
        assert np.max(np.abs(x[mask] - 1.0)) <= 0.01
        assert np.max(np.abs(y[mask] - 1.0)) <= 0.01
        assert np.max(np.abs(phi[mask] - math.radians(30.0))) <= math.radians(0.5)
    t_det = r["controller.t_detect"][-1]
    assert 70.0 <= t_det <= 70.2
    assert r["controller.fault_thruster"][-1] == 2
    assert r["controller.t_isolate"][-1] >= t_det
    s = summarize(r, sc.with_overrides(step=r.step_size))
    assert all(v is True for v in s["checks"].values()), s["checks"]


@pytest.mark.skipif(not CTRL.is_file(), reason="build/ROVController.fmu not built")
def test_a_plant_without_nominal_values_is_refused_by_name() -> None:
    from cosim.errors import SystemDescriptionError

    class Unknowing(PythonPlant):
        def start_value(self, name: str) -> None:
            return None

    with pytest.raises(SystemDescriptionError, match="plant: no start value for p1"):
        simulate(load_scenario(), controller=CTRL, plant_factory=Unknowing)
