"""The report of any calibration (`perigon report`, `perigon calibrate --report`): one self-contained
HTML page built from the calibrated model file (and held-out tracker points, if given).

It opens with a few sentences a manager can read (what improved and by how much, leading with the
figure after the base and TCP fit; what could not be identified and what to do about it), then the
held-out figures (absolute, after base fit, after base and TCP fit), the parameter table (nominal,
calibrated, delta, posterior std, what determines each), the identification residuals, before and
after as cumulative curves, an error map over the workspace, ISO 9283 figures where the data allow,
and the provenance (perigon version, date, every input file with its sha256).
"""
from __future__ import annotations

import datetime as _dt
import html
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..measurements import TrackerPoints
from ..model import RobotModel
from . import _csv, calfigures, img_html, page, table_html

TITLE_PREFIX = "perigon report"


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("perigon")
    except PackageNotFoundError:          # pragma: no cover - running from a source tree without metadata
        return "unknown"
FRAME_WORDS = {"absolute": "absolute (nothing fitted to these points)", "registered": "after base fit",
               "registered_tool": "after base and TCP fit"}
#: poses whose recorded joints agree within this (deg) are repeats of one commanded pose
REPEAT_TOL_DEG = 0.01


# ---------------------------------------------------------------------- held-out evaluation


@dataclass
class HeldOut:
    """Errors [mm] of the nominal and the calibrated model at held-out tracker points."""

    n: int
    errors: dict                         # frame -> {"nominal": (N,) or None, "calibrated": (N,)}
    absolute_how: str
    positions: np.ndarray                # (N, 3) model points, base frame [mm] (for the map)
    notes: list[str] = field(default_factory=list)
    baseline_tool: np.ndarray | None = None      # geometric-only model of a grouped calibration, after base+TCP fit
    source: str = ""

    def rms(self, frame: str, which: str) -> float | None:
        e = self.errors[frame].get(which)
        return None if e is None else float(np.sqrt(np.mean(e ** 2)))

    def stats(self, frame: str, which: str) -> tuple[float, float, float] | None:
        e = self.errors[frame].get(which)
        if e is None:
            return None
        return float(np.mean(e)), float(np.max(e)), float(np.sqrt(np.mean(e ** 2)))


def _tool(model: RobotModel) -> np.ndarray | None:
    cal = model.calibration or {}
    t = cal.get("tracker_tool_mm") or (cal.get("tool_mm") if cal.get("method") == "distance" else None)
    if isinstance(t, list) and len(t) == 3:
        return np.asarray(t, dtype=float)
    return None


def held_out(model: RobotModel, nominal: RobotModel, data, *, tool_mm=None, source: str | None = None) -> HeldOut:
    """Errors of both models at the points of ``data`` (`perigon.trackerdata.TrackerData`), in the
    three frames; the calibrated model's joint groups and its session's drift are applied."""
    from ..modelgroups import corrected_joints, drift_corrected_xyz, stored_groups, tracker_frame_from_table
    from ..validate import FRAMES, model_errors, model_points, tool_registered_errors

    pts = data.points
    notes = []
    cal_tool = _tool(model)
    start = (model.calibration or {}).get("tracker_tool_start_mm")
    if tool_mm is not None:
        nom_tool = np.asarray(tool_mm, dtype=float)
    elif isinstance(start, list) and len(start) == 3:
        nom_tool = np.asarray(start, dtype=float)          # the reflector offset the calibration started from
    else:
        nom_tool = np.zeros(3)
    if cal_tool is None:
        cal_tool = nom_tool
    q_cal = corrected_joints(model, pts.q, nominal=nominal, source=source)
    xyz = pts.xyz
    if stored_groups(model).get("drift"):
        moved, why = drift_corrected_xyz(model, data)
        if moved is not None:
            xyz = moved
            notes.append(f"the calibrated model's positions are compared with the measured ones after the {why}")
        else:
            notes.append(f"the calibration session's drift is not applied to these points: {why}")
    cal_pts = TrackerPoints(q=q_cal, xyz=xyz)
    nom_err, _ = model_errors(nominal, pts, nom_tool)
    cal_err, _ = model_errors(model, cal_pts, cal_tool)
    errors: dict = {f: {"nominal": nom_err[f], "calibrated": cal_err[f]} for f in FRAMES}
    frame = tracker_frame_from_table(model)
    p_cal = model_points(model, q_cal, cal_tool)
    if frame is not None:
        rot, trans = frame
        errors["absolute"] = {"nominal": None,
                              "calibrated": np.linalg.norm(xyz @ rot.T + trans - p_cal, axis=1)}
        how = ("in the tracker frame and with the reflector the calibration estimated (the nominal model has no such "
               "frame of its own: none is shown)")
    else:
        how = ("taking the tracker frame as the robot base frame (the calibration estimated no tracker frame): "
               "meaningful only if the tracker was registered to the base")
    baseline = None
    base_doc = stored_groups(model).get("baseline")
    if isinstance(base_doc, dict) and "joints" in base_doc:
        from ..model import model_from_dict

        geo = model_from_dict({"name": "geometric baseline", "convention": model.convention,
                               "joints": base_doc["joints"]}, source="[calibration.model_groups.baseline]")
        baseline, _ = tool_registered_errors(geo, pts,
                                             np.asarray(base_doc.get("tracker_tool_mm", cal_tool), dtype=float))
    return HeldOut(n=len(pts), errors=errors, absolute_how=how, positions=p_cal, notes=notes,
                   baseline_tool=baseline, source=data.source)


# ---------------------------------------------------------------------- the summary


def _pct(before: float, after: float) -> str:
    if before <= 0:
        return ""
    change = 100.0 * (1.0 - after / before)
    return f"{change:.0f} % less" if change >= 0 else f"{-change:.0f} % MORE"


def advice(model: RobotModel) -> tuple[list[str], list[str]]:
    """(what could not be identified, in words; what to do about it) from a model's [calibration]."""
    cal = model.calibration or {}
    n = model.n_joints
    unident = [str(v) for v in cal.get("unidentifiable", [])]
    reasons = cal.get("reasons", {}) or {}
    method = str(cal.get("method", ""))
    beam = method in ("pec", "pec-paper", "radius", "combined")
    last = {f"a{n}", f"alpha{n}", f"d{n}", f"theta{n}", f"beta{n}"}
    base = {"theta1", "d1"}
    said, todo = [], []
    in_last = [p for p in unident if p in last]
    in_base = [p for p in unident if p in base]
    other = [p for p in unident if p not in last and p not in base]
    if in_base:
        said.append(f"{', '.join(in_base)} (where the robot's base is: no measurement of this kind sees it)")
        todo.append("register the robot's base frame in the cell (a base calibration: three or more reference "
                    "points, or a tracker)")
    if in_last:
        said.append(f"{', '.join(in_last)} (the last link, which acts as a tool offset)")
        todo.append("teach the TCP on the robot (a tool calibration absorbs the last link's errors)")
        if beam and f"d{n}" in in_last:
            todo.append(f"measure the tool length (d{n}, along the beam) with a tool setter or a probe of known length")
    if other:
        said.append(f"{', '.join(other)}")
        if beam:
            todo.append("plan a session that sees more (perigon plan: tilted beams, a second table placement)")
        else:
            todo.append("measure more poses, spread over the whole workspace and all joint ranges")
    dirs = [d for d in cal.get("reasons", {}) if d == "uniform scale"]
    if dirs or any("uniform scale" in str(v) for v in reasons.values()):
        todo.append("give one known length (the plate radius R, or a bar) to fix the scale")
    return said, todo


def summary_sentences(model: RobotModel, ho: HeldOut | None) -> list[str]:
    """The 3-5 sentences at the top of the report."""
    cal = model.calibration or {}
    method = str(cal.get("method", "?"))
    groups = (cal.get("model_groups") or {}).get("model")
    what = f"{method} calibration" + (f" ({groups})" if groups else "")
    out = []
    identified = list(cal.get("identified", []))
    partly = list(cal.get("partly_identified", []))
    total = len(cal.get("determined_by", {})) or len(identified) + len(partly) + len(cal.get("unidentifiable", []))
    if ho is not None:
        b, a = ho.rms("registered_tool", "nominal"), ho.rms("registered_tool", "calibrated")
        verdict = ("improves" if a < b else "does NOT improve")
        out.append(f"On {ho.n} held-out tracker points, after fitting the base frame and the TCP as every robot cell "
                   f"does, this {what} {verdict} the robot: {b:.3f} mm RMS with the nominal model, {a:.3f} mm with "
                   f"the calibrated one ({_pct(b, a)}).")
        mb = float(np.max(ho.errors["registered_tool"]["nominal"]))
        ma = float(np.max(ho.errors["registered_tool"]["calibrated"]))
        rb, ra = ho.rms("registered", "nominal"), ho.rms("registered", "calibrated")
        out.append(f"The largest error goes from {mb:.3f} to {ma:.3f} mm; with the base frame fitted but the TCP "
                   f"as the model has it, {rb:.3f} to {ra:.3f} mm RMS.")
        if ho.baseline_tool is not None and groups:
            g = float(np.sqrt(np.mean(ho.baseline_tool ** 2)))
            earned = "earned their place" if a < 0.95 * g else "did NOT earn their place"
            out.append(f"The parameter groups beyond geometry {earned}: the geometric model fitted to the same data "
                       f"reaches {g:.3f} mm on these points, the {groups} model {a:.3f} mm.")
    else:
        pred = cal.get("predicted") or {}
        if pred:
            out.append(f"No held-out points were given; from the calibration's uncertainties alone the error after "
                       f"fitting the base frame and the TCP is predicted to go from {pred.get('before_tool_mm', float('nan')):.3f} "
                       f"to {pred.get('after_tool_mm', float('nan')):.3f} mm RMS over {pred.get('workspace', 'the workspace')}"
                       + (" ({:.3f} to {:.3f} mm with {:.0f} % probability)".format(
                           *pred["after_tool_interval_mm"], 100 * pred.get("interval_probability", 0.9))
                          if pred.get("after_tool_interval_mm") else "")
                       + " (a prediction, not a measurement: validate on tracker points to know).")
        else:
            out.append("No held-out points were given and the model records no predicted accuracy: validate it on "
                       "laser-tracker points before trusting it.")
        fitted = [r for r in cal.get("residuals", []) if isinstance(r, dict) and r.get("unit") == "mm"
                  and r.get("constraint") in ("tracker", "distance", "sphere")]
        if fitted:
            r = fitted[0]
            if pred and r["after_rms"] > 2.0 * float(pred.get("after_tool_mm", 0.0)):
                out.append(f"But the calibration data themselves are fitted only to {r['after_rms']:.3f} mm RMS "
                           f"({r['constraint']} residuals, from {r['before_rms']:.3f} mm with the nominal model): the "
                           "model misses something the prediction does not know of, so expect errors nearer that.")
            else:
                out.append(f"The calibration data themselves are fitted to {r['after_rms']:.3f} mm RMS ({r['constraint']} "
                           f"residuals, from {r['before_rms']:.3f} mm with the nominal model).")
    if total and not identified and not partly:
        out.append(f"The data determined none of the {total} kinematic parameters: this model is the nominal robot, "
                   "moved only as far as the prior allows, and is no calibration; measure more, better spread poses.")
    elif total:
        out.append(f"The data determined {len(identified)} of the {total} kinematic parameters"
                   + (f" ({len(partly)} more together with the prior)" if partly else "") + ".")
    said, todo = advice(model)
    if said:
        out.append("Not determined by these data: " + "; ".join(said) + "; what to do: " + "; ".join(todo) + ".")
    return out[:5]


# ---------------------------------------------------------------------- tables


def parameter_rows(model: RobotModel, nominal: RobotModel) -> tuple[list[str], list[list]]:
    """The parameter table: one row per kinematic parameter, then the groups beyond geometry."""
    cal = model.calibration or {}
    std = cal.get("std", {}) or {}
    prior = cal.get("prior_std", {}) or {}
    det = cal.get("determined_by", {}) or {}
    unident = set(cal.get("unidentifiable", []))
    names = list(det) or [n for n in nominal.param_names() if n in std or n in unident]
    v0, v1 = nominal.vector(), model.vector()
    pnames = nominal.param_names()
    rows = []
    for name in names:
        if name not in pnames:
            continue
        k = pnames.index(name)
        length = nominal.is_length(name)
        conv = (lambda v: v) if length else math.degrees
        d = det.get(name, "prior" if name in unident else "data")
        rows.append([name, "mm" if length else "deg", conv(v0[k]), conv(v1[k]), conv(v1[k] - v0[k]),
                     std.get(name, ""), prior.get(name, ""), d])
    for r in (cal.get("model_groups") or {}).get("joint_terms", []):
        rows.append([r["name"], r["unit"], 0.0, float(r["value"]), float(r["value"]), r.get("std", ""), "",
                     "data" if r.get("identified") else "not identifiable (held at 0)"])
    headers = ["parameter", "unit", "nominal", "calibrated", "delta", "std (posterior)", "prior std", "determined by"]
    return headers, rows


# ---------------------------------------------------------------------- ISO 9283 from repeated poses


def repeated_poses(q: np.ndarray, tol_deg: float = REPEAT_TOL_DEG, min_repeats: int = 3) -> list[np.ndarray]:
    """Groups (index arrays) of points whose joints agree within ``tol_deg`` in every joint."""
    qd = np.degrees(q)
    key = np.round(qd / (4 * tol_deg))
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    groups = [np.flatnonzero(inverse.ravel() == g) for g in np.flatnonzero(counts >= min_repeats)]
    return [g for g in groups if np.abs(qd[g] - qd[g].mean(axis=0)).max() <= 2 * tol_deg]


# ---------------------------------------------------------------------- the page


def build(model: RobotModel, nominal: RobotModel, *, model_path: str | None = None, tracker=None,
          tool_mm=None, inputs: list[str] = (), iso_doc: dict | None = None) -> dict[str, bytes | str]:
    """Every file of the report folder: report.html, figures (PNG) and tables (CSV)."""
    from .record import file_entries

    cal = model.calibration or {}
    ho = held_out(model, nominal, tracker, tool_mm=tool_mm, source=model_path) if tracker is not None else None
    sentences = summary_sentences(model, ho)
    files: dict[str, bytes | str] = {}
    sections = [f'<div class="summary" id="summary"><h2>Summary</h2><p>{html.escape(" ".join(sentences))}</p></div>']
    # held-out figures
    if ho is not None:
        rows = []
        bars = []
        for frame in ("absolute", "registered", "registered_tool"):
            for which in ("nominal", "calibrated"):
                s = ho.stats(frame, which)
                rows.append([FRAME_WORDS[frame], which] + (list(s) if s else ["-", "-", "-"]))
            bars.append((FRAME_WORDS[frame].split(" (")[0], ho.rms(frame, "nominal") or 0.0,
                         ho.rms(frame, "calibrated")))
        files["fig-held-out.png"] = calfigures.held_out_bars(bars)
        sections += ["<h2>Held-out tracker points</h2>",
                     f"<p>{ho.n} points of {html.escape(ho.source)} that the calibration did not use.</p>",
                     table_html(["figure", "model", "mean (mm)", "max (mm)", "RMS (mm)"], rows),
                     "<p class=\"note\"><b>Which figure to read:</b> <b>after base and TCP fit</b>. It is what the "
                     "robot achieves once its base frame is registered in the cell and its tool taught, as every robot "
                     "program starts; the other two say how much of the error that set-up has to make up. "
                     f"<b>Absolute</b> is {html.escape(ho.absolute_how)}. <b>After base fit</b> fits only the rigid "
                     "transform between tracker and robot, keeping the TCP as the model has it.</p>",
                     img_html(files["fig-held-out.png"], "RMS error at the held-out points, nominal and calibrated "
                              "model, in each of the three frames (mm)")]
        sections += [f"<p class=\"note\">{html.escape(n)}</p>" for n in ho.notes]
        files["fig-errors-sorted.png"] = calfigures.cumulative_errors(
            {"nominal model": ho.errors["registered_tool"]["nominal"],
             "calibrated model": ho.errors["registered_tool"]["calibrated"],
             **({"geometric only (same data)": ho.baseline_tool} if ho.baseline_tool is not None else {})},
            "position error after base and TCP fit (mm)",
            "Before and after: held-out points, sorted (cumulative distribution)")
        files["fig-error-map.png"] = calfigures.error_map(
            ho.positions, ho.errors["registered_tool"]["calibrated"],
            "Error of the calibrated model over the workspace (held-out points, after base and TCP fit)",
            "error (mm)")
        point_rows = [[i + 1, *ho.positions[i], ho.errors["registered_tool"]["nominal"][i],
                       ho.errors["registered_tool"]["calibrated"][i]] for i in range(ho.n)]
        files["held-out-errors.csv"] = _csv(["point", "x_mm", "y_mm", "z_mm", "nominal_error_mm",
                                             "calibrated_error_mm"], point_rows)
    # parameters
    headers, prow = parameter_rows(model, nominal)
    sections += ["<h2>Parameters</h2>",
                 "<p>Lengths in mm, angles in degrees; std is the posterior standard deviation; <i>determined by</i> "
                 "says whether the calibration data (posterior std at most half the prior's), data and prior together, "
                 "or the prior alone (it stays near nominal) fix each value.</p>",
                 '<div id="parameters">' + table_html(headers, prow, floatfmt="{:.5g}") + "</div>"]
    files["parameters.csv"] = _csv([h.replace(" ", "_").replace("(", "").replace(")", "") for h in headers],
                                   [[("" if v == "" else v) for v in r] for r in prow])
    reasons = cal.get("reasons", {}) or {}
    if reasons:
        sections.append("<details><summary>Not determined by the data, and why</summary><ul>"
                        + "".join(f"<li><code>{html.escape(k)}</code>: {html.escape(str(v))}</li>"
                                  for k, v in reasons.items()) + "</ul></details>")
    # identification residuals
    summaries = [s for s in cal.get("residuals", []) if isinstance(s, dict)]
    files["fig-residuals.png"] = calfigures.residual_histograms(summaries)
    sections += ["<h2>Identification residuals</h2>",
                 img_html(files["fig-residuals.png"], "Histogram of the residuals of the calibration data, before (the "
                          "nominal model) and after calibration")]
    if ho is None:
        files["fig-errors-sorted.png"] = calfigures.percentile_curves(summaries)
        files["fig-error-map.png"] = _correction_map(model, nominal, model_path)
    sections += ["<h2>Before and after</h2>",
                 img_html(files["fig-errors-sorted.png"], "Errors before and after calibration, sorted: the share of "
                          "points at or below each error" + ("" if ho else " (the calibration data: no held-out points "
                                                                         "were given)")),
                 "<h2>Error map over the workspace</h2>",
                 img_html(files["fig-error-map.png"], "Projections of the workspace (base frame), each point coloured "
                          "by " + ("the calibrated model's error after base and TCP fit" if ho else
                                   "how far the calibration moves the robot's point (calibrated vs nominal model, after "
                                   "a base and TCP fit), over 200 spread configurations: no held-out points were given"))]
    # ISO 9283
    sections.append("<h2>ISO 9283</h2>")
    iso_html = _iso_section(model, nominal, tracker, ho, iso_doc, model_path)
    sections.append(iso_html)
    # notes and provenance
    notes = cal.get("notes", []) or []
    if notes:
        sections.append("<h2>Notes of the calibration</h2><ul>" + "".join(f"<li>{html.escape(str(n))}</li>"
                                                                          for n in notes) + "</ul>")
    recorded = [e for e in cal.get("inputs", []) if isinstance(e, dict)]
    now = file_entries([model_path, *(inputs or [])])
    prov_rows = [[e["path"], "calibration input", e.get("bytes", ""), e.get("sha256", "")] for e in recorded]
    prov_rows += [[e["path"], "report input", e["bytes"], e["sha256"]] for e in now]
    sections += ["<h2>Provenance</h2>",
                 f"<p>perigon {html.escape(_version())}; report written {_now()}; model calibrated "
                 f"{html.escape(str(cal.get('date', '?')))} with perigon {html.escape(str(cal.get('perigon_version', '?')))} "
                 f"(method {html.escape(str(cal.get('method', '?')))}).</p>",
                 '<div id="inputs">' + table_html(["file", "role", "bytes", "sha256"], prov_rows) + "</div>"]
    files["report.html"] = page(f"{TITLE_PREFIX}: {model.name}", sections)
    return files


def _now() -> str:
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch and epoch.isdigit():
        return _dt.datetime.fromtimestamp(int(epoch), _dt.timezone.utc).isoformat(timespec="seconds")
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _correction_map(model: RobotModel, nominal: RobotModel, model_path: str | None) -> bytes:
    from ..modelgroups import corrected_joints
    from ..predict import default_workspace
    from ..validate import tool_registered_errors

    q = default_workspace(nominal)
    f = nominal.fk(q)
    pts = TrackerPoints(q=corrected_joints(model, q, nominal=nominal, source=model_path), xyz=f[:, :3, 3])
    e, _ = tool_registered_errors(model, pts)
    return calfigures.error_map(f[:, :3, 3], e, "Where the calibration moves the robot: calibrated vs nominal model "
                                "(after a base and TCP fit)", "difference (mm)")


def _iso_section(model, nominal, tracker, ho, iso_doc, model_path) -> str:
    from .. import iso9283

    if iso_doc is not None:
        return iso9283.evaluation_html(iso_doc)
    if tracker is not None:
        groups = repeated_poses(tracker.points.q)
        if groups:
            doc = iso9283.repeatability_from_groups(tracker, groups)
            return iso9283.repeatability_html(doc)
    return ("<p>These data allow no ISO 9283 figures: pose accuracy and repeatability need the same pose measured "
            "repeatedly (ISO 9283: 30 cycles through five poses of a test cube). Make the poses with "
            "<code>perigon iso9283 poses</code>, measure them, and give the file to <code>perigon report --iso9283</code> "
            "or <code>perigon iso9283 evaluate</code>.</p>")


def write(model_path, out, *, tracker_path=None, joints=None, tool_mm=None, iso_path=None, nominal_spec=None,
          force=False, reader=None, model=None, say=None) -> str:
    """Read everything, check the output, build and write the report folder; returns report.html's path.
    ``model``: the calibrated model if already in memory; ``model_path`` is then its file, or None:
    the model is written into the report folder as model.toml."""
    from pathlib import Path

    from ..calibration import nominal_of
    from ..errors import InputError
    from ..fileio import toml_dumps
    from ..model import load_robot
    from ..preflight import check_output_folder, check_same_robot, claim_output_folder
    from . import write_report_folder

    inputs = [model_path, tracker_path, joints, iso_path]
    claim_output_folder(out, "report", None, inputs=inputs, force=force)
    model = model if model is not None else load_robot(model_path)
    if not (model.calibration or {}).get("method"):
        raise InputError("not a calibrated model (no [calibration] table): perigon report needs the output of "
                         "perigon calibrate", path=str(model_path))
    base = load_robot(nominal_spec) if nominal_spec else nominal_of(model, source=model_path)
    if nominal_spec:
        check_same_robot(model, model_path, base, nominal_spec)
    data = None
    if tracker_path is not None:
        from ..measurements import check_limits
        from ..trackerdata import read_tracker_data

        data = read_tracker_data(tracker_path, model.n_joints, joints=joints, **(reader or {}))
        check_limits(data.points.q, base, data.joints_source or str(tracker_path),
                     data.joint_rows if data.joints_source else data.points.rows)
    iso_doc = None
    if iso_path is not None:
        from ..iso9283 import evaluate, read_measured

        iso_doc = evaluate(read_measured(iso_path, model.n_joints, **{k: v for k, v in (reader or {}).items()
                                                                      if k in ("length_unit", "angle_unit",
                                                                               "joint_columns")}),
                           model=model, nominal=base, model_source=None if model_path is None else str(model_path))
    if say:
        say("writing the report")
    files = build(model, base, model_path=None if model_path is None else str(model_path), tracker=data,
                  tool_mm=tool_mm, inputs=[p for p in (tracker_path, joints, iso_path) if p], iso_doc=iso_doc)
    if model_path is None:
        files["model.toml"] = toml_dumps(model.to_toml_dict())
    check_output_folder(out, "report", files, inputs=inputs, force=force)
    write_report_folder(out, files)
    return str(Path(out) / "report.html")
