"""Starting the viewer: a viser server with safe defaults, and `run_viewer`.

Security: viser serves anyone who can reach its port, with no login, and its share button
opens a public tunnel. `make_server` binds 127.0.0.1 unless told otherwise, hides the share
button and refuses share-link requests; `start_viewer` warns on standard error when the
host exposes the viewer beyond this machine.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

from vompc_edu.controllers import check_kind
from vompc_edu.scenario import Scenario, load_scenario
from vompc_edu.viewer import _viser_compat as compat
from vompc_edu.viewer.jobs import first_step
from vompc_edu.viewer.loop import ViewerLoop
from vompc_edu.viewer.options import DEFAULT_MAX_SANDBOXES
from vompc_edu.viewer.sessions import SessionHub, check_mode

if TYPE_CHECKING:
    import viser

__all__ = [
    "LOCAL_HOSTS",
    "HandshakeOneLine",
    "RunningViewer",
    "exposure_warning",
    "make_server",
    "run_viewer",
    "start_viewer",
]

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")
"""Hosts that keep the viewer on this machine."""


def exposure_warning(host: str, port: int) -> str | None:
    """The warning printed when `host` exposes the viewer, or `None` for a local host."""
    if host in LOCAL_HOSTS:
        return None
    return (
        f"vompc viewer: WARNING: listening on {host}:{port}. Anyone who can reach this "
        "address can open the viewer and edit the session: there is no login. "
        "Use --host 127.0.0.1 to keep it on this machine."
    )


class HandshakeOneLine(logging.Filter):
    """Turns websockets' "opening handshake failed" traceback into one line.

    A bare TCP connection to the port (a health check, a port scan, a tab closed while it
    connects) fails the websocket handshake, which websockets logs with the whole exception
    chain (about 30 lines). The record keeps its level and logger; its message becomes
    `vompc viewer: handshake failed from HOST:PORT: REASON` and the traceback is dropped.
    """

    PREFIX = "vompc viewer: handshake failed"

    def filter(self, record: logging.LogRecord) -> bool:  # noqa: D102
        if record.msg != "opening handshake failed" or not record.exc_info:
            return True
        exc = record.exc_info[1]
        reasons: list[str] = []
        while exc is not None and len(reasons) < 2:
            text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            if text not in reasons:
                reasons.append(text)
            exc = exc.__cause__ or exc.__context__
        peer = ""
        with contextlib.suppress(Exception):
            host, port = record.websocket.remote_address[:2]  # type: ignore[attr-defined]
            peer = f" from {host}:{port}"
        # the error and its direct cause: what failed, and what the peer sent
        record.msg = f"{self.PREFIX}{peer}: {': '.join(reasons) or 'unknown'}"
        record.args = ()
        record.exc_info = None
        record.exc_text = None
        return True


def _quiet_handshake_errors() -> None:
    """Install `HandshakeOneLine` on websockets' server logger (once)."""
    logger = logging.getLogger("websockets.server")
    if not any(isinstance(f, HandshakeOneLine) for f in logger.filters):
        logger.addFilter(HandshakeOneLine())


def make_server(
    host: str = "127.0.0.1", port: int = 8080, *, verbose: bool = False
) -> viser.ViserServer:
    """A `viser.ViserServer` on `host:port` (port 0 picks a free one), share links disabled.

    The share button is hidden, and a share request sent by a browser anyway is answered
    with nothing: the server's handler calls `request_share_url`, replaced here. A failed
    websocket handshake is logged in one line (`HandshakeOneLine`).
    """
    import viser

    if not isinstance(host, str) or not host:
        raise ValueError(f"host must be a non-empty string, got {host!r}")
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ValueError(f"port must lie in 0..65535, got {port!r}")
    _quiet_handshake_errors()
    server = viser.ViserServer(host=host, port=port, label="vompc-edu", verbose=verbose)
    compat.disable_share_links(server)
    server.gui.configure_theme(
        show_share_button=False,
        show_logo=False,
        control_width="large",
        brand_color=(31, 119, 180),
    )
    server.gui.set_panel_label("vompc-edu · VO-MPC")
    return server


@dataclass
class RunningViewer:
    """A served viewer (`start_viewer`): its server, its sessions and their loop thread."""

    server: viser.ViserServer
    hub: SessionHub
    loop: ViewerLoop
    url: str

    def stop(self) -> None:
        """Stop the loop thread and the server."""
        self.loop.stop()
        with contextlib.suppress(Exception):  # a server that failed half-way is no error
            self.server.stop()


def start_viewer(
    scenario: Scenario | str = "paper_obstacles",
    *,
    host: str = "127.0.0.1",
    port: int = 8080,
    controller: str = "vompc",
    mode: str = "shared",
    max_sandboxes: int = DEFAULT_MAX_SANDBOXES,
    passcode: str | None = None,
) -> RunningViewer:
    """Serve the viewer on `host:port` from a loop thread, and say where on standard output.

    The scenario (a name, a `.toml` path or a `Scenario`), the controller and the mode are
    checked, and the first step is built and solved, before the server starts: a bad one
    raises `ScenarioError` / `ValueError` with one line. `mode` is one of
    `sessions.MODES` (see `SessionHub`); in `present` mode the passcode (`passcode`, or six
    random digits) is printed.
    """
    check_mode(mode, max_sandboxes)
    check_kind(controller)
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    first = first_step(sc, controller)  # one line, before any server starts
    warning = exposure_warning(host, port)
    if warning:
        print(warning, file=sys.stderr, flush=True)
    server = make_server(host, port)
    try:
        hub = SessionHub(
            server,
            sc,
            controller,
            mode=mode,
            max_sandboxes=max_sandboxes,
            passcode=passcode,
            first=first,
        )
        loop = ViewerLoop(hub)
        loop.start()
    except BaseException:
        server.stop()
        raise
    shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
    url = f"http://{shown}:{server.get_port()}"
    print(
        f"vompc viewer: {sc.name} ({controller}, {mode} mode) at {url}  (Ctrl-C to stop)",
        flush=True,
    )
    if mode == "present":
        print(f"vompc viewer: presenter passcode {hub.passcode}", flush=True)
    elif mode == "sandbox":
        print(f"vompc viewer: at most {max_sandboxes} sandboxes at once", flush=True)
    return RunningViewer(server, hub, loop, url)


def run_viewer(
    scenario: Scenario | str = "paper_obstacles",
    *,
    host: str = "127.0.0.1",
    port: int = 8080,
    controller: str = "vompc",
    mode: str = "shared",
    max_sandboxes: int = DEFAULT_MAX_SANDBOXES,
    passcode: str | None = None,
) -> int:
    """Serve the viewer (`start_viewer`) until Ctrl-C; exit code 0."""
    viewer = start_viewer(
        scenario,
        host=host,
        port=port,
        controller=controller,
        mode=mode,
        max_sandboxes=max_sandboxes,
        passcode=passcode,
    )
    try:
        while True:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.stop()
    return 0
