"""The one calibration pipeline: every method is the same four steps on its own constraints.

1. **fit the nuisance**: the method's constraints are stacked into a `Problem`; the nuisance blocks
   (anchors, tracker frame, table placement, laser mounting, ...) that the data determine are fitted
   with the robot held at its nominal values (what the nominal model achieves, and a good start);
2. **select or regularise**: `identify.select_parameters` says in words what the data cannot
   determine; by default every candidate parameter then carries the prior (`identify.Prior`),
   with ``--prior none`` the parameters the data cannot determine are held at nominal;
3. **solve**: Levenberg-Marquardt on the whitened residuals (and the prior's rows) from step 1;
4. **report**: a `Calibration`, with the method's own entries (`Method.report`), the predicted
   accuracy and the ``[calibration]`` table written into the model (`calibration.finish`).

A method is a `Method` of perigon.registry (constraints, data, options, the blocks ``--fix`` may
hold); a method with its own solver (``pec-paper``, the paper's printed equations) replaces steps
1-3. The methods:

* ``pec``: the paper's method in its consistent form (exact angles, every interval taken as the
  nominal 90 deg, i.e. a perfect table);
* ``pec-paper``: the printed eqs. (10)-(14) on the eq. (12) parameters (for comparison);
* ``radius``: |X_k - X_O| = R (the paper's comparison method);
* ``tracker``: laser-tracker reflector positions, tracker frame and reflector offset estimated;
* ``combined``: the full-rig estimator (the table geometry; + tracker points if given);
* ``distance``: |p - anchor| = L + offset (draw-wire sensors, ballbar), one sensor per file;
* ``sphere``: touch-probe points on spheres of known radius, one sphere per file.
"""
from __future__ import annotations

import math

import numpy as np

from .calibration import Calibration, apply_guard, calibrated_model, finish, nominal_of  # noqa: F401  (the public names)
from .constraints.base import ROBOT, Method
from .constraints.radius import RADIUS
from .errors import InputError
from .guard import DEFAULT_RISK as GUARD_RISK, DEFAULT_SIGMA as GUARD_SIGMA, RISKS as GUARD_RISKS
from .identify import (DEFAULT_THRESHOLD, F_SCALE, LOSSES, Problem, default_candidates, parse_params, prior_vector,
                       resolve_prior, select_nuisance, select_parameters, solve)
from .registry import REGISTRY, method_named
from .session import Session, load_session  # noqa: F401  (the public names)

METHODS = tuple(REGISTRY)


def method_options(spec: Method, options: dict) -> dict:
    """The method's options with their defaults filled in (``fixed``: the blocks held fixed); an
    option the method does not take is an InputError naming the methods that do."""
    known = {o.dest: o for o in spec.options}
    out = {dest: o.default for dest, o in known.items()}
    fixed = options.get("fixed") or set()
    if isinstance(fixed, str):
        fixed = {v.strip() for v in fixed.split(",") if v.strip()}
    fixed = set(fixed)
    unknown = fixed - set(spec.fixable)
    if unknown:
        choose = f"choose from {', '.join(spec.fixable)}" if spec.fixable else "it has no blocks to fix"
        raise InputError(f"--fix: {', '.join(sorted(unknown))} cannot be fixed for --method {spec.name}; {choose}")
    for dest, value in options.items():
        if dest == "fixed":
            continue
        if dest not in known:
            takers = sorted(m.name for m in REGISTRY.values() if any(o.dest == dest for o in m.options))
            flag = "--" + dest.replace("_", "-")
            where = f"--method {', '.join(takers)}" if takers else "no method"
            raise InputError(f"{flag} applies to {where}, not to --method {spec.name}")
        out[dest] = value
    out["fixed"] = fixed
    return out


def build_constraints(method: str, session: Session, **options) -> list:
    """The constraints ``method`` stacks for this session (options as for `calibrate`)."""
    spec = method_named(method)
    return spec.build(session, method_options(spec, options))


def calibrate(session: Session, method: str, *, params: str = "auto", loss: str | None = None,
              threshold: float = DEFAULT_THRESHOLD, prior: str | None = "default",
              workspace: tuple[np.ndarray, str] | None = None, summary: bool = True,
              guard: float = GUARD_SIGMA, guard_risk: str = GUARD_RISK, **options) -> Calibration:
    """Identify the robot's parameters from a session with one method (module docstring).

    ``prior``: "default" (the robot file's [prior] over perigon's defaults), "none" (hard selection:
    parameters the data cannot determine are held at nominal) or "L,A" (sd of every length in mm and
    every angle in deg); see `identify.resolve_prior`. ``workspace``: (joint vectors (N, n) [rad],
    words) over which the accuracy is predicted (default: the session's tracker points, else a volume
    in front of the robot). ``summary=False`` (Monte Carlo, which reads only the model, the solution
    and the reflector estimate) skips the predicted accuracy, its notes and the model's [calibration]
    table. ``guard``: with a prior, on a session that can hardly correct the robot (predicted model
    error after base and TCP fit above `calibration.GUARD_FROM` of before), apply of each combination
    of the parameters the data determine only as much as keeps its expected gain ``guard`` standard
    deviations of its risk (`perigon.guard`: whole at 2 guard sd and more, in part between 1 and 2,
    nothing below; 0 applies the whole posterior mean). ``guard_risk``: what a component's risk
    counts, "estimated" (the doubt of the parameters the data determine) or "all" (also that of those
    only the prior determines: more is withheld; `perigon.guard`).
    ``options``: the method's own (perigon.registry; ``fixed``: blocks held)."""
    spec = method_named(method)
    if not (isinstance(guard, (int, float)) and math.isfinite(guard) and guard >= 0):
        raise InputError(f"--guard: give a finite number of standard deviations >= 0 (0: no guard), got {guard!r}")
    if guard_risk not in GUARD_RISKS:
        raise InputError(f"--guard-risk: choose one of {', '.join(GUARD_RISKS)}, got {guard_risk!r}")
    loss = loss or spec.loss
    if loss not in LOSSES:
        raise InputError(f"unknown loss {loss!r}; choose {', '.join(LOSSES)}")
    opts = method_options(spec, options)
    if spec.solve is not None:
        return finish(spec.solve(session, opts), workspace, summary=summary)
    nominal = session.nominal
    constraints = spec.build(session, opts)
    mode, listed = parse_params(params, nominal)
    candidates = listed if listed is not None else default_candidates(nominal)
    problem = Problem(nominal, constraints, candidates)
    is_robot = np.array([b == ROBOT for b in problem.block_of])
    # 1. the nuisance the data determine, fitted with the robot at nominal (an unseen nuisance
    #    unknown would run away along its null direction, so only those the data see are fitted)
    seen = select_nuisance(problem, threshold=threshold)
    before = solve(problem, seen, loss=loss, f_scale=F_SCALE)
    # 2. what the data determine, in words, at that point; the prior
    prior_obj = resolve_prior(prior, nominal)
    if prior_obj is None or summary:
        selection = select_parameters(problem, before.x, threshold=threshold, forced=listed)
        free = selection.kept.copy()
    else:
        # no words wanted, and with a prior every candidate is free: only the nuisance test
        # (the first step of select_parameters, the same answer) decides what else is free
        selection = None
        free = select_nuisance(problem, before.x, threshold=threshold)
    if prior_obj is not None:
        # every candidate is estimated; the prior holds what the data do not see at nominal
        listed_candidates = set(candidates)
        free |= is_robot & np.array([n in listed_candidates for n in problem.names])
    # 3. the solve (with the doubt of what is held but known only to a tolerance: the plate radius)
    solution = solve(problem, free, x0=before.x, loss=loss, f_scale=F_SCALE, prior_sd=prior_vector(problem, prior_obj),
                     consider=held_tolerances(problem, session, free))
    model = calibrated_model(nominal, problem, solution, method)
    cal = Calibration(method=method, session=session, model=model, problem=problem, selection=selection,
                      solution=solution, params_mode=params, candidates=candidates, residual_rms=math.nan,
                      residual_unit="", prior=prior_obj, loss=loss)
    # 4. apply only what the data confirm (with a prior; --prior none keeps its hard selection)
    whitened, raw = solution.residual_rms_whitened, None
    if prior_obj is not None:
        apply_guard(cal, guard, workspace, guard_risk)
        if cal.withheld is not None:
            raw, _ = problem.evaluate(solution.x, jacobian=False, whiten=False)
            whitened = float(np.sqrt(np.mean(problem.whiten_raw(raw) ** 2)))
    cal.residual_rms, cal.residual_unit = _residual_rms(problem, solution.x, whitened, raw)
    # 5. the report
    if loss != "linear":
        cal.notes.append(f"{loss} loss: rows beyond {F_SCALE:g} sigma are down-weighted")
    if spec.report is not None:
        spec.report(cal, before)
    return finish(cal, workspace, summary=summary)


def held_tolerances(problem: Problem, session: Session, free: np.ndarray) -> tuple[tuple[int, float], ...]:
    """(column, sd) of the held unknowns whose value the user knows only to a tolerance, for
    `identify.solve`'s ``consider``: the plate radius R of every radius block (rig.toml
    table.radius_sd_um) where the method holds it."""
    sd = session.rig.radius_sd_mm if session.rig is not None else 0.0
    if sd <= 0:
        return ()
    columns = [problem.offsets[problem.name_of(b)] for b in problem.blocks[1:] if b.name == RADIUS]
    return tuple((c, sd) for c in columns if not free[c])


def _residual_rms(problem: Problem, x: np.ndarray, whitened: float,
                  raw: np.ndarray | None = None) -> tuple[float, str]:
    """RMS of the raw residuals in their unit when every constraint has the same one (deg for
    angles), else of the whitened residuals ("sigma"). ``raw``: the raw residuals at x, if known."""
    units = {c.unit for c in problem.constraints}
    if len(units) != 1:
        return whitened, "sigma"
    if raw is None:
        raw = np.concatenate(problem.raw_residuals(x))
    rms = float(np.sqrt(np.mean(raw ** 2)))
    unit = units.pop()
    if unit == "rad":
        return math.degrees(rms), "deg"
    return rms, unit
