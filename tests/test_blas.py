"""Tests of perigon.blas: one BLAS thread around a call, the caller's setting restored after it."""
from __future__ import annotations

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from perigon import blas


def blas_threads() -> list[int]:
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


@pytest.fixture
def two_threads():
    if not blas_threads():
        pytest.skip("no BLAS library that threadpoolctl can control")
    with threadpool_limits(2, user_api="blas"):
        yield


def test_one_thread_inside_and_restored_after(two_threads):
    seen = []

    @blas.one_thread
    def work(a):
        seen.extend(blas_threads())
        return a @ a

    a = np.eye(3)
    np.testing.assert_array_equal(work(a), a)
    assert seen and set(seen) == {1}
    assert set(blas_threads()) == {2}
    assert work.__name__ == "work"


def test_limit_is_restored_when_the_call_raises(two_threads):
    @blas.one_thread
    def fails():
        raise ValueError("boom")

    with pytest.raises(ValueError, match="boom"):
        fails()
    assert set(blas_threads()) == {2}


def test_identify_solve_runs_on_one_thread(two_threads, monkeypatch):
    """identify.solve is what users wait for in calibrate: it runs with one BLAS thread."""
    from perigon import identify
    from perigon.calibrate import Session, build_constraints
    from perigon.model import load_robot
    from perigon.sim.run import simulate
    from perigon.rig import default_rig

    nominal = load_robot("er3b-c30")
    sim = simulate(nominal, default_rig(), sets=2, seed=0, tracker_points=20)
    ses = Session(nominal=nominal, nominal_id="er3b-c30", tracker=sim.tracker_calibration)
    cons = build_constraints("tracker", ses)
    problem = identify.Problem(nominal, cons, identify.default_candidates(nominal))
    sel = identify.select_parameters(problem)
    seen = []
    evaluate = identify.Problem.evaluate

    def spy(self, *args, **kwargs):
        seen.extend(blas_threads())
        return evaluate(self, *args, **kwargs)

    monkeypatch.setattr(identify.Problem, "evaluate", spy)
    sol = identify.solve(problem, sel.kept)
    assert sol.converged and seen and set(seen) == {1}
    assert set(blas_threads()) == {2}
