"""The viewer in a lecture hall, without a browser: handshakes, palette, legend, framing,
the velocity-space panel, the session modes, animations and the swarm scenario."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from vompc_edu.palette import robot_rgb

pytest.importorskip("viser")


def test_cli_viewer_refuses_an_unknown_mode_and_a_zero_bound_in_one_line(capsys):
    from vompc_edu.cli import main

    assert main(["viewer", "--mode", "lecture"]) == 2
    assert "invalid choice: 'lecture'" in capsys.readouterr().err
    assert main(["viewer", "--mode", "sandbox", "--max-sandboxes", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "--max-sandboxes: must be at least 1, got 0" in err[-1]


def test_a_bare_tcp_connection_logs_one_line_and_the_server_keeps_serving():
    # the terminal is the oracle: what a lecturer sees when a port scanner knocks
    script = textwrap.dedent(
        """
        import socket, time
        from vompc_edu.viewer import make_server
        from viewer_client import HeadlessClient
        server = make_server("127.0.0.1", 0)
        port = server.get_port()
        upgrade = b"GET / HTTP/1.1\\r\\nUpgrade: websocket\\r\\n\\r\\n"
        for payload in (b"", b"hello\\r\\n\\r\\n", upgrade):
            c = socket.create_connection(("127.0.0.1", port))
            c.sendall(payload)
            time.sleep(0.3)
            c.close()
        time.sleep(0.5)
        with HeadlessClient(port) as client:
            ok = client.wait_for(lambda: client.messages > 0)
        print("served", ok, flush=True)
        server.stop()
        """
    )
    here = f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
    out = subprocess.run(
        [sys.executable, "-c", here + script],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    lines = [line for line in out.stderr.splitlines() if "handshake" in line]
    assert len(lines) == 3, out.stderr
    assert all(line.startswith("vompc viewer: handshake failed from 127.0.0.1:") for line in lines)
    assert "Traceback" not in out.stderr
    assert "invalid HTTP request line: hello" in out.stderr
    assert "served True" in out.stdout


# ------------------------------------------------------------------ palette and legend
def test_the_figures_draw_each_robot_in_the_colour_the_viewer_gives_it():
    from matplotlib.colors import to_rgb

    from vompc_edu.plots import plot_trajectories
    from vompc_edu.scenario import load_scenario
    from vompc_edu.sim import run_scenario
    from vompc_edu.viewer.scene import robot_color

    log = run_scenario(load_scenario("six_robots"), duration=0.5)
    fig = plot_trajectories(log)
    lines = {line.get_label(): line for line in fig.axes[0].get_lines()}
    for i, name in enumerate(log.meta["robots"]):
        np.testing.assert_allclose(
            to_rgb(lines[name].get_color()), np.array(robot_color(i)) / 255, atol=1 / 255
        )


def test_the_legend_names_each_robot_in_its_colour_and_its_checkbox_hides_it(app):
    from vompc_edu.palette import LEGEND, hex_color, legend_rgb

    html = app.gui.legend.content
    for i, robot in enumerate(app.scenario.robots):
        assert f"color:{hex_color(robot_rgb(i))}" in html
        assert robot.name in html
    for key, _mark, _text in LEGEND:
        assert hex_color(legend_rgb(key)) in html
    assert app.gui.legend_folder.visible
    app.gui.show_legend.value = False
    app.tick()
    assert not app.gui.legend_folder.visible


# ------------------------------------------------------------------------ framing
def _pixels(points, position, look_at, w=1280.0, h=800.0, fov=75.0 * np.pi / 180):
    """Pinhole projection of plane points seen straight down from `position` [px]."""
    altitude = position[2]
    rho = (h / 2) / (altitude * np.tan(fov / 2))
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    return np.column_stack(
        [w / 2 + rho * (p[:, 0] - look_at[0]), h / 2 - rho * (p[:, 1] - look_at[1])]
    )


def _scene_points(app):
    sc = app.scenario
    pts = [np.array([r.position for r in sc.robots]), np.asarray(app.history.leader_path)]
    if sc.obstacles:
        pts.append(np.array([o.position for o in sc.obstacles]))
    x0, y0, x1, y1 = app.scene.vspace.bounds()
    pts.append(np.array([[x0, y0], [x1, y1]]))
    return np.concatenate(pts)


@pytest.mark.parametrize("name", ["six_robots", "crowd", "paper_obstacles"])
def test_the_first_view_shows_robots_obstacles_path_and_panel_clear_of_panel_and_toasts(name):
    from vompc_edu.viewer import ViewerApp, make_server
    from vompc_edu.viewer.framing import PANEL_PX, TOAST_PX

    server = make_server("127.0.0.1", 0)
    try:
        app = ViewerApp(server, name)
        cam = server.initial_camera
        px = _pixels(_scene_points(app), np.asarray(cam.position), np.asarray(cam.look_at))
    finally:
        server.stop()
    assert np.all(px[:, 0] >= 0)
    assert np.all(px[:, 0] <= 1280 - PANEL_PX)
    assert np.all(px[:, 1] >= TOAST_PX)
    assert np.all(px[:, 1] <= 800)
    # and it is a close fit, not a far-away camera: the box spans most of the free part
    span = px.max(axis=0) - px.min(axis=0)
    assert span[0] >= 0.8 * (1280 - PANEL_PX) or span[1] >= 0.8 * (800 - TOAST_PX)


def test_fit_view_frames_where_the_robots_are_now(app):
    from vompc_edu.viewer.framing import PANEL_PX, TOAST_PX

    for _ in range(20):
        app.request("step")
        app.tick()
    frame = app.frame
    position, look_at = app.camera_pose(None, app.scenario_bounds(now=True))
    pts = np.vstack([frame.positions, frame.obstacle_positions])
    px = _pixels(pts, position, look_at)
    assert np.all((px[:, 0] >= 0) & (px[:, 0] <= 1280 - PANEL_PX))
    assert np.all((px[:, 1] >= TOAST_PX) & (px[:, 1] <= 800))
    app.request("fit_view")  # with no client connected: nothing to move, no error
    app.tick()
    assert app.message == ""


# ------------------------------------------------------------- velocity-space panel
def test_clipping_keeps_exactly_the_points_inside_both_shapes():
    from vompc_edu.viewer.drawing import polygon_distance
    from vompc_edu.viewer.vspace import clip_polygon_to_box, clip_segment_to_box

    rng = np.random.default_rng(3)
    lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    for _ in range(20):
        ang = np.sort(rng.uniform(0, 2 * np.pi, 7))
        poly = rng.uniform(-0.5, 0.5, 2) + rng.uniform(0.5, 2.5) * np.column_stack(
            [np.cos(ang), np.sin(ang)]
        )
        clipped = clip_polygon_to_box(poly, lo, hi)
        q = rng.uniform(-2.5, 2.5, (300, 2))
        in_box = np.all((q >= lo) & (q <= hi), axis=1)
        in_poly = np.array([polygon_distance(poly, p) == 0.0 for p in q])
        in_clip = (
            np.array([polygon_distance(clipped, p) == 0.0 for p in q])
            if clipped.shape[0] >= 3
            else np.zeros(len(q), bool)
        )
        # points within 1e-9 of an edge may go either way
        near = np.array([min(polygon_distance(poly, p), 1.0) < 1e-6 for p in q]) | (
            np.min(np.abs(np.abs(q) - 1.0), axis=1) < 1e-6
        )
        assert np.array_equal((in_box & in_poly)[~near], in_clip[~near])
        a, b = rng.uniform(-3, 3, (2, 2))
        seg = clip_segment_to_box(a, b, lo, hi)
        t = np.linspace(0, 1, 401)[:, None]
        inside = np.all(np.abs(a + t * (b - a)) <= 1.0, axis=1)
        if seg is None:
            assert not inside[1:-1].any()
        else:
            assert np.all(np.abs(seg) <= 1.0 + 1e-12)
            # the clipped ends lie on the segment a b
            for end in seg:
                d = b - a
                assert abs(d[0] * (end - a)[1] - d[1] * (end - a)[0]) < 1e-9


def _to_velocity(app, points):
    panel = app.scene.vspace
    E = 1.5 * app.frame.vmax
    return (np.asarray(points) - panel.center) * E / panel.half


def test_the_panel_draws_the_library_rows_and_chosen_velocity_of_the_selected_robot(app):
    app.gui.robot.value = "asr2"
    lines = []
    for _ in range(80):  # on into asr2's encounter, until one of its rows can bind
        app.request("step")
        app.tick()
        result = app.results[app.options.selected]
        hp = result.halfplanes
        drawn = app.scene.last_drawn
        lines = [m for m in range(hp.used) if f"/vspace/oca/{m}/line" in drawn]
        if lines:
            break
    assert app.options.selected == 1
    assert "/vspace" in app.scene.nodes
    assert app.scene.nodes.nodes["/vspace"].visible
    assert lines, "no half-plane in the window during asr2's encounter"
    for m in lines:
        v = _to_velocity(app, drawn[f"/vspace/oca/{m}/line"])
        np.testing.assert_allclose(v @ hp.normals[0, m], hp.offsets[0, m], atol=1e-9)
    chosen = app.sim.model.world_velocity(np.asarray(result.states)[1])
    np.testing.assert_allclose(_to_velocity(app, drawn["/vspace/chosen"]), chosen, atol=1e-9)
    pref = app.scenario.leader.velocity(np.array([app.sim.t + app.sim.dt])).reshape(-1, 2)[0]
    np.testing.assert_allclose(_to_velocity(app, drawn["/vspace/preferred"]), pref, atol=1e-9)
    app.gui.show_vspace.value = False
    app.tick()
    assert not app.scene.nodes.nodes["/vspace"].visible


def test_the_panel_cone_moves_with_an_edited_obstacle_velocity(app):
    j = 0
    apex = app.scene.last_drawn[f"/vspace/vo/{j}/apex"].copy()
    v0 = app.sim.obstacles.velocities[j].copy()
    dv = np.array([0.1, -0.05])
    app.gui.obs_velocity.value = tuple(float(x) for x in v0 + dv)
    app.tick()
    moved = app.scene.last_drawn[f"/vspace/vo/{j}/apex"]
    K = app.scene.vspace.half / (1.5 * app.frame.vmax)
    np.testing.assert_allclose(moved - apex, K * dv, atol=1e-9)


# ------------------------------------------------------------------------- modes
def _wait(predicate, timeout=20.0):
    import time

    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.05)


def test_present_mode_refuses_a_watcher_edit_and_applies_the_presenter_one(hub_of):
    from viewer_client import HeadlessClient

    hub = hub_of("present", passcode="424242")
    app = hub.app
    port = hub.server.get_port()
    with HeadlessClient(port) as first:
        _wait(lambda: len(hub._panels) == 1)
        (presenter_id,) = hub._panels
        with HeadlessClient(port) as watcher:
            _wait(lambda: len(hub._panels) == 2)
            v0 = app.sim.obstacles.velocities[0].copy()
            watcher.set_value(app.gui.obs_velocity, (0.3, 0.1))
            _wait(lambda: app.refused_edits == 1)
            with app.lock:
                np.testing.assert_array_equal(app.sim.obstacles.velocities[0], v0)
            # both pages end on the presenter's state
            for page in (first, watcher):
                assert page.wait_for(lambda p=page: p.value(app.gui.obs_velocity) == list(v0))
            panel = hub._panels[presenter_id]
            first.set_value(panel.code, "000000")
            first.set_value(panel.enter, True)
            _wait(lambda: hub._tries.get(presenter_id) == 1)
            assert not hub.presenters
            first.set_value(panel.code, "424242")
            first.set_value(panel.enter, True)
            _wait(lambda: hub.presenters == {presenter_id})
            first.set_value(app.gui.obs_velocity, (0.3, 0.1))
            _wait(lambda: np.allclose(app.sim.obstacles.velocities[0], (0.3, 0.1)))
            assert watcher.wait_for(lambda: watcher.value(app.gui.obs_velocity) == [0.3, 0.1])
            assert app.refused_edits == 1


@pytest.mark.slow
def test_sandboxes_are_private_bounded_and_freed_when_their_page_leaves(hub_of):
    import gc
    import tracemalloc
    import weakref

    from viewer_client import HeadlessClient

    hub = hub_of("sandbox", max_sandboxes=2)
    port = hub.server.get_port()
    a, b, c = (HeadlessClient(port) for _ in range(3))
    try:
        _wait(lambda: len(hub.sandboxes) + len(hub.watchers) == 3)
        assert len(hub.sandboxes) == 2
        assert len(hub.watchers) == 1
        first, second = (hub.sandboxes[k] for k in sorted(hub.sandboxes))
        v0 = first.sim.obstacles.velocities.copy()
        page = a if hub.session_of(min(hub.sandboxes)) is first else b
        page.set_value(first.gui.obs_velocity, (0.3, 0.1))
        _wait(lambda: np.allclose(first.sim.obstacles.velocities[0], (0.3, 0.1)))
        np.testing.assert_array_equal(second.sim.obstacles.velocities, v0)
        (watching,) = hub.watchers.values()
        c.set_value(watching.gui.obs_velocity, (0.3, 0.1))
        _wait(lambda: watching.refused_edits == 1)
        np.testing.assert_array_equal(watching.sim.obstacles.velocities, v0)
    finally:
        for page in (a, b, c):
            page.close()
    _wait(lambda: not hub.sandboxes and not hub.watchers)
    gc.collect()
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        refs, held = [], []
        for _ in range(20):
            with HeadlessClient(port):
                _wait(lambda: len(hub.sandboxes) == 1)
                refs.append(weakref.ref(next(iter(hub.sandboxes.values()))))
                gc.collect()
                held.append(tracemalloc.get_traced_memory()[0] - base)
            _wait(lambda: not hub.sandboxes)
        gc.collect()
        left = tracemalloc.get_traced_memory()[0] - base
    finally:
        tracemalloc.stop()
    assert all(r() is None for r in refs)  # every sandbox freed
    # what stays after 20 sandboxes came and went is a small part of what one holds
    assert left < 0.25 * np.median(held)


def test_no_obstacle_wears_a_robot_colour_or_a_role_colour():
    from vompc_edu.palette import OBSTACLE_RGB, ROBOT_RGB, ROLE_RGB

    taken = np.array([*ROBOT_RGB, ROLE_RGB["forbidden"], ROLE_RGB["slack"]], dtype=float)
    for c in OBSTACLE_RGB:
        assert np.min(np.abs(taken - np.array(c)).max(axis=1)) >= 40, c


# --------------------------------------------------------------------- animations
def test_an_animation_has_one_frame_per_logged_state_or_the_thinned_count(tmp_path):
    from PIL import Image

    from vompc_edu.plots import animate_run, animation_frames
    from vompc_edu.scenario import load_scenario
    from vompc_edu.sim import run_scenario

    log = run_scenario(load_scenario("head_on"), duration=3.0)
    n_states = log.arrays()["states"].shape[0]
    assert n_states == log.n_steps + 1
    path = tmp_path / "run.gif"
    assert animate_run(log, path) == n_states
    assert Image.open(path).n_frames == n_states
    frames = animation_frames(log, max_frames=4)
    assert frames[0] == 0
    assert frames[-1] == n_states - 1
    assert animate_run(log, tmp_path / "thin.gif", max_frames=4) == 4
    assert Image.open(tmp_path / "thin.gif").n_frames == 4


def test_cli_run_animate_writes_the_frames_of_the_logged_run(tmp_path, capsys):
    from PIL import Image

    from vompc_edu.cli import main
    from vompc_edu.sim import SimLog

    gif = tmp_path / "slides" / "run.gif"
    out = str(tmp_path / "out")
    code = main(
        ["run", "head_on", "--duration", "2", "--no-progress", "--out", out, "--animate", str(gif)]
    )
    assert code == 0
    log = SimLog.load(tmp_path / "out" / "log.npz")
    assert Image.open(gif).n_frames == log.n_steps + 1
    assert f"({log.n_steps + 1} frames)" in capsys.readouterr().out


def test_cli_run_animate_refuses_an_unknown_type_before_running(tmp_path, capsys):
    from vompc_edu.cli import main

    assert main(["run", "head_on", "--animate", str(tmp_path / "run.avi")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "animation must be .gif or .mp4" in err[0]


def test_the_viewer_exports_the_run_so_far_as_a_gif(app):
    import io

    from PIL import Image

    for _ in range(3):
        app.request("step")
        app.tick()
    app.request("export_gif")
    app.tick()
    name, content = app.last_download
    assert name == "paper_obstacles_vompc.gif"
    assert Image.open(io.BytesIO(content)).n_frames == app.sim.log.n_steps + 1


# ------------------------------------------------------------------- the benchmark
@pytest.mark.slow
def test_bench_viewer_quick_writes_both_scenarios_with_rtf_and_edit_times(tmp_path):
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "bench.json"
    cmd = [sys.executable, str(root / "benchmarks" / "bench_viewer.py"), "--quick"]
    cmd += ["--edits", "2", "--steps", "2", "--time", "1", "--json", str(out)]
    subprocess.run(cmd, check=True, capture_output=True, timeout=600)
    data = json.loads(out.read_text())
    assert set(data) == {"paper_obstacles", "swarm"}
    assert data["swarm"]["robots"] >= 30
    assert data["swarm"]["obstacles"] >= 10
    for entry in data.values():
        assert entry["realtime_factor"] > 0
        assert entry["edit_to_redraw_ms"] == entry["edit_to_redraw"]["median"] > 0
        assert entry["time"] == pytest.approx(2 * 0.5)  # the two periods played
