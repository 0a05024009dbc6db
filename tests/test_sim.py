"""The closed loop: mechanics of `Simulation` and `SimLog`, golden runs, every packaged
scenario, the baselines on the same scenarios, and the same run on every backend.

Closed-loop runs are expensive (0.2-12 s each), so every (scenario, controller, backend)
run happens once per test session: the first worker to need it runs it and saves its
`SimLog`, the others load it (a file lock makes pytest-xdist workers share). Metrics of
the baselines and the per-backend solve times are written as JSON next to the runs
(`<pytest basetemp>/closed_loop/`) and printed.

Golden data: `tests/golden/paper_formation.json` and `paper_obstacles.json`, written by
`scripts/make_golden.py` together with the spread of every metric under 1e-9..1e-6 m
perturbations of the initial state. The closed loop of `paper_obstacles` amplifies such
perturbations (chiefly through the reciprocal robot-robot rows while the robots cross in
the transient), so path-dependent metrics are compared within tolerances that cover twice
that spread, and the tracking error time series tightly only where it is reproducible.
"""

from __future__ import annotations

import contextlib
import fcntl
import io
import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

from vompc_edu.backends import DaqpDirect, PiqpDirect, available_solvers
from vompc_edu.metrics import compute_metrics
from vompc_edu.mpc import Obstacles
from vompc_edu.scenario import list_scenarios, load_scenario
from vompc_edu.sim import SAMPLES_PER_PERIOD, SimLog, Simulation

GOLDEN = Path(__file__).parent / "golden"
SCENARIOS = [name for name, _ in list_scenarios()]
SLOW_SCENARIOS = {"crowd", "six_robots", "swarm"}
"""Over 5 s per run with the default path (8 obstacles; 6 robots)."""
TIMING_KEYS = ("solve_time_median", "solve_time_p90", "solve_time_max", "build_time_median")


# ------------------------------------------------------------------ shared runs


@pytest.fixture(scope="session")
def run_dir(tmp_path_factory) -> Path:
    base = tmp_path_factory.getbasetemp()
    # Under xdist every worker has its own basetemp inside the session's directory.
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    path = root / "closed_loop"
    path.mkdir(exist_ok=True)
    return path


@contextlib.contextmanager
def _locked(path: Path):
    with open(path, "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


@pytest.fixture(scope="session")
def closed_loop(run_dir):
    """`get(scenario, controller="vompc", backend=None, solver=None) -> (log, seconds)`."""

    def get(scenario: str, controller: str = "vompc", backend=None, solver=None):
        key = f"{scenario}-{controller}-{backend or 'default'}-{solver or 'default'}"
        path = run_dir / f"{key}.npz"
        with _locked(run_dir / f"{key}.lock"):
            if not path.exists():
                sc = load_scenario(scenario)
                settings = sc.mpc
                if backend is not None:
                    settings = settings.with_changes(backend=backend, solver=solver or "auto")
                start = time.perf_counter()
                log = Simulation(sc, controller, settings).run()
                seconds = time.perf_counter() - start
                tmp = path.with_suffix(".tmp.npz")
                log.save(tmp)
                tmp.replace(path)
                (run_dir / f"{key}.json").write_text(json.dumps({"seconds": seconds}))
        seconds = json.loads((run_dir / f"{key}.json").read_text())["seconds"]
        return SimLog.load(path), seconds

    return get


def summary(metrics) -> dict:
    data = metrics.to_dict()
    peak = float(metrics.tracking_error.max())
    last = metrics.tracking_error[int(0.9 * metrics.times.size) :]
    data["peak_tracking_error"] = peak
    data["last_10_percent_tracking_error"] = float(last.max())
    data["team_mean_tracking_error"] = float(np.mean(metrics.mean_tracking_error))
    return data


def min_clearance(metrics) -> float:
    obstacle = (
        float(np.min(metrics.min_obstacle_clearance))
        if metrics.min_obstacle_clearance.size
        else np.inf
    )
    return min(obstacle, metrics.min_robot_clearance)


# -------------------------------------------------------------------- mechanics


@pytest.fixture
def formation():
    return load_scenario("paper_formation")


def test_solve_does_not_advance_the_simulation(formation):
    sim = Simulation(formation)
    before = sim.states.copy()
    results = sim.solve()
    assert len(results) == sim.n_robots
    assert sim.t == 0.0
    assert sim.log.n_steps == 0
    assert np.array_equal(sim.states, before)


def test_make_step_applies_the_inputs_to_the_true_dynamics(formation):
    sim = Simulation(formation)
    results = sim.solve()
    x = sim.states.copy()
    obstacles_before = sim.obstacles
    returned = sim.make_step(results)
    assert returned is results
    inputs = np.stack([r.input for r in results])
    h = sim.dt / SAMPLES_PER_PERIOD
    samples = []
    for _ in range(SAMPLES_PER_PERIOD):
        x = sim.model.step(x, inputs, h, sim.integration_substeps)
        samples.append(sim.model.position(x))
    assert np.allclose(sim.states, x, atol=1e-14)
    assert sim.t == pytest.approx(sim.dt)
    a = sim.log.arrays()
    assert np.allclose(a["sample_positions"][1:], np.stack(samples), atol=1e-14)
    assert np.allclose(a["sample_times"], np.arange(SAMPLES_PER_PERIOD + 1) * h)
    assert np.array_equal(a["inputs"][0], inputs)
    assert np.array_equal(a["states"][1], sim.states)
    assert len(sim.obstacles) == len(obstacles_before) == 0


def test_obstacles_move_at_constant_velocity():
    sim = Simulation(load_scenario("paper_obstacles"))
    p0, v = sim.obstacles.positions.copy(), sim.obstacles.velocities.copy()
    for _ in range(3):
        sim.make_step()
    assert np.allclose(sim.obstacles.positions, p0 + 3 * sim.dt * v)
    assert np.allclose(sim.log.arrays()["obstacle_positions"][3], p0 + 3 * sim.dt * v)


def test_team_plan_is_the_previous_plan_shifted(formation):
    sim = Simulation(formation)
    N, dt = sim.settings.horizon, sim.dt
    plan0 = sim.team_plan()
    p_now = sim.model.position(sim.states)
    v_now = sim.model.world_velocity(sim.states)
    steps = np.arange(N + 1) * dt
    assert np.allclose(plan0.positions, p_now[:, None] + steps[None, :, None] * v_now[:, None])
    results = sim.make_step()
    plan = sim.team_plan()
    for i, res in enumerate(results):
        p = sim.model.position(res.states)
        v = sim.model.world_velocity(res.states)
        assert np.allclose(plan.positions[i, 0], sim.model.position(sim.states[i]))
        assert np.allclose(plan.positions[i, 1:N], p[2:])
        assert np.allclose(plan.velocities[i, 1:N], v[2:])
        assert np.allclose(plan.positions[i, N], p[N] + dt * v[N])
    assert np.array_equal(plan.radii, [r.radius for r in formation.robots])


def test_runs_are_deterministic_and_reset_restarts(formation):
    sim = Simulation(formation)
    first = sim.run(3.0)
    a = {k: v.copy() for k, v in first.arrays().items()}
    sim.reset()
    assert sim.t == 0.0
    assert sim.log.n_steps == 0
    assert np.array_equal(sim.states, formation.initial_states(sim.model))
    b = sim.run(3.0).arrays()
    for key in a:
        if key in ("solve_time", "build_time"):
            continue
        assert np.array_equal(a[key], b[key]), key


def test_added_obstacles_grow_the_slots_and_are_padded_in_the_log(formation):
    sim = Simulation(formation)
    sim.make_step()
    sim.make_step()
    slots_before = sim.controllers[0].structure.slots
    obstacles = Obstacles([[2.0, 2.5], [0.0, 6.0]], [[-0.2, 0.0], [0.0, -0.2]], [0.35, 0.35])
    sim.set_obstacles(obstacles)
    results = sim.make_step()
    assert sim.controllers[0].structure.slots == slots_before + 2
    assert results[0].halfplanes.sources[:2] == (("obstacle", 0), ("obstacle", 1))
    a = sim.log.arrays()
    assert a["obstacle_positions"].shape == (4, 2, 2)
    assert np.all(np.isnan(a["obstacle_positions"][:2]))
    assert np.allclose(a["obstacle_positions"][2], obstacles.positions)
    assert a["halfplane_normals"].shape[:3] == (3, 3, sim.settings.horizon)
    m = compute_metrics(sim.log)
    assert m.min_obstacle_distance.shape == (3, 2)
    assert np.all(np.isfinite(m.min_obstacle_distance))


def test_halfplane_log_has_the_documented_layout():
    """`SimLog`: `halfplane_normals (K, n, N, M, 2)`, `halfplane_offsets (K, n, N, M)`."""
    sim = Simulation(load_scenario("paper_obstacles"))
    steps = [sim.make_step() for _ in range(2)]
    a = sim.log.arrays()
    n, N = sim.n_robots, sim.settings.horizon
    M = steps[0][0].halfplanes.normals.shape[1]
    assert a["halfplane_normals"].shape == (2, n, N, M, 2)
    assert a["halfplane_offsets"].shape == (2, n, N, M)
    for k, results in enumerate(steps):
        for i, res in enumerate(results):
            assert np.array_equal(a["halfplane_normals"][k, i], res.halfplanes.normals)
            assert np.array_equal(a["halfplane_offsets"][k, i], res.halfplanes.offsets)


def test_log_survives_a_horizon_change(formation):
    """The viewer changes settings mid-run; the log must still form arrays and metrics."""
    sim = Simulation(formation)
    sim.make_step()
    sim.set_settings(sim.settings.with_changes(horizon=10))
    results = sim.make_step()
    assert results[0].states.shape[0] == 11
    a = sim.log.arrays()
    assert a["predictions"].shape[:2] == (2, 3)
    assert compute_metrics(sim.log).collisions >= 0


def test_a_period_change_keeps_time_consistent(formation):
    sim = Simulation(formation)
    sim.make_step()
    sim.set_settings(sim.settings.with_changes(dt=0.25))
    sim.make_step()
    sim.make_step()
    assert sim.t == pytest.approx(1.0)
    assert np.allclose(sim.log.arrays()["times"], [0.0, 0.5, 0.75, 1.0])
    m = compute_metrics(sim.log)
    assert m.sample_times[-1] == pytest.approx(1.0)
    assert np.all(np.diff(m.sample_times) > 0)


@pytest.mark.parametrize(
    ("call", "word"),
    [
        (lambda sc: Simulation(sc, "pid"), "controller"),
        (lambda sc: Simulation(sc).run(-1.0), "duration"),
        (lambda sc: Simulation(sc).run(float("nan")), "duration"),
        (lambda sc: Simulation(sc).set_settings({"horizon": 3}), "settings"),
        (lambda sc: Simulation(sc).set_obstacles(None), "obstacles"),
        (lambda sc: Simulation(sc, integration_substeps=0), "integration_substeps"),
    ],
    ids=["controller", "negative_duration", "nan_duration", "settings", "obstacles", "substeps"],
)
def test_bad_arguments_raise_value_error_naming_them(formation, call, word):
    with pytest.raises(ValueError, match=word):
        call(formation)


def test_simlog_save_load_round_trip(tmp_path):
    sim = Simulation(load_scenario("paper_obstacles"))
    log = sim.run(2.0)
    buffer = io.BytesIO()
    log.save(buffer)
    buffer.seek(0)
    loaded = SimLog.load(buffer)
    log.save(tmp_path / "log.npz")
    from_file = SimLog.load(tmp_path / "log.npz")
    original = log.arrays()
    for other in (loaded, from_file):
        assert other.meta == log.meta
        assert other.n_steps == log.n_steps
        back = other.arrays()
        assert set(back) == set(original)
        for key, value in original.items():
            assert back[key].dtype.kind == value.dtype.kind, key
            assert np.array_equal(back[key], value, equal_nan=value.dtype.kind == "f"), key
    assert compute_metrics(loaded).to_dict() == compute_metrics(log).to_dict()


def test_simlog_truncate_keeps_the_first_steps():
    sim = Simulation(load_scenario("paper_obstacles"))
    log = sim.run(3.0)
    full = {k: v.copy() for k, v in log.arrays().items()}
    log.truncate(2)
    a = log.arrays()
    assert log.n_steps == 2
    assert a["inputs"].shape[0] == 2
    assert a["times"].shape[0] == 3
    assert a["sample_times"].shape[0] == 2 * SAMPLES_PER_PERIOD + 1
    assert np.array_equal(a["states"], full["states"][:3])
    assert np.array_equal(a["sample_positions"], full["sample_positions"][: a["sample_times"].size])


# -------------------------------------------------------------------- fallbacks


def test_the_run_goes_on_through_failures_and_metrics_count_fallbacks(formation, monkeypatch):
    settings = formation.mpc.with_changes(solver="daqp", fallback_solvers=("piqp",))
    sim = Simulation(formation, "vompc", settings)
    dt = sim.dt
    now = {}
    # (robot, step): which solvers fail. Robot 0 at step 0 falls back to PIQP; robot 2 at
    # step 0 has no plan yet and brakes; robot 1 at step 2 replays its shifted plan.
    failing = {(0, 0): {"daqp"}, (2, 0): {"daqp", "piqp"}, (1, 2): {"daqp", "piqp"}}

    def scripted(original):
        def solve_qp(self, qp):
            if self.name in failing.get(now["key"], ()):
                return None, "max_iter", 1
            return original(self, qp)

        return solve_qp

    monkeypatch.setattr(DaqpDirect, "_solve_qp", scripted(DaqpDirect._solve_qp))
    monkeypatch.setattr(PiqpDirect, "_solve_qp", scripted(PiqpDirect._solve_qp))
    for i, controller in enumerate(sim.controllers):
        make_step = controller.make_step

        def tagged(x0, t, obstacles=None, team=None, i=i, make_step=make_step):
            now["key"] = (i, round(t / dt))
            return make_step(x0, t, obstacles, team)

        controller.make_step = tagged
    log = sim.run(3.0)
    a = log.arrays()
    assert a["fallback"][0].tolist() == ["backend", "none", "brake"]
    assert a["fallback"][2].tolist() == ["none", "shifted_plan", "none"]
    assert a["status"][0].tolist() == ["max_iter", "solved", "max_iter"]
    assert a["solver"][0].tolist() == ["piqp", "daqp", ""]
    m = compute_metrics(log)
    n = 6 * sim.n_robots
    assert m.fallback_counts == {"none": n - 3, "backend": 1, "shifted_plan": 1, "brake": 1}
    assert m.fallbacks == 3
    assert m.status_counts == {"solved": n - 3, "max_iter": 3}
    assert np.all(np.isfinite(a["states"]))
    assert set(a["fallback"][3:].reshape(-1)) == {"none"}


# ----------------------------------------------------------------- golden runs

GOLDEN_COMPARED = (
    "mean_tracking_error",  # [m]
    "min_obstacle_clearance",  # [m]
    "min_robot_clearance",  # [m]
    "min_robot_distance",  # [m]
    "final_tracking_error",  # [m]
    "final_formation_error",  # [m]
    "max_abs_input",  # [N]
    "slack_total",  # [m/s]
    "slack_max",  # [m/s]
    "steps_with_slack",
)
"""Path-dependent metrics compared with a tolerance derived from the recorded spread."""
GOLDEN_MARGIN = 10.0
"""Tolerance / spread: the spread is the largest change seen under 1e-9..1e-6 m
perturbations of one robot's initial x (`sensitivity` in the golden files); ten times it
lets rounding-sized changes pass, a change of behaviour moves these by far more."""
GOLDEN_FLOOR = {"steps_with_slack": 1.0}
"""The smallest tolerance of a metric (default `GOLDEN_FLOOR_DEFAULT`): a count moves by
whole steps, a length by rounding in the solver (1e-9 m and below)."""
GOLDEN_FLOOR_DEFAULT = 1e-6


def golden_tolerances(name: str, keys=GOLDEN_COMPARED) -> dict[str, float]:
    """`GOLDEN_MARGIN` x the recorded spread of each metric, at least its floor."""
    spread = load_golden(name)["sensitivity"]["spread"]
    return {
        key: max(GOLDEN_MARGIN * spread[key], GOLDEN_FLOOR.get(key, GOLDEN_FLOOR_DEFAULT))
        for key in keys
        if key in spread
    }


GOLDEN_EXACT = (
    "controller",
    "scenario",
    "duration",
    "input_bound",
    "collisions",
    "obstacle_collisions",
    "robot_collisions",
    "collision_samples",
    "status_counts",
    "fallback_counts",
    "fallbacks",
)
SERIES_TOL = 1e-4
"""[m] on the tracking error series where the perturbation spread is below half of it."""
EARLY_WINDOW = 4.0
"""[s] the first seconds, before perturbations have grown."""
LATE_WINDOW = 10.0
"""[s] the last seconds, after every robot has settled on its slot."""


def load_golden(name: str) -> dict:
    return json.loads((GOLDEN / f"{name}.json").read_text())


def series_windows(golden: dict):
    times = np.asarray(golden["tracking_error_series"]["times"])
    duration = golden["duration"]
    return (times <= EARLY_WINDOW) | (times >= duration - LATE_WINDOW)


@pytest.mark.parametrize("name", ["paper_formation", "paper_obstacles"])
def test_golden_tolerances_cover_the_recorded_sensitivity(name):
    golden = load_golden(name)
    spread = golden["sensitivity"]["spread"]
    tolerances = golden_tolerances(name)
    assert set(tolerances) >= set(GOLDEN_COMPARED) - {"min_obstacle_clearance"}
    for key, tol in tolerances.items():
        assert tol >= 2 * spread[key], (key, tol, spread[key])
    for key in GOLDEN_EXACT:
        assert spread.get(key, 0.0) == 0.0, key
    series_spread = np.asarray(golden["sensitivity"]["tracking_error_series_spread"])
    assert np.all(series_spread[series_windows(golden)] <= SERIES_TOL / 2)


def compare_with_golden(name: str, metrics, *, tolerances=None, series_tol=SERIES_TOL):
    golden = load_golden(name)
    data = metrics.to_dict()
    for key in TIMING_KEYS:
        data.pop(key)
    problems = []
    for key in GOLDEN_EXACT:
        if data[key] != golden[key]:
            problems.append(f"{key}: {data[key]} != golden {golden[key]}")
    for key, tol in (tolerances or golden_tolerances(name)).items():
        got, ref = np.asarray(data[key], dtype=float), np.asarray(golden[key], dtype=float)
        diff = float(np.max(np.abs(got - ref)))
        if not diff <= tol:
            problems.append(f"{key}: {got} vs golden {ref} (|diff| {diff:.3g} > {tol})")
    times = np.asarray(golden["tracking_error_series"]["times"])
    ref_series = np.asarray(golden["tracking_error_series"]["values"])
    index = np.searchsorted(metrics.times, times - 1e-9)
    assert np.allclose(metrics.times[index], times)
    window = series_windows(golden)
    diff = np.abs(metrics.tracking_error[index] - ref_series)[window]
    if diff.max() > series_tol:
        problems.append(f"tracking error series off by {diff.max():.3g} m > {series_tol}")
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("name", ["paper_formation", "paper_obstacles"])
def test_golden_run_matches_the_stored_metrics(closed_loop, name):
    log, _ = closed_loop(name)
    compare_with_golden(name, compute_metrics(log))


# ------------------------------------------------------------- every scenario


def scenario_params():
    for name in SCENARIOS:
        marks = [pytest.mark.slow] if name in SLOW_SCENARIOS else []
        yield pytest.param(name, marks=marks, id=name)


FINAL_FRACTION = 0.05
"""The final tracking error is below this fraction of the run's peak (measured: <= 0.3 %)."""


@pytest.mark.parametrize("name", list(scenario_params()))
def test_packaged_scenario_is_collision_free_within_bounds_and_converges(closed_loop, name):
    log, _ = closed_loop(name)
    m = compute_metrics(log)
    assert m.collisions == 0, summary(m)
    assert m.collision_samples == 0
    bound = np.asarray(log.meta["input_bound"])
    inputs = log.arrays()["inputs"]
    assert np.all(np.abs(inputs) <= bound + 1e-9)
    # The tracking error shrinks once the encounters are over.
    assert np.max(m.final_tracking_error) < FINAL_FRACTION * np.max(m.tracking_error)
    if m.obstacle_distance.shape[2]:
        near = np.flatnonzero(m.obstacle_distance.min(axis=(1, 2)) < 1.5)
        encounters = (m.times >= m.sample_times[near[0]]) & (m.times <= m.sample_times[near[-1]])
        peak = float(m.tracking_error[encounters].max())
        assert np.max(m.final_tracking_error) < FINAL_FRACTION * peak
    # The default path solves every QP of the packaged scenarios.
    assert m.fallbacks == 0, m.fallback_counts
    assert np.all(np.isfinite(log.arrays()["states"]))


@pytest.mark.parametrize("name", list(scenario_params()))
def test_baselines_on_the_same_scenario(closed_loop, run_dir, name):
    """ORCA and the MPC without OCA rows, recorded; the VO rows are what avoids collisions."""
    runs = {kind: closed_loop(name, kind) for kind in ("vompc", "mpc", "orca")}
    metrics = {kind: compute_metrics(log) for kind, (log, _) in runs.items()}
    record = {kind: {**summary(m), "run_seconds": runs[kind][1]} for kind, m in metrics.items()}
    out = run_dir / f"baselines-{name}.json"
    out.write_text(json.dumps(record, indent=2))
    print(f"\n{name}: baseline metrics in {out}")
    for kind, d in record.items():
        print(
            f"  {kind:6s} collisions {d['collisions']}, min clearance "
            f"{min_clearance(metrics[kind]):.3f} m, mean tracking "
            f"{d['team_mean_tracking_error']:.3f} m, max |u| {d['max_abs_input']:.3f}"
        )
    vompc, mpc = metrics["vompc"], metrics["mpc"]
    assert vompc.collisions == 0
    if vompc.min_obstacle_clearance.size:
        # Without the OCA rows the robots run into an obstacle in every scenario with one.
        assert mpc.obstacle_collisions > 0
        assert min_clearance(vompc) > min_clearance(mpc)
    for m in metrics.values():
        assert m.max_abs_input <= m.input_bound + 1e-9


@pytest.mark.parametrize("name", ["head_on", "antipodal_swap"])
def test_vompc_resolves_symmetric_encounters_that_stall_orca(closed_loop, name):
    """Perfectly symmetric encounters: ORCA backs off along the line of sight and never
    gets back to its slot within the run; VO-MPC's rows, turned to pass on the right
    (`passing_angle`), go round and settle."""
    vompc = summary(compute_metrics(closed_loop(name)[0]))
    orca = summary(compute_metrics(closed_loop(name, "orca")[0]))
    assert vompc["last_10_percent_tracking_error"] < 0.05
    assert orca["last_10_percent_tracking_error"] > 1.0


# ------------------------------------------------------------ across backends

BACKENDS = [("qpsolvers", "piqp"), ("qpsolvers", "clarabel"), ("cvxpy", "clarabel")]
BACKEND_TOL = {
    "mean_tracking_error": 1e-5,  # [m] measured at most 5.4e-7 (qpsolvers/piqp)
    "min_obstacle_clearance": 5e-5,  # [m] measured at most 4.0e-6 (qpsolvers/clarabel)
    "min_robot_clearance": 1e-4,  # [m] measured at most 1.1e-5 (qpsolvers/piqp)
    "final_tracking_error": 1e-6,  # [m] measured at most 3.7e-8 (qpsolvers/clarabel)
    "max_abs_input": 1e-6,  # [N] measured at most 2.0e-10: saturates at the bound
}
"""Another solver's answers differ by its tolerance (1e-6..1e-4 N in the first input,
tests/test_backends.py), more than the golden perturbations move the robots. The largest
differences from the default run measured on paper_obstacles for the three `BACKENDS`
are in the comments; each tolerance is about ten times that (`GOLDEN_MARGIN`). Collisions
and fallbacks must be equal."""
BACKEND_SERIES_TOL = 1e-3
"""[m] in the early and late windows: input differences up to 1e-4 N move the robots by
far less than a millimetre in the first 4 s; every robot is back on its slot at the end."""


@pytest.mark.slow
@pytest.mark.parametrize(("backend", "solver"), BACKENDS, ids=[f"{b}-{s}" for b, s in BACKENDS])
def test_same_closed_loop_metrics_on_every_backend(closed_loop, run_dir, backend, solver):
    if solver not in available_solvers(backend):
        pytest.skip(f"{solver} is not installed for {backend}")
    default_log, default_seconds = closed_loop("paper_obstacles")
    log, seconds = closed_loop("paper_obstacles", "vompc", backend, solver)
    m, ref = compute_metrics(log), compute_metrics(default_log)
    timing = {
        "default": {
            "solve_time_median_ms": 1e3 * ref.solve_time_median,
            "seconds": default_seconds,
        },
        f"{backend}-{solver}": {
            "solve_time_median_ms": 1e3 * m.solve_time_median,
            "seconds": seconds,
        },
    }
    out = run_dir / f"backend-paper_obstacles-{backend}-{solver}.json"
    out.write_text(json.dumps({"timing": timing, "metrics": summary(m)}, indent=2))
    print(f"\npaper_obstacles on {backend}/{solver}: {timing}")
    assert set(log.arrays()["solver"].reshape(-1)) == {solver}
    assert m.collisions == ref.collisions == 0
    assert m.fallback_counts == ref.fallback_counts
    got, want = m.to_dict(), ref.to_dict()
    for key, tol in BACKEND_TOL.items():
        a, b = np.asarray(got[key], dtype=float), np.asarray(want[key], dtype=float)
        assert np.max(np.abs(a - b)) <= tol, (key, a, b)
    compare_with_golden("paper_obstacles", m, tolerances=BACKEND_TOL, series_tol=BACKEND_SERIES_TOL)
