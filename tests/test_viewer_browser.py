"""The viewer in a real browser: headless Debian chromium driven by playwright.

One viewer session (server, app and loop thread) serves every test of this module, as it
would a lecture hall; each test checks what it changed against the server's state.
"""

from __future__ import annotations

import io
import time
from pathlib import Path

import numpy as np
import pytest
from browser import RENDERING, require_chromium

pytestmark = pytest.mark.browser

VIEWPORT = {"width": 1280, "height": 800}

sync_api = require_chromium()
pytest.importorskip("viser")
Image = pytest.importorskip("PIL.Image")

from vompc_edu.scenario import load_scenario, scenario_from_toml  # noqa: E402
from vompc_edu.viewer import ViewerApp, ViewerLoop, make_server  # noqa: E402


def wait_for(predicate, timeout: float = 10.0, period: float = 0.05):
    """Poll `predicate` until it is true; fail after `timeout` [s] with its last value."""
    deadline = time.monotonic() + timeout
    value = predicate()
    while not value and time.monotonic() < deadline:
        time.sleep(period)
        value = predicate()
    assert value, "condition not met in time"
    return value


@pytest.fixture(scope="module")
def served():
    server = make_server("127.0.0.1", 0)
    app = ViewerApp(server, "paper_obstacles")
    app.gui.show_unreachable.value = True  # draw distant cones too: the tests compare them
    loop = ViewerLoop(app)
    loop.start()
    yield app
    loop.stop()
    server.stop()


def open_page(browser, app):
    page = browser.new_page(viewport=VIEWPORT)
    before = set(app.server.get_clients())
    page.goto(f"http://127.0.0.1:{app.server.get_port()}/")
    page.get_by_text("Readouts").first.wait_for(timeout=30_000)
    new = wait_for(lambda: set(app.server.get_clients()) - before)
    return page, app.server.get_clients()[next(iter(new))]


@pytest.fixture(scope="module")
def page(browser, served):
    page, client = open_page(browser, served)
    page.viser_client = client
    yield page
    page.close()


def screenshot(page) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(int)


def input_of(page, label: str, index: int = 0):
    """The `index`-th text input on the row of the GUI field labelled `label`."""
    first = page.get_by_label(label, exact=True)
    if index == 0:
        return first
    row = first.locator("xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][2]")
    return row.locator("input").nth(index)


def test_page_shows_the_gui_and_a_drawn_scene(page, served):
    assert page.get_by_text("Play", exact=True).count() >= 1
    assert page.locator(".tabler-icon-share").count() == 0  # viser's share button is hidden
    assert page.evaluate(RENDERING)
    time.sleep(0.5)  # the scene fades in
    img = screenshot(page)
    scene = img[:, : VIEWPORT["width"] - 450]
    not_white = np.any(scene < 235, axis=2)
    assert not_white.mean() > 0.01
    assert len(np.unique(scene.reshape(-1, 3), axis=0)) > 50
    # the robots are drawn in their colours (asr1 blue, asr2 green)
    for color in ((31, 119, 180), (44, 160, 44)):
        close = np.all(np.abs(scene - np.array(color)) < 40, axis=2)
        assert close.sum() > 20, f"no pixels of robot colour {color}"


def test_typed_velocity_resolves_and_the_drawing_follows(page, served):
    app = served
    j = app.selected_obstacle
    field = input_of(page, "Velocity [m/s]", 0)
    old_cone = app.scene.last_drawn[f"/vo/{app.options.selected}/{j}/fill"].copy()
    field.fill("0.3")
    field.press("Enter")
    wait_for(lambda: np.isclose(app.sim.obstacles.velocities[j][0], 0.3))
    with app.lock:
        v = app.sim.obstacles.velocities[j].copy()
        arrow = app.scene.last_drawn[f"/obstacles/{j}/velocity"].copy()
        cone = app.scene.last_drawn[f"/vo/{app.options.selected}/{j}/fill"].copy()
        t = app.sim.t
    np.testing.assert_allclose(arrow[0, 1, :2] - arrow[0, 0, :2], app.options.scale * v)
    assert not np.allclose(cone, old_cone)
    assert t == 0.0 or not app.playing


def test_typed_negative_radius_is_refused_and_the_field_restored(page, served):
    app = served
    j = app.selected_obstacle
    radius = float(app.sim.obstacles.radii[j])
    field = input_of(page, "Radius [m]")
    field.fill("-1")
    field.press("Enter")
    page.get_by_text("Refused", exact=False).first.wait_for(timeout=10_000)
    wait_for(lambda: float(field.input_value()) == pytest.approx(radius))
    assert float(app.sim.obstacles.radii[j]) == radius


def test_dragging_an_obstacle_gizmo_moves_it_and_its_overlays(page, served):
    app = served
    client = page.viser_client
    j = app.selected_obstacle
    with app.lock:
        x, y = app.sim.obstacles.positions[j]
    # look closely at the obstacle, then find it on screen from the reported camera
    position, look_at = app.camera_pose(client, (x - 3.0, y - 2.0, x + 3.0, y + 2.0))
    client.camera.position = position
    client.camera.look_at = look_at
    wait_for(lambda: np.allclose(client.camera.look_at, look_at, atol=1e-3))
    time.sleep(0.5)
    cam = client.camera
    w, h = cam.image_width, cam.image_height
    altitude = float(cam.position[2])
    px_per_m = (h / 2) / (altitude * np.tan(cam.fov / 2))

    def to_px(px: float, py: float) -> tuple[float, float]:
        return (
            w / 2 + (px - cam.look_at[0]) * px_per_m,
            h / 2 - (py - cam.look_at[1]) * px_per_m,
        )

    line_before = app.scene.last_drawn[f"/oca/{app.options.selected}/{j}/line"].copy()
    # grab the x arrow of the gizmo (length 0.9 m) at two thirds and pull it 1 m along +x
    sx, sy = to_px(x + 0.6, y)
    page.mouse.move(sx, sy)
    page.mouse.down()
    for k in range(1, 11):
        page.mouse.move(sx + k * px_per_m / 10, sy)
        time.sleep(0.03)
    page.mouse.up()
    wait_for(lambda: app.sim.obstacles.positions[j][0] > x + 0.5)
    with app.lock:
        moved = app.sim.obstacles.positions[j].copy()
        line_after = app.scene.last_drawn[f"/oca/{app.options.selected}/{j}/line"].copy()
    assert moved[0] == pytest.approx(x + 1.0, abs=0.25)
    assert moved[1] == pytest.approx(y, abs=0.05)  # the gizmo is locked to its axis
    assert not np.allclose(line_after, line_before)


def test_two_browsers_share_one_session_and_keep_their_own_cameras(browser, served, page):
    app = served
    page_a, client_a = page, page.viser_client
    page_b, client_b = open_page(browser, app)
    try:
        client_a.camera.position = (0.0, -0.01, 30.0)
        client_a.camera.look_at = (0.0, 0.0, 0.0)
        wait_for(lambda: np.isclose(client_a.camera.position[2], 30.0, atol=1e-3))
        assert not np.isclose(client_b.camera.position[2], 30.0, atol=1e-3)
        field_a = input_of(page_a, "Velocity [m/s]", 1)
        field_a.fill("-0.2")
        field_a.press("Enter")
        j = app.selected_obstacle
        wait_for(lambda: np.isclose(app.sim.obstacles.velocities[j][1], -0.2))
        field_b = input_of(page_b, "Velocity [m/s]", 1)
        wait_for(lambda: float(field_b.input_value()) == pytest.approx(-0.2))
    finally:
        page_b.close()


def test_export_downloads_the_edited_scenario_and_upload_loads_one(page, served, tmp_path):
    app = served
    with page.expect_download(timeout=15_000) as download:
        page.get_by_text("Export scenario (.toml)", exact=True).click()
    exported = scenario_from_toml(Path(download.value.path()).read_bytes(), "download.toml")
    with app.lock:
        expected = app.edited_scenario()
    assert exported == expected
    path = tmp_path / "head_on.toml"
    path.write_text(load_scenario("head_on").to_toml())
    page.locator("input[type=file]").first.set_input_files(str(path))
    wait_for(lambda: app.scenario.name == "head_on")
    wait_for(lambda: page.get_by_text("head_on", exact=False).count() > 0)
    app.request("load", "paper_obstacles")
    wait_for(lambda: app.scenario.name == "paper_obstacles")
