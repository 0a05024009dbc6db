"""Metrics of a run on hand-made logs whose distances and collisions are known exactly.

Oracles: closed-form distances of straight-line motions (the minimum falls on a sample
instant by construction, or between two samples where a fast obstacle passes through),
a brute-force double loop over samples, robots and obstacles on a random log, and the
closed-form closest approach of its straight-line motions over the whole run.
"""

from __future__ import annotations

import json
import math
from itertools import combinations

import numpy as np
import pytest

from vompc_edu.metrics import compute_metrics, encounter_mask, shape_error
from vompc_edu.sim import SAMPLES_PER_PERIOD, SimLog

S = SAMPLES_PER_PERIOD
DT = 1.0
K = 4
"""Hand-made logs: `K` periods of `DT` [s], `S` position samples per period."""


def make_log(robot_path, obstacles, *, radii, slots=None, offsets=None, neighbours=None):
    """A `SimLog` from exact motions.

    `robot_path(t) -> (n, 2)` positions; `obstacles` a list of `(p0, v, r)` moving at constant
    velocity; `slots(t) -> (n, 2)` formation slots (default: the positions themselves).
    """
    n = len(radii)
    times = np.arange(K + 1) * DT
    sample_times = np.arange(K * S + 1) * DT / S
    slots = slots or robot_path
    meta = {
        "scenario": "hand-made",
        "controller": "test",
        "radii": list(radii),
        "safety_radii": [2 * r for r in radii],
        "input_bound": [1.0, 1.0],
        "dt": DT,
        "samples_per_period": S,
        "neighbours": neighbours or [[] for _ in range(n)],
        "offsets": offsets or [[0.0, 0.0]] * n,
        "robots": [f"r{i}" for i in range(n)],
    }
    log = SimLog(meta=meta)
    r = log.records
    for t in times:
        p = robot_path(t)
        r["times"].append(float(t))
        r["states"].append(np.concatenate([p, np.zeros((n, 2))], axis=1))
        r["leader"].append(np.zeros(2))
        r["slots"].append(slots(t))
        r["obstacle_positions"].append(
            np.array([p0 + np.asarray(v) * t for p0, v, _ in obstacles]).reshape(-1, 2)
        )
        r["obstacle_velocities"].append(np.array([v for _, v, _ in obstacles]).reshape(-1, 2))
        r["obstacle_radii"].append(np.array([rad for _, _, rad in obstacles], dtype=float))
    rng = np.random.default_rng(0)
    for k in range(K):
        r["inputs"].append(rng.uniform(-0.7, 0.7, (n, 2)))
        r["predictions"].append(np.zeros((n, 3, 4)))
        r["halfplane_normals"].append(np.zeros((n, 2, 0, 2)))
        r["halfplane_offsets"].append(np.zeros((n, 2, 0)))
        r["status"].append(["solved"] * n)
        r["fallback"].append(["none"] * n)
        r["solver"].append(["daqp"] * n)
        r["solve_time"].append([1e-3 * (k + 1)] * n)
        r["build_time"].append([2e-4] * n)
        r["slack"].append([0.0] * n)
        r["objective"].append([1.0] * n)
        r["iterations"].append([1] * n)
    r["sample_times"].extend(sample_times.tolist())
    r["sample_positions"].extend(robot_path(t) for t in sample_times)
    return log


def three_robots(t):
    """Robot 0 along y = 0, robot 1 along y = 5, robot 2 towards robot 0 along y = 0.25."""
    return np.array([[t, 0.0], [t, 5.0], [4.0 - t, 0.25]])


OBSTACLES = [(np.array([4.0, -0.4]), [-1.0, 0.0], 0.3), (np.array([10.0, 10.0]), [0.0, 0.0], 0.5)]
RADII = [0.15, 0.15, 0.15]


@pytest.fixture
def known():
    log = make_log(
        three_robots,
        OBSTACLES,
        radii=RADII,
        slots=lambda t: three_robots(t) + np.array([[0.3, 0.4], [0.0, 0.0], [0.1 * t, 0.0]]),
        offsets=[[0.0, 0.0], [0.0, 4.0], [0.0, 0.0]],
        neighbours=[[1], [0], []],
    )
    return log, compute_metrics(log)


def test_distances_and_collisions_of_known_motions(known):
    _, m = known
    # Closed forms: every minimum falls on t = 2 s or an end of the run (sample instants).
    expected_obs = np.array(
        [
            [0.4, math.hypot(6.0, 10.0)],  # robot 0 meets obstacle 0 at t = 2 s
            [5.4, math.hypot(6.0, 5.0)],
            [0.65, math.hypot(6.0, 9.75)],  # robot 2 keeps 0.65 m from obstacle 0
        ]
    )
    assert np.allclose(m.min_obstacle_distance, expected_obs, atol=1e-12)
    sums = np.array(RADII)[:, None] + np.array([0.3, 0.5])[None, :]
    assert np.allclose(m.min_obstacle_clearance, expected_obs - sums, atol=1e-12)
    assert m.min_robot_distance == pytest.approx(0.25)  # robots 0 and 2 at t = 2 s
    assert m.min_robot_clearance == pytest.approx(0.25 - 0.3)
    assert m.obstacle_collisions == 1  # robot 0 with obstacle 0 (0.4 < 0.45)
    assert m.robot_collisions == 1  # robots 0 and 2 (0.25 < 0.3)
    assert m.collisions == 2
    # Only the sample at t = 2 s is inside either contact distance (neighbours are 0.2 s
    # away, where the distances are sqrt(0.4^2 + 0.16) > 0.45 and sqrt(0.4^2 + 0.0625) > 0.3).
    assert m.collision_samples == 1
    assert m.obstacle_distance.shape == (K * S + 1, 3, 2)
    assert m.robot_distance.shape == (K * S + 1, 3, 3)
    assert np.all(np.isinf(m.robot_distance[:, [0, 1, 2], [0, 1, 2]]))


def test_tracking_and_formation_errors_of_known_motions(known):
    _, m = known
    t = np.arange(K + 1) * DT
    assert np.allclose(m.tracking_error[:, 0], 0.5)  # |(0.3, 0.4)|
    assert np.allclose(m.tracking_error[:, 1], 0.0)
    assert np.allclose(m.tracking_error[:, 2], 0.1 * t)
    assert np.allclose(m.final_tracking_error, [0.5, 0.0, 0.4])
    assert np.allclose(m.mean_tracking_error, [0.5, 0.0, 0.2])
    # p0 - p1 - (d0 - d1) = (0, -5) - (0, -4): one metre for both neighbours, none for 2.
    assert np.allclose(m.formation_error[:, :2], 1.0)
    assert np.allclose(m.formation_error[:, 2], 0.0)
    assert np.allclose(m.final_formation_error, [1.0, 1.0, 0.0])


def test_inputs_slack_statuses_and_times(known):
    log, m = known
    a = log.arrays()
    assert m.max_abs_input == pytest.approx(float(np.max(np.abs(a["inputs"]))))
    assert m.input_bound == 1.0
    assert m.slack_total == 0.0
    assert m.steps_with_slack == 0
    assert m.status_counts == {"solved": K * 3}
    assert m.fallback_counts == {"none": K * 3, "backend": 0, "shifted_plan": 0, "brake": 0}
    assert m.fallbacks == 0
    assert m.solve_time_median == pytest.approx(np.median(1e-3 * np.arange(1, K + 1)))
    assert m.solve_time_max == pytest.approx(1e-3 * K)
    assert m.build_time_median == pytest.approx(2e-4)
    assert m.duration == pytest.approx(K * DT)


def test_fallbacks_and_slack_are_counted_by_kind(known):
    log, _ = known
    r = log.records
    r["fallback"][1] = ["backend", "brake", "none"]
    r["fallback"][3] = ["shifted_plan", "brake", "none"]
    r["status"][1] = ["max_iter", "infeasible", "solved"]
    r["slack"][2] = [0.0, 0.25, 0.5]
    log._cache = None
    m = compute_metrics(log)
    assert m.fallback_counts == {"none": 8, "backend": 1, "shifted_plan": 1, "brake": 2}
    assert m.fallbacks == 4
    assert m.status_counts == {"solved": 10, "max_iter": 1, "infeasible": 1}
    assert m.slack_total == pytest.approx(0.75)
    assert m.slack_max == pytest.approx(0.5)
    assert m.steps_with_slack == 1


def test_an_obstacle_absent_at_first_counts_only_once_present():
    """Obstacles added mid-run are NaN rows before; they are neither near nor hit then."""
    log = make_log(lambda t: np.array([[t, 0.0]]), [], radii=[0.15])
    r = log.records
    # A still obstacle on the robot's path at x = 1 m, added at step 2 (t = 2 s).
    for k in range(K + 1):
        present = k >= 2
        r["obstacle_positions"][k] = np.array([[1.0, 0.0] if present else [np.nan, np.nan]])
        r["obstacle_velocities"][k] = np.array([[0.0, 0.0] if present else [np.nan, np.nan]])
        r["obstacle_radii"][k] = np.array([0.3 if present else np.nan])
    log._cache = None
    m = compute_metrics(log)
    # The robot passed x = 1 m at t = 1 s, when the obstacle was absent. Samples of period
    # k (times in (t_k, t_k+1]) use the obstacles recorded at step k, so the first sample
    # that sees the obstacle is t = 2.2 s, at x = 2.2 m: 1.2 m away. The interval from
    # t = 2 s to 2.2 s lies in period 2 too: it starts with the robot at x = 2 m when the
    # obstacle appears, 1 m away, the closest it ever comes.
    assert m.obstacle_distance[:, 0, 0].min() == pytest.approx(1.2)
    assert m.min_obstacle_distance[0, 0] == pytest.approx(1.0)
    assert m.obstacle_collisions == 0
    assert np.all(np.isinf(m.obstacle_distance[: 2 * S + 1, 0, 0]))
    assert np.all(np.isfinite(m.obstacle_distance[2 * S + 1 :, 0, 0]))
    # Nor is an absent obstacle met: the first encounter is the first sample that sees it,
    # 1.2 m - 0.45 m edge to edge, inside the 1 m margin.
    assert not m.in_encounter[: 2 * S + 1].any()
    assert m.in_encounter[2 * S + 1]


def test_an_obstacle_passing_through_between_two_samples_is_a_collision():
    """A fast obstacle can cross a robot within one sample interval: at 10 m/s it moves
    2 m between samples 0.2 s apart, from 1 m below a still robot to 1 m above it. No
    sample is in contact; the closest approach of the straight segment between them is."""
    log = make_log(
        lambda t: np.array([[0.0, 0.0]]),
        [(np.array([0.3, -21.0]), [0.0, 10.0], 0.35)],
        radii=[0.15],
    )
    m = compute_metrics(log)
    sampled = m.obstacle_distance[:, 0, 0]
    assert sampled.min() == pytest.approx(math.hypot(0.3, 1.0))  # at t = 2.0 s and 2.2 s
    assert m.collision_samples == 0  # no instant in contact
    assert m.min_obstacle_distance[0, 0] == pytest.approx(0.3, abs=1e-12)  # at t = 2.1 s
    assert m.min_obstacle_clearance[0, 0] == pytest.approx(0.3 - 0.5, abs=1e-12)
    assert m.obstacle_collisions == 1


def test_robots_passing_through_each_other_between_two_samples_collide():
    """Two robots swapping sides at 5 m/s each: 1 m apart at one sample, 1 m apart the other
    way at the next, side by side 0.05 m apart in between."""
    log = make_log(
        lambda t: np.array([[0.0, 10.0 * (t - 2.1)], [0.1, -10.0 * (t - 2.1)]]) / 2,
        [],
        radii=[0.15, 0.15],
    )
    m = compute_metrics(log)
    assert m.robot_distance[:, 0, 1].min() == pytest.approx(math.hypot(0.05, 1.0))
    assert m.collision_samples == 0
    assert m.min_robot_distance == pytest.approx(0.05, abs=1e-12)
    assert m.robot_collisions == 1


def test_metrics_match_brute_force_on_a_random_log():
    rng = np.random.default_rng(5)
    n, n_obs = 4, 3
    v_rob = rng.normal(scale=0.4, size=(n, 2))
    p_rob = rng.uniform(-1.0, 1.0, (n, 2))
    obstacles = [(rng.uniform(-1, 1, 2), rng.normal(scale=0.4, size=2), 0.2) for _ in range(n_obs)]
    radii = list(rng.uniform(0.1, 0.3, n))
    log = make_log(lambda t: p_rob + t * v_rob, obstacles, radii=radii)
    m = compute_metrics(log)
    ts = np.arange(K * S + 1) * DT / S
    sampled_obs = np.full((n, n_obs), np.inf)
    sampled_rob, hit_samples = np.inf, 0
    for t in ts:
        any_hit = False
        for i in range(n):
            pi = p_rob[i] + t * v_rob[i]
            for j, (p0, v, rad) in enumerate(obstacles):
                d = float(np.hypot(*(pi - (p0 + t * np.asarray(v)))))
                sampled_obs[i, j] = min(sampled_obs[i, j], d)
                any_hit |= d < radii[i] + rad
            for k in range(i + 1, n):
                d = float(np.hypot(*(pi - (p_rob[k] + t * v_rob[k]))))
                sampled_rob = min(sampled_rob, d)
                any_hit |= d < radii[i] + radii[k]
        hit_samples += any_hit

    def closest(p, v):
        """Smallest |p + t v| over the run, t in [0, K DT]: every motion is a straight line."""
        t = float(np.clip(-np.dot(p, v) / np.dot(v, v), 0.0, K * DT))
        return float(np.hypot(*(p + t * v)))

    min_obs = np.array(
        [
            [closest(p_rob[i] - p0, v_rob[i] - np.asarray(v)) for p0, v, _ in obstacles]
            for i in range(n)
        ]
    )
    pairs = {
        (i, k): closest(p_rob[i] - p_rob[k], v_rob[i] - v_rob[k])
        for i, k in combinations(range(n), 2)
    }
    assert np.allclose(m.obstacle_distance.min(axis=0), sampled_obs, atol=1e-12)
    assert m.robot_distance.min() == pytest.approx(sampled_rob, abs=1e-12)
    assert m.collision_samples == hit_samples
    assert np.allclose(m.min_obstacle_distance, min_obs, atol=1e-12)
    assert np.any(min_obs < sampled_obs - 1e-4)  # some minima fall between samples
    assert m.min_robot_distance == pytest.approx(min(pairs.values()), abs=1e-12)
    contact = np.array(radii)[:, None] + np.array([rad for _, _, rad in obstacles])[None]
    assert m.obstacle_collisions == int(np.count_nonzero(min_obs < contact))
    assert m.robot_collisions == sum(d < radii[i] + radii[k] for (i, k), d in pairs.items())
    assert m.obstacle_collisions + m.robot_collisions > 0  # the draw is not trivial


def test_to_dict_is_strict_json_and_summary_rows_are_strings(known):
    _, m = known
    data = m.to_dict()
    text = json.dumps(data, allow_nan=False)
    back = json.loads(text)
    assert back["collisions"] == 2
    assert back["min_obstacle_clearance"] == pytest.approx(0.4 - 0.45)
    rows = m.summary_rows()
    assert all(isinstance(k, str) and isinstance(v, str) for k, v in rows)
    single = compute_metrics(make_log(lambda t: np.array([[t, 0.0]]), [], radii=[0.15]))
    data = single.to_dict()
    json.dumps(data, allow_nan=False)
    assert data["min_robot_distance"] is None  # inf for one robot
    assert data["min_obstacle_clearance"] is None  # no obstacles
    assert single.collisions == 0


# ----------------------------------------------------------------- shape error, encounters

OFFSETS = np.array([[0.8, 0.5], [0.0, -0.5], [-0.8, 0.5], [0.3, 1.2]])


def test_shape_error_is_zero_on_the_offsets_translated_by_any_common_vector():
    """Robots exactly on their offsets shifted by a common, moving vector keep the shape,
    although every one is far from its slot."""
    path = lambda t: OFFSETS + np.array([3.0 * np.sin(t), t**2 - 7.0])  # noqa: E731
    log = make_log(path, [], radii=[0.15] * 4, slots=lambda t: OFFSETS, offsets=OFFSETS.tolist())
    m = compute_metrics(log)
    assert m.tracking_error.min() > 1.0
    assert m.shape_error.shape == m.sample_times.shape
    assert np.allclose(m.shape_error, 0.0, atol=1e-12)
    assert m.max_shape_error == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_one_displaced_robot_gives_the_derived_shape_error(n):
    """Robot 0 off its offset by u, the others on theirs: e = (u, 0, ..., 0), centroid u / n,
    so sum_i |e_i - e_bar|^2 = |u|^2 (n - 1) / n and sigma = |u| sqrt(n - 1) / n; over the
    pairs only the n - 1 involving robot 0 are off, each by |u|: RMS |u| sqrt(2 / n)."""
    u = np.array([0.3, -0.4])  # |u| = 0.5 m
    offsets = OFFSETS[:n]
    log = make_log(lambda t: offsets + np.array([t, 0.0]) + np.eye(n, 1) * u, [], radii=[0.1] * n)
    log.meta["offsets"] = offsets.tolist()
    m = compute_metrics(log)
    assert np.allclose(m.shape_error, 0.5 * math.sqrt(n - 1) / n, atol=1e-12)
    pairwise = 0.5 * math.sqrt(2 / n)
    assert np.allclose(math.sqrt(2 * n / (n - 1)) * m.shape_error, pairwise, atol=1e-12)


def test_shape_error_matches_brute_force_over_pairs_and_translations():
    rng = np.random.default_rng(11)
    n = 5
    positions = rng.normal(size=(7, n, 2))
    offsets = rng.normal(size=(n, 2))
    sigma = shape_error(positions, offsets)
    for k in range(positions.shape[0]):
        p = positions[k]
        pairs = [
            float(np.sum(((p[i] - p[j]) - (offsets[i] - offsets[j])) ** 2))
            for i, j in combinations(range(n), 2)
        ]
        rms_pairs = math.sqrt(sum(pairs) / len(pairs))
        assert math.sqrt(2 * n / (n - 1)) * sigma[k] == pytest.approx(rms_pairs, rel=1e-12)
        # sigma is the RMS distance from the best-placed formation: any other placement c
        # (a leader's slots among them) is no closer
        for c in rng.normal(scale=2.0, size=(20, 2)):
            assert sigma[k] <= math.sqrt(np.mean(np.sum((p - c - offsets) ** 2, axis=1)))
    assert shape_error(positions[:, :1], offsets[:1]) == pytest.approx(np.zeros(7))


def random_encounter_log(seed: int, tau: float, margin: float):
    """Four robots and three obstacles in straight lines, and its metrics."""
    rng = np.random.default_rng(seed)
    n, n_obs = 4, 3
    v_rob = rng.normal(scale=0.5, size=(n, 2))
    p_rob = rng.uniform(-1.5, 1.5, (n, 2))
    obstacles = [
        (rng.uniform(-2.0, 2.0, 2), rng.normal(scale=0.6, size=2), float(rng.uniform(0.1, 0.3)))
        for _ in range(n_obs)
    ]
    radii = list(rng.uniform(0.1, 0.2, n))
    offsets = rng.uniform(-1.0, 1.0, (n, 2))
    log = make_log(lambda t: p_rob + t * v_rob, obstacles, radii=radii, offsets=offsets.tolist())
    log.meta["settings"] = {"tau": tau}
    return (p_rob, v_rob, obstacles, radii, offsets), compute_metrics(log, margin)


def test_encounter_window_matches_a_brute_force_check_of_its_definition():
    tau, margin = 0.3, 0.5
    (p_rob, v_rob, obstacles, radii, offsets), m = random_encounter_log(4, tau, margin)
    safety = [2 * r for r in radii]  # make_log's safety radii
    by_margin, by_horizon, shapes = [], [], []
    for t in np.arange(K * S + 1) * DT / S:
        near = reach = False
        for i in range(len(radii)):
            for p0, v, rad in obstacles:
                d = float(np.hypot(*(p_rob[i] + t * v_rob[i] - (p0 + t * np.asarray(v)))))
                speed = float(np.hypot(*(v_rob[i] - np.asarray(v))))  # straight lines
                near |= d - (radii[i] + rad) < margin
                reach |= d - (safety[i] + rad) < tau * speed
        by_margin.append(near)
        by_horizon.append(reach)
        e = p_rob + t * v_rob - offsets
        shapes.append(math.sqrt(np.mean(np.sum((e - e.mean(axis=0)) ** 2, axis=1))))
    by_margin, by_horizon, shapes = map(np.array, (by_margin, by_horizon, shapes))
    expected = by_margin | by_horizon
    assert np.array_equal(m.in_encounter, expected)
    # the draw is not trivial: each test adds samples the other misses, some are outside
    assert np.any(by_margin & ~by_horizon)
    assert np.any(by_horizon & ~by_margin)
    assert not expected.all()
    assert m.encounter_samples == int(expected.sum())
    assert np.allclose(m.shape_error, shapes, atol=1e-12)
    assert m.encounter_mean_shape_error == pytest.approx(shapes[expected].mean())
    assert m.encounter_max_shape_error == pytest.approx(shapes[expected].max())
    assert m.mean_shape_error == pytest.approx(shapes.mean())
    assert m.max_shape_error == pytest.approx(shapes.max())


def test_a_run_without_encounter_reports_none():
    log = make_log(lambda t: OFFSETS[:2] + np.array([t, 0.0]), [], radii=[0.15, 0.15])
    m = compute_metrics(log)
    assert m.encounter_samples == 0
    assert not m.in_encounter.any()
    assert math.isnan(m.encounter_mean_shape_error)
    assert math.isnan(m.encounter_max_shape_error)
    data = json.loads(json.dumps(m.to_dict(), allow_nan=False))
    assert data["encounter_mean_shape_error"] is None
    assert data["encounter_max_shape_error"] is None
    assert data["encounter_samples"] == 0
    assert dict(m.summary_rows())["encounter shape error mean / max [m]"] == "no encounter"


def test_shape_metrics_survive_a_json_round_trip_and_appear_in_the_summary():
    _, m = random_encounter_log(4, 0.3, 0.5)
    back = json.loads(json.dumps(m.to_dict(), allow_nan=False))
    for key in (
        "mean_shape_error",
        "max_shape_error",
        "encounter_margin",
        "encounter_mean_shape_error",
        "encounter_max_shape_error",
    ):
        assert back[key] == getattr(m, key)  # floats print exactly in JSON
    assert back["encounter_samples"] == m.encounter_samples > 0
    rows = dict(m.summary_rows())
    assert rows["shape error mean / max [m]"] == (
        f"{m.mean_shape_error:.3f} / {m.max_shape_error:.3f}"
    )
    assert rows["encounter shape error mean / max [m]"] == (
        f"{m.encounter_mean_shape_error:.3f} / {m.encounter_max_shape_error:.3f} "
        f"({m.encounter_samples} of {K * S + 1} samples)"
    )


@pytest.mark.parametrize("margin", [-0.1, math.nan, math.inf, True, "1"])
def test_a_bad_encounter_margin_is_named(known, margin):
    log, _ = known
    with pytest.raises(ValueError, match="encounter_margin"):
        compute_metrics(log, margin)


def test_encounter_mask_of_no_obstacle_is_all_false():
    assert not encounter_mask(np.zeros((6, 2, 0)), np.zeros((2, 0))).any()
    assert encounter_mask(np.zeros((6, 2, 0)), np.zeros((2, 0))).shape == (6,)


# ------------------------------------------------------------------ the viewer's per-period counts


def test_swept_contacts_find_a_pass_through_between_two_samples():
    """The two closed-form pass-throughs above, on the samples of one period: at 10 m/s an
    obstacle crosses a still robot 0.3 m to its side (contact 0.5 m) between two samples
    2 m apart; two robots swap sides 0.05 m apart (contact 0.3 m). No sample is in contact."""
    from vompc_edu.metrics import swept_contacts

    t = np.array([2.0, 2.2])
    robot = np.zeros((2, 1, 2))
    obstacle = np.stack([np.array([[0.3, -21.0 + 10.0 * s]]) for s in t])
    hit_obs, hit_rob = swept_contacts(robot, [0.15], obstacle, [0.35])
    assert hit_obs.tolist() == [[True]]
    assert hit_rob.tolist() == [[False]]
    swap = np.stack([np.array([[0.0, 5.0 * (s - 2.1)], [0.05, -5.0 * (s - 2.1)]]) for s in t])
    _, hit_rob = swept_contacts(swap, [0.15, 0.15])
    assert hit_rob.tolist() == [[False, True], [True, False]]
    # 0.2 m further apart the same crossings miss
    _, hit_rob = swept_contacts(swap + np.array([[0.0, 0.0], [0.3, 0.0]]), [0.15, 0.15])
    assert not hit_rob.any()


def test_swept_contacts_and_clearances_agree_with_compute_metrics_on_a_random_log():
    """The per-period counts the viewer keeps add up to the run's: a pair is in contact in
    some period exactly when `compute_metrics` counts it, and the smallest clearance at the
    samples is the metrics' smallest sampled distance minus the radii."""
    from vompc_edu.metrics import clearances, swept_contacts

    rng = np.random.default_rng(11)
    n, n_obs = 4, 3
    v_rob = rng.normal(scale=0.5, size=(n, 2))
    p_rob = rng.uniform(-1.0, 1.0, (n, 2))
    obstacles = [(rng.uniform(-1, 1, 2), rng.normal(scale=0.5, size=2), 0.2) for _ in range(n_obs)]
    radii = np.array(rng.uniform(0.1, 0.3, n))
    log = make_log(lambda t: p_rob + t * v_rob, obstacles, radii=list(radii))
    m = compute_metrics(log)
    a = log.arrays()
    samples = a["sample_positions"]
    ts = a["sample_times"]
    obs_r = np.array([r for _, _, r in obstacles])
    obs_at = np.stack([np.array([p0 + t * np.asarray(v) for p0, v, _ in obstacles]) for t in ts])
    hit_obs = np.zeros((n, n_obs), dtype=bool)
    hit_rob = np.zeros((n, n), dtype=bool)
    for k in range(K):
        period = slice(k * S, (k + 1) * S + 1)
        ho, hr = swept_contacts(samples[period], radii, obs_at[period], obs_r)
        hit_obs |= ho
        hit_rob |= hr
    assert int(np.count_nonzero(hit_obs)) == m.obstacle_collisions
    assert int(np.count_nonzero(np.triu(hit_rob, 1))) == m.robot_collisions
    assert m.obstacle_collisions + m.robot_collisions > 0  # the draw is not trivial
    smallest = np.min([clearances(samples[j], radii, obs_at[j], obs_r) for j in range(len(ts))])
    d_obs = m.obstacle_distance - radii[None, :, None] - obs_r[None, None, :]
    d_rob = m.robot_distance - radii[None, :, None] - radii[None, None, :]
    assert smallest == pytest.approx(min(d_obs.min(), d_rob.min()), abs=1e-12)


def test_clearances_match_a_double_loop_and_skip_absent_obstacles():
    from vompc_edu.metrics import clearances

    rng = np.random.default_rng(3)
    pos = rng.uniform(-3, 3, (5, 2))
    radii = rng.uniform(0.1, 0.4, 5)
    obs = rng.uniform(-3, 3, (4, 2))
    obs[2] = np.nan  # absent
    obs_r = rng.uniform(0.1, 0.5, 4)
    got = clearances(pos, radii, obs, obs_r)
    for i in range(5):
        others = [np.hypot(*(pos[i] - obs[j])) - radii[i] - obs_r[j] for j in (0, 1, 3)]
        others += [np.hypot(*(pos[i] - pos[k])) - radii[i] - radii[k] for k in range(5) if k != i]
        assert got[i] == pytest.approx(min(others), abs=1e-12)
    assert clearances(pos[:1], radii[:1], np.zeros((0, 2)), np.zeros(0)).tolist() == [math.inf]
