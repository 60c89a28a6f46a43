"""ROVPlant.fmu's sensor model (issue 9): x_meas, y_meas, phi_meas and the velocities of a DVL-aided
INS, xdot_meas, ydot_meas, phidot_meas = true + bias + sigma n(seed, k, c), channels c = 0..5.

What a user relies on: with the sensor off the measured outputs are the true ones (so every
noise-free result is unchanged); with noise the numbers are the documented generator's, the same
for every communication step that divides the sample period, across FMU-state restore and between
Co-Simulation and Model Exchange; the noise has the stated bias and standard deviation; misuse is
refused with its reason; turning one channel's noise on changes no other channel.  The
generator's own statistics are in tests/c/test_plant_core.c.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu

from fmi_support import Instance, expect_error, extract, fmu_path

TRUE = ("x", "y", "phi", "x_dot", "y_dot", "phi_dot")
MEAS = ("x_meas", "y_meas", "phi_meas", "xdot_meas", "ydot_meas", "phidot_meas")
N = len(TRUE)  # channel c measures TRUE[c]
THRUST = dict(T1=500.0, T2=-300.0, T3=800.0, T4=200.0)  # open loop: drifts, turns, every channel moves
POS_NOISE = dict(sensor_sigma_x=0.02, sensor_sigma_y=0.05, sensor_sigma_phi=math.radians(0.1),
                 sensor_bias_x=0.3, sensor_bias_y=-0.1, sensor_bias_phi=math.radians(-0.5), sensor_seed=7)
VEL_NOISE = dict(sensor_sigma_xdot=0.01, sensor_sigma_ydot=0.004, sensor_sigma_phidot=math.radians(0.2),
                 sensor_bias_xdot=-0.02, sensor_bias_ydot=0.005, sensor_bias_phidot=math.radians(0.1))
NOISE = {**POS_NOISE, **VEL_NOISE}
SIGMA = ("sensor_sigma_x", "sensor_sigma_y", "sensor_sigma_phi", "sensor_sigma_xdot", "sensor_sigma_ydot",
         "sensor_sigma_phidot")
BIAS = tuple(n.replace("sigma", "bias") for n in SIGMA)
PERIOD = 0.01  # the default sensor_period


@pytest.fixture(scope="module")
def unzipped(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return extract(fmu_path("ROVPlant"), tmp_path_factory.mktemp("plant") / "fmu")


# ---- the documented generator, written again from rov_plant.h (not from the C source) ------------
_M64 = (1 << 64) - 1
_G = 0x9E3779B97F4A7C15


def _mix64(x: int) -> int:
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _M64
    return x ^ (x >> 31)


def normal(seed: int, k: int, c: int) -> float:
    key = _mix64(((seed + 1) * _G) & _M64)
    ctr = 8 * k + 2 * (c % 4) + (c // 4) * 2**63   # channels 4..7: the upper half of the counters
    w0 = _mix64((key + _mix64(((ctr + 1) * _G) & _M64)) & _M64)
    w1 = _mix64((key + _mix64(((ctr + 2) * _G) & _M64)) & _M64)
    u1 = ((w0 >> 11) + 1) * 2.0**-53
    u2 = (w1 >> 11) * 2.0**-53
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def run_cs(unzipped: Path, h: float, stop: float, **params: float | int) -> dict[int, np.ndarray]:
    """Co-Simulation with step h: {sample index k: [*TRUE, *MEAS]} at every communication point
    that is a sample instant t_k = k PERIOD."""
    inst = Instance(unzipped)
    try:
        inst.init(**params)
        inst.set(**THRUST)
        out: dict[int, np.ndarray] = {0: np.array(inst.get(*TRUE, *MEAS))}
        for i in range(round(stop / h)):
            inst.fmu.doStep(i * h, h)
            k = (i + 1) * h / PERIOD
            if abs(k - round(k)) < 1e-9:
                out[round(k)] = np.array(inst.get(*TRUE, *MEAS))
        return out
    finally:
        inst.free()


def test_the_sensor_off_hands_out_the_true_values_exactly(unzipped: Path) -> None:
    """The default: measured = true at every communication point (no sampling, no hold), also at
    steps that are no sample instants; a bias alone adds itself and nothing else."""
    for h in (0.003, 0.01):
        inst, plain = Instance(unzipped), Instance(unzipped, name="plain")
        try:
            inst.init(sensor_bias_x=0.25, sensor_bias_phi=-0.01, sensor_bias_ydot=0.03)
            plain.init()
            inst.set(**THRUST)
            plain.set(**THRUST)
            for i in range(40):
                inst.fmu.doStep(i * h, h)
                plain.fmu.doStep(i * h, h)
                x, y, phi, xd, yd, phid, xm, ym, phim, xdm, ydm, phidm = inst.get(*TRUE, *MEAS)
                assert (xm, ym, phim) == (x + 0.25, y, phi + -0.01)
                assert (xdm, ydm, phidm) == (xd, yd + 0.03, phid)
                v = plain.get(*TRUE, *MEAS)
                assert v[N:] == v[:N]  # no parameter set: measured = true on all six channels
                assert yd != 0.0 and phid != 0.0  # the velocities did move
        finally:
            inst.free()
            plain.free()


def test_the_sensor_off_in_model_exchange_is_continuous(unzipped: Path) -> None:
    res = simulate_fmu(str(fmu_path("ROVPlant")), fmi_type="ModelExchange", stop_time=0.5, output_interval=0.0123,
                       start_values=THRUST, output=[*TRUE, *MEAS])
    assert len(res) >= 40
    for a, b in zip(TRUE, MEAS):
        assert np.array_equal(res[a], res[b])
    assert np.ptp(res["x"]) > 1e-3  # the outputs did move


def test_samples_are_the_documented_function_of_seed_index_and_channel(unzipped: Path) -> None:
    """At t_k the held value is z(t_k) + bias + sigma n(seed, k, c), n as rov_plant.h documents it."""
    got = run_cs(unzipped, 0.01, 0.5, **NOISE)
    worst = 0.0
    for k, row in got.items():
        for c in range(N):
            want = NOISE[BIAS[c]] + NOISE[SIGMA[c]] * normal(NOISE["sensor_seed"], k, c)
            worst = max(worst, abs((row[N + c] - row[c]) - want))
    assert len(got) == 51 and worst < 1e-15


def test_held_between_samples(unzipped: Path) -> None:
    inst = Instance(unzipped)
    try:
        inst.init(**NOISE)
        inst.set(**THRUST)
        rows = []
        for i in range(30):
            inst.fmu.doStep(i * 0.001, 0.001)
            rows.append(inst.get(*TRUE, *MEAS))
        rows_a = np.array(rows)
        # steps 1..9 (t = 1..9 ms) hold sample 0, step 10 (t = 10 ms) takes sample 1
        assert all(np.array_equal(rows_a[i, N:], rows_a[0, N:]) for i in range(9))
        assert all(rows_a[9, N + c] != rows_a[8, N + c] for c in range(N))
        assert all(np.array_equal(rows_a[i, N:], rows_a[9, N:]) for i in range(9, 19))
        assert np.ptp(rows_a[:9, 0]) > 0 and np.ptp(rows_a[:9, 4]) > 0  # while the true x, y_dot moved
    finally:
        inst.free()


def test_every_step_that_divides_the_period_sees_the_same_numbers(unzipped: Path) -> None:
    """1, 2, 5 and 10 ms: bit for bit at every sample instant (true and measured outputs)."""
    ref = run_cs(unzipped, 0.01, 1.0, **NOISE)
    for h in (0.001, 0.002, 0.005):
        got = run_cs(unzipped, h, 1.0, **NOISE)
        assert got.keys() == ref.keys()
        assert all(np.array_equal(got[k], ref[k]) for k in ref), h


@pytest.mark.parametrize("h", [0.003, 0.02, 0.025])
def test_any_other_step_holds_the_last_sample_at_or_before_its_end(unzipped: Path, h: float) -> None:
    """3 ms (the step from 9 to 12 ms is split at t_1 = 10 ms), 20 and 25 ms (longer than the
    period, split at every instant inside): at every communication point t the output is sample
    floor(t / period), the value the 10 ms run shows at that instant, equal to rounding (the
    sub-step grid is the same, the segment arithmetic not: measured <= 5.6e-16 on all six channels)."""
    ref = run_cs(unzipped, 0.01, 1.0, **NOISE)
    inst = Instance(unzipped)
    try:
        inst.init(**NOISE)
        inst.set(**THRUST)
        worst = 0.0
        for i in range(round(1.0 / h)):
            inst.fmu.doStep(i * h, h)
            k = math.floor((i + 1) * h / PERIOD + 1e-9)
            worst = max(worst, float(np.max(np.abs(np.array(inst.get(*MEAS)) - ref[k][N:]))))
        assert worst < 1e-14
    finally:
        inst.free()


def test_fmu_state_restore_continues_with_the_same_numbers(unzipped: Path) -> None:
    """Saved between two samples (t = 0.355 s at 5 ms), restored into the same instance and,
    serialised, into a fresh one: the continuation is bit for bit the uninterrupted run."""
    h, n_snap, n_end = 0.005, 71, 200

    def steps(inst: Instance, i0: int, i1: int) -> np.ndarray:
        rows = []
        for i in range(i0, i1):
            inst.fmu.doStep(i * h, h)
            rows.append(inst.get(*TRUE, *MEAS))
        return np.array(rows)

    inst = Instance(unzipped)
    other = Instance(unzipped, name="other")
    try:
        inst.init(**NOISE)
        inst.set(**THRUST)
        steps(inst, 0, n_snap)
        state = inst.fmu.getFMUstate()
        data = inst.fmu.serializeFMUstate(state)
        first = steps(inst, n_snap, n_end)
        inst.fmu.setFMUstate(state)
        inst.fmu.freeFMUstate(state)
        again = steps(inst, n_snap, n_end)
        other.init()  # default parameters: everything comes from the state
        restored = other.fmu.deSerializeFMUstate(data)
        other.fmu.setFMUstate(restored)
        other.fmu.freeFMUstate(restored)
        elsewhere = steps(other, n_snap, n_end)
        assert np.array_equal(first, again) and np.array_equal(first, elsewhere)
        assert np.ptp(first[:, N]) > 0.01 and np.ptp(first[:, N + 3] - first[:, 3]) > 0.01  # noise, not a constant
    finally:
        inst.free()
        other.free()


def test_model_exchange_samples_at_time_events_like_co_simulation(unzipped: Path) -> None:
    """fmpy's CVODE stops at every sample instant (a time event): the noise part meas - true there
    equals Co-Simulation's to rounding, the true states to the solver's tolerance."""
    cs = run_cs(unzipped, 0.01, 1.0, **NOISE)
    me = simulate_fmu(str(fmu_path("ROVPlant")), fmi_type="ModelExchange", stop_time=1.0, output_interval=0.05,
                      relative_tolerance=1e-10, start_values={**THRUST, **NOISE}, output=[*TRUE, *MEAS])
    last: dict[int, np.ndarray] = {}
    for row in me:  # at an event fmpy records the values before and after it: keep the last
        k = row["time"] / PERIOD
        if abs(k - round(k)) < 1e-9:
            last[round(k)] = np.array([row[n] for n in (*TRUE, *MEAS)])
    assert set(last) == set(cs)  # one event per sample instant, none missed
    noise = max(float(np.max(np.abs((me_r[N:] - me_r[:N]) - (cs[k][N:] - cs[k][:N])))) for k, me_r in last.items())
    states = max(float(np.max(np.abs(me_r[:N] - cs[k][:N]))) for k, me_r in last.items())
    assert noise < 1e-12 and states < 1e-6


def test_noise_has_the_set_standard_deviation_and_bias(unzipped: Path) -> None:
    """N = 10000 samples (100 s at 10 ms): mean(meas - true) = bias within 5 sigma / sqrt(N),
    std = sigma within 5 standard errors (sigma / sqrt(2N)): 3.5 %."""
    n = 10000
    inst = Instance(unzipped)
    try:
        inst.init(**{**NOISE, "sensor_seed": 11})
        err = np.empty((n, N))
        for i in range(n):
            inst.fmu.doStep(i * PERIOD, PERIOD)
            v = inst.get(*TRUE, *MEAS)
            err[i] = np.array(v[N:]) - np.array(v[:N])
    finally:
        inst.free()
    sigma = np.array([NOISE[k] for k in SIGMA])
    bias = np.array([NOISE[k] for k in BIAS])
    assert np.all(np.abs(err.mean(axis=0) - bias) < 5 * sigma / math.sqrt(n))
    assert np.all(np.abs(err.std(axis=0) / sigma - 1.0) < 5 / math.sqrt(2 * n))
    # white: neighbouring samples uncorrelated, channels uncorrelated (standard error 1/sqrt(N))
    for c in range(N):
        assert abs(np.corrcoef(err[:-1, c], err[1:, c])[0, 1]) < 5 / math.sqrt(n)
    for a, b in ((0, 1), (0, 3), (1, 4), (2, 5)):  # a velocity and the position it belongs to, too
        assert abs(np.corrcoef(err[:, a], err[:, b])[0, 1]) < 5 / math.sqrt(n)


def test_seeds_give_different_sequences(unzipped: Path) -> None:
    a = run_cs(unzipped, 0.01, 0.2, **NOISE)
    b = run_cs(unzipped, 0.01, 0.2, **{**NOISE, "sensor_seed": 8})
    assert all(np.all(a[k][N:] != b[k][N:]) for k in a)
    assert all(np.array_equal(a[k][:N], b[k][:N]) for k in a)  # the dynamics do not see the sensor


def test_channels_are_independent(unzipped: Path) -> None:
    """Velocity noise on leaves x_meas, y_meas, phi_meas bit for bit as with position noise alone,
    at every sample instant, and the other way round; a channel with sigma 0 holds its true value
    of the sample instant (plus its bias)."""
    pos = run_cs(unzipped, 0.005, 0.5, **POS_NOISE)
    both = run_cs(unzipped, 0.005, 0.5, **NOISE)
    vel = run_cs(unzipped, 0.005, 0.5, **VEL_NOISE, sensor_seed=POS_NOISE["sensor_seed"])
    assert pos.keys() == both.keys() == vel.keys() and len(pos) == 51
    for k in pos:
        assert np.array_equal(pos[k][:N], both[k][:N]) and np.array_equal(vel[k][:N], both[k][:N])
        assert np.array_equal(pos[k][N:N + 3], both[k][N:N + 3])        # positions: velocity noise changes nothing
        assert np.array_equal(vel[k][N + 3:], both[k][N + 3:])          # velocities: position noise changes nothing
        assert np.array_equal(pos[k][N + 3:], pos[k][3:N])               # sigma 0: the true velocity of t_k
        assert np.array_equal(vel[k][N:N + 3], vel[k][:3])               # sigma 0, bias 0: the true position
        assert np.all(both[k][N + 3:] != pos[k][N + 3:])


def test_a_velocity_sigma_alone_turns_the_sensor_on(unzipped: Path) -> None:
    """sensor_sigma_phidot > 0 and nothing else: every channel is sampled and held (x_meas is the
    x of the last sample instant, not the current x), and only phidot_meas is noisy."""
    inst = Instance(unzipped)
    try:
        inst.init(sensor_sigma_phidot=0.01, sensor_seed=3)
        inst.set(**THRUST)
        for i in range(5):
            inst.fmu.doStep(i * 0.001, 0.001)
        v = inst.get(*TRUE, *MEAS)
        inst.fmu.doStep(0.005, 0.005)  # ends on t_1
        w = inst.get(*TRUE, *MEAS)
    finally:
        inst.free()
    assert v[N] != v[0] and v[N + 4] != v[4]                           # held sample 0, the plant moved on
    assert w[N:N + 5] == w[:5]                                          # sample 1: noise-free channels = true
    assert w[N + 5] - w[5] == pytest.approx(0.01 * normal(3, 1, 5), rel=1e-9, abs=1e-15)


def test_fmi3_gives_the_fmi2_numbers() -> None:
    """The FMI 3.0 build of the same sources: every measured output bit for bit as FMI 2.0's
    (fmpy Co-Simulation at 5 ms, 0.3 s)."""
    from fmi3_support import fmu3_path

    def run(path: Path) -> np.ndarray:
        r = simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=0.3, output_interval=0.005,
                         start_values={**THRUST, **NOISE}, output=[*TRUE, *MEAS])
        return np.column_stack([r[n] for n in (*TRUE, *MEAS)])

    two, three = run(fmu_path("ROVPlant")), run(fmu3_path("ROVPlant"))
    assert two.shape == three.shape and two.shape[0] >= 60
    assert np.array_equal(two, three)
    assert np.all(np.ptp(two[:, N:] - two[:, :N], axis=0) > 0)  # every channel noisy


@pytest.mark.parametrize("params, reason", [
    (dict(sensor_sigma_x=0.02, sensor_period=0.0), "sensor_period = 0 s must be >= 1e-09 s while a sensor_sigma is > 0"),
    (dict(sensor_sigma_phi=1e-3, sensor_period=1e-10), "sensor_period = 1e-10 s must be >= 1e-09 s"),
    (dict(sensor_sigma_ydot=1e-3, sensor_period=0.0), "sensor_period = 0 s must be >= 1e-09 s while a sensor_sigma is > 0"),
])
def test_an_unusable_sensor_period_is_refused_at_initialization(unzipped: Path, params: dict, reason: str) -> None:
    inst = Instance(unzipped)
    try:
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        inst.set(**params)
        expect_error(inst.log, inst.fmu.exitInitializationMode, contains=reason)
    finally:
        inst.free()


@pytest.mark.parametrize("name, value, reason", [
    ("sensor_sigma_y", -0.01, "sensor_sigma_y"),
    ("sensor_sigma_x", math.nan, "sensor_sigma_x"),
    ("sensor_bias_phi", math.inf, "sensor_bias_phi"),
    ("sensor_sigma_xdot", -1e-3, "sensor_sigma_xdot"),
    ("sensor_sigma_ydot", math.inf, "sensor_sigma_ydot"),
    ("sensor_sigma_phidot", math.nan, "sensor_sigma_phidot"),
    ("sensor_bias_xdot", math.nan, "sensor_bias_xdot"),
    ("sensor_bias_ydot", -math.inf, "sensor_bias_ydot"),
    ("sensor_bias_phidot", math.inf, "sensor_bias_phidot"),
    ("sensor_seed", -1, "sensor_seed"),
    ("sensor_period", -0.01, "sensor_period"),
])
def test_a_bad_sensor_parameter_is_refused_by_name(unzipped: Path, name: str, value: float, reason: str) -> None:
    inst = Instance(unzipped)
    try:
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        expect_error(inst.log, inst.set, contains=reason, **{name: value})
        inst.fmu.exitInitializationMode()  # the refused set changed nothing: the defaults are fine
    finally:
        inst.free()


def test_sensor_parameters_are_fixed_after_initialization(unzipped: Path) -> None:
    inst = Instance(unzipped)
    try:
        inst.init(**NOISE)
        expect_error(inst.log, inst.set, sensor_sigma_x=0.5)
        expect_error(inst.log, inst.set, sensor_sigma_xdot=0.5)
    finally:
        inst.free()


def _fnv1a(data: bytes, h: int = 14695981039346656037) -> int:
    for byte in data:
        h = ((h ^ byte) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


@pytest.mark.parametrize("field, value, reason", [
    ("sensor_k", 2.5, "sample index 2.5 impossible"),
    ("sensor_k", -1.0, "sample index -1 impossible"),
    ("meas0", math.nan, "held sensor sample 0 = nan"),
    ("meas5", math.inf, "held sensor sample 5 = inf"),  # phidot_meas
    # rov_plant.cur, before t_start: the current's |Vc| cached for the current it was computed for
    ("Vc_abs", 0.5, "cached current constants do not belong to their current"),
])
def test_a_tampered_sensor_state_is_refused(unzipped: Path, field: str, value: float, reason: str) -> None:
    """The model block ends with cur (the current's cached constants: key[2], ok, Vc_abs, phi_c),
    t_start, sensor_k, meas[6], fault_latched and 4 bytes of padding (rov_plant in
    plant_c/rov_plant.h); with a correct checksum the plant's check_state still refuses an
    impossible sensor state or a cache that does not belong to its current."""
    inst = Instance(unzipped)
    try:
        inst.init(**NOISE)
        for i in range(25):
            inst.fmu.doStep(i * 0.001, 0.001)
        state = inst.fmu.getFMUstate()
        b = bytearray(inst.fmu.serializeFMUstate(state))
        inst.fmu.freeFMUstate(state)
        vars_off, vars_size, model_off, model_size = struct.unpack_from("<QQQQ", b, 24)
        end = model_off + model_size
        sensor_k = end - 8 - 8 * N - 8
        assert struct.unpack_from("<d", b, sensor_k)[0] == 2.0  # sensor_k: sample 2 held at 25 ms
        assert struct.unpack_from("<d", b, sensor_k - 24)[0] == pytest.approx(math.hypot(0.1, 0.1))  # cur.Vc_abs
        offset = {"sensor_k": sensor_k, "meas0": sensor_k + 8, "meas5": sensor_k + 8 + 40, "Vc_abs": sensor_k - 24}
        struct.pack_into("<d", b, offset[field], value)
        checksum = _fnv1a(bytes(b[model_off:end]), _fnv1a(bytes(b[vars_off:vars_off + vars_size])))
        struct.pack_into("<Q", b, 56, checksum)
        text = expect_error(inst.log, inst.fmu.deSerializeFMUstate, bytes(b), contains="impossible model state")
        assert reason in text
    finally:
        inst.free()


def test_the_system_feeds_the_measured_outputs_to_the_controller() -> None:
    from cosim.system import CONTROLLER, PLANT, ROV_CONNECTIONS
    to_ctrl = {(c.src_var, c.dst_var) for c in ROV_CONNECTIONS if c.src == PLANT and c.dst == CONTROLLER}
    assert to_ctrl == {("x_meas", "x"), ("y_meas", "y"), ("phi_meas", "phi")}


def test_the_closed_loop_controller_sees_the_noise_and_the_same_noise_every_time() -> None:
    """Through the master (ROVPlant.fmu + ROVController.fmu, 10 ms): the sensor off leaves the
    loop bit for bit as it was without noise parameters; with noise the thrusts change, are the
    same in a second run and with another exchange backend, and change with the seed."""
    from cosim.fmu import FMUComponent
    from cosim.master import Master
    from cosim.system import CONTROLLER, PLANT, ROV_CONNECTIONS

    def loop(plant_params: dict, backend: str = "auto") -> np.ndarray:
        with FMUComponent(fmu_path("ROVPlant"), PLANT) as p, FMUComponent(fmu_path("ROVController"), CONTROLLER) as c:
            m = Master([p, c], ROV_CONNECTIONS, order=[CONTROLLER, PLANT], backend=backend)
            r = m.run(2.0, 0.01, 0.0, {PLANT: plant_params})
        assert r.completed
        return np.column_stack([r[f"controller.T{j}"] for j in range(1, 5)])

    quiet = loop({})
    assert np.array_equal(loop({"sensor_seed": 5, "sensor_period": 0.02}), quiet)  # off: nothing else matters
    design = {"sensor_sigma_x": 0.02, "sensor_sigma_y": 0.02, "sensor_sigma_phi": math.radians(0.1)}
    noisy = loop(design)
    assert np.max(np.abs(noisy - quiet)) > 1.0  # newtons: the controller reacted to the noise
    assert np.array_equal(loop(design), noisy)
    assert np.array_equal(loop(design, backend="python"), noisy)
    assert not np.array_equal(loop({**design, "sensor_seed": 2}), noisy)
