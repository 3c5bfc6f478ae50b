"""Floors of a simulated session, computed from the truth: what is left when parts of the truth are
known, in the frames a user validates in. Each is a model one could have, not a bound on estimators.

* **noise floor**: the true robot itself. What the tracker's noise and the robot's repeatability
  leave at the validation points; no model can do better (except by chance).
* **beam floor**: the true robot with theta1, d1, d6 and theta6 at nominal: what no beam constraint
  can see (theta1, d1 move the whole arm; a beam is a line, blind to a move along it and a turn
  about it). After the base frame fit theta1 and d1 cost nothing; after the base *and TCP* fit d6
  and theta6 cost nothing either, so the beam floor after base and TCP fit is the noise floor.
* **mounting floor**: also a6 and alpha6 at nominal: what a beam cannot tell from the laser's own
  mounting offset and tilt. After the base and TCP fit this too is the noise floor.

So an estimator on PSD data can, in principle, reach the noise floor after base and TCP fit; the
gap between a method's figure and these floors is what its plan and its estimator leave.
"""
from __future__ import annotations

from dataclasses import dataclass

from .model import RobotModel
from .sim.run import Simulation
from .validate import stats, validate

#: parameters of the last link (for an n-joint robot, j = n) and the base held at nominal, per floor
FLOOR_PARAMETERS = {"noise": (), "beam": ("theta1", "d1", "d{n}", "theta{n}"),
                    "mounting": ("theta1", "d1", "d{n}", "theta{n}", "a{n}", "alpha{n}")}
FLOOR_WORDS = {"noise": "the true robot (tracker noise and repeatability only)",
               "beam": "the truth with theta1, d1, d6, theta6 at nominal (what no beam can see)",
               "mounting": "the truth with theta1, d1, d6, theta6, a6, alpha6 at nominal (also what a beam "
                           "cannot tell from the laser's mounting)"}


def floor_robot(nominal: RobotModel, true: RobotModel, which: str) -> RobotModel:
    """The true robot with the parameters of floor ``which`` set back to their nominal values."""
    n = nominal.n_joints
    names = [p.format(n=n) for p in FLOOR_PARAMETERS[which]]
    vec = true.vector()
    nom = nominal.vector()
    for name in names:
        k = nominal.param_index(name)
        vec[k] = nom[k]
    return nominal.with_vector(vec, name=f"{nominal.name} {which} floor")


@dataclass(frozen=True)
class Floors:
    """Mean and max errors [mm] of each floor model, registered and after base and TCP fit."""

    values: dict[str, dict[str, dict[str, float]]]    # floor -> frame -> {mean_mm, max_mm}

    def as_dict(self) -> dict:
        return {name: {**frames, "what": FLOOR_WORDS[name]} for name, frames in self.values.items()}

    def mean(self, which: str, frame: str = "registered_tool") -> float:
        return self.values[which][frame]["mean_mm"]


def floors(sim: Simulation) -> Floors:
    """The three floors of a simulated session at its validation points."""
    out = {}
    tool = sim.world.tracker_tool_mm
    for which in FLOOR_PARAMETERS:
        model = floor_robot(sim.nominal, sim.world.robot, which)
        v = validate(sim.nominal, model, sim.tracker, tool_mm=tool)
        out[which] = {frame: {k: val for k, val in stats(v.errors[frame]["calibrated"]).as_dict().items()
                              if k != "rms_mm"} for frame in ("registered", "registered_tool")}
    return Floors(out)
