"""Monte Carlo over seeds: simulate -> calibrate -> validate, repeated, in a process pool or on a
Dask cluster.

Each trial is a whole simulated session with its own seed (true world noise, table indexing errors,
tracker points, and with ``errors="random"`` the true robot itself), calibrated with every requested
method and validated on its held-out tracker points. Trials are independent and each is a pure
function of its spec, run with one BLAS thread wherever it runs, so the results are the same whatever
the number of workers or the backend; they are gathered and sorted by trial before anything is
written.
"""
from __future__ import annotations

import functools
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Iterable

import numpy as np

from . import blas

if TYPE_CHECKING:
    from .plan import Plan
    from .rig import Rig

#: seconds to wait for a Dask scheduler to answer
DASK_CONNECT_TIMEOUT_S = 10

#: per trial and method: "registered" figures (the base frame fitted), then "tool" figures (the base
#: frame and the TCP fitted: the figure to read, as in perigon demo), all at held-out tracker points
METRICS = ("before_mean_mm", "after_mean_mm", "after_max_mm", "reduction_pct",
           "before_tool_mean_mm", "after_tool_mean_mm", "after_tool_max_mm", "reduction_tool_pct")




@dataclass(frozen=True)
class TrialSpec:
    """One trial. The rig and plan travel as objects (``rig``, ``plan``), so that a trial runs
    where the files are not, such as on a Dask worker; ``rig_path``/``plan_path`` are read by
    the trial itself when no object is given."""

    seed: int
    methods: tuple[str, ...]
    sets: int
    tracker_points: int
    plan_path: str | None = None
    rig_path: str | None = None
    robot: str = "er3b-c30"
    errors: str = "paper-table1"
    rig: "Rig | None" = None
    plan: "Plan | None" = None


@blas.one_thread
def run_trial(spec: TrialSpec) -> list[dict]:
    """One trial: rows (one per method) of registered validation figures."""
    from .calibrate import Session, calibrate
    from .experiments import PSD_ONLY
    from .plan import load_plan
    from .rig import default_rig, load_rig
    from .sim.run import simulate
    from .validate import model_errors, stats

    nominal = _nominal(spec.robot)
    rig = spec.rig or (load_rig(spec.rig_path) if spec.rig_path else default_rig())
    plan = spec.plan or (load_plan(spec.plan_path, n_placements=len(rig.placements)) if spec.plan_path else None)
    sim = simulate(nominal, rig, errors=spec.errors, sets=spec.sets, seed=spec.seed,
                   tracker_points=spec.tracker_points, plan=plan)
    psd = Session.from_simulation(sim, tracker=False, nominal_id=spec.robot)
    full = Session.from_simulation(sim, nominal_id=spec.robot)
    # the nominal model's errors are the same for every method: computed once
    nom, _ = model_errors(nominal, sim.tracker)
    before, before_t = stats(nom["registered"]), stats(nom["registered_tool"])
    rows = []
    for m in spec.methods:
        cal = calibrate(psd if m in PSD_ONLY else full, m, summary=False)
        # the calibrated model with its own reflector estimate where it has one (a tracker method)
        err, _ = model_errors(cal.model, sim.tracker, cal.extra.get("tracker_tool_mm") or (0.0, 0.0, 0.0))
        after, after_t = stats(err["registered"]), stats(err["registered_tool"])
        rows.append({"seed": spec.seed, "method": m, "before_mean_mm": before.mean_mm,
                     "after_mean_mm": after.mean_mm, "after_max_mm": after.max_mm,
                     "reduction_pct": 100.0 * (1.0 - after.mean_mm / before.mean_mm),
                     "converged": bool(cal.solution.converged),
                     "before_tool_mean_mm": before_t.mean_mm, "after_tool_mean_mm": after_t.mean_mm,
                     "after_tool_max_mm": after_t.max_mm,
                     "reduction_tool_pct": 100.0 * (1.0 - after_t.mean_mm / before_t.mean_mm)})
    return rows


@functools.lru_cache(maxsize=4)
def _nominal(robot: str):
    """The nominal robot of a trial, read once per process: every trial then predicts and checks
    with the same model object, whose per-model constants and caches it keeps."""
    from .model import load_robot

    return load_robot(robot)


def _init_worker() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)      # the parent handles Ctrl-C and stops the pool


def run(specs: list[TrialSpec], *, workers: int = 1, progress: Callable[[int, int], None] | None = None,
        dask: str | None = None, meanwhile: Callable[[], None] | None = None) -> list[dict]:
    """Run every trial; rows sorted by (seed, method order).

    ``dask``: the address of a running Dask scheduler (e.g. ``tcp://10.0.0.5:8786``): the trials
    run on its workers (which need the same perigon installed) instead of ``workers`` local
    processes. The rows are the same either way. ``meanwhile``: work of this process that needs no
    result (the command imports Matplotlib for its figures), run in a thread while the worker
    processes run the trials, done when this returns; where the trials run here, it is not run.
    """
    if dask is not None:
        out = _run_dask(specs, dask, progress)
    elif workers <= 1:
        out = []
        for spec in specs:
            out.append(run_trial(spec))
            if progress:
                progress(len(out), len(specs))
    else:
        out = _run_pool(specs, workers, progress, meanwhile)
    return [r for rows in out for r in rows]


def _run_chunk(specs: list[TrialSpec]) -> list[list[dict]]:
    return [run_trial(spec) for spec in specs]


def _run_pool(specs: list[TrialSpec], workers: int, progress, meanwhile=None) -> list[list[dict]]:
    """Trials in a process pool, in chunks, gathered in trial order.

    Futures are submitted here rather than through ``pool.map``, whose generator cancels the queued
    futures when an interrupt leaves the loop; the pool's manager thread then fails to mark those
    cancelled futures broken once the workers are stopped (CPython 3.11 prints an InvalidStateError
    traceback from that thread). On any exit the workers are terminated, then the pool is joined.
    ``meanwhile`` (see `run`) starts once every future is submitted: the pool has started all its
    workers by then, so no worker is forked while the thread runs; a failure in it is left to the
    caller's own use of what it prepares."""
    import multiprocessing
    import threading

    out: list[list[dict]] = []
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_init_worker)
    side = None
    try:
        # small chunks: the last ones keep every worker busy to the end (a chunk costs ~1 ms to hand over)
        size = max(1, min(4, len(specs) // (8 * workers)))
        futures = [pool.submit(_run_chunk, specs[i:i + size]) for i in range(0, len(specs), size)]
        if meanwhile is not None:
            side = threading.Thread(target=_quietly, args=(meanwhile,), daemon=True)
            side.start()
        for fut in futures:
            out.extend(fut.result())
            if progress:
                progress(len(out), len(specs))
        if side is not None:
            side.join()
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=False)
        for child in multiprocessing.active_children():
            child.terminate()
        pool.shutdown(wait=True)
        raise
    pool.shutdown(wait=True)
    return out


def _quietly(fn: Callable[[], None]) -> None:
    """fn(), its failure ignored: it only prepares what the caller does again (and reports) itself."""
    try:
        fn()
    except Exception:          # noqa: BLE001 - the caller does the same work again and reports it
        pass


def _perigon_version() -> str:
    from . import __version__

    return __version__


class DaskError(RuntimeError):
    """The Dask cluster cannot run the trials (not reachable, or without the same perigon)."""


def _run_dask(specs: list[TrialSpec], address: str, progress) -> list[list[dict]]:
    """Trials as Dask tasks on an existing cluster, gathered in trial order."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise DaskError("--dask needs the 'distributed' package: pip install 'perigon[dask]'") from None
    try:
        client = Client(address, timeout=DASK_CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise DaskError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    with client:
        mine = _perigon_version()
        try:
            theirs = client.run(_perigon_version)
        except Exception as exc:                                 # e.g. perigon not installed there
            raise DaskError(f"the Dask workers at {address} cannot run perigon: {type(exc).__name__}: {exc}") from None
        if not theirs:
            raise DaskError(f"the Dask scheduler at {address} has no workers")
        other = {w: v for w, v in theirs.items() if v != mine}
        if other:
            raise DaskError(f"the Dask workers run another perigon ({sorted(set(other.values()))}; this is {mine}): "
                            "results would not be comparable")
        futures = client.map(run_trial, specs, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        out: list[list[dict]] = [None] * len(specs)  # type: ignore[list-item]
        try:
            for done, fut in enumerate(as_completed(futures, loop=client.loop), start=1):
                out[index[fut.key]] = fut.result()
                if progress:
                    progress(done, len(specs))
        except BaseException:
            client.cancel(futures)
            raise
    return out


def summary(rows: Iterable[dict], methods: tuple[str, ...]) -> list[dict]:
    """Median and 95th percentile of each metric per method."""
    rows = list(rows)
    out = []
    for m in methods:
        sel = [r for r in rows if r["method"] == m]
        entry = {"method": m, "trials": len(sel), "converged": sum(r["converged"] for r in sel)}
        for key in (k for k in METRICS if all(k in r for r in sel)):
            vals = np.array([r[key] for r in sel])
            entry[f"{key}_median"] = float(np.median(vals))
            entry[f"{key}_p95"] = float(np.percentile(vals, 95))
        out.append(entry)
    return out


def to_csv(rows: list[dict]) -> str:
    lines = ["trial_seed,method,before_mean_mm,after_mean_mm,after_max_mm,reduction_pct,converged,"
             "before_tool_mean_mm,after_tool_mean_mm,after_tool_max_mm,reduction_tool_pct"]
    for r in rows:
        lines.append(f"{r['seed']},{r['method']},{r['before_mean_mm']:.6f},{r['after_mean_mm']:.6f},"
                     f"{r['after_max_mm']:.6f},{r['reduction_pct']:.4f},{int(r['converged'])},"
                     f"{r['before_tool_mean_mm']:.6f},{r['after_tool_mean_mm']:.6f},{r['after_tool_max_mm']:.6f},"
                     f"{r['reduction_tool_pct']:.4f}")
    return "\n".join(lines) + "\n"


def summary_csv(summ: list[dict]) -> str:
    keys = ["method", "trials", "converged"] + [f"{k}_{s}" for k in METRICS for s in ("median", "p95")]
    lines = [",".join(keys)]
    for e in summ:
        lines.append(",".join(str(e[k]) if isinstance(e[k], (int, str)) else f"{e[k]:.6f}" for k in keys))
    return "\n".join(lines) + "\n"


def figure(rows: list[dict], methods: tuple[str, ...]) -> bytes:
    """Distribution of the mean validation error per method after the base and TCP fit (box plot, log axis)."""
    from .report.figures import COLORS, png, pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    data = [[r["after_tool_mean_mm"] for r in rows if r["method"] == m] for m in methods]
    before = [r["before_tool_mean_mm"] for r in rows if r["method"] == methods[0]]
    bp = ax.boxplot([before] + data, whis=(5, 95), showfliers=True, patch_artist=True)
    ax.set_xticks(range(1, len(methods) + 2))
    ax.set_xticklabels(["before"] + list(methods))
    for patch, name in zip(bp["boxes"], ["nominal"] + list(methods)):
        patch.set_facecolor(COLORS.get(name, "#cccccc"))
        patch.set_alpha(0.6)
    ax.set_yscale("log")
    ax.set_ylabel("mean error, base and TCP fitted (mm)")
    n = len(before)
    ax.set_title(f"Validation error over {n} Monte Carlo trials (box 25-75 %, whiskers 5-95 %)", fontsize=10)
    fig.tight_layout()
    return png(fig)
