"""Distance measurements: |p(delta, q) - anchor| = L + offset (draw-wire sensor, ballbar, radius).

One model for three instruments that measure the distance from the flange to a fixed point:

* a **draw-wire** (cable) sensor whose housing is fixed somewhere near the robot: L is the cable
  length it reads, the anchor is where the cable leaves the housing, the offset is the cable that
  the reading does not count (its zero);
* a **telescoping ballbar** with one ball fixed at the anchor: L is the reading, the offset the
  unknown reference length of the bar;
* the **radius constraint** (a fixed-length bar or the PEC plate's R): L is the known length, and
  the offset is held at 0 (``fix={"length_offset"}``), which keeps the scale.

Residual per row i [mm], with p_i the model's flange position (base frame) at joints q_i::

    r_i = |p_i(delta) - a| - (L_i + o)

Nuisance blocks: ``anchor`` (a = anchor_x, anchor_y, anchor_z [mm], base frame, free),
``length_offset`` (o [mm], free unless fixed) and ``tool`` (t = tool_x, tool_y, tool_z [mm]: where
the wire or ball is attached, in the flange frame; fixed at the flange centre unless freed with
``free_tool``). The measured point is
p = o_flange + R_flange t. Analytic Jacobian, with u_i the unit vector from the anchor to the point:
dr/d delta = u_i^T (J_p - [R t]x J_w) (J_p, J_w = position and rotation rows of the parameter
Jacobian), dr/da = -u_i^T, dr/do = -1, dr/dt = u_i^T R.

A wire attached off the flange centre is a tool offset, not a link error: without the ``tool``
block a calibration puts it into whichever link parameter mimics it best (on the IRB 120 data,
a5 by about -10 mm, far beyond any manufacturing error). Freeing it (``--free-tool``) fits the
identification rows better, but the IRB 120 file's held-out rows include some whose q6 sign looks
slipped (q6 = +60 deg where their neighbours have -60 deg), and a tool offset makes the model
sensitive to q6: their residuals grow to tens of mm. So the default keeps the wire at the centre.

Identifiability: the anchor is a free point, so a rigid motion of the whole arm moves the anchor
with it and changes no distance: theta1 and d1 are not identifiable (the anchor absorbs them). A
flange *position* cannot see a turn of the flange about its own origin (theta_n, alpha_n, beta_n).
With the offset free a uniform scale of the robot is seen only through the *changes* of L.

Initial values: a linear least-squares sphere fit to the nominal flange positions. Squaring
|p - a| = L + o gives  p.p - L^2 = 2 p.a + 2 L o + (o^2 - a.a),  linear in (a, o, c) when the
constant c = o^2 - a.a is taken as a fifth, independent unknown (`sphere_fit`); the nonlinear
solve then refines a and o.

Noise (row sigma, [mm]): sigma_i^2 = sigma_L^2 + sigma_q^2 |u_i^T J_q(q_i)|^2, with sigma_L the
sensor's own noise (default 0.05 mm) and sigma_q the rounding of the joint angles in the file:
rounding to a step Delta is a uniform error of standard deviation Delta / sqrt(12) per joint. The
step is read from the file (the most decimals of any joint cell: ``33.9`` -> 0.1 deg); J_q is the
joint Jacobian, evaluated once at the nominal model and the initial anchor (fixed weights). For
the public ABB IRB 120 data (joints rounded to 0.1 deg, 0.0289 deg per joint) this gives
0.27 mm along the wire, five times the sensor term: the rounding dominates.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable

import numpy as np

from ..errors import InputError
from ..measurements import DistanceSamples, check_limits, read_distance
from ..model import RobotModel
from .base import ROBOT, Block, Method, Option, State, flange_transform_nulls, flange_turn_nulls, relative_nulls

ANCHOR = "anchor"
OFFSET = "length_offset"
TOOL = "tool"
NUISANCE = (ANCHOR, OFFSET, TOOL)
DEFAULT_SENSOR_SIGMA_MM = 0.05
#: corrections beyond these are flagged in the notes (larger than a link's manufacturing error)
LARGE_LENGTH_MM = 2.0
LARGE_ANGLE_DEG = 0.5


def rounding_sigma_deg(resolution_deg: float | None) -> float:
    """Standard deviation [deg] of rounding to ``resolution_deg``: a uniform error, step / sqrt(12)."""
    return 0.0 if not resolution_deg else float(resolution_deg) / math.sqrt(12.0)


def sphere_fit(points: np.ndarray, lengths: np.ndarray) -> tuple[np.ndarray, float]:
    """Anchor a (3,) [mm] and offset o [mm] with |points_i - a| ~ lengths_i + o, by linear least squares.

    p.p - L^2 = 2 p.a + 2 L o + c with c = o^2 - a.a taken as an independent unknown (module
    docstring). When every length is the same (a fixed bar) o and c cannot be told apart: then
    p.p = 2 p.a + c', the radius is sqrt(c' + a.a) and o = radius - L. Raises InputError when the
    points do not determine a sphere (all on one plane or line)."""
    p = np.asarray(points, dtype=float)
    l = np.asarray(lengths, dtype=float)
    varying = np.ptp(l) > 1e-6 * max(1.0, float(np.abs(l).max()))
    cols = [2.0 * p] + ([2.0 * l[:, None]] if varying else []) + [np.ones((p.shape[0], 1))]
    a_mat = np.hstack(cols)
    b = np.einsum("ij,ij->i", p, p) - (l ** 2 if varying else 0.0)
    scale = np.linalg.norm(a_mat, axis=0)
    scale[scale == 0] = 1.0
    sv = np.linalg.svd(a_mat / scale, compute_uv=False)
    if a_mat.shape[0] < a_mat.shape[1] or sv[-1] < 1e-9 * sv[0]:
        raise InputError("the flange positions do not determine the anchor: they lie (nearly) on one plane "
                         "or line, or there are fewer rows than unknowns; measure poses spread in 3-D")
    x, *_ = np.linalg.lstsq(a_mat, b, rcond=None)
    anchor = x[:3]
    if varying:
        return anchor, float(x[3])
    radius = math.sqrt(max(float(x[3] + anchor @ anchor), 0.0))
    return anchor, radius - float(l.mean())


def length_residuals(model: RobotModel, samples: DistanceSamples, anchor, offset: float, tool=(0.0, 0.0, 0.0)) -> np.ndarray:
    """r_i = |p_i - anchor| - (L_i + offset) [mm] for a model, anchor (3,) [mm], offset [mm] and the
    attachment point ``tool`` (3,) [mm] in the flange frame (p_i = flange origin + R tool)."""
    t = model.fk(samples.q)
    p = t[:, :3, 3] + t[:, :3, :3] @ np.asarray(tool, dtype=float)
    return np.linalg.norm(p - np.asarray(anchor, float), axis=1) - (samples.length + float(offset))


def residual_stats(r: np.ndarray) -> dict[str, float]:
    """RMS, median |r| and max |r| [mm] of residuals r."""
    a = np.abs(np.asarray(r, dtype=float))
    return {"rms_mm": float(np.sqrt(np.mean(a ** 2))), "median_abs_mm": float(np.median(a)),
            "max_abs_mm": float(a.max())}


class DistanceLengths:
    """One length residual per row [mm] (module docstring)."""

    kind = "wire"
    unit = "mm"

    def __init__(self, samples: DistanceSamples, nominal: RobotModel, *, anchor0=None, offset0: float | None = None,
                 anchor_free: bool = True, offset_free: bool = True, tool_free: bool = False,
                 sensor_sigma_mm: float = DEFAULT_SENSOR_SIGMA_MM, joint_resolution_deg: float | None | str = "file"):
        self.samples = samples
        self.anchor_free, self.offset_free, self.tool_free = anchor_free, offset_free, tool_free
        p0 = nominal.fk(samples.q)[:, :3, 3]
        a_fit, o_fit = None, None
        if anchor0 is None or (offset0 is None and offset_free):
            a_fit, o_fit = sphere_fit(p0, samples.length)
        self.anchor0 = np.asarray(a_fit if anchor0 is None else anchor0, dtype=float)
        if offset0 is None:
            offset0 = o_fit if offset_free else 0.0
        self.offset0 = float(offset0)
        self.sensor_sigma_mm = float(sensor_sigma_mm)
        self.joint_resolution_deg = (samples.joint_resolution_deg if joint_resolution_deg == "file"
                                     else joint_resolution_deg)
        sq = math.radians(rounding_sigma_deg(self.joint_resolution_deg))
        u = _unit(p0 - self.anchor0)
        gain = np.linalg.norm(np.einsum("mi,mij->mj", u, nominal.joint_jacobian(samples.q)[:, :3]), axis=1)
        self.rounding_sigma_mm = sq * gain                      # (M,) mm along the wire
        self._sigma = np.sqrt(self.sensor_sigma_mm ** 2 + self.rounding_sigma_mm ** 2)
        self.anchor = Block(ANCHOR, ["anchor_x", "anchor_y", "anchor_z"], self.anchor0.copy(), ["mm"] * 3,
                            np.full(3, self.anchor_free), np.ones(3), "fixed end of the measured distance (base frame)")
        self.offset = Block(OFFSET, ["offset"], np.array([self.offset0]), ["mm"], np.array([self.offset_free]),
                            np.ones(1), "length the sensor does not count: distance = L + offset")
        self.tool = Block(TOOL, ["tool_x", "tool_y", "tool_z"], np.zeros(3), ["mm"] * 3, np.full(3, self.tool_free),
                          np.ones(3), "where the wire (or ball) is attached, in the flange frame")
        if offset_free:
            self.scale_why = ("with the length offset free and (nearly) one length measured, the sphere's radius "
                              "absorbs it; fix the offset if the length is known (--fix length_offset)")

    def blocks(self) -> list[Block]:
        return [self.anchor, self.offset, self.tool]

    def nulls(self, nominal) -> list:
        n = nominal.n_joints
        out = relative_nulls(nominal=nominal, why="the free anchor (a fixed point at an unknown position) moves with it, so no distance "
                             "to it changes") if self.anchor_free else []
        if self.tool_free:
            out += flange_transform_nulls(nominal, "the estimated attachment point absorbs it")
        else:
            out += flange_turn_nulls(nominal)
        return out

    def sigma(self) -> np.ndarray:
        return self._sigma

    def evaluate(self, state: State):
        t = state.robot.fk(self.samples.q)
        rot = t[:, :3, :3]
        lever = rot @ state.values[self.tool]
        p = t[:, :3, 3] + lever
        d = p - state.values[self.anchor]
        dist = np.linalg.norm(d, axis=1)
        r = dist - (self.samples.length + state.values[self.offset][0])
        if not state.want_jacobian:
            return r, {}
        u = d / np.maximum(dist, 1e-12)[:, None]
        jr = state.param_jacobian(self.samples.q)
        # d(point) = J_p + omega x lever = J_p - [lever]x J_w
        moment = np.cross(lever, u)                       # u . (w x lever) = (lever x u) . w
        d_robot = np.einsum("mi,mik->mk", u, jr[:, :3]) + np.einsum("mi,mik->mk", moment, jr[:, 3:])
        return r, {ROBOT: d_robot, self.anchor: -u, self.offset: -np.ones((r.size, 1)),
                   self.tool: np.einsum("mi,mij->mj", u, rot)}


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return v / np.maximum(n, 1e-12)


# ---------------------------------------------------------------------- the method


def read_distance_files(paths, nominal: RobotModel) -> list[DistanceSamples]:
    """Every distance CSV of a calibration (one sensor, one anchor per file; columns q1..qn in
    degrees and L in mm, other columns ignored), joint limits checked."""
    out = []
    for path in paths:
        path = Path(path)
        if path.is_dir():
            raise InputError("--method distance reads CSV files (columns q1..qn in deg, L in mm), not a folder",
                             path=str(path))
        samples = read_distance(path, nominal.n_joints)
        check_limits(samples.q, nominal, str(path), samples.rows)
        out.append(samples)
    return out


def load_distance_session(paths, robot: str | None, options: dict | None = None):
    """A Session for ``--method distance``: the nominal robot and the rows of one or more distance
    CSVs (``datasets["distance"]``, one sensor each; ``distance`` is the first)."""
    from ..model import builtin_names, load_robot
    from ..session import Session

    if isinstance(paths, (str, Path)):
        paths = [paths]
    paths = [Path(p) for p in paths]
    if robot is None:
        raise InputError("--method distance needs --robot")
    if not paths:
        raise InputError("--method distance needs at least one CSV file")
    nominal = load_robot(robot)
    all_samples = read_distance_files(paths, nominal)
    inputs = list(paths) + ([] if str(robot) in builtin_names() else [Path(robot)])
    return Session(nominal=nominal, nominal_id=str(robot), distance=all_samples[0], source=", ".join(map(str, paths)),
                   datasets={"distance": all_samples}, inputs=inputs)


def fit_anchor_offset(samples: DistanceSamples, model: RobotModel, *, loss: str = "linear",
                      fix: Iterable[str] = (), sensor_sigma_mm: float = DEFAULT_SENSOR_SIGMA_MM):
    """Anchor (3,) [mm] and offset [mm] fitted with the robot held at ``model`` and the wire taken at
    the flange centre (the "before" of a calibration: what the nominal model achieves with only the
    anchor and the offset fitted)."""
    from ..identify import F_SCALE, Problem, solve

    con = DistanceLengths(samples, model, offset_free=OFFSET not in set(fix), tool_free=False,
                          sensor_sigma_mm=sensor_sigma_mm)
    problem = Problem(model, [con], [])
    sol = solve(problem, problem.free0, loss=loss, f_scale=F_SCALE)
    vals = problem.values(sol.x)
    return vals[ANCHOR].copy(), float(vals[OFFSET][0])


# ---------------------------------------------------------------------- the method

FREE_TOOL = Option("--free-tool", "free_tool", "flag",
                   "distance: estimate where the wire is attached in the flange frame (tool_x, tool_y, tool_z in "
                   "mm; default: at the flange centre).", False)


def build(session, options) -> list:
    """distance: one length constraint per sensor file, each with its own anchor, offset and attachment."""
    all_samples = session.data("distance")
    if not all_samples:
        raise InputError("--method distance needs distance rows (a CSV with q1..qn, L)")
    fixed = options["fixed"]
    cons = []
    for samples in all_samples:
        if len(samples) < 4 + (OFFSET not in fixed):
            raise InputError(f"{len(samples)} distance rows cannot determine the anchor and offset",
                             path=samples.source or None)
        cons.append(DistanceLengths(samples, session.nominal, offset_free=OFFSET not in fixed,
                                    tool_free=bool(options["free_tool"]) and TOOL not in fixed))
    return cons


def report(cal, before) -> None:
    """The distance method's entries: the (first) sensor's anchor, offset and attachment, residual
    statistics per sensor (the nominal robot with the nuisance fitted, and calibrated), notes."""
    from ..identify import F_SCALE

    problem, solution = cal.problem, cal.solution
    sd = solution.std
    wires = []
    for i, (con, r_b, r_a) in enumerate(zip(problem.constraints, problem.raw_residuals(before.x),
                                            problem.raw_residuals(solution.x))):
        st_b, st_a = residual_stats(r_b), residual_stats(r_a)
        o_anchor, o_offset, o_tool = (problem._offset[id(b)] for b in (con.anchor, con.offset, con.tool))
        anchor, offset = solution.x[o_anchor:o_anchor + 3], float(solution.x[o_offset])
        entry = {"source": con.samples.source, "rows": len(con.samples),
                 "anchor_mm": [_r(v) for v in anchor], "length_offset_mm": _r(offset),
                 "tool_mm": [_r(v) for v in solution.x[o_tool:o_tool + 3]],
                 "residual_rms_mm": _r(st_a["rms_mm"]), "residual_median_abs_mm": _r(st_a["median_abs_mm"]),
                 "residual_max_abs_mm": _r(st_a["max_abs_mm"]),
                 "nominal_residual_rms_mm": _r(st_b["rms_mm"]),
                 "nominal_residual_median_abs_mm": _r(st_b["median_abs_mm"]),
                 "nominal_residual_max_abs_mm": _r(st_b["max_abs_mm"]),
                 "nominal_anchor_mm": [_r(v) for v in before.x[o_anchor:o_anchor + 3]],
                 "nominal_length_offset_mm": _r(before.x[o_offset]),
                 "initial_anchor_mm": [_r(v) for v in con.anchor0], "initial_length_offset_mm": _r(con.offset0),
                 "sensor_sigma_mm": con.sensor_sigma_mm, "row_sigma_median_mm": _r(float(np.median(con.sigma())))}
        if np.all(np.isfinite(sd[o_anchor:o_anchor + 3])):
            entry["anchor_std_mm"] = [_r(v) for v in sd[o_anchor:o_anchor + 3]]
        if math.isfinite(sd[o_offset]):
            entry["length_offset_std_mm"] = _r(sd[o_offset])
        if con.joint_resolution_deg is not None:
            entry["joint_resolution_deg"] = con.joint_resolution_deg
        wires.append((con, entry, st_b, st_a))
    con, first, st_b, st_a = wires[0]
    stats_table = {k: v for k, v in first.items() if k not in ("anchor_mm", "length_offset_mm", "tool_mm",
                                                                "anchor_std_mm", "length_offset_std_mm", "source")}
    stats_table.update({"loss": cal.loss, "f_scale_sigma": F_SCALE,
                        "note": ("residuals r = |p - anchor| - (L + offset) in mm over the rows used; nominal_* = "
                                 "the nominal robot with the nuisance (anchor, offset and, with --free-tool, the "
                                 "attachment) fitted; initial_* = the linear sphere fit")})
    extra = {"anchor_mm": first["anchor_mm"], "length_offset_mm": first["length_offset_mm"],
             "tool_mm": first["tool_mm"], "distance": stats_table}
    for key in ("anchor_std_mm", "length_offset_std_mm"):
        if key in first:
            extra[key] = first[key]
    if len(wires) > 1:
        extra["sensors"] = [e for _, e, _, _ in wires]
    cal.extra.update(extra)
    res_deg = con.joint_resolution_deg
    sig_med = float(np.median(con.sigma()))
    notes = [
        (f"noise model: row sigma = sqrt(sensor {con.sensor_sigma_mm:g} mm^2 + joint rounding^2); "
         + (f"the file's joint angles are rounded to {res_deg:g} deg (sigma {rounding_sigma_deg(res_deg):.3g} deg "
            f"per joint), which is {np.median(con.rounding_sigma_mm):.3g} mm along the wire (median over rows)"
            if res_deg else "no rounding step could be read from the file (none assumed)")
         + f"; median row sigma {sig_med:.3g} mm; the fit's residual is {solution.sigma_hat:.3g} times that"),
    ]
    for c, e, sb, sa in wires:
        label = f"{c.samples.source}: " if len(wires) > 1 else ""
        notes.append(f"{label}anchor and offset alone (robot nominal): residual RMS {sb['rms_mm']:.4g} mm, median |r| "
                     f"{sb['median_abs_mm']:.4g} mm; calibrated: RMS {sa['rms_mm']:.4g} mm, median |r| "
                     f"{sa['median_abs_mm']:.4g} mm (over the {len(c.samples)} rows used)")
        notes.append(f"{label}initial anchor by a linear least-squares sphere fit to the nominal flange positions: "
                     f"({c.anchor0[0]:.2f}, {c.anchor0[1]:.2f}, {c.anchor0[2]:.2f}) mm, offset {c.offset0:.3f} mm")
    large = _large_corrections(cal.session.nominal, cal.model, solution, problem)
    if large:
        notes.append("large correction(s) " + ", ".join(large) + f": beyond what a link's manufacturing error "
                     f"is (> {LARGE_LENGTH_MM:g} mm or {LARGE_ANGLE_DEG:g} deg); such a parameter most likely stands "
                     "for something the model lacks, e.g. the wire attached off the flange centre (a tool offset)")
    if not all(c.offset_free for c in problem.constraints):
        notes.append("length offset held at 0: L is the whole distance from the anchor")
    cal.notes.extend(notes)


METHOD = Method("distance", "draw-wire sensors / ballbar lengths |p - anchor| = L + offset, one sensor per file",
                "one or more CSV files with columns q1..qn (deg) and L (mm); needs --robot",
                load_distance_session, build, options=(FREE_TOOL,), fixable=(OFFSET, TOOL), report=report)


def _large_corrections(nominal, model, solution, problem) -> list[str]:
    out = []
    names = nominal.param_names()
    delta = model.vector() - nominal.vector()
    for k in np.flatnonzero(solution.free):
        if problem.block_of[k] != ROBOT:
            continue
        name = names[k]
        if nominal.is_length(name) and abs(delta[k]) > LARGE_LENGTH_MM:
            out.append(f"{name} {delta[k]:+.2f} mm")
        elif not nominal.is_length(name) and abs(math.degrees(delta[k])) > LARGE_ANGLE_DEG:
            out.append(f"{name} {math.degrees(delta[k]):+.3f} deg")
    return out


def _r(v: float) -> float:
    v = round(float(v), 9)
    return 0.0 if v == 0.0 else v
