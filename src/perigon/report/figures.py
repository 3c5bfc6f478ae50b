"""Figures of the report (Matplotlib, Agg backend), each returned as PNG bytes.

Every figure has axis labels with units and a legend; sizes are chosen so that labels do not
overlap at the report's width.
"""
from __future__ import annotations

import io
import math

import numpy as np

from ..model import RobotModel
from ..rig import STATIONS, beam_lines

COLORS = {"nominal": "#888888", "pec": "#1f77b4", "radius": "#ff7f0e", "tracker": "#2ca02c",
          "combined": "#d62728", "pec-paper": "#9467bd", "distance": "#8c564b", "combined-planned": "#17becf"}


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 9, "axes.grid": True, "grid.alpha": 0.3, "figure.dpi": 110})
    return plt


def png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight", metadata={"Software": None})
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


def point_errors(results: dict, frame: str = "registered") -> bytes:
    """Per-point position error before and after calibration, one panel per method (paper Fig. 6)."""
    plt = pyplot()
    n = len(results)
    fig, axes = plt.subplots(n, 1, figsize=(8.0, 2.1 * n + 0.6), sharex=True, squeeze=False)
    for ax, (name, res) in zip(axes[:, 0], results.items()):
        e = res.validation.errors[frame]
        idx = np.arange(1, e["nominal"].size + 1)
        ax.plot(idx, e["nominal"], "o-", ms=3, lw=1, color=COLORS["nominal"], label="before (nominal model)")
        ax.plot(idx, e["calibrated"], "s-", ms=3, lw=1, color=COLORS.get(name, "k"), label=f"after ({name})")
        ax.set_ylabel("error (mm)")
        ax.set_title(f"{name}: mean {e['nominal'].mean():.3f} -> {e['calibrated'].mean():.3f} mm", fontsize=9)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("validation point")
    fig.suptitle(f"Flange position error at the laser-tracker points ({frame})", fontsize=10)
    fig.tight_layout()
    return png(fig)


def cumulative_point_errors(results: dict, frame: str = "registered_tool") -> bytes:
    """Share of the validation points at or below each error, before and after every method
    (``frame``: "registered_tool", after base and TCP fit; "registered": base fit only); log axis."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8.0, 4.6))
    first = next(iter(results.values())).validation.errors[frame]["nominal"]
    curves = [("before (nominal model)", first, COLORS["nominal"], "--")]
    curves += [(f"after {name}", res.validation.errors[frame]["calibrated"], COLORS.get(name, "k"), "-")
               for name, res in results.items()]
    for label, e, color, ls in curves:
        e = np.sort(np.asarray(e, dtype=float))
        frac = 100.0 * np.arange(1, e.size + 1) / e.size
        ax.step(e, frac, where="post", color=color, ls=ls, lw=1.6,
                label=f"{label}: mean {e.mean():.3f}, max {e[-1]:.3f} mm")
    ax.set_xscale("log")
    ax.set_xlabel("position error (mm, log scale)")
    ax.set_ylabel("validation points at or below (%)")
    ax.set_ylim(0, 101)
    what = "after base and TCP fit" if frame == "registered_tool" else "after base fit"
    ax.set_title(f"Position error at the held-out laser-tracker points, {what}", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
    fig.tight_layout()
    return png(fig)


def parameter_errors(preset: dict[str, float], results: dict, names: list[str]) -> bytes:
    """Identified parameter errors (+- 1 std) against the preset (true) errors (paper Table 1 / Fig. 5)."""
    plt = pyplot()
    lengths = [n for n in names if RobotModel.is_length(n)]
    angles = [n for n in names if n not in lengths]
    fig, axes = plt.subplots(2, 1, figsize=(9.0, 6.2))
    methods = list(results)
    width = 0.8 / max(len(methods), 1)
    for ax, group, unit in ((axes[0], lengths, "mm"), (axes[1], angles, "deg")):
        x = np.arange(len(group))
        ax.scatter(x, [preset.get(n, 0.0) for n in group], marker="_", s=300, color="k", zorder=5,
                   label="preset (true) error")
        for i, m in enumerate(methods):
            rows = {r["name"]: r for r in results[m].calibration.robot_rows()}
            vals, errs, xs, hollow = [], [], [], []
            for j, n in enumerate(group):
                r = rows.get(n)
                if r is None:
                    continue
                pos = x[j] - 0.4 + width * (i + 0.5)
                if r["status"] != "unidentifiable":
                    xs.append(pos)
                    vals.append(r["delta"])
                    errs.append(r["std"] or 0.0)
                else:
                    hollow.append(pos)
            ax.errorbar(xs, vals, yerr=errs, fmt="o", ms=4, capsize=2, color=COLORS.get(m, "k"),
                        label=f"{m} identified (+-1 std)")
            if hollow:
                ax.scatter(hollow, np.zeros(len(hollow)), marker="x", s=14, color=COLORS.get(m, "k"), alpha=0.5,
                           label=f"{m}: not identifiable (at its prior: nominal)")
        ax.set_xticks(x)
        ax.set_xticklabels(group, rotation=0)
        ax.set_ylabel(f"parameter error ({unit})")
        ax.axhline(0.0, color="k", lw=0.5)
    axes[0].legend(fontsize=7, ncol=2, loc="best")
    axes[0].set_title("Identified vs preset parameter errors (lengths)", fontsize=10)
    axes[1].set_title("Identified vs preset parameter errors (angles)", fontsize=10)
    fig.tight_layout()
    return png(fig)


def singular_values(results: dict, threshold: float) -> bytes:
    """Singular values of the scaled, whitened identification Jacobian: what was identifiable."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    for m, res in results.items():
        sel = res.calibration.selection
        if sel is None or sel.singular_values.size == 0:
            continue
        sv = np.maximum(sel.singular_values, 1e-12)
        ax.semilogy(np.arange(1, sv.size + 1), sv, "o-", ms=3, color=COLORS.get(m, "k"), label=m)
    ax.axhline(threshold, color="k", ls="--", lw=1, label=f"threshold ({threshold:g} noise sigma)")
    ax.set_xlabel("singular value index")
    ax.set_ylabel("signal of a typical error (noise sigma)")
    ax.set_title("Singular values of the scaled identification Jacobian (candidate parameters)", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return png(fig)


def rig_sketch(sim, rig, max_beams: int = 100) -> bytes:
    """3-D sketch: robot base and arm, rotary table, PSD stations, beams of the recorded poses."""
    plt = pyplot()
    fig = plt.figure(figsize=(7.0, 5.6))
    ax = fig.add_subplot(projection="3d")
    nominal = sim.nominal
    meas = sim.measurements
    # the arm at the first recorded pose, as a polyline through the joint origins
    from ..kinematics import chain_frames

    frames = chain_frames(nominal.convention, nominal.params, meas.q[:1])
    pts = frames[:, :, 3, 0]
    ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], "-o", color="#444444", ms=3, lw=2, label="robot (first pose)")
    ax.scatter([0], [0], [0], marker="^", s=60, color="k", label="robot base")
    for i, pl in enumerate(rig.placements):
        t = np.linspace(0, 2 * math.pi, 90)
        circle = pl.center + rig.radius_mm * 1.25 * (np.cos(t)[:, None] * pl.e1 + np.sin(t)[:, None] * pl.e2)
        ax.plot(circle[:, 0], circle[:, 1], circle[:, 2], color="#8c564b", lw=1,
                label="rotary table" if i == 0 else None)
        st = np.array([rig.station_point(i, k) for k in STATIONS])
        ax.scatter(st[:, 0], st[:, 1], st[:, 2], color="#d62728", s=18, label="PSD stations O, A-D" if i == 0 else None)
        for k, p in zip(STATIONS, st):
            ax.text(p[0], p[1], p[2] + 8, k, fontsize=7)
    flange = nominal.fk(meas.q[:max_beams])
    origin, direction = beam_lines(flange, rig.laser_offset_mm, rig.laser_tilt)
    centers = np.array([pl.center for pl in rig.placements])[meas.placement[:max_beams]]
    axes_ = np.array([pl.axis for pl in rig.placements])[meas.placement[:max_beams]]
    t = np.einsum("ij,ij->i", centers - origin, axes_) / np.einsum("ij,ij->i", direction, axes_)
    end = origin + t[:, None] * direction
    for k in range(origin.shape[0]):
        ax.plot([origin[k, 0], end[k, 0]], [origin[k, 1], end[k, 1]], [origin[k, 2], end[k, 2]],
                color="#2ca02c", lw=0.5, alpha=0.6, label="laser beams (recorded poses)" if k == 0 else None)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title("The rig in the robot base frame", fontsize=10)
    every = np.concatenate((pts, end, origin, np.zeros((1, 3))))
    lo, hi = every.min(axis=0) - 30.0, every.max(axis=0) + 30.0
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return png(fig)


def comparison_bars(rows: list[dict], paper: dict | None = None, title: str = "") -> bytes:
    """Mean and max error before/after per method, optionally beside the paper's numbers (Fig. 7)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    labels = ["before"] + [r["method"] for r in rows]
    means = [rows[0]["before"]["mean_mm"]] + [r["after"]["mean_mm"] for r in rows]
    maxes = [rows[0]["before"]["max_mm"]] + [r["after"]["max_mm"] for r in rows]
    x = np.arange(len(labels))
    ax.bar(x - 0.2, means, 0.4, label="perigon mean", color="#1f77b4")
    ax.bar(x + 0.2, maxes, 0.4, label="perigon max", color="#aec7e8")
    if paper:
        for i, lab in enumerate(labels):
            if lab in paper:
                pm, px = paper[lab]
                ax.scatter([i - 0.2], [pm], marker="D", color="k", zorder=5, label="paper mean" if i == 0 else None)
                ax.scatter([i + 0.2], [px], marker="v", color="k", zorder=5, label="paper max" if i == 0 else None)
    ax.set_xticks(x)
    ax.set_xticklabels(labels)
    ax.set_ylabel("position error (mm)")
    ax.set_title(title or "Position error before and after calibration", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return png(fig)
