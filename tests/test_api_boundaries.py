"""The public API checks its arguments at the boundary: a bad one is a `ValueError` naming it.

For each entry point (geometry, models, controller, simulator, settings, metrics) wrong
shapes, NaN and inf, negative radii and wrong types must raise `ValueError` whose message
contains the argument's name, never an `AttributeError`, `TypeError` or `IndexError` from
deep inside, and never a silent NaN. The oracle is that contract; each case states which
argument is wrong and the name the message must contain.
"""

from __future__ import annotations

import io
import math

import numpy as np
import pytest

from vompc_edu import geometry
from vompc_edu.formation import make_leader
from vompc_edu.metrics import compute_metrics
from vompc_edu.models import make_model
from vompc_edu.mpc import Obstacles, TeamPlan, VOMPCController
from vompc_edu.scenario import load_scenario
from vompc_edu.settings import CostWeights, MPCSettings
from vompc_edu.sim import SimLog, Simulation

NAN, INF = math.nan, math.inf
ASR = make_model("asr")
DI = make_model("double_integrator")
LEADER = make_leader("line", start=[0.0, 0.0], velocity=[0.2, 0.0])
X0 = ASR.make_state([0.0, 0.0], [0.1, 0.0], 0.0)
U0 = np.zeros(3)
Z2 = np.zeros(2)
ONE_X = np.array([1.0, 0.0])


def rows(**changes):
    """`oca_rows` on three valid pairs, with some arguments replaced."""
    args = {
        "p_a": np.zeros((3, 2)),
        "v_a": np.zeros((3, 2)),
        "p_b": np.ones((3, 2)),
        "v_b": np.zeros((3, 2)),
        "radius": 0.5,
        "tau": 5.0,
        "dt": 0.5,
    }
    args.update(changes)
    return lambda: geometry.oca_rows(**args)


def halfplane(**changes):
    args = {"p_a": Z2, "v_a": Z2, "p_b": ONE_X * 2, "v_b": Z2, "radius": 0.5, "tau": 5.0}
    args.update(changes)
    return lambda: geometry.oca_halfplane(**args, dt=0.5)


GEOMETRY = [
    ("oca_rows p_a NaN", rows(p_a=np.full((3, 2), NAN)), "p_a"),
    ("oca_rows v_b inf", rows(v_b=np.full((3, 2), INF)), "v_b"),
    ("oca_rows p_b wrong last axis", rows(p_b=np.ones((3, 3))), "p_b"),
    ("oca_rows shapes do not broadcast", rows(v_a=np.zeros((4, 2))), "v_a"),
    ("oca_rows radius negative", rows(radius=np.array([0.5, -1.0, 0.5])), "radius"),
    ("oca_rows radius wrong length", rows(radius=np.ones(4)), "radius"),
    ("oca_rows tau NaN", rows(tau=NAN), "tau"),
    ("oca_rows dt None", rows(dt=None), "dt"),
    ("oca_rows dt string", rows(dt="0.5"), "dt"),
    ("oca_halfplane p_a string", halfplane(p_a="ab"), "p_a"),
    ("oca_halfplane p_b of three", halfplane(p_b=[1.0, 2.0, 3.0]), "p_b"),
    ("oca_halfplane radius zero", halfplane(radius=0.0), "radius"),
    ("oca_halfplane tau negative", halfplane(tau=-1.0), "tau"),
    (
        "TruncatedVO radius negative",
        lambda: geometry.TruncatedVO(ONE_X, -1.0, 5.0),
        "radius",
    ),
    (
        "TruncatedVO.from_agents p_b NaN",
        lambda: geometry.TruncatedVO.from_agents(Z2, [NAN, 0.0], 0.2, 0.3, 5.0),
        "p_b",
    ),
    (
        "TruncatedVO.from_agents radii negative",
        lambda: geometry.TruncatedVO.from_agents(Z2, ONE_X * 2, -0.6, 0.3, 5.0),
        "radius",
    ),
    ("HalfPlane normal NaN", lambda: geometry.HalfPlane(np.array([NAN, 0.0]), 0.0), "normal"),
    ("HalfPlane normal string", lambda: geometry.HalfPlane("ab", 0.0), "normal"),
    ("HalfPlane normal of three", lambda: geometry.HalfPlane(np.ones(3), 0.0), "normal"),
    ("HalfPlane offset inf", lambda: geometry.HalfPlane(ONE_X, INF), "offset"),
    ("HalfPlane offset string", lambda: geometry.HalfPlane(ONE_X, "x"), "offset"),
]

MODELS = [
    ("step x NaN", lambda: ASR.step(X0 * NAN, U0, 0.5), "x"),
    ("step x string", lambda: ASR.step("abc", U0, 0.5), "x"),
    ("step u wrong length", lambda: ASR.step(X0, np.zeros(2), 0.5), "u"),
    ("step u inf", lambda: ASR.step(X0, np.array([INF, 0.0, 0.0]), 0.5), "u"),
    ("step dt negative", lambda: ASR.step(X0, U0, -0.5), "dt"),
    ("step dt NaN", lambda: ASR.step(X0, U0, NAN), "dt"),
    ("linearize x NaN", lambda: ASR.linearize(X0 * NAN, U0, 0.5), "x"),
    ("linearize x wrong length", lambda: ASR.linearize(X0[:4], U0, 0.5), "x"),
    ("rollout us wrong shape", lambda: ASR.rollout(X0, np.zeros((5, 2)), 0.5), "us"),
    ("rollout us NaN", lambda: ASR.rollout(X0, np.full((5, 3), NAN), 0.5), "us"),
    ("rollout substeps zero", lambda: ASR.rollout(X0, np.zeros((5, 3)), 0.5, 0), "substeps"),
    ("make_state position NaN", lambda: ASR.make_state([NAN, 0.0], Z2, 0.0), "position"),
    ("make_state position of three", lambda: ASR.make_state([0.0, 0.0, 0.0], Z2), "position"),
    ("make_state heading inf", lambda: ASR.make_state(Z2, Z2, INF), "heading"),
    ("make_state velocity string", lambda: ASR.make_state(Z2, "ab", 0.0), "velocity"),
    ("make_model unknown", lambda: make_model("submarine"), "model"),
    ("make_model bad mass", lambda: make_model("double_integrator", mass=-1.0), "mass"),
]


def controller(**changes):
    kwargs = {"model": ASR, "settings": MPCSettings(), "leader": LEADER}
    kwargs.update(changes)
    return lambda: VOMPCController(
        kwargs.pop("model"), kwargs.pop("settings"), kwargs.pop("leader"), **kwargs
    )


CONTROLLER = [
    ("model None", controller(model=None), "model"),
    ("model a string", controller(model="asr"), "model"),
    ("settings a dict", controller(settings={}), "settings"),
    ("leader None", controller(leader=None), "leader"),
    ("offset NaN", controller(offset=[NAN, 0.0]), "offset"),
    ("offset of three", controller(offset=[0.0, 0.0, 0.0]), "offset"),
    ("safety_radius negative", controller(safety_radius=-1.0), "safety_radius"),
    ("safety_radius a string", controller(safety_radius="a"), "safety_radius"),
    ("safety_radius NaN", controller(safety_radius=NAN), "safety_radius"),
    ("index negative", controller(index=-1), "index"),
    ("index a fraction", controller(index=0.5), "index"),
    ("index a string", controller(index="a"), "index"),
    ("n_robots zero", controller(n_robots=0), "n_robots"),
    ("n_obstacles negative", controller(n_obstacles=-3), "n_obstacles"),
    ("n_obstacles a string", controller(n_obstacles="a"), "n_obstacles"),
    ("neighbours outside the team", controller(neighbours=(5,), n_robots=2), "neighbours"),
    ("neighbours a string", controller(neighbours="ab", n_robots=2), "neighbours"),
    (
        "neighbour_offsets wrong shape",
        controller(neighbours=(1,), n_robots=2, neighbour_offsets=[[0, 0], [1, 1]]),
        "neighbour_offsets",
    ),
]

C = VOMPCController(ASR, MPCSettings(horizon=5), LEADER)
SHORT_TEAM = TeamPlan(np.zeros((1, 3, 2)), np.zeros((1, 3, 2)), np.ones(1))

MAKE_STEP = [
    ("x0 NaN", lambda: C.make_step(X0 * NAN, 0.0), "x0"),
    ("x0 wrong length", lambda: C.make_step(X0[:3], 0.0), "x0"),
    ("x0 huge", lambda: C.make_step(np.array([1e300, 0, 0, 0, 0, 0]), 0.0), "x0"),
    ("x0 too fast to integrate", lambda: C.make_step(np.array([0, 0, 0, 1e6, 0, 0]), 0.0), "x0"),
    ("t NaN", lambda: C.make_step(X0, NAN), "t"),
    ("t None", lambda: C.make_step(X0, None), "t"),
    ("t a string", lambda: C.make_step(X0, "a"), "t"),
    ("t huge", lambda: C.make_step(X0, 1e300), "t"),
    ("obstacles a dict", lambda: C.make_step(X0, 0.0, {"a": 1}), "obstacles"),
    ("team a string", lambda: C.make_step(X0, 0.0, None, "team"), "team"),
    ("team too short", lambda: C.make_step(X0, 0.0, None, SHORT_TEAM), "team"),
    ("build_qp x0 NaN", lambda: C.build_qp(X0 * NAN, 0.0), "x0"),
    ("build_qp form unknown", lambda: C.build_qp(X0, 0.0, form="x"), "form"),
    ("build_qp obstacles a list", lambda: C.build_qp(X0, 0.0, [[0, 0]]), "obstacles"),
]

OBSTACLES = [
    ("positions NaN", lambda: Obstacles([[NAN, 0]], [[0, 0]], [1]), "positions"),
    ("positions huge", lambda: Obstacles([[1e300, 0]], [[0, 0]], [1]), "positions"),
    ("positions a string", lambda: Obstacles("ab", [[0, 0]], [1]), "positions"),
    ("velocities wrong shape", lambda: Obstacles([[0, 0]], [[0, 0], [1, 1]], [1]), "velocities"),
    ("velocities inf", lambda: Obstacles([[0, 0]], [[INF, 0]], [1]), "velocities"),
    ("radii negative", lambda: Obstacles([[0, 0]], [[0, 0]], [-1]), "radii"),
    ("radii inf", lambda: Obstacles([[0, 0]], [[0, 0]], [INF]), "radii"),
    ("radii subnormal", lambda: Obstacles([[0, 0]], [[0, 0]], [1e-320]), "radii"),
    (
        "team positions NaN",
        lambda: TeamPlan(np.full((2, 6, 2), NAN), np.zeros((2, 6, 2)), np.ones(2)),
        "positions",
    ),
    (
        "team radii negative",
        lambda: TeamPlan(np.zeros((2, 6, 2)), np.zeros((2, 6, 2)), -np.ones(2)),
        "radii",
    ),
    (
        "team positions wrong last axis",
        lambda: TeamPlan(np.zeros((2, 6, 3)), np.zeros((2, 6, 3)), np.ones(2)),
        "positions",
    ),
    (
        "team velocities huge",
        lambda: TeamPlan(np.zeros((2, 6, 2)), np.full((2, 6, 2), 1e300), np.ones(2)),
        "velocities",
    ),
]

SCENARIO = load_scenario("head_on")
SIM = Simulation(SCENARIO)

SIMULATION = [
    ("scenario None", lambda: Simulation(None), "scenario"),
    ("scenario a name", lambda: Simulation("head_on"), "scenario"),
    ("controller unknown", lambda: Simulation(SCENARIO, "xyz"), "controller"),
    ("settings a dict", lambda: Simulation(SCENARIO, settings={}), "settings"),
    (
        "integration_substeps a string",
        lambda: Simulation(SCENARIO, integration_substeps="a"),
        "integration_substeps",
    ),
    (
        "integration_substeps a fraction",
        lambda: Simulation(SCENARIO, integration_substeps=0.5),
        "integration_substeps",
    ),
    (
        "integration_substeps NaN",
        lambda: Simulation(SCENARIO, integration_substeps=NAN),
        "integration_substeps",
    ),
    ("set_obstacles None", lambda: SIM.set_obstacles(None), "obstacles"),
    ("set_obstacles a list", lambda: SIM.set_obstacles([[0, 0]]), "obstacles"),
    ("set_settings a dict", lambda: SIM.set_settings({}), "settings"),
    ("run NaN", lambda: SIM.run(NAN), "duration"),
    ("run negative", lambda: SIM.run(-1.0), "duration"),
    ("run a string", lambda: SIM.run("a"), "duration"),
    ("run zero", lambda: SIM.run(0.0), "duration"),
    ("run inf", lambda: SIM.run(INF), "duration"),
    ("run shorter than half a period", lambda: SIM.run(0.1), "duration"),
    ("make_step results of the wrong length", lambda: SIM.make_step([]), "results"),
]

SETTINGS = [
    ("horizon zero", lambda: MPCSettings(horizon=0), "horizon"),
    ("horizon huge", lambda: MPCSettings(horizon=10**9), "horizon"),
    ("horizon a float", lambda: MPCSettings(horizon=20.0), "horizon"),
    ("dt NaN", lambda: MPCSettings(dt=NAN), "dt"),
    ("dt huge", lambda: MPCSettings(dt=1e300), "dt"),
    ("dt subnormal", lambda: MPCSettings(dt=1e-320), "dt"),
    ("tau subnormal", lambda: MPCSettings(tau=5e-324), "tau"),
    ("time_limit negative", lambda: MPCSettings(time_limit=-1.0), "time_limit"),
    ("time_limit a string", lambda: MPCSettings(time_limit="1"), "time_limit"),
    ("weights a list", lambda: MPCSettings(weights=[1.0]), "weights"),
    ("solver None", lambda: MPCSettings(solver=None), "solver"),
    ("solver not a name", lambda: MPCSettings(solver="[auto"), "solver"),
    ("backend unknown", lambda: MPCSettings(backend="x"), "backend"),
    ("fallback_solvers of integers", lambda: MPCSettings(fallback_solvers=(1,)), "fallback"),
    ("fallback_solvers an integer", lambda: MPCSettings(fallback_solvers=1), "fallback"),
    ("avoid_obstacles a string", lambda: MPCSettings(avoid_obstacles="no"), "avoid_obstacles"),
    ("avoid_robots an integer", lambda: MPCSettings(avoid_robots=0), "avoid_robots"),
    ("slack_per_row an integer", lambda: MPCSettings(slack_per_row=0), "slack_per_row"),
    ("iteration_tol inf", lambda: MPCSettings(iteration_tol=INF), "iteration_tol"),
    ("max_iterations huge", lambda: MPCSettings(max_iterations=10**7), "max_iterations"),
    ("substeps huge", lambda: MPCSettings(substeps=10**7), "substeps"),
    ("halfplane_slots huge", lambda: MPCSettings(halfplane_slots=10**9), "halfplane_slots"),
    ("passing_angle too large", lambda: MPCSettings(passing_angle=1.0), "passing_angle"),
    ("with_changes unknown field", lambda: MPCSettings().with_changes(horizont=3), "horizont"),
    ("weights.position negative", lambda: CostWeights(position=-1.0), "position"),
    ("weights.input NaN", lambda: CostWeights(input=NAN), "input"),
    ("weights.slack a string", lambda: CostWeights(slack="a"), "slack"),
    ("weights.terminal zero", lambda: CostWeights(terminal=0.0), "terminal"),
]


def log_with(edit):
    """A short real log with one edit applied to a copy of its records."""
    log = Simulation(SCENARIO).run(1.0)
    bad = SimLog(meta=dict(log.meta), records={k: list(v) for k, v in log.records.items()})
    edit(bad)
    return lambda: compute_metrics(bad)


METRICS = [
    ("not a log", lambda: compute_metrics(None), "log"),
    ("a dict", lambda: compute_metrics({}), "log"),
    ("an empty log", lambda: compute_metrics(SimLog()), "log"),
    ("states of another robot count", log_with(lambda g: g.records["states"].pop(0)), "states"),
    ("an input missing", log_with(lambda g: g.records["inputs"].pop()), "inputs"),
    ("radii of another length", log_with(lambda g: g.meta.update(radii=[0.1, 0.2])), "radii"),
    (
        "offsets of another length",
        log_with(lambda g: g.meta.update(offsets=[[0, 0]] * 3)),
        "offsets",
    ),
    (
        "neighbours outside the team",
        log_with(lambda g: g.meta.update(neighbours=[[4]])),
        "neighbours",
    ),
    (
        "samples missing",
        log_with(lambda g: g.records["sample_positions"].pop()),
        "sample",
    ),
]

CASES = [
    *(("geometry", *c) for c in GEOMETRY),
    *(("models", *c) for c in MODELS),
    *(("VOMPCController", *c) for c in CONTROLLER),
    *(("make_step", *c) for c in MAKE_STEP),
    *(("Obstacles/TeamPlan", *c) for c in OBSTACLES),
    *(("Simulation", *c) for c in SIMULATION),
    *(("settings", *c) for c in SETTINGS),
    *(("compute_metrics", *c) for c in METRICS),
]


@pytest.mark.parametrize(
    ("call", "name"),
    [pytest.param(call, name, id=f"{where}: {label}") for where, label, call, name in CASES],
)
def test_bad_argument_raises_value_error_naming_it(call, name):
    with pytest.raises(ValueError, match=name):
        call()


def test_the_simulation_is_unharmed_by_rejected_calls():
    """After every rejected call above, the shared simulation still steps and logs."""
    sim = Simulation(SCENARIO)
    rejected = (
        (lambda: sim.run(NAN), "duration"),
        (lambda: sim.set_obstacles(None), "obstacles"),
        (lambda: sim.run(0.1), "duration"),
    )
    for call, name in rejected:
        with pytest.raises(ValueError, match=name):
            call()
    log = sim.run(2.0)
    assert log.n_steps == 4
    assert np.all(np.isfinite(log.arrays()["states"]))


def test_controller_outputs_are_finite_at_the_edges_of_the_accepted_range():
    """The largest accepted state, time and obstacle magnitudes give finite answers."""
    c = VOMPCController(ASR, MPCSettings(horizon=5), LEADER, n_obstacles=1)
    far = ASR.make_state([1e5, -1e5], [0.3, 0.0], 1e3)
    obstacles = Obstacles([[1e5 + 3.0, -1e5]], [[-0.2, 0.0]], [0.4])
    res = c.make_step(far, 1e6, obstacles)
    assert np.all(np.isfinite(res.input))
    assert np.all(np.isfinite(res.states))
    assert np.all(np.abs(res.input) <= ASR.input_bound + 1e-9)


def test_a_log_saved_and_loaded_gives_the_same_metrics():
    log = Simulation(SCENARIO).run(2.0)
    buffer = io.BytesIO()
    log.save(buffer)
    buffer.seek(0)
    loaded = SimLog.load(buffer)
    assert compute_metrics(loaded).to_dict() == compute_metrics(log).to_dict()


def test_double_integrator_accepts_what_the_scenario_limits_accept():
    """The loader's speed limit (1e3 m/s) is a state the model integrates finitely."""
    x = DI.make_state([0.0, 0.0], [1e3, 0.0])
    assert np.all(np.isfinite(DI.rollout(x, np.zeros((20, 2)), 0.5)))
