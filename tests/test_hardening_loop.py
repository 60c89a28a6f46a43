"""Closed loop of ROVController and ROVPlant in the C driver hardening/fmu_loop.c, with the binaries
as shipped in the archives:

* two copies of the loop (each its own plant and controller instance, with different parameters,
  faults and set points) stepped from two threads at once give bit for bit the results each gives
  alone;
* a long run keeps its resident set size flat (the 10^6-step version is the command
  `python hardening/closed_loop.py longrun`).
"""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "hardening"))
import closed_loop  # noqa: E402
import sanbuild  # noqa: E402
from testsupport import defined_models, private_copy  # noqa: E402

pytestmark = pytest.mark.skipif(not {"ROVPlant", "ROVController"} <= set(defined_models()),
                                reason="needs both FMUs defined in fmus/")


@pytest.fixture(scope="module")
def loop(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    work = tmp_path_factory.mktemp("loop")
    ctrl = private_copy("ROVController", work / "ctrl")
    plant = private_copy("ROVPlant", work / "plant")
    return sanbuild.driver("plain", work), ctrl, plant, closed_loop.default_step(ctrl)


def test_two_closed_loops_in_threads_match_their_solo_runs(loop) -> None:  # type: ignore[no-untyped-def]
    exe, ctrl, plant, dt = loop
    args = closed_loop.loop_args(ctrl, plant, variants=True)
    r = closed_loop.run(exe, args + ["--steps", "20000", "--dt", repr(dt), "--copies", "2", "--threads"], timeout=300)
    r.check("threads")
    assert r.hashes[(0, "solo")] != r.hashes[(1, "solo")], "the two copies must differ to show anything"
    for k in (0, 1):
        assert r.hashes[(k, "threaded")] == r.hashes[(k, "solo")]
    assert r.threads_identical
    # both loops really ran their course: the plant moved towards each set point
    x_vr = plant.var("x").vr
    assert abs(r.finals[(0, f"1:{x_vr}")] - 1.0) < 0.1
    assert abs(r.finals[(1, f"1:{x_vr}")] - (-0.5)) < 0.1


def test_long_closed_loop_keeps_memory_flat(loop) -> None:  # type: ignore[no-untyped-def]
    exe, ctrl, plant, dt = loop
    steps = 200_000
    r = closed_loop.run(exe, closed_loop.loop_args(ctrl, plant) + ["--steps", str(steps), "--dt", repr(dt),
                                                                   "--rss-every", str(steps // 10)], timeout=300)
    r.check("long run")
    assert [s for s, _ in r.rss_kb] == [0] + [steps // 10 * k for k in range(1, 11)]
    after_warmup = [kb for s, kb in r.rss_kb if s > 0]
    # a leak of even 8 bytes a step would be 1.4 MB here; allow two pages of allocator noise
    assert max(after_warmup) - after_warmup[0] <= 8, r.rss_kb
