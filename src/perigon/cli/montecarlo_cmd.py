"""`perigon montecarlo`: the distribution of validation errors over many simulated sessions."""
from __future__ import annotations

import click

from ._links import urdf_link_options


@click.command(help="Repeat simulate -> calibrate -> validate over --trials seeds in a process pool (or on a Dask "
                    "cluster, --dask) and report, per method, the median and 95th percentile of the validation "
                    "error at held-out tracker points (mm), after fitting the base frame and the TCP (the figure "
                    "to read) and after fitting the base frame alone. Writes DIR/report.html (the HTML report, as perigon "
                    "demo writes), montecarlo.csv, montecarlo-summary.csv and montecarlo.png.")
@click.option("--trials", type=click.IntRange(1, 1_000_000), required=True, help="Number of trials (seeds).")
@click.option("--workers", type=click.IntRange(1, 256), default=None, help="Worker processes (default: CPU count).")
@click.option("--out", "out", default="perigon-montecarlo", show_default=True, type=click.Path(file_okay=False),
              help="Output folder.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the first trial (trial i uses seed + i).")
@click.option("--methods", default="pec,radius,tracker,combined", show_default=True,
              help="Methods to run, comma-separated.")
@click.option("--sets", type=click.IntRange(1, 1000), default=10, show_default=True, help="Sets per trial.")
@click.option("--tracker-points", type=click.IntRange(3, 10000), default=50, show_default=True,
              help="Tracker points per trial (validation; as many again for the tracker method).")
@click.option("--plan", "plan_path", type=click.Path(dir_okay=False), default=None, help="Pose plan TOML.")
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False), default=None, help="Rig TOML.")
@click.option("--force", is_flag=True, help="Write into --out even if it holds files and is not a montecarlo "
                                            "folder (files of the same names are replaced, others kept).")
@click.option("--errors", type=click.Choice(["paper-table1", "random", "none"]), default="paper-table1",
              show_default=True,
              help="True robot of each trial: paper-table1 (the paper's Table 1 errors, the same robot in every "
                   "trial), random (a new robot per trial from the random-robot distribution: every DH length "
                   "+-0.3 mm, every angle +-0.05 deg, uniform, drawn from the trial's seed), or none.")
@click.option("--dask", "dask_address", default=None, metavar="ADDRESS",
              help="Run the trials on an existing Dask cluster, given its scheduler address (e.g. "
                   "tcp://10.0.0.5:8786), instead of local worker processes. The workers need the same perigon "
                   "(pip install 'perigon[dask]'); the results are identical to the local pool's for the same seeds.")
@urdf_link_options
def montecarlo(trials, workers, out, seed, methods, sets, tracker_points, plan_path, rig_path, force, errors,
               dask_address) -> None:
    import os
    import sys
    import time
    from pathlib import Path

    from ..calibrate import METHODS
    from ..errors import InputError
    from ..montecarlo import DaskError, TrialSpec, figure, run, summary, summary_csv, to_csv
    from ..plan import load_plan
    from ..preflight import check_output_folder, claim_output_folder
    from ..rig import default_rig, load_rig
    from ..report import write_report_folder
    from ._common import format_table

    names = tuple(m.strip() for m in methods.split(",") if m.strip())
    bad = [m for m in names if m not in METHODS or m == "distance"]
    if not names or bad:
        raise InputError(f"--methods: unknown {', '.join(bad) or '(none given)'}; choose from pec, pec-paper, "
                         "radius, tracker, combined")
    for p in (plan_path, rig_path):
        if p and not Path(p).exists():
            raise InputError("file not found", path=p)
    # every input read here, before any worker starts; the trials carry the rig and plan, not files
    rig = load_rig(rig_path) if rig_path else default_rig()
    plan = load_plan(plan_path, n_placements=len(rig.placements)) if plan_path else None
    claim_output_folder(out, "montecarlo", None, inputs=[plan_path, rig_path], force=force)
    workers = workers or os.cpu_count() or 1
    specs = [TrialSpec(seed=seed + i, methods=names, sets=sets, tracker_points=tracker_points, errors=errors,
                       rig=rig, plan=plan) for i in range(trials)]
    where = f"Dask cluster {dask_address}" if dask_address else f"{workers} workers"
    t0 = time.perf_counter()
    with click.progressbar(length=trials, label=f"trials ({where})", file=sys.stderr,
                           show_eta=True) as bar:
        last = [0]

        def progress(done: int, total: int) -> None:
            bar.update(done - last[0])
            last[0] = done

        try:
            rows = run(specs, workers=workers, progress=progress, dask=dask_address, meanwhile=_warm_figures)
        except DaskError as exc:
            raise InputError(f"--dask: {exc}") from None
    elapsed = time.perf_counter() - t0
    summ = summary(rows, names)
    from ..report.montecarlo import build as build_report

    box = figure(rows, names)
    files = {"montecarlo.csv": to_csv(rows), "montecarlo-summary.csv": summary_csv(summ), "montecarlo.png": box,
             "report.html": build_report(rows, summ, names, errors=errors, trials=trials, seed=seed, sets=sets,
                                         tracker_points=tracker_points, box_png=box, elapsed_s=elapsed, where=where)}
    check_output_folder(out, "montecarlo", files, force=force)
    write_report_folder(out, files)
    table = [[e["method"], e["trials"], e["before_tool_mean_mm_median"], e["after_tool_mean_mm_median"],
              e["after_tool_mean_mm_p95"], e["after_tool_max_mm_median"], e["after_tool_max_mm_p95"],
              f"{e['reduction_tool_pct_median']:.1f}", e["after_mean_mm_median"]] for e in summ]
    click.echo(f"{trials} trials in {elapsed:.1f} s on {where} (true robot: {errors}); error at the held-out tracker "
               "points (mm) after fitting the base frame and the TCP, the figure to read (as perigon demo); "
               "last column: the base frame fitted alone")
    click.echo(format_table(["method", "trials", "before mean", "after mean (median)", "after mean (p95)",
                             "after max (median)", "after max (p95)", "reduction % (median)",
                             "after mean, base fit (median)"], table, floatfmt="{:.4f}"))
    click.echo(f"wrote {out}/report.html, montecarlo.csv, montecarlo-summary.csv, montecarlo.png")


def _warm_figures() -> None:
    """Import Matplotlib and draw one small figure (its fonts loaded), so that the figures after the
    trials do not wait for it: about half a second, spent while the workers run."""
    from ..report.figures import png, pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(1.0, 1.0))
    ax.set_title("warm-up")
    ax.set_yscale("log")
    ax.boxplot([[1.0, 2.0, 3.0]])
    png(fig)
