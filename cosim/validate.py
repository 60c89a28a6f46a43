"""A scenario checked against the FMUs themselves, before anything runs.

The scenario schema (cosim.scenario) knows types and the master's limits; only the FMUs know their
own: the min/max their modelDescription declares and the parameter checks they make when they
initialise (p1 > 0, |fault_value| <= T_max, |T_redundant| <= T_max, a step no longer than the
controller's h_comm_max, ...). :func:`check_against_fmus` asks them: it sets the scenario's values
on a scratch instance of each FMU, initialises it and takes one communication step, and turns a
refusal into a :class:`~cosim.errors.ScenarioError` that carries the FMU's own reason. ``rov-cosim
validate`` and ``rov-cosim run`` both call it, so that they agree.
"""

from __future__ import annotations

import logging
import math
import re
from pathlib import Path
from typing import Any

from .errors import FMUError, ScenarioError
from .scenario import Scenario

__all__ = ["check_against_fmus", "check_fault_time", "declared_range"]

log = logging.getLogger(__name__)

# where a value of Scenario.parameters() comes from in the scenario file, for the message
_SECTION = {"fault_thruster": "[fault] thruster", "fault_type": "[fault] type", "fault_time": "[fault] time",
            "fault_value": "[fault] value", "fault_tau": "[fault] tau", "Vcx": "[current] Vcx",
            "Vcy": "[current] Vcy", "x_ref": "[set_point] x", "y_ref": "[set_point] y",
            "phi_ref": "[set_point] phi_deg (in rad)"}


def _where(sc: Scenario, inst: str, name: str) -> str:
    if name in getattr(sc, inst, {}):
        return f"[{inst}] {name}"
    if name in sc.initial:
        return f"[initial] {name}"
    if name in sc.perturbed and inst == "plant":
        return f"{name} (nominal x (1 + [perturbation] relative))"
    return _SECTION.get(name, f"{inst} {name}")


def declared_range(md: Any, name: str) -> tuple[float | None, float | None]:
    """(min, max) of a variable in a modelDescription (its own, else its declared type's)."""
    for v in md.modelVariables:
        if v.name == name:
            lo = v.min if v.min is not None else getattr(v.declaredType, "min", None)
            hi = v.max if v.max is not None else getattr(v.declaredType, "max", None)
            return (float(lo) if lo is not None else None, float(hi) if hi is not None else None)
    return (None, None)


def check_fault_time(sc: Scenario, stop_from_command_line: bool = False) -> str | None:
    """A fault at or after the stop time never happens. In the scenario file that is an error (a
    campaign refuses it too); with ``--stop`` shortening the run on purpose it is a warning,
    returned as text (None: nothing to say)."""
    f = sc.fault
    if not f.active or f.time < sc.stop:
        return None
    msg = f"[fault] time ({f.time:g} s) is not before the stop time ({sc.stop:g} s): the run has no fault"
    if stop_from_command_line:
        return msg
    raise ScenarioError(f"scenario {sc.source}: {msg}")


def _reason(exc: FMUError) -> str:
    # the FMU's log line, without the "fmi2GetReal: " of the call it happened to be checked in
    text = exc.detail or str(exc)
    return re.sub(r"^fmi2\w+: ", "", text)


def check_against_fmus(sc: Scenario, plant: str | Path, controller: str | Path, step: float | None = None) -> float:
    """Raise ScenarioError if the FMUs refuse the scenario's values or its step; return the step.

    ``step``: the communication step the run takes if the scenario gives none (default: the
    controller's DefaultExperiment).
    """
    from .fmu import FMU_LOG
    from .system import CONTROLLER, PLANT

    # the scratch instances' own log lines would repeat the reason the ScenarioError gives
    quiet = [FMU_LOG.getChild(PLANT), FMU_LOG.getChild(CONTROLLER)]
    was = [lg.disabled for lg in quiet]
    for lg in quiet:
        lg.disabled = True
    try:
        return _check(sc, plant, controller, step)
    finally:
        for lg, w in zip(quiet, was):
            lg.disabled = w


def _check(sc: Scenario, plant: str | Path, controller: str | Path, step: float | None) -> float:
    from .fmu import FMUComponent
    from .run import check_overrides, with_step
    from .system import CONTROLLER, PLANT

    with FMUComponent(plant, PLANT, validate=False) as p, FMUComponent(controller, CONTROLLER, validate=False) as c:
        comps = {PLANT: p, CONTROLLER: c}
        check_overrides(sc, comps)  # names and types first: the values below go to these variables
        sc, h = with_step(sc, step or c.default_step, f"the {c.name} FMU's DefaultExperiment")
        nominal = {k: float(v) for k in sc.perturbed if (v := p.start_value(k)) is not None}
        params = sc.parameters(nominal)
        for inst, comp in comps.items():
            for name, value in params[inst].items():
                if isinstance(value, bool) or not comp.has_variable(name):
                    continue
                lo, hi = declared_range(comp.md, name)
                v = float(value)
                if (lo is not None and v < lo) or (hi is not None and v > hi) or not math.isfinite(v):
                    rng = f"[{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]"
                    raise ScenarioError(f"scenario {sc.source}: {_where(sc, inst, name)} = {value:g} is outside "
                                        f"the range {rng} {comp.md.modelName} declares for {name}")
        for inst, comp in comps.items():
            try:
                comp.setup(sc.start, sc.stop, params[inst])
                # the FMUs check their parameters when first asked for a value in initialization
                # mode, then on leaving it; the first step checks the step size
                for name in comp.variable_names:
                    if comp.causality(name) == "output":
                        comp.get_value(name)
                        break
                comp.exit_initialization()
                comp.stepper()(sc.start, h)
            except FMUError as exc:
                raise ScenarioError(f"scenario {sc.source}: {comp.md.modelName} refuses it: {_reason(exc)}") from None
    log.debug("scenario %s: accepted by %s and %s", sc.source, plant, controller)
    return h
