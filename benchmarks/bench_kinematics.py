"""Timings of perigon's kinematics against Pinocchio and the Robotics Toolbox, each on its fast path.

Run:  python benchmarks/bench_kinematics.py [--quick]
Peers (optional), in their own venv outside the repository (pybotics' numpy < 2 conflicts with
them, see README "Speed"):  python3 -m venv /work/venvs/pin && /work/venvs/pin/bin/pip install -e .
pin roboticstoolbox-python  and run this script with /work/venvs/pin/bin/python.

Prints microseconds per joint configuration for the ER3B-C30 of the paper's Table 3 (standard DH),
every figure the best of 5 repeats (each repeat long enough to average out timer and call noise;
the machine's load average is printed: timings taken while other work runs are noisy):

* one pose: FK (flange 4x4) and IK (flange pose from 0.1 rad away; median over 200 targets);
* forward kinematics, N = 1 000 and 100 000 configurations;
* the identification Jacobian, N = 50 and 10 000: perigon's (N, 6, 30) DH + Hayati columns, and
  Pinocchio's ``computeFrameKinematicRegressor``, which computes the identification Jacobian with
  respect to the 6 placement errors of every joint (N, 6, 36; perigon's columns lie in its span,
  checked below);
* the geometric joint Jacobian, N = 10 000.

perigon's memos of repeated batches are switched off, so that every perigon figure is the computation
itself, not a look-up of the previous call's answer.

Each peer is built as the same chain and checked against perigon (positions to 1e-6 mm, rotations
and Jacobians to 1e-9 relative) before it is timed; a peer that disagrees is reported, not timed.
Pinocchio's Python API has no batch call, so it runs as a Python loop over its C++ calls (its
documented use); its fast path is ``forwardKinematics`` alone (joint placements, no flange
matrix), and for the flange 4x4 ``forwardKinematics`` + ``updateFramePlacement(...).homogeneous``.
The Robotics Toolbox's ``ETS.eval(q)`` takes the whole (N, n) batch in one C call. "ratio" is
perigon's time for the same group and N divided by the peer's (below 1: perigon is faster). The
targets of issue 16 and their verdicts close the output.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from perigon import blas
from perigon import kinematics as kin
from perigon.model import load_robot

ROBOT = "er3b-c30"
SEED = 12345


# ----------------------------------------------------------------------------------------------
# timing


def _loops_for(fn: Callable[[], object], min_time: float) -> int:
    """How many calls of ``fn`` last about ``min_time`` seconds (like timeit's autorange)."""
    fn()                                                   # warm up (caches, lazy initialisation)
    loops = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(loops):
            fn()
        elapsed = time.perf_counter() - t0
        if elapsed >= min_time or loops >= 1 << 20:
            return loops
        loops *= 2 if elapsed == 0 else max(2, min(10, int(min_time / elapsed) + 1))


def time_interleaved(entries: list[tuple[Callable[[], object], int]], min_time: float = 0.2,
                     repeats: int = 5) -> list[float]:
    """Best-of-``repeats`` microseconds per configuration for each (fn, N) entry.

    The entries of one comparison are timed in turns (perigon, peer, perigon, peer, ...), so that a
    change of the machine's load during the run affects them alike and their ratio stays fair.
    """
    loops = [_loops_for(fn, min_time) for fn, _ in entries]
    best = [float("inf")] * len(entries)
    for _ in range(repeats):
        for i, (fn, _) in enumerate(entries):
            t0 = time.perf_counter()
            for _ in range(loops[i]):
                fn()
            best[i] = min(best[i], (time.perf_counter() - t0) / loops[i])
    return [b / n * 1e6 for b, (_, n) in zip(best, entries)]


@dataclass
class Row:
    group: str                # rows of one group and N are compared with perigon's row
    operation: str
    n: int
    implementation: str
    us: float | None          # None: not timed (or, before `measure`, not yet)
    note: str = ""
    fn: Callable[[], object] | None = None      # what is timed


def measure(rows: list[Row], min_time: float) -> None:
    """Time every row that has a function, the rows of one group and N in turns."""
    groups: dict[tuple[str, int], list[Row]] = {}
    for r in rows:
        if r.fn is not None:
            groups.setdefault((r.group, r.n), []).append(r)
    for members in groups.values():
        for r, us in zip(members, time_interleaved([(r.fn, r.n) for r in members], min_time)):
            r.us = us


# ----------------------------------------------------------------------------------------------
# peers


def rz3(t: float) -> np.ndarray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rx3(t: float) -> np.ndarray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def ry3(t: float) -> np.ndarray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


class PinocchioPeer:
    """The standard-DH chain as a Pinocchio model: revolute-z joints whose placements carry the
    previous joint's constant part Tz(d) Tx(a) Rx(alpha) Ry(beta) and this joint's offset Rz(theta);
    the last constant part is an operational frame "flange"."""

    name = "pinocchio"

    def __init__(self, params: np.ndarray):
        import pinocchio as pin

        self.pin = pin
        self.version = pin.__version__
        model = pin.Model()
        parent = 0
        previous = pin.SE3.Identity()
        for j, (a, alpha, d, theta, beta) in enumerate(params):
            placement = previous * pin.SE3(rz3(theta), np.zeros(3))
            parent = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{j + 1}")
            previous = pin.SE3(rx3(alpha) @ ry3(beta), np.array([a, 0.0, d]))
        try:                                              # pin >= 3: (name, joint, placement, type)
            frame = pin.Frame("flange", parent, previous, pin.FrameType.OP_FRAME)
        except TypeError:                                 # pin 2.x also wants the parent frame
            frame = pin.Frame("flange", parent, 0, previous, pin.FrameType.OP_FRAME)
        self.frame_id = model.addFrame(frame)
        self.last_joint = parent
        self.model, self.data = model, model.createData()

    def fk_placements(self, q: np.ndarray) -> None:
        """forwardKinematics only: joint placements in data.oMi, no flange matrix built (fast path)."""
        pin, model, data = self.pin, self.model, self.data
        for qi in q:
            pin.forwardKinematics(model, data, qi)

    def fk_matrices(self, q: np.ndarray) -> np.ndarray:
        """forwardKinematics + the flange frame's placement as 4x4 matrices into an (N, 4, 4) array."""
        pin, model, data, fid = self.pin, self.model, self.data, self.frame_id
        fk, place = pin.forwardKinematics, pin.updateFramePlacement
        out = np.empty((q.shape[0], 4, 4))
        for i, qi in enumerate(q):
            fk(model, data, qi)
            out[i] = place(model, data, fid).homogeneous
        return out

    def fk_one(self, q: np.ndarray) -> np.ndarray:
        pin = self.pin
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.frame_id).homogeneous

    def regressor(self, q: np.ndarray) -> np.ndarray:
        """forwardKinematics + computeFrameKinematicRegressor (flange, LOCAL_WORLD_ALIGNED): the
        identification Jacobian w.r.t. every joint placement's 6 errors, into an (N, 6, 6n) array."""
        pin, model, data, fid = self.pin, self.model, self.data, self.frame_id
        fk, reg, ref = pin.forwardKinematics, pin.computeFrameKinematicRegressor, pin.LOCAL_WORLD_ALIGNED
        out = np.empty((q.shape[0], 6, 6 * model.njoints - 6))
        for i, qi in enumerate(q):
            fk(model, data, qi)
            out[i] = reg(model, data, fid, ref)
        return out

    def joint_jacobian(self, q: np.ndarray) -> np.ndarray:
        pin, model, data, fid = self.pin, self.model, self.data, self.frame_id
        out = np.empty((q.shape[0], 6, q.shape[1]))
        for i, qi in enumerate(q):
            out[i] = pin.computeFrameJacobian(model, data, qi, fid, pin.LOCAL_WORLD_ALIGNED)
        return out


class RtbPeer:
    """The standard-DH chain as a roboticstoolbox DHRobot, evaluated through its ETS (C code)."""

    name = "roboticstoolbox"

    def __init__(self, params: np.ndarray):
        import roboticstoolbox as rtb

        if np.any(params[:, kin.BETA] != 0.0):
            raise ValueError("RevoluteDH has no Hayati beta")
        self.version = rtb.__version__
        links = [rtb.RevoluteDH(a=a, alpha=alpha, d=d, offset=theta) for a, alpha, d, theta, _ in params]
        self.robot = rtb.DHRobot(links, name=ROBOT)
        self.ets = self.robot.ets()

    def fk_matrices(self, q: np.ndarray) -> np.ndarray:
        return self.ets.eval(q)                            # (N, 4, 4), one C call for the batch

    def fk_one(self, q: np.ndarray) -> np.ndarray:
        return self.ets.eval(q)

    def joint_jacobian(self, q: np.ndarray) -> np.ndarray:
        ets = self.ets
        out = np.empty((q.shape[0], 6, q.shape[1]))
        for i, qi in enumerate(q):
            out[i] = ets.jacob0(qi)
        return out


def load_peer(cls, params):
    """(peer, None) or (None, reason)."""
    try:
        return cls(params), None
    except ImportError as exc:
        return None, f"not installed ({exc.name or exc})"
    except Exception as exc:                              # a broken install must not stop the run
        return None, f"unusable: {type(exc).__name__}: {exc}"


def fk_disagreement(t_peer: np.ndarray, t_ref: np.ndarray) -> str | None:
    pos = np.abs(t_peer[:, :3, 3] - t_ref[:, :3, 3]).max()
    rot = np.abs(t_peer[:, :3, :3] - t_ref[:, :3, :3]).max()
    if pos > 1e-6 or rot > 1e-9 or t_peer.shape != t_ref.shape:
        return f"DISAGREES with perigon (position {pos:.2e} mm, rotation {rot:.2e})"
    return None


def jac_disagreement(j_peer: np.ndarray, j_ref: np.ndarray) -> str | None:
    err = np.abs(j_peer - j_ref).max() / np.abs(j_ref).max()
    return f"DISAGREES with perigon (relative {err:.2e})" if err > 1e-9 else None


# ----------------------------------------------------------------------------------------------


def regressor_disagreement(reg: np.ndarray, j_ref: np.ndarray, n: int) -> str | None:
    """Pinocchio's column for a turn of joint j's placement about its own z axis is perigon's theta_j
    column (the offset theta_j sits in that placement, just before the joint turns)."""
    theta = j_ref[:, :, kin.THETA * n:(kin.THETA + 1) * n]
    theirs = reg[:, :, 5::6][:, :, :n]
    err = np.abs(theirs - theta).max() / np.abs(theta).max()
    return f"DISAGREES with perigon's theta columns (relative {err:.2e})" if err > 1e-9 else None


def ik_one_pose_us(model, q_all: np.ndarray, count: int, repeats: int = 3) -> tuple[float, float, float]:
    """Median, mean [us] and mean iterations of `inverse` for one pose, over ``count`` targets
    reached from 0.1 rad away (each target's time the best of ``repeats``)."""
    rng = np.random.default_rng(SEED + 1)
    q_true = q_all[:count] * 0.8
    target = kin.forward("dh", model.params, q_true)
    q0 = q_true + rng.normal(0.0, 0.1, q_true.shape)
    times, iterations = np.full(count, np.inf), np.zeros(count)
    for _ in range(repeats):
        for i in range(count):
            t0 = time.perf_counter()
            res = kin.inverse("dh", model.params, target[i], q0[i], model.limits)
            times[i] = min(times[i], time.perf_counter() - t0)
            iterations[i] = res.iterations
    return float(np.median(times) * 1e6), float(times.mean() * 1e6), float(iterations.mean())


def run(quick: bool = False) -> list[Row]:
    model = load_robot(ROBOT)
    params = model.params
    n = model.n_joints
    rng = np.random.default_rng(SEED)
    lim = model.finite_limits()
    fk_sizes = (1_000, 10_000) if quick else (1_000, 100_000)
    pj_sizes = (50, 1_000) if quick else (50, 10_000)
    jj_n = 1_000 if quick else 10_000
    min_time = 0.02 if quick else 0.2
    q_all = rng.uniform(lim[:, 0], lim[:, 1], (max(fk_sizes), n))

    peers = {}
    for cls in (PinocchioPeer, RtbPeer):
        peer, reason = load_peer(cls, params)
        peers[cls.name] = (peer, reason)

    # check every peer against perigon before timing it
    q_check = q_all[:200]
    t_ref = kin.forward("dh", params, q_check)
    j_ref = kin.joint_jacobian("dh", params, q_check)
    p_ref = kin.param_jacobian("dh", params, q_check)
    for name, (peer, reason) in list(peers.items()):
        if peer is None:
            continue
        problem = fk_disagreement(peer.fk_matrices(q_check), t_ref)
        if problem is None:
            problem = fk_disagreement(peer.fk_one(q_check[0]).reshape(1, 4, 4), t_ref[:1])
        peers[name] = (peer, problem)
        peer.jacobian_problem = jac_disagreement(peer.joint_jacobian(q_check), j_ref)
        if hasattr(peer, "regressor"):
            peer.regressor_problem = regressor_disagreement(peer.regressor(q_check), p_ref, n)

    def usable(name: str, attr: str | None = None):
        peer, reason = peers[name]
        problem = reason or (getattr(peer, attr, None) if peer is not None and attr else None)
        return (None, problem) if peer is None or problem else (peer, None)

    rows: list[Row] = []
    # one pose
    q1 = q_all[0]
    rows.append(Row("FK1", "FK one pose (flange 4x4)", 1, "perigon forward_single",
                    None, fn=lambda: kin.forward_single("dh", params, q1)))
    pin_peer, why = usable("pinocchio")
    if pin_peer is None:
        rows.append(Row("FK1", "FK one pose (flange 4x4)", 1, "pinocchio", None, why))
    else:
        rows.append(Row("FK1", "FK one pose (placements only)", 1, "pinocchio forwardKinematics",
                        None, fn=lambda: pin_peer.fk_placements(q_all[:1])))
        rows.append(Row("FK1", "FK one pose (flange 4x4)", 1, "pinocchio FK + updateFramePlacement",
                        None, fn=lambda: pin_peer.fk_one(q1)))
    rtb_peer, why = usable("roboticstoolbox")
    if rtb_peer is None:
        rows.append(Row("FK1", "FK one pose (flange 4x4)", 1, "roboticstoolbox", None, why))
    else:
        rows.append(Row("FK1", "FK one pose (flange 4x4)", 1, "roboticstoolbox ETS.eval",
                        None, fn=lambda: rtb_peer.fk_one(q1)))
    ik_count = 40 if quick else 200
    ik_median, ik_mean, ik_iter = ik_one_pose_us(model, q_all, ik_count)
    rows.append(Row("IK1", "IK one pose (median)", 1, "perigon inverse", ik_median,
                    f"{ik_count} targets from 0.1 rad away: mean {ik_mean:.0f} us, {ik_iter:.1f} iterations"))

    # batches
    for big_n in fk_sizes:
        q = q_all[:big_n]
        rows.append(Row("FK", "FK (flange 4x4)", big_n, "perigon forward",
                        None, fn=lambda q=q: kin.forward("dh", params, q)))
        if pin_peer is not None:
            rows.append(Row("FK", "FK (joint placements only)", big_n, "pinocchio forwardKinematics loop",
                            None, fn=lambda q=q: pin_peer.fk_placements(q)))
            rows.append(Row("FK", "FK (flange 4x4)", big_n, "pinocchio FK + updateFramePlacement loop",
                            None, fn=lambda q=q: pin_peer.fk_matrices(q)))
        if rtb_peer is not None:
            rows.append(Row("FK", "FK (flange 4x4)", big_n, "roboticstoolbox ETS.eval (C, batch)",
                            None, fn=lambda q=q: rtb_peer.fk_matrices(q)))
    reg_peer, reg_why = usable("pinocchio", "regressor_problem")
    for big_n in pj_sizes:
        q = q_all[:big_n]
        rows.append(Row("PJ", "identification Jacobian", big_n, "perigon param_jacobian (6x30)",
                        None, fn=lambda q=q: kin.param_jacobian("dh", params, q)))
        if reg_peer is None:
            rows.append(Row("PJ", "identification Jacobian", big_n, "pinocchio", None, reg_why))
        else:
            rows.append(Row("PJ", "identification Jacobian", big_n, "pinocchio FK + KinematicRegressor (6x36)",
                            None, fn=lambda q=q: reg_peer.regressor(q)))
    q_jac = q_all[:jj_n]
    rows.append(Row("JJ", "joint Jacobian 6x6", jj_n, "perigon joint_jacobian",
                    None, fn=lambda: kin.joint_jacobian("dh", params, q_jac)))
    for name, label in (("pinocchio", "pinocchio computeFrameJacobian loop"),
                        ("roboticstoolbox", "roboticstoolbox ETS.jacob0 loop")):
        peer, problem = usable(name, "jacobian_problem")
        if peer is None:
            rows.append(Row("JJ", "joint Jacobian 6x6", jj_n, name, None, problem))
        else:
            rows.append(Row("JJ", "joint Jacobian 6x6", jj_n, label,
                            None, fn=lambda peer=peer: peer.joint_jacobian(q_jac)))
    measure(rows, min_time)
    run.peers = peers
    return rows


def format_rows(rows: list[Row]) -> str:
    perigon_us = {(r.group, r.n): r.us for r in rows if r.implementation.startswith("perigon")}
    header = f"{'operation':<30} {'N':>7}  {'implementation':<42} {'us/config':>10} {'ratio':>7}  note"
    lines = [header, "-" * len(header)]
    for r in rows:
        us = "-" if r.us is None else f"{r.us:.3f}"
        ratio = ""
        if r.us is not None and not r.implementation.startswith("perigon") and perigon_us.get((r.group, r.n)):
            ratio = f"{perigon_us[(r.group, r.n)] / r.us:.2f}"
        lines.append(f"{r.operation:<30} {r.n:>7}  {r.implementation:<42} {us:>10} {ratio:>7}  {r.note}"
                     .rstrip())
    return "\n".join(lines)


def _find(rows: list[Row], group: str, n: int, prefix: str) -> float | None:
    for r in rows:
        if r.group == group and r.n == n and r.implementation.startswith(prefix) and r.us is not None:
            return r.us
    return None


def targets(rows: list[Row], quick: bool) -> list[str]:
    """Issue 16's targets, each with its verdict from this run's numbers."""
    out = []

    def verdict(ok: bool) -> str:
        return "met" if ok else "MISSED"

    fk1 = _find(rows, "FK1", 1, "perigon")
    out.append(f"target one-pose FK <= 5 us: {fk1:.2f} us -> {verdict(fk1 <= 5.0)}")
    ik1 = _find(rows, "IK1", 1, "perigon")
    out.append(f"target one-pose IK <= 200 us: median {ik1:.0f} us -> {verdict(ik1 <= 200.0)}")
    n_fk = max(r.n for r in rows if r.group == "FK")
    mine = _find(rows, "FK", n_fk, "perigon")
    out.append(f"target FK N={n_fk} <= 0.10 us/config: {mine:.3f} us -> {verdict(mine <= 0.10)}")
    pin_fk = _find(rows, "FK", n_fk, "pinocchio forwardKinematics")
    if pin_fk is None:
        out.append(f"target FK N={n_fk} <= 0.5 x Pinocchio FK-only: not measured (pinocchio not available)")
    else:
        out.append(f"target FK N={n_fk} <= 0.5 x Pinocchio FK-only: {mine / pin_fk:.2f} x -> "
                   f"{verdict(mine <= 0.5 * pin_fk)}")
    for big_n in sorted({r.n for r in rows if r.group == "PJ"}):
        ours, theirs = _find(rows, "PJ", big_n, "perigon"), _find(rows, "PJ", big_n, "pinocchio")
        if theirs is None:
            out.append(f"target identification Jacobian N={big_n} <= 1.0 x Pinocchio's regressor: not measured")
        else:
            out.append(f"target identification Jacobian N={big_n} <= 1.0 x Pinocchio's regressor: "
                       f"{ours / theirs:.2f} x -> {verdict(ours <= theirs)}")
    if quick:
        out.append("(--quick: smaller N and shorter timings than the targets are stated for)")
    return out


def fk_breakdown(params: np.ndarray, big_n: int, repeats: int = 5) -> list[str]:
    """Where the batch FK's time goes, microseconds per configuration (best of ``repeats``): the
    joint factors exp(-i phi) of a block (`_joint_rotors`: one tan and seven elementwise passes
    over its n angles), one joint's two passes (the complex multiplication of the column pair by
    Rz, the product with the constant 4x4), and the whole `forward` (which also writes the
    (N, 4, 4) output), on blocks of `FK_BLOCK` configurations."""
    chain = kin._chain("dh", params)
    m = min(kin.FK_BLOCK, big_n)
    q = np.random.default_rng(SEED).uniform(-np.pi, np.pi, (m, chain.n))
    t, h, w = np.empty((chain.n, m)), np.empty((chain.n, m)), np.empty((chain.n, m), complex)
    frame, other = np.empty((m, 3, 4)), np.empty((m, 3, 4))
    frame[:] = np.eye(3, 4)
    z, rows, rows2 = kin._columns01(frame), frame.reshape(-1, 4), other.reshape(-1, 4)
    kin._joint_rotors(chain, q, t, h, w)
    wj = w[1][:, None]

    def one_joint():
        np.multiply(z, wj, out=z)
        np.matmul(rows, chain.factors[1], out=rows2)

    q_all = np.random.default_rng(SEED).uniform(-np.pi, np.pi, (big_n, chain.n))
    rotors, joint, total = time_interleaved([(lambda: kin._joint_rotors(chain, q, t, h, w), m), (one_joint, m),
                                             (lambda: kin.forward("dh", params, q_all), big_n)],
                                            repeats=repeats)
    rest = total - rotors - chain.n * joint
    return [f"batch FK N={big_n} in blocks of {m}, us/config: joint factors (cos, sin) {rotors:.3f}, one joint "
            f"(column-pair rotation + 4x4 product) {joint:.4f} x {chain.n} joints = {chain.n * joint:.3f}, "
            f"the rest (output, views, Python) {rest:.3f}; total {total:.3f}"]


def jacobian_breakdown(params: np.ndarray, big_n: int, repeats: int = 5) -> list[str]:
    """Where a small batch's identification Jacobian spends its time, microseconds per call (best
    of ``repeats``): the link frames (`_frames`), their structure-of-arrays copy, the columns
    (`_param_jacobian_block_dh`), and the whole `param_jacobian` (checks and allocations too)."""
    chain = kin._chain("dh", params)
    q = np.random.default_rng(SEED).uniform(-np.pi, np.pi, (big_n, chain.n))
    frames = kin._frames(chain, q)
    soa = np.ascontiguousarray(frames.transpose(0, 2, 3, 1))
    out = np.empty((big_n, 6, 5 * chain.n))
    parts = time_interleaved([(lambda: kin._frames(chain, q), 1),
                              (lambda: np.ascontiguousarray(frames.transpose(0, 2, 3, 1)), 1),
                              (lambda: kin._param_jacobian_block_dh(chain, soa, out), 1),
                              (lambda: kin.param_jacobian("dh", params, q), 1)], repeats=repeats)
    frames_us, copy_us, columns_us, total_us = parts
    return [f"identification Jacobian N={big_n}, us per call: link frames {frames_us:.1f}, their copy "
            f"structure-of-arrays {copy_us:.1f}, the columns {columns_us:.1f}, the rest (checks, "
            f"allocations) {total_us - frames_us - copy_us - columns_us:.1f}; total {total_us:.1f} "
            f"({total_us / big_n:.3f} us/config)"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes and short timings (smoke test)")
    args = parser.parse_args(argv)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    # perigon keeps the answers of its last few small batches (kinematics._memo, the IK's memo): a
    # benchmark that repeats one call would time those look-ups, so they are off and every figure
    # is the computation itself
    kin.MEMO_MAX_N = 0
    kin.IK_MEMO_MAX_N = 0
    with blas.limit(1):                 # as perigon's solver runs; BLAS threads only add noise here
        rows = run(quick=args.quick)
    versions = [f"numpy {np.__version__}"]
    for name, (peer, reason) in run.peers.items():
        versions.append(f"{name} {peer.version}" if peer is not None else f"{name}: {reason}")
    print(f"perigon kinematics benchmark: {ROBOT}, standard DH, seed {SEED}; best of 5 repeats per figure")
    print(f"python {platform.python_version()}, {', '.join(versions)}, {os.cpu_count()} CPU(s), "
          f"load average {load:.2f} at the start, one BLAS thread, perigon's memos off")
    print()
    print(format_rows(rows))
    print()
    if not args.quick:
        with blas.limit(1):
            params = load_robot(ROBOT).params
            for line in fk_breakdown(params, 100_000) + jacobian_breakdown(params, 50):
                print(line)
        print()
    for line in targets(rows, args.quick):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
