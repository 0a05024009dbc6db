"""Tests of vompc_edu.geometry against independent oracles.

Oracles: the collision definition of eqs. (10)-(11) (closest approach of the relative
motion, and a brute-force time grid), a dense sampling of the VO boundary built here
from polar angles (not from the module's leg formulas), hand-derived answers for the
degenerate cases, and RVO2 itself through pyrvo for the reciprocal (ORCA) half-plane.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from vompc_edu.geometry import (
    CASE_CUTOFF,
    CASE_LEFT_LEG,
    CASE_NAMES,
    CASE_OVERLAP,
    CASE_RIGHT_LEG,
    HalfPlane,
    OCARows,
    TruncatedVO,
    escape_vector,
    escape_vectors,
    oca_halfplane,
    oca_halfplanes,
    oca_rows,
    stack_halfplanes,
)

SETTINGS = settings(max_examples=40, deadline=None)

# ------------------------------------------------------------------------------------
# Independent oracles
# ------------------------------------------------------------------------------------


def closest_approach(p_rel, w, tau):
    """min over t in [0, tau] of |p_rel - t w| for relative velocity w, batched (..., 2)."""
    w = np.asarray(w, dtype=float)
    ww = np.sum(w * w, axis=-1)
    t = np.where(ww > 0, np.clip((w @ p_rel) / np.where(ww > 0, ww, 1.0), 0.0, tau), 0.0)
    return np.linalg.norm(p_rel - t[..., None] * w, axis=-1)


def grid_min_distance(p_a, v, p_b, v_b, tau, n=4001):
    """Brute force: min over a time grid of the distance of A (velocity v) to B, batched."""
    t = np.linspace(0.0, tau, n)
    rel = (np.asarray(p_b) - np.asarray(p_a))[None, None, :] + t[None, :, None] * (
        np.asarray(v_b)[None, None, :] - np.asarray(v)[:, None, :]
    )
    return np.linalg.norm(rel, axis=-1).min(axis=1)


def vo_boundary_samples(p_rel, radius, tau, length, n_arc=4000, n_leg=4000):
    """Dense samples of the truncated-VO boundary from polar angles, and the max gap.

    Legs: rays from the origin at angle(p) +- asin(R/|p|), from the tangent point at
    distance sqrt(|p|^2 - R^2)/tau out to ``length``. Arc: the part of the cut-off circle
    facing the origin, angles angle(-p) +- acos(R/|p|).
    """
    dist = math.hypot(*p_rel)
    phi = math.atan2(p_rel[1], p_rel[0])
    alpha = math.asin(radius / dist)
    t0 = math.sqrt(dist**2 - radius**2) / tau
    s = np.linspace(t0, max(length, t0), n_leg)
    legs = [
        s[:, None] * np.array([math.cos(phi + sgn * alpha), math.sin(phi + sgn * alpha)])
        for sgn in (1.0, -1.0)
    ]
    center = np.asarray(p_rel) / tau
    half = math.acos(radius / dist)
    ang = np.linspace(phi + math.pi - half, phi + math.pi + half, n_arc)
    arc = center + (radius / tau) * np.column_stack([np.cos(ang), np.sin(ang)])
    gap = max((s[1] - s[0]) if n_leg > 1 else 0.0, 2 * half / (n_arc - 1) * radius / tau)
    return np.vstack([legs[0], legs[1], arc]), gap


def rot(theta):
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


# ------------------------------------------------------------------------------------
# Strategies
# ------------------------------------------------------------------------------------

coord = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
speed = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)
vec = st.tuples(coord, coord).map(np.array)
vel = st.tuples(speed, speed).map(np.array)


@st.composite
def separated_scene(draw):
    """A non-overlapping two-body scene: |p_b - p_a| >= 1.01 R."""
    p_a = draw(vec)
    radius = draw(st.floats(0.2, 3.0))
    phi = draw(st.floats(-math.pi, math.pi))
    gap = draw(st.floats(0.01, 5.0))
    p_b = p_a + radius * (1.0 + gap) * np.array([math.cos(phi), math.sin(phi)])
    return {
        "p_a": p_a,
        "v_a": draw(vel),
        "p_b": p_b,
        "v_b": draw(vel),
        "radius": radius,
        "tau": draw(st.floats(0.5, 5.0)),
        "dt": draw(st.floats(0.05, 0.5)),
    }


@st.composite
def any_scene(draw):
    """Any scene, overlapping or not, away from the knife edges where the answer jumps.

    Jumps (legitimate, the minimiser is not unique there): exact tangency |p| = R,
    v_rel on the axis of the cone (the two legs tie), and w = 0 when overlapping.
    """
    scene = draw(separated_scene()) if draw(st.booleans()) else None
    if scene is None:
        p_a = draw(vec)
        radius = draw(st.floats(0.2, 3.0))
        offset = draw(st.tuples(st.floats(-1, 1), st.floats(-1, 1)).map(np.array))
        scene = {
            "p_a": p_a,
            "v_a": draw(vel),
            "p_b": p_a + radius * offset,
            "v_b": draw(vel),
            "radius": radius,
            "tau": draw(st.floats(0.5, 5.0)),
            "dt": draw(st.floats(0.05, 0.5)),
        }
    p = scene["p_b"] - scene["p_a"]
    v = scene["v_a"] - scene["v_b"]
    dist = math.hypot(*p)
    r = scene["radius"]
    assume(abs(dist - r) > 1e-6 * r)
    inv_t = 1.0 / scene["dt"] if dist < r else 1.0 / scene["tau"]
    w = v - inv_t * p
    assume(np.linalg.norm(w) > 1e-6)
    assume(abs(p[0] * v[1] - p[1] * v[0]) > 1e-6 * (1.0 + dist * np.linalg.norm(v)))
    return scene


def halfplane_of(scene, responsibility=1.0):
    return oca_halfplane(
        scene["p_a"],
        scene["v_a"],
        scene["p_b"],
        scene["v_b"],
        scene["radius"],
        scene["tau"],
        scene["dt"],
        responsibility,
    )


# ------------------------------------------------------------------------------------
# Eq. (13): the OCA half-plane is collision free
# ------------------------------------------------------------------------------------


@SETTINGS
@given(separated_scene(), st.integers(0, 2**32 - 1))
def test_halfplane_excludes_truncated_vo(scene, seed):
    rng = np.random.default_rng(seed)
    hp = halfplane_of(scene)
    vo = TruncatedVO(scene["p_b"] - scene["p_a"], scene["radius"], scene["tau"])
    # Points of the VO by construction: s q with q in D(p/tau, R/tau) and s >= 1.
    rad = vo.cutoff_radius * np.sqrt(rng.uniform(0, 1, 400))
    ang = rng.uniform(-math.pi, math.pi, 400)
    q = vo.cutoff_center + rad[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
    w_built = q * rng.uniform(1.0, 6.0, 400)[:, None]
    assert np.all(vo.contains(w_built))
    # And points of a box kept by the independent membership test.
    span = 3.0 * (np.linalg.norm(vo.cutoff_center) + vo.cutoff_radius)
    w_box = rng.uniform(-span, span, (4000, 2))
    w_box = w_box[vo.contains(w_box)]
    w = np.vstack([w_built, w_box])
    violation = hp.signed_violation(scene["v_b"] + w)
    scale = 1.0 + np.linalg.norm(scene["v_b"] + w, axis=1)
    assert np.all(violation >= -1e-9 * scale)


@SETTINGS
@given(separated_scene(), st.integers(0, 2**32 - 1))
def test_allowed_velocities_are_collision_free(scene, seed):
    rng = np.random.default_rng(seed)
    hp = halfplane_of(scene)
    v = scene["v_a"] + rng.uniform(-8.0, 8.0, (3000, 2))
    allowed = v[hp.contains(v, tol=0.0)]
    assert len(allowed) > 0
    p_rel = scene["p_b"] - scene["p_a"]
    r = scene["radius"]
    # Collision definition, analytically: closest approach over [0, tau] >= R.
    assert np.all(closest_approach(p_rel, allowed - scene["v_b"], scene["tau"]) >= r * (1 - 1e-9))
    # And by brute force on a time grid, for a subset.
    d_grid = grid_min_distance(
        scene["p_a"], allowed[:200], scene["p_b"], scene["v_b"], scene["tau"]
    )
    assert np.all(d_grid >= r * (1 - 1e-9))


def test_disallowed_side_contains_colliding_velocity():
    # Guard against a vacuous half-plane: v_a heading straight at B must be cut off.
    hp = oca_halfplane([0, 0], [1, 0], [4, 0], [0, 0], 1.0, 5.0, 0.1)
    assert not hp.contains([1.0, 0.0])
    assert closest_approach(np.array([4.0, 0.0]), np.array([1.0, 0.0]), 5.0) < 1.0


# ------------------------------------------------------------------------------------
# Eq. (12): the escape vector is the minimal one
# ------------------------------------------------------------------------------------


@SETTINGS
@given(separated_scene(), st.floats(-12, 12), st.floats(-12, 12))
def test_escape_vector_is_minimal_and_reaches_boundary(scene, vx, vy):
    p_rel = scene["p_b"] - scene["p_a"]
    v_rel = np.array([vx, vy])
    r, tau = scene["radius"], scene["tau"]
    esc = escape_vector(p_rel, v_rel, r, tau, scene["dt"])
    vo = TruncatedVO(p_rel, r, tau)
    length = 2.0 * (np.linalg.norm(v_rel) + np.linalg.norm(vo.cutoff_center) + vo.cutoff_radius)
    samples, gap = vo_boundary_samples(p_rel, r, tau, length)
    d_min = np.linalg.norm(samples - v_rel, axis=1).min()
    d_u = np.linalg.norm(esc.u)
    # No boundary point is closer than v_rel + u ...
    assert d_u <= d_min + 1e-9 * (1 + d_min)
    # ... and v_rel + u is on the boundary: the samples get as close as their spacing,
    assert d_min <= d_u + gap
    # and membership flips across it along the outward normal.
    b = v_rel + esc.u
    eps = 1e-6 * (1.0 + np.linalg.norm(b))
    assert vo.contains(b - eps * esc.normal)
    assert not vo.contains(b + eps * esc.normal)
    assert abs(np.linalg.norm(esc.normal) - 1.0) < 1e-12
    # Inside flag agrees with the independent membership test (off the boundary).
    if abs(esc.depth) > 1e-9:
        assert esc.inside == vo.contains(v_rel)
        assert (esc.depth > 0) == esc.inside


@SETTINGS
@given(any_scene())
def test_escape_inside_flag_matches_membership(scene):
    p_rel = scene["p_b"] - scene["p_a"]
    v_rel = scene["v_a"] - scene["v_b"]
    esc = escape_vector(p_rel, v_rel, scene["radius"], scene["tau"], scene["dt"])
    vo = TruncatedVO(p_rel, scene["radius"], scene["tau"])
    assume(vo.overlapping or abs(esc.depth) > 1e-9)
    assert esc.inside == vo.contains(v_rel)
    assert (esc.case == "overlap") == vo.overlapping


# ------------------------------------------------------------------------------------
# Responsibility 0.5: RVO2's ORCA line
# ------------------------------------------------------------------------------------


def test_reciprocal_halfplane_matches_rvo2_orca_line():
    pyrvo = pytest.importorskip("pyrvo")
    rng = np.random.default_rng(20240607)
    tau, dt = 2.5, 0.1
    # One simulator, reused: neighbour distance and count large enough that agent 0
    # always sees agent 1, time horizon tau for agents, time step dt.
    sim = pyrvo.RVOSimulator(dt, 1e4, 10, tau, tau, 0.5, 1e3)
    sim.add_agent((0.0, 0.0))
    sim.add_agent((1.0, 0.0))
    f32 = lambda x: np.asarray(x, dtype=np.float32).astype(np.float64)  # noqa: E731
    worst, compared, skipped, n_overlap = 0.0, 0, 0, 0
    for k in range(600):
        r_a, r_b = f32(rng.uniform(0.1, 1.5, 2))
        p_a = f32(rng.uniform(-5, 5, 2))
        if k % 3 == 0:  # overlapping third
            p_b = f32(p_a + rng.uniform(-1, 1, 2) * (r_a + r_b) / math.sqrt(2))
        else:
            p_b = f32(rng.uniform(-5, 5, 2))
        v_a, v_b = f32(rng.uniform(-3, 3, 2)), f32(rng.uniform(-3, 3, 2))
        radius = float(r_a + r_b)
        p, v = p_b - p_a, v_a - v_b
        dist = math.hypot(*p)
        overlap = dist < radius
        w = v - p / (dt if overlap else tau)
        # float32 may take the other branch at a tie: skip scenes near one.
        near_tie = (
            abs(dist - radius) < 1e-3 * radius
            or np.linalg.norm(w) < 1e-3
            or (not overlap and abs(p[0] * w[1] - p[1] * w[0]) < 1e-3 * dist * np.linalg.norm(w))
        )
        if near_tie:
            skipped += 1
            continue
        for i, (pos, vel_, rad) in enumerate(((p_a, v_a, r_a), (p_b, v_b, r_b))):
            sim.set_agent_position(i, tuple(pos))
            sim.set_agent_velocity(i, tuple(vel_))
            sim.set_agent_radius(i, float(rad))
        sim.do_step()
        assert sim.get_agent_num_orca_lines(0) == 1
        (dx, dy), point = sim.get_agent_orca_line(0, 0)
        # RVO2 allows the left of `direction`: det(d, v - point) >= 0.
        normal_rvo = np.array([dy, -dx])
        offset_rvo = normal_rvo @ np.asarray(point)
        hp = oca_halfplane(p_a, v_a, p_b, v_b, radius, tau, dt, responsibility=0.5)
        mismatch = max(
            np.abs(hp.normal - normal_rvo).max(),
            abs(hp.offset - offset_rvo),
            abs(hp.signed_violation(point)),
        )
        assert hp.contains(np.asarray(point) + np.array([-dy, dx]))  # allowed side
        worst = max(worst, mismatch)
        compared += 1
        n_overlap += overlap
    print(
        f"\nRVO2 ORCA line vs oca_halfplane(responsibility=0.5): {compared} scenes "
        f"({n_overlap} overlapping, {skipped} near-tie skipped), "
        f"largest mismatch {worst:.3e}"
    )
    assert compared >= 550
    assert n_overlap >= 150
    assert worst < 1e-4  # float32 arithmetic in RVO2


# ------------------------------------------------------------------------------------
# Equivariance
# ------------------------------------------------------------------------------------


@SETTINGS
@given(any_scene(), vec)
def test_halfplane_is_translation_invariant(scene, shift):
    hp = halfplane_of(scene)
    moved = dict(scene, p_a=scene["p_a"] + shift, p_b=scene["p_b"] + shift)
    assert halfplane_of(moved).isclose(hp, tol=1e-9)


@SETTINGS
@given(any_scene(), st.floats(-math.pi, math.pi), st.sampled_from([0.5, 1.0]))
def test_halfplane_is_rotation_equivariant(scene, theta, resp):
    q = rot(theta)
    hp = halfplane_of(scene, resp)
    turned = dict(scene, **{k: q @ scene[k] for k in ("p_a", "v_a", "p_b", "v_b")})
    hp_t = halfplane_of(turned, resp)
    scale = 1.0 + abs(hp.offset)
    np.testing.assert_allclose(hp_t.normal, q @ hp.normal, atol=1e-8)
    assert abs(hp_t.offset - hp.offset) <= 1e-8 * scale


# ------------------------------------------------------------------------------------
# Vectorised rows equal the scalar function
# ------------------------------------------------------------------------------------


def random_batch(rng, shape):
    p_a = rng.uniform(-5, 5, (*shape, 2))
    radius = rng.uniform(0.2, 2.0, shape)
    near = rng.uniform(-1, 1, (*shape, 2)) * radius[..., None]
    far = rng.uniform(-8, 8, (*shape, 2))
    p_b = p_a + np.where(rng.uniform(size=shape)[..., None] < 0.3, near, far)
    return p_a, rng.uniform(-3, 3, (*shape, 2)), p_b, rng.uniform(-3, 3, (*shape, 2)), radius


def test_oca_rows_match_scalar_halfplanes_row_by_row():
    rng = np.random.default_rng(7)
    shape = (6, 9)
    p_a, v_a, p_b, v_b, radius = random_batch(rng, shape)
    resp = rng.uniform(0.05, 1.0, shape)
    tau, dt = 2.0, 0.2
    rows = oca_rows(p_a, v_a, p_b, v_b, radius, tau, dt, resp)
    assert isinstance(rows, OCARows)
    assert rows.normals.shape == (*shape, 2)
    assert rows.offsets.shape == shape
    assert rows.cases.dtype == np.int8
    assert rows.inside.dtype == np.bool_
    assert set(np.unique(rows.cases)) == {CASE_CUTOFF, CASE_LEFT_LEG, CASE_RIGHT_LEG, CASE_OVERLAP}
    for idx in np.ndindex(shape):
        args = (p_a[idx], v_a[idx], p_b[idx], v_b[idx], radius[idx], tau, dt)
        hp = oca_halfplane(*args, resp[idx])
        np.testing.assert_allclose(rows.normals[idx], hp.normal, rtol=0, atol=1e-12)
        assert abs(rows.offsets[idx] - hp.offset) <= 1e-12 * (1 + abs(hp.offset))
        esc = escape_vector(p_b[idx] - p_a[idx], v_a[idx] - v_b[idx], radius[idx], tau, dt)
        np.testing.assert_allclose(rows.u[idx], esc.u, rtol=0, atol=1e-12)
        np.testing.assert_allclose(rows.outward[idx], esc.normal, rtol=0, atol=1e-12)
        assert CASE_NAMES[rows.cases[idx]] == esc.case
        assert rows.inside[idx] == esc.inside
    np.testing.assert_allclose(rows.normals, -rows.outward)
    g, h = rows.stacked()
    assert g.shape == (54, 2)
    assert h.shape == (54,)
    np.testing.assert_array_equal(g[10], rows.normals[1, 1])
    fast = oca_rows(p_a, v_a, p_b, v_b, radius, tau, dt, resp, validate=False)
    for a, b in zip(rows, fast, strict=True):
        np.testing.assert_array_equal(a, b)


def test_oca_rows_broadcast_over_leading_axes():
    rng = np.random.default_rng(3)
    p_a, v_a, p_b, v_b, radius = random_batch(rng, (4, 5))
    # Robot state per horizon step (4, 1, 2); obstacles per step and index (4, 5, 2).
    rows = oca_rows(p_a[:, :1], v_a[:, :1], p_b, v_b, 1.0, 2.0, 0.1, 0.5)
    full = oca_rows(
        np.broadcast_to(p_a[:, :1], (4, 5, 2)),
        np.broadcast_to(v_a[:, :1], (4, 5, 2)),
        p_b,
        v_b,
        np.full((4, 5), 1.0),
        2.0,
        0.1,
        np.full((4, 5), 0.5),
    )
    for a, b in zip(rows, full, strict=True):
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    # Unbatched input gives unbatched output.
    one = oca_rows([0, 0], [1, 0], [3, 0], [0, 0], 1.0, 2.0, 0.1)
    assert one.normals.shape == (2,)
    assert np.shape(one.offsets) == ()
    rows_v = escape_vectors(p_b - p_a, v_a - v_b, radius, 2.0, 0.1)
    assert rows_v.u.shape == (4, 5, 2)
    assert rows_v.cases.shape == (4, 5)


def test_oca_halfplanes_list_matches_rows():
    rng = np.random.default_rng(11)
    p_a, v_a, p_b, v_b, radius = random_batch(rng, (3, 2))
    hps = oca_halfplanes(p_a, v_a, p_b, v_b, radius, 2.0, 0.1, 0.5)
    g, h = stack_halfplanes(hps)
    g2, h2 = oca_rows(p_a, v_a, p_b, v_b, radius, 2.0, 0.1, 0.5).stacked()
    np.testing.assert_allclose(g, g2)
    np.testing.assert_allclose(h, h2)


# ------------------------------------------------------------------------------------
# Degenerate and hand-derived cases
# ------------------------------------------------------------------------------------

S15 = math.sqrt(15.0)  # p = (4, 0), R = 1: sin(alpha) = 1/4, cos(alpha) = sqrt(15)/4
D_LEFT = np.array([S15 / 4, 1 / 4])
N_LEFT = np.array([-1 / 4, S15 / 4])  # left leg rotated +90 deg


def leg_escape(v, d):
    return (v @ d) * d - v


# (name, p_rel, v_rel, R, tau, dt, expected u, expected outward normal, case, inside)
# fmt: off
CASES = [
    # Moving away: w = (-3, 0) from centre (2, 0); nearest arc point (1.5, 0).
    ("outside_cutoff", (4, 0), (-1, 0), 1, 2, 0.1, (2.5, 0), (-1, 0), "cutoff", False),
    # Outside beside the left leg: w = (1, 3), p.w > 0.
    ("outside_leg", (4, 0), (3, 3), 1, 2, 0.1, leg_escape(np.array([3, 3]), D_LEFT), N_LEFT,
     "left_leg", False),
    # Inside, beyond the cut-off disc, 3.8 deg off axis (< alpha = 14.5 deg).
    ("inside_leg", (4, 0), (3, 0.2), 1, 2, 0.1, leg_escape(np.array([3, 0.2]), D_LEFT),
     N_LEFT, "left_leg", True),
    # Inside the cut-off disc (centre (2, 0), radius 0.5), facing the apex.
    ("inside_cutoff", (4, 0), (1.8, 0), 1, 2, 0.1, (-0.3, 0), (-1, 0), "cutoff", True),
    # Overlapping: w = v - p/dt = (4, 0), R/dt = 2.
    ("overlap", (0.5, 0), (5, 0), 1, 2, 0.5, (-2, 0), (1, 0), "overlap", True),
    # Coincident centres: w = v_rel = (0, 1), R/dt = 2.
    ("coincident", (0, 0), (0, 1), 1, 2, 0.5, (0, 1), (0, 1), "overlap", True),
    # Zero relative velocity, apart: w = -p/tau; nearest arc point (|p| - R)/tau p_hat.
    ("zero_v_apart", (4, 0), (0, 0), 1, 2, 0.1, (1.5, 0), (-1, 0), "cutoff", False),
    # Zero relative velocity, overlapping: w = -p/dt = (-1, 0).
    ("zero_v_overlap", (0.5, 0), (0, 0), 1, 2, 0.5, (-1, 0), (-1, 0), "overlap", True),
    # w = 0, apart (v at the cut-off centre): RVO2's tie-break picks the right leg,
    # d = (cos 30, -sin 30); u = (v.d) d - v, |u| = R/tau.
    ("w_zero_apart", (2, 0), (1, 0), 1, 2, 0.1, (-0.25, -math.sqrt(3) / 4),
     (-0.5, -math.sqrt(3) / 2), "right_leg", True),
    # w = 0, overlapping: documented fallback n = -p_hat, u = (R/dt) n.
    ("w_zero_overlap", (0.5, 0), (1, 0), 1, 2, 0.5, (-2, 0), (-1, 0), "overlap", True),
    # w = 0 with coincident centres and v_rel = 0: documented fallback n = +x.
    ("all_zero", (0, 0), (0, 0), 1, 2, 0.5, (2, 0), (1, 0), "overlap", True),
    # Exact tangency |p| = R: VO is the half-plane v_x > 0, boundary the y axis.
    ("tangent", (1, 0), (1, 1), 1, 2, 0.1, (-1, 0), (-1, 0), "left_leg", True),
]
# fmt: on


@pytest.mark.parametrize(
    ("p_rel", "v_rel", "radius", "tau", "dt", "u", "normal", "case", "inside"),
    [c[1:] for c in CASES],
    ids=[c[0] for c in CASES],
)
def test_escape_vector_degenerate_and_reference_cases(
    p_rel, v_rel, radius, tau, dt, u, normal, case, inside
):
    esc = escape_vector(p_rel, v_rel, radius, tau, dt)
    assert np.all(np.isfinite(esc.u))
    assert np.all(np.isfinite(esc.normal))
    assert abs(np.linalg.norm(esc.normal) - 1.0) < 1e-12
    np.testing.assert_allclose(esc.u, u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(esc.normal, normal, rtol=0, atol=1e-12)
    assert esc.case == case
    assert esc.inside is inside
    if case != "overlap":
        assert esc.inside == TruncatedVO(p_rel, radius, tau).contains(v_rel)
    # The same through the vectorised path, and through the half-plane.
    rows = escape_vectors(np.array([p_rel]), np.array([v_rel]), radius, tau, dt)
    np.testing.assert_allclose(rows.u[0], esc.u, rtol=0, atol=1e-15)
    hp = oca_halfplane([1.0, 2.0], v_rel, np.add([1.0, 2.0], p_rel), [0, 0], radius, tau, dt)
    assert abs(hp.signed_violation(np.add(v_rel, esc.u))) < 1e-12


def test_all_degenerate_cases_finite_in_one_batch():
    p = np.array([c[1] for c in CASES], dtype=float)
    v = np.array([c[2] for c in CASES], dtype=float)
    rows = oca_rows(np.zeros_like(p), v, p, np.zeros_like(v), 1.0, 2.0, 0.5, 0.5)
    for arr in rows:
        assert np.all(np.isfinite(arr.astype(float)))
    np.testing.assert_allclose(np.linalg.norm(rows.normals, axis=1), 1.0, atol=1e-12)


extreme = st.sampled_from([0.0, 1e-300, 1e-12, 1e-3, 1.0, 1e6, 1e12]).flatmap(
    lambda m: st.floats(-m, m, allow_nan=False)
)
extreme_vec = st.tuples(extreme, extreme).map(np.array)
extreme_scale = st.sampled_from([1e-12, 1e-6, 1.0, 1e6, 1e12]).flatmap(
    lambda m: st.floats(m, min(2 * m, 1e12))
)


@settings(max_examples=150, deadline=None)
@given(
    extreme_vec,
    extreme_vec,
    extreme_vec,
    extreme_vec,
    extreme_scale,
    extreme_scale,
    extreme_scale,
    st.floats(1e-6, 1.0),
)
def test_outputs_finite_over_whole_accepted_input_range(p_a, v_a, p_b, v_b, r, tau, dt, resp):
    # pyproject turns RuntimeWarnings raised in vompc_edu into errors, so overflow or a
    # division by zero would fail here too.
    rows = oca_rows(p_a, v_a, p_b, v_b, r, tau, dt, resp)
    for arr in rows:
        assert np.all(np.isfinite(np.asarray(arr, dtype=float)))
    assert abs(np.linalg.norm(rows.normals) - 1.0) < 1e-9


def test_tiny_w_uses_fallback_without_warnings():
    # |w|^2 below the documented 1e-200 threshold counts as w = 0.
    esc = escape_vector([0.5, 0.0], [2.0 + 1e-110, 0.0], 1.0, 2.0, 0.25)
    np.testing.assert_allclose(esc.normal, [-1.0, 0.0])
    np.testing.assert_allclose(esc.u, [-4.0, 0.0])


# ------------------------------------------------------------------------------------
# TruncatedVO
# ------------------------------------------------------------------------------------


@SETTINGS
@given(separated_scene())
def test_vo_legs_are_unit_tangents_on_their_sides(scene):
    p = scene["p_b"] - scene["p_a"]
    r, tau = scene["radius"], scene["tau"]
    vo = TruncatedVO(p, r, tau)
    assert not vo.overlapping
    for leg, side in ((vo.left_leg, 1.0), (vo.right_leg, -1.0)):
        assert abs(np.linalg.norm(leg) - 1.0) < 1e-12
        # Tangent to D(p, R): the distance from p to the line through 0 along leg is R.
        assert abs(abs(leg[0] * p[1] - leg[1] * p[0]) - r) < 1e-9 * (1 + r)
        assert side * (p[0] * leg[1] - p[1] * leg[0]) > 0  # left = counter-clockwise
        assert leg @ p > 0
    for t in vo.tangent_points():
        assert abs(np.linalg.norm(t - vo.cutoff_center) - vo.cutoff_radius) < 1e-9 * (1 + r)
    np.testing.assert_array_equal(vo.apex, [0.0, 0.0])


@SETTINGS
@given(any_scene(), st.integers(0, 2**32 - 1))
def test_vo_contains_matches_time_grid(scene, seed):
    rng = np.random.default_rng(seed)
    p = scene["p_b"] - scene["p_a"]
    vo = TruncatedVO(p, scene["radius"], scene["tau"])
    v = rng.uniform(-6, 6, (300, 2))
    t = np.linspace(0.0, scene["tau"], 3001)
    d = np.linalg.norm(t[None, :, None] * v[:, None, :] - p, axis=-1)
    collides = d.min(axis=1) < scene["radius"]
    # Away from the boundary the grid resolves the answer.
    exact = closest_approach(p, v, scene["tau"])
    clear = np.abs(exact - scene["radius"]) > 1e-2
    np.testing.assert_array_equal(vo.contains(v)[clear], collides[clear])


def test_vo_boundary_polyline_and_overlap():
    vo = TruncatedVO([4.0, 1.0], 1.5, 2.0)
    poly = vo.boundary(n_points=50)
    assert poly.shape == (52, 2)
    arc = poly[1:-1]
    np.testing.assert_allclose(np.linalg.norm(arc - vo.cutoff_center, axis=1), vo.cutoff_radius)
    t_left, t_right = vo.tangent_points()
    np.testing.assert_allclose(arc[0], t_left, atol=1e-12)
    np.testing.assert_allclose(arc[-1], t_right, atol=1e-12)
    # Leg ends lie on the leg rays.
    for end, leg in ((poly[0], vo.left_leg), (poly[-1], vo.right_leg)):
        assert abs(end[0] * leg[1] - end[1] * leg[0]) < 1e-12
        assert end @ leg > 0
    # The arc faces the apex: its midpoint is nearer the origin than the centre is.
    assert np.linalg.norm(arc[25]) < np.linalg.norm(vo.cutoff_center)
    inside = TruncatedVO([0.3, 0.0], 1.0, 2.0)
    assert inside.overlapping
    assert inside.left_leg is None
    assert inside.right_leg is None
    assert inside.boundary().shape == (0, 2)
    assert inside.contains([0.0, 0.0])
    assert inside.contains([-100.0, 3.0])


def test_vo_from_agents_and_escape_method():
    vo = TruncatedVO.from_agents([1, 1], [5, 1], 0.4, 0.6, 2.0)
    np.testing.assert_array_equal(vo.p_rel, [4.0, 0.0])
    assert vo.radius == 1.0
    esc = vo.escape([1.8, 0.0], dt=0.1)
    np.testing.assert_allclose(esc.u, [-0.3, 0.0])


# ------------------------------------------------------------------------------------
# HalfPlane
# ------------------------------------------------------------------------------------


def test_halfplane_contains_and_signed_violation_agree():
    rng = np.random.default_rng(1)
    hp = HalfPlane.from_normal_offset([3.0, -4.0], 2.0)
    v = rng.uniform(-3, 3, (500, 2))
    viol = hp.signed_violation(v)
    assert viol.shape == (500,)
    np.testing.assert_allclose(viol, v @ np.array([0.6, -0.8]) - 0.4)
    np.testing.assert_array_equal(hp.contains(v), viol <= 1e-9)
    np.testing.assert_array_equal(hp.contains(v, tol=0.5), viol <= 0.5)
    assert isinstance(hp.contains([0.0, 0.0]), bool)
    assert hp.contains([0.0, 0.0])
    assert isinstance(hp.signed_violation([0.0, 0.0]), float)


def test_halfplane_boundary_point_and_direction_lie_on_line():
    hp = HalfPlane.from_point_normal([1.0, 2.0], [-1.0, 1.0])
    b = hp.boundary_point()
    d = hp.boundary_direction()
    assert abs(hp.signed_violation(b)) < 1e-12
    assert abs(hp.signed_violation([1.0, 2.0])) < 1e-12
    assert abs(hp.signed_violation(b + 3.7 * d)) < 1e-12
    assert abs(d @ hp.normal) < 1e-15
    assert abs(np.linalg.norm(d) - 1) < 1e-15
    # Closest to the origin: b is parallel to the normal.
    assert abs(b[0] * hp.normal[1] - b[1] * hp.normal[0]) < 1e-12
    # Allowed side on the left of the direction.
    assert hp.contains(b + np.array([-d[1], d[0]]))


def test_halfplane_normalisation_and_shift():
    hp = HalfPlane.from_normal_offset([0.0, 2.0], 4.0)
    assert hp == HalfPlane(np.array([0.0, 1.0]), 2.0)
    assert hash(hp) == hash(HalfPlane([0.0, 1.0], 2.0))
    assert hp.isclose(HalfPlane([0.0, 1.0], 2.0 + 1e-12))
    assert not hp.isclose(HalfPlane([1.0, 0.0], 2.0))
    moved = hp.shifted([5.0, 1.0])
    for v in ([0.0, 1.9], [3.0, 2.1], [-1.0, -5.0]):
        assert moved.contains(np.add(v, [5.0, 1.0])) == hp.contains(v)


def test_halfplane_is_immutable():
    hp = HalfPlane([1.0, 0.0], 0.5)
    with pytest.raises(ValueError, match="read-only"):
        hp.normal[0] = 2.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        hp.offset = 1.0  # type: ignore[misc]
    src = np.array([0.0, 1.0])
    hp2 = HalfPlane(src, 0.0)
    src[1] = 5.0
    np.testing.assert_array_equal(hp2.normal, [0.0, 1.0])


@pytest.mark.parametrize(
    ("normal", "offset", "match"),
    [
        ([np.nan, 1.0], 0.0, "normal"),
        ([0.0, 0.0], 0.0, "normal"),
        ([2.0, 0.0], 0.0, "normal"),
        ([1.0, 0.0, 0.0], 0.0, "normal"),
        ([1.0, 0.0], np.inf, "offset"),
        ([1.0, 0.0], np.nan, "offset"),
    ],
)
def test_halfplane_validation_errors(normal, offset, match):
    with pytest.raises(ValueError, match=match):
        HalfPlane(normal, offset)


def test_halfplane_classmethods_refuse_zero_normal():
    with pytest.raises(ValueError, match="normal"):
        HalfPlane.from_normal_offset([0.0, 0.0], 1.0)
    with pytest.raises(ValueError, match="normal"):
        HalfPlane.from_point_normal([1.0, 1.0], [0.0, 0.0])


def test_stack_halfplanes_shapes():
    g, h = stack_halfplanes([])
    assert g.shape == (0, 2)
    assert h.shape == (0,)
    hps = [HalfPlane([1.0, 0.0], 1.0), HalfPlane([0.0, -1.0], 2.0), HalfPlane([0.6, 0.8], 0.0)]
    g, h = stack_halfplanes(hps)
    assert g.shape == (3, 2)
    assert h.shape == (3,)
    v = np.array([0.3, -0.2])
    np.testing.assert_allclose(g @ v - h, [hp.signed_violation(v) for hp in hps])
    with pytest.raises(ValueError, match=r"halfplanes\[1\]"):
        stack_halfplanes([hps[0], (1.0, 0.0)])


# ------------------------------------------------------------------------------------
# Input validation
# ------------------------------------------------------------------------------------

GOOD = {
    "p_a": [0.0, 0.0],
    "v_a": [1.0, 0.0],
    "p_b": [4.0, 0.0],
    "v_b": [0.0, 0.0],
    "radius": 1.0,
    "tau": 2.0,
    "dt": 0.1,
    "responsibility": 1.0,
}


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("p_a", [np.nan, 0.0]),
        ("v_a", [0.0, np.inf]),
        ("p_b", [1e13, 0.0]),
        ("v_b", [0.0, 0.0, 0.0]),
        ("radius", -1.0),
        ("radius", 0.0),
        ("radius", np.nan),
        ("tau", 0.0),
        ("tau", -2.0),
        ("dt", 0.0),
        ("dt", np.inf),
        ("responsibility", 0.0),
        ("responsibility", 1.5),
        ("responsibility", np.nan),
    ],
)
@pytest.mark.parametrize("fn", [oca_halfplane, oca_rows])
def test_invalid_arguments_raise_value_error_naming_them(fn, name, value):
    kwargs = dict(GOOD, **{name: value})
    with pytest.raises(ValueError, match=name):
        fn(**kwargs)


def test_batched_validation_names_the_argument():
    p = np.zeros((5, 2))
    bad = p.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="p_b"):
        oca_rows(p, p, bad, p, 1.0, 2.0, 0.1)
    with pytest.raises(ValueError, match="radius"):
        oca_rows(p, p, p + 3, p, np.array([1.0, 1.0, -1.0, 1.0, 1.0]), 2.0, 0.1)
    with pytest.raises(ValueError, match="responsibility"):
        oca_rows(p, p, p + 3, p, 1.0, 2.0, 0.1, np.array([0.5, 0.5, 0.0, 0.5, 0.5]))
    with pytest.raises(ValueError, match="v_rel"):
        escape_vectors(p, bad, 1.0, 2.0, 0.1)
    with pytest.raises(ValueError, match="tau"):
        escape_vector([3.0, 0.0], [0.0, 0.0], 1.0, 0.0, 0.1)
    with pytest.raises(ValueError, match="radius"):
        TruncatedVO([3.0, 0.0], -1.0, 2.0)
    with pytest.raises(ValueError, match="p_rel"):
        TruncatedVO([np.nan, 0.0], 1.0, 2.0)


def test_tie_sign_chooses_the_normal_only_where_every_direction_ties():
    from vompc_edu.geometry import oca_rows

    p, v = np.zeros((1, 2)), np.zeros((1, 2))
    plus = oca_rows(p, v, p, v, 0.6, 5.0, 0.5, 0.5, tie=1.0)
    minus = oca_rows(p, v, p, v, 0.6, 5.0, 0.5, 0.5, tie=-1.0)
    np.testing.assert_array_equal(plus.outward, [[1.0, 0.0]])
    np.testing.assert_array_equal(minus.outward, [[-1.0, 0.0]])
    np.testing.assert_allclose(plus.offsets, minus.offsets)
    # anywhere else the tie sign changes nothing
    rng = np.random.default_rng(5)
    pa, va, pb, vb = (rng.normal(size=(50, 2)) for _ in range(4))
    a = oca_rows(pa, va, pb, vb, 0.6, 5.0, 0.5, 0.5, tie=1.0)
    b = oca_rows(pa, va, pb, vb, 0.6, 5.0, 0.5, 0.5, tie=-np.ones(50))
    np.testing.assert_array_equal(a.normals, b.normals)
    np.testing.assert_array_equal(a.offsets, b.offsets)
    with pytest.raises(ValueError, match="tie"):
        oca_rows(p, v, p, v, 0.6, 5.0, 0.5, 0.5, tie=0.0)
