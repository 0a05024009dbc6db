"""Smoke tests of the benchmark suite: its code paths on a tiny problem, and its checks.

The benchmarks need the `bench` extra (casadi, do-mpc); without casadi the module is
skipped. Nothing here is timed: the claims are that every path solves the same QP, that
the agreement check can fail, and that the helpers reproduce what the library does.
"""

from __future__ import annotations

import sys
from pathlib import Path as _Path

import numpy as np
import pytest

pytest.importorskip("casadi", reason="casadi is not installed (the `bench` extra)")

# `benchmarks/` is not an installed package: make the checkout importable under bare `pytest`
_ROOT = str(_Path(__file__).resolve().parents[1])
if _ROOT not in sys.path:
    sys.path.insert(0, _ROOT)

from benchmarks.bench_accuracy import closed_loop_cost  # noqa: E402
from benchmarks.bench_step import ONE_QP, TOL_TIGHT, run_paths, summarise  # noqa: E402
from benchmarks.peers import (  # noqa: E402
    CasadiPeer,
    CvxpyRebuilt,
    DaqpFloor,
    LibraryPath,
    Path,
    SplitPath,
    asr_rk4_casadi,
    dompc_available,
)
from benchmarks.problems import (  # noqa: E402
    attach_references,
    di_scenario,
    paper_scenario,
    prime,
    record_instants,
)
from benchmarks.timing import markdown_table, round_robin  # noqa: E402
from vompc_edu.sim import Simulation  # noqa: E402

HORIZON = 6


@pytest.fixture(scope="module")
def recorded():
    """Scenario 2 at N = 6 as the peers state it (one QP), two instants, all three robots."""
    sim, instants = record_instants(paper_scenario(horizon=HORIZON, **ONE_QP), range(64, 66))
    attach_references(instants)
    return sim, instants


class _Wrong(Path):
    """A path whose answer is off by 1e-2 N: the agreement check must flag it."""

    name = "wrong on purpose"
    includes = "reference plus 1e-2"
    group = "peer"
    tolerance = TOL_TIGHT

    def step(self, instant):
        return instant.reference.u0 + 1e-2


def test_references_carry_a_kkt_certificate(recorded):
    _, instants = recorded
    assert all(inst.reference.certified for inst in instants)
    assert any(inst.reference.active_rows > 0 for inst in instants)


def test_primed_controller_rebuilds_the_recorded_stage(recorded):
    sim, instants = recorded
    path = LibraryPath("direct", "auto")
    path.setup(sim)
    for inst in instants:
        c = path.controllers[inst.robot]
        prime(c, inst)
        stage = c.build_stage(inst.x0, inst.t, inst.obstacles, inst.team)
        for name in ("A", "B", "c", "C", "e", "reference", "neighbour_targets", "G", "h"):
            np.testing.assert_array_equal(getattr(stage, name), getattr(inst.stage, name))


def test_casadi_linearisation_matches_the_model(recorded):
    sim, instants = recorded
    model = sim.model
    F, W, _ = asr_rk4_casadi(model, sim.settings.dt, model.substeps)
    Xg, Ug = instants[0].guess
    x_next, A, B = model.step_with_jacobians(Xg, Ug, sim.settings.dt)
    for k in range(Xg.shape[0]):
        xn, Ak, Bk = (np.asarray(v) for v in F(Xg[k], Ug[k]))
        np.testing.assert_allclose(xn.ravel(), x_next[k], atol=1e-12)
        np.testing.assert_allclose(Ak, A[k], atol=1e-10)
        np.testing.assert_allclose(Bk, B[k], atol=1e-10)
        w, J = (np.asarray(v) for v in W(Xg[k]))
        np.testing.assert_allclose(w.ravel(), model.world_velocity(Xg[k]), atol=1e-14)
        np.testing.assert_allclose(J, model.world_velocity_jacobian(Xg[k]), atol=1e-14)


@pytest.mark.slow
def test_every_path_solves_the_same_qp_and_the_check_can_fail(recorded):
    sim, instants = recorded
    paths = [
        LibraryPath("direct", "auto"),
        LibraryPath("direct", "piqp"),
        LibraryPath("cvxpy", "auto"),
        CvxpyRebuilt("clarabel"),
        CasadiPeer("piqp"),
        CasadiPeer("ipopt"),
        DaqpFloor(),
        DaqpFloor(all_slacks=True),
        SplitPath("direct", "auto"),
        _Wrong(),
    ]
    for p in paths:
        p.tolerance = TOL_TIGHT
    run = run_paths(paths, sim, instants, reps=1)
    summary = summarise(paths, run["timings"], instants)
    rows = summary["rows"]
    wrong = rows.pop(_Wrong.name)
    assert not wrong["agrees"]
    assert wrong["agreement"] == pytest.approx(1e-2, rel=1e-6)
    for name, r in rows.items():
        assert r["failures"] == 0, (name, r["errors"])
        assert r["agrees"], (name, r["agreement"])
    split = next(p for p in paths if isinstance(p, SplitPath))
    assert all(len(v) == len(instants) for v in split.pieces.values())
    assert summary["fastest"] in rows


def test_round_robin_times_every_path_on_every_instant(recorded):
    sim, instants = recorded
    paths = [LibraryPath("direct", "auto"), DaqpFloor()]
    for p in paths:
        p.setup(sim)
    paths[1].every = 2
    timings = round_robin(paths, instants, reps=2, warmup=0)
    assert np.all(np.isfinite(timings[paths[0].name].times))
    sampled = np.isfinite(timings[paths[1].name].times)
    assert sampled[:, ::2].all()
    assert not sampled[:, 1::2].any()


@pytest.mark.skipif(not dompc_available(), reason="do-mpc is not installed")
def test_dompc_matches_the_library_on_the_double_integrator():
    from benchmarks.peers import DoMPCPeer

    sim, instants = record_instants(di_scenario(horizon=HORIZON), range(12, 14))
    attach_references(instants)
    paths = [LibraryPath("direct", "auto"), DoMPCPeer()]
    run = run_paths(paths, sim, instants, reps=1)
    summary = summarise(paths, run["timings"], instants)
    for name, r in summary["rows"].items():
        assert r["agreement"] < 1e-4, name


def test_closed_loop_cost_matches_a_direct_sum():
    sc = paper_scenario(horizon=HORIZON)
    sim = Simulation(sc)
    for _ in range(3):
        sim.make_step()
    got = closed_loop_cost(sim.log, sc, sc.mpc)
    a = sim.log.arrays()
    w = sc.mpc.weights
    offsets = np.array([r.offset for r in sc.robots])
    total = 0.0
    for k in range(1, 4):
        for i in range(3):
            x = a["states"][k, i]
            p = x[:2]
            v = sim.model.world_velocity(x)
            total += w.position * np.sum((p - a["slots"][k, i]) ** 2)
            total += w.velocity * np.sum((v - sc.leader.velocity(a["times"][k])) ** 2)
            for j in sim.formation.neighbours(i):
                d = p - a["states"][k, j, :2] - (offsets[i] - offsets[j])
                total += w.formation * np.sum(d**2)
            total += w.regularisation * x[5] ** 2
            total += w.input * np.sum(a["inputs"][k - 1, i] ** 2)
    assert got["total"] == pytest.approx(total, rel=1e-12)


def test_markdown_table_aligns_columns():
    text = markdown_table(["a", "bb"], [[1, 22222], ["xyz", 3]])
    lines = text.splitlines()
    assert len({len(line) for line in lines}) == 1
    assert lines[1].startswith("|-")


def test_polish_kkt_finds_the_projection_onto_a_halfplane_and_box():
    from benchmarks.problems import polish_kkt
    from vompc_edu.qp import QuadraticProgram

    rng = np.random.default_rng(3)
    for _ in range(20):
        n = 4
        c = rng.normal(size=n) * 2
        a = rng.normal(size=n)
        b = float(rng.normal())
        # min 1/2 |z - c|^2  s.t.  a . z <= b: projection onto the half-space (no box)
        qp = QuadraticProgram(
            np.eye(n),
            -c,
            a[None],
            np.array([b]),
            None,
            None,
            np.full(n, -np.inf),
            np.full(n, np.inf),
        )
        want = c - max(0.0, a @ c - b) / (a @ a) * a
        got, ok = polish_kkt(qp, want + 1e-6 * rng.normal(size=n))
        assert ok
        np.testing.assert_allclose(got, want, atol=1e-12)
        # a box instead: the projection is the clip
        box = QuadraticProgram(np.eye(n), -c, None, None, None, None, -np.ones(n), np.ones(n))
        got, ok = polish_kkt(box, np.zeros(n))
        assert ok
        np.testing.assert_allclose(got, np.clip(c, -1, 1), atol=1e-12)
