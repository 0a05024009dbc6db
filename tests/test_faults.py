"""Solver faults injected into closed-loop runs: the fallback chain engages, the run goes on,
and the log and the metrics count every fallback by kind.

A fault-injecting unit (`FaultyUnit`, DAQP underneath) raises, returns nothing, returns NaN,
returns an infeasible point, reports the QP infeasible, or sleeps past its time limit, on
the calls a schedule selects. The oracles are the schedule itself (which step failed how),
the fault-free run (a fallback solver solves the same QP), the braking law of the model
(kinetic energy never rises), and the previous plan (a shifted plan replays its inputs).

The time-limit tests run on a fake clock, so they check the budget arithmetic exactly and
assert no wall time: every solver call takes the fake time the test gives it.
"""

from __future__ import annotations

import io
import math
import time
import types

import numpy as np
import pytest

from vompc_edu import mpc
from vompc_edu.backends import (
    DaqpDirect,
    OsqpDirect,
    PiqpDirect,
    base,
    cvxpy_unit,
    make_solver,
    piqp,
)
from vompc_edu.metrics import compute_metrics
from vompc_edu.scenario import load_scenario
from vompc_edu.sim import SimLog, Simulation

HEAD_ON = load_scenario("head_on")
STEPS = 8


class FaultyUnit(DaqpDirect):
    """DAQP on the condensed form, failing in the way `fault` names on the calls `fails`
    selects (by call index)."""

    name = "faulty"

    def __init__(self, structure, time_limit=None, fault="raise", fails=lambda call: True):
        super().__init__(structure, time_limit)
        self.fault = fault
        self.fails = fails
        self.calls = 0

    def _solve_qp(self, qp):
        call = self.calls
        self.calls += 1
        fault = self.fault(call) if callable(self.fault) else self.fault
        if fault == "ok" or not self.fails(call):
            return super()._solve_qp(qp)
        if fault == "raise":
            raise RuntimeError("injected fault")
        if fault == "none":
            return None, "solved", 1
        if fault == "nan":
            return np.full(qp.n, np.nan), "solved", 1
        if fault == "infeasible_status":
            return None, "infeasible", 1
        z, status, iterations = super()._solve_qp(qp)
        if fault == "infeasible_point":
            z = z.copy()
            z[qp.layout["u"]] = 10.0 * qp.ub[qp.layout["u"]]  # far outside the input bounds
            return z, status, iterations
        if fault == "overrun":
            left = self.remaining()
            time.sleep((left if left and left > 0 else 0.0) + 1e-3)  # past the limit, surely
            return z, status, iterations
        raise AssertionError(fault)


STATUS = {
    "raise": "error: RuntimeError: injected fault",
    "none": "no_solution",
    "nan": "non_finite_output",
    "infeasible_point": "infeasible_point",
    "infeasible_status": "infeasible",
}
KIND = {k: v.split(":")[0] for k, v in STATUS.items()}


def faulty_simulation(scenario=HEAD_ON, fault="raise", fails=lambda call: True, **settings):
    """A simulation whose robots' chosen solver is a `FaultyUnit`."""
    changes = {"solver": "daqp", "max_iterations": 1, **settings}  # one QP: one fallback chain
    sim = Simulation(scenario, settings=scenario.mpc.with_changes(**changes))
    for c in sim.controllers:
        c.solver = FaultyUnit(c.structure, c.settings.time_limit, fault, fails)
    return sim


def column(log, key, robot=0):
    return [str(v) for v in log.arrays()[key][:, robot]]


def attempts(log, step, robot=0):
    import json

    return [tuple(a) for a in json.loads(log.arrays()["attempts"][step, robot])]


@pytest.fixture(scope="module")
def clean_log():
    return faulty_simulation(fault="ok").run(STEPS * HEAD_ON.mpc.dt)


# ------------------------------------------------------------ faults, fallback solvers


@pytest.mark.parametrize("fault", sorted(STATUS))
def test_each_fault_falls_back_to_another_solver_and_the_run_goes_on(fault, clean_log):
    log = faulty_simulation(fault=fault).run(STEPS * HEAD_ON.mpc.dt)
    assert log.n_steps == STEPS
    assert column(log, "status") == [STATUS[fault]] * STEPS
    assert column(log, "fallback") == ["backend"] * STEPS
    assert column(log, "solver") == ["piqp"] * STEPS
    assert attempts(log, 0) == [("direct", "faulty", STATUS[fault]), ("direct", "piqp", "solved")]
    m = compute_metrics(log)
    assert m.fallback_counts == {"none": 0, "backend": STEPS, "shifted_plan": 0, "brake": 0}
    assert m.status_counts == {STATUS[fault]: STEPS}
    assert m.attempt_failures == {f"faulty: {KIND[fault]}": STEPS}
    # PIQP solves the same QPs as DAQP (within its 1e-5 N tolerance on recorded QPs), so
    # the closed loop is the fault-free one
    a = log.arrays()
    assert np.allclose(a["inputs"], clean_log.arrays()["inputs"], atol=1e-4)
    assert np.all(np.isfinite(a["states"]))


def test_a_schedule_of_faults_is_counted_by_kind(clean_log):
    kinds = ["ok", "raise", "nan", "ok", "none", "infeasible_point", "infeasible_status"]
    steps = 2 * len(kinds)
    log = faulty_simulation(fault=lambda call: kinds[call % len(kinds)]).run(steps * HEAD_ON.mpc.dt)
    schedule = [kinds[k % len(kinds)] for k in range(steps)]
    expected_status = ["solved" if k == "ok" else STATUS[k] for k in schedule]
    assert column(log, "status") == expected_status
    assert column(log, "fallback") == ["none" if k == "ok" else "backend" for k in schedule]
    m = compute_metrics(log)
    faults = [k for k in schedule if k != "ok"]
    assert m.fallback_counts["none"] == schedule.count("ok")
    assert m.fallback_counts["backend"] == len(faults)
    assert m.fallbacks == len(faults)
    assert m.status_counts == {s: expected_status.count(s) for s in set(expected_status)}
    assert m.attempt_failures == {f"faulty: {KIND[k]}": faults.count(k) for k in set(faults)}


# ------------------------------------------------- every solver failing: plan, braking


def failing_fallbacks(monkeypatch):
    def fail(self, qp):
        raise RuntimeError("fallback down too")

    monkeypatch.setattr(PiqpDirect, "_solve_qp", fail)
    monkeypatch.setattr(OsqpDirect, "_solve_qp", fail)


def test_with_every_solver_down_from_the_start_the_robot_brakes_every_step(monkeypatch):
    failing_fallbacks(monkeypatch)
    sim = faulty_simulation(fault="raise")
    model = sim.model
    states = [sim.states[0].copy()]
    for _ in range(STEPS):
        res = sim.make_step()[0]
        # braking is re-evaluated at the measured state every step
        assert res.fallback == "brake"
        assert np.allclose(res.input, model.brake_input(states[-1]))
        states.append(sim.states[0].copy())
    energy = model.kinetic_energy(np.array(states))
    assert energy[0] > 0  # head_on starts at 0.2 m/s
    assert np.all(np.diff(energy) <= 1e-12)  # the braking law: kinetic energy never rises
    assert compute_metrics(sim.log).fallback_counts["brake"] == STEPS
    assert attempts(sim.log, 0) == [
        ("direct", "faulty", "error: RuntimeError: injected fault"),
        ("direct", "piqp", "error: RuntimeError: fallback down too"),
        ("direct", "osqp", "error: RuntimeError: fallback down too"),
    ]


def test_a_solved_plan_stands_in_for_n_minus_1_failed_steps_then_the_robot_brakes():
    horizon = 5
    sim = faulty_simulation(
        fault="raise", fails=lambda call: call > 0, horizon=horizon, fallback_solvers=()
    )
    first = sim.make_step()[0]
    assert first.fallback == "none"
    kinds, inputs = [], []
    for _ in range(horizon + 2):
        res = sim.make_step()[0]
        kinds.append(res.fallback)
        inputs.append(res.input)
    assert kinds == ["shifted_plan"] * (horizon - 1) + ["brake"] * 3
    # the shifted plan replays the solved inputs 1..N-1 in order
    assert np.allclose(inputs[: horizon - 1], first.inputs[1:])


def test_the_solver_recovers_after_a_burst_of_faults():
    log = faulty_simulation(fault="raise", fails=lambda call: 2 <= call < 5).run(
        STEPS * HEAD_ON.mpc.dt
    )
    assert column(log, "fallback") == ["none"] * 2 + ["backend"] * 3 + ["none"] * (STEPS - 5)


# --------------------------------------------------------------- time limit, real clock


def test_a_solver_past_its_time_limit_is_not_waited_for_again(monkeypatch):
    """The unit sleeps past the step's budget: it reports time_limit, and no fallback
    solver starts (nothing is left of the budget), so the step takes the shifted plan."""
    calls = {"piqp": 0, "osqp": 0}
    for unit, name in ((PiqpDirect, "piqp"), (OsqpDirect, "osqp")):
        original = unit._solve_qp

        def counted(self, qp, original=original, name=name):
            calls[name] += 1
            return original(self, qp)

        monkeypatch.setattr(unit, "_solve_qp", counted)
    limit = 0.05
    sim = faulty_simulation(fault="overrun", fails=lambda call: call > 0, time_limit=limit)
    log = sim.run(STEPS * HEAD_ON.mpc.dt)
    assert column(log, "status") == ["solved"] + ["time_limit"] * (STEPS - 1)
    assert column(log, "fallback") == ["none"] + ["shifted_plan"] * (STEPS - 1)
    assert attempts(log, 1) == [
        ("direct", "faulty", "time_limit"),
        ("direct", "piqp", "time_limit"),
        ("direct", "osqp", "time_limit"),
    ]
    assert calls == {"piqp": 0, "osqp": 0}
    assert compute_metrics(log).attempt_failures == {
        "faulty: time_limit": STEPS - 1,
        "osqp: time_limit": STEPS - 1,
        "piqp: time_limit": STEPS - 1,
    }


def test_a_limit_no_solve_can_meet_gives_braking_every_step_and_a_finite_run():
    """1 us is less than one linearisation takes: every solve reports time_limit at once."""
    sc = load_scenario("paper_formation")
    log = Simulation(sc, settings=sc.mpc.with_changes(time_limit=1e-6)).run(4.0)
    m = compute_metrics(log)
    n = len(sc.robots)
    assert m.status_counts == {"time_limit": 8 * n}
    assert m.fallback_counts["brake"] == 8 * n
    assert np.all(np.isfinite(log.arrays()["states"]))


def test_under_a_time_limit_a_step_is_solved_exactly_when_its_input_is_the_solvers():
    """Whatever the machine's speed, status and fallback kind agree on every robot-step."""
    sc = load_scenario("paper_obstacles")
    log = Simulation(sc, settings=sc.mpc.with_changes(time_limit=3e-3)).run(10.0)
    a = log.arrays()
    solved = a["status"] == "solved"
    assert np.array_equal(solved, a["fallback"] == "none")
    m = compute_metrics(log)
    assert sum(m.fallback_counts.values()) == a["status"].size
    assert np.all(np.isfinite(a["states"]))
    print(f"\ntime limit 3 ms: fallbacks {m.fallback_counts}")


# ------------------------------------------------------------ time limit, fake clock


class FakeClock:
    """`perf_counter` that moves only when a test says so."""

    def __init__(self) -> None:
        self.now = 100.0

    def perf_counter(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds


@pytest.fixture
def clock(monkeypatch):
    fake = FakeClock()
    module = types.SimpleNamespace(perf_counter=fake.perf_counter, sleep=fake.advance)
    for timed in (base, piqp, cvxpy_unit):  # every backend module that reads the clock
        monkeypatch.setattr(timed, "time", module)
    monkeypatch.setattr(mpc, "time", module)
    return fake


class TimedUnit(DaqpDirect):
    """DAQP that takes `cost(call, budget)` fake seconds per call and records its budgets.

    The fake times are dyadic fractions of a second, so the budget arithmetic is exact.
    DAQP itself runs without a (real) time limit here.
    """

    name = "timed"

    def __init__(self, structure, time_limit, clock, cost, result="solve"):
        super().__init__(structure, time_limit)
        self.clock, self.cost, self.result = clock, cost, result
        self.budgets: list[float | None] = []

    def _options(self):
        return {}

    def _solve_qp(self, qp):
        left = self.remaining()
        self.budgets.append(left)
        z, status, its = super()._solve_qp(qp)
        self.clock.advance(self.cost(len(self.budgets) - 1, left))
        if self.result == "fail":
            return None, "max_iter", its
        return z, status, its


def timed_controller(clock, limit, primary_cost, fallback_cost, primary="solve", **changes):
    sim = Simulation(
        HEAD_ON, settings=HEAD_ON.mpc.with_changes(solver="daqp", time_limit=limit, **changes)
    )
    c = sim.controllers[0]
    c.solver = TimedUnit(c.structure, limit, clock, primary_cost, primary)
    units = [TimedUnit(c.structure, limit, clock, fallback_cost, "fail") for _ in range(2)]
    c._fallback_units = lambda: units
    return sim, c, units


LIMIT = 2.0**-6
"""15.625 ms: a dyadic limit, so fake-clock sums are exact."""


def test_fallback_solvers_share_what_the_chosen_one_left_of_the_budget(clock):
    sim, c, units = timed_controller(
        clock, LIMIT, lambda k, b: 0.75 * LIMIT, fallback_cost=lambda k, b: b, primary="fail"
    )
    start = clock.now
    res = c.make_step(sim.states[0], 0.0, sim.obstacles)
    # the chosen solver took three quarters of the budget; the first fallback got the
    # quarter left and ran to its end, so the second got nothing and was not run
    assert c.solver.budgets == [LIMIT]
    assert units[0].budgets == [0.25 * LIMIT]
    assert units[1].budgets == []
    assert [a[2] for a in res.attempts] == ["max_iter", "max_iter", "time_limit"]
    assert res.fallback == "brake"
    assert clock.now - start == LIMIT  # not 3 x the limit


def test_every_solver_running_to_its_limit_still_ends_the_step_within_the_limit(clock):
    sim, c, units = timed_controller(
        clock, LIMIT, lambda k, b: b, fallback_cost=lambda k, b: b, primary="fail"
    )
    start = clock.now
    res = c.make_step(sim.states[0], 0.0, sim.obstacles)
    assert clock.now - start == LIMIT
    assert [u.budgets for u in units] == [[], []]
    assert res.fallback == "brake"


def test_iterations_stop_when_the_budget_is_spent_and_keep_the_last_plan(clock):
    sim, c, _units = timed_controller(
        clock,
        LIMIT,
        lambda k, b: 0.375 * LIMIT,
        fallback_cost=lambda k, b: 0.0,
        max_iterations=5,
        iteration_tol=1e-30,
    )
    res = c.make_step(sim.states[0], 0.0, sim.obstacles)
    # 3/8 and 6/8 of the limit: solved; the third ends at 9/8, past it: time_limit, its
    # point discarded, the second iteration's plan kept; no fourth iteration
    assert [a[2] for a in res.attempts[:3]] == ["solved", "solved", "time_limit"]
    assert res.iterations == 3
    assert res.fallback == "none"
    assert c.solver.budgets == [LIMIT, 0.625 * LIMIT, 0.25 * LIMIT]


def test_daqp_gets_what_remains_as_its_own_time_limit(clock):
    sim = Simulation(HEAD_ON, settings=HEAD_ON.mpc.with_changes(solver="daqp"))
    c = sim.controllers[0]
    stage = c.build_stage(sim.states[0], 0.0, sim.obstacles)
    unit = make_solver("direct", "daqp", c.structure)
    # this stage's unconstrained optimum holds every row: DAQP would not be called at all
    unit._unconstrained = lambda *args: None
    assert unit.solve(stage, budget=0.5).found  # the fake clock stands still meanwhile
    assert unit._model.settings["time_limit"] == pytest.approx(0.5)
    assert unit.solve(stage, budget=0.25).found  # the persistent model, updated
    assert unit._model.settings["time_limit"] == pytest.approx(0.25)
    assert unit.solve(stage).found  # no limit again: DAQP's own "none"
    assert unit._model.settings["time_limit"] == DaqpDirect.no_limit
    assert unit.solve(stage, budget=-1.0).status == "time_limit"


def test_daqp_on_the_full_condensed_qp_gets_the_limit_too(clock, monkeypatch):
    import daqp

    seen = []
    original = daqp.solve

    def spy(*args, **kwargs):
        seen.append(kwargs.get("time_limit"))
        clock.advance(0.1)
        return original(*args, **kwargs)

    monkeypatch.setattr(daqp, "solve", spy)
    settings = HEAD_ON.mpc.with_changes(solver="daqp", slack_per_row=False)
    sim = Simulation(HEAD_ON, settings=settings)
    c = sim.controllers[0]
    stage = c.build_stage(sim.states[0], 0.0, sim.obstacles)
    unit = make_solver("direct", "daqp", c.structure, time_limit=0.25)
    sol = unit.solve(stage)
    assert seen == [pytest.approx(0.25)]
    assert sol.found  # 0.1 s of the 0.25 s used
    seen.clear()
    assert unit.solve(stage, budget=-1.0).status == "time_limit"
    assert seen == []  # nothing left: DAQP is not called


def test_osqp_gets_what_remains_as_its_own_time_limit(clock):
    sim = Simulation(HEAD_ON, settings=HEAD_ON.mpc.with_changes(solver="osqp"))
    c = sim.controllers[0]
    stage = c.build_stage(sim.states[0], 0.0, sim.obstacles)
    unit = make_solver("direct", "osqp", c.structure)
    unit.solve(stage, budget=0.5)  # set-up with a limit
    assert unit._solver.settings.time_limit == pytest.approx(0.5)
    unit.solve(stage, budget=0.25)  # updated in place
    assert unit._solver.settings.time_limit == pytest.approx(0.25)
    unit.solve(stage)  # no limit again: OSQP's own "none"
    assert unit._solver.settings.time_limit == OsqpDirect.no_limit


def test_piqp_caps_its_iterations_by_their_measured_cost(clock):
    sim = Simulation(HEAD_ON, settings=HEAD_ON.mpc.with_changes(solver="piqp"))
    c = sim.controllers[0]
    stage = c.build_stage(sim.states[0], 0.0, sim.obstacles)
    unit = make_solver("direct", "piqp", c.structure)
    free = unit.solve(stage)  # no limit: PIQP's own iteration limit
    assert free.found
    needed = free.iterations
    assert needed > 3
    unit.per_iteration = 1e-3  # as if measured: 1 ms per iteration
    capped = unit.solve(stage, budget=2.5e-3)
    assert unit._solver.settings.max_iter == 2
    assert capped.status == "time_limit"
    assert capped.iterations == 2
    unit.per_iteration = 1e-3
    assert unit.solve(stage, budget=0.5e-3).status == "time_limit"  # not one iteration fits
    unit.per_iteration = 1e-3
    enough = unit.solve(stage, budget=(needed + 5) * 1e-3)
    assert enough.found
    assert np.allclose(enough.U, free.U, atol=1e-8)


# ----------------------------------------------------------------------- nothing lost


def test_a_faulty_run_saves_and_loads_with_every_record(monkeypatch):
    failing_fallbacks(monkeypatch)
    kinds = ["ok", "raise", "raise", "nan", "ok"]
    sim = faulty_simulation(fault=lambda call: kinds[call % len(kinds)])
    log = sim.run(10 * HEAD_ON.mpc.dt)
    assert log.n_steps == 10
    assert log.arrays()["states"].shape[0] == 11
    buffer = io.BytesIO()
    log.save(buffer)
    buffer.seek(0)
    loaded = SimLog.load(buffer)
    for key in ("status", "fallback", "solver", "attempts", "inputs", "states"):
        assert np.array_equal(loaded.arrays()[key], log.arrays()[key]), key
    assert compute_metrics(loaded).to_dict() == compute_metrics(log).to_dict()
    assert compute_metrics(loaded).fallback_counts == {
        "none": 4,
        "backend": 0,
        "shifted_plan": 6,
        "brake": 0,
    }


def test_a_log_saved_before_attempts_were_recorded_still_loads(tmp_path):
    log = faulty_simulation(fault="ok").run(2.0)
    arrays = dict(log.arrays())
    del arrays["attempts"]
    import json

    arrays["meta_json"] = np.asarray(json.dumps(log.meta))
    path = tmp_path / "old.npz"
    np.savez_compressed(path, **arrays)
    loaded = SimLog.load(path)
    assert loaded.n_steps == 4
    assert compute_metrics(loaded).attempt_failures == {}
    assert math.isfinite(compute_metrics(loaded).mean_tracking_error[0])
