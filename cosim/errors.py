"""Exceptions raised by the co-simulation package.

Every failure a user can cause or meet (a bad file, a bad scenario, an FMU that refuses a call)
ends up as one of these, with enough context to act on it without a traceback.
"""

from __future__ import annotations

__all__ = ["CosimError", "FMUError", "ScenarioError", "SystemDescriptionError", "STATUS_NAMES"]

STATUS_NAMES = {0: "fmi2OK", 1: "fmi2Warning", 2: "fmi2Discard", 3: "fmi2Error", 4: "fmi2Fatal", 5: "fmi2Pending"}


class CosimError(Exception):
    """Base class of every error this package raises on purpose."""


class ScenarioError(CosimError):
    """A scenario file or option is invalid (unknown key, wrong type, impossible value)."""


class SystemDescriptionError(CosimError):
    """The system description (SSP, FMU set, connections) is inconsistent."""


class FMUError(CosimError):
    """An FMU could not be loaded or an fmi2 call did not return fmi2OK/fmi2Warning.

    Attributes name the instance, the FMI function, the status and the simulation time, so that a
    message such as ``ROVPlant: fmi2DoStep returned fmi2Error at t=70.01 s`` can be printed as is.
    """

    def __init__(self, instance: str, function: str, status: int | None = None,
                 time: float | None = None, detail: str = "") -> None:
        super().__init__(instance, function, status, time, detail)
        self.instance = instance
        self.function = function
        self.status = status
        self.time = time
        self.detail = detail

    def __str__(self) -> str:
        # built from the attributes on every call: the master fills in ``time`` when a component
        # raised without knowing it, and the message must show it
        parts = [f"{self.instance}: {self.function}"]
        if self.status is not None:
            parts.append(f"returned {STATUS_NAMES.get(self.status, f'illegal status {self.status}')}")
        else:
            parts.append("failed")
        if self.time is not None:
            parts.append(f"at t={self.time:.6g} s")
        msg = " ".join(parts)
        return f"{msg} ({self.detail})" if self.detail else msg

    @property
    def fatal(self) -> bool:
        """fmi2Fatal: the standard forbids any further call to any instance of this FMU."""
        return self.status == 4
