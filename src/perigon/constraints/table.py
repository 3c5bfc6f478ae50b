"""The table geometry: every spot lies on the PSD centre it was centred on, and those centres are
where the rotary table puts them (the full-rig estimator of ``combined``).

Each recorded pose centred its spot on one PSD; the model spot C_i (where the model's beam meets the
PSD plane, see spots.py) must therefore coincide with that PSD's centre X_i. The centres are not
free points: for table placement p, with the plate plane (normal n, through c0 + h n: block
``psd_plane``) and the in-plane table frame e1' (the placement's zero direction projected into the
plane), e2' = n x e1',

* the table centre is  c = c0 + h n + s_a e1' + s_b e2'   (block ``table``: s_a, s_b [mm] and the
  zero angle gamma [rad] of the placement, i.e. where the table really stands and how PSD2 is turned);
* station k = A..D:    X = c + R (cos psi_k e1' + sin psi_k e2'),  psi_k = phi_k + gamma + E_k,
  with phi the nominal station angles, R the plate radius (block ``radius``, fixed: it fixes the
  scale) and E the cumulated indexing errors (block ``indexing``: eps_AB, eps_BC, eps_CD;
  eps_DA = -(eps_AB + eps_BC + eps_CD), the perigon closure: the four intervals sum to 360 deg);
* station O (PSD1):    X = c + Rot(gamma) (d_a e1' + d_b e2')  (block ``psd1``: PSD1's offset from the
  table axis in the plate frame [mm]; the paper puts it on the axis).

Residual: the two in-plane components of C_i - X_i [mm], whitened per pose by the covariance of that
pose's spot (the robot's repeatability through the joint Jacobian, plus the PSD's reading noise; see
`BeamSpots.spot_covariance`). This one likelihood holds everything the paper's angle constraint
(eqs. 5-9), the radius constraint and the coincidence of repeated hits say, with each pose's noise
counted once: the angles and distances of pec and radius are functions of the same spots, so
stacking them beside the spots would count each measurement several times and misweight it.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..rig import Rig
from ..transforms import cross, norm
from .base import ROBOT, Block, GroupColumns, Method, Option, State, kept_per_state, relative_nulls
from .pec import indexing_block
from .radius import FREE_RADIUS, radius_block
from .spots import BeamSpots
from .tracker import TOOL_OPTION, TRACKER_FILE, TRACKER_FRAME, tracker_constraint

TABLE = "table"
PSD1 = "psd1"
#: d E_k / d (eps_AB, eps_BC, eps_CD) for stations O, A, B, C, D
_CUMULATIVE = np.array([[0, 0, 0], [0, 0, 0], [1, 0, 0], [1, 1, 0], [1, 1, 1]], dtype=float)


class TableGeometry:
    """Two whitened in-plane residuals per recorded pose [mm before whitening]."""

    kind = "table"
    unit = "mm"

    def __init__(self, spots: BeamSpots, rig: Rig, nominal, *, indexing_free: bool = True, radius_free: bool = False,
                 table_free: bool = True, psd1_free: bool = True):
        if spots.plane_mode != "placement":
            raise ValueError("the table geometry needs spots on one plane per placement")
        self.spots, self.rig = spots, rig
        self.indexing_free, self.radius_free = indexing_free, radius_free
        self.table_free, self.psd1_free = table_free, psd1_free
        meas = spots.meas
        self.station = meas.station.astype(int)
        self.place = meas.placement.astype(int)
        self.n_places = len(rig.placements)
        phi = np.concatenate(([0.0], np.asarray(rig.angles, dtype=float)))
        self.phi = phi[self.station]
        self.is_o = self.station == 0
        self.e1 = np.array([pl.e1 for pl in rig.placements])[self.place]
        self.c0 = spots.c0
        self.basis = spots.basis               # (M, 2, 3)
        spots.robot_rows = self.basis          # only the in-plane components of the spots' robot Jacobian
        self.cumulative = _CUMULATIVE[self.station]                                          # (M, 3)
        self.o_mask = self.is_o[:, None].astype(float)          # (M, 1): 1 at station O, else 0
        self.ring_mask = 1.0 - self.o_mask                      # 1 at stations A..D
        self.plane_columns = spots.plane_scatter(np.repeat(spots.group, 2))             # each row's plane
        self.table_columns = GroupColumns(np.repeat(self.place, 2), 3, self.n_places)    # and placement
        cov = spots.spot_covariance(nominal, rig.noise.joint_sigma_rad, rig.noise.psd_sigma_mm)
        chol = np.linalg.cholesky(cov)
        self.whitener = np.linalg.inv(chol)                                                   # (M, 2, 2)
        self.m = 2 * spots.m
        self.table, self.psd1 = self._make_blocks()
        self.radius = radius_block(rig, radius_free)
        self.indexing = indexing_block(indexing_free)
        self._frame_memo: list | None = None

    # ------------------------------------------------------------------ blocks
    def blocks(self) -> list[Block]:
        return self.spots.blocks() + [self.table, self.psd1, self.radius, self.indexing]

    def nulls(self, nominal) -> list:
        return self.spots.beam_nulls(nominal) + relative_nulls(nominal=nominal, why=
            "the table's placement is an unknown too, so a rigid motion of the whole arm is the same as another "
            "placement of the table; no constraint between measured points can see it")

    def _make_blocks(self) -> tuple[Block, Block]:
        names, units = [], []
        for p in range(self.n_places):
            names += [f"table{p + 1}_shift_a", f"table{p + 1}_shift_b", f"table{p + 1}_zero"]
            units += ["mm", "mm", "rad"]
        table = Block(TABLE, names, np.zeros(3 * self.n_places), units, np.full(3 * self.n_places, self.table_free),
                      np.tile([1.0, 1.0, 1e-3], self.n_places),
                      "table placement: centre shift in the plate plane (along the zero direction and normal "
                      "to it) and the zero angle of the station pattern")
        psd1 = Block(PSD1, ["psd1_offset_a", "psd1_offset_b"], np.zeros(2), ["mm", "mm"],
                     np.full(2, self.psd1_free), np.full(2, 0.05), "PSD1's offset from the table axis (plate frame)")
        return table, psd1

    def sigma(self) -> np.ndarray:
        return np.ones(self.m)

    def whiten(self, rows: np.ndarray) -> np.ndarray:
        """Rows (2M,) or (2M, k): each pose's pair times its whitening matrix (lower triangular, so
        the second row first: done in place, no copy of a long session's Jacobian)."""
        if not rows.flags.c_contiguous or not rows.flags.writeable:
            rows = np.array(rows)
        shaped = rows.reshape((self.spots.m, 2) + rows.shape[1:])
        w = self.whitener.reshape((self.spots.m, 2, 2) + (1,) * (rows.ndim - 1))
        shaped[:, 1] *= w[:, 1, 1]
        shaped[:, 1] += w[:, 1, 0] * shaped[:, 0]
        shaped[:, 0] *= w[:, 0, 0]
        return rows

    # ------------------------------------------------------------------ evaluation
    def _frame(self, state: State, n: np.ndarray, dn: np.ndarray | None = None) -> tuple:
        """In-plane table axes e1', e2' (M, 3) for the current normals n, e1.n and |w| (M, 1) of
        w = e1 - (e1.n) n, and, given dn (M, 2, 3) = dn/d(tilts), the axes' derivatives
        (de1', de2') / d(tilts) (M, 2, 3) each (else None): functions of the plane block's values
        alone, the last ones kept (read-only), as the spots keep their normals."""
        key = state.values[self.spots.plane].tobytes()
        memo = self._frame_memo
        if memo is None or memo[0] != key:
            e1 = self.e1
            e1n = np.einsum("mi,mi->m", e1, n)[:, None]
            w = e1 - e1n * n
            wn = norm(w, keepdims=True)
            a1 = w / wn
            memo = self._frame_memo = [key, a1, cross(n, a1), e1n, wn, None]
            for a in memo[1:5]:
                a.setflags(write=False)
        if dn is not None and memo[5] is None:
            a1, e1n, wn = memo[1], memo[3], memo[4]
            n2, a2 = n[:, None, :], a1[:, None, :]
            dw = -np.einsum("mki,mi->mk", dn, self.e1)[:, :, None] * n2 - e1n[:, :, None] * dn
            da1 = (dw - np.einsum("mki,mi->mk", dw, a1)[:, :, None] * a2) / wn[:, :, None]
            da2 = cross(dn, a2) + cross(n2, da1)
            da1.setflags(write=False)
            da2.setflags(write=False)
            memo[5] = (da1, da2)
        return tuple(memo[1:5]) + (memo[5],)

    def evaluate(self, state: State):
        st = self._stations(state)
        if not state.want_jacobian:
            return st.r.copy(), {}
        _, d_r, d_l, d_p, n, dn = self.spots.evaluate_with_tilts(state)
        spots = self.spots
        tv, d1, radius, a1, a2 = st.tv, st.d1, st.radius, st.a1, st.a2
        cg, sg, cp, sp = st.cg, st.sg, st.cp, st.sp
        # d(spot - station point) / d(laser, plane, table, psd1, indexing), side by side (M, 3, k),
        # projected onto the in-plane axes in one pass
        n_laser = d_l.shape[2]
        d3 = np.empty((spots.m, 3, n_laser + 11))
        d3[:, :, :n_laser] = d_l
        # plane: the spot moves (d_p) and so do the station points (through n and h)
        np.subtract(d_p, self._station_plane_columns(state, n, dn, st), out=d3[:, :, n_laser:n_laser + 3])
        # table block: shifts and the zero angle, per placement
        dla_dg = np.where(self.is_o, -d1[0] * sg - d1[1] * cg, -radius * sp)
        dlb_dg = np.where(self.is_o, d1[0] * cg - d1[1] * sg, radius * cp)
        d_table = d3[:, :, n_laser + 3:n_laser + 6]
        np.negative(a1, out=d_table[:, :, 0])
        np.negative(a2, out=d_table[:, :, 1])
        np.negative(dla_dg[:, None] * a1 + dlb_dg[:, None] * a2, out=d_table[:, :, 2])
        # PSD1 offset (station O only)
        o = self.o_mask
        np.negative(o * (cg[:, None] * a1 + sg[:, None] * a2), out=d3[:, :, n_laser + 6])
        np.negative(o * (-sg[:, None] * a1 + cg[:, None] * a2), out=d3[:, :, n_laser + 7])
        # indexing errors: through psi
        ring = self.ring_mask
        dpsi = (ring * (-radius * sp[:, None] * a1 + radius * cp[:, None] * a2))        # (M, 3)
        np.multiply(-dpsi[:, :, None], self.cumulative[:, None, :], out=d3[:, :, n_laser + 8:])
        rows = np.einsum("mai,mik->mak", self.basis, d3).reshape(2 * spots.m, -1)
        jac = {ROBOT: d_r.reshape(2 * spots.m, -1), spots.laser: rows[:, :n_laser],
               spots.plane: self.plane_columns(rows[:, n_laser:n_laser + 3]),
               self.table: self.table_columns(rows[:, n_laser + 3:n_laser + 6]),
               self.psd1: rows[:, n_laser + 6:n_laser + 8], self.indexing: rows[:, n_laser + 8:]}
        # radius (stations A..D): one column, projected on its own
        d_radius = -(ring * (cp[:, None] * a1 + sp[:, None] * a2))[:, :, None]
        jac[self.radius] = np.einsum("mai,mik->mak", self.basis, d_radius).reshape(2 * spots.m, -1)
        return st.r.copy(), jac

    @kept_per_state("table stations")
    def _stations(self, state: State) -> "_Stations":
        """The residuals and what their Jacobian reuses, at the state's values."""
        spots = self.spots
        spot_out = spots.evaluate(state)
        c, n = spot_out[0], spot_out[4]
        tv = state.values[self.table].reshape(-1, 3)[self.place]            # (M, 3): s_a, s_b, gamma
        d1 = state.values[self.psd1]
        radius = state.values[self.radius][0]
        eps = state.values[self.indexing]
        h = spots.plane_values(state)[:, 2]
        a1, a2 = self._frame(state, n)[:2]
        gamma = tv[:, 2]
        psi = self.phi + gamma + self.cumulative @ eps
        cg, sg = np.cos(gamma), np.sin(gamma)
        cp, sp = np.cos(psi), np.sin(psi)
        # local (e1', e2') coefficients of the station point relative to the table centre
        la = np.where(self.is_o, d1[0] * cg - d1[1] * sg, radius * cp)
        lb = np.where(self.is_o, d1[0] * sg + d1[1] * cg, radius * sp)
        centre = self.c0 + h[:, None] * n + tv[:, :1] * a1 + tv[:, 1:2] * a2
        x = centre + la[:, None] * a1 + lb[:, None] * a2
        r = np.einsum("mai,mi->ma", self.basis, c - x).reshape(-1)
        return _Stations(r, tv, d1, radius, h, a1, a2, cg, sg, cp, sp, la, lb)

    def _station_plane_columns(self, state: State, n, dn, st: "_Stations") -> np.ndarray:
        """(M, 3, 3) derivative of the station points [mm] with respect to their plane's two tilts [rad]
        (through the normal n, dn (M, 2, 3) = dn/d(tilts), and the in-plane axes it turns) and its offset
        h along n [mm]."""
        dx_p = np.empty((self.spots.m, 3, 3))
        dx_p[:, :, 2] = n
        da1, da2 = self._frame(state, n, dn)[4]
        coef1 = (st.tv[:, 0] + st.la)[:, None, None]
        coef2 = (st.tv[:, 1] + st.lb)[:, None, None]
        dx_p[:, :, :2] = (st.h[:, None, None] * dn + coef1 * da1 + coef2 * da2).transpose(0, 2, 1)
        return dx_p


class _Stations(NamedTuple):
    """One evaluation's table residuals and the intermediate values their Jacobian reuses (poses M)."""

    r: np.ndarray           # (2M,) in-plane residuals [mm], not whitened
    tv: np.ndarray          # (M, 3) each pose's placement: s_a, s_b [mm], gamma [rad]
    d1: np.ndarray          # (2,) PSD1 offset [mm]
    radius: float           # plate radius [mm]
    h: np.ndarray           # (M,) plane offsets [mm]
    a1: np.ndarray          # (M, 3) in-plane table axis e1'
    a2: np.ndarray          # (M, 3) e2' = n x e1'
    cg: np.ndarray          # (M,) cos, sin of the zero angle gamma
    sg: np.ndarray
    cp: np.ndarray          # (M,) cos, sin of the station angle psi
    sp: np.ndarray
    la: np.ndarray          # (M,) station point's local coefficients along e1', e2' [mm]
    lb: np.ndarray


# ---------------------------------------------------------------------- the method: combined

DRIFT = Option("--drift", "drift", "flag", "Estimate a laser pointing drift linear in time_s (deg/h).", False)


def _load(paths, robot, options):
    from ..session import load_psd_folder

    return load_psd_folder(paths, robot, options, method="combined")


def build(session, options) -> list:
    """combined: the table geometry of every recorded spot (+ the tracker rows when tracker points are
    given), the table's indexing errors, placements, PSD planes, PSD1's offset and the laser mounting
    estimated unless fixed."""
    fixed = options["fixed"]
    spots = BeamSpots(session.measurements, session.rig, session.nominal, plane_mode="placement",
                      laser_free="laser" not in fixed, plane_free="psd_plane" not in fixed,
                      drift=bool(options["drift"]))
    cons = [TableGeometry(spots, session.rig, session.nominal, indexing_free="indexing" not in fixed,
                          radius_free=bool(options["free_radius"]), psd1_free="psd1" not in fixed)]
    if session.tracker is not None:
        cons.append(tracker_constraint(session, options))
    return cons


METHOD = Method("combined", "the full-rig estimator: every spot on its PSD centre, the table's geometry, indexing "
                "(closure) and placements, PSD1, the laser mounting; + tracker points if given",
                "a session folder (measurements.csv, rig.toml)", _load, build,
                options=(FREE_RADIUS, DRIFT, TRACKER_FILE, TRACKER_FRAME, TOOL_OPTION),
                fixable=("indexing", "laser", "psd_plane", "psd1", "tool"))
