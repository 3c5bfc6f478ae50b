"""Robots from URDF files (issue 15): real URDFs from example-robot-data (UR5, UR10, Panda).

FK against yourdfpy, analytic Jacobians against finite differences, the model TOML and the exported
URDF round trips, broken URDFs refused in one line, and simulated calibrations of a UR5 (6 joints)
and a Panda (7 joints) from their URDFs: a tracker (registered_tool within the noise floor) and
the PEC rig (combined), on random joint-origin errors (+-0.3 mm, +-0.05 deg).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

yourdfpy = pytest.importorskip("yourdfpy")

from perigon.cli import main  # noqa: E402
from perigon.errors import InputError  # noqa: E402
from perigon.model import load_robot  # noqa: E402
from perigon.sim.world import random_robot  # noqa: E402


def _robots_dir() -> Path:
    from importlib.metadata import PackageNotFoundError, distribution

    try:
        path = Path(distribution("example-robot-data").locate_file("cmeel.prefix/share/example-robot-data/robots"))
    except PackageNotFoundError:
        pytest.skip("example-robot-data is not installed (pip install '.[test]')")
    if not path.is_dir():
        pytest.skip(f"example-robot-data has no robots folder at {path}")
    return path


@pytest.fixture(scope="module")
def robots() -> Path:
    return _robots_dir()


UR5 = ("ur_description/urdf/ur5_robot.urdf", None, "tool0")
UR10 = ("ur_description/urdf/ur10_robot.urdf", "base_link", "ee_link")
PANDA = ("panda_description/urdf/panda.urdf", None, "panda_hand_tcp")
EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "urdf"


def _load(robots: Path, which):
    rel, base, tip = which
    return load_robot(robots / rel, base_link=base, tip_link=tip)


def _rotvec(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(a @ np.swapaxes(b, 1, 2)).as_rotvec()


@pytest.mark.parametrize("which", [UR5, UR10, PANDA], ids=["ur5", "ur10", "panda"])
def test_fk_matches_yourdfpy(robots, which):
    model = _load(robots, which)
    urdf = yourdfpy.URDF.load(str(robots / which[0]), load_meshes=False)
    q = np.random.default_rng(0).uniform(-2.5, 2.5, (25, model.n_joints))
    poses = model.fk(q)
    for i in range(q.shape[0]):
        urdf.update_cfg(dict(zip(model.joint_names, q[i])))
        ref = urdf.get_transform(model.tip_link, model.base_link)
        assert np.abs(ref[:3, 3] * 1000.0 - poses[i, :3, 3]).max() < 1e-6          # mm: 1e-9 m
        assert np.abs(ref[:3, :3] - poses[i, :3, :3]).max() < 1e-12


def test_fk_command_prints_the_urdf_pose_in_mm(robots, capsys):
    rel, _, tip = UR5
    q = [10.0, -35.0, 60.0, -20.0, 45.0, 30.0]
    assert main(["fk", str(robots / rel), "--tip-link", tip, "--q", ",".join(map(str, q)), "--json"]) == 0
    t = np.array(json.loads(capsys.readouterr().out)["T"])
    urdf = yourdfpy.URDF.load(str(robots / rel), load_meshes=False)
    urdf.update_cfg(dict(zip(load_robot(robots / rel, tip_link=tip).joint_names, np.radians(q))))
    ref = urdf.get_transform(tip, "world")
    assert np.abs(t[:3, 3] - 1000.0 * ref[:3, 3]).max() < 1e-6
    assert main(["fk", str(robots / rel), "--tip-link", tip, "--q", ",".join(map(str, q))]) == 0
    assert "position (mm)" in capsys.readouterr().out


def _perturbed(model, seed=3):
    rng = np.random.default_rng(seed)
    v = model.vector()
    scale = np.array([0.5 if model.is_length(n) else 1e-3 for n in model.param_names()])
    return model.with_vector(v + rng.uniform(-1, 1, v.size) * scale)


def _fd_jacobians(model, q, h=1e-6):
    v = model.vector()
    jp = np.zeros((q.shape[0], 6, v.size))
    for k in range(v.size):
        up, dn = v.copy(), v.copy()
        up[k] += h
        dn[k] -= h
        a, b = model.with_vector(up).fk(q), model.with_vector(dn).fk(q)
        jp[:, :3, k] = (a[:, :3, 3] - b[:, :3, 3]) / (2 * h)
        jp[:, 3:, k] = _rotvec(a[:, :3, :3], b[:, :3, :3]) / (2 * h)
    jq = np.zeros((q.shape[0], 6, model.n_joints))
    for k in range(model.n_joints):
        up, dn = q.copy(), q.copy()
        up[:, k] += h
        dn[:, k] -= h
        a, b = model.fk(up), model.fk(dn)
        jq[:, :3, k] = (a[:, :3, 3] - b[:, :3, 3]) / (2 * h)
        jq[:, 3:, k] = _rotvec(a[:, :3, :3], b[:, :3, :3]) / (2 * h)
    return jp, jq


@pytest.mark.parametrize("which", [UR5, PANDA], ids=["ur5", "panda"])
def test_jacobians_against_finite_differences(robots, which):
    model = _perturbed(_load(robots, which))
    q = np.random.default_rng(1).uniform(-2, 2, (6, model.n_joints))
    jp, jq = _fd_jacobians(model, q)
    scale = np.abs(jp).max()
    assert np.abs(model.param_jacobian(q) - jp).max() < 1e-8 * scale + 1e-6
    assert np.abs(model.joint_jacobian(q) - jq).max() < 1e-6


PRISMATIC = """<?xml version="1.0"?>
<robot name="rpr">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.1 0 0.05" rpy="0.3 -0.2 0.1"/><axis xyz="0.6 0 0.8"/><limit lower="-0.2" upper="0.4" effort="1" velocity="1"/></joint>
  <joint name="j3" type="continuous"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0.2 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 1 0"/></joint>
  <joint name="flange" type="fixed"><parent link="l3"/><child link="tool"/><origin xyz="0 0 0.1" rpy="0 0 0.5"/></joint>
</robot>
"""


def test_prismatic_and_continuous_joints(tmp_path):
    path = tmp_path / "rpr.urdf"
    path.write_text(PRISMATIC)
    model = load_robot(path, allow_prismatic=True)            # one leaf: no --tip-link needed
    assert model.joint_types == ("revolute", "prismatic", "revolute")
    assert model.tip_link == "tool" and model.has_tip
    assert model.limits[1].tolist() == [-200.0, 400.0]        # mm
    assert np.isinf(model.limits[2]).all()                    # continuous
    assert model.is_length("dq2") and not model.is_length("dq1") and model.is_length("x_tip")
    q = np.array([[0.4, 120.0, -1.0], [-1.0, -50.0, 2.0]])    # rad, mm, rad
    urdf = yourdfpy.URDF.load(str(path), load_meshes=False)
    for i in range(2):
        urdf.update_cfg({"j1": q[i, 0], "j2": q[i, 1] / 1000.0, "j3": q[i, 2]})
        ref = urdf.get_transform("tool", "base")
        assert np.abs(model.fk(q[i])[0, :3, 3] - 1000.0 * ref[:3, 3]).max() < 1e-9
    pert = _perturbed(model)
    jp, jq = _fd_jacobians(pert, q)
    assert np.abs(pert.param_jacobian(q) - jp).max() < 1e-5
    assert np.abs(pert.joint_jacobian(q) - jq).max() < 1e-6


def test_prismatic_joint_values_are_mm_in_fk_and_refused_where_files_hold_degrees(tmp_path, capsys):
    path = tmp_path / "rpr.urdf"
    path.write_text(PRISMATIC)
    assert main(["fk", str(path), "--q", "20,120,-30", "--json"]) == 0
    t = np.array(json.loads(capsys.readouterr().out)["T"])
    model = load_robot(path, allow_prismatic=True)
    assert np.allclose(t, model.fk(np.array([math.radians(20), 120.0, math.radians(-30)]))[0], atol=1e-9)
    assert main(["simulate", "--robot", str(path), "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert "joint 2 (j2) is prismatic" in err and len(err.strip().splitlines()) == 1


def test_model_toml_round_trip(robots, tmp_path):
    model = _perturbed(_load(robots, PANDA))
    path = tmp_path / "panda.toml"
    model.save(path)
    back = load_robot(path)
    assert back.convention == "urdf" and back.urdf == model.urdf and back.tip_link == "panda_hand_tcp"
    assert back.param_names() == model.param_names()
    q = np.random.default_rng(2).uniform(-2, 2, (50, 7))
    assert np.abs(back.fk(q) - model.fk(q)).max() < 1e-9


def test_export_then_load_is_the_same_robot(robots, tmp_path):
    """Corrected origins and joint offsets written into the source URDF, read back: the same FK to
    1e-9 m, every link and joint name of the source kept (near the UR5's 90 deg pitch too)."""
    model = random_robot(_load(robots, UR5), seed=5)
    assert np.any(model.offsets != 0)
    src = tmp_path / "ur5.toml"
    model.save(src)
    out = tmp_path / "ur5-calibrated.urdf"
    assert main(["export", str(src), "--format", "urdf", "--out", str(out)]) == 0
    back = load_robot(out, tip_link="tool0")
    q = np.random.default_rng(3).uniform(-3, 3, (500, 6))
    assert np.abs(back.fk(q)[:, :3, 3] - model.fk(q)[:, :3, 3]).max() < 1e-6        # mm
    source = yourdfpy.URDF.load(model.urdf, load_meshes=False)
    exported = yourdfpy.URDF.load(str(out), load_meshes=False)
    assert [j.name for j in exported.robot.joints] == [j.name for j in source.robot.joints]
    assert [link.name for link in exported.robot.links] == [link.name for link in source.robot.links]
    # joints outside the chain keep their origins
    src_j = {j.name: j for j in source.robot.joints}
    assert np.array_equal(src_j["base_link-base_fixed_joint"].origin,
                          {j.name: j for j in exported.robot.joints}["base_link-base_fixed_joint"].origin)


def _bad(tmp_path, text, name="bad.urdf") -> str:
    p = tmp_path / name
    p.write_text(text)
    return str(p)


BROKEN = {
    "malformed XML": "<robot name='r'><link name='a'/><joint",
    "not a robot": "<model name='r'/>",
    "a joint names a missing link": PRISMATIC.replace('<child link="l2"/>', '<child link="nowhere"/>'),
    "a link with two parents": PRISMATIC.replace('<parent link="l2"/><child link="l3"/>',
                                                '<parent link="l2"/><child link="l2b"/>').replace(
        '<link name="l3"/>', '<link name="l3"/><link name="l2b"/>').replace(
        '<parent link="l3"/><child link="tool"/>', '<parent link="l3"/><child link="l2"/>'),
    "a floating joint": PRISMATIC.replace('type="continuous"', 'type="floating"'),
    "a revolute joint without limits": PRISMATIC.replace(
        '<limit lower="-3" upper="3" effort="1" velocity="1"/>', ''),
    "a zero axis": PRISMATIC.replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>'),
    "a bad number": PRISMATIC.replace('xyz="0 0 0.3"', 'xyz="0 zero 0.3"'),
    "no movable joint": "<robot name='r'><link name='a'/><link name='b'/><joint name='f' type='fixed'>"
                        "<parent link='a'/><child link='b'/></joint></robot>",
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_broken_urdf_is_refused_in_one_line(tmp_path, capsys, case):
    path = _bad(tmp_path, BROKEN[case])
    capsys.readouterr()
    for argv in (["fk", path, "--q", "0,0,0"], ["simulate", "--robot", path, "--out", str(tmp_path / "s")]):
        assert main(argv) == 2, case
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("perigon: error:") and path in lines[0], (case, captured.err)
        assert "Traceback" not in captured.err
    assert not (tmp_path / "s").exists()


def test_links_are_checked(robots, capsys):
    ur5 = str(robots / UR5[0])
    for argv, words in ((["fk", ur5, "--q", "0,0,0,0,0,0"], "give --tip-link"),
                        (["fk", ur5, "--tip-link", "nope", "--q", "0,0,0,0,0,0"], "no such link"),
                        (["fk", ur5, "--base-link", "tool0", "--tip-link", "base_link", "--q", "0"], "not below")):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert words in err and len(err.strip().splitlines()) == 1
    # the links of one command are not those of the next
    assert main(["fk", ur5, "--tip-link", "tool0", "--q", "0,0,0,0,0,0"]) == 0
    capsys.readouterr()
    assert main(["fk", ur5, "--q", "0,0,0,0,0,0"]) == 2
    capsys.readouterr()


def test_example_urdf_is_the_package_one(robots):
    shipped = EXAMPLE / "ur5_robot.urdf"
    assert shipped.read_bytes() == (robots / UR5[0]).read_bytes()


# ---------------------------------------------------------------------------------------------- calibrations

def _session(robots, tmp_path, which, rig=None, seed=0) -> Path:
    rel, base, tip = which
    out = tmp_path / "session"
    argv = ["simulate", "--robot", str(robots / rel), "--tip-link", tip, "--errors", "random", "--seed", str(seed),
            "--sets", "10", "--out", str(out)]
    if base:
        argv += ["--base-link", base]
    if rig:
        argv += ["--rig", str(rig)]
    assert main(argv) == 0
    return out


def _validate(capsys, model: Path, tracker: Path) -> dict:
    capsys.readouterr()
    assert main(["validate", str(model), str(tracker), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _panda_rig(robots, tmp_path) -> Path:
    text = (EXAMPLE / "panda-rig.toml").read_text()
    rig = tmp_path / "panda-rig.toml"
    rig.write_text(text.replace('robot = "panda.toml"', f'robot = "{robots / PANDA[0]}"'))
    return rig


@pytest.mark.parametrize("which", ["ur5", "panda"])
def test_tracker_calibration_from_urdf_reaches_the_noise_floor(robots, tmp_path, capsys, which):
    """registered_tool mean <= 0.03 mm (the noise floor is about 0.023 mm) on random origin errors."""
    spec = {"ur5": UR5, "panda": PANDA}[which]
    rig = _panda_rig(robots, tmp_path) if which == "panda" else None
    session = _session(robots, tmp_path, spec, rig)
    header = (session / "tracker.csv").read_text().splitlines()[0]
    n = 7 if which == "panda" else 6
    assert header == ",".join([f"q{j + 1}" for j in range(n)] + ["x", "y", "z"])
    model = tmp_path / "model.toml"
    assert main(["calibrate", str(session), "--method", "tracker", "--out", str(model)]) == 0
    doc = _validate(capsys, model, session / "tracker.csv")
    after = doc["registered_tool"]["calibrated"]["mean_mm"]
    before = doc["registered_tool"]["nominal"]["mean_mm"]
    assert after <= 0.03 < before
    # the model TOML needs no flag: fk and export read the URDF and chain it records
    assert main(["fk", str(model), "--q", ",".join(["10"] * n)]) == 0
    assert main(["export", str(model), "--format", "urdf", "--out", str(tmp_path / "cal.urdf")]) == 0
    # compensate finds the nominal chain the model embeds
    targets = tmp_path / "targets.csv"
    frames = load_robot(model).fk(np.radians(np.full((2, n), 15.0)) * [[1], [-1]])
    rpy = Rotation.from_matrix(frames[:, :3, :3]).as_euler("xyz", degrees=True)
    targets.write_text("x,y,z,roll,pitch,yaw\n" + "".join(",".join(f"{v:.6f}" for v in (*f[:3, 3], *r)) + "\n"
                                                         for f, r in zip(frames, rpy)))
    capsys.readouterr()
    assert main(["compensate", str(model), str(targets), "--out", str(tmp_path / "cmd.csv")]) == 0
    assert ", 2 ok," in capsys.readouterr().out


@pytest.mark.parametrize("which", ["ur5", "panda"])
def test_pec_rig_on_a_urdf_robot_says_what_it_identifies(robots, tmp_path, capsys, which):
    spec = {"ur5": UR5, "panda": PANDA}[which]
    rig = _panda_rig(robots, tmp_path) if which == "panda" else None
    session = _session(robots, tmp_path, spec, rig, seed=1)
    capsys.readouterr()
    model = tmp_path / "model.toml"
    assert main(["calibrate", str(session), "--method", "combined", "--out", str(model)]) == 0
    text = capsys.readouterr().out
    assert "z_tip: moves the flange along the laser beam" in text
    assert "x1: shifts joint 1's origin, and with it the whole arm" in text
    assert "(merged)" in text                       # the URDF chain's redundancy, in words
    import tomllib
    cal = tomllib.loads(model.read_text())["calibration"]
    assert cal["nominal_urdf"].endswith(spec[0].split("/")[-1]) and cal["nominal_tip_link"] == spec[2]
    assert (cal["identified"] or cal["partly_identified"]) and cal["unidentifiable"]
    doc = _validate(capsys, model, session / "tracker.csv")
    # the PEC rig sees little of these arms from the paper's 10 sets: no claim of the noise floor,
    # but the calibrated model is not worse than the nominal one
    assert doc["registered_tool"]["calibrated"]["mean_mm"] <= doc["registered_tool"]["nominal"]["mean_mm"]


def test_dh_only_options_refuse_a_urdf_robot(robots, tmp_path, capsys):
    ur5 = str(robots / UR5[0])
    assert main(["simulate", "--robot", ur5, "--tip-link", "tool0", "--errors", "paper-table1",
                 "--out", str(tmp_path / "s")]) == 2
    assert "DH parameters" in capsys.readouterr().err
    with pytest.raises(InputError, match="URDF-born"):
        from perigon.identify import parse_params
        parse_params("paper", load_robot(ur5, tip_link="tool0"))
    m = load_robot(ur5, tip_link="tool0")
    assert math.isclose(len(m.param_names()), 7 * 6 + 6)


def test_a_urdf_born_model_toml_is_checked_and_export_names_a_missing_source(robots, tmp_path, capsys):
    import tomllib

    import tomli_w

    good = tmp_path / "good.toml"
    _load(robots, UR5).save(good)
    doc = tomllib.loads(good.read_text())
    cases = {"no urdf": {k: v for k, v in doc.items() if k != "urdf"},
             "a joint without xyz": {**doc, "joints": [{k: v for k, v in doc["joints"][0].items() if k != "xyz"},
                                                      *doc["joints"][1:]]},
             "a broken chain": {**doc, "joints": [doc["joints"][0], doc["joints"][2]]},
             "an unknown prior key": {**doc, "prior": {"a1": 0.1}}}
    for case, bad in cases.items():
        path = tmp_path / "bad.toml"
        path.write_text(tomli_w.dumps(bad))
        assert main(["fk", str(path), "--q", "0,0,0,0,0,0"]) == 2, case
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and str(path) in err and "Traceback" not in err, (case, err)
    moved = {**doc, "urdf": str(tmp_path / "gone.urdf")}
    path = tmp_path / "moved.toml"
    path.write_text(tomli_w.dumps(moved))
    assert main(["fk", str(path), "--q", "0,0,0,0,0,0"]) == 0          # the TOML holds the whole chain
    capsys.readouterr()
    assert main(["export", str(path), "--format", "urdf"]) == 2           # writing the URDF back needs it
    err = capsys.readouterr().err
    assert "gone.urdf" in err and len(err.strip().splitlines()) == 1
