"""Run a scenario on the ROV system and write its results: the library entry point of ``rov-cosim run``.

:func:`simulate` returns the :class:`~cosim.master.RunResult` (no files); :func:`write_outputs`
writes results.csv, summary.json, the four figures and report.md. A campaign can call
:func:`simulate` with ``plant_factory``/``controller_factory`` to reuse loaded FMUs' paths and
skip the figures.
"""

from __future__ import annotations

import logging
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from .component import Component
from .errors import ScenarioError, SystemDescriptionError
from .fmu import FMUComponent
from .fmu3 import FMU3Component
from .locate import find_fmus
from .master import Master, RunResult
from .results import summarize, write_csv_rows, write_summary
from .scenario import VELOCITY_NOISE_PARAMETERS, Scenario
from .system import CONTROLLER, PLANT, connections_of

__all__ = ["simulate", "write_outputs", "resolve_fmus", "with_step", "Outputs", "DEFAULT_STEP"]

log = logging.getLogger(__name__)

DEFAULT_STEP = 0.01  # used only if neither the scenario nor the controller FMU gives one
_INT32_MIN, _INT32_MAX = -2**31, 2**31 - 1  # fmi2Integer is a C int


def resolve_fmus(fmu_dir: str | Path | None = None, plant: str | Path | None = None,
                 controller: str | Path | None = None, fmi: int = 2) -> tuple[Path, Path]:
    """(plant, controller) FMU paths by the one lookup of :func:`cosim.locate.find_fmus`; for FMI 3.0
    the FMUs of a directory are those of its fmi3/ folder."""
    return find_fmus(fmu_dir, plant, controller, fmi=fmi)


def with_step(scenario: Scenario, step: float | None, source: str) -> tuple[Scenario, float]:
    """The scenario with the step a run takes, and that step: the scenario's, else ``step`` (named
    ``source`` in a message), else :data:`DEFAULT_STEP`. The horizon is checked in steps of it
    (ScenarioError), so that a stop of 1e308 s is refused before the master sizes its buffers."""
    if scenario.step is not None:
        return scenario, scenario.step
    if not step:
        step, source = DEFAULT_STEP, "cosim.run.DEFAULT_STEP"
    return scenario.with_overrides(f"step {step:g} s from {source}", step=step), step


def check_overrides(scenario: Scenario, comps: dict[str, Component]) -> None:
    """Raw [plant]/[controller] overrides must name settable variables of the loaded FMUs."""
    for inst, table in ((PLANT, scenario.plant), (CONTROLLER, scenario.controller)):
        comp = comps[inst]
        for key in table:
            if not comp.has_variable(key):
                raise ScenarioError(f"scenario {scenario.source}: [{inst}] {key!r} is not a variable of {comp.name}")
            if comp.causality(key) not in ("parameter", "input"):
                raise ScenarioError(f"scenario {scenario.source}: [{inst}] {key!r} is a {comp.causality(key)} of "
                                    f"{comp.name}, not a parameter or input")
            value = table[key]
            if comp.kind(key) == "Integer" and (isinstance(value, (bool, float)) or
                                                not _INT32_MIN <= value <= _INT32_MAX):
                # the value goes through a C int: 2**32 + 2 would arrive as 2, 2.7 as 2
                raise ScenarioError(f"scenario {scenario.source}: [{inst}] {key} is an Integer of {comp.name}: "
                                    f"it needs a whole number in {_INT32_MIN}..{_INT32_MAX}, not {value!r}")
            if comp.kind(key) == "Boolean" and not isinstance(value, bool):
                # 0.5 or 2 would silently arrive as true
                raise ScenarioError(f"scenario {scenario.source}: [{inst}] {key} is a Boolean of {comp.name}: "
                                    f"it needs true or false, not {value!r}")
    if scenario.sensor is not None:
        missing = [k for k in scenario.sensor.parameters() if not comps[PLANT].has_variable(k)]
        if missing:
            raise ScenarioError(f"scenario {scenario.source}: [sensor] the plant FMU has no "
                                f"sensor model ({', '.join(missing)} missing): rebuild it or drop [sensor]")


def simulate(scenario: Scenario, plant: str | Path | None = None, controller: str | Path | None = None, *,
             fmu_dir: str | Path | None = None,
             plant_factory: Callable[[], Component] | None = None,
             controller_factory: Callable[[], Component] | None = None,
             validate: bool = True, progress: Callable[[int, int], None] | None = None,
             backend: str = "auto", record: dict[str, list[str]] | None = None,
             logging_on: bool = False, fmi: int = 2) -> RunResult:
    """Load both components, run the scenario, close them (always), return what was recorded.

    ``logging_on`` switches the FMUs' own logging on (messages at DEBUG level of ``cosim.fmu.*``);
    ``fmi`` picks the FMI generation of the FMUs (2 or 3).
    """
    if fmi not in (2, 3):
        raise ScenarioError(f"fmi = {fmi!r}: the FMUs are FMI 2 or 3")
    fmu_class = FMUComponent if fmi == 2 else FMU3Component
    if plant_factory is None or controller_factory is None:
        plant_path, ctrl_path = resolve_fmus(fmu_dir, plant, controller, fmi)
        plant_factory = plant_factory or (lambda: fmu_class(plant_path, PLANT, validate=validate,
                                                            logging_on=logging_on))
        controller_factory = controller_factory or (lambda: fmu_class(ctrl_path, CONTROLLER, validate=validate,
                                                                      logging_on=logging_on))
    with ExitStack() as stack:
        p = plant_factory()
        stack.enter_context(p)
        c = controller_factory()
        stack.enter_context(c)
        check_overrides(scenario, {PLANT: p, CONTROLLER: c})
        scenario, step = with_step(scenario, c.default_step, f"the {c.name} FMU's DefaultExperiment")
        nominal: dict[str, float] = {}
        for k in scenario.perturbed:
            v = p.start_value(k)
            if v is None:
                raise SystemDescriptionError(f"{p.name}: no start value for {k}, the nominal value the "
                                             f"scenario's perturbation applies to")
            nominal[k] = float(v)
        params = scenario.parameters(nominal)
        if not c.has_variable("sigma_vel1"):   # a controller without velocity aiding: position-only
            for k in VELOCITY_NOISE_PARAMETERS:
                if k not in scenario.controller:
                    params[CONTROLLER].pop(k, None)
        comps = {PLANT: p, CONTROLLER: c}
        conns = connections_of(comps)
        master = Master([c, p], conns, exchange=scenario.exchange,  # type: ignore[arg-type]
                        order=[CONTROLLER, PLANT], record=record, backend=backend)
        log.info("running %s: %g..%g s, step %g s, %s (order %s)", scenario.name, scenario.start, scenario.stop,
                 step, scenario.exchange, ", ".join(master.order))
        return master.run(scenario.stop, step, scenario.start, params, progress=progress,
                          record_every=scenario.record_steps(step), supervisor=scenario.supervisor())


@dataclass
class Outputs:
    csv: Path
    summary: Path
    report: Path
    figures: list[Path]
    summary_data: dict[str, Any]
    csv_rows: int = 0
    interrupted: bool = False  # a stop was requested while writing: the CSV may be partial, figures missing


def write_outputs(result: RunResult, scenario: Scenario, out_dir: str | Path, plots: bool = True,
                  extra: dict[str, Any] | None = None,
                  stop_requested: Callable[[], bool] | None = None) -> Outputs:
    """results.csv, summary.json, fig2..fig5 PNGs and report.md in ``out_dir`` (created).

    The figures of an earlier run in ``out_dir`` are removed first (also with ``plots=False``), so
    that every PNG there belongs to these results. ``stop_requested`` (Ctrl-C while writing, see the
    CLI) is polled between pieces of work: once it returns True the CSV ends with its
    :data:`~cosim.results.PARTIAL_MARK` line, no further figure is drawn, and summary.json and
    report.md are still written, saying what was written (``summary["outputs"]``).
    """
    from .plots import FIGURES
    from .report import write_report

    stop = stop_requested or (lambda: False)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if result.supervision.get("waypoints"):   # when each waypoint became the set point, when it was reached
        extra = {**(extra or {}), "mission": result.supervision}
    for name in FIGURES:
        (out / name).unlink(missing_ok=True)
    summary = summarize(result, scenario, extra)
    n_rows = len(result.time)
    state: dict[str, Any] = {"csv": "results.csv", "csv_rows": 0, "csv_complete": False, "figures": [],
                             "interrupted": False}
    summary["outputs"] = state
    csv, js = out / "results.csv", out / "summary.json"
    # summary and report first: they take milliseconds and say what happened even if writing the
    # rest (90 % of a paper run's wall time) is cut short
    write_summary(summary, js)
    write_report(summary, out, [])
    figs: list[Path] = []
    try:
        state["csv_rows"] = write_csv_rows(result, csv, stop)
        state["csv_complete"] = state["csv_rows"] == n_rows
        if plots and len(result.time) > 1 and not stop():
            log.info("drawing the figures")
            figs = _plot(result, scenario, summary, out)
    except KeyboardInterrupt:  # a second Ctrl-C: stop drawing, keep what is written
        log.warning("interrupted again while writing outputs: skipping what is left")
        state["interrupted"] = True
    state["figures"] = [f.name for f in figs]
    state["interrupted"] = bool(state["interrupted"] or stop())
    write_summary(summary, js)
    rep = write_report(summary, out, figs)
    return Outputs(csv, js, rep, figs, summary, state["csv_rows"], state["interrupted"])


def _plot(result: RunResult, scenario: Scenario, summary: dict[str, Any], out: Path) -> list[Path]:
    from .plots import plot_all
    return plot_all(result.time, result.columns, out, scenario.set_point,
                    scenario.fault.time if scenario.fault.active else None, summary["detection"]["time_s"],
                    title=scenario.name)


def _fmu_class(fmu: Path) -> type[FMUComponent] | type[FMU3Component]:
    """The component class for an FMU's generation (an SSP may hold FMI 2.0 or 3.0 FMUs)."""
    from fmpy import read_model_description
    try:
        version = read_model_description(str(fmu), validate=False).fmiVersion
    except Exception:  # the component class reports an unreadable FMU with its own message
        return FMUComponent
    return FMU3Component if version.startswith("3") else FMUComponent


def simulate_ssp_system(ssp: str | Path, scenario: Scenario, *, validate: bool = True,
                        progress: Callable[[int, int], None] | None = None, backend: str = "auto",
                        exchange: str | None = None, logging_on: bool = False) -> RunResult:
    """Run the system of an SSP archive: its components, connections and bound parameter values.

    The scenario supplies the horizon, the exchange scheme and the step (else the SSP's OSP step
    annotation, else the controller's default); its own parameter values are *not* applied.
    """
    from .ssp import check_connectors, open_ssp

    with open_ssp(ssp) as spec, ExitStack() as stack:
        comps = [stack.enter_context(_fmu_class(c.source)(c.source, c.name, validate=validate, logging_on=logging_on))
                 for c in spec.components]
        names = [c.name for c in comps]
        order = [CONTROLLER, PLANT] if set(names) == {CONTROLLER, PLANT} else names
        by_name = {c.name: c for c in comps}
        check_connectors(spec, {n: c.has_variable for n, c in by_name.items()}, Path(ssp).name)
        ctrl = by_name.get(CONTROLLER, comps[0])
        scenario, step = (with_step(scenario, spec.step_size, f"{Path(ssp).name}'s step annotation") if spec.step_size
                          else with_step(scenario, ctrl.default_step, f"the {ctrl.name} FMU's DefaultExperiment"))
        master = Master(comps, spec.connections, exchange=(exchange or scenario.exchange),  # type: ignore[arg-type]
                        order=order, backend=backend)
        params = {c.name: dict(c.parameters) for c in spec.components}
        return master.run(scenario.stop, step, scenario.start, params, progress=progress)
