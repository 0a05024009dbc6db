import math

import numpy as np
import pytest
from scipy.sparse.csgraph import connected_components

from vompc_edu.formation import (
    LEADER_KINDS,
    CirclePath,
    Formation,
    LeaderPath,
    LinePath,
    SinePath,
    WaypointPath,
    make_leader,
)

# ------------------------------------------------------------------------------------------
# formation graph

TRIANGLE = [[0.8, 0.5], [0.0, -0.5], [-0.8, 0.5]]


def random_graph(rng, n, p):
    a = (rng.random((n, n)) < p).astype(float)
    np.fill_diagonal(a, 0.0)
    return a


@pytest.mark.parametrize("seed", range(5))
def test_neighbour_lists_and_adjacency_describe_the_same_graph(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 7))
    a = random_graph(rng, n, 0.5)
    lists = [[int(j) for j in rng.permutation(np.flatnonzero(a[i]))] for i in range(n)]
    offsets = rng.normal(size=(n, 2))
    built = Formation.from_neighbour_lists(lists, offsets)
    np.testing.assert_array_equal(built.adjacency, a)
    assert built == Formation(a, offsets)
    for i in range(n):
        assert built.neighbours(i) == tuple(sorted(lists[i]))


def test_relative_offset_equals_difference_of_slots():
    rng = np.random.default_rng(3)
    offsets = rng.normal(size=(4, 2))
    f = Formation.fully_connected(offsets)
    leader = rng.normal(size=2)
    slots = f.slot_positions(leader)
    for i in range(4):
        np.testing.assert_allclose(slots[i], leader + offsets[i])
        for j in range(4):
            np.testing.assert_allclose(f.relative_offset(i, j), slots[i] - slots[j], atol=1e-12)


def test_slot_positions_broadcast_over_leading_axes():
    f = Formation.fully_connected(TRIANGLE)
    leader = np.arange(24.0).reshape(3, 4, 2)
    slots = f.slot_positions(leader)
    assert slots.shape == (3, 4, 3, 2)
    np.testing.assert_allclose(slots[2, 1, 0], leader[2, 1] + TRIANGLE[0])


@pytest.mark.parametrize("seed", range(5))
def test_laplacian_is_in_degree_minus_adjacency_with_zero_row_sums(seed):
    rng = np.random.default_rng(seed)
    a = random_graph(rng, 6, 0.4)
    f = Formation(a, np.zeros((6, 2)))
    lap = f.laplacian()
    np.testing.assert_allclose(lap.sum(axis=1), 0.0)
    np.testing.assert_allclose(np.diag(lap), a.sum(axis=1))
    off_diagonal = ~np.eye(6, dtype=bool)
    np.testing.assert_allclose(lap[off_diagonal], -a[off_diagonal])


def test_laplacian_of_undirected_graph_is_positive_semidefinite():
    ring = Formation.from_neighbour_lists(
        [[(i - 1) % 6, (i + 1) % 6] for i in range(6)], np.zeros((6, 2))
    )
    eig = np.linalg.eigvalsh(ring.laplacian())
    assert eig.min() > -1e-12
    # a connected graph has exactly one zero eigenvalue
    assert np.sum(np.abs(eig) < 1e-9) == 1


@pytest.mark.parametrize("seed", range(20))
def test_is_connected_agrees_with_scipy_weak_components(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 8))
    a = random_graph(rng, n, 0.25)
    count, _ = connected_components(a, directed=True, connection="weak")
    assert Formation(a, np.zeros((n, 2))).is_connected() == (count == 1)


def test_directed_chain_is_weakly_connected_and_split_graph_is_not():
    chain = Formation.from_neighbour_lists([[], [0], [1]], TRIANGLE)
    assert chain.is_connected()
    split = Formation.from_neighbour_lists([[1], [0], []], TRIANGLE)
    assert not split.is_connected()


def test_formation_arrays_are_read_only_copies():
    offsets = np.array(TRIANGLE)
    f = Formation.fully_connected(offsets)
    offsets[0, 0] = 99.0
    assert f.offsets[0, 0] == 0.8
    with pytest.raises(ValueError, match="read-only"):
        f.offsets[0, 0] = 1.0
    with pytest.raises(AttributeError):
        f.offsets = np.zeros((3, 2))


@pytest.mark.parametrize(
    ("adjacency", "offsets", "phrase"),
    [
        (np.zeros((2, 3)), np.zeros((2, 2)), "adjacency: must be a square"),
        (np.zeros((0, 0)), np.zeros((0, 2)), "adjacency: must describe at least one robot"),
        ([[0, 0.5], [1, 0]], np.zeros((2, 2)), r"adjacency\[0\]\[1\]: must be 0 or 1, got 0.5"),
        ([[0, np.nan], [1, 0]], np.zeros((2, 2)), "adjacency: must be finite"),
        ([[1, 0], [0, 0]], np.zeros((2, 2)), r"adjacency\[0\]\[0\]: must be 0 \(a zero diagonal\)"),
        (np.zeros((2, 2)), np.zeros((3, 2)), r"offsets: must have shape \(2, 2\), got \(3, 2\)"),
        (np.zeros((2, 2)), [[0, 0], [np.inf, 0]], "offsets: must be finite"),
        ("abc", np.zeros((2, 2)), "adjacency"),
    ],
)
def test_formation_rejects_malformed_input_naming_the_argument(adjacency, offsets, phrase):
    with pytest.raises(ValueError, match=phrase):
        Formation(adjacency, offsets)


@pytest.mark.parametrize(
    ("lists", "phrase"),
    [
        ([[1], [3]], r"lists\[1\]: must be between 0 and 1 \(robot indices of 2\), got 3"),
        ([[0], []], r"lists\[0\]: names robot 0 itself"),
        ([[1, 1], []], r"lists\[0\]: holds index 1 twice"),
        ([[1.0], []], r"lists\[0\]: must be an integer, got 1.0"),
        ([], "lists: must describe at least one robot"),
        ("01", "lists: must be a sequence"),
    ],
)
def test_from_neighbour_lists_rejects_bad_lists(lists, phrase):
    with pytest.raises(ValueError, match=phrase):
        Formation.from_neighbour_lists(lists, np.zeros((max(len(lists), 1), 2)))


def test_neighbours_rejects_index_out_of_range():
    f = Formation.fully_connected(TRIANGLE)
    with pytest.raises(ValueError, match=r"i: must be between 0 and 2 \(robot indices\), got 3"):
        f.neighbours(3)
    with pytest.raises(ValueError, match=r"j: must be an integer, got 1\.5"):
        f.relative_offset(0, 1.5)


# ------------------------------------------------------------------------------------------
# leader paths

PATHS = [
    LinePath([-3.0, 2.5], [0.2, 0.0]),
    LinePath([1.0, 1.0], [-0.1, 0.15]),
    CirclePath([0.5, -1.0], 4.0, 0.2, phase=-1.0),
    CirclePath([0.0, 0.0], 2.0, 0.3, phase=0.5, clockwise=True),
    SinePath([-5.0, 0.0], [0.2, 0.0], 0.8, 16.0),
    SinePath([0.0, 0.0], [0.1, -0.2], 1.5, 7.0),
    WaypointPath([[0, 0], [3, 0], [3, 2], [-1, 4]], 0.25),
    WaypointPath([[0, 0], [2, 0], [2, 2]], 0.2, loop=True),
]
IDS = [p.describe() for p in PATHS]


def smooth_times(path, t):
    """Drop times within 1e-3 s of a waypoint (the velocity jumps there)."""
    if not isinstance(path, WaypointPath):
        return t
    corners = path._cumulative / path.speed
    if path.loop:
        t_mod = np.mod(t, path.length / path.speed)
        far = np.min(np.abs(t_mod[:, None] - corners[None, :]), axis=1) > 1e-3
    else:
        far = np.min(np.abs(t[:, None] - corners[None, :]), axis=1) > 1e-3
    return t[far]


@pytest.mark.parametrize("path", PATHS, ids=IDS)
def test_unchecked_reference_equals_the_checked_position_and_velocity(path):
    """`reference_into` (the controller's per-step call) against `position`/`velocity`,
    on a horizon's times (1-D, a compiled kernel for some paths) and on a grid."""
    for shape in [(20,), (4, 5)]:
        times = np.random.default_rng(3).uniform(-10.0, 80.0, size=shape)
        out = np.full((*shape, 4), np.nan)
        path.reference_into(times, out)
        np.testing.assert_array_equal(out[..., :2], path.position(times))
        np.testing.assert_array_equal(out[..., 2:], path.velocity(times))


def test_a_path_defined_elsewhere_gets_reference_into_from_its_own_methods():
    class Parabola(LeaderPath):
        kind = "parabola"
        parameters = ()

        def params(self):
            return {}

        def position(self, t):
            t = np.asarray(t, dtype=float)
            return np.stack([t, t * t], axis=-1)

        def velocity(self, t):
            t = np.asarray(t, dtype=float)
            return np.stack([np.ones_like(t), 2.0 * t], axis=-1)

        def max_speed(self):
            return math.inf

        def describe(self):
            return "parabola"

    out = np.empty((3, 4))
    Parabola().reference_into(np.array([0.0, 1.0, 2.0]), out)
    np.testing.assert_array_equal(out, [[0, 0, 1, 0], [1, 1, 1, 2], [2, 4, 1, 4]])


@pytest.mark.parametrize("path", PATHS, ids=IDS)
def test_velocity_is_the_derivative_of_position(path):
    t = smooth_times(path, np.linspace(0.0, 90.0, 397))
    h = 1e-5
    finite_difference = (path.position(t + h) - path.position(t - h)) / (2 * h)
    np.testing.assert_allclose(path.velocity(t), finite_difference, atol=1e-7)


@pytest.mark.parametrize("path", PATHS, ids=IDS)
def test_paths_broadcast_over_time_arrays(path):
    t = np.linspace(0.0, 20.0, 12).reshape(3, 4)
    assert path.position(t).shape == (3, 4, 2)
    assert path.velocity(t).shape == (3, 4, 2)
    assert path.position(2.0).shape == (2,)
    np.testing.assert_allclose(path.position(t)[1, 2], path.position(t[1, 2]))


@pytest.mark.parametrize("path", PATHS, ids=IDS)
def test_max_speed_bounds_and_is_reached_by_sampled_speed(path):
    t = np.linspace(0.0, 200.0, 20001)
    speed = np.linalg.norm(path.velocity(t), axis=-1)
    assert speed.max() <= path.max_speed() + 1e-12
    assert speed.max() >= path.max_speed() - 1e-6


@pytest.mark.parametrize("path", PATHS, ids=IDS)
def test_to_dict_rebuilds_an_equal_path(path):
    data = path.to_dict()
    kind = data.pop("kind")
    rebuilt = make_leader(kind, **data)
    assert rebuilt == path
    assert hash(rebuilt) == hash(path)
    assert type(rebuilt) is type(path)


@pytest.mark.parametrize("path", PATHS, ids=IDS)
def test_describe_is_one_line_and_paths_are_immutable(path):
    text = path.describe()
    assert text
    assert "\n" not in text
    with pytest.raises(AttributeError):
        path.speed = 1.0


def test_line_path_is_start_plus_velocity_times_t():
    path = LinePath([1.0, 2.0], [0.3, -0.1])
    np.testing.assert_allclose(path.position(10.0), [4.0, 1.0])
    np.testing.assert_allclose(path.velocity([0.0, 5.0]), [[0.3, -0.1], [0.3, -0.1]])


@pytest.mark.parametrize("clockwise", [False, True])
def test_circle_keeps_radius_and_speed_and_turns_the_requested_way(clockwise):
    path = CirclePath([1.0, -2.0], 3.0, 0.4, phase=0.3, clockwise=clockwise)
    t = np.linspace(0.0, 100.0, 501)
    r = path.position(t) - path.center
    np.testing.assert_allclose(np.linalg.norm(r, axis=-1), 3.0)
    np.testing.assert_allclose(np.linalg.norm(path.velocity(t), axis=-1), 0.4)
    np.testing.assert_allclose(
        path.position(0.0), [1.0 + 3 * math.cos(0.3), -2 + 3 * math.sin(0.3)]
    )
    v = path.velocity(t)
    angular_momentum = r[:, 0] * v[:, 1] - r[:, 1] * v[:, 0]
    assert np.all(angular_momentum < 0) if clockwise else np.all(angular_momentum > 0)


def test_circle_returns_to_start_after_one_period():
    path = CirclePath([0.0, 0.0], 4.0, 0.2)
    period = 2 * math.pi * 4.0 / 0.2
    np.testing.assert_allclose(path.position(period), path.position(0.0), atol=1e-9)


def test_sine_deviates_laterally_by_amplitude_times_sine_of_arc_length():
    path = SinePath([1.0, 1.0], [0.0, 0.2], 0.5, 4.0)  # advancing along +y, normal is -x
    t = np.linspace(0.0, 60.0, 301)
    p = path.position(t)
    np.testing.assert_allclose(p[:, 1], 1.0 + 0.2 * t)
    np.testing.assert_allclose(p[:, 0], 1.0 - 0.5 * np.sin(2 * math.pi * 0.2 * t / 4.0), atol=1e-12)


def test_waypoint_path_moves_at_constant_speed_and_holds_the_last_point():
    points = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])
    path = WaypointPath(points, 0.5)
    assert path.length == pytest.approx(7.0)
    arrival = 7.0 / 0.5
    moving = smooth_times(path, np.linspace(0.0, arrival - 0.01, 500))
    np.testing.assert_allclose(np.linalg.norm(path.velocity(moving), axis=-1), 0.5)
    # at the cumulative arc lengths the path is exactly at the waypoints
    np.testing.assert_allclose(path.position([0.0, 6.0, arrival]), points, atol=1e-12)
    after = np.array([arrival, arrival + 1.0, 1e4])
    np.testing.assert_allclose(path.position(after), np.broadcast_to(points[-1], (3, 2)))
    np.testing.assert_allclose(path.velocity(after), 0.0)
    # before t = 0 it waits at the first point
    np.testing.assert_allclose(path.position(-5.0), points[0])
    np.testing.assert_allclose(path.velocity(-5.0), 0.0)


def test_looping_waypoint_path_is_periodic_with_the_lap_time():
    path = WaypointPath([[0, 0], [2, 0], [2, 2]], 0.2, loop=True)
    lap = (2 + 2 + math.hypot(2, 2)) / 0.2
    assert path.length == pytest.approx(lap * 0.2)
    t = np.linspace(0.0, 30.0, 61)
    np.testing.assert_allclose(path.position(t + lap), path.position(t), atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(path.velocity(t), axis=-1), 0.2)


def test_looping_path_skips_a_repeated_closing_point():
    closed = WaypointPath([[0, 0], [1, 0], [1, 1], [0, 0]], 0.1, loop=True)
    open_ = WaypointPath([[0, 0], [1, 0], [1, 1]], 0.1, loop=True)
    assert closed.length == pytest.approx(open_.length)
    t = np.linspace(0.0, 50.0, 101)
    np.testing.assert_allclose(closed.position(t), open_.position(t), atol=1e-12)


def test_make_leader_registry_covers_every_kind():
    assert set(LEADER_KINDS) == {"line", "circle", "sine", "waypoints"}
    for kind, cls in LEADER_KINDS.items():
        assert cls.kind == kind
        assert issubclass(cls, LeaderPath)


@pytest.mark.parametrize(
    ("kind", "params", "phrase"),
    [
        ("spiral", {}, "kind: must be one of line, circle, sine, waypoints, got string 'spiral'"),
        ("circle", {"center": [0, 0], "radiu": 1, "speed": 1}, "radiu: is not a parameter"),
        ("circle", {"center": [0, 0], "speed": 1}, "radius: is required for a circle path"),
        ("circle", {"center": [0, 0], "radius": -1, "speed": 1}, "radius: must be positive"),
        ("circle", {"center": [0, 0], "radius": 1, "speed": -1}, "speed: must be non-negative"),
        ("circle", {"center": [0, 0], "radius": 1, "speed": 1, "clockwise": 1}, "clockwise"),
        (
            "line",
            {"start": [0, 0, 0], "velocity": [0, 0]},
            "start: must be an array of 2 numbers, got 3 items",
        ),
        ("line", {"start": [0, np.nan], "velocity": [0, 0]}, r"start\[1\]: must be finite"),
        (
            "sine",
            {"start": [0, 0], "velocity": [0, 0], "amplitude": 1, "wavelength": 1},
            "velocity: must be non-zero",
        ),
        (
            "sine",
            {"start": [0, 0], "velocity": [1, 0], "amplitude": 1, "wavelength": 0},
            "wavelength: must be positive",
        ),
        (
            "sine",
            {"start": [0, 0], "velocity": [1, 0], "amplitude": "1", "wavelength": 1},
            "amplitude: must be a number",
        ),
        ("waypoints", {"points": [[0, 0]], "speed": 1}, "points: must hold at least 2"),
        ("waypoints", {"points": [[0, 0], [0, 0]], "speed": 1}, r"points\[1\]: repeats"),
        ("waypoints", {"points": [[0, 0], [1, 0]], "speed": 0}, "speed: must be positive"),
        ("waypoints", {"points": [0, 1], "speed": 1}, r"points: must have shape \(n, 2\)"),
    ],
)
def test_make_leader_rejects_bad_input_naming_the_parameter(kind, params, phrase):
    with pytest.raises(ValueError, match=phrase):
        make_leader(kind, **params)


@pytest.mark.parametrize("bad", [np.nan, np.inf, [0.0, np.nan]])
def test_paths_reject_non_finite_times(bad):
    with pytest.raises(ValueError, match="t: must be finite"):
        PATHS[0].position(bad)


@pytest.mark.parametrize("offsets", [[["a", "b"]], np.zeros((0, 2)), np.zeros(3)])
def test_fully_connected_rejects_bad_offsets(offsets):
    with pytest.raises(ValueError, match="offsets: must"):
        Formation.fully_connected(offsets)
