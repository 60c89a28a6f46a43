"""Velocity aiding end to end (issue 9): the plant's measured velocities reach the controller where
both FMUs have them, and with them a stuck thruster at the design point's 2 cm / 0.1 deg is
isolated in a fraction of the position-only time with a post-fault deviation of centimetres.

The controller core's own checks (the update, the unused input, the covariance) are in
tests/c/test_controller_core.c; the plant's velocity channels in tests/test_plant_sensor.py.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cosim.fmu import FMUComponent
from cosim.master import Master
from cosim.system import CONTROLLER, PLANT, ROV_CONNECTIONS, VELOCITY_CONNECTIONS, connections_of, rov_connections
from fmi_support import private_fmu_copies

T_FAULT = 30.0
SIGMA_XY, SIGMA_PHI = 0.02, math.radians(0.1)      # the design point
SIGMA_V, SIGMA_R = 0.03, math.radians(0.1)         # a DVL-aided INS's velocity and a gyro's rate


def test_velocity_connections_need_both_ends() -> None:
    everything = rov_connections(lambda inst, var, caus: True)
    assert everything == ROV_CONNECTIONS + VELOCITY_CONNECTIONS
    assert [str(c) for c in VELOCITY_CONNECTIONS] == [
        "plant.xdot_meas -> controller.xdot", "plant.ydot_meas -> controller.ydot",
        "plant.phidot_meas -> controller.phidot"]
    # a plant of another toolchain without velocity outputs, or a controller without the inputs
    assert rov_connections(lambda inst, var, caus: not var.endswith("dot_meas")) == ROV_CONNECTIONS
    assert rov_connections(lambda inst, var, caus: inst == PLANT or not var.endswith("dot")) == ROV_CONNECTIONS
    # a same-named variable that is not an input (another toolchain's output xdot) is not driven
    assert rov_connections(lambda inst, var, caus: caus == "output") == ROV_CONNECTIONS
    with pytest.raises(TypeError):
        rov_connections(True)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return private_fmu_copies(tmp_path_factory.mktemp("fmus"))


def _run(fmus: tuple[Path, Path], aided: bool) -> dict[str, float]:
    """T2 stuck at +2000 N at 30 s in station keeping at 2 cm / 0.1 deg, 10 ms Gauss-Seidel; with
    aided the plant measures velocity and the controller is told its noise."""
    plant_par: dict[str, float | int] = dict(
        fault_thruster=2, fault_type=1, fault_time=T_FAULT, fault_value=2000.0, sensor_seed=7,
        sensor_sigma_x=SIGMA_XY, sensor_sigma_y=SIGMA_XY, sensor_sigma_phi=SIGMA_PHI)
    ctrl_par: dict[str, float | int] = {}
    if aided:
        plant_par.update(sensor_sigma_xdot=SIGMA_V, sensor_sigma_ydot=SIGMA_V, sensor_sigma_phidot=SIGMA_R)
        ctrl_par.update(sigma_vel1=SIGMA_V, sigma_vel2=SIGMA_V, sigma_vel3=SIGMA_R)
    with FMUComponent(fmus[0], PLANT) as p, FMUComponent(fmus[1], CONTROLLER) as c:
        comps = {PLANT: p, CONTROLLER: c}
        conns = connections_of(comps)
        assert len(conns) == len(ROV_CONNECTIONS) + 3, "the built FMUs have velocity aiding"
        master = Master([p, c], conns, order=[CONTROLLER, PLANT],
                        record={PLANT: ["x", "y", "phi", "xdot_meas"],
                                CONTROLLER: ["t_detect", "t_isolate", "fault_thruster"]})
        r = master.run(40.0, 0.01, parameters={PLANT: plant_par, CONTROLLER: ctrl_par})
    t = np.asarray(r.time)
    after = t >= T_FAULT
    x_ref, y_ref = 1.0, 1.0   # the controller's default set point
    dev = np.hypot(np.asarray(r[f"{PLANT}.x"]) - x_ref, np.asarray(r[f"{PLANT}.y"]) - y_ref)
    return {"detect": float(r[f"{CONTROLLER}.t_detect"][-1]) - T_FAULT,
            "isolate": float(r[f"{CONTROLLER}.t_isolate"][-1]) - T_FAULT,
            "thruster": float(r[f"{CONTROLLER}.fault_thruster"][-1]),
            "deviation": float(dev[after].max()), "settled": float(dev[(t > 20.0) & (t < T_FAULT)].max()),
            "v_meas_std": float(np.std(np.diff(np.asarray(r[f"{PLANT}.xdot_meas"])[(t > 20.0) & (t < T_FAULT)])))}


def test_a_stuck_thruster_with_velocity_aiding(fmus) -> None:
    plain, aided = _run(fmus, aided=False), _run(fmus, aided=True)
    # the velocity measurement is on in the aided run only (the std of its sample-to-sample change
    # is sqrt(2) sigma; without noise the true velocity changes by far less)
    assert aided["v_meas_std"] == pytest.approx(math.sqrt(2) * SIGMA_V, rel=0.15)
    assert plain["v_meas_std"] < 0.1 * SIGMA_V
    assert plain["thruster"] == aided["thruster"] == 2
    # station keeping before the fault: within 5 sigma of the position noise either way
    assert aided["settled"] < 5 * SIGMA_XY and plain["settled"] < 5 * SIGMA_XY
    # detection and isolation: a fraction of the position-only delays
    assert 0.0 < aided["detect"] < 0.1 and aided["isolate"] < 0.3, aided
    assert aided["isolate"] < 0.6 * plain["isolate"], (aided, plain)
    # the post-fault excursion: the 0.3 m met with room; position-only is several times more
    assert aided["deviation"] < 0.15 and aided["deviation"] < 0.5 * plain["deviation"], (aided, plain)


def test_the_shipped_ssp_connects_the_velocities() -> None:
    from cosim.ssp import read_ssp
    ssp = Path(__file__).resolve().parents[1] / "build" / "rov_system.ssp"
    if not ssp.is_file():
        pytest.skip("build/rov_system.ssp not built")
    conns = {str(c) for c in read_ssp(ssp).connections}
    assert {str(c) for c in ROV_CONNECTIONS + VELOCITY_CONNECTIONS} <= conns
