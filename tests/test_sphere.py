"""The sphere method (touch-probe points on spheres of known radius): the constraint type added as one
module and one registry line (issue 14's worked example)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from perigon.calibrate import calibrate
from perigon.cli import main
from perigon.constraints.base import ROBOT, State
from perigon.constraints.sphere import SphereTouches, Touches, load
from perigon.errors import InputError
from perigon.kinematics import frame_from_z
from perigon.model import load_robot
from perigon.rig import RigNoise
from perigon.sim.world import random_robot

NOMINAL = load_robot("er3b-c30")
STYLUS_MM = np.array([2.0, -1.5, 60.0])
RADIUS_MM = 12.5 + 1.5          # reference sphere 25 mm diameter, stylus ball 3 mm diameter


def touches(true, centre, n, seed):
    """Joints at which the TRUE robot's stylus centre lies on the sphere: probe axis (flange z) pointing
    at the centre from directions over the upper hemisphere, random roll."""
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((4 * n, 3))
    u[:, 2] = np.abs(u[:, 2]) + 0.3
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    rot = frame_from_z(-u, rng.uniform(-math.pi, math.pi, 4 * n))
    target = np.tile(np.eye(4), (4 * n, 1, 1))
    target[:, :3, :3] = rot
    target[:, :3, 3] = centre + RADIUS_MM * u - np.einsum("nij,j->ni", rot, STYLUS_MM)
    res = true.ik(target, np.radians([0.0, -30.0, 20.0, 0.0, -60.0, 0.0]), seed=seed, restarts=4)
    q = res.q[res.success & true.within_limits(res.q, math.radians(2.0))][:n]
    assert q.shape[0] == n
    return q


def write(path, q):
    lines = [",".join(f"q{j + 1}" for j in range(q.shape[1]))]
    lines += [",".join(f"{v:.6f}" for v in row) for row in np.degrees(q)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_sphere_jacobian_matches_finite_differences():
    true = random_robot(NOMINAL, 3)
    q = touches(true, np.array([420.0, 60.0, 150.0]), 12, seed=1)
    con = SphereTouches(Touches(q=q, rows=np.arange(2, 14), source="x"), NOMINAL, RADIUS_MM, RigNoise())
    values = {con.centre: np.array([421.0, 58.0, 151.0]), con.tool: STYLUS_MM + 0.5}
    r, jac = con.evaluate(State(robot=true, values=values))
    h = 1e-6
    vec = true.vector()
    num = np.zeros((r.size, vec.size))
    for k in range(vec.size):
        vp, vm = vec.copy(), vec.copy()
        vp[k] += h
        vm[k] -= h
        num[:, k] = (con.evaluate(State(robot=true.with_vector(vp), values=values, want_jacobian=False))[0]
                     - con.evaluate(State(robot=true.with_vector(vm), values=values, want_jacobian=False))[0]) / (2 * h)
    assert np.abs(jac[ROBOT] - num).max() < 1e-5 * max(1.0, np.abs(num).max())
    for block in (con.centre, con.tool):
        for k in range(3):
            vp = {**values, block: values[block].copy()}
            vm = {**values, block: values[block].copy()}
            vp[block][k] += h
            vm[block][k] -= h
            d = (con.evaluate(State(robot=true, values=vp, want_jacobian=False))[0]
                 - con.evaluate(State(robot=true, values=vm, want_jacobian=False))[0]) / (2 * h)
            assert np.allclose(jac[block][:, k], d, atol=1e-7)


def test_two_spheres_calibrate_the_robot_and_find_the_stylus(tmp_path, capsys):
    """Touches on two reference spheres (noise-free joints of a random robot): the stylus offset is
    found, both centres, and the stylus positions of new touches are predicted far better than by the
    nominal model."""
    true = random_robot(NOMINAL, 4)
    centres = [np.array([420.0, 80.0, 120.0]), np.array([300.0, -260.0, 260.0])]
    files = [write(tmp_path / f"sphere{i}.csv", touches(true, c, 60, seed=10 + i)) for i, c in enumerate(centres)]
    out = tmp_path / "m.toml"
    assert main(["calibrate", *map(str, files), "--method", "sphere", "--robot", "er3b-c30",
                 "--sphere-radius-mm", str(RADIUS_MM), "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["converged"]
    nuis = doc["nuisance"]
    assert set(nuis) == {"sphere[0].centre", "sphere[1].centre", "sphere[0].stylus", "sphere[1].stylus"}
    for i, c in enumerate(centres):
        got = [nuis[f"sphere[{i}].centre"][f"centre_{a}_mm"] for a in "xyz"]
        assert np.allclose(got, c, atol=1.0)          # up to the unseen base frame (theta1, d1)
    assert {"theta1", "d1"} <= set(doc["unidentifiable"])
    # held-out touches on a third sphere: the calibrated model (its centre and stylus fitted there, the
    # robot held) against the nominal model treated the same way
    session = load(files, "er3b-c30", {})
    cal = calibrate(session, "sphere", sphere_radius_mm=RADIUS_MM)
    held = touches(true, np.array([350.0, 200.0, 300.0]), 40, seed=30)
    after = held_out_rms(cal.model, held)
    before = held_out_rms(NOMINAL, held)
    assert after < 0.05 * before, (before, after)          # measured: 0.069 -> 0.0005 mm (noise-free joints)


def held_out_rms(model, q):
    """RMS [mm] of |p + R t - c| - r on touches q, with only the centre and stylus fitted (robot held)."""
    from perigon.identify import Problem, solve

    con = SphereTouches(Touches(q=q, rows=np.arange(q.shape[0]), source="held"), model, RADIUS_MM, RigNoise())
    problem = Problem(model, [con], [])
    sol = solve(problem, problem.free0)
    return float(np.sqrt(np.mean(problem.raw_residuals(sol.x)[0] ** 2)))


def test_the_radius_is_required_and_options_of_other_methods_refused(tmp_path, capsys):
    true = random_robot(NOMINAL, 5)
    f = write(tmp_path / "s.csv", touches(true, np.array([420.0, 60.0, 150.0]), 12, seed=3))
    assert main(["calibrate", str(f), "--method", "sphere", "--robot", "er3b-c30", "--out",
                 str(tmp_path / "m.toml")]) == 2
    assert "--sphere-radius-mm" in capsys.readouterr().err
    assert main(["calibrate", str(f), "--method", "sphere", "--robot", "er3b-c30", "--sphere-radius-mm", "14",
                 "--drift", "--out", str(tmp_path / "m.toml")]) == 2
    err = capsys.readouterr().err
    assert "--drift applies to --method combined" in err
    short = write(tmp_path / "few.csv", touches(true, np.array([420.0, 60.0, 150.0]), 5, seed=3))
    with pytest.raises(InputError, match="touches"):
        load([short], "er3b-c30", {})
