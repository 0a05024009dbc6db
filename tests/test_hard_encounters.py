"""Hard encounters in closed loop: each case edits a packaged scenario into a situation a
controller cannot take for granted, runs it, and checks what the run and its metrics say.

The cases: a robot starting inside an obstacle (off its centre, and exactly on it at rest,
where the escape direction is a tie), robots starting at one point (the same tie between
robots), obstacles faster than the robot's top speed (crossing and overtaking, seen in
time or too close to do anything), an obstacle parked on the leader's path, a formation
slot inside an obstacle, and an obstacle coming from behind below the top speed.

Oracles:

* a brute-force distance computation on the logged robot positions, sample by sample and
  along the straight segment between two samples, against the obstacles' paths
  `p(0) + v t` from the scenario itself (not the log's obstacle records): its contact
  pairs, contact samples and minimum distances must equal `compute_metrics`';
* where a collision can be avoided, there is none by that computation, and the formation
  MPC without OCA rows (`controller="mpc"`) collides on the same scenario, so the case is
  a real threat; where it cannot (a robot starting inside an obstacle, an obstacle on top
  of the robot at ten times its top speed), the collision is in the metrics, the robot
  gets out and stays out;
* every state and input finite and within the bound, every status a known one, status and
  fallback kind consistent, and the soft OCA rows keep every QP feasible (no fallback).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math

import numpy as np
import pytest
from test_sim import min_clearance, summary

from vompc_edu.backends.daqp import DAQP_STATUS
from vompc_edu.metrics import compute_metrics
from vompc_edu.mpc import FALLBACK_KINDS
from vompc_edu.scenario import ObstacleSpec, Scenario, load_scenario
from vompc_edu.sim import Simulation

HEAD_ON = load_scenario("head_on")
"""One ASR and its leader along y = 0 from x = -4 m at 0.2 m/s; its obstacle is replaced."""
FAST_CROSSING = load_scenario("fast_crossing")
FORMATION = load_scenario("paper_formation")
"""Three ASRs at rest, fully connected, a triangle behind a leader along y = 2.5 m."""
TOP_SPEED = HEAD_ON.build_model().max_speed()
"""0.47 m/s: the ASR along a body axis at its input bound."""

KNOWN_STATUSES = {
    "solved",
    "infeasible",
    "max_iter",
    "time_limit",
    "non_finite_input",
    "non_finite_output",
    "infeasible_point",
    "no_solution",
    "inaccurate",
    "numerics",
    *DAQP_STATUS.values(),
}
"""What a solver unit reports (`vompc_edu.backends.QPSolution.status`), bar `"error: ..."`."""


def with_robot(scenario: Scenario, k: int, **changes) -> Scenario:
    robots = list(scenario.robots)
    robots[k] = dataclasses.replace(robots[k], **changes)
    return scenario.replace(robots=tuple(robots))


def with_obstacle(scenario: Scenario, position, velocity=(0.0, 0.0), radius=0.35) -> Scenario:
    return scenario.with_obstacles(
        [ObstacleSpec(name="hazard", position=position, velocity=velocity, radius=radius)]
    )


def formation_slot(scenario: Scenario, k: int, t: float = 0.0) -> np.ndarray:
    return scenario.slot_positions(np.array([t]))[0, k]


STILL_LEADER = FORMATION.replace(leader=FORMATION.leader.replace(velocity=[0.0, 0.0]))
PASS_TIME = 20.05
"""[s] the 10 m/s crossing obstacle is on the robot's line half-way between two samples."""

CASES: dict[str, tuple[Scenario, float]] = {
    # the robot, moving at 0.2 m/s, starts 0.11 m from the centre of a still obstacle
    "inside_off_centre": (with_obstacle(HEAD_ON, [-4.1, 0.05]), 30.0),
    # on the centre, at rest: p_rel = 0 and v_rel = 0, every escape direction ties
    "inside_at_centre_at_rest": (
        with_obstacle(with_robot(HEAD_ON, 0, velocity=[0.0, 0.0]), [-4.0, 0.0]),
        30.0,
    ),
    # asr3 on asr1, both at rest with the same heading: the same tie between two robots
    "two_robots_at_one_point": (
        with_robot(FORMATION, 2, position=FORMATION.robots[0].position),
        30.0,
    ),
    "three_robots_at_one_point": (
        with_robot(
            with_robot(FORMATION, 1, position=FORMATION.robots[0].position),
            2,
            position=FORMATION.robots[0].position,
        ),
        30.0,
    ),
    # across the robot's path at 1 m/s, twice the top speed; on it at t = 20 s
    "crossing_at_twice_top_speed": (
        with_obstacle(FAST_CROSSING, [0.0, -20.0], [0.0, 1.0]),
        40.0,
    ),
    # at 10 m/s: the robot's line is crossed within one sample interval (0.1 s)
    "crossing_at_10_m_s": (
        with_obstacle(FAST_CROSSING, [0.3, -10.0 * PASS_TIME], [0.0, 10.0]),
        30.0,
    ),
    # from behind at 1 m/s, on the robot at t = 25 s
    "overtaking_at_twice_top_speed": (with_obstacle(HEAD_ON, [-24.0, 0.0], [1.0, 0.0]), 40.0),
    # from behind at 10 m/s, 1.5 m away at the start: in contact after 0.1 s
    "overtaking_at_10_m_s_too_close": (with_obstacle(HEAD_ON, [-5.5, 0.0], [10.0, 0.0]), 20.0),
    # still, on the leader's line, reached at t = 20 s
    "parked_on_the_path": (with_obstacle(HEAD_ON, [0.0, 0.0]), 45.0),
    # still, on the leader's line (reached at t = 30 s) between asr1's and asr2's lanes,
    # 0.4 m from asr3's
    "parked_in_the_formation": (with_obstacle(FORMATION, [3.0, 2.5]), 60.0),
    # the leader stands still, and asr1's slot is the centre of a still obstacle
    "slot_inside_an_obstacle": (
        with_obstacle(STILL_LEADER, list(formation_slot(STILL_LEADER, 0))),
        40.0,
    ),
    # from behind at 0.4 m/s: below the top speed, twice the leader's
    "from_behind_below_top_speed": (with_obstacle(HEAD_ON, [-8.0, 0.0], [0.4, 0.0]), 45.0),
}
AVOIDABLE = (
    "crossing_at_twice_top_speed",
    "crossing_at_10_m_s",
    "overtaking_at_twice_top_speed",
    "parked_on_the_path",
    "parked_in_the_formation",
    "slot_inside_an_obstacle",
    "from_behind_below_top_speed",
)
INSIDE = ("inside_off_centre", "inside_at_centre_at_rest")
AT_ONE_POINT = ("two_robots_at_one_point", "three_robots_at_one_point")


@functools.cache
def run(case: str, controller: str = "vompc"):
    scenario, duration = CASES[case]
    log = Simulation(scenario, controller).run(duration)
    return log, compute_metrics(log)


# ------------------------------------------------------------------------- brute force


def segment_distance(a, b) -> float:
    """Smallest |a + s (b - a)| over s in [0, 1]: relative positions at two instants."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    length2 = dx * dx + dy * dy
    s = 0.0 if length2 == 0.0 else min(1.0, max(0.0, -(a[0] * dx + a[1] * dy) / length2))
    return math.hypot(a[0] + s * dx, a[1] + s * dy)


@dataclasses.dataclass
class Contacts:
    """Brute-force distances of one run."""

    obstacle_min: np.ndarray
    """`(n, n_obs)` smallest centre distance, at the samples and between them [m]."""
    robot_min: dict[tuple[int, int], float]
    sample_contact: np.ndarray
    """`(samples,)` whether any pair is in contact at the sample."""
    obstacle_contact: np.ndarray
    """`(samples, n, n_obs)` robot-obstacle contact at the samples."""
    robot_contact: dict[tuple[int, int], np.ndarray]
    obstacle_pairs: int
    robot_pairs: int
    obstacle_pairs_at_samples: int


def brute_force(scenario: Scenario, log) -> Contacts:
    a = log.arrays()
    times, positions = a["sample_times"], a["sample_positions"]
    n, m, count = len(scenario.robots), len(scenario.obstacles), len(times)
    body = [r.radius for r in scenario.robots]
    obstacles = [
        [np.asarray(o.position) + t * np.asarray(o.velocity) for t in times]
        for o in scenario.obstacles
    ]
    obstacle_min = np.full((n, m), math.inf)
    obstacle_contact = np.zeros((count, n, m), dtype=bool)
    pairs = [(i, k) for i in range(n) for k in range(i + 1, n)]
    robot_min = dict.fromkeys(pairs, math.inf)
    robot_contact = {p: np.zeros(count, dtype=bool) for p in pairs}
    for s in range(count):
        for i in range(n):
            for j, path in enumerate(obstacles):
                rel = positions[s, i] - path[s]
                d = math.hypot(*rel)
                if s:
                    d = min(d, segment_distance(positions[s - 1, i] - path[s - 1], rel))
                obstacle_min[i, j] = min(obstacle_min[i, j], d)
                contact = body[i] + scenario.obstacles[j].radius
                obstacle_contact[s, i, j] = math.hypot(*rel) < contact
            for k in range(i + 1, n):
                rel = positions[s, i] - positions[s, k]
                d = math.hypot(*rel)
                robot_contact[i, k][s] = d < body[i] + body[k]
                if s:
                    d = min(d, segment_distance(positions[s - 1, i] - positions[s - 1, k], rel))
                robot_min[i, k] = min(robot_min[i, k], d)
    contact_obs = np.array(body)[:, None] + np.array([o.radius for o in scenario.obstacles])
    sample_contact = obstacle_contact.any(axis=(1, 2))
    for flags in robot_contact.values():
        sample_contact |= flags
    return Contacts(
        obstacle_min=obstacle_min,
        robot_min=robot_min,
        sample_contact=sample_contact,
        obstacle_contact=obstacle_contact,
        robot_contact=robot_contact,
        obstacle_pairs=int(np.count_nonzero(obstacle_min < contact_obs)),
        robot_pairs=sum(d < body[i] + body[k] for (i, k), d in robot_min.items()),
        obstacle_pairs_at_samples=int(np.count_nonzero(obstacle_contact.any(axis=0))),
    )


@functools.cache
def contacts(case: str, controller: str = "vompc") -> Contacts:
    return brute_force(CASES[case][0], run(case, controller)[0])


# --------------------------------------------------------------------- every case


@pytest.mark.parametrize("case", list(CASES))
def test_every_case_runs_finite_within_bounds_with_clear_statuses(case):
    log, m = run(case)
    a = log.arrays()
    assert log.n_steps == round(CASES[case][1] / CASES[case][0].mpc.dt)
    for key in ("states", "inputs", "predictions", "sample_positions", "objective"):
        assert np.all(np.isfinite(a[key])), key
    bound = np.asarray(log.meta["input_bound"])
    assert np.all(np.abs(a["inputs"]) <= bound + 1e-9)
    statuses = set(a["status"].reshape(-1))
    assert statuses <= KNOWN_STATUSES, statuses
    assert set(a["fallback"].reshape(-1)) <= set(FALLBACK_KINDS)
    # one QP per step: the step's input is the chosen solver's exactly when it solved
    assert np.array_equal(a["status"] == "solved", a["fallback"] == "none")
    # the OCA rows are soft: even where no input meets them the QP stays feasible
    assert m.fallbacks == 0, m.fallback_counts
    assert m.status_counts == {"solved": a["status"].size}
    json.dumps(m.to_dict(), allow_nan=False)  # the report holds no NaN


@pytest.mark.parametrize("case", list(CASES))
def test_metrics_count_what_brute_force_counts(case):
    _, m = run(case)
    c = contacts(case)
    assert m.obstacle_collisions == c.obstacle_pairs
    assert m.robot_collisions == c.robot_pairs
    assert m.collision_samples == int(np.count_nonzero(c.sample_contact))
    assert np.allclose(m.min_obstacle_distance, c.obstacle_min, rtol=0, atol=1e-12)
    if c.robot_min:
        assert m.min_robot_distance == pytest.approx(min(c.robot_min.values()), abs=1e-12)


# ------------------------------------------------------------------ avoidable cases


@pytest.mark.parametrize("case", AVOIDABLE)
def test_an_avoidable_encounter_is_avoided_where_the_mpc_without_vo_collides(case):
    c, baseline = contacts(case), contacts(case, "mpc")
    vompc, mpc = run(case)[1], run(case, "mpc")[1]
    print(f"\n{case}: clearance vompc {min_clearance(vompc):.3f} m, mpc {min_clearance(mpc):.3f} m")
    assert c.obstacle_pairs == c.robot_pairs == 0, summary(vompc)
    assert baseline.obstacle_pairs > 0, summary(mpc)
    assert mpc.obstacle_collisions == baseline.obstacle_pairs


@pytest.mark.parametrize(
    "case",
    [c for c in AVOIDABLE if c not in ("slot_inside_an_obstacle", "parked_in_the_formation")],
)
def test_after_an_avoided_encounter_the_robot_is_back_on_its_slot(case):
    _, m = run(case)
    assert np.max(m.final_tracking_error) < 0.01
    assert np.max(m.tracking_error) > 0.1  # it did leave the slot to avoid


def test_the_formation_parts_round_an_obstacle_parked_between_its_lanes_and_closes():
    _, m = run("parked_in_the_formation")
    assert np.max(m.final_tracking_error) < 0.01
    assert m.min_robot_clearance > 0


def test_a_10_m_s_obstacle_crossing_between_two_samples_is_counted_for_the_mpc_without_vo():
    """No sample of the MPC run is in contact: the obstacle is 0.58 m from the robot's centre
    at the samples just before and after it crosses (contact 0.5 m), 0.3 m in between."""
    baseline, m = contacts("crossing_at_10_m_s", "mpc"), run("crossing_at_10_m_s", "mpc")[1]
    assert baseline.obstacle_pairs_at_samples == 0
    assert m.collision_samples == 0
    assert m.obstacle_collisions == baseline.obstacle_pairs == 1
    assert m.min_obstacle_distance[0, 0] == pytest.approx(0.3, abs=0.01)


def test_a_slot_inside_an_obstacle_is_not_reached_the_robot_holds_outside():
    """asr1's slot is the obstacle's centre: the robot comes to the edge of its safe disc
    and stays by it, outside. It does not come to rest there: every point of that circle
    is as near to the slot as any other, and the robot slides round it (up to 1.06 m from
    the centre, measured), the formation pulling asr2 and asr3 up to 0.18 m off theirs."""
    log, m = run("slot_inside_an_obstacle")
    scenario = CASES["slot_inside_an_obstacle"][0]
    a = log.arrays()
    obstacle = scenario.obstacles[0]
    contact = scenario.robots[0].radius + obstacle.radius
    vo_disc = scenario.robots[0].safety_radius + obstacle.radius
    slot = formation_slot(scenario, 0)
    assert np.allclose(slot, obstacle.position)
    distance = np.linalg.norm(a["sample_positions"][:, 0] - obstacle.position, axis=1)
    assert np.min(m.min_obstacle_clearance[0]) >= 0.0
    assert np.min(contacts("slot_inside_an_obstacle").obstacle_min) >= contact
    # the soft rows keep most of the safety margin (0.15 m beyond the contact distance)
    assert distance.min() > contact + 0.5 * (vo_disc - contact)
    assert np.min(m.tracking_error[:, 0]) >= contact  # never at its slot
    # after arriving it keeps by the obstacle, trying to reach the slot
    arrived = a["sample_times"] >= 10.0
    assert distance[arrived].max() < vo_disc + 0.6
    assert np.max(m.tracking_error[m.times >= 20.0, 1:]) < 0.3
    # the MPC without OCA rows drives onto the slot
    assert run("slot_inside_an_obstacle", "mpc")[1].final_tracking_error[0] < 0.01


# ---------------------------------------------------------------- unavoidable cases


@pytest.mark.parametrize("case", INSIDE)
def test_a_robot_starting_inside_an_obstacle_is_counted_and_gets_out_for_good(case):
    log, m = run(case)
    c = contacts(case)
    contact = c.obstacle_contact[:, 0, 0]
    scenario = CASES[case][0]
    robot, obstacle = scenario.robots[0], scenario.obstacles[0]
    start = np.linalg.norm(log.arrays()["sample_positions"][0, 0] - obstacle.position)
    assert start < robot.radius + obstacle.radius
    assert m.obstacle_distance[0, 0, 0] == pytest.approx(start, abs=1e-12)
    assert contact[0]  # the first sample is a collision ...
    assert m.obstacle_collisions == 1
    assert m.collision_samples == int(np.count_nonzero(contact)) >= 1
    # ... and so are the next ones until the robot is out, and none after
    out = int(np.argmin(contact))
    assert out > 0
    assert not contact[out:].any()
    times = log.arrays()["sample_times"]
    assert times[out] <= 3.0
    # the robot knows: the first row of its only source takes slack at the first step
    assert log.arrays()["slack_first"][0, 0] > 0
    # the distance grows out of the obstacle and ends beyond the VO disc
    distance = m.obstacle_distance[:, 0, 0]
    assert np.all(np.diff(distance[: out + 1]) > 0)
    vo_disc = robot.safety_radius + obstacle.radius
    assert distance[-1] > vo_disc
    # the OCA rows push it out sooner than the formation objective alone
    baseline = contacts(case, "mpc").obstacle_contact[:, 0, 0]
    assert int(np.argmin(baseline)) > out


@pytest.mark.parametrize("case", AT_ONE_POINT)
def test_robots_starting_at_one_point_are_counted_and_separate(case):
    log, m = run(case)
    c = contacts(case)
    together = [pair for pair, flags in c.robot_contact.items() if flags[0]]
    assert together  # the robots at one point are in contact at the first sample
    assert m.robot_collisions == len(together)
    for pair in together:
        flags = c.robot_contact[pair]
        apart = int(np.argmin(flags))
        assert apart > 0
        assert not flags[apart:].any(), pair  # separated for good
    # every robot ends on its slot, the discs of their safe radii apart
    assert np.max(m.final_tracking_error) < 0.01
    positions = log.arrays()["sample_positions"][-1]
    safe = [r.safety_radius for r in CASES[case][0].robots]
    for i, k in c.robot_contact:
        assert np.linalg.norm(positions[i] - positions[k]) > safe[i] + safe[k]


def test_an_obstacle_at_ten_times_the_top_speed_too_close_to_avoid_is_reported():
    case = "overtaking_at_10_m_s_too_close"
    log, m = run(case)
    c = contacts(case)
    assert 10.0 > 10 * TOP_SPEED
    assert m.obstacle_collisions == c.obstacle_pairs == 1
    assert m.collision_samples == int(np.count_nonzero(c.sample_contact)) > 0
    assert np.min(m.min_obstacle_clearance) < 0
    # it is gone within a second; the robot is back on its slot at the end
    hit = np.flatnonzero(c.obstacle_contact[:, 0, 0])
    assert log.arrays()["sample_times"][hit[-1]] < 1.0
    assert np.max(m.final_tracking_error) < 0.01


@pytest.mark.parametrize("controller", ["vompc", "orca"])
def test_two_robots_at_one_point_at_rest_get_opposite_rows(controller):
    """At one point with no relative velocity every escape direction is equally short; the
    two robots of the pair break the tie in opposite directions, so their reciprocal rows
    push them apart rather than the same way."""
    scenario, _ = CASES["two_robots_at_one_point"]
    sim = Simulation(scenario, controller)
    results = sim.make_step()
    together = [0, 2]
    normals = {}
    for i in together:
        other = together[1 - together.index(i)]
        hp = results[i].halfplanes
        m = hp.sources.index(("robot", other))
        np.testing.assert_array_equal(hp.relative_position[0, m], 0.0)
        np.testing.assert_array_equal(hp.relative_velocity[0, m], 0.0)
        normals[i] = hp.normals[0, m]
    np.testing.assert_allclose(normals[0], -normals[2], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(normals[0]), 1.0)
