"""Figures of the calibration report (`perigon report`), each returned as PNG bytes.

Every figure has axis labels with units and a legend; error plots are sorted (cumulative
distributions), never lines through points in file order.
"""
from __future__ import annotations

import numpy as np

from .figures import COLORS
from .figures import png as _png
from .figures import pyplot as _plt

BEFORE, AFTER = COLORS["nominal"], "#1f77b4"


def residual_histograms(summaries: list[dict]) -> bytes:
    """One panel per measurement model: histogram of the identification residuals before and after."""
    plt = _plt()
    n = max(len(summaries), 1)
    fig, axes = plt.subplots(n, 1, figsize=(8.0, 2.4 * n + 0.6), squeeze=False)
    for ax, s in zip(axes[:, 0], summaries):
        edges = np.asarray(s["edges"], dtype=float)
        width = np.diff(edges)
        ax.bar(edges[:-1], s["before_counts"], width=width, align="edge", color=BEFORE, alpha=0.5,
               label=f"before (nominal model): RMS {s['before_rms']:.4g} {s['unit']}")
        ax.bar(edges[:-1], s["after_counts"], width=width, align="edge", color=AFTER, alpha=0.6,
               label=f"after calibration: RMS {s['after_rms']:.4g} {s['unit']}")
        ax.set_xlabel(f"{s['constraint']} residual ({s['unit']}): {s['what']}")
        ax.set_ylabel("count")
        ax.legend(fontsize=8)
    if not summaries:
        axes[0, 0].text(0.5, 0.5, "no identification residuals recorded in this model", ha="center", va="center")
        axes[0, 0].set_axis_off()
    fig.suptitle("Identification residuals (the calibration data)", fontsize=10)
    fig.tight_layout()
    return _png(fig)


def cumulative_errors(series: dict[str, np.ndarray], xlabel: str, title: str) -> bytes:
    """Cumulative distribution (fraction of points at or below an error) of each named error array."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    styles = {0: (BEFORE, "--"), 1: (AFTER, "-"), 2: ("#d62728", ":"), 3: ("#2ca02c", "-.")}
    for i, (label, e) in enumerate(series.items()):
        e = np.sort(np.asarray(e, dtype=float))
        if e.size == 0:
            continue
        frac = np.arange(1, e.size + 1) / e.size
        color, ls = styles.get(i, ("k", "-"))
        rms = float(np.sqrt(np.mean(e ** 2)))
        ax.step(e, frac * 100.0, where="post", color=color, ls=ls, lw=1.6,
                label=f"{label}: RMS {rms:.3f}, 95 % {np.percentile(e, 95):.3f}, max {e[-1]:.3f}")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("points at or below (%)")
    ax.set_ylim(0, 101)
    ax.set_xlim(left=0)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return _png(fig)


def percentile_curves(summaries: list[dict]) -> bytes:
    """Cumulative distribution of |identification residual| before and after, from the recorded
    percentiles (when no held-out points are given)."""
    plt = _plt()
    n = max(len(summaries), 1)
    fig, axes = plt.subplots(n, 1, figsize=(7.5, 2.6 * n + 0.6), squeeze=False)
    pct = np.linspace(0.0, 100.0, 101)
    for ax, s in zip(axes[:, 0], summaries):
        ax.plot(s["before_percentiles"], pct, "--", color=BEFORE, lw=1.6, label="before (nominal model)")
        ax.plot(s["after_percentiles"], pct, "-", color=AFTER, lw=1.6, label="after calibration")
        ax.set_xlabel(f"|{s['constraint']} residual| ({s['unit']})")
        ax.set_ylabel("rows at or below (%)")
        ax.set_ylim(0, 101)
        ax.legend(fontsize=8, loc="lower right")
    fig.suptitle("Before and after: the calibration data (sorted, cumulative)", fontsize=10)
    fig.tight_layout()
    return _png(fig)


def error_map(xyz: np.ndarray, errors: np.ndarray, title: str, label: str) -> bytes:
    """Three projections (x-y, x-z, y-z) of points coloured by their error."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(11.0, 4.0), constrained_layout=True)
    order = np.argsort(errors)                      # the largest errors drawn last, on top
    p, e = xyz[order], errors[order]
    vmax = float(np.percentile(e, 99)) if e.size else 1.0
    for ax, (i, j, a, b) in zip(axes, ((0, 1, "x", "y"), (0, 2, "x", "z"), (1, 2, "y", "z"))):
        sc = ax.scatter(p[:, i], p[:, j], c=e, s=14, cmap="viridis", vmin=0.0, vmax=max(vmax, 1e-9))
        ax.set_xlabel(f"{a} (mm)")
        ax.set_ylabel(f"{b} (mm)")
        ax.set_aspect("equal", adjustable="datalim")
    cb = fig.colorbar(sc, ax=axes, shrink=0.85)
    cb.set_label(label)
    fig.suptitle(title, fontsize=10)
    return _png(fig)


def held_out_bars(rows: list[tuple[str, float, float]]) -> bytes:
    """RMS error of the nominal and the calibrated model per validation frame (held-out points)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 3.4))
    x = np.arange(len(rows))
    nom = [r[1] for r in rows]
    cal = [r[2] for r in rows]
    ax.bar(x - 0.2, nom, 0.4, color=BEFORE, label="nominal model")
    ax.bar(x + 0.2, cal, 0.4, color=AFTER, label="calibrated model")
    for xi, v in zip(x, cal):
        ax.text(xi + 0.2, v, f"{v:.3f}", ha="center", va="bottom", fontsize=8)
    for xi, v in zip(x, nom):
        ax.text(xi - 0.2, v, f"{v:.3f}", ha="center", va="bottom", fontsize=8)
    ax.set_xticks(x)
    ax.set_xticklabels([r[0] for r in rows])
    ax.set_ylabel("RMS position error (mm)")
    ax.set_title("Held-out tracker points: the three figures", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _png(fig)


def montecarlo_cumulative(rows: list[dict], methods: tuple[str, ...]) -> bytes:
    """Cumulative distribution over trials of the mean validation error after the base and TCP fit
    (the figure to read, as the box plot beside it), before and per method."""
    series = {"before (nominal)": np.array([r["before_tool_mean_mm"] for r in rows if r["method"] == methods[0]])}
    for m in methods:
        series[m] = np.array([r["after_tool_mean_mm"] for r in rows if r["method"] == m])
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    for label, e in series.items():
        e = np.sort(e)
        if not e.size:
            continue
        color = COLORS.get(label, COLORS["nominal"] if label.startswith("before") else "k")
        ax.step(e, np.arange(1, e.size + 1) / e.size * 100.0, where="post", lw=1.6, color=color,
                ls="--" if label.startswith("before") else "-", label=f"{label}: median {np.median(e):.3f} mm")
    ax.set_xscale("log")
    ax.set_xlabel("mean validation error of a trial after base and TCP fit (mm, log scale)")
    ax.set_ylabel("trials at or below (%)")
    ax.set_ylim(0, 101)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("Monte Carlo: distribution over trials", fontsize=10)
    fig.tight_layout()
    return _png(fig)
