"""Fixtures shared by the test modules of the viewer (test_viewer.py, test_viewer_soak.py)."""

from __future__ import annotations

import pytest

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
