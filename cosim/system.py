"""The co-simulated system: components, connections, parameter values, step size.

The SSP reader produces a :class:`SystemSpec` and :func:`cosim.ssp.pack_rov_ssp` writes one; the
ROV loop's instance names and connections (DESIGN §4) are defined here once.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from .errors import SystemDescriptionError

__all__ = ["ComponentSpec", "Connection", "SystemSpec", "PLANT", "CONTROLLER", "MEASURED", "ROV_CONNECTIONS",
           "MEASURED_VELOCITY", "VELOCITY_CONNECTIONS", "rov_connections", "has_port", "connections_of"]

PLANT = "plant"
CONTROLLER = "controller"

Value = float | int | bool


@dataclass(frozen=True)
class Connection:
    """``src.src_var`` (an output) drives ``dst.dst_var`` (an input)."""

    src: str
    src_var: str
    dst: str
    dst_var: str

    def __str__(self) -> str:
        return f"{self.src}.{self.src_var} -> {self.dst}.{self.dst_var}"


@dataclass
class ComponentSpec:
    name: str
    source: Path                    # the FMU file
    parameters: dict[str, Value] = field(default_factory=dict)
    connectors: list[str] = field(default_factory=list)   # as an SSD declares them (read_ssd)


@dataclass
class SystemSpec:
    components: list[ComponentSpec]
    connections: list[Connection]
    step_size: float | None = None
    start_time: float = 0.0
    stop_time: float | None = None

    def component(self, name: str) -> ComponentSpec:
        for c in self.components:
            if c.name == name:
                return c
        raise SystemDescriptionError(f"no component named {name!r} (have {[c.name for c in self.components]})")


# DESIGN §4: measured positions to the controller, commanded thrusts to the plant. The plant's
# measured outputs (its sensor model, issue 9; equal to the true x, y, phi while the sensor is off)
# feed the controller's x, y, phi; the plant's true x, y, phi are for evaluation only.
MEASURED = {"x": "x_meas", "y": "y_meas", "phi": "phi_meas"}
ROV_CONNECTIONS: list[Connection] = (
    [Connection(PLANT, MEASURED[v], CONTROLLER, v) for v in ("x", "y", "phi")]
    + [Connection(CONTROLLER, f"T{j}", PLANT, f"T{j}") for j in range(1, 5)]
)
# Velocity aiding (issue 9): the plant's measured velocities (a DVL-aided INS and a gyro) to the
# controller's velocity inputs, which it uses where its sigma_vel is > 0.  Connected where both
# FMUs have them: a plant or controller of another toolchain without them runs position-only.
MEASURED_VELOCITY = {"xdot": "xdot_meas", "ydot": "ydot_meas", "phidot": "phidot_meas"}
VELOCITY_CONNECTIONS: list[Connection] = [Connection(PLANT, MEASURED_VELOCITY[v], CONTROLLER, v)
                                          for v in ("xdot", "ydot", "phidot")]


def rov_connections(has: Callable[[str, str, str], bool]) -> list[Connection]:
    """ROV_CONNECTIONS and the VELOCITY_CONNECTIONS whose two ends exist as an output and an input;
    ``has(instance, name, causality)`` answers for the FMUs at hand."""
    return list(ROV_CONNECTIONS) + [c for c in VELOCITY_CONNECTIONS
                                    if has(c.src, c.src_var, "output") and has(c.dst, c.dst_var, "input")]


def has_port(component: object, name: str, causality: str) -> bool:
    """For rov_connections: ``component`` (an FMUComponent or anything with has_variable and
    causality) has ``name`` with that causality."""
    return bool(component.has_variable(name) and component.causality(name) == causality)  # type: ignore[attr-defined]


def connections_of(components: Mapping[str, object]) -> list[Connection]:
    """rov_connections for the components at hand, by instance name (PLANT, CONTROLLER)."""
    return rov_connections(lambda inst, var, caus: has_port(components[inst], var, caus))
