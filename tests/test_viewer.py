"""The viewer without a browser: a `ViewerApp` on a viser server bound to a free port.

The oracles are an independent `Simulation` of the same scenario given the same edits, and
the velocity-obstacle geometry recomputed from the drawn positions.
"""

from __future__ import annotations

import io
import math
import threading
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("viser")

from vompc_edu.backends import QPSolution, available_solvers
from vompc_edu.cli import main as cli_main
from vompc_edu.metrics import compute_metrics
from vompc_edu.mpc import Obstacles
from vompc_edu.scenario import ScenarioError, load_scenario, scenario_from_toml
from vompc_edu.sim import SimLog, Simulation
from vompc_edu.viewer import ViewerApp, exposure_warning, make_server, run_viewer, start_viewer
from vompc_edu.viewer.drawing import (
    VO_ARC_POINTS,
    halfplane_segment,
    halfplane_shade,
    later_steps,
    vo_polygon,
)

SCENARIO = "paper_obstacles"
"""The scenario of the `app` fixture (tests/conftest.py)."""


@pytest.fixture(scope="module")
def server():
    srv = make_server("127.0.0.1", 0)
    yield srv
    srv.stop()


def _moved(obstacles: Obstacles, j: int, position) -> Obstacles:
    p = obstacles.positions.copy()
    p[j] = position
    return Obstacles(p, obstacles.velocities, obstacles.radii)


def _to_velocity(app: ViewerApp, i: int, world) -> np.ndarray:
    """Invert the drawing map x = p_a + S v of robot i."""
    p_a = app.sim.model.position(app.sim.states[i])
    return (np.asarray(world)[..., :2] - p_a) / app.options.scale


# ------------------------------------------------------------------ pure drawing geometry


def test_vo_polygon_arc_lies_on_the_cutoff_circle_and_legs_on_the_tangents():
    p_rel, radius, tau = np.array([3.0, 1.0]), 0.8, 2.0
    poly = vo_polygon(p_rel, radius, tau, extent=3.0)
    assert poly.shape == (VO_ARC_POINTS + 2, 2)
    arc = poly[1:-1]
    np.testing.assert_allclose(
        np.linalg.norm(arc - p_rel / tau, axis=1), radius / tau, rtol=0, atol=1e-12
    )
    # the far leg ends lie on the tangent lines from the apex: distance to p_rel is R sin-free
    for end in (poly[0], poly[-1]):
        direction = end / np.linalg.norm(end)
        distance = abs(direction[0] * p_rel[1] - direction[1] * p_rel[0])
        assert distance == pytest.approx(radius, abs=1e-12)


def test_vo_polygon_is_none_when_the_discs_overlap():
    assert vo_polygon(np.array([0.3, 0.0]), 0.5, 2.0, extent=1.0) is None


def test_halfplane_segment_lies_on_the_line_and_shade_on_the_forbidden_side():
    normal = np.array([0.6, 0.8])
    offset = 0.7
    seg = halfplane_segment(normal, offset, center=np.array([2.0, -1.0]), half_length=1.5)
    np.testing.assert_allclose(seg @ normal, offset, atol=1e-12)
    assert np.linalg.norm(seg[1] - seg[0]) == pytest.approx(3.0)
    quad = halfplane_shade(normal, offset, np.array([2.0, -1.0]), 1.5, depth=0.4)
    values = quad @ normal - offset
    assert np.all(values >= -1e-12)
    assert values.max() == pytest.approx(0.4)


def test_later_steps_start_at_zero_and_stay_inside_the_horizon():
    for horizon in (1, 2, 5, 20, 37):
        steps = later_steps(horizon)
        assert steps[0] == 0
        assert steps.max() <= horizon - 1
        assert np.all(np.diff(steps) > 0)


# ----------------------------------------------------------------------------- the app


def test_app_on_port_zero_draws_every_node_family(app):
    assert app.server.get_port() > 0
    names = set(app.scene.nodes.names())
    n, m = app.sim.n_robots, len(app.sim.obstacles)
    sel = app.options.selected
    for i in range(n):
        assert {f"/robots/{i}", f"/horizons/{i}", f"/slots/{i}"} <= names
    for j in range(m):
        assert {f"/obstacles/{j}", f"/obstacles/{j}/body", f"/obstacles/{j}/safety"} <= names
    for k in range(m):
        assert {f"/vo/{sel}/{k}/fill", f"/oca/{sel}/{k}/line", f"/oca/{sel}/{k}/shade"} <= names
    assert app.message == ""


def test_moving_an_obstacle_resolves_and_redraws_as_the_library_solves():
    srv = make_server("127.0.0.1", 0)
    try:
        app = ViewerApp(srv, SCENARIO)
        oracle = Simulation(load_scenario(SCENARIO))
        for _ in range(6):
            app.request("step")
            app.tick()
            oracle.make_step()
        oracle.solve()  # the app solved the current step once already
        app.gui.show_unreachable.value = True  # a view option: redrawn, not re-solved
        app.tick()
        i = app.options.selected
        before = {k: v.copy() for k, v in app.scene.last_drawn.items()}
        p_a = oracle.model.position(oracle.states[i])
        target = p_a + np.array([1.2, 0.4])
        app.move_obstacle(1, target)
        assert app.tick()
        oracle.set_obstacles(_moved(oracle.obstacles, 1, target))
        expected = oracle.solve()
        assert app.sim.t == oracle.t  # re-solved, not advanced
        for got, want in zip(app.results, expected, strict=True):
            np.testing.assert_allclose(got.states, want.states, atol=1e-9)
            np.testing.assert_allclose(got.halfplanes.normals, want.halfplanes.normals, atol=1e-12)
        # horizons drawn where the library predicts
        for r in range(app.sim.n_robots):
            drawn = app.scene.last_drawn[f"/horizons/{r}"]
            np.testing.assert_allclose(drawn, expected[r].states[:, :2], atol=1e-9)
        # the half-plane of obstacle 1 at step 0: the drawn line is n.v = c, the shade n.v >= c
        hp = expected[i].halfplanes
        m = hp.sources.index(("obstacle", 1))
        n_vec, c = hp.normals[0, m], hp.offsets[0, m]
        line = _to_velocity(app, i, app.scene.last_drawn[f"/oca/{i}/{m}/line"])
        np.testing.assert_allclose(line @ n_vec, c, atol=1e-9)
        shade = _to_velocity(app, i, app.scene.last_drawn[f"/oca/{i}/{m}/shade"])
        assert np.all(shade @ n_vec >= c - 1e-9)
        assert not np.allclose(
            before[f"/oca/{i}/{m}/line"], app.scene.last_drawn[f"/oca/{i}/{m}/line"]
        )
        # the cone: arc on the cut-off circle of p_rel = p_b - p_a, shifted by v_b
        R = oracle.safety_radii[i] + oracle.obstacles.radii[1]
        tau = oracle.settings.tau
        cone = _to_velocity(app, i, app.scene.last_drawn[f"/vo/{i}/{m}/fill"])
        arc = cone[1:-1] - oracle.obstacles.velocities[1]
        p_rel = target - p_a
        np.testing.assert_allclose(np.linalg.norm(arc - p_rel / tau, axis=1), R / tau, atol=1e-9)
    finally:
        srv.stop()


def test_typed_obstacle_velocity_shifts_the_cone_by_the_change_without_advancing(app):
    g = app.gui
    g.show_unreachable.value = True  # the cone of a distant obstacle is drawn too
    i = app.options.selected
    g.obstacle.value = app.obstacle_names[1]
    app.tick()
    t_before, steps_before = app.sim.t, app.sim.log.n_steps
    m = app.results[i].halfplanes.sources.index(("obstacle", 1))
    cone_before = app.scene.last_drawn[f"/vo/{i}/{m}/fill"].copy()
    v_old = app.sim.obstacles.velocities[1].copy()
    v_new = np.array([0.1, 0.4])
    g.obs_velocity.value = (float(v_new[0]), float(v_new[1]))
    assert app.tick()
    assert app.message == ""
    np.testing.assert_allclose(app.sim.obstacles.velocities[1], v_new)
    assert (app.sim.t, app.sim.log.n_steps) == (t_before, steps_before)
    cone_after = app.scene.last_drawn[f"/vo/{i}/{m}/fill"]
    # the VO of eq. (11) depends on p_rel only: a new v_b translates the drawn cone by S dv
    shift = np.broadcast_to(app.options.scale * (v_new - v_old), cone_after.shape)
    np.testing.assert_allclose(cone_after - cone_before, shift, atol=1e-9)
    arrow = app.scene.last_drawn["/obstacles/1/velocity"]
    np.testing.assert_allclose(arrow[0, 1, :2] - arrow[0, 0, :2], app.options.scale * v_new)


def test_only_reachable_cones_and_rows_that_can_bind_are_drawn_by_default(app):
    from vompc_edu.geometry import TruncatedVO

    for _ in range(44):  # obstacle 2 meets ASR 2 around t = 22 s
        app.request("step")
        app.tick()
    app.move_obstacle(0, (-20.0, 3.0))  # far behind the team, moving away: no row binds
    g = app.gui
    g.show_robot_vo.value = True
    g.all_robots.value = True
    app.tick()
    vmax = app.sim.model.max_speed()
    # a grid over the speed disc |v| <= 0.9 vmax, the oracle of "the cone is reachable"
    u = np.linspace(-0.9 * vmax, 0.9 * vmax, 61)
    grid = np.stack(np.meshgrid(u, u), axis=-1).reshape(-1, 2)
    grid = grid[np.linalg.norm(grid, axis=1) <= 0.9 * vmax]
    seen = {"row": set(), "cone": set()}
    for i, res in enumerate(app.results):
        hp = res.halfplanes
        v_a = app.sim.model.world_velocity(res.states[0])
        for m in range(hp.used):
            c = hp.offsets[0, m]
            binds = c <= vmax or hp.violation[0, m] > 1e-6
            assert (f"/oca/{i}/{m}/line" in app.scene.last_drawn) == binds
            seen["row"].add(binds)
            v_b = v_a - hp.relative_velocity[0, m]
            vo = TruncatedVO(hp.relative_position[0, m], hp.radius[m], app.sim.settings.tau)
            if vo.overlapping:
                continue
            drawn = f"/vo/{i}/{m}/fill" in app.scene.last_drawn
            if np.any(vo.contains(grid - v_b)):
                assert drawn
                seen["cone"].add(True)
            elif not np.any(vo.contains(grid * (1.1 / 0.9) - v_b)):
                assert not drawn
                seen["cone"].add(False)
    assert seen == {"row": {True, False}, "cone": {True, False}}  # both cases occurred


def test_changing_solver_agrees_with_the_default_and_is_reported(app):
    if "piqp" not in available_solvers("direct"):
        pytest.skip("piqp is not installed")
    oracle = Simulation(load_scenario(SCENARIO))
    oracle.solve()
    expected = oracle.solve()  # the same linearisation the app's re-solve starts from
    app.gui.solver.value = "piqp"
    assert app.tick()
    assert app.message == ""
    assert {r.solver for r in app.results} == {"piqp"}
    for got, want in zip(app.results, expected, strict=True):
        # both solvers meet the QP's optimum to well below a millimetre
        np.testing.assert_allclose(got.states[:, :2], want.states[:, :2], atol=1e-4)
    assert "piqp" in app.gui.readout.content


def test_solver_lists_name_each_installed_solver_once_per_backend(app):
    g = app.gui
    for backend in g.backend.options:
        g.backend.value = backend
        app.tick()
        options = g.solver.options
        assert options[0] == "auto"
        assert len(set(options)) == len(options)
        assert set(options) - {"auto"} == set(available_solvers(backend)) - {"auto"}


def test_changing_the_horizon_redraws_horizons_with_n_plus_one_points(app):
    app.gui.horizon.value = 8
    assert app.tick()
    assert app.sim.settings.horizon == 8
    for i in range(app.sim.n_robots):
        assert app.scene.last_drawn[f"/horizons/{i}"].shape == (9, 2)
    app.request("step")
    app.tick()
    assert app.sim.log.n_steps == 1
    # the log with two horizon lengths still exports
    log = SimLog.load(io.BytesIO(app.export_log_npz()))
    assert log.n_steps == 1


NAN, INF = math.nan, math.inf
BAD_VALUES = {
    # every input field of the GUI (buttons and the upload are tested apart), with values
    # that viser passes through: its setters cast to the field's type first
    "speed": [NAN, INF, -INF, 0.0, -1.0, 1e6],
    "time": [-1, 10**6],
    "robot": ["no_such_robot"],
    "scale": [NAN, INF, 0.0, -2.0, 1e6],
    "obstacle": ["no_such_obstacle"],
    "obs_position": [(NAN, 0.0), (INF, 1.0), (0.0, -INF), (1e5, 0.0)],
    "obs_velocity": [(NAN, 0.0), (0.0, INF), (1e3, 0.0)],
    "obs_radius": [-1.0, 0.0, NAN, INF, 1e6],
    "controller": ["no_such_controller"],
    "horizon": [0, -3, 10**6],
    "tau": [NAN, INF, 0.0, -1.0, 1e9],
    "w_position": [-1.0, NAN, INF, 1e9],
    "w_velocity": [-1.0, NAN],
    "w_formation": [-1.0, INF],
    "w_input": [-0.1, NAN],
    "w_slack": [-1.0, 1e9],
    "backend": ["no_such_backend"],
    "solver": ["no_such_solver"],
    "time_limit": [-1.0, NAN, INF, 1e6],
    "scenario": ["no_such_scenario"],
}
# the view checkboxes hold a bool whatever is assigned (viser casts), so none can be bad


def _serves(app) -> bool:
    """Whether the viser server still answers an HTTP request for the page."""
    import urllib.request

    url = f"http://127.0.0.1:{app.server.get_port()}/"
    with urllib.request.urlopen(url, timeout=10) as response:
        return response.status == 200


@pytest.mark.parametrize(
    ("field", "bad"), [(field, bad) for field, values in BAD_VALUES.items() for bad in values]
)
def test_bad_values_are_refused_and_the_last_good_value_comes_back(app, field, bad):
    handle = getattr(app.gui, field)
    good = handle.value
    obstacles, settings = app.sim.obstacles, app.sim.settings
    scenario, controller = app.scenario, app.controller
    handle.value = bad
    app.tick()
    assert app.message.startswith("Refused")
    assert app.gui.message.visible
    assert handle.value == good
    assert app.sim.settings == settings
    assert (app.scenario, app.controller) == (scenario, controller)
    np.testing.assert_array_equal(app.sim.obstacles.positions, obstacles.positions)
    np.testing.assert_array_equal(app.sim.obstacles.velocities, obstacles.velocities)
    np.testing.assert_array_equal(app.sim.obstacles.radii, obstacles.radii)
    assert _serves(app)
    # the session goes on: a good edit afterwards is applied and clears the message
    app.move_obstacle(0, obstacles.positions[0] + 0.5)
    app.tick()
    assert app.message == ""
    np.testing.assert_allclose(app.sim.obstacles.positions[0], obstacles.positions[0] + 0.5)


def test_every_input_field_of_the_gui_is_audited(app):
    """The audit above covers each field the app creates (a new field must be added there)."""
    import viser

    inputs = {
        name
        for name, handle in vars(app.gui).items()
        if isinstance(handle, viser.GuiInputHandle)
        and not isinstance(handle, (viser.GuiButtonHandle, viser.GuiUploadButtonHandle))
    }
    checkboxes = {n for n in inputs if isinstance(getattr(app.gui, n).value, bool)}
    assert checkboxes  # the view switches
    assert inputs - checkboxes == set(BAD_VALUES)


def _raw_update(client, handle, value) -> None:
    from vompc_edu.viewer._viser_compat import handle_uuid

    client.send(
        {"type": "GuiUpdateMessage", "uuid": handle_uuid(handle), "updates": {"value": value}}
    )


def test_values_of_a_wrong_type_from_a_client_change_nothing_and_the_sender_sees_the_kept_one(
    app,
):
    from viewer_client import HeadlessClient

    from vompc_edu.viewer import ViewerLoop

    g = app.gui
    loop = ViewerLoop(app)
    loop.start()
    client = HeadlessClient(app.server.get_port())
    try:
        assert client.wait_for(lambda: len(app.server.get_clients()) == 1)
        with app.lock:
            obstacles, settings = app.sim.obstacles, app.sim.settings
        # what a client can send that viser does not cast away: lists of the wrong length,
        # NaN; what viser cannot cast (strings, null) it drops before the app sees it
        cases = [
            (g.obs_position, [1.0, 2.0, 3.0]),
            (g.obs_velocity, [0.1]),
            (g.obs_radius, "abc"),
            (g.obs_radius, None),
            (g.horizon, "20"),
            (g.tau, NAN),
            (g.speed, [1.0, 2.0]),
            (g.robot, 3),
            (g.solver, None),
        ]
        for handle, bad in cases:
            kept = handle.value
            _raw_update(client, handle, bad)
            assert client.wait_for(lambda h=handle, k=kept: h.value == k and _same(client, h, k))
        with app.lock:
            assert app.sim.settings == settings
            np.testing.assert_array_equal(app.sim.obstacles.positions, obstacles.positions)
            np.testing.assert_array_equal(app.sim.obstacles.velocities, obstacles.velocities)
            np.testing.assert_array_equal(app.sim.obstacles.radii, obstacles.radii)
        assert _serves(app)
        # the connection still carries edits
        _raw_update(client, g.obs_radius, 0.5)
        assert client.wait_for(lambda: float(app.sim.obstacles.radii[app.selected_obstacle]) == 0.5)
        assert client.error is None
    finally:
        client.close()
        loop.stop()


def _same(client, handle, value) -> bool:
    shown = client.value(handle)
    if isinstance(value, tuple):
        return shown is not None and tuple(shown) == value
    return shown == value


def _scenario_text(name: str = "head_on", **mpc) -> bytes:
    sc = load_scenario(name)
    if mpc:
        sc = sc.replace(mpc=sc.mpc.with_changes(**mpc))
    return sc.to_toml().encode()


BAD_UPLOADS = {
    "random bytes": bytes(np.random.default_rng(3).integers(0, 256, 4096, dtype=np.uint8)),
    "not UTF-8": "name = 'caf\u00e9'".encode("latin-1"),
    "empty": b"",
    "not TOML": b"this is = = not TOML",
    "TOML but no scenario": b"[table]\nkey = 1\n",
    "scenario with an unknown field": _scenario_text().replace(
        b"[scenario]", b"[scenario]\ncolour = 'red'"
    ),
    "solver not installed": _scenario_text(backend="qpsolvers", solver="gurobi"),
    "too long a horizon": _scenario_text(horizon=500),
    "too large": b"#" * 2_000_000,
}


@pytest.mark.parametrize("kind", list(BAD_UPLOADS))
def test_an_upload_that_is_no_valid_scenario_is_refused_with_a_message(app, kind):
    scenario, settings = app.scenario, app.sim.settings
    app.request("upload", f"{kind}.toml", BAD_UPLOADS[kind])
    app.tick()
    assert app.message.startswith("Refused")
    assert app.gui.message.visible
    assert app.scenario == scenario
    assert app.sim.settings == settings
    assert app.gui.scenario.value == SCENARIO
    assert _serves(app)
    app.request("step")
    app.tick()
    assert app.sim.log.n_steps == 1


def test_an_idle_tick_sends_nothing(app):
    app.gui.obs_radius.value = -2.0  # refused, restored by the app itself
    app.tick()
    updates = app.scene.nodes.updates
    assert not app.tick()
    assert app.scene.nodes.updates == updates


def test_many_edits_do_not_grow_the_scene(app):
    g = app.gui
    # nodes are made the first time they are needed: show everything once
    g.all_robots.value = True
    g.show_robot_vo.value = True
    for _ in range(3):
        app.request("step")
        app.tick()
    count = app.node_count
    viser_nodes = getattr(app.server.scene, "_handle_from_node_name", None)
    viser_count = len(viser_nodes) if viser_nodes is not None else None
    rng = np.random.default_rng(7)
    solvers = tuple(
        name for name in ("auto", "piqp", "daqp") if name in ("auto", *available_solvers())
    )
    for k in range(30):
        app.move_obstacle(k % 2, rng.uniform((-3, -9), (6, -6)))
        if k % 7 == 0:
            g.obs_velocity.value = tuple(float(x) for x in rng.uniform(-0.3, 0.3, size=2))
        if k % 11 == 0:
            g.solver.value = solvers[k % len(solvers)]
        if k % 13 == 0:
            g.robot.value = g.robot.options[k % len(g.robot.options)]
            g.all_robots.value = not g.all_robots.value
        if k % 17 == 0:
            app.request("step")
        app.tick()
    assert app.node_count == count
    if viser_count is not None:
        assert len(viser_nodes) == viser_count
    # nor viser's buffer of messages kept for browsers that connect later
    from vompc_edu.viewer._viser_compat import broadcast_buffer

    buffer = broadcast_buffer(app.server)
    if buffer is not None:
        held, sent = len(buffer.message_from_id), app.scene.nodes.updates
        for k in range(40):
            app.move_obstacle(k % 2, rng.uniform((-3, -9), (6, -6)))
            g.obs_velocity.value = tuple(float(x) for x in rng.uniform(-0.3, 0.3, size=2))
            app.tick()
        # each update replaces the previous one of the same property: hundreds sent, a
        # handful kept (a property set for the first time)
        assert app.scene.nodes.updates - sent > 400
        assert len(buffer.message_from_id) - held < 20
    # adding obstacles creates their nodes once; removing and adding again reuses them
    app.request("add_obstacle")
    app.tick()
    grown = app.node_count
    assert grown > count
    for _ in range(5):
        app.request("remove_obstacle")
        app.tick()
        app.request("add_obstacle")
        app.tick()
    assert app.node_count == grown
    assert app.scene.nodes.nodes["/obstacles/2"].visible
    app.request("remove_obstacle")
    app.tick()
    assert not app.scene.nodes.nodes["/obstacles/2"].visible


def test_callbacks_in_any_order_leave_the_last_gui_value_applied(app):
    g = app.gui
    values = [(0.01 * k, -0.01 * k) for k in range(40)]
    barrier = threading.Barrier(8)

    def writer(chunk):
        barrier.wait()
        for v in chunk:
            g.obs_velocity.value = v

    threads = [threading.Thread(target=writer, args=(values[k::8],)) for k in range(8)]
    for t in threads:
        t.start()
    while any(t.is_alive() for t in threads):
        app.tick()
    for t in threads:
        t.join()
    app.tick()
    np.testing.assert_allclose(
        app.sim.obstacles.velocities[app.selected_obstacle], g.obs_velocity.value
    )


def test_two_clients_editing_one_obstacle_at_once_end_in_one_state_they_both_show(app):
    """Two websocket clients send crossing edits; the server, the scene and both agree."""
    import random

    from viewer_client import HeadlessClient

    from vompc_edu.viewer import ViewerLoop

    g = app.gui
    j = app.selected_obstacle
    gizmo = f"/obstacles/{j}"
    loop = ViewerLoop(app)
    loop.start()
    clients = [HeadlessClient(app.server.get_port()) for _ in range(2)]
    try:
        assert clients[0].wait_for(lambda: len(app.server.get_clients()) == 2)
        for c in clients:  # each has the panel as the server sent it
            assert c.wait_for(lambda c=c: c.value(g.obs_velocity) is not None)
        barrier = threading.Barrier(2)
        sent: dict[str, list] = {"velocity": [], "radius": [], "tau": [], "position": []}

        def edit(c: HeadlessClient, sign: float, seed: int) -> None:
            rng = random.Random(seed)
            barrier.wait()
            for k in range(1, 25):
                v = (round(sign * 0.01 * k, 4), round(-sign * 0.02 * k, 4))
                r = round(0.3 + 0.01 * k + (0.005 if sign > 0 else 0.0), 4)
                tau = round(2.0 + 0.1 * k + (0.05 if sign > 0 else 0.0), 4)
                p = (round(1.0 + sign * 0.05 * k, 4), round(-6.0 - 0.03 * k, 4), 0.0)
                c.set_value(g.obs_velocity, v)
                c.set_value(g.obs_radius, r)
                c.set_value(g.tau, tau)
                c.drag(gizmo, [(p[0] - 0.1, p[1], 0.0), p])
                sent["velocity"].append(v)
                sent["radius"].append(r)
                sent["tau"].append(tau)
                sent["position"].append(p[:2])
                if rng.random() < 0.3:
                    threading.Event().wait(rng.uniform(0.0, 0.004))

        threads = [
            threading.Thread(target=edit, args=(c, s, n))
            for n, (c, s) in enumerate(zip(clients, (1.0, -1.0), strict=True))
        ]
        for t in threads:
            t.start()
        for t in threads:
            t.join()

        def state():
            with app.lock:
                obs = app.sim.obstacles
                return {
                    "velocity": tuple(obs.velocities[j]),
                    "radius": float(obs.radii[j]),
                    "tau": float(app.sim.settings.tau),
                    "position": tuple(obs.positions[j]),
                    "gui": (g.obs_velocity.value, g.obs_radius.value, g.tau.value),
                    "gizmo": tuple(app.scene.nodes.nodes[gizmo].position[:2]),
                    "drawn": tuple(app.scene.last_drawn[gizmo]),
                    "busy": app.busy or bool(app._fields or app._drags or app._actions),
                }

        def agreed() -> bool:
            s = state()
            if s["busy"]:
                return False
            for c in clients:
                shown = (c.value(g.obs_velocity), c.value(g.obs_radius), c.value(g.tau))
                pos = c.positions.get(gizmo)
                if shown[0] is None or pos is None:
                    return False
                if not np.allclose(shown[0], s["velocity"]) or shown[1:] != (
                    s["radius"],
                    s["tau"],
                ):
                    return False
                if not np.allclose(pos[:2], s["position"]):
                    return False
            return True

        # the crossing edits end in one state both clients show; the last round starts from
        # there, so the frames the paused client leaves unread are that round's only
        assert clients[0].wait_for(agreed, timeout=20.0), (state(), [c.values for c in clients])
        # a last round whose edits cross on the wire: the second client sends its edit
        # after the server has echoed the first one's, before it reads that echo; viser's
        # echo alone then leaves it showing the first client's value
        a, b = clients
        b.pause_reading()
        try:
            for n, c in enumerate((a, b)):
                v = (0.05 * (n + 1), -0.05)
                r, tau, p = 0.4 + 0.05 * n, 3.0 + 0.5 * n, (0.5 + n, -7.0, 0.0)
                c.set_value(g.obs_velocity, v)
                c.set_value(g.obs_radius, r)
                c.set_value(g.tau, tau)
                c.drag(gizmo, [p])
                sent["velocity"].append(v)
                sent["radius"].append(r)
                sent["tau"].append(tau)
                sent["position"].append(p[:2])
                if c is a:  # the first client's edits are in and echoed before b sends
                    assert a.wait_for(
                        lambda v=v, r=r, tau=tau: (
                            g.obs_velocity.value == v
                            and g.obs_radius.value == r
                            and g.tau.value == tau
                        )
                    ), (g.obs_velocity.value, g.obs_radius.value, g.tau.value, v, r, tau)
                    threading.Event().wait(0.1)
        finally:
            b.resume_reading()

        assert clients[0].wait_for(agreed, timeout=20.0), (state(), [c.values for c in clients])
        s = state()
        # one state: the simulation, the GUI fields, the gizmo and the drawn scene agree
        np.testing.assert_allclose(s["gui"][0], s["velocity"])
        assert s["gui"][1:] == (s["radius"], s["tau"])
        np.testing.assert_allclose(s["gizmo"], s["position"])
        np.testing.assert_allclose(s["drawn"], s["position"])
        # ... it is one of the values sent (the last to arrive wins) ...
        assert s["velocity"] in sent["velocity"]
        assert s["radius"] in sent["radius"]
        assert s["tau"] in sent["tau"]
        assert any(np.allclose(s["position"], p) for p in sent["position"])
        # ... and the drawn overlays were solved for it: p_rel = p_b - p_a at step 0
        with app.lock:
            for r, res in enumerate(app.results):
                hp = res.halfplanes
                m = hp.sources.index(("obstacle", j))
                p_a = app.sim.model.position(app.sim.states[r])
                np.testing.assert_allclose(
                    hp.relative_position[0, m], np.array(s["position"]) - p_a, atol=1e-12
                )
                assert hp.radius[m] == pytest.approx(app.sim.safety_radii[r] + s["radius"])
                drawn = app.scene.last_drawn[f"/horizons/{r}"]
                np.testing.assert_allclose(drawn, res.states[:, :2], atol=1e-12)
        assert all(c.error is None for c in clients)
    finally:
        for c in clients:
            c.close()
        loop.stop()


def test_gizmo_drag_moves_the_obstacle_and_the_browser_keeps_the_gizmo_while_held(app):
    handle = app.scene.nodes.nodes["/obstacles/0"]
    start = np.array([2.0, 1.0, 0.0])
    for phase, pos in (("start", start), ("update", start + np.array([0.5, 0.2, 0.0]))):
        handle.position = pos
        app._on_gizmo(0, SimpleNamespace(phase=phase, target=handle))
        app.tick()
        assert 0 in app.scene.dragging
    np.testing.assert_allclose(app.sim.obstacles.positions[0], [2.5, 1.2])
    app._on_gizmo(0, SimpleNamespace(phase="end", target=handle))
    app.tick()
    assert 0 not in app.scene.dragging
    np.testing.assert_allclose(handle.position[:2], [2.5, 1.2])


def test_recorded_steps_are_drawn_read_only_from_the_log(app):
    app.gui.show_unreachable.value = True
    drawn = {}
    for k in range(8):
        app.request("step")
        app.tick()
        if k == 3:
            drawn = {name: v.copy() for name, v in app.scene.last_drawn.items()}
            step = app.sim.log.n_steps
    app.gui.time.value = step
    app.tick()
    assert app.view_step == step
    for name in ("/horizons/0", "/horizons/2", "/obstacles/0", "/oca/0/0/line", "/vo/0/1/fill"):
        np.testing.assert_allclose(app.scene.last_drawn[name], drawn[name], atol=1e-12)
    positions = app.sim.obstacles.positions.copy()
    app.move_obstacle(0, (0.0, 0.0))
    app.tick()
    assert app.message.startswith("Refused: the recorded run is read-only")
    np.testing.assert_array_equal(app.sim.obstacles.positions, positions)
    # the gizmo is put back where the recording has the obstacle
    np.testing.assert_allclose(app.scene.last_drawn["/obstacles/0"], drawn["/obstacles/0"])
    app.request("live")
    app.tick()
    assert app.view_step is None
    app.move_obstacle(0, (0.0, 0.0))
    app.tick()
    np.testing.assert_allclose(app.sim.obstacles.positions[0], [0.0, 0.0])


def test_play_advances_one_period_per_dt_over_speed_of_wall_time(app):
    app.gui.speed.value = 2.0
    app.tick(now=100.0)
    app.request("play")
    app.tick(now=100.0)
    dt = app.sim.dt
    app.tick(now=100.0 + 0.9 * dt / 2.0)
    assert app.sim.log.n_steps == 0
    app.tick(now=100.0 + 1.01 * dt / 2.0)
    assert app.sim.log.n_steps == 1
    app.request("pause")
    app.tick(now=100.0 + 10 * dt)
    assert app.sim.log.n_steps == 1


def test_failed_solve_shows_its_fallback_in_the_readouts(app):
    def fail(stage, budget=None, *, continued=False):
        return QPSolution(
            found=False, status="error: forced", solver="x", backend="direct", form="sparse"
        )

    for c in app.sim.controllers:
        c.solver.solve = fail
        c.settings = c.settings.with_changes(fallback_solvers=())
    app.move_obstacle(0, app.sim.obstacles.positions[0] + 0.1)
    assert app.tick()
    kinds = {r.fallback for r in app.results}
    assert kinds <= {"shifted_plan", "brake"}
    assert any(f"**{k}**" in app.gui.readout.content for k in kinds)
    app.request("step")
    app.tick()
    assert app.sim.log.n_steps == 1


def test_exported_scenario_replays_the_edit_and_the_settings(app):
    for _ in range(5):
        app.request("step")
        app.tick()
    target = np.array([2.0, 2.0])
    app.move_obstacle(0, target)
    app.gui.tau.value = 3.0
    app.tick()
    exported = scenario_from_toml(app.export_scenario_toml(), "exported.toml")
    assert exported.mpc == app.sim.settings
    replay = Simulation(exported)
    for _ in range(5):
        replay.make_step()
    np.testing.assert_allclose(replay.obstacles.positions[0], target, atol=1e-9)
    np.testing.assert_allclose(replay.obstacles.positions[1], app.sim.obstacles.positions[1])


def test_exported_log_loads_back_with_every_step(app):
    for _ in range(4):
        app.request("step")
        app.tick()
    app.request("add_obstacle")
    app.tick()
    app.request("step")
    app.tick()
    log = SimLog.load(io.BytesIO(app.export_log_npz()))
    assert log.n_steps == 5
    np.testing.assert_allclose(log.arrays()["times"], app.sim.log.records["times"])


def test_uploads_bad_toml_refused_good_toml_loads_another_team(app):
    app.request("upload", "broken.toml", b"[scenario\nname = ")
    app.tick()
    assert app.message.startswith("Refused")
    assert app.scenario.name == SCENARIO
    text = load_scenario("head_on").to_toml().encode()
    app.request("upload", "head_on.toml", text)
    app.tick()
    assert app.message == ""
    assert app.scenario.name == "head_on"
    assert app.sim.n_robots == 1
    assert not app.scene.nodes.nodes["/robots/1"].visible
    assert app.gui.scenario.value == "head_on"


def test_reset_restarts_from_the_edited_scenario(app):
    for _ in range(4):
        app.request("step")
        app.tick()
    app.move_obstacle(1, (3.0, 0.0))
    app.tick()
    v = app.sim.obstacles.velocities[1].copy()
    app.request("reset")
    app.tick()
    assert app.sim.t == 0.0
    np.testing.assert_allclose(app.sim.obstacles.positions[1], np.array([3.0, 0.0]) - 2.0 * v)


def test_a_scenario_whose_first_step_fails_is_refused_and_the_run_goes_on(app, monkeypatch):
    import vompc_edu.viewer.jobs as jobs_module

    class Failing(Simulation):
        def solve(self):
            raise FloatingPointError("forced failure")

    monkeypatch.setattr(jobs_module, "Simulation", Failing)
    app.gui.scenario.value = "head_on"
    app.tick()
    assert app.message.startswith("Refused: head_on with vompc: forced failure")
    assert app.scenario.name == SCENARIO
    assert app.gui.scenario.value == SCENARIO
    app.request("step")
    app.tick()
    assert app.sim.log.n_steps == 1


def test_collision_readout_counts_pairs_in_contact_during_a_period(app):
    sim = app.sim
    i = app.options.selected
    p = sim.model.position(sim.states[i])
    app.move_obstacle(0, p)  # on top of the robot: in contact during the next period
    app.tick()
    app.request("step")
    app.tick()
    assert "collisions so far: **1** pairs" in app.gui.readout.content
    assert "smallest clearance so far -" in app.gui.readout.content


def test_collision_readout_counts_an_obstacle_crossing_a_robot_between_two_samples(app):
    """At 10 m/s the obstacle moves 1 m per sample interval (0.1 s): it starts 1.5 m below
    the robot and 0.3 m to its side, so no sample is in contact (0.58 m at the nearest
    two) but it passes 0.3 m from the robot's centre in between (contact: 0.5 m)."""
    g = app.gui
    sim = app.sim
    i = app.options.selected
    g.obstacle.value = app.obstacle_names[0]
    app.tick()
    g.obs_velocity.value = (0.0, 10.0)
    app.tick()
    p = sim.model.position(sim.states[i])
    app.move_obstacle(0, p + np.array([0.3, -1.5]))
    app.tick()
    app.request("step")
    app.tick()
    assert "collisions so far: **1** pairs" in app.gui.readout.content
    m = compute_metrics(app.sim.log)
    assert m.obstacle_collisions == 1
    assert m.collision_samples == 0


# ------------------------------------------------------------------- serving and security


def test_share_links_are_disabled(server):
    assert server.request_share_url() is None


def test_exposure_warning_only_for_hosts_beyond_this_machine():
    assert exposure_warning("127.0.0.1", 8080) is None
    assert exposure_warning("localhost", 8080) is None
    text = exposure_warning("0.0.0.0", 8080)
    assert "0.0.0.0:8080" in text
    assert "no login" in text


def test_run_viewer_refuses_a_bad_scenario_before_serving():
    with pytest.raises(ScenarioError):
        run_viewer("no_such_scenario", port=0)
    with pytest.raises(ValueError, match="controller"):
        run_viewer(SCENARIO, port=0, controller="nope")


def test_cli_viewer_bad_scenario_is_one_line_and_exit_code_2(capsys):
    assert cli_main(["viewer", "no_such_scenario", "--port", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "no_such_scenario" in err[0]


def test_start_viewer_serves_and_warns_when_exposed(capsys):
    viewer = start_viewer(SCENARIO, host="127.0.0.2", port=0)
    try:
        assert viewer.loop.is_alive()
        assert viewer.hub.app is not None
        assert viewer.hub.app.scenario.name == SCENARIO
        assert viewer.url == f"http://127.0.0.2:{viewer.server.get_port()}"
    finally:
        viewer.stop()
    assert not viewer.loop.is_alive()
    captured = capsys.readouterr()
    assert "WARNING" in captured.err
    assert "http://127.0.0.2:" in captured.out


# ------------------------------------------------------------------------- time limit


def _hold_solver(app, robot: int = 0):
    """Make robot `robot`'s QP unit wait for the returned gate (set it to let it finish)."""
    gate = threading.Event()
    entered = threading.Event()
    unit = app.sim.controllers[robot].solver
    original = unit.solve

    def held(stage, budget=None, *, continued=False):
        entered.set()
        assert gate.wait(30.0), "the test never released the solver"
        return original(stage, budget, continued=continued)

    unit.solve = held
    return gate, entered


def test_time_limit_is_a_setting_shown_and_exported(app):
    g = app.gui
    g.time_limit.value = 0.25
    app.tick()
    assert app.message == ""
    assert app.sim.settings.time_limit == 0.25
    assert all(c.solver.time_limit == 0.25 for c in app.sim.controllers)
    exported = scenario_from_toml(app.export_scenario_toml(), "exported.toml")
    assert exported.mpc.time_limit == 0.25
    g.time_limit.value = 0.0  # 0 means none
    app.tick()
    assert app.sim.settings.time_limit is None
    assert g.time_limit.value == 0.0


def test_a_late_solve_returns_the_tick_at_the_limit_and_applies_the_result_later(app):
    import time

    g = app.gui
    limit = 0.05
    g.time_limit.value = limit
    app.tick()
    assert app.wait_idle(30.0)  # the re-solve of the time-limit edit is over before the hold
    gate, entered = _hold_solver(app)
    i = app.options.selected
    drawn_before = app.scene.last_drawn[f"/horizons/{i}"].copy()
    target = app.sim.obstacles.positions[0] + np.array([0.7, -0.4])
    app.move_obstacle(0, target)
    t0 = time.perf_counter()
    app.tick()
    elapsed = time.perf_counter() - t0
    try:
        assert entered.is_set()  # the tick returned while the solver still runs
        assert not gate.is_set()
        assert elapsed < limit + 1.0  # the wait is bounded by the limit (+ drawing, generous)
        assert app.late
        assert "solving… (late)" in g.readout.content
        assert "solving… (late)" in g.status.content
        # the last result stays drawn
        np.testing.assert_array_equal(app.scene.last_drawn[f"/horizons/{i}"], drawn_before)
        # an edit of the simulation waits; a view change applies at once
        positions = app.sim.obstacles.positions.copy()
        app.move_obstacle(1, positions[1] + 0.3)
        g.show_vo.value = False
        t0 = time.perf_counter()
        app.tick()
        assert time.perf_counter() - t0 < limit + 1.0
        assert not app.options.show_vo
        np.testing.assert_array_equal(app.sim.obstacles.positions, positions)
    finally:
        gate.set()
    assert app.wait_idle(30.0)
    assert not app.late
    assert "late" not in g.readout.content
    # both moves are in, and the drawn results were solved for them: p_rel = p_b - p_a
    np.testing.assert_allclose(app.sim.obstacles.positions[0], target)
    np.testing.assert_allclose(app.sim.obstacles.positions[1], positions[1] + 0.3)
    for r, res in enumerate(app.results):
        hp = res.halfplanes
        p_a = app.sim.model.position(app.sim.states[r])
        for j in range(2):
            m = hp.sources.index(("obstacle", j))
            np.testing.assert_allclose(
                hp.relative_position[0, m], app.sim.obstacles.positions[j] - p_a, atol=1e-12
            )


def test_playing_with_a_late_solve_waits_for_it_without_blocking_the_tick(app):
    import time

    limit = 0.05
    app.gui.time_limit.value = limit
    app.tick(now=0.0)
    assert app.wait_idle(30.0)  # the re-solve of the time-limit edit is over before the hold
    gate, _ = _hold_solver(app)
    app.request("play")
    app.tick(now=0.0)
    dt = app.sim.dt
    # one period due: a step with the solved results, then the next step's solve (late)
    app.tick(now=0.6 * dt)
    app.tick(now=1.2 * dt)
    assert app.sim.log.n_steps == 1
    try:
        assert app.late
        for k in range(3, 9):
            t0 = time.perf_counter()
            app.tick(now=0.6 * k * dt)
            assert time.perf_counter() - t0 < limit + 1.0
        assert app.sim.log.n_steps == 1  # no step without the current step's solve
        assert app.playing
    finally:
        gate.set()
    assert app.wait_idle(30.0)
    app.tick(now=0.6 * 9 * dt)
    assert app.sim.log.n_steps == 2


def test_a_late_scenario_load_keeps_the_session_until_it_is_ready(app, monkeypatch):
    import vompc_edu.viewer.jobs as jobs_module

    app.gui.time_limit.value = 0.05
    app.tick()
    assert app.wait_idle(30.0)  # the re-solve of the time-limit edit is over before the load
    gate = threading.Event()

    class Held(Simulation):
        def solve(self):
            assert gate.wait(30.0)
            return super().solve()

    monkeypatch.setattr(jobs_module, "Simulation", Held)
    app.gui.scenario.value = "head_on"
    app.tick()
    try:
        assert app.late
        assert app.scenario.name == SCENARIO
        assert "loading head_on… (late)" in app.gui.readout.content
    finally:
        gate.set()
    assert app.wait_idle(30.0)
    assert app.scenario.name == "head_on"
    assert app.message == ""


def test_a_client_value_not_yet_queued_survives_a_redraw_of_the_editor(app):
    """viser stores a client's value before it runs the field's callback; a redraw of the
    obstacle editor in between must not write the frame's value over it."""
    g = app.gui
    j = app.selected_obstacle
    radius = float(app.sim.obstacles.radii[j])
    g.obs_radius._impl.value = radius + 0.25  # stored by viser, callback still to come
    app.move_obstacle(j, app.sim.obstacles.positions[j] + 0.2)  # the editor is redrawn
    app.tick()
    assert g.obs_radius.value == pytest.approx(radius + 0.25)
    app._on_field("obs_radius", None)  # the callback arrives
    app.tick()
    assert float(app.sim.obstacles.radii[j]) == pytest.approx(radius + 0.25)
    # and once applied, the editor follows the simulation again
    app.move_obstacle(j, app.sim.obstacles.positions[j] + 0.2)
    app.tick()
    assert g.obs_radius.value == pytest.approx(radius + 0.25)


def _track_by_walking(app, name, first, k):
    """Obstacle `name`'s trail over steps `first..k-1`, walked from scratch (the oracle)."""
    rec = app.sim.log.records
    pts, last = [], None
    for step in range(first, k):
        at = app.history.names_at[step]
        if name not in at:
            last = None
            continue
        j = at.index(name)
        p = np.asarray(rec["obstacle_positions"][step][j], dtype=float)
        v = np.asarray(rec["obstacle_velocities"][step][j], dtype=float)
        follows = last is not None and np.hypot(*(p - last[0])) <= (
            1.5 * np.hypot(*last[1]) * app.sim.dt + 1e-6
        )
        if not follows:
            pts.append(np.full(2, np.nan))
        pts.append(p)
        last = (p, v)
    return np.array(pts).reshape(-1, 2), last


def test_obstacle_trails_kept_step_by_step_equal_the_trails_walked_again(app, monkeypatch):
    from vompc_edu.viewer import history as history_module

    monkeypatch.setattr(history_module, "TRAIL_STEPS", 12)  # the window slides within the test
    checked = 0

    def check():
        nonlocal checked
        k = app.sim.log.n_steps if app._view_k is None else app._view_k
        first = max(0, k - history_module.TRAIL_STEPS)
        for name in {*app._obstacle_names, *(n for at in app.history.names_at for n in at)}:
            got, got_last = app.history.obstacle_track(name, first, k)
            ref, ref_last = _track_by_walking(app, name, first, k)
            np.testing.assert_array_equal(got, ref)
            assert (got_last is None) == (ref_last is None)
            checked += 1

    for step in range(40):
        if step == 5:
            app.move_obstacle(0, app.sim.obstacles.positions[0] + 1.0)  # a break in its trail
        if step == 10:
            app.request("add_obstacle")
        if step == 25:
            app.request("remove_obstacle")
        if step == 30:
            app.request("scrub", 18)  # back in the recording: a shorter trail
            app.tick()
            check()
            app.request("live")
        app.request("step")
        app.tick()
        check()
    assert checked > 80


def test_the_solve_worker_runs_only_while_a_time_limit_is_set(app):
    """With a time limit the re-solves run on one worker thread (a `ThreadPoolExecutor`);
    once the limit is back to none, no worker thread is left idling."""

    def workers():
        return [t for t in threading.enumerate() if t.name.startswith("vompc-viewer-solve")]

    before = set(workers())
    app.gui.time_limit.value = 0.5
    app.tick()
    assert app.wait_idle(30.0)
    app.move_obstacle(0, app.sim.obstacles.positions[0] + 0.2)
    app.tick()
    assert app.wait_idle(30.0)
    started = [t for t in workers() if t not in before]
    assert len(started) == 1  # one worker for every job of the session
    assert app.sim.settings.time_limit == 0.5
    app.gui.time_limit.value = 0.0
    app.tick()
    assert app.wait_idle(30.0)
    assert app.sim.settings.time_limit is None
    started[0].join(10.0)
    assert not started[0].is_alive()


def test_the_field_and_action_tables_name_every_control_and_real_handlers(app):
    import viser

    from vompc_edu.viewer.gui import ACTIONS, BUTTONS, FIELDS

    inputs = {
        name
        for name, handle in vars(app.gui).items()
        if isinstance(handle, viser.GuiInputHandle)
        and not isinstance(handle, (viser.GuiButtonHandle, viser.GuiUploadButtonHandle))
    }
    assert inputs == set(FIELDS)  # every field the panel shows is read by the table
    buttons = {n for n, h in vars(app.gui).items() if isinstance(h, viser.GuiButtonHandle)}
    assert buttons == {control for control, _ in BUTTONS}
    assert {action for _, action in BUTTONS} <= set(ACTIONS)
    for key, field in FIELDS.items():
        assert callable(getattr(app, field.apply)), key
        assert field.restore is None or callable(getattr(app, field.restore)), key
    for name, action in ACTIONS.items():
        assert callable(getattr(app, action.handler)), name


def test_a_log_whose_horizon_changed_mid_run_exports_padded(app):
    """`SimLog` pads the steps of a shorter horizon with NaN itself: the exported log holds
    every step's recorded predictions, at their own length, and the animation renders."""
    for _ in range(2):
        app.request("step")
        app.tick()
    app.gui.horizon.value = 12
    app.tick()
    assert app.sim.settings.horizon == 12
    for _ in range(2):
        app.request("step")
        app.tick()
    records = app.sim.log.records["predictions"]
    lengths = [np.shape(p)[1] for p in records]
    assert len(set(lengths)) == 2
    log = SimLog.load(io.BytesIO(app.export_log_npz()))
    predictions = log.arrays()["predictions"]
    assert predictions.shape[2] == max(lengths)
    for k, p in enumerate(records):
        n = np.shape(p)[1]
        np.testing.assert_array_equal(predictions[k, :, :n], p)
        assert np.isnan(predictions[k, :, n:]).all()
    assert app.export_animation_gif(max_frames=3)[:6] in (b"GIF87a", b"GIF89a")
