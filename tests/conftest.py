"""Shared test set-up: the Hypothesis profiles, and the viewer's `app` fixture.

Hypothesis runs the `repeatable` profile by default: every run draws the same examples
(derandomised), so a run of the suite is reproducible and a red run is the code's fault,
not the draw's. The `explore` profile draws fresh examples each run, to look for new
failures; a failure it finds goes into the suite as a fixed regression case::

    pytest tests/test_fuzz.py tests/test_geometry.py --hypothesis-profile=explore
"""

from __future__ import annotations

import pytest
from hypothesis import settings

settings.register_profile("repeatable", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile("repeatable")

VIEWER_SCENARIO = "paper_obstacles"
"""The scenario of the `app` fixture."""


@pytest.fixture
def app():
    """A `ViewerApp` of `VIEWER_SCENARIO` on its own viser server, bound to a free port."""
    pytest.importorskip("viser")
    from vompc_edu.viewer import ViewerApp, make_server

    srv = make_server("127.0.0.1", 0)
    application = ViewerApp(srv, VIEWER_SCENARIO)
    yield application
    srv.stop()


@pytest.fixture(scope="module")
def browser():
    """One headless chromium for the module (`vompc_edu.viewer.headless.launch_chromium`)."""
    from browser import launch_chromium, require_chromium

    sync_api = require_chromium()
    with sync_api.sync_playwright() as p:
        chromium = launch_chromium(p)
        yield chromium
        chromium.close()


@pytest.fixture
def hub_of():
    """Serve a `SessionHub` in a mode, with its loop; stopped after the test."""
    from vompc_edu.scenario import load_scenario
    from vompc_edu.viewer import HubLoop, SessionHub, make_server

    made = []

    def make(mode: str, **kw):
        server = make_server("127.0.0.1", 0)
        hub = SessionHub(server, load_scenario("paper_obstacles"), mode=mode, **kw)
        loop = HubLoop(hub)
        loop.start()
        made.append((server, loop))
        return hub

    yield make
    for server, loop in made:
        loop.stop()
        server.stop()
