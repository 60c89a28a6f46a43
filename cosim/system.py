"""The co-simulated system: components, connections, parameter values, step size.

The SSP reader produces a :class:`SystemSpec` and :func:`cosim.ssp.pack_rov_ssp` writes one; the
ROV loop's instance names and connections (DESIGN §4) are defined here once.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .errors import SystemDescriptionError

__all__ = ["ComponentSpec", "Connection", "SystemSpec", "PLANT", "CONTROLLER", "MEASURED", "ROV_CONNECTIONS"]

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
