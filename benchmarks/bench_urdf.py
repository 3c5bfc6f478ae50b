"""Robots from URDF files (issue 15), printed, not asserted.

* FK agreement with yourdfpy (and Pinocchio where `pin` is installed) on the UR5, UR10 and Panda
  URDFs of example-robot-data: the largest tip position difference over 1000 random joint vectors;
* times: FK of 1 and of 1000 poses, the parameter Jacobian of 1000 poses (URDF-born models; the
  DH kernels are in bench_kinematics.py);
* simulated tracker calibration (50 points, reflector offset unknown) of the UR5 and the Panda on
  random joint-origin errors (every origin position +-0.3 mm, every angle +-0.05 deg, the joint
  offsets too; `--errors random`), seeds ``SEEDS``: mean position error after base and TCP fit
  (registered_tool) on 50 held-out points, and the noise floor (the true robot, same points);
* the PEC rig (combined) on the paper's 10 sets and on the `perigon plan` session (UR5: the
  default rig; Panda: examples/urdf/panda-rig.toml);
* export -> load -> FK round trip of a calibrated model (largest position difference).

Run:  python benchmarks/bench_urdf.py [--draws N] [--no-plan]
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from perigon.cli import main
from perigon.model import load_robot
from perigon.validate import tool_registered_errors

SEEDS = (101, 102, 103, 104, 105)
ROOT = Path(__file__).resolve().parent.parent


def robots_dir() -> Path:
    from importlib.metadata import distribution

    return Path(distribution("example-robot-data").locate_file("cmeel.prefix/share/example-robot-data/robots"))


ROBOTS = {"UR5": ("ur_description/urdf/ur5_robot.urdf", None, "tool0"),
          "UR10": ("ur_description/urdf/ur10_robot.urdf", None, "tool0"),
          "Panda": ("panda_description/urdf/panda.urdf", None, "panda_hand_tcp")}


def fk_agreement(name: str) -> tuple[float, float | None]:
    import yourdfpy

    rel, base, tip = ROBOTS[name]
    path = robots_dir() / rel
    model = load_robot(path, base, tip)
    q = np.random.default_rng(0).uniform(-3, 3, (1000, model.n_joints))
    ours = model.fk(q)[:, :3, 3]
    urdf = yourdfpy.URDF.load(str(path), load_meshes=False)
    worst = 0.0
    for i in range(q.shape[0]):
        urdf.update_cfg(dict(zip(model.joint_names, q[i])))
        worst = max(worst, float(np.abs(urdf.get_transform(tip, model.base_link)[:3, 3] * 1e3 - ours[i]).max()))
    try:
        import pinocchio as pin
    except ImportError:
        return worst, None
    pm = pin.buildModelFromUrdf(str(path))
    data = pm.createData()
    frame = pm.getFrameId(tip)
    order = [pm.names[i] for i in range(1, pm.njoints)]
    worst_pin = 0.0
    for i in range(q.shape[0]):
        qp = np.zeros(pm.nq)
        for j, jn in enumerate(model.joint_names):
            qp[pm.joints[pm.getJointId(jn)].idx_q] = q[i, j]
        pin.framesForwardKinematics(pm, data, qp)
        base_id = pm.getFrameId(model.base_link)
        t = data.oMf[base_id].inverse() * data.oMf[frame]
        worst_pin = max(worst_pin, float(np.abs(t.translation * 1e3 - ours[i]).max()))
    del order
    return worst, worst_pin


def timings(name: str) -> tuple[float, float, float]:
    rel, base, tip = ROBOTS[name]
    model = load_robot(robots_dir() / rel, base, tip)
    q = np.random.default_rng(1).uniform(-2, 2, (1000, model.n_joints))

    def best(f, reps):
        out = []
        for _ in range(reps):
            t0 = time.perf_counter()
            f()
            out.append(time.perf_counter() - t0)
        return min(out)

    return (best(lambda: model.fk(q[:1]), 200) * 1e6, best(lambda: model.fk(q), 20) * 1e3,
            best(lambda: model.param_jacobian(q), 10) * 1e3)


def session(name: str, seed: int, out: Path, rig: Path | None = None, plan: Path | None = None) -> Path:
    rel, base, tip = ROBOTS[name]
    argv = ["simulate", "--robot", str(robots_dir() / rel), "--tip-link", tip, "--errors", "random", "--seed",
            str(seed), "--sets", "10", "--out", str(out), "--force"]
    if rig:
        argv += ["--rig", str(rig)]
    if plan:
        argv += ["--plan", str(plan)]
    assert quiet(argv) == 0, argv
    return out


def quiet(argv) -> int:
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        return main(argv)


def scores(folder: Path, model_path: Path) -> tuple[float, float, float]:
    """(nominal, calibrated, true robot) mean registered_tool error [mm] on tracker.csv."""
    from perigon.measurements import read_tracker
    from perigon.sim.run import read_truth

    model = load_robot(model_path)
    nominal = load_robot(folder / "nominal.toml")
    points = read_tracker(folder / "tracker.csv", nominal.n_joints)
    true, _ = read_truth(folder / "truth.toml")
    out = []
    for m in (nominal, model, true):
        out.append(float(np.mean(tool_registered_errors(m, points)[0])))
    return tuple(out)


def rig_for(name: str, tmp: Path) -> Path | None:
    if name != "Panda":
        return None
    rig = tmp / "panda-rig.toml"
    rig.write_text((ROOT / "examples" / "urdf" / "panda-rig.toml").read_text().replace(
        'robot = "panda.toml"', f'robot = "{robots_dir() / ROBOTS["Panda"][0]}"'))
    return rig


def main_bench(argv: list[str]) -> None:
    draws = int(argv[argv.index("--draws") + 1]) if "--draws" in argv else len(SEEDS)
    seeds = SEEDS[:draws]
    print("FK agreement, largest tip position difference over 1000 random joint vectors [mm]")
    for name in ROBOTS:
        ydf, pin_err = fk_agreement(name)
        print(f"  {name:6s} yourdfpy {ydf:.2e} mm" + (f", Pinocchio {pin_err:.2e} mm" if pin_err is not None
                                                      else ", Pinocchio not installed"))
    print("times (URDF-born model, best of several; a shared machine: noisy)")
    for name in ("UR5", "Panda"):
        one, fk_n, jac_n = timings(name)
        print(f"  {name:6s} FK 1 pose {one:.0f} us, FK 1000 poses {fk_n:.2f} ms, parameter Jacobian 1000 poses "
              f"{jac_n:.2f} ms")
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        for name in ("UR5", "Panda"):
            rig = rig_for(name, tmp)
            rows = []
            for seed in seeds:
                folder = session(name, seed, tmp / f"{name}-{seed}", rig)
                t0 = time.perf_counter()
                assert quiet(["calibrate", str(folder), "--method", "tracker", "--out", str(folder / "t.toml")]) == 0
                dt = time.perf_counter() - t0
                rows.append((*scores(folder, folder / "t.toml"), dt))
            r = np.array(rows)
            print(f"tracker calibration, {name}, {len(seeds)} random robots: registered_tool mean "
                  f"{r[:, 1].mean():.4f} mm (worst {r[:, 1].max():.4f}; nominal {r[:, 0].mean():.3f}; noise floor, the "
                  f"true robot, {r[:, 2].mean():.4f}); calibrate {r[:, 3].mean():.2f} s")
            for label, plan in (("paper's 10 sets", None), ("perigon plan", "plan")):
                if plan and "--no-plan" in argv:
                    continue
                plan_path = None
                if plan:
                    rig_path = rig or tmp / "ur5-rig.toml"
                    if rig is None:
                        from perigon.rig import default_rig
                        r0 = default_rig()
                        from dataclasses import replace
                        replace(r0, robot=str(robots_dir() / ROBOTS[name][0])).save(rig_path)
                    plan_path = tmp / f"{name}-plan.toml"
                    t0 = time.perf_counter()
                    assert quiet(["plan", "--robot", str(robots_dir() / ROBOTS[name][0]), "--tip-link",
                                  ROBOTS[name][2], "--rig", str(rig_path), "--out", str(plan_path), "--force"]) == 0
                    print(f"  perigon plan for the {name}: {time.perf_counter() - t0:.1f} s")
                rows = []
                for seed in seeds:
                    folder = session(name, seed, tmp / f"{name}-pec-{seed}", rig if not plan else rig_path,
                                     plan_path)
                    assert quiet(["calibrate", str(folder), "--method", "combined", "--out", str(folder / "c.toml")]) == 0
                    rows.append(scores(folder, folder / "c.toml"))
                r = np.array(rows)
                print(f"PEC rig (combined), {name}, {label}: registered_tool mean {r[:, 1].mean():.4f} mm (worst "
                      f"{r[:, 1].max():.4f}; nominal {r[:, 0].mean():.3f}; noise floor {r[:, 2].mean():.4f})")
        # export -> load -> FK
        folder = tmp / f"UR5-{seeds[0]}"
        assert quiet(["export", str(folder / "t.toml"), "--format", "urdf", "--out", str(tmp / "cal.urdf")]) == 0
        model = load_robot(folder / "t.toml")
        back = load_robot(tmp / "cal.urdf", tip_link="tool0")
        q = np.random.default_rng(2).uniform(-3, 3, (1000, 6))
        print(f"export -> load -> FK round trip (UR5, 1000 poses): {np.abs(back.fk(q) - model.fk(q))[:, :3, 3].max():.2e} mm")


if __name__ == "__main__":
    main_bench(sys.argv[1:])
