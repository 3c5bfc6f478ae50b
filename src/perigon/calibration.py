"""A calibration's result: the calibrated model, what the data determined, and the report of it.

`Calibration` holds the nominal robot's session, the stacked problem, the parameter selection (its
words: why a parameter cannot be determined), the solution (with the posterior covariance and the
prior), and derives every report from them: the parameter rows, the nuisance estimates, the
predicted accuracy, the `calibrate --json` document and the model file's ``[calibration]`` table.
`finish` completes a calibration (predicted accuracy, notes, the table written into the model);
`nominal_of` recovers the nominal robot a calibrated model was made from.
"""
from __future__ import annotations

import datetime as _dt
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import __version__
from .constraints.base import ROBOT
from .errors import InputError
from .identify import (F_SCALE, Prior, Problem, Selection, Solution, default_candidates, determined_by,
                       directions_determined, refit)
from .model import RobotModel, builtin_names, load_robot
from .session import Session


@dataclass
class Calibration:
    method: str
    session: Session
    model: RobotModel
    problem: Problem | None
    selection: Selection | None
    solution: Solution
    params_mode: str
    candidates: list[str]
    residual_rms: float
    residual_unit: str
    notes: list[str] = field(default_factory=list)
    #: method-specific entries added to the [calibration] table and the --json report (e.g. the
    #: distance method's anchor_mm, length_offset_mm and its [calibration.distance] statistics)
    extra: dict = field(default_factory=dict)
    #: the prior on the robot parameters (None: hard selection, ``--prior none``)
    prior: Prior | None = None
    #: the loss on the whitened residuals ("linear", or a robust one)
    loss: str = "linear"
    #: the part of the estimate the guard did not apply (5n,) [mm, rad, vector order] (perigon.guard)
    withheld: np.ndarray | None = None

    # -------------------------------------------------------------- reporting
    def robot_rows(self) -> list[dict]:
        """One row per candidate parameter: name, unit, nominal, identified, delta, std (posterior),
        prior_std (mm / deg), determined_by ("data", "data and prior", "prior") and status."""
        nominal = self.session.nominal
        names = nominal.param_names()
        vec0, vec = nominal.vector(), self.model.vector()
        std = self.robot_std()
        prior = self.prior.sd(nominal) if self.prior is not None else None
        unident = set(self.unidentifiable())
        det = self.determination() if prior is not None else {}
        rows = []
        for name in self.candidates:
            k = names.index(name)
            length = nominal.is_length(name)
            conv = (lambda v: v) if length else math.degrees
            s = std.get(name)
            row = {"name": name, "unit": "mm" if length else "deg", "nominal": _clean(conv(vec0[k])),
                   "identified": _clean(conv(vec[k])), "delta": _clean(conv(vec[k] - vec0[k])),
                   "std": None if s is None or not math.isfinite(s) else _clean(conv(s)),
                   "status": "unidentifiable" if name in unident else "identified"}
            if prior is not None:
                row["prior_std"] = _clean(conv(prior[k]))
                row["determined_by"] = det.get(name, "prior")
                if row["determined_by"] == "data and prior":
                    row["status"] = "partly identified"
            else:
                row["determined_by"] = "prior" if name in unident else "data"
            rows.append(row)
        return rows

    def determination(self) -> dict[str, str]:
        """Per free robot parameter: "data", "data and prior" or "prior" (posterior vs prior sd)."""
        if self.problem is None or self.solution.prior_sd is None:
            return {}
        out = {}
        for k in np.flatnonzero(self.solution.free):
            if self.problem.block_of[k] == ROBOT:
                out[self.problem.names[k]] = determined_by(float(self.solution.std[k]),
                                                           float(self.solution.prior_sd[k]))
        return out

    def free_names(self) -> list[str]:
        """Robot parameters the solver moved (with a prior: every candidate)."""
        if self.problem is None:
            return [n for n in self.candidates]
        return [self.problem.names[k] for k in np.flatnonzero(self.solution.free)
                if self.problem.block_of[k] == ROBOT]

    def identified_names(self) -> list[str]:
        """Robot parameters the data determine (with a prior: posterior sd at most half the prior's;
        the "partly identified" ones, between half and 0.9 times, are in `partly_identified_names`)."""
        if self.prior is not None and self.problem is not None:
            det = self.determination()
            return [n for n in self.free_names() if det.get(n) == "data"]
        unident = set(self.unidentifiable())
        return [n for n in self.free_names() if n not in unident]

    def partly_identified_names(self) -> list[str]:
        """Robot parameters that data and prior determine together (0.5 < posterior/prior sd < 0.9)."""
        det = self.determination()
        return [n for n in self.free_names() if det.get(n) == "data and prior"]

    def directions_determined(self) -> int | None:
        """How many independent combinations of the robot parameters the data determine better than
        the prior does (singular values above 1 of the whitened data Jacobian with columns scaled by
        the prior sd, nuisance unknowns marginalised); None without a prior."""
        if self.prior is None or self.problem is None or self.solution.covariance.size == 0:
            return None
        free = np.flatnonzero(self.solution.free)
        rob = np.array([self.problem.block_of[k] == ROBOT for k in free])
        sd = self.solution.prior_sd[free]
        cov = self.solution.covariance
        # posterior precision minus prior precision over the robot columns = the data's information
        post_prec = np.linalg.pinv(cov[np.ix_(rob, rob)], hermitian=True)
        d = sd[rob]
        data = post_prec - np.diag(1.0 / d ** 2)
        return directions_determined(d[:, None] * data * d[None, :])

    def robot_std(self) -> dict[str, float]:
        if self.problem is None:
            return {}
        return {self.problem.names[k]: float(self.solution.std[k]) for k in np.flatnonzero(self.solution.free)
                if self.problem.block_of[k] == ROBOT}

    def dropped(self) -> list[tuple[str, str]]:
        """(name, reason in words) of every unknown that the data do not determine."""
        if self.selection is None:
            free = set(self.candidates)
            return [(n, "not in the paper's eq. (12) parameter set") for n in
                    default_candidates(self.session.nominal) if n not in free]
        if self.prior is None:
            return self.selection.dropped
        causes = self.selection.causes
        robot_names = set(self.session.nominal.param_names())
        det = self.determination()
        std = self.robot_std()
        names = self.session.nominal.param_names()
        prior = dict(zip(names, self.prior.sd(self.session.nominal)))
        delta = dict(zip(names, self.model.vector() - self.session.nominal.vector()))
        out = []
        for name in self.candidates:
            if det.get(name) != "prior":
                continue
            length = self.session.nominal.is_length(name)
            conv = (lambda v: v) if length else math.degrees
            unit = "mm" if length else "deg"
            why = causes.get(name) or (f"the data barely constrain it (posterior sd {conv(std[name]):.3g} {unit} "
                                       f"against the prior's {conv(prior[name]):.3g} {unit})")
            if abs(delta[name]) <= 0.05 * prior[name]:
                then = "it stays at its nominal value (the prior's)"
            else:
                then = (f"on its own it keeps the prior's uncertainty, yet it moved by {conv(delta[name]):+.3g} {unit} "
                        "as part of combinations of parameters that the data do determine")
            out.append((name, f"{why}; {then}"))
        out += [(n, w) for n, w in self.selection.dropped if n not in robot_names]
        return out

    def unidentifiable(self) -> list[str]:
        robot_names = set(self.session.nominal.param_names())
        if self.prior is not None and self.problem is not None:
            det = self.determination()
            return [n for n in self.candidates if det.get(n, "prior") == "prior"]
        free = set(self.free_names())
        return [n for n, _ in self.dropped() if n in robot_names and n not in free]

    def estimated_robot(self) -> np.ndarray:
        """Indices (vector order) of the robot parameters this calibration estimated (free in its solve)."""
        if self.problem is None:
            return np.zeros(0, dtype=int)
        o = self.problem.offsets[ROBOT]
        return np.array([k - o for k in np.flatnonzero(self.solution.free) if self.problem.block_of[k] == ROBOT],
                        dtype=int)

    def workspace(self, q: np.ndarray | None = None, where: str | None = None) -> tuple[np.ndarray, str]:
        """The configurations (N, n) [rad] the accuracy is predicted over, and their words: ``q``, else
        the session's tracker points, else `predict.default_workspace`."""
        from .predict import default_workspace

        if q is None and self.session.tracker is not None:
            q, where = self.session.tracker.q, where or "the session's tracker points"
        if q is None:
            q, where = default_workspace(self.session.nominal), where or ("200 configurations spread over the "
                                                                         "robot's working volume in front of its base")
        return q, where or "the given configurations"

    def robot_covariances(self) -> tuple[np.ndarray, np.ndarray]:
        """(prior, posterior) covariance (5n, 5n) of the robot parameter error, vector order, mm and rad.

        The prior is the calibration's (perigon's defaults where it used none) on the candidates;
        the posterior is the solution's covariance on the parameters it estimated and the prior on
        those it held at nominal (their error is still there, just not estimated)."""
        nominal = self.session.nominal
        names = nominal.param_names()
        sd = (self.prior or Prior()).sd(nominal)
        candidates = set(self.candidates)
        cand = np.array([n in candidates for n in names])
        prior = np.diag(np.where(cand, sd, 0.0) ** 2)
        post = prior.copy()
        if self.problem is None or self.solution.covariance.size == 0:
            return prior, post
        o = self.problem.offsets[ROBOT]
        free = np.flatnonzero(self.solution.free)
        est = self.estimated_robot()
        rows = np.searchsorted(free, est + o)           # each estimated parameter's row in the covariance
        post[est, :] = 0.0
        post[:, est] = 0.0
        post[np.ix_(est, est)] = self.solution.covariance[np.ix_(rows, rows)]
        return prior, post

    def predicted(self, q: np.ndarray | None = None, where: str | None = None) -> dict:
        """Predicted RMS position error [mm] before and after calibration, from the covariances alone
        (no truth, no validation data), over the configurations q (default: the tracker points of the
        session, else `predict.default_workspace`): the `calibrate --json` "predicted".

        Each figure is what a laser-tracker validation at those configurations would report as RMS:
        the model's error (prior covariance before; posterior after, plus the part of the estimate the
        guard withheld, `perigon.guard`) with the robot's repeatability
        and the tracker's noise of the rig's [noise] table added in quadrature; the model's part
        alone is under "model_only". after_mm: registered (base frame fitted); after_tool_mm: base
        frame and TCP fitted; after_absolute_mm: neither. Those are expectations over the robots the
        data leave possible; after_interval_mm and after_tool_interval_mm ([low, high]) hold one
        robot's RMS with interval_probability (0.9), and after_tool_directions says on how many
        independent directions the error rests (1-3: one robot's figure can be half or twice the
        expected one; `predict.spread`)."""
        from .predict import INTERVAL_PROBABILITY, from_mean_squares, mean_squares, noise_floor_mm, spreads

        nominal = self.session.nominal
        q, where = self.workspace(q, where)
        prior, post = self.robot_covariances()
        floor = noise_floor_mm(nominal, q, self.session.noise)
        unexplained = self.unexplained_mm(q)
        out = {}
        # the part of the estimate the guard withheld is an error the model keeps, known in size
        before_sq, after_sq = mean_squares(nominal, prior, q), mean_squares(self.model, post, q, self.withheld)
        floors = (math.hypot(floor, unexplained), 0.0)
        for label, extra, within in zip(("", "model_only"), floors, spreads(self.model, post, q, self.withheld, floors)):
            before, after = from_mean_squares(before_sq, extra), from_mean_squares(after_sq, extra)
            reg, tool = within["registered"], within["registered_tool"]
            doc = {"before_mm": _clean(before.registered_mm), "after_mm": _clean(after.registered_mm),
                   "before_tool_mm": _clean(before.registered_tool_mm), "after_tool_mm": _clean(after.registered_tool_mm),
                   "before_absolute_mm": _clean(before.absolute_mm), "after_absolute_mm": _clean(after.absolute_mm),
                   "after_interval_mm": [_clean(reg.low_mm), _clean(reg.high_mm)],
                   "after_tool_interval_mm": [_clean(tool.low_mm), _clean(tool.high_mm)],
                   "after_tool_directions": _clean(tool.directions)}
            if label:
                out[label] = doc
            else:
                out.update(doc)
        out.update({"interval_probability": INTERVAL_PROBABILITY, "noise_floor_mm": _clean(floor),
                    "unexplained_mm": _clean(unexplained), "workspace": where,
                    "points": int(q.shape[0]), "prior": (self.prior or Prior()).describe()})
        return out

    def unexplained_mm(self, q: np.ndarray) -> float:
        """RMS [mm] of what the model does not explain, seen in the data's own scatter: where the
        residuals scatter sigma_hat > UNEXPLAINED_SIGMA times more than the noise model says, the
        excess (sqrt(sigma_hat^2 - 1) times the declared noise at the flange: the robot's
        repeatability, and the tracker's where tracker rows are fitted) is an error the model misses,
        which stays after calibration; 0 where the data scatter as the noise model says."""
        from .predict import noise_floor_mm

        s = self.solution.sigma_hat
        if self.problem is None or not math.isfinite(s) or s <= UNEXPLAINED_SIGMA:
            return 0.0
        noise = self.session.noise
        if not any(getattr(c, "kind", "") == "tracker" for c in self.problem.constraints):
            from dataclasses import replace

            noise = replace(noise, tracker_sigma_mm=0.0)
        return float(math.sqrt(s * s - 1.0) * noise_floor_mm(self.session.nominal, q, noise))

    def nuisance(self) -> dict[str, dict]:
        """Estimated nuisance values (file units) per block, for the report and the model file."""
        if self.problem is None:
            return {}
        out = {}
        vals = self.problem.values(self.solution.x)
        for b in self.problem.blocks[1:]:
            label = self.problem.name_of(b)
            o = self.problem.offsets[label]
            if not np.any(self.solution.free[o:o + b.size]):
                continue
            entry = {}
            for i, (n, u) in enumerate(zip(b.names, b.units)):
                v, s = vals[label][i], self.solution.std[o + i]
                if u == "rad":
                    entry[f"{n}_deg"] = _clean(math.degrees(v))
                    if math.isfinite(s):
                        entry[f"{n}_std_deg"] = _clean(math.degrees(s))
                elif u == "rad/h":
                    entry[f"{n}_deg_per_h"] = _clean(math.degrees(v))
                else:
                    entry[f"{n}_{u}"] = _clean(v)
                    if math.isfinite(s):
                        entry[f"{n}_std_{u}"] = _clean(s)
            if b.name == "indexing":
                eps = np.concatenate((vals[label], [-vals[label].sum()]))
                entry["eps_DA_deg"] = _clean(math.degrees(eps[3]))
            out[label] = entry
        return out

    def report(self) -> dict:
        """The `calibrate --json` document (keys are a contract)."""
        doc = {
            "method": self.method,
            "robot": self.session.nominal.name,
            "params": self.params_mode,
            "parameters": self.robot_rows(),
            "unidentifiable": self.unidentifiable(),
            "partly_identified": self.partly_identified_names(),
            "directions_determined": self.directions_determined(),
            "reasons": {n: r for n, r in self.dropped()},
            "unidentifiable_directions": ([{"name": n, "reason": r} for n, r in self.selection.directions]
                                          if self.selection else []),
            "iterations": int(self.solution.iterations),
            "residual_rms": _clean(self.residual_rms),
            "residual_unit": self.residual_unit,
            "converged": bool(self.solution.converged),
            "message": self.solution.message,
            "rows": int(self.problem.m) if self.problem else None,
            "threshold": self.selection.threshold if self.selection else None,
            "nuisance": self.nuisance(),
            "correlation": self.correlation(),
            "notes": self.notes,
            "prior": self.prior.as_dict() if self.prior is not None else None,
        }
        doc.update(self.extra)
        return doc

    def correlation(self) -> dict:
        """Correlation matrix of every estimated unknown (robot and nuisance), and its strongest pairs."""
        if self.problem is None or self.solution.correlation.size == 0:
            return {"names": [], "matrix": [], "strongest": []}
        names = [self.problem.names[k] for k in np.flatnonzero(self.solution.free)]
        c = np.nan_to_num(self.solution.correlation, nan=0.0)
        pairs = [(abs(c[i, j]), names[i], names[j], c[i, j]) for i in range(len(names)) for j in range(i)]
        pairs.sort(reverse=True)
        return {"names": names, "matrix": [[_clean(v) for v in row] for row in c],
                "strongest": [{"a": a, "b": b, "r": _clean(r)} for _, a, b, r in pairs[:5]]}

    def calibration_table(self) -> dict:
        """The [calibration] table written into the model file."""
        nominal = self.session.nominal
        nominal_doc = nominal.to_toml_dict()
        rows = self.robot_rows()
        table = {
            "method": self.method,
            "nominal": self.session.nominal_id if self.session.nominal_id in builtin_names() else nominal.name,
            "date": _today(),
            "perigon_version": __version__,
            "params": self.params_mode,
            "converged": bool(self.solution.converged),
            "iterations": int(self.solution.iterations),
            "residual_rms": _clean(self.residual_rms),
            "residual_unit": self.residual_unit,
            "identified": self.identified_names(),
            "partly_identified": self.partly_identified_names(),
            "unidentifiable": self.unidentifiable(),
            "std": {r["name"]: r["std"] for r in rows if r["std"] is not None},
            "std_units": "mm for a and d, degrees for alpha, theta and beta",
            "reasons": {n: r for n, r in self.dropped()},
            "nominal_convention": nominal_doc["convention"],
            "nominal_joints": nominal_doc["joints"],
        }
        # a URDF-born nominal: its source file, chain and tip origin (perigon.urdf_model)
        for key in ("urdf", "base_link", "tip_link", "tip"):
            if key in nominal_doc:
                table[f"nominal_{key}"] = nominal_doc[key]
        if nominal_doc["convention"] == "urdf":
            table["std_units"] = "mm for x, y, z (and prismatic dq), degrees for rx, ry, rz and dq"
        if self.selection is not None:
            table["threshold"] = self.selection.threshold
        if self.prior is not None:
            table["prior"] = self.prior.as_dict()
            table["prior_std"] = {r["name"]: r["prior_std"] for r in rows}
            table["determined_by"] = {r["name"]: r["determined_by"] for r in rows}
        nuis = self.nuisance()
        if nuis:
            table["nuisance"] = nuis
        table.update(self.extra)
        return table


def _clean(v: float) -> float:
    v = float(v)
    if not math.isfinite(v):
        return v
    r = round(v, 12)
    return 0.0 if r == 0.0 else r


def _today() -> str:
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch and epoch.isdigit():
        return _dt.datetime.fromtimestamp(int(epoch), _dt.timezone.utc).date().isoformat()
    return _dt.date.today().isoformat()


# ---------------------------------------------------------------------- building methods


#: predicted after/before (with the TCP fitted) above which the session is said not to correct the robot
LITTLE_GAIN = 0.7
#: data scattering more than this many times the noise model's sigma show an error the model lacks
UNEXPLAINED_SIGMA = 1.5


def finish(cal: Calibration, workspace: tuple[np.ndarray, str] | None = None, *, summary: bool = True) -> Calibration:
    """Add the reflector estimate of a tracker method, the predicted accuracy (and, where the session
    can hardly correct the robot, a note saying so) and write the [calibration] table into the model;
    with ``summary=False`` the reflector estimate only."""
    from dataclasses import replace

    if cal.problem is not None and "tracker_tool" in cal.problem.offsets:
        o = cal.problem.offsets["tracker_tool"]
        cal.extra["tracker_tool_mm"] = [_clean(v) for v in cal.solution.x[o:o + 3]]
    if not summary:
        return cal
    if cal.problem is not None:
        q, where = workspace if workspace is not None else (None, None)
        pred = cal.predicted(q, where)
        cal.extra["predicted"] = pred
        if pred["unexplained_mm"] > 0:
            cal.notes.append(f"the residuals scatter {cal.solution.sigma_hat:.3g} times more than the noise model says: "
                             f"about {pred['unexplained_mm']:.3g} mm RMS that the model does not explain (effects it "
                             "lacks, or a noise model that is too optimistic); the predicted figures include it")
        b, a = pred["model_only"]["before_tool_mm"], pred["model_only"]["after_tool_mm"]
        if b > 0 and a > LITTLE_GAIN * b:
            cal.notes.append(f"this session can hardly correct the robot: the predicted model error after base and "
                             f"TCP fit goes only from {b:.3f} to {a:.3f} mm; plan a session that sees more "
                             "(`perigon plan`) before trusting this model")
    cal.model = replace(cal.model, calibration=cal.calibration_table())
    return cal


#: the guard acts where the predicted model error after base and TCP fit stays above this part of the
#: error before (a session that can hardly correct the robot: the paper's plan gives 0.6-0.8, a planned
#: session 0.03-0.04, a tracker 0.01-0.02)
GUARD_FROM = 0.3


def apply_guard(cal: Calibration, sigma: float, workspace: tuple[np.ndarray, str] | None = None,
                risk: str = "estimated") -> None:
    """Apply only the part of the estimate the data confirm (`perigon.guard`: of every combination of
    the parameters the data determine, as much as keeps its expected gain ``sigma`` standard
    deviations of its risk, weighed by the registered error over the prediction workspace) to the
    calibration's solution and model. What is withheld stays at nominal, is kept in ``cal.withheld`` (the predicted
    accuracy includes it) and is reported under ``extra["guard"]`` and in a note; the nuisance is
    fitted again to the robot as applied (`identify.refit`). A session whose
    predicted model error after base and TCP fit is below ``GUARD_FROM`` of the error before is left
    as estimated: it determines every combination the error weighs. ``risk``: what a component's
    risk counts (`perigon.guard.RISKS`)."""
    from .guard import confident_correction

    if cal.problem is None or cal.prior is None:
        return
    from .predict import _projected_jacobians

    nominal = cal.session.nominal
    q, where = cal.workspace(*(workspace if workspace is not None else (None, None)))
    prior, post = cal.robot_covariances()
    base = nominal.vector()
    # a session that determines the robot well (its predicted model error after base and TCP fit a
    # small part of the error before) has nothing the guard should hold back
    gram = _projected_jacobians(nominal, q)["registered_tool_gram"]
    before, after = float(np.sum(gram * prior)), float(np.sum(gram * post))
    ratio = math.sqrt(max(after, 0.0) / before) if before > 0 else 0.0
    cal.extra["guard"] = {"sigma": float(sigma), "risk": risk, "predicted_ratio": _clean(ratio), "guarded": False,
                          "workspace": where}
    if sigma <= 0 or ratio < GUARD_FROM:
        return
    # the parameters the data determine (in part at least): one the prior alone determines stays
    det = cal.determination()
    names = nominal.param_names()
    weighed = np.array([k for k in cal.estimated_robot() if det.get(names[k]) != "prior"], dtype=int)
    g = confident_correction(nominal, cal.model.vector() - base, post, weighed, q, sigma, risk)
    o = cal.problem.offsets[ROBOT]
    cal.solution.x[o:o + base.size] = base + g.applied
    cal.withheld = g.withheld if g.partly + g.none else None
    # the nuisance fitted again to the robot as applied (a tracker's reflector offset, a laser's
    # mounting: estimated with the whole robot estimate, they would not match the guarded one)
    is_robot = np.array([b == ROBOT for b in cal.problem.block_of])
    nuisance = cal.solution.free & ~is_robot
    if cal.withheld is not None and nuisance.any():
        cal.solution.x[:] = refit(cal.problem, cal.solution.x, nuisance, loss=cal.loss, f_scale=F_SCALE)
    cal.model = calibrated_model(nominal, cal.problem, cal.solution, cal.method)
    withheld = {}
    for name, v in zip(nominal.param_names(), g.withheld):
        length = nominal.is_length(name)
        if abs(v) > (1e-6 if length else math.radians(1e-7)):
            withheld[name] = _clean(v if length else math.degrees(v))
    cal.extra["guard"].update({"guarded": True, "combinations": g.whole + g.partly + g.none,
                               "applied_whole": g.whole, "applied_in_part": g.partly, "withheld": g.none,
                               "withheld_change": withheld, "withheld_change_units": "mm for lengths, deg for angles"})
    if not withheld:
        return
    # the largest withheld changes, each measured against its parameter's prior sd
    sd = dict(zip(nominal.param_names(), cal.prior.sd(nominal)))
    scale = {n: sd[n] if nominal.is_length(n) else math.degrees(sd[n]) for n in withheld}
    top = sorted(withheld, key=lambda n: -abs(withheld[n]) / scale[n])[:3]
    words = ", ".join(f"{n} {withheld[n]:+.3g} {'mm' if nominal.is_length(n) else 'deg'}" for n in top)
    cal.notes.append(f"the guard applied {g.whole} of the {g.whole + g.partly + g.none} combinations of the parameters "
                     f"the data determine whole, {g.partly} in part and withheld {g.none}: along those the data are too loose "
                     f"for a correction's expected gain to reach {sigma:g} standard deviation{'' if sigma == 1 else 's'} of its "
                     "risk (there a correction is nearly as likely to make the robot worse as better). What is "
                     "withheld stays at "
                     f"nominal; the largest withheld changes: {words}. The predicted figures include it; --guard 0 "
                     "applies the whole estimate")


def calibrated_model(nominal: RobotModel, problem: Problem, solution: Solution, method: str) -> RobotModel:
    vec = problem.values(solution.x)[ROBOT]
    return nominal.with_vector(vec, name=f"{nominal.name} calibrated ({method})")


def recorded_tool_mm(model: RobotModel) -> tuple[float, float, float] | None:
    """The measured point's offset [mm, flange frame] a calibrated model records (the tracker
    method's reflector estimate, [calibration] tracker_tool_mm), or None: what validating the model
    uses for it when no tool is given."""
    t = (model.calibration or {}).get("tracker_tool_mm")
    if isinstance(t, list) and len(t) == 3:
        return tuple(float(v) for v in t)
    return None


def nominal_of(model: RobotModel, source: str | Path | None = None) -> RobotModel:
    """The nominal robot a calibrated model was made from (embedded table, else by name).

    ``source``: the model's file, named in every error (the table or name it holds is wrong)."""
    from .model import model_from_dict

    where = f"{source} [calibration]" if source is not None else "[calibration]"
    cal = model.calibration or {}
    if "nominal_joints" in cal:
        doc = {"name": str(cal.get("nominal", model.name)), "convention": cal.get("nominal_convention", model.convention),
               "joints": cal["nominal_joints"]}
        for key in ("urdf", "base_link", "tip_link", "tip"):
            if f"nominal_{key}" in cal:
                doc[key] = cal[f"nominal_{key}"]
        return model_from_dict(doc, source=f"{where}.nominal_joints")
    if "nominal" in cal:
        name = cal["nominal"]
        if not isinstance(name, str) or not name:
            raise InputError("[calibration].nominal must be a robot name", path=source)
        if name in builtin_names():
            return load_robot(name)
        spec = Path(name)
        if source is not None and not spec.is_absolute():
            spec = Path(source).parent / spec
        if not spec.exists():
            raise InputError(f"[calibration].nominal = {name!r} is neither a built-in robot "
                             f"({', '.join(builtin_names())}) nor a file (give --nominal)", path=source)
        return load_robot(spec)
    raise InputError("the model has no [calibration] table naming its nominal robot (give --nominal)",
                     path=source)
