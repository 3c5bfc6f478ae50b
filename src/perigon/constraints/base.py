"""The one small interface every measurement model shares (Ceres-style residual blocks).

A constraint declares the nuisance parameter blocks it needs (besides the robot's kinematic
parameters, block ``"robot"``), the noise standard deviation of each residual row, and evaluates
residuals and their analytic Jacobian with respect to every block it touches. The solver stacks
constraints, whitens rows by their sigma and never knows which model it is solving.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..model import RobotModel
from ..transforms import perpendicular_basis, skew  # noqa: F401  (re-exported for the constraints)

ROBOT = "robot"


@dataclass
class Block:
    """A named parameter block: element names, initial values (mm / rad), default free mask,
    the unit of each element ("mm", "rad" or "1") and a typical magnitude of its unknown part
    (used to scale the solver's variables and in the identifiability threshold)."""

    name: str
    names: list[str]
    x0: np.ndarray
    units: list[str]
    free: np.ndarray
    typical: np.ndarray
    describe: str = ""

    @property
    def size(self) -> int:
        return len(self.names)


@dataclass
class State:
    """Current values of every block during a solve, and a cache shared by the constraints of one
    evaluation (e.g. the beam spots used by pec, radius and point coincidence alike)."""

    robot: RobotModel
    values: dict[str, np.ndarray]
    want_jacobian: bool = True
    cache: dict = field(default_factory=dict)


class Constraint(Protocol):
    name: str
    unit: str               # unit of the residual rows ("rad" or "mm")

    def blocks(self) -> list[Block]:
        """Nuisance blocks this constraint needs (the robot block is implicit)."""

    def sigma(self) -> np.ndarray:
        """(m,) noise standard deviation of each residual row, in ``unit``."""

    def evaluate(self, state: State) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Residuals (m,) and, if ``state.want_jacobian``, {block name: (m, block size)}."""
