"""fmus/build.py itself: a new model appears by adding a spec and a glue file (the README's recipe,
with a minimal CS-only model), bad specs stop the build with the reason, rebuilds are incremental
and reproducible."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from fmi_support import Instance, build_tree, expect_error, extract, run_build

# A model in the README's format: y = gain * u, a running count of steps, a switch.
ECHO_SPEC = '''
[model]
modelIdentifier = "Echo"
description = "y = gain u (test model)"
glue = "echo_fmu.c"

[cosimulation]
canHandleVariableCommunicationStepSize = true

[defaultExperiment]
startTime = 0.0
stopTime = 1.0
stepSize = 0.1

[[variable]]
name = "u"
type = "Real"
causality = "input"
variability = "continuous"
start = 2.0
unit = "m"
description = "input"

[[variable]]
name = "y"
type = "Real"
causality = "output"
variability = "continuous"
initial = "calculated"
unit = "m"
description = "gain * u"
depends = ["u"]

[[variable]]
name = "steps"
type = "Integer"
causality = "output"
variability = "discrete"
initial = "calculated"
description = "steps taken"
depends = []

[[variable]]
name = "gain"
type = "Real"
causality = "parameter"
variability = "tunable"
initial = "exact"
start = 3.0
min = 0.0
description = "gain"

[[variable]]
name = "enabled"
type = "Boolean"
causality = "parameter"
variability = "fixed"
initial = "exact"
start = true
description = "switch"
'''

ECHO_GLUE = r'''
#include <stdio.h>
#include "Echo_vars.h"
#include "fmu_config.h"
#include "fmu_layer.h"

typedef struct { double u, gain; int enabled; int steps; } echo;

static int check(const void *vars, char *msg, size_t n) {
    const Echo_vars *v = (const Echo_vars *)vars;
    if (v->gain > 100.0) { snprintf(msg, n, "gain = %g must be <= 100", v->gain); return -1; }
    return 0;
}
static int init(fmu_ctx *ctx, void *model, const void *vars, double t0, char *msg, size_t n) {
    echo *m = (echo *)model;
    const Echo_vars *v = (const Echo_vars *)vars;
    (void)ctx, (void)t0, (void)msg, (void)n;
    m->enabled = v->enabled;
    return 0;
}
static void inputs(void *model, const void *vars) {
    echo *m = (echo *)model;
    const Echo_vars *v = (const Echo_vars *)vars;
    m->u = v->u;
    m->gain = v->gain;
}
static void outputs(const void *model, void *vars, double t) {
    const echo *m = (const echo *)model;
    Echo_vars *v = (Echo_vars *)vars;
    (void)t;
    v->y = m->enabled ? m->gain * m->u : 0.0;
    v->steps = m->steps;
}
static int do_step(fmu_ctx *ctx, void *model, double t, double h, char *msg, size_t n) {
    (void)ctx, (void)t, (void)h, (void)msg, (void)n;
    ((echo *)model)->steps++;
    return 0;
}
const fmu_model FMU_MODEL_SYMBOL = {&Echo_desc, sizeof(echo), check, init, inputs, outputs, do_step,
                                    NULL, NULL, NULL, NULL, NULL};
'''


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of the parts of the repository the build reads, plus the Echo model."""
    return build_tree(tmp_path_factory.mktemp("buildtree"), "Echo", ECHO_SPEC, "echo_fmu.c", ECHO_GLUE)


def test_a_new_model_is_built_from_its_spec_and_glue(tree: Path, tmp_path: Path) -> None:
    res = run_build(tree, "--out", str(tmp_path / "out"), "--models", "Echo")
    assert res.returncode == 0, res.stderr
    fmu = tmp_path / "out" / "Echo.fmu"
    assert validate_fmu(str(fmu)) == []
    r = simulate_fmu(str(fmu), output=["y", "steps"])  # default experiment: 10 steps of 0.1
    assert r["y"][-1] == 6.0 and r["steps"][-1] == 10
    inst = Instance(extract(fmu, tmp_path / "echo"), name="echo")
    try:
        inst.init(enabled=False)
        assert inst.get1("y") == 0.0
        inst.fmu.reset()
        inst.init(gain=4.0)
        inst.set(u=0.5)
        assert inst.get1("y") == 2.0                        # direct feedthrough, as declared
        inst.set(gain=10.0)                                  # tunable between steps
        inst.fmu.doStep(0.0, 0.1)
        assert inst.get("y", "steps") == [5.0, 1]
        expect_error(inst.log, inst.set, gain=200.0, contains="gain = 200 must be <= 100")  # re-checked
        assert inst.get1("gain") == 10.0                     # and undone
        expect_error(inst.log, inst.set, gain=-1.0, contains="declared range")
        expect_error(inst.log, inst.set, enabled=True, contains="fixed parameter")
    finally:
        inst.free()


@pytest.mark.parametrize("broken, reason", [
    ('name = "y"\ntype = "Real"\ncausality = "output"\nvariability = "continuous"\ninitial = "calculated"\n',
     "initial=calculated must not have a start value"),
    ('depends = ["u"]', "neither an input nor a state"),
    ('glue = "echo_fmu.c"', "does not exist"),
])
def test_a_broken_spec_stops_the_build_with_the_reason(tree: Path, tmp_path: Path, broken: str, reason: str) -> None:
    spec = tree / "fmus" / "Echo" / "variables.toml"
    good = spec.read_text()
    bad = {
        "initial=calculated must not have a start value": good.replace(broken, broken + "start = 1.0\n"),
        "neither an input nor a state": good.replace(broken, 'depends = ["gain"]'),
        "does not exist": good.replace(broken, 'glue = "missing.c"'),
    }[reason]
    try:
        spec.write_text(bad)
        res = run_build(tree, "--out", str(tmp_path / "out"), "--models", "Echo")
        assert res.returncode == 1
        assert reason in res.stderr and "Echo" in res.stderr, res.stderr
    finally:
        spec.write_text(good)


def test_unknown_model_is_an_error(tree: Path, tmp_path: Path) -> None:
    res = run_build(tree, "--out", str(tmp_path / "out"), "--models", "NoSuchModel")
    assert res.returncode == 1 and "NoSuchModel" in res.stderr


def test_rebuild_is_incremental_and_reproducible(tree: Path, tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    assert run_build(tree, "--out", str(a), "--models", "Echo").returncode == 0
    fmu = a / "Echo.fmu"
    first = fmu.read_bytes()
    mtime = fmu.stat().st_mtime_ns
    res = run_build(tree, "--out", str(a), "--models", "Echo")
    assert res.returncode == 0 and "up to date" in res.stderr
    assert fmu.stat().st_mtime_ns == mtime                  # not rewritten
    assert run_build(tree, "--out", str(b), "--models", "Echo").returncode == 0
    assert (b / "Echo.fmu").read_bytes() == first           # same inputs, same bytes
    glue = tree / "fmus" / "Echo" / "echo_fmu.c"
    glue.write_text(glue.read_text() + "\n/* changed */\n")
    res = run_build(tree, "--out", str(a), "--models", "Echo")
    assert res.returncode == 0 and "wrote" in res.stderr    # a changed source is rebuilt
    with zipfile.ZipFile(fmu) as zf:
        assert b"/* changed */" in zf.read("sources/echo_fmu.c")


def test_a_broken_model_does_not_keep_the_others_from_being_built(tree: Path, tmp_path: Path) -> None:
    spec = tree / "fmus" / "Echo" / "variables.toml"
    good = spec.read_text()
    try:
        spec.write_text(good.replace('type = "Real"', 'type = "Complex"', 1))
        # one target and generation: what is tested here does not depend on them (and stays fast)
        res = run_build(tree, "--out", str(tmp_path / "out"), "--native-only", "--fmi", "2")
        assert res.returncode == 1 and "build of Echo failed" in res.stderr, res.stderr
        assert (tmp_path / "out" / "ROVPlant.fmu").exists()
    finally:
        spec.write_text(good)
