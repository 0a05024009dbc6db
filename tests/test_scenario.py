import copy
import itertools
import math
import pickle
import string
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vompc_edu import models as models_module
from vompc_edu.formation import CirclePath, LinePath, SinePath, WaypointPath
from vompc_edu.models import MODELS
from vompc_edu.scenario import (
    ModelSpec,
    ObstacleSpec,
    RobotSpec,
    Scenario,
    ScenarioError,
    list_scenarios,
    load_scenario,
    packaged_scenario_path,
    scenario_from_dict,
    scenario_from_toml,
)
from vompc_edu.settings import BACKEND_NAMES, CostWeights, MPCSettings

MODEL_NAMES = tuple(MODELS)


@pytest.fixture
def real_models():
    return models_module


HYPOTHESIS = settings(
    max_examples=100,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

PACKAGED = [name for name, _ in list_scenarios()]


def one_line_error(excinfo, source, field):
    message = str(excinfo.value)
    assert "\n" not in message
    assert message.startswith(f"{source}: {field}: " if field else f"{source}: ")
    return message


# ------------------------------------------------------------------------------------------
# packaged scenarios


def test_the_required_scenarios_are_packaged():
    required = {"paper_formation", "paper_obstacles", "head_on", "fast_crossing", "crowd"}
    assert required | {"six_robots"} <= set(PACKAGED)
    assert len(PACKAGED) >= 6


@pytest.mark.parametrize("name", PACKAGED)
def test_packaged_scenario_loads_and_round_trips_through_toml(name):
    scenario = load_scenario(name)
    assert scenario.name == name
    assert scenario.source == f"{name}.toml"
    assert scenario.description
    assert "\n" not in scenario.description
    assert 30.0 <= scenario.duration <= 80.0
    again = scenario_from_toml(scenario.to_toml(), source="again.toml")
    assert again == scenario
    assert hash(again) == hash(scenario)
    assert scenario_from_dict(scenario.to_dict()) == scenario


@pytest.mark.parametrize("name", PACKAGED)
def test_packaged_file_path_reads_the_same_scenario(name):
    path = packaged_scenario_path(name)
    assert path.name == f"{name}.toml"
    assert path.is_file()
    assert load_scenario(path) == load_scenario(name)
    assert load_scenario(str(path)).source == str(path)


def test_list_scenarios_gives_each_file_description():
    listing = dict(list_scenarios())
    for name, description in listing.items():
        assert load_scenario(name).description == description
    assert list(listing) == sorted(listing)


def test_paper_scenarios_use_the_papers_starts_and_obstacle_velocities():
    formation = load_scenario("paper_formation")
    obstacles = load_scenario("paper_obstacles")
    for scenario in (formation, obstacles):
        starts = [r.position.tolist() for r in scenario.robots]
        assert starts == [[-5.0, 4.0], [0.0, 1.0], [-4.0, 4.0]]
        assert scenario.robot_names == ("asr1", "asr2", "asr3")
        assert scenario.model.name == "asr"
        assert scenario.formation.adjacency.sum() == 6  # fully connected
    assert formation.obstacles == ()
    velocities = [o.velocity.tolist() for o in obstacles.obstacles]
    assert velocities == [[-0.25, 0.0], [0.0, 0.25]]
    # scenario 2 is scenario 1 plus obstacles
    assert obstacles.replace(obstacles=(), name="paper_formation", duration=60.0).robots == (
        formation.robots
    )
    assert obstacles.leader == formation.leader
    assert obstacles.mpc == formation.mpc


def test_paper_leader_is_clearly_slower_than_an_asr():
    for name in ("paper_formation", "paper_obstacles"):
        leader = load_scenario(name).leader
        assert 0.1 <= leader.max_speed() <= 0.25


# -- encounter geometry with robots that simply sit on their slots ---------------------------


def closest_approach(scenario, robot, obstacle, dt=0.01):
    """Smallest slot-obstacle distance [m] and its time [s], on a time grid."""
    t = np.arange(0.0, scenario.duration + dt / 2, dt)
    i = scenario.robot_index(robot)
    j = [o.name for o in scenario.obstacles].index(obstacle)
    gap = scenario.slot_positions(t)[:, i] - scenario.obstacle_positions(t)[:, j]
    distance = np.linalg.norm(gap, axis=-1)
    k = int(np.argmin(distance))
    return float(distance[k]), float(t[k])


def closest_approach_exact(scenario, robot, obstacle):
    """Closed form for a line leader: relative motion p0 + w t is linear."""
    assert isinstance(scenario.leader, LinePath)
    r = scenario.robots[scenario.robot_index(robot)]
    o = next(o for o in scenario.obstacles if o.name == obstacle)
    p0 = scenario.leader.start + r.offset - o.position
    w = scenario.leader.mean_velocity - o.velocity
    t = float(np.clip(-(p0 @ w) / (w @ w), 0.0, scenario.duration))
    return float(np.linalg.norm(p0 + w * t)), t


def vo_radius(scenario, robot, obstacle):
    """The velocity obstacle's disc r_rob + r_obs (eq. 11), with the robot's safe radius."""
    r = scenario.robots[scenario.robot_index(robot)]
    o = next(o for o in scenario.obstacles if o.name == obstacle)
    return r.safety_radius + o.radius, r.radius + o.radius


def test_paper_obstacles_forces_encounters():
    s = load_scenario("paper_obstacles")
    direct = [("asr1", "obstacle1"), ("asr2", "obstacle2"), ("asr3", "obstacle2")]
    grazing = [("asr3", "obstacle1")]
    misses = [("asr1", "obstacle2"), ("asr2", "obstacle1")]
    times = {}
    for robot, obstacle in direct + grazing + misses:
        grid_d, grid_t = closest_approach(s, robot, obstacle)
        exact_d, exact_t = closest_approach_exact(s, robot, obstacle)
        assert grid_d == pytest.approx(exact_d, abs=0.01)
        assert grid_t == pytest.approx(exact_t, abs=0.02)
        vo, body = vo_radius(s, robot, obstacle)
        if (robot, obstacle) in direct:
            # well inside even the bodies' combined radius if nobody avoided
            assert exact_d < 0.4 * body, (robot, obstacle, exact_d)
        elif (robot, obstacle) in grazing:
            # inside the VO disc: the robot has to react
            assert exact_d < vo, (robot, obstacle, exact_d)
        else:
            assert exact_d > vo + 0.3, (robot, obstacle, exact_d)
        times[robot, obstacle] = exact_t
    # Fig. 7: asr3 meets obstacle2 first and obstacle1 after it
    assert times["asr3", "obstacle2"] + 3.0 < times["asr3", "obstacle1"]
    # every encounter comes after the formation had time to settle
    assert min(times[h] for h in direct + grazing) > 20.0


def test_each_obstacle_scenario_has_an_encounter_and_starts_clear():
    for name in PACKAGED:
        s = load_scenario(name)
        if not s.obstacles:
            continue
        encounters = 0
        for robot in s.robots:
            for obstacle in s.obstacles:
                d, _ = closest_approach(s, robot.name, obstacle.name, dt=0.05)
                vo, body = vo_radius(s, robot.name, obstacle.name)
                encounters += d < vo
                start_gap = np.linalg.norm(robot.position - obstacle.position)
                assert start_gap > body + 1.0, (name, robot.name, obstacle.name)
        assert encounters >= 1, name


def test_head_on_obstacle_travels_along_the_line_of_sight():
    s = load_scenario("head_on")
    (obstacle,) = s.obstacles
    (robot,) = s.robots
    d, t = closest_approach_exact(s, robot.name, obstacle.name)
    assert d < 1e-9
    line_of_sight = obstacle.position - (s.leader.start + robot.offset)
    relative_velocity = s.leader.mean_velocity - obstacle.velocity
    cross = line_of_sight[0] * relative_velocity[1] - line_of_sight[1] * relative_velocity[0]
    assert abs(cross) < 1e-12
    assert line_of_sight @ relative_velocity > 0  # closing
    assert 15.0 < t < s.duration - 10.0


def test_fast_crossing_obstacle_crosses_at_right_angles_and_would_hit():
    s = load_scenario("fast_crossing")
    (obstacle,) = s.obstacles
    assert abs(obstacle.velocity @ s.leader.mean_velocity) < 1e-12
    speed = float(np.linalg.norm(obstacle.velocity))
    assert speed > 1.5 * s.leader.max_speed()
    d, t = closest_approach_exact(s, s.robots[0].name, obstacle.name)
    assert d < 0.05
    assert 10.0 < t < s.duration - 10.0


def test_crowd_mixes_static_and_moving_obstacles_on_the_path():
    s = load_scenario("crowd")
    assert len(s.obstacles) == 8
    speeds = [float(np.linalg.norm(o.velocity)) for o in s.obstacles]
    assert sum(v == 0 for v in speeds) >= 3
    assert sum(v > 0 for v in speeds) >= 3
    assert max(speeds) < s.leader.max_speed() * 1.5
    on_course = 0
    for o in s.obstacles:
        nearest = min(
            closest_approach(s, r.name, o.name, dt=0.05)[0] - vo_radius(s, r.name, o.name)[0]
            for r in s.robots
        )
        on_course += nearest < 0
    assert on_course >= len(s.obstacles) // 2


def test_six_robots_use_a_ring_graph():
    s = load_scenario("six_robots")
    f = s.formation
    assert f.n_robots == 6
    assert f.is_connected()
    np.testing.assert_array_equal(f.adjacency, f.adjacency.T)
    assert all(len(f.neighbours(i)) == 2 for i in range(6))
    assert isinstance(s.leader, SinePath)
    # slots form a regular hexagon: equal sides of 1.5 m between ring neighbours
    for i in range(6):
        for j in f.neighbours(i):
            assert np.linalg.norm(f.relative_offset(i, j)) == pytest.approx(1.5, abs=0.01)
    for o in s.obstacles:
        nearest = min(closest_approach(s, r.name, o.name)[0] for r in s.robots)
        assert nearest < 0.1


def test_circle_leader_obstacle_sits_on_the_first_slot_trajectory():
    s = load_scenario("circle_leader")
    assert isinstance(s.leader, CirclePath)
    (buoy,) = s.obstacles
    assert not np.any(buoy.velocity)
    d, _ = closest_approach(s, "asr1", buoy.name)
    assert d < 0.01
    f = s.formation
    assert f.neighbours(0) == ()
    assert f.neighbours(1) == (0,)
    assert f.neighbours(2) == (1,)
    assert f.is_connected()


def test_antipodal_swap_slots_are_the_antipodes_of_the_starts():
    s = load_scenario("antipodal_swap")
    assert s.model.name == "double_integrator"
    assert s.leader.max_speed() == 0.0
    for r in s.robots:
        np.testing.assert_allclose(s.leader.start + r.offset, -r.position)


def test_real_models_build_every_packaged_scenario(real_models):
    for name in PACKAGED:
        s = load_scenario(name)
        model = s.build_model()
        states = s.initial_states(model)
        assert states.shape == (len(s.robots), model.nx)
        assert np.all(np.isfinite(states))
        if s.model.name == "asr":
            assert s.leader.max_speed() <= 0.6 * model.max_speed(), name


def test_fast_crossing_obstacle_runs_at_80_to_90_percent_of_asr_top_speed(real_models):
    s = load_scenario("fast_crossing")
    top = s.build_model().max_speed()
    ratio = float(np.linalg.norm(s.obstacles[0].velocity)) / top
    assert 0.7 <= ratio <= 0.95


# ------------------------------------------------------------------------------------------
# derived views and editing


def test_formation_follows_neighbour_names_and_offsets():
    s = load_scenario("circle_leader")
    f = s.formation
    for i, robot in enumerate(s.robots):
        assert [s.robot_names[j] for j in f.neighbours(i)] == list(robot.neighbours)
        np.testing.assert_array_equal(f.offsets[i], robot.offset)


def test_slot_and_obstacle_positions_follow_leader_and_constant_velocity():
    s = load_scenario("paper_obstacles")
    t = np.array([0.0, 10.0, 25.0])
    slots = s.slot_positions(t)
    assert slots.shape == (3, 3, 2)
    np.testing.assert_allclose(slots[1, 0], s.leader.position(10.0) + s.robots[0].offset)
    obstacles = s.obstacle_positions(t)
    assert obstacles.shape == (3, 2, 2)
    spec = s.obstacles[1]
    np.testing.assert_allclose(obstacles[2, 1], spec.position + 25.0 * spec.velocity)
    assert load_scenario("paper_formation").obstacle_positions(t).shape == (3, 0, 2)


def test_robot_index_and_unknown_robot():
    s = load_scenario("paper_obstacles")
    assert [s.robot_index(n) for n in ("asr1", "asr2", "asr3")] == [0, 1, 2]
    with pytest.raises(ValueError, match=r"unknown robot 'asr9' \(known: asr1, asr2, asr3\)"):
        s.robot_index("asr9")


def test_initial_states_stack_the_models_states():
    s = load_scenario("paper_obstacles")
    states = s.initial_states()
    assert states.shape == (3, 6)
    np.testing.assert_array_equal(states[:, :2], [r.position for r in s.robots])
    di = load_scenario("antipodal_swap").initial_states()
    assert di.shape == (4, 4)


def test_build_model_passes_model_params():
    s = load_scenario("head_on").replace(model=ModelSpec("asr", {"mass": 2.5}))
    model = s.build_model()
    assert model.params.mass == 2.5
    assert model.params == models_module.make_model("asr", mass=2.5).params


def test_model_params_are_read_only_copies():
    params = {"mass": 2.0}
    spec = ModelSpec("asr", params)
    params["mass"] = 3.0
    assert spec.params["mass"] == 2.0
    with pytest.raises(TypeError):
        spec.params["mass"] = 4.0


def test_with_obstacles_accepts_specs_and_tables():
    s = load_scenario("paper_formation")
    edited = s.with_obstacles(
        [
            ObstacleSpec(name="a", position=(1.0, 2.0), velocity=(0.1, 0.0), radius=0.3),
            {"name": "b", "position": [3.0, 4.0], "radius": 0.4},
        ]
    )
    assert [o.name for o in edited.obstacles] == ["a", "b"]
    np.testing.assert_array_equal(edited.obstacles[1].velocity, [0.0, 0.0])
    assert scenario_from_toml(edited.to_toml()) == edited
    assert s.obstacles == ()  # the original is unchanged
    with pytest.raises(ScenarioError) as excinfo:
        s.with_obstacles([{"name": "b", "position": [0, 0], "radius": -1.0}])
    one_line_error(excinfo, "paper_formation.toml", "obstacles[0].radius")
    unnamed = s.with_obstacles([{"position": [0, 0], "radius": 1.0}] * 2)
    assert [o.name for o in unnamed.obstacles] == ["obstacle1", "obstacle2"]
    with pytest.raises(ScenarioError) as excinfo:
        s.with_obstacles([{"name": "b", "position": [0, 0], "radius": 1.0}] * 2)
    message = one_line_error(excinfo, "paper_formation.toml", "obstacles[1].name")
    assert message.endswith("duplicate obstacle name 'b' (also obstacles[0])")


def test_with_mpc_changes_settings_and_maps_errors_to_fields():
    s = load_scenario("paper_obstacles")
    edited = s.with_mpc(horizon=30, weights={"slack": 50.0})
    assert edited.mpc.horizon == 30
    assert edited.mpc.weights.slack == 50.0
    assert edited.mpc.weights.position == s.mpc.weights.position
    assert scenario_from_toml(edited.to_toml()) == edited
    cases = [
        ({"horizon": 0}, "mpc.horizon", "must be between 1 and 1000 steps, got 0"),
        ({"horizon": 5000}, "mpc.horizon", "must be between 1 and 1000 steps, got 5000"),
        ({"horizn": 3}, "mpc.horizn", "did you mean 'horizon'"),
        ({"weights": {"slak": 1.0}}, "mpc.weights.slak", "unknown weight"),
        ({"weights": {"slack": -1.0}}, "mpc.weights.slack", "must be non-negative"),
        ({"solver": "OSQP"}, "mpc.solver", "lower-case"),
    ]
    for changes, field, phrase in cases:
        with pytest.raises(ScenarioError) as excinfo:
            s.with_mpc(**changes)
        assert phrase in one_line_error(excinfo, "paper_obstacles.toml", field)


def test_replace_validates_again():
    s = load_scenario("paper_obstacles")
    with pytest.raises(ScenarioError) as excinfo:
        s.replace(duration=-1.0)
    one_line_error(excinfo, "paper_obstacles.toml", "scenario.duration")
    with pytest.raises(ScenarioError) as excinfo:
        s.replace(robots=s.robots[:1])  # asr1 still names asr2 and asr3
    one_line_error(excinfo, "paper_obstacles.toml", "robots[0].neighbours")
    assert s.replace(duration=30.0).duration == 30.0


def test_scenario_error_survives_pickling():
    error = ScenarioError("robots[0].radius", "must be positive, got -1.0", "x.toml")
    again = pickle.loads(pickle.dumps(error))
    assert str(again) == str(error) == "x.toml: robots[0].radius: must be positive, got -1.0"
    assert again.field == "robots[0].radius"


# ------------------------------------------------------------------------------------------
# malformed input: one line, source and field, a readable phrase

BASE = """\
[scenario]
name = "base"
description = "two robots, one obstacle"
duration = 60.0

[model]
name = "asr"

[mpc]
horizon = 20
dt = 0.5
tau = 5.0

[mpc.weights]
slack = 200.0

[leader]
kind = "line"
start = [0.0, 0.0]
velocity = [0.2, 0.0]

[[robots]]
name = "asr1"
position = [-5.0, 4.0]
heading = 0.0
velocity = [0.0, 0.0]
radius = 0.15
safety_radius = 0.3
offset = [0.0, 1.0]
neighbours = ["asr2"]

[[robots]]
name = "asr2"
position = [0.0, 1.0]
radius = 0.15
safety_radius = 0.3
offset = [0.0, -1.0]
neighbours = ["asr1"]

[[obstacles]]
name = "obstacle1"
position = [6.0, 3.0]
velocity = [-0.25, 0.0]
radius = 0.3
"""

ROBOT2 = BASE[BASE.index('[[robots]]\nname = "asr2"') : BASE.index("[[obstacles]]")]
ROBOTS = BASE[BASE.index("[[robots]]") : BASE.index("[[obstacles]]")]
OBSTACLE = BASE[BASE.index("[[obstacles]]") :]


def edit(old, new, count=1):
    assert old in BASE, old
    return BASE.replace(old, new, count)


def edit2(old, new):
    """Edit inside the second robot's table."""
    assert old in ROBOT2, old
    return BASE.replace(ROBOT2, ROBOT2.replace(old, new, 1))


def edit_obstacle(old, new):
    """Edit inside the obstacle's table."""
    assert old in OBSTACLE, old
    return BASE.replace(OBSTACLE, OBSTACLE.replace(old, new, 1))


MALFORMED = [
    # missing, unknown and misspelt keys
    (edit("duration = 60.0\n", ""), "scenario.duration", "missing required key"),
    (edit('[model]\nname = "asr"\n', ""), "model", "missing required key"),
    (edit("radius = 0.15", "radus = 0.15"), "robots[0].radus", "did you mean 'radius'?"),
    (edit("[mpc]\n", "[mcp]\n"), "mcp", "did you mean 'mpc'?"),
    (edit("horizon = 20", "horizn = 20"), "mpc.horizn", "did you mean 'horizon'?"),
    (edit("slack = 200.0", "slak = 200.0"), "mpc.weights.slak", "did you mean 'slack'?"),
    (edit("tau = 5.0", "colour = 5.0"), "mpc.colour", "unknown key (allowed: horizon, dt"),
    (edit('position = [-5.0, 4.0]\n', ""), "robots[0].position", "missing required key"),
    (edit_obstacle("radius = 0.3\n", ""), "obstacles[0].radius", "missing required key"),
    (edit('kind = "line"\n', ""), "leader.kind", "missing required key (one of: line"),
    (edit("velocity = [0.2, 0.0]\n", ""), "leader.velocity", "missing required key"),
    (edit('kind = "line"', 'kind = "circle"'), "leader.start", "unknown key (allowed: kind, "),
    # wrong types
    (edit("duration = 60.0", 'duration = "sixty"'), "scenario.duration",
     "must be a number, got string 'sixty'"),
    (edit("duration = 60.0", "duration = 1979-05-27"), "scenario.duration",
     "must be a number, got a date/time 1979-05-27"),
    (edit("radius = 0.15", "radius = true"), "robots[0].radius", "must be a number, got true"),
    (edit("position = [-5.0, 4.0]", "position = [-5.0, 4.0, 1.0]"), "robots[0].position",
     "must be an array of 2 numbers, got 3 items"),
    (edit("position = [-5.0, 4.0]", 'position = [-5.0, "4"]'), "robots[0].position[1]",
     "must be a number, got string '4'"),
    (edit("position = [-5.0, 4.0]", "position = -5.0"), "robots[0].position",
     "must be an array of 2 numbers, got -5.0"),
    (edit("heading = 0.0", 'heading = "north"'), "robots[0].heading", "must be a number"),
    (edit('neighbours = ["asr2"]', 'neighbours = "asr2"'), "robots[0].neighbours",
     "must be an array of strings, got string 'asr2'"),
    (edit('neighbours = ["asr2"]', "neighbours = [2]"), "robots[0].neighbours[0]",
     "must be a string, got 2"),
    (edit("horizon = 20", "horizon = 2.5"), "mpc.horizon", "must be an integer, got 2.5"),
    (edit("horizon = 20", "horizon = true"), "mpc.horizon", "must be an integer, got true"),
    (edit("horizon = 20", "horizon = 99999999999999999999999"), "mpc.horizon",
     "must be between 1 and 1000 steps, got 99999999999999999999999"),
    (edit("tau = 5.0", "avoid_robots = 1"), "mpc.avoid_robots", "must be true or false, got 1"),
    (edit("tau = 5.0", "solver = 5"), "mpc.solver", "must be a string, got 5"),
    (edit("tau = 5.0", 'fallback_solvers = "osqp"'), "mpc.fallback_solvers",
     "must be an array of strings"),
    (edit("[mpc.weights]\nslack = 200.0\n", "weights = 3\n"), "mpc.weights",
     "must be a table, got 3"),
    ("robots = 5\n" + BASE.replace(ROBOTS, ""), "robots",
     "must be an array of tables ([[robots]]), got 5"),
    ("scenario = 3\n" + BASE.replace("[scenario]\n", "[extra]\n").replace("[extra]", "[x]"),
     "x", "unknown key"),
    (BASE.replace('[scenario]\nname = "base"\ndescription = "two robots, one obstacle"\n'
                  "duration = 60.0\n", 'scenario = "base"\n'), "scenario",
     "must be a table, got string 'base'"),
    (edit("start = [0.0, 0.0]", "start = {x = 0.0}"), "leader.start",
     "must be an array of 2 numbers, got a table"),
    # NaN, inf, signs, zero
    (edit("radius = 0.15", "radius = nan"), "robots[0].radius", "must be finite, got nan"),
    (edit("velocity = [-0.25, 0.0]", "velocity = [inf, 0.0]"), "obstacles[0].velocity[0]",
     "must be finite, got inf"),
    (edit("tau = 5.0", "tau = -inf"), "mpc.tau", "must be finite, got -inf"),
    (edit("slack = 200.0", "slack = nan"), "mpc.weights.slack", "must be finite, got nan"),
    (edit2("radius = 0.15", "radius = -0.1"), "robots[1].radius",
     "must be positive, got -0.1"),
    (edit_obstacle("radius = 0.3", "radius = 0.0"), "obstacles[0].radius",
     "must be positive, got 0.0"),
    (edit("duration = 60.0", "duration = 0"), "scenario.duration", "must be positive, got 0.0"),
    (edit("dt = 0.5", "dt = -0.5"), "mpc.dt", "must be positive, got -0.5"),
    (edit("horizon = 20", "horizon = 0"), "mpc.horizon",
     "must be between 1 and 1000 steps, got 0"),
    (edit("safety_radius = 0.3", "safety_radius = 0.1"), "robots[0].safety_radius",
     "must be at least radius (0.15 m), got 0.1"),
    (edit("slack = 200.0", "slack = -1"), "mpc.weights.slack", "must be non-negative"),
    (edit("tau = 5.0", "obstacle_responsibility = 1.5"), "mpc.obstacle_responsibility",
     "must be between 0 and 1, got 1.5"),
    (edit("dt = 0.5", "dt = 100.0"), "mpc.dt", "must not exceed scenario.duration"),
    # huge values
    (edit("position = [-5.0, 4.0]", "position = [2e6, 4.0]"), "robots[0].position[0]",
     "must be within ±1e+06 m"),
    (edit("duration = 60.0", "duration = 1e6"), "scenario.duration",
     "must be between 1e-12 and 100000 s, got 1000000.0"),
    (edit("horizon = 20", "horizon = 5000"), "mpc.horizon",
     "must be between 1 and 1000 steps, got 5000"),
    (edit("velocity = [0.2, 0.0]", "velocity = [1e9, 0.0]"), "leader.velocity[0]",
     "must be within ±1000 m/s"),
    (edit("velocity = [-0.25, 0.0]", "velocity = [-0.25, 1e300]"), "obstacles[0].velocity[1]",
     "must be within ±1000 m/s"),
    (edit("duration = 60.0", "duration = 1" + "0" * 400), "scenario.duration",
     "must be finite"),
    # names and references
    (edit('name = "base"', 'name = ""'), "scenario.name", "must not be empty"),
    (edit('description = "two robots, one obstacle"', 'description = "two\\nlines"'),
     "scenario.description", "must hold printable characters only"),
    (edit2('name = "asr2"', 'name = "asr1"'), "robots[1].name",
     "duplicate robot name 'asr1' (also robots[0])"),
    (edit('neighbours = ["asr2"]', 'neighbours = ["asr9"]'), "robots[0].neighbours",
     "unknown robot 'asr9' (known: asr1, asr2)"),
    (edit('neighbours = ["asr2"]', 'neighbours = ["asr1"]'), "robots[0].neighbours",
     "names the robot itself ('asr1')"),
    (edit('neighbours = ["asr2"]', 'neighbours = ["asr2", "asr2"]'), "robots[0].neighbours",
     "lists 'asr2' twice"),
    (edit('name = "asr1"', 'name = "asr\\u0007"'), "robots[0].name", "printable characters"),
    (BASE.replace(ROBOTS, ""), "robots", "missing required key"),
    ("robots = []\n" + BASE.replace(ROBOTS, ""), "robots", "must list at least one robot"),
    (BASE + '\n[[obstacles]]\nname = "obstacle1"\nposition = [0.0, 9.0]\nradius = 0.2\n',
     "obstacles[1].name", "duplicate obstacle name 'obstacle1' (also obstacles[0])"),
    # model
    (edit('name = "asr"', 'name = "boat"'), "model.name",
     "must be one of asr, double_integrator, got string 'boat'"),
    (edit('name = "asr"', 'name = "asr"\n[model.params]\nwheels = 3'), "model.params.wheels",
     "unknown parameter of model 'asr'"),
    (edit('name = "asr"', 'name = "asr"\n[model.params]\nmass = -1.0'), "model.params.mass",
     "must be positive, got -1.0"),
    (edit('name = "asr"', 'name = "asr"\n[model.params]\nmass = nan'), "model.params.mass",
     "must be finite, got nan"),
    (edit('name = "asr"', 'name = "boat"\n[model.params]\nmass = 1.0'), "model.name",
     "must be one of asr, double_integrator, got string 'boat'"),
    (edit('name = "asr"', "name = 4"), "model.name",
     "must be one of asr, double_integrator, got 4"),
    # leader
    (edit('kind = "line"', 'kind = "spiral"'), "leader.kind",
     "must be one of line, circle, sine, waypoints, got string 'spiral'"),
    (edit('kind = "line"', 'kind = "lines"'), "leader.kind", "did you mean 'line'?"),
    (edit('kind = "line"\nstart = [0.0, 0.0]\nvelocity = [0.2, 0.0]',
          'kind = "sine"\nstart = [0.0, 0.0]\nvelocity = [0.0, 0.0]\namplitude = 1.0\n'
          "wavelength = 10.0"), "leader.velocity", "must be non-zero"),
    (edit('kind = "line"\nstart = [0.0, 0.0]\nvelocity = [0.2, 0.0]',
          'kind = "circle"\ncenter = [0.0, 0.0]\nradius = -4.0\nspeed = 0.2'),
     "leader.radius", "must be positive, got -4.0"),
    (edit('kind = "line"\nstart = [0.0, 0.0]\nvelocity = [0.2, 0.0]',
          'kind = "circle"\ncenter = [0.0, 0.0]\nradius = 4.0\nspeed = 0.2\nclockwise = "yes"'),
     "leader.clockwise", "must be true or false, got string 'yes'"),
    (edit('kind = "line"\nstart = [0.0, 0.0]\nvelocity = [0.2, 0.0]',
          'kind = "waypoints"\npoints = [[0.0, 0.0], [0.0, 0.0]]\nspeed = 0.2'),
     "leader.points[1]", "repeats points[0]"),
    (edit('kind = "line"\nstart = [0.0, 0.0]\nvelocity = [0.2, 0.0]',
          'kind = "waypoints"\npoints = [[0.0, 0.0], [1.0]]\nspeed = 0.2'),
     "leader.points", "must be an array of numbers, got an array of 2 items"),
    (edit('kind = "line"\nstart = [0.0, 0.0]\nvelocity = [0.2, 0.0]',
          'kind = "waypoints"\npoints = [[0.0, 0.0], [3e6, 0.0]]\nspeed = 0.2'),
     "leader.points", "must be within ±1e+06 m element-wise"),
    # solver and backend names: only the form is checked here
    (edit("tau = 5.0", 'solver = "OSQP"'), "mpc.solver", "must be a lower-case name"),
    (edit("tau = 5.0", 'solver = ""'), "mpc.solver", "must not be empty"),
    (edit("tau = 5.0", 'backend = "fast"'), "mpc.backend", "must be one of direct"),
]  # fmt: skip


def test_base_of_the_malformed_table_is_valid():
    s = scenario_from_toml(BASE, source="x.toml")
    assert s.robot_names == ("asr1", "asr2")
    assert s.mpc.weights.slack == 200.0


@pytest.mark.parametrize(
    ("text", "field", "phrase"), MALFORMED, ids=[f"{f}:{p[:30]}" for _, f, p in MALFORMED]
)
def test_malformed_scenario_gives_one_line_naming_source_and_field(text, field, phrase):
    with pytest.raises(ScenarioError) as excinfo:
        scenario_from_toml(text, source="x.toml")
    message = one_line_error(excinfo, "x.toml", field)
    assert phrase in message
    assert excinfo.value.field == field
    assert excinfo.value.source == "x.toml"


@pytest.mark.parametrize(
    ("text", "phrase"),
    [
        (edit("duration = 60.0", "duration = "), "invalid TOML at line 4, column 12: "),
        (edit("duration = 60.0", "duration = 60.0\nduration = 61.0"),
         "invalid TOML at line 5, column "),
        ("[scenario\n", "invalid TOML at line 1, column "),
        ("a = [1,\n", "invalid TOML at end of document: "),
        (b"\xef\xbb\xbf" + BASE.encode(), None),  # a byte-order mark is fine
        (BASE.encode() + b"\n# \xff\xfe\n", "not UTF-8 text (byte 0xff at offset"),
        (b"\x00\x01\x02", "invalid TOML"),
        (12, "expected TOML text (str or bytes), got int"),
        ("a" * 1_000_001, "too large"),
    ],
)  # fmt: skip
def test_whole_input_errors_name_only_the_source(text, phrase):
    if phrase is None:
        assert scenario_from_toml(text, source="x.toml").name == "base"
        return
    with pytest.raises(ScenarioError) as excinfo:
        scenario_from_toml(text, source="x.toml")
    message = one_line_error(excinfo, "x.toml", None)
    assert excinfo.value.field is None
    assert phrase in message


def test_load_scenario_reports_missing_and_unknown(tmp_path):
    with pytest.raises(ScenarioError) as excinfo:
        load_scenario(tmp_path / "missing.toml")
    assert str(excinfo.value) == f"{tmp_path / 'missing.toml'}: no such file"
    with pytest.raises(ScenarioError) as excinfo:
        load_scenario("missing.toml")
    assert str(excinfo.value) == "missing.toml: no such file"
    with pytest.raises(ScenarioError, match="is a directory"):
        load_scenario(tmp_path)
    with pytest.raises(ScenarioError) as excinfo:
        load_scenario("foo")
    message = str(excinfo.value)
    assert message.startswith("unknown scenario 'foo' (packaged: ")
    assert "paper_obstacles" in message
    assert "\n" not in message
    with pytest.raises(ScenarioError, match="did you mean 'paper_obstacles'"):
        load_scenario("paper_obstacle")
    with pytest.raises(ScenarioError, match="unknown scenario"):
        packaged_scenario_path("../scenario")
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * 1_000_001)
    with pytest.raises(ScenarioError, match="too large"):
        load_scenario(big)


def test_load_scenario_names_the_file_as_given(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(edit_obstacle("radius = 0.3", "radius = -0.3"))
    with pytest.raises(ScenarioError) as excinfo:
        load_scenario(str(path))
    assert str(excinfo.value) == f"{path}: obstacles[0].radius: must be positive, got -0.3"


# ------------------------------------------------------------------------------------------
# property tests: valid scenarios round-trip, corrupted ones raise ScenarioError only

coordinate = st.floats(-100.0, 100.0, allow_nan=False)
speed = st.floats(-2.0, 2.0, allow_nan=False)
point = st.tuples(coordinate, coordinate)
names = st.text(string.ascii_lowercase + string.digits + "_-", min_size=1, max_size=8)
printable = st.text(
    st.characters(codec="utf-8", exclude_categories=("Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp")),
    max_size=30,
).filter(str.isprintable)


@st.composite
def robot_lists(draw):
    robot_names = draw(st.lists(names, min_size=1, max_size=4, unique=True))
    robots = []
    for name in robot_names:
        radius = draw(st.floats(0.01, 1.0))
        others = [n for n in robot_names if n != name]
        robots.append(
            RobotSpec(
                name=name,
                position=draw(point),
                heading=draw(st.floats(-10.0, 10.0)),
                velocity=draw(st.tuples(speed, speed)),
                radius=radius,
                safety_radius=radius + draw(st.floats(0.0, 1.0)),
                offset=draw(point),
                neighbours=tuple(draw(st.permutations(others))[: draw(st.integers(0, 3))]),
            )
        )
    return tuple(robots)


def distinct_consecutive(points):
    return all(a != b for a, b in itertools.pairwise(points))


leaders = st.one_of(
    st.builds(LinePath, point, st.tuples(speed, speed)),
    st.builds(
        CirclePath,
        point,
        st.floats(0.01, 50.0),
        st.floats(0.0, 2.0),
        st.floats(-7.0, 7.0),
        st.booleans(),
    ),
    st.builds(
        SinePath,
        point,
        st.tuples(speed, speed).filter(lambda v: v != (0.0, 0.0)),
        st.floats(0.0, 5.0),
        st.floats(0.1, 50.0),
    ),
    st.builds(
        WaypointPath,
        st.lists(point, min_size=2, max_size=5).filter(distinct_consecutive),
        st.floats(0.01, 2.0),
        st.booleans(),
    ),
)

weights = st.builds(
    CostWeights,
    position=st.floats(0.0, 100.0),
    velocity=st.floats(0.0, 100.0),
    formation=st.floats(0.0, 100.0),
    input=st.floats(0.0, 1.0),
    regularisation=st.floats(0.0, 10.0),
    terminal=st.floats(0.1, 10.0),
    slack=st.floats(0.0, 1e4),
    slack_quadratic=st.floats(0.0, 10.0),
)

mpc_settings = st.builds(
    MPCSettings,
    horizon=st.integers(1, 60),
    dt=st.floats(0.01, 1.0),
    tau=st.floats(0.1, 20.0),
    weights=weights,
    avoid_obstacles=st.booleans(),
    avoid_robots=st.booleans(),
    obstacle_responsibility=st.floats(0.01, 1.0),
    robot_responsibility=st.floats(0.01, 1.0),
    max_iterations=st.integers(1, 5),
    iteration_tol=st.floats(1e-6, 1.0),
    substeps=st.integers(0, 8),
    solver=st.sampled_from(["auto", "osqp", "piqp", "daqp", "clarabel"]),
    backend=st.sampled_from(BACKEND_NAMES),
    fallback_solvers=st.lists(st.sampled_from(["piqp", "osqp", "proxqp"])).map(tuple),
    time_limit=st.none() | st.floats(1e-3, 10.0),
    halfplane_slots=st.integers(0, 20),
)

obstacle_lists = st.lists(
    st.builds(
        ObstacleSpec,
        name=names,
        position=point,
        velocity=st.tuples(speed, speed),
        radius=st.floats(0.01, 2.0),
    ),
    max_size=4,
    unique_by=lambda o: o.name,
).map(tuple)

models = st.builds(
    ModelSpec,
    st.sampled_from(MODEL_NAMES),
    st.fixed_dictionaries({}, optional={"mass": st.floats(0.1, 10.0)}),
)

scenarios = st.builds(
    Scenario,
    name=names,
    description=printable,
    duration=st.floats(1.0, 1000.0),
    model=models,
    mpc=mpc_settings,
    leader=leaders,
    robots=robot_lists(),
    obstacles=obstacle_lists,
)


@HYPOTHESIS
@given(scenarios)
def test_generated_scenarios_round_trip_through_toml(scenario):
    text = scenario.to_toml()
    again = scenario_from_toml(text, source="generated.toml")
    assert again == scenario
    assert again.to_toml() == text


def check_scenario_or_error(load):
    """A load either succeeds (and the result round-trips) or raises a one-line ScenarioError."""
    try:
        scenario, error = load(), None
    except ScenarioError as exc:
        scenario, error = None, exc
    if error is not None:
        message = str(error)
        assert "\n" not in message
        assert message.startswith("c.toml: ")
        assert "internal error" not in message
    else:
        assert scenario_from_toml(scenario.to_toml()) == scenario


def leaf_paths(data, path=()):
    """Every (path, value) of a nested dict/list, with scalars and arrays of scalars as leaves."""
    if isinstance(data, dict):
        for key, value in data.items():
            yield from leaf_paths(value, (*path, key))
    elif isinstance(data, list) and data and isinstance(data[0], (dict, list)):
        for k, value in enumerate(data):
            yield from leaf_paths(value, (*path, k))
    elif isinstance(data, list):
        for k, value in enumerate(data):
            yield (*path, k), value
    else:
        yield path, data


def field_name(path):
    text = ""
    for part in path:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else part)
    return text


def set_at(data, path, value):
    target = data
    for part in path[:-1]:
        target = target[part]
    target[path[-1]] = value


CORRUPTION_BASES = {name: load_scenario(name).to_dict() for name in PACKAGED}
NUMERIC_LEAVES = {
    name: [
        p for p, v in leaf_paths(data) if isinstance(v, (int, float)) and not isinstance(v, bool)
    ]
    for name, data in CORRUPTION_BASES.items()
}
REQUIRED = {
    ("scenario",), ("model",), ("leader",), ("robots",),
    ("scenario", "name"), ("scenario", "duration"), ("model", "name"), ("leader", "kind"),
}  # fmt: skip
REQUIRED_ROBOT = {"name", "position", "radius", "safety_radius", "offset"}
REQUIRED_OBSTACLE = {"position", "radius"}

not_a_number = st.sampled_from(
    [math.nan, math.inf, -math.inf, "1.0", True, [1.0], {"x": 1.0}, "", 10**400]
)


@HYPOTHESIS
@given(st.sampled_from(PACKAGED), st.data(), not_a_number)
def test_a_number_replaced_by_nan_inf_or_another_type_is_reported_at_its_path(name, data, bad):
    path = data.draw(st.sampled_from(NUMERIC_LEAVES[name]))
    corrupted = copy.deepcopy(CORRUPTION_BASES[name])
    set_at(corrupted, path, bad)
    with pytest.raises(ScenarioError) as excinfo:
        scenario_from_dict(corrupted, source="c.toml")
    message = one_line_error(excinfo, "c.toml", field_name(path))
    assert "internal error" not in message


def required_paths(data):
    paths = set(REQUIRED)
    kind = data["leader"]["kind"]
    from vompc_edu.formation import LEADER_KINDS

    cls = LEADER_KINDS[kind]
    paths |= {("leader", p) for p in cls.parameters if p not in cls.defaults}
    for k in range(len(data["robots"])):
        paths |= {("robots", k, key) for key in REQUIRED_ROBOT}
    for k in range(len(data.get("obstacles", []))):
        paths |= {("obstacles", k, key) for key in REQUIRED_OBSTACLE}
    return sorted(paths, key=str)


@HYPOTHESIS
@given(st.sampled_from(PACKAGED), st.data())
def test_a_deleted_required_key_is_reported_as_missing(name, data):
    base = CORRUPTION_BASES[name]
    path = data.draw(st.sampled_from(required_paths(base)))
    corrupted = copy.deepcopy(base)
    target = corrupted
    for part in path[:-1]:
        target = target[part]
    del target[path[-1]]
    with pytest.raises(ScenarioError) as excinfo:
        scenario_from_dict(corrupted, source="c.toml")
    assert "missing required key" in one_line_error(excinfo, "c.toml", field_name(path))


toml_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=10) | st.dates(),
    lambda children: (
        st.lists(children, max_size=3) | st.dictionaries(st.text(max_size=5), children, max_size=3)
    ),
    max_leaves=6,
)


@HYPOTHESIS
@given(st.sampled_from(PACKAGED), st.data(), toml_values)
def test_any_value_anywhere_gives_a_scenario_or_a_scenario_error(name, data, value):
    base = CORRUPTION_BASES[name]
    paths = [p for p, _ in leaf_paths(base)]
    path = data.draw(st.sampled_from(paths))
    corrupted = copy.deepcopy(base)
    action = data.draw(st.sampled_from(["replace", "delete", "add"]))
    if action == "replace":
        set_at(corrupted, path, value)
    elif action == "delete":
        target = corrupted
        for part in path[:-1]:
            target = target[part]
        del target[path[-1]]
    else:
        target = corrupted
        for part in path[:-1]:
            target = target[part]
        if isinstance(target, dict):
            target[data.draw(st.text(max_size=8))] = value
        else:
            target.append(value)
    check_scenario_or_error(lambda: scenario_from_dict(corrupted, source="c.toml"))


TEXT_BASES = {name: packaged_scenario_path(name).read_bytes() for name in PACKAGED}


@HYPOTHESIS
@given(
    st.sampled_from(PACKAGED),
    st.lists(
        st.tuples(
            st.sampled_from(["flip", "insert", "delete"]),
            st.integers(0),
            st.binary(min_size=1, max_size=4),
        ),
        min_size=1,
        max_size=4,
    ),
)
def test_random_byte_corruption_gives_a_scenario_or_a_scenario_error(name, edits):
    raw = bytearray(TEXT_BASES[name])
    for action, where, payload in edits:
        k = where % len(raw)
        if action == "flip":
            raw[k : k + len(payload)] = payload
        elif action == "insert":
            raw[k:k] = payload
        else:
            del raw[k : k + len(payload)]
    check_scenario_or_error(lambda: scenario_from_toml(bytes(raw), source="c.toml"))


def test_tomli_w_and_our_writer_agree_on_the_data():
    """Our writer keeps arrays on one line; the parsed data must equal tomli_w's."""
    import tomllib

    for name in PACKAGED:
        s = load_scenario(name)
        text = s.to_toml()
        assert tomllib.loads(text) == tomllib.loads(tomli_w.dumps(s.to_dict()))
        assert Path(packaged_scenario_path(name)).read_text().count("[[robots]]") == len(s.robots)


@pytest.mark.parametrize("name", PACKAGED)
def test_scenarios_survive_pickling_and_deep_copies(name):
    s = load_scenario(name).replace(model=ModelSpec("asr", {"mass": 2.0}))
    assert pickle.loads(pickle.dumps(s)) == s
    assert copy.deepcopy(s) == s
    assert pickle.loads(pickle.dumps(s.leader)).position(3.0).tolist() == (
        s.leader.position(3.0).tolist()
    )


def test_scenario_from_dict_accepts_python_tuples_for_arrays():
    data = load_scenario("head_on").to_dict()
    data["robots"][0]["position"] = (-4.0, 0.0)
    data["obstacles"] = tuple(data["obstacles"])
    assert scenario_from_dict(data) == load_scenario("head_on")


DOC = Path(__file__).resolve().parents[1] / "docs" / "scenario-format.md"


def documented_example():
    text = DOC.read_text()
    start = text.index("```toml\n") + len("```toml\n")
    return text[start : text.index("```", start)]


def test_documented_example_is_a_valid_scenario_with_every_key():
    s = scenario_from_toml(documented_example(), source="doc.toml")
    assert s.name == "paper_obstacles"
    assert s.mpc == MPCSettings()  # the example writes out the defaults
    text = documented_example()
    assert "[mpc.weights]" in text
    settings_keys = [f for f in MPCSettings.__dataclass_fields__ if f != "weights"]
    for f in [*settings_keys, *CostWeights.__dataclass_fields__]:
        assert f"{f} = " in text, f
    for f in [*RobotSpec.__dataclass_fields__, *ObstacleSpec.__dataclass_fields__]:
        assert f"{f} = " in text, f
