"""Validation against tracker points: the registered and TCP-fitted figures (perigon.validate)."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from perigon.model import load_robot
from perigon.rig import default_rig
from perigon.sim.run import simulate
from perigon.validate import _rotation_matrix, model_errors, position_errors, tool_registered_errors

NOMINAL = load_robot("er3b-c30")


def test_rotation_matrix_is_scipys_to_the_last_bit():
    rng = np.random.default_rng(7)
    for exponent in range(-16, 1):
        for _ in range(200):
            w = rng.standard_normal(3) * 10.0 ** exponent
            assert np.array_equal(_rotation_matrix(*w.tolist()), Rotation.from_rotvec(w).as_matrix())


def test_model_errors_give_what_each_figure_gives_alone():
    sim = simulate(NOMINAL, default_rig(), sets=2, seed=3, tracker_points=30,
                   world_options={"tracker_tool_mm": (1.0, -2.0, 40.0)})
    tool = (0.5, -1.5, 39.0)
    errors, fitted = model_errors(NOMINAL, sim.tracker, tool)
    assert np.array_equal(errors["absolute"], position_errors(NOMINAL, sim.tracker, registered=False, tool_mm=tool))
    assert np.array_equal(errors["registered"], position_errors(NOMINAL, sim.tracker, registered=True, tool_mm=tool))
    alone, alone_tool = tool_registered_errors(NOMINAL, sim.tracker, tool)
    assert np.array_equal(errors["registered_tool"], alone)
    assert fitted == [float(v) for v in alone_tool]
    # the TCP fit finds the reflector the model would need and does no worse than the base fit alone
    assert errors["registered_tool"].mean() <= errors["registered"].mean()
