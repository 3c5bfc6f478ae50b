"""The one small interface every measurement model shares (Ceres-style residual blocks), and how a
calibration method built from such models is declared.

A **constraint** owns the nuisance parameter blocks it needs (besides the robot's kinematic
parameters, key ``ROBOT``) as `Block` objects of its own: two instances of one constraint type (two
draw-wire sensors) have two anchor blocks, and the problem names them apart (``wire[0].anchor``,
``wire[1].anchor``); two constraints that share one physical unknown (the laser mounting seen by
several constraints on the same beam spots) hold the same Block object. A constraint gives the
noise of its rows (``sigma()``, or its own ``whiten`` for rows correlated in small groups),
evaluates residuals and their analytic Jacobian with respect to every block it touches (keyed by
the Block objects and ``ROBOT``), and names the robot parameters it cannot see at all, and why
(``nulls``). The solver stacks constraints and never knows which model it is solving.

A **method** (`Method`) is what `perigon calibrate --method NAME` runs: how to read its data, which
constraints to build from them, its command-line options and the nuisance blocks ``--fix`` may
hold. Methods are listed in perigon.registry, one line each.
"""
from __future__ import annotations

import functools

from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

import numpy as np

from ..model import RobotModel
from ..transforms import perpendicular_basis, skew  # noqa: F401  (re-exported for the constraints)

ROBOT = "robot"


@dataclass(eq=False)
class Block:
    """A parameter block: its name, element names, initial values (mm / rad), default free mask, the
    unit of each element ("mm", "rad" or "1") and a typical magnitude of its unknown part (used to
    scale the solver's variables and in the identifiability threshold). Compared and hashed by
    identity: each Block object is one unknown, whatever its name."""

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
    """Current values of every block during a solve (keyed by Block object, the robot's vector by
    ``ROBOT``), and a cache shared by the constraints of one evaluation (e.g. the beam spots used
    by several constraints).

    ``robot_jacobian=False``: the robot's parameters are held in this evaluation (a solve over
    nuisance blocks alone), so every constraint gives its robot Jacobian with no columns, through
    `param_jacobian`, and the costly parameter Jacobian of the arm is never made."""

    robot: RobotModel
    values: dict[Any, np.ndarray]
    want_jacobian: bool = True
    cache: dict = field(default_factory=dict)
    robot_jacobian: bool = True

    def param_jacobian(self, q: np.ndarray) -> np.ndarray:
        """(N, 6, K) the robot's parameter Jacobian at joints q [rad]; (N, 6, 0) where the robot is held."""
        if not self.robot_jacobian:
            return np.zeros((q.shape[0], 6, 0))
        return self.robot.param_jacobian(q)


def kept_per_state(name: str):
    """Decorator of a constraint's method ``f(self, state, *inputs)``: computed once per evaluation
    state and kept in its cache under (name, this object), so that a Jacobian asked for where the
    residuals were just evaluated (the problem hands the residual evaluation's cache on) starts from
    them. ``inputs`` must be functions of the state alone (they are not part of the key)."""
    def decorate(fn):
        @functools.wraps(fn)
        def kept(self, state: State, *inputs):
            key = (name, id(self))
            hit = state.cache.get(key)
            if hit is None:
                hit = state.cache[key] = fn(self, state, *inputs)
            return hit
        return kept
    return decorate


class GroupColumns:
    """Per-row derivatives (R, w) with respect to the w unknowns of each row's own group (a plane, a
    table placement) -> the block Jacobian (R, w * groups), zero elsewhere; the positions are
    computed once, for rows whose groups do not change."""

    def __init__(self, row_group: np.ndarray, width: int, n_groups: int):
        rows = row_group.shape[0]
        self.shape = (rows, width * n_groups)
        cols = width * np.asarray(row_group)[:, None] + np.arange(width)
        self.flat = (np.arange(rows)[:, None] * self.shape[1] + cols).ravel()

    def __call__(self, d_rows: np.ndarray) -> np.ndarray:
        out = np.zeros(self.shape)
        out.put(self.flat, d_rows)
        return out


def starting_values(blocks: list[Block]) -> dict[Block, np.ndarray]:
    """Every block at its starting value."""
    return {b: b.x0 for b in blocks}


@dataclass(frozen=True)
class Null:
    """A robot parameter that a constraint cannot see at all, with the physical reason in words:
    ``what`` the parameter does, ``why`` the measurement is blind to it."""

    parameter: str
    what: str
    why: str


def relative_nulls(why: str, nominal: RobotModel | None = None) -> list[Null]:
    """The parameters that move the whole arm rigidly (DH: theta1 and d1, a turn about / shift along
    the base axis; a URDF-born model: joint 1's origin and offset), for any constraint that compares
    measured points with each other or with unknown fixed points (``why`` says how it is blind)."""
    if nominal is None:
        return [Null("theta1", "turns the whole arm about the base axis", why),
                Null("d1", "shifts the whole arm along the base axis", why)]
    return [Null(name, what, why) for name, what in nominal.base_null_names()]


def flange_transform_nulls(n, why: str) -> list[Null]:
    """The last link's parameters (``n``: the joint count, or the robot model: a URDF-born one names
    its tip origin), a constant change of the flange frame: for a point whose offset in the flange
    frame is itself estimated (a reflector, a wire attachment, a probe tip)."""
    what = "changes the flange frame by a constant transform, as a different tool would"
    if not isinstance(n, int):
        return [Null(name, what, why) for name in n.flange_names()]
    return [Null(f"{k}{n}", what, why) for k in ("a", "alpha", "d", "theta", "beta")]


def flange_turn_nulls(n) -> list[Null]:
    """A point at the flange origin cannot see the flange turn about that origin (``n``: the joint
    count, or the robot model)."""
    what = "turns the flange about its own origin"
    why = "a measured flange position cannot see it"
    if not isinstance(n, int):
        return [Null(name, what, why) for name in n.flange_turn_names()]
    return [Null(f"{k}{n}", what, why) for k in ("alpha", "theta", "beta")]


class Constraint(Protocol):
    kind: str               # the type, e.g. "wire": instances of one kind get namespaced blocks
    unit: str               # unit of the raw residual rows ("rad" or "mm")

    def blocks(self) -> list[Block]:
        """Nuisance blocks this constraint uses (the robot block is implicit)."""

    def sigma(self) -> np.ndarray:
        """(m,) noise standard deviation of each residual row, in ``unit`` (ones where the
        constraint whitens its own rows with a ``whiten(rows)`` method)."""

    def evaluate(self, state: State) -> tuple[np.ndarray, dict[Any, np.ndarray]]:
        """Residuals (m,) and, if ``state.want_jacobian``, {Block or ROBOT: (m, block size)}."""

    def nulls(self, nominal: RobotModel) -> list[Null]:
        """Robot parameters this constraint cannot see at all, and why."""


# ---------------------------------------------------------------------- methods


@dataclass(frozen=True)
class Option:
    """A command-line option of a method: ``flag`` (e.g. "--tracker-frame"), the keyword ``dest`` it
    is passed as, ``kind`` "flag", "float", "text", "choice" or "xyz" (three numbers X,Y,Z), its
    default and help text (units stated). Methods that declare the same flag share one option."""

    flag: str
    dest: str
    kind: str
    help: str
    default: Any = None
    choices: tuple[str, ...] = ()


@dataclass(frozen=True)
class Method:
    """A calibration method: ``load(paths, robot, options) -> Session`` reads DATA (``data`` says
    what it is, for the help), ``build(session, options) -> [constraints]`` makes the problem,
    ``options`` its own command-line options, ``fixable`` the nuisance block names ``--fix`` may
    hold (passed to ``build`` as ``options["fixed"]``). ``solve(session, options)`` replaces the
    whole pipeline when given (an alternative solver, e.g. the paper's printed equations);
    ``report(calibration, before)`` adds method-specific entries (notes, statistics) to a finished
    calibration; ``candidates(nominal)`` the robot parameters it estimates by default."""

    name: str
    help: str
    data: str
    load: Callable[..., Any]
    build: Callable[..., list] | None = None
    options: tuple[Option, ...] = ()
    fixable: tuple[str, ...] = ()
    solve: Callable[..., Any] | None = None
    report: Callable[..., None] | None = None
    loss: str = "linear"
