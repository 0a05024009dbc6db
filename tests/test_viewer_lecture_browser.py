"""The viewer's lecture modes, legend, panel and framing in headless chromium (playwright)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from browser import RENDERING
from test_viewer_browser import (  # the module skips itself without chromium or playwright
    VIEWPORT,
    input_of,
    screenshot,
    wait_for,
)

pytestmark = pytest.mark.browser

from vompc_edu.viewer import ViewerApp, ViewerLoop, make_server  # noqa: E402


def open_page(browser, server):
    page = browser.new_page(viewport=VIEWPORT)
    before = set(server.get_clients())
    page.goto(f"http://127.0.0.1:{server.get_port()}/")
    page.get_by_text("Readouts").first.wait_for(timeout=30_000)
    new = wait_for(lambda: set(server.get_clients()) - before)
    return page, next(iter(new))


def type_into(field, text: str) -> None:
    field.fill(text)
    field.press("Enter")


def test_present_mode_watcher_refused_presenter_reaches_the_watcher(browser, hub_of):
    hub = hub_of("present", passcode="271828")
    app = hub.app
    page_a, id_a = open_page(browser, hub.server)
    page_b, id_b = open_page(browser, hub.server)
    try:
        wait_for(lambda: id_b in hub._panels)
        v0 = app.sim.obstacles.velocities[0].copy()
        assert input_of(page_b, "Velocity [m/s]", 0).is_disabled()
        # a watcher's page sends an edit anyway (its field enabled by hand)
        field_b = input_of(page_b, "Velocity [m/s]", 0)
        field_b.evaluate("el => { el.disabled = false; }")
        type_into(field_b, "0.4")
        wait_for(lambda: app.refused_edits >= 1)
        time.sleep(0.3)
        with app.lock:
            np.testing.assert_array_equal(app.sim.obstacles.velocities[0], v0)
        for page in (page_a, page_b):
            field = input_of(page, "Velocity [m/s]", 0)
            wait_for(lambda f=field: float(f.input_value()) == pytest.approx(v0[0]))
        # the passcode makes page A the presenter; its edit reaches page B
        code = page_a.get_by_text("Passcode", exact=True).locator(
            "xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]"
        )
        type_into(code.locator("input").first, "271828")
        page_a.get_by_text("Become presenter", exact=True).click()
        wait_for(lambda: hub.presenters == {id_a})
        field_a = input_of(page_a, "Velocity [m/s]", 0)
        wait_for(lambda: not field_a.is_disabled())
        type_into(field_a, "0.3")
        wait_for(lambda: np.isclose(app.sim.obstacles.velocities[0][0], 0.3))
        field_b = input_of(page_b, "Velocity [m/s]", 0)
        wait_for(lambda: float(field_b.input_value()) == pytest.approx(0.3))
    finally:
        page_a.close()
        page_b.close()


def test_sandbox_mode_pages_edit_different_obstacles_and_see_only_their_own(browser, hub_of):
    hub = hub_of("sandbox", max_sandboxes=4)
    page_a, id_a = open_page(browser, hub.server)
    page_b, id_b = open_page(browser, hub.server)
    try:
        wait_for(lambda: {id_a, id_b} <= set(hub.sandboxes))
        app_a, app_b = hub.sandboxes[id_a], hub.sandboxes[id_b]
        v0 = app_a.sim.obstacles.velocities.copy()
        type_into(input_of(page_a, "Velocity [m/s]", 0), "0.3")
        # page B picks the other obstacle in its own dropdown and edits it
        page_b.get_by_label("Obstacle", exact=True).click()
        page_b.get_by_role("option", name="obstacle2").click()
        wait_for(lambda: app_b.selected_obstacle == 1)
        # the page shows obstacle2's velocity before it is edited (the GUI sync has arrived)
        field_b = input_of(page_b, "Velocity [m/s]", 1)
        wait_for(lambda: float(field_b.input_value()) == pytest.approx(v0[1][1]))
        type_into(field_b, "0.2")
        wait_for(lambda: np.isclose(app_a.sim.obstacles.velocities[0][0], 0.3))
        wait_for(lambda: np.isclose(app_b.sim.obstacles.velocities[1][1], 0.2))
        with app_a.lock, app_b.lock:
            va, vb = app_a.sim.obstacles.velocities.copy(), app_b.sim.obstacles.velocities.copy()
        np.testing.assert_array_equal(va[1], v0[1])  # B's edit is not in A's session
        np.testing.assert_array_equal(vb[0], v0[0])  # nor A's in B's
        assert float(input_of(page_a, "Velocity [m/s]", 0).input_value()) == pytest.approx(0.3)
        assert float(input_of(page_b, "Velocity [m/s]", 1).input_value()) == pytest.approx(0.2)
        assert page_a.get_by_text("Your sandbox", exact=False).count() >= 1
    finally:
        page_a.close()
        page_b.close()
    wait_for(lambda: not hub.sandboxes, timeout=20)


@pytest.fixture(scope="module")
def served_six():
    server = make_server("127.0.0.1", 0)
    app = ViewerApp(server, "six_robots")
    loop = ViewerLoop(app)
    loop.start()
    yield app
    loop.stop()
    server.stop()


def test_the_legend_shows_and_hides_and_the_first_view_keeps_robots_clear(browser, served_six):
    from vompc_edu.palette import robot_rgb

    app = served_six
    page, _ = open_page(browser, app.server)
    try:
        for close in page.locator(".mantine-Notification-closeButton").all():
            close.click()
        assert page.evaluate(RENDERING)
        time.sleep(0.8)
        legend = page.get_by_text("VO cone v_b + VO", exact=False)
        assert legend.count() == 1
        assert legend.first.is_visible()
        img = screenshot(page)
        # every robot colour is drawn, and only in the free part of the page
        free_w, top = VIEWPORT["width"] - 450, 96
        scene = img[:, :free_w]
        for i in range(app.sim.n_robots):
            hit = np.all(np.abs(img - np.array(robot_rgb(i))) < 40, axis=2)
            hit[:, free_w:] = False  # the GUI panel shows the names in colour
            ys, xs = np.nonzero(hit)
            assert xs.size > 10, f"robot {i} not drawn"
            assert ys.min() >= top, f"robot {i} under the toasts"
        assert len(np.unique(scene.reshape(-1, 3), axis=0)) > 50
        page.get_by_label("Legend", exact=True).click()
        wait_for(lambda: not app.options.show_legend)
        wait_for(lambda: not legend.first.is_visible())
    finally:
        page.close()


def test_the_velocity_panel_moves_when_an_obstacle_velocity_is_typed(browser, served_six):
    app = served_six
    page, _ = open_page(browser, app.server)
    try:
        j = app.selected_obstacle
        with app.lock:
            apex = app.scene.last_drawn[f"/vspace/vo/{j}/apex"].copy()
            v0 = app.sim.obstacles.velocities[j].copy()
            assert app.scene.nodes.names("/vspace/vo/")
        type_into(input_of(page, "Velocity [m/s]", 0), f"{v0[0] + 0.2:.4f}")
        wait_for(lambda: np.isclose(app.sim.obstacles.velocities[j][0], v0[0] + 0.2))
        wait_for(lambda: not np.allclose(app.scene.last_drawn[f"/vspace/vo/{j}/apex"], apex))
        with app.lock:
            moved = app.scene.last_drawn[f"/vspace/vo/{j}/apex"].copy()
            K = app.scene.vspace.half / (1.5 * app.frame.vmax)
        np.testing.assert_allclose(moved - apex, [K * 0.2, 0.0], atol=1e-6)
    finally:
        page.close()
