"""Laser-tracker positions: the classic absolute calibration.

Residual = R_tb x_i + t_tb - (p_i(delta) + R_i(delta) t) [mm], three rows per point, where x_i is the
measured reflector position in the tracker frame, p_i, R_i the model's flange pose in the base frame,
t the reflector's offset in the flange frame (block ``tracker_tool``) and
(R_tb, t_tb) the tracker-to-base transform: either known (the identity, tracker frame = base frame)
or estimated as six extra unknowns (block ``tracker_frame``: rotations rx, ry, rz [rad] applied as
Rx Ry Rz on top of an initial best-fit rotation, and a translation [mm]). With the frame estimated,
a rigid motion of the whole robot is indistinguishable from a different tracker placement, so
theta1 and d1 (and the base frame) are not identifiable.
"""
from __future__ import annotations

import numpy as np

from ..measurements import TrackerPoints
from ..model import RobotModel
from ..transforms import rx, rx_derivative, ry, ry_derivative, rz, rz_derivative, skew
from .base import ROBOT, Block, Method, Option, State, flange_transform_nulls, flange_turn_nulls, relative_nulls

FRAME = "tracker_frame"
TOOL = "tracker_tool"


def kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R and translation t minimising sum |R src + t - dst|^2 (points (N, 3))."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    h = (src - cs).T @ (dst - cd)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return r, cd - r @ cs


class TrackerPositions:
    """Three rows per tracker point [mm], whitened per point by the covariance of that point (the
    robot's repeatability through the joint Jacobian of the measured point, plus the tracker's own
    noise per axis; both from the rig's [noise] table, or its defaults).

    The measured point is a reflector at ``tool`` in the flange frame (block ``tracker_tool``, 3
    unknowns [mm], estimated unless ``tool_free`` is False): a tracker never measures the flange
    itself, and the reflector's offset is the same kind of unknown as the TCP."""

    kind = "tracker"
    unit = "mm"

    def __init__(self, points: TrackerPoints, nominal: RobotModel, *, estimate_frame: bool = True,
                 tool_mm=(0.0, 0.0, 0.0), tool_free: bool = True, noise=None):
        from ..rig import RigNoise

        noise = noise or RigNoise()
        self.points = points
        self.estimate_frame = estimate_frame
        self.tool0 = np.asarray(tool_mm, dtype=float)
        self.tool_free = tool_free
        frames = nominal.fk(points.q)
        model_pts = frames[:, :3, 3] + frames[:, :3, :3] @ self.tool0
        if estimate_frame:
            self.r0, self.t0 = kabsch(points.xyz, model_pts)
        else:
            self.r0, self.t0 = np.eye(3), np.zeros(3)
        # per-point noise: joint noise through the point's velocity Jacobian, plus the tracker's
        jq = nominal.joint_jacobian(points.q)
        lever = frames[:, :3, :3] @ self.tool0
        jp = jq[:, :3] - skew(lever) @ jq[:, 3:]
        cov = noise.joint_sigma_rad ** 2 * np.einsum("man,mbn->mab", jp, jp) + noise.tracker_sigma_mm ** 2 * np.eye(3)
        self.whitener = np.linalg.inv(np.linalg.cholesky(cov))
        self.m = 3 * len(points)
        self.frame_block, self.tool = self._make_blocks()

    def blocks(self) -> list[Block]:
        return [self.frame_block, self.tool]

    def nulls(self, nominal) -> list:
        n = nominal.n_joints
        out = relative_nulls(nominal=nominal, why="the estimated tracker frame absorbs it") if self.estimate_frame else []
        if self.tool_free:
            out += flange_transform_nulls(nominal, "the estimated reflector offset absorbs it (the TCP teach-in does the "
                                             "same for a tool)")
        elif not np.any(self.tool0):
            out += flange_turn_nulls(nominal)
        return out

    def _make_blocks(self) -> tuple[Block, Block]:
        return (Block(FRAME, ["frame_rx", "frame_ry", "frame_rz", "frame_tx", "frame_ty", "frame_tz"],
                      np.zeros(6), ["rad"] * 3 + ["mm"] * 3, np.full(6, self.estimate_frame),
                      np.array([1e-3, 1e-3, 1e-3, 1.0, 1.0, 1.0]), "tracker-to-base transform"),
                Block(TOOL, ["tool_x", "tool_y", "tool_z"], self.tool0.copy(), ["mm"] * 3,
                      np.full(3, self.tool_free), np.full(3, 1.0),
                      "the tracker's reflector: its offset in the flange frame"))

    def sigma(self) -> np.ndarray:
        return np.ones(self.m)

    def whiten(self, rows: np.ndarray) -> np.ndarray:
        shaped = rows.reshape((len(self.points), 3) + rows.shape[1:])
        return np.einsum("mab,mb...->ma...", self.whitener, shaped).reshape(rows.shape)

    def frame(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tracker-to-base rotation and translation for block values."""
        return rx(values[0]) @ ry(values[1]) @ rz(values[2]) @ self.r0, self.t0 + values[3:]

    def _positions(self, state: State) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The residuals (3N,) [mm], the flange rotations (N, 3, 3) and the reflector's levers
        R t (N, 3) [mm] at the state's values (kept in its cache for these points: a Jacobian asked
        for where the residuals were just evaluated starts from them)."""
        key = ("tracker", id(self))
        hit = state.cache.get(key)
        if hit is not None and hit[0] is self.points:
            return hit[1:]
        rot, trans = self.frame(state.values[self.frame_block])
        world = self.points.xyz @ rot.T + trans
        frames = state.robot.fk(self.points.q)
        rf = frames[:, :3, :3]
        lever = rf @ state.values[self.tool]
        p = frames[:, :3, 3] + lever
        r = (world - p).reshape(-1)
        state.cache[key] = (self.points, r, rf, lever)
        return r, rf, lever

    def evaluate(self, state: State):
        r, rf, lever = self._positions(state)
        if not state.want_jacobian:
            return r.copy(), {}
        v = state.values[self.frame_block]
        jr = state.param_jacobian(self.points.q)
        d_robot = -(jr[:, :3] - skew(lever) @ jr[:, 3:]).reshape(3 * len(self.points), jr.shape[2])
        a, b, c = rx(v[0]), ry(v[1]), rz(v[2])
        d_rots = (rx_derivative(v[0]) @ b @ c @ self.r0, a @ ry_derivative(v[1]) @ c @ self.r0,
                  a @ b @ rz_derivative(v[2]) @ self.r0)
        d_frame = np.zeros((len(self.points), 3, 6))
        for k, dr in enumerate(d_rots):
            d_frame[:, :, k] = self.points.xyz @ dr.T
        d_frame[:, :, 3:] = np.eye(3)[None]
        return r.copy(), {ROBOT: d_robot, self.frame_block: d_frame.reshape(-1, 6), self.tool: (-rf).reshape(-1, 3)}


# ---------------------------------------------------------------------- the method

TRACKER_FILE = Option("--tracker", "tracker", "text",
                      "Tracker points CSV (q1..qn deg, x, y, z mm) for --method tracker (default "
                      "DATA/tracker-calibration.csv) or to add to --method combined.")
TRACKER_FRAME = Option("--tracker-frame", "tracker_frame", "choice",
                       "Estimate the tracker-to-base transform (6 unknowns) or take tracker frame = base frame.",
                       "estimate", ("estimate", "known"))
TOOL_OPTION = Option("--tool", "tool", "xyz",
                     "The tracker reflector's offset X,Y,Z in the flange frame, mm: the start of its estimate, or "
                     "its value with --fix tool [default 0,0,0].", (0.0, 0.0, 0.0))


def tracker_constraint(session, options) -> "TrackerPositions":
    """The tracker rows of a session with the method's options (frame, reflector offset)."""
    return TrackerPositions(session.tracker, session.nominal,
                            estimate_frame=options.get("tracker_frame", "estimate") == "estimate",
                            tool_mm=options.get("tool") or (0.0, 0.0, 0.0), tool_free="tool" not in options["fixed"],
                            noise=session.noise)


def _load(paths, robot, options):
    from pathlib import Path

    from ..session import load_tracker_folder, one_path
    from ..trackerdata import READER_OPTIONS, load_tracker_session

    path = one_path(paths, "tracker", "folder holding tracker-calibration.csv, or a tracker CSV file")
    if path.is_file():          # a tracker export in the user's own layout (perigon.trackerdata)
        return load_tracker_session(path, robot, options)
    given = [o.flag for o in READER_OPTIONS if options.get(o.dest) is not None]
    if given:
        from ..errors import InputError

        raise InputError(f"{', '.join(given)} describe a tracker CSV given as DATA (not a folder)", path=str(Path(path)))
    return load_tracker_folder(paths, robot, options, method="tracker")


def build(session, options) -> list:
    """tracker: the reflector positions, tracker frame and reflector offset estimated unless told;
    with ``--model`` the parameter groups beyond geometry (perigon.modelgroups)."""
    from ..errors import InputError
    from ..groupterms import parse_model

    if session.tracker is None:
        raise InputError("--method tracker needs tracker points")
    inner = tracker_constraint(session, options)
    groups = parse_model(options.get("model"))
    if not groups:
        if options.get("gravity") is not None or options.get("drift_step") is not None:
            raise InputError("--gravity and --drift-step apply to --model compliance and drift")
        return [inner]
    from .groups import with_groups

    return [with_groups(inner, session, options, groups)]


def _report(cal, before) -> None:
    from .groups import report_tracker

    report_tracker(cal, before)


def _options():
    from ..groupterms import GROUP_OPTIONS
    from ..trackerdata import READER_OPTIONS

    return (TRACKER_FILE, TRACKER_FRAME, TOOL_OPTION) + READER_OPTIONS + GROUP_OPTIONS


METHOD = Method("tracker", "laser-tracker positions of a reflector on the flange (frame and reflector estimated)",
                "a folder holding tracker-calibration.csv (or --tracker FILE), or a tracker CSV file (joints and "
                "positions, any header case; or Point,X,Y,Z joined by name to --joints) with --robot", _load, build,
                options=_options(), fixable=("tool",), report=_report)
