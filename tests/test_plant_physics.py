"""Physics of the ROV plant against an independent solution of eq. (1)-(2), (11), (12).

The reference below re-implements the model of shared/DESIGN.md section 3 in numpy and integrates
it with scipy's DOP853 at rtol 1e-11 / atol 1e-12, piecewise between every input change, the fault
time and every communication point, so no discontinuity is ever stepped over.  It never calls the
C code.  The plant under test is build/ROVPlant.fmu driven through fmpy (Co-Simulation and Model
Exchange) or, when PLANT_BACKEND=c-core, the plain C core through a ctypes shim.
"""

from __future__ import annotations

import ctypes
import logging
import math
import os
import shutil
import subprocess
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Protocol, Sequence

import numpy as np
import pytest
from scipy.integrate import solve_ivp

log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[1]
FMU_PATH = ROOT / "build" / "ROVPlant.fmu"
STATE_NAMES = ("x", "y", "phi", "x_dot", "y_dot", "phi_dot")
THRUST_INPUTS = ("T1", "T2", "T3", "T4")
THRUST_OUTPUTS = ("T1_actual", "T2_actual", "T3_actual", "T4_actual")
ALPHA = math.pi / 4.0  # a of eq. (2)

# ---------------------------------------------------------------------------------------------
# Scenario description
# ---------------------------------------------------------------------------------------------

NOMINAL = {
    "p1": 3000.0, "p2": 807.0, "p3": 1345.0, "p4": 10.8, "p5": 923.0,
    "p6": 1000.0, "p7": 738.0, "p8": 336.0, "p9": 50.0,
}


@dataclass(frozen=True)
class Fault:
    thruster: int = 0  # 1..4, 0 = none
    type: int = 0  # 1 abrupt (11), 2 incipient (12)
    time: float = 0.0
    value: float = 0.0
    tau: float = 1.0


@dataclass(frozen=True)
class Scenario:
    params: dict[str, float]  # p1..p9
    Vc: tuple[float, float]
    d_a: float
    T_max: float
    z0: tuple[float, ...]
    # (t_k, [T1..T4]) with t_0 = 0: command held on [t_k, t_{k+1})
    schedule: tuple[tuple[float, tuple[float, float, float, float]], ...]
    t_end: float
    fault: Fault = field(default_factory=Fault)
    h_max: float = 1e-3

    def command_at(self, t: float, left: bool = False) -> np.ndarray:
        """Command held at t; with left=True the one held just before t (T(t^-))."""
        current = self.schedule[0][1]
        for t_k, T in self.schedule:
            # communication points come from k * h: 73 * 0.1 is 7.300000000000001, still 7.3
            same = abs(t_k - t) <= 1e-9
            if (t_k < t and not same) or (same and not left):
                current = T
        return np.array(current, dtype=float)

    def fmu_start_values(self) -> dict[str, float | int]:
        values: dict[str, float | int] = dict(self.params)
        values.update(Vcx=self.Vc[0], Vcy=self.Vc[1], d_a=self.d_a, T_max=self.T_max,
                      h_max=self.h_max, fault_thruster=self.fault.thruster,
                      fault_type=self.fault.type, fault_time=self.fault.time,
                      fault_value=self.fault.value, fault_tau=self.fault.tau)
        for name, value in zip(STATE_NAMES, self.z0):
            values[f"{name}0"] = value
        return values


def perturbed(sign: float) -> dict[str, float]:
    """Nominal p1..p9 off by 10 %, alternating in sign (sign = +1 starts with +10 % on p1)."""
    return {name: value * (1.0 + 0.1 * sign * (-1) ** i)
            for i, (name, value) in enumerate(NOMINAL.items())}


D_A = (0.8 + 0.5) * math.sin(ALPHA)

# Commands change on a 0.1 s grid; 3500 and -3200 exceed T_max and are saturated.
OPEN_LOOP_SCHEDULE = (
    (0.0, (500.0, 1500.0, -800.0, 2500.0)),
    (2.0, (3500.0, -1000.0, 2000.0, -500.0)),
    (4.5, (-2000.0, 2500.0, 1000.0, 1000.0)),
    (7.3, (0.0, -3200.0, 1500.0, 2800.0)),
    (10.0, (1000.0, 1000.0, 1000.0, 1000.0)),
)

FAULT_CASES = {
    "none": Fault(),
    # t_j inside the 0.1 s communication step [5.0, 5.1]
    "abrupt_stuck": Fault(thruster=2, type=1, time=5.05, value=2000.0),
    # t_j on a communication point, T-bar = 0
    "abrupt_dead": Fault(thruster=3, type=1, time=3.0, value=0.0),
    # t_j inside [6.1, 6.2]; T_4(t_j^-) = 1000 N drifts to -1500 N
    "incipient": Fault(thruster=4, type=2, time=6.123, value=-1500.0, tau=1.5),
}


def open_loop_scenario(fault: Fault, sign: float) -> Scenario:
    return Scenario(params=perturbed(sign), Vc=(0.12 * sign, 0.09), d_a=D_A * (1 + 0.05 * sign),
                    T_max=3000.0, z0=(0.2, -0.1, 0.3 * sign, 0.05, 0.0, -0.02),
                    schedule=OPEN_LOOP_SCHEDULE, t_end=12.0, fault=fault)


# ---------------------------------------------------------------------------------------------
# Independent reference: eq. (1), (2), saturation, (11), (12) in numpy + solve_ivp
# ---------------------------------------------------------------------------------------------

def reference_thrust(sc: Scenario, t: float, command: np.ndarray, faulted: bool) -> np.ndarray:
    T = np.clip(command, -sc.T_max, sc.T_max)
    f = sc.fault
    if faulted and f.thruster and f.type:
        j = f.thruster - 1
        if f.type == 1:  # eq. (11)
            T[j] = f.value
        else:  # eq. (12), T_pre = T_j(t_j^-) after saturation
            T_pre = min(max(sc.command_at(f.time, left=True)[j], -sc.T_max), sc.T_max)
            T[j] = T_pre + (f.value - T_pre) * (1.0 - math.exp(-(t - f.time) / f.tau))
    return T


def reference_rhs(sc: Scenario, z: np.ndarray, T: np.ndarray) -> np.ndarray:
    p = sc.params
    Vcx, Vcy = sc.Vc
    Vc_abs = math.hypot(Vcx, Vcy)
    phi_c = math.atan2(Vcy, Vcx)
    x, y, phi, xd, yd, phid = z
    S = T[0] + T[1] + T[2] + T[3]
    B = -T[0] - T[1] + T[2] + T[3]
    C = -T[0] + T[1] - T[2] + T[3]
    Tx = math.cos(phi) * S * math.cos(ALPHA) - math.sin(phi) * B * math.sin(ALPHA)
    Ty = math.sin(phi) * S * math.cos(ALPHA) + math.cos(phi) * B * math.sin(ALPHA)
    Mz = C * sc.d_a
    Vx, Vy = xd - Vcx, yd - Vcy
    V_abs = math.hypot(Vx, Vy)
    c, s = abs(math.cos(phi)), abs(math.sin(phi))
    xdd = (Tx - (p["p2"] * c + p["p3"] * s) * Vx * V_abs - p["p4"] * x
           + p["p5"] * Vcx * Vc_abs) / p["p1"]
    ydd = (Ty - (p["p2"] * s + p["p3"] * c) * Vy * V_abs - p["p4"] * y
           + p["p5"] * Vcy * Vc_abs) / p["p1"]
    phidd = (Mz - p["p7"] * phid * abs(phid) - p["p8"] * Vc_abs ** 2 * math.sin((phi - phi_c) / 2)
             - p["p9"]) / p["p6"]
    return np.array([xd, yd, phid, xdd, ydd, phidd])


def reference_solution(sc: Scenario, times: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """States at `times` and actual thrusts T(t^-) there (what the FMU reports after a step)."""
    f = sc.fault
    has_fault = bool(f.thruster and f.type)
    def snap(t: float) -> float:
        return round(float(t), 9)

    breaks = {snap(t) for t in times} | {snap(t) for t, _ in sc.schedule}
    if has_fault and 0.0 < f.time < sc.t_end:
        breaks.add(f.time)
    grid = sorted(b for b in breaks if 0.0 <= b <= sc.t_end)
    z = np.array(sc.z0, dtype=float)
    at: dict[float, np.ndarray] = {grid[0]: z.copy()}
    for a, b in zip(grid[:-1], grid[1:]):
        command = sc.command_at(a)
        faulted = has_fault and a >= f.time

        def rhs(t: float, zz: np.ndarray) -> np.ndarray:
            return reference_rhs(sc, zz, reference_thrust(sc, t, command, faulted))

        sol = solve_ivp(rhs, (a, b), z, method="DOP853", rtol=1e-11, atol=1e-12)
        if not sol.success:
            raise RuntimeError(f"reference solve_ivp failed on [{a}, {b}]: {sol.message}")
        z = sol.y[:, -1]
        at[b] = z.copy()
    states = np.array([at[snap(t)] for t in times])
    thrusts = np.array([reference_thrust(sc, t, sc.command_at(t, left=True),
                                         has_fault and t >= f.time) for t in times])
    return states, thrusts


# ---------------------------------------------------------------------------------------------
# Plant under test
# ---------------------------------------------------------------------------------------------

class PlantRun(Protocol):
    def __call__(self, sc: Scenario, comm_step: float) -> tuple[np.ndarray, np.ndarray,
                                                                np.ndarray]: ...


def communication_times(sc: Scenario, comm_step: float) -> np.ndarray:
    n = round(sc.t_end / comm_step)
    assert abs(n * comm_step - sc.t_end) < 1e-9 * sc.t_end, "t_end must be a multiple of the step"
    return np.arange(n + 1) * comm_step  # from an integer counter, never t += h


def check_schedule_on_grid(sc: Scenario, comm_step: float) -> None:
    for t_k, _ in sc.schedule:
        k = round(t_k / comm_step)
        assert abs(k * comm_step - t_k) < 1e-9, f"input change at {t_k} off the {comm_step} grid"


@dataclass(frozen=True)
class ExtractedFmu:
    """A private snapshot of build/ROVPlant.fmu (others may rebuild build/ while tests run)."""
    unzipdir: Path
    model_description: object


def extract_fmu(tmpdir: Path) -> ExtractedFmu:
    from fmpy import extract, read_model_description

    if not FMU_PATH.exists():
        pytest.fail(f"{FMU_PATH} missing: build it with "
                    "`.venv/bin/python fmus/build.py --out build`")
    snapshot = tmpdir / FMU_PATH.name
    shutil.copyfile(FMU_PATH, snapshot)
    unzipdir = Path(extract(str(snapshot), unzipdir=str(tmpdir / "unzipped")))
    return ExtractedFmu(unzipdir=unzipdir, model_description=read_model_description(str(snapshot)))


def fmu_cs_runner(fmu_files: ExtractedFmu) -> PlantRun:
    """Co-Simulation through fmpy's FMU2Slave: inputs set at t_k, then doStep(t_k, h)."""
    from fmpy.fmi2 import FMU2Slave

    md = fmu_files.model_description
    variables = {v.name: v for v in md.modelVariables}
    vr_in = [variables[n].valueReference for n in THRUST_INPUTS]
    vr_out = [variables[n].valueReference for n in STATE_NAMES + THRUST_OUTPUTS]

    def run(sc: Scenario, comm_step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        check_schedule_on_grid(sc, comm_step)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(fmu_files.unzipdir),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plant")
        times = communication_times(sc, comm_step)
        states = np.empty((len(times), 6))
        thrusts = np.empty((len(times), 4))
        try:
            fmu.instantiate()
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            for name, value in sc.fmu_start_values().items():
                var = variables[name]
                if var.type == "Integer":
                    fmu.setInteger([var.valueReference], [int(value)])
                else:
                    fmu.setReal([var.valueReference], [float(value)])
            fmu.exitInitializationMode()
            for k, t in enumerate(times):
                out = fmu.getReal(vr_out)
                states[k] = out[:6]
                thrusts[k] = out[6:]
                if k + 1 < len(times):
                    fmu.setReal(vr_in, list(sc.command_at(t)))
                    fmu.doStep(currentCommunicationPoint=t, communicationStepSize=comm_step)
            fmu.terminate()
        finally:
            fmu.freeInstance()
        return times, states, thrusts

    return run


class _SensorParams(ctypes.Structure):
    _fields_ = [("sigma", ctypes.c_double * 6), ("bias", ctypes.c_double * 6), ("period", ctypes.c_double),
                ("seed", ctypes.c_int64)]


class _Params(ctypes.Structure):
    _fields_ = ([(f"p{i}", ctypes.c_double) for i in range(1, 10)]
                + [("Vcx", ctypes.c_double), ("Vcy", ctypes.c_double), ("d_a", ctypes.c_double),
                   ("T_max", ctypes.c_double), ("z0", ctypes.c_double * 6),
                   ("fault_thruster", ctypes.c_int), ("fault_type", ctypes.c_int),
                   ("fault_time", ctypes.c_double), ("fault_value", ctypes.c_double),
                   ("fault_tau", ctypes.c_double), ("h_max", ctypes.c_double),
                   ("sensor", _SensorParams)])


class _Plant(ctypes.Structure):
    _fields_ = [("par", _Params), ("t", ctypes.c_double), ("z", ctypes.c_double * 6),
                ("T_cmd", ctypes.c_double * 4), ("T_pre", ctypes.c_double), ("t_start", ctypes.c_double),
                ("sensor_k", ctypes.c_double), ("meas", ctypes.c_double * 6), ("fault_latched", ctypes.c_int)]


def c_core_runner(tmpdir: Path) -> PlantRun:
    """The C core without the FMI layer, through ctypes (PLANT_BACKEND=c-core)."""
    lib_path = tmpdir / "librov_plant.so"
    subprocess.run(["gcc", "-std=c99", "-O2", "-shared", "-fPIC", str(ROOT / "plant_c" /
                    "rov_plant.c"), "-lm", "-o", str(lib_path)], check=True)
    lib = ctypes.CDLL(str(lib_path))
    lib.rov_plant_step.restype = ctypes.c_int
    lib.rov_plant_step.argtypes = [ctypes.POINTER(_Plant), ctypes.c_double]
    lib.rov_plant_init.argtypes = [ctypes.POINTER(_Plant), ctypes.POINTER(_Params),
                                   ctypes.c_double]
    lib.rov_plant_check_params.argtypes = [ctypes.POINTER(_Params), ctypes.c_char_p,
                                           ctypes.c_size_t]
    lib.rov_plant_actual_thrust.argtypes = [ctypes.POINTER(_Plant), ctypes.c_double,
                                            ctypes.c_double * 4]

    def run(sc: Scenario, comm_step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        check_schedule_on_grid(sc, comm_step)
        par = _Params()
        lib.rov_plant_default_params(ctypes.byref(par))
        for name, value in sc.fmu_start_values().items():
            if name.endswith("0") and name[:-1] in STATE_NAMES:
                par.z0[STATE_NAMES.index(name[:-1])] = value
            else:
                setattr(par, name, value)
        msg = ctypes.create_string_buffer(200)
        if lib.rov_plant_check_params(ctypes.byref(par), msg, 200) != 0:
            raise ValueError(msg.value.decode())
        m = _Plant()
        lib.rov_plant_init(ctypes.byref(m), ctypes.byref(par), 0.0)
        times = communication_times(sc, comm_step)
        states = np.empty((len(times), 6))
        thrusts = np.empty((len(times), 4))
        T_act = (ctypes.c_double * 4)()
        for k, t in enumerate(times):
            states[k] = list(m.z)
            lib.rov_plant_actual_thrust(ctypes.byref(m), m.t, T_act)
            thrusts[k] = list(T_act)
            if k + 1 < len(times):
                m.T_cmd[:] = list(sc.command_at(t))
                m.t = t  # the communication point is the time base, as in the FMU
                if lib.rov_plant_step(ctypes.byref(m), comm_step) != 0:
                    raise RuntimeError(f"rov_plant_step failed at t = {t}")
        return times, states, thrusts

    return run


@pytest.fixture(scope="module")
def plant_fmu(tmp_path_factory: pytest.TempPathFactory) -> ExtractedFmu:
    return extract_fmu(tmp_path_factory.mktemp("rovplant_fmu"))


@pytest.fixture(scope="module")
def plant_cs(request: pytest.FixtureRequest,
             tmp_path_factory: pytest.TempPathFactory) -> PlantRun:
    backend = os.environ.get("PLANT_BACKEND", "fmu")
    if backend == "c-core":
        return c_core_runner(tmp_path_factory.mktemp("plant_core"))
    if backend != "fmu":
        raise ValueError(f"PLANT_BACKEND = {backend!r}: expected 'fmu' or 'c-core'")
    return fmu_cs_runner(request.getfixturevalue("plant_fmu"))


# ---------------------------------------------------------------------------------------------
# Tests
# ---------------------------------------------------------------------------------------------

STATE_TOL = 1e-6  # m, rad, m/s, rad/s (issue 2)


@pytest.mark.parametrize("sign", [+1.0, -1.0], ids=["p+10%", "p-10%"])
@pytest.mark.parametrize("case", list(FAULT_CASES))
def test_open_loop_matches_independent_solution(plant_cs: PlantRun, case: str, sign: float,
                                                record_property: Callable[[str, object], None]
                                                ) -> None:
    sc = open_loop_scenario(FAULT_CASES[case], sign)
    times, states, thrusts = plant_cs(sc, 0.1)
    ref_states, ref_thrusts = reference_solution(sc, times)
    err = np.abs(states - ref_states)
    worst = float(err.max())
    k, i = np.unravel_index(np.argmax(err), err.shape)
    record_property("worst_state_error", worst)
    log.info("open loop %s %s: worst state error %.3g (%s at t = %.1f)", case, sign, worst,
             STATE_NAMES[i], times[k])
    assert worst <= STATE_TOL, (f"{case}: {STATE_NAMES[i]} off by {worst:.3g} at t = {times[k]}")
    # Saturation and the fault show in the reported actual thrusts (to rounding of eq. 12's
    # exp); row 0 is before any input was set (T1..T4 start at 0).
    np.testing.assert_allclose(thrusts[1:], ref_thrusts[1:], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(thrusts[0], np.zeros(4))
    # the run is not trivially at rest: it moved and turned
    assert np.ptp(states[:, 0]) > 0.5 and np.ptp(states[:, 2]) > 0.5


def test_fault_changes_the_trajectory(plant_cs: PlantRun) -> None:
    """Each fault case differs from the fault-free run by far more than the tolerance above, so
    the open-loop comparison would notice a fault that was ignored or mistimed by one step."""
    base = plant_cs(open_loop_scenario(FAULT_CASES["none"], 1.0), 0.1)[1]
    for case in ("abrupt_stuck", "abrupt_dead", "incipient"):
        fault = FAULT_CASES[case]
        faulty = plant_cs(open_loop_scenario(fault, 1.0), 0.1)[1]
        assert np.abs(faulty - base).max() > 1e-2, case
        shifted = plant_cs(open_loop_scenario(replace(fault, time=fault.time + 0.05), 1.0), 0.1)[1]
        assert np.abs(shifted - faulty).max() > 1e3 * STATE_TOL, case


def convergence_scenario(h_max: float) -> Scenario:
    # phi stays in (0, pi/2), phi_dot > 0 and V != 0: away from the kinks of |cos phi|, |sin phi|,
    # phi_dot|phi_dot| and |V|, where eq. (1) is not smooth enough to show RK4's order.
    return Scenario(params=perturbed(1.0), Vc=(0.1, 0.1), d_a=D_A, T_max=3000.0,
                    z0=(0.0, 0.0, 0.2, 0.5, 0.3, 0.8),
                    schedule=((0.0, (2500.0, 1700.0, 900.0, 3000.0)),), t_end=1.0, h_max=h_max)


def test_rk4_error_falls_16x_when_h_max_halves(plant_cs: PlantRun,
                                              record_property: Callable[[str, object], None]
                                              ) -> None:
    errors = []
    for h_max in (0.05, 0.025):
        sc = convergence_scenario(h_max)
        times, states, _ = plant_cs(sc, 0.1)
        ref, _ = reference_solution(sc, times)
        assert 0.2 < states[-1, 2] < math.pi / 2 and states[-1, 5] > 0, "left the smooth region"
        errors.append(float(np.abs(states - ref).max()))
    ratio = errors[0] / errors[1]
    record_property("rk4_ratio", ratio)
    log.info("RK4 errors %.3g (h_max 0.05), %.3g (0.025): ratio %.2f", *errors, ratio)
    assert errors[1] > 1e2 * 1e-11, "error too close to the reference's accuracy to mean anything"
    assert 12.0 <= ratio <= 20.0, f"RK4 error ratio {ratio:.2f} (errors {errors})"


def test_result_independent_of_communication_step(plant_cs: PlantRun,
                                                  record_property: Callable[[str, object], None]
                                                  ) -> None:
    # inputs change on the 0.7 s grid common to all four steps; t_j = 2.4567 lies inside a step
    # for each of them; eq. (12) makes the thrust time-varying after it.
    sc = Scenario(params=perturbed(-1.0), Vc=(0.1, -0.05), d_a=D_A, T_max=3000.0,
                  z0=(0.0,) * 6,
                  schedule=((0.0, (1500.0, -400.0, 2200.0, 800.0)),
                            (1.4, (-900.0, 2600.0, 3300.0, -1200.0)),
                            (2.8, (200.0, 200.0, -2500.0, 1800.0))),
                  t_end=4.2, fault=Fault(thruster=1, type=2, time=2.4567, value=-2500.0, tau=0.8))
    common = np.round(np.arange(7) * 0.7, 12)
    results = {}
    for h in (0.001, 0.007, 0.01, 0.1):
        times, states, _ = plant_cs(sc, h)
        idx = [int(round(t / h)) for t in common]
        assert np.allclose(times[idx], common, rtol=0, atol=1e-12)
        results[h] = states[idx]
    worst = max(float(np.abs(results[h] - results[0.001]).max()) for h in results)
    record_property("comm_step_spread", worst)
    log.info("communication-step spread (1, 7, 10, 100 ms): %.3g", worst)
    assert np.ptp(results[0.001][:, 0]) > 0.1
    assert worst <= 1e-9, f"results depend on the communication step by {worst:.3g}"


def _fmpy_input(sc: Scenario) -> np.ndarray:
    """Piecewise-constant input for fmpy: a repeated time stamp marks a step (an input event)."""
    rows = []
    for k, (t_k, T) in enumerate(sc.schedule):
        if k > 0:
            rows.append((t_k, *sc.schedule[k - 1][1]))
        rows.append((t_k, *T))
    rows.append((sc.t_end, *sc.schedule[-1][1]))
    return np.array(rows, dtype=[("time", np.float64)] + [(n, np.float64) for n in THRUST_INPUTS])


@pytest.mark.parametrize("case", list(FAULT_CASES))
def test_model_exchange_cvode_agrees_with_co_simulation(plant_fmu: ExtractedFmu, case: str,
                                                        record_property: Callable[[str, object],
                                                                                  None]) -> None:
    from fmpy import simulate_fmu

    sc = open_loop_scenario(FAULT_CASES[case], 1.0)
    me = simulate_fmu(str(plant_fmu.unzipdir), fmi_type="ModelExchange", solver="CVode",
                      relative_tolerance=1e-10, start_time=0.0, stop_time=sc.t_end,
                      output_interval=0.1, start_values=sc.fmu_start_values(),
                      input=_fmpy_input(sc), output=list(STATE_NAMES))
    times, cs, _ = fmu_cs_runner(plant_fmu)(sc, 0.1)
    # fmpy records extra rows at events; compare on the communication grid
    me_t = me["time"]
    idx = [int(np.flatnonzero(np.isclose(me_t, t, rtol=0, atol=1e-9))[-1]) for t in times]
    me_states = np.column_stack([me[n][idx] for n in STATE_NAMES])
    worst = float(np.abs(me_states - cs).max())
    ref, _ = reference_solution(sc, times)
    me_vs_ref = float(np.abs(me_states - ref).max())
    record_property("cs_me_difference", worst)
    record_property("me_vs_reference", me_vs_ref)
    log.info("CS vs ME (CVode rtol 1e-10) %s: %.3g; ME vs reference %.3g", case, worst, me_vs_ref)
    assert worst <= 1e-5, f"Model Exchange differs from Co-Simulation by {worst:.3g}"
    # ME on its own: the time event and the input events are honoured, not smeared by CVODE
    assert me_vs_ref <= STATE_TOL, f"Model Exchange off the reference by {me_vs_ref:.3g}"
