"""What the master needs from a component: FMUs and Python models implement the same interface.

The master moves values through addresses into its own record buffer (float64 for Real, int32
for Integer/Boolean); a component hands out *bound* transfer and step callables once, so the
stepping loop does no name look-ups, no allocation and no list building.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Callable, Literal

__all__ = ["Component", "Kind", "TransferFn", "StepFn"]

Kind = Literal["Real", "Integer", "Boolean"]
TransferFn = Callable[[int], None]
StepFn = Callable[[float, float], None]


class Component(ABC):
    """A co-simulation slave. Lifecycle: ``setup`` -> ``exit_initialization`` -> steps -> ``close``."""

    name: str
    failure: Exception | None = None
    default_step: float | None = None

    @abstractmethod
    def has_variable(self, name: str) -> bool: ...

    @abstractmethod
    def kind(self, name: str) -> Kind: ...

    @abstractmethod
    def causality(self, name: str) -> str: ...

    @property
    @abstractmethod
    def variable_names(self) -> list[str]: ...

    @abstractmethod
    def setup(self, start_time: float, stop_time: float | None, parameters: dict[str, float | int | bool],
              tolerance: float | None = None) -> None:
        """Set up the experiment and parameters and enter initialization mode."""

    @abstractmethod
    def exit_initialization(self) -> None: ...

    def start_value(self, name: str) -> float | int | bool | None:
        """The variable's start value, None if it has none (or the component does not say)."""
        return None

    @abstractmethod
    def set_value(self, name: str, value: float | int | bool) -> None: ...

    @abstractmethod
    def get_value(self, name: str) -> float | int | bool: ...

    @abstractmethod
    def reader(self, names: list[str], kind: Kind = "Real") -> TransferFn: ...

    @abstractmethod
    def writer(self, names: list[str]) -> TransferFn: ...

    @abstractmethod
    def stepper(self) -> StepFn: ...

    @abstractmethod
    def close(self) -> None:
        """Release everything; must be safe to call twice and after a failure."""

    def __enter__(self) -> "Component":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
