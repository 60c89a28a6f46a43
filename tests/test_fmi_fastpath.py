"""The FMI layer's fast paths and their fallbacks (fmus/common/fmu_core.h, fmu_core.c).

A step's common case is decided inline: a run of consecutive Real inputs is checked with one
finiteness test of a sum and copied as a block, outputs are read through a direct table, and the
outputs after a step are checked by one sum.  Whatever that common case does not decide must still
be refused exactly as before, naming the variable: a NaN or an infinity in the middle of a
multi-variable set (and nothing set), a ranged input in the same call, a wrong-type or unknown
value reference amid valid ones, a non-finite output after a step or on a read, and outputs whose
sum overflows while every one of them is finite (not refused).  Run on the ROV plant and on a small
model built here ("Spread": y_i = g u_i, so that a finite input gives a non-finite output), in
FMI 2.0 and 3.0.
"""

from __future__ import annotations

import math
from ctypes import c_double, c_size_t, c_uint32
from pathlib import Path

import pytest

from fmi3_support import FMI3_ERROR, FMI3_OK, Inst, Library
from fmi_support import Instance, build_tree, expect_error, extract, fmu_path, run_build

SPREAD_SPEC = '''
[model]
modelIdentifier = "Spread"
description = "y_i = g u_i (test model of the FMI layer's fast paths)"
glue = "spread_fmu.c"

[cosimulation]
canHandleVariableCommunicationStepSize = true

[defaultExperiment]
startTime = 0.0
stopTime = 1.0
stepSize = 0.1
''' + "".join(f'''
[[variable]]
name = "u{i}"
type = "Real"
causality = "input"
variability = "continuous"
start = 0.0
description = "input {i}"
''' for i in range(1, 5)) + '''
[[variable]]
name = "r"
type = "Real"
causality = "input"
variability = "continuous"
start = 0.0
min = -1.0
max = 1.0
description = "a ranged input"
''' + "".join(f'''
[[variable]]
name = "y{i}"
type = "Real"
causality = "output"
variability = "continuous"
initial = "calculated"
description = "g u{i}"
depends = ["u{i}"]
''' for i in range(1, 5)) + '''
[[variable]]
name = "steps"
type = "Integer"
causality = "output"
variability = "discrete"
initial = "calculated"
description = "steps taken"
depends = []

[[variable]]
name = "g"
type = "Real"
causality = "parameter"
variability = "tunable"
initial = "exact"
start = 1.0
min = 0.0
description = "gain"
'''

SPREAD_GLUE = r'''
#include "Spread_vars.h"
#include "fmu_config.h"
#include "fmu_layer.h"

typedef struct { double u[4], g; int steps; int pad; } spread;

static int init(fmu_ctx *ctx, void *model, const void *vars, double t0, char *msg, size_t n) {
    (void)ctx, (void)model, (void)vars, (void)t0, (void)msg, (void)n;
    return 0;
}
static void inputs(void *model, const void *vars) {
    spread *m = (spread *)model;
    const Spread_vars *v = (const Spread_vars *)vars;
    m->u[0] = v->u1, m->u[1] = v->u2, m->u[2] = v->u3, m->u[3] = v->u4;
    m->g = v->g;
}
static void outputs(const void *model, void *vars, double t) {
    const spread *m = (const spread *)model;
    Spread_vars *v = (Spread_vars *)vars;
    (void)t;
    v->y1 = m->g * m->u[0], v->y2 = m->g * m->u[1], v->y3 = m->g * m->u[2], v->y4 = m->g * m->u[3];
    v->steps = m->steps;
}
static int do_step(fmu_ctx *ctx, void *model, double t, double h, char *msg, size_t n) {
    (void)ctx, (void)t, (void)h, (void)msg, (void)n;
    ((spread *)model)->steps++;
    return 0;
}
const fmu_model FMU_MODEL_SYMBOL = {&Spread_desc, sizeof(spread), NULL, init, inputs, outputs, do_step,
                                    NULL, NULL, NULL, NULL, NULL};
'''

INPUTS = ["u1", "u2", "u3", "u4"]


@pytest.fixture(scope="module")
def spread(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The Spread model built from a copy of the layer: (FMI 2.0, FMI 3.0) unpacked."""
    root = build_tree(tmp_path_factory.mktemp("spreadtree"), "Spread", SPREAD_SPEC, "spread_fmu.c", SPREAD_GLUE)
    out = root / "out"
    res = run_build(root, "--out", str(out), "--models", "Spread", "--native-only")
    assert res.returncode == 0, res.stderr
    return extract(out / "Spread.fmu", root / "x2"), extract(out / "fmi3" / "Spread.fmu", root / "x3")


def _vrs(inst: Instance, names: list[str]) -> list[int]:
    return [inst.vr(n) for n in names]


@pytest.mark.parametrize("model, names", [("Spread", INPUTS), ("ROVPlant", ["T1", "T2", "T3", "T4"])])
@pytest.mark.parametrize("bad, at", [(math.nan, 2), (math.inf, 3), (-math.inf, 0)])
def test_a_non_finite_value_in_a_run_of_inputs_is_refused_by_name_and_nothing_is_set(
        spread: tuple[Path, Path], tmp_path: Path, model: str, names: list[str], bad: float, at: int) -> None:
    unzipped = spread[0] if model == "Spread" else extract(fmu_path(model), tmp_path / "fmu")
    inst = Instance(unzipped)
    try:
        inst.init()
        before = [1.0, 2.0, 3.0, 4.0]
        inst.fmu.setReal(_vrs(inst, names), before)
        values = [5.0, 6.0, 7.0, 8.0]
        values[at] = bad
        expect_error(inst.log, inst.fmu.setReal, _vrs(inst, names), values, contains=f"for {names[at]}")
        assert inst.fmu.getReal(_vrs(inst, names)) == before
        # the same out of order (no run: the per-variable path) and with the others finite
        order = [names[3], names[1], names[at], names[0]] if at not in (0, 1, 3) else list(reversed(names))
        vals = [bad if n == names[at] else 9.0 for n in order]
        expect_error(inst.log, inst.fmu.setReal, _vrs(inst, order), vals, contains=f"for {names[at]}")
        assert inst.fmu.getReal(_vrs(inst, names)) == before
    finally:
        inst.free()


def test_a_ranged_input_or_a_wrong_vr_in_a_multi_set_is_refused_by_name(spread: tuple[Path, Path]) -> None:
    inst = Instance(spread[0])
    try:
        inst.init()
        inst.fmu.setReal(_vrs(inst, ["u1", "u2", "r"]), [1.0, 2.0, 0.5])
        expect_error(inst.log, inst.fmu.setReal, _vrs(inst, ["u1", "r", "u2"]), [3.0, 2.0, 4.0],
                     contains="r = 2 is outside its declared range")
        # u4, r: consecutive vrs, but r is past the run of plain inputs (it has a range)
        expect_error(inst.log, inst.fmu.setReal, _vrs(inst, ["u4", "r"]), [3.0, -2.0],
                     contains="r = -2 is outside its declared range")
        expect_error(inst.log, inst.fmu.setReal, _vrs(inst, ["u1", "y2", "u2"]), [3.0, 2.0, 4.0],
                     contains="y2 is an output")
        expect_error(inst.log, inst.fmu.setReal, _vrs(inst, ["u1", "u2"]) + [99999], [3.0, 2.0, 4.0],
                     contains="unknown value reference 99999")
        assert inst.get("u1", "u2", "u4", "r") == [1.0, 2.0, 0.0, 0.5]
        expect_error(inst.log, inst.fmu.getReal, _vrs(inst, ["y1", "steps", "y2"]),
                     contains="steps (vr %d) is a Integer variable, not Real" % inst.vr("steps"))
        expect_error(inst.log, inst.fmu.getReal, _vrs(inst, ["y1", "y2"]) + [99999],
                     contains="unknown value reference 99999")
    finally:
        inst.free()


def test_a_non_finite_output_is_reported_by_name_after_a_step_and_on_a_read(spread: tuple[Path, Path]) -> None:
    inst = Instance(spread[0])
    try:
        inst.init(g=10.0)
        inst.fmu.doStep(0.0, 0.1)
        inst.fmu.setReal(_vrs(inst, INPUTS), [1.0, 2.0, 1e308, 4.0])  # y3 = 1e309: inf
        expect_error(inst.log, inst.fmu.getReal, _vrs(inst, ["y1", "y2"]), contains="output y3 = inf is not finite")
        expect_error(inst.log, inst.fmu.doStep, 0.1, 0.1, contains="output y3 = inf is not finite")
        expect_error(inst.log, inst.fmu.doStep, 0.2, 0.1, contains="illegal call sequence (instance is in state Error)")
    finally:
        inst.free()


def test_outputs_whose_sum_overflows_are_each_finite_and_accepted(spread: tuple[Path, Path]) -> None:
    """The summed check sees inf for 4 x 1.5e308: the element-wise scan must find them finite."""
    inst = Instance(spread[0])
    try:
        inst.init(g=1.0)
        inst.fmu.setReal(_vrs(inst, INPUTS), [1.5e308, 1.5e308, 1.5e308, -1.5e308])
        inst.fmu.doStep(0.0, 0.1)
        assert inst.fmu.getReal(_vrs(inst, ["y1", "y2", "y3", "y4"])) == [1.5e308, 1.5e308, 1.5e308, -1.5e308]
        inst.fmu.doStep(0.1, 0.1)
        assert inst.get1("steps") == 2
    finally:
        inst.free()


def _f64(inst: Inst, fname: str, names: list[str], values: list[float] | None = None) -> tuple[int, list[float]]:
    n = len(names)
    vrs = (c_uint32 * n)(*[inst.vr(x) for x in names])
    vals = (c_double * n)(*(values or [0.0] * n))
    return inst(fname, vrs, c_size_t(n), vals, c_size_t(n)), list(vals)


def test_fmi3_a_non_finite_input_amid_a_run_and_a_non_finite_output_are_refused_by_name(
        spread: tuple[Path, Path]) -> None:
    inst = Inst(Library(spread[1]))
    try:
        inst.init(g=10.0)
        assert _f64(inst, "fmi3SetFloat64", INPUTS, [1.0, 2.0, 3.0, 4.0])[0] == FMI3_OK
        inst.log.records.clear()
        assert _f64(inst, "fmi3SetFloat64", INPUTS, [5.0, math.nan, 7.0, 8.0])[0] == FMI3_ERROR
        assert "for u2" in inst.log.text(), inst.log.text()
        assert _f64(inst, "fmi3GetFloat64", INPUTS) == (FMI3_OK, [1.0, 2.0, 3.0, 4.0])
        assert inst.step(0.0, 0.1) == FMI3_OK
        assert _f64(inst, "fmi3GetFloat64", ["y1", "y2", "y3", "y4"]) == (FMI3_OK, [10.0, 20.0, 30.0, 40.0])
        assert _f64(inst, "fmi3SetFloat64", INPUTS, [1.0, 2.0, 3.0, 1e308])[0] == FMI3_OK
        inst.log.records.clear()
        assert inst.step(0.1, 0.1) == FMI3_ERROR
        assert "output y4 = inf is not finite" in inst.log.text(), inst.log.text()
    finally:
        inst.free()
