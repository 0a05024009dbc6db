"""Starting the viewer: a viser server with safe defaults, the loop thread, `run_viewer`.

Security: viser serves anyone who can reach its port, with no login, and its share button
opens a public tunnel. `make_server` binds 127.0.0.1 unless told otherwise, hides the share
button and refuses share-link requests; `run_viewer` warns on standard error when the host
exposes the viewer beyond this machine.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import threading
import time

from vompc_edu.scenario import Scenario, load_scenario
from vompc_edu.sim import CONTROLLER_KINDS, Simulation
from vompc_edu.viewer.app import FRAME_PERIOD, ViewerApp
from vompc_edu.viewer.sessions import DEFAULT_MAX_SANDBOXES, MODES, HubLoop, SessionHub

__all__ = [
    "LOCAL_HOSTS",
    "HandshakeOneLine",
    "ViewerLoop",
    "exposure_warning",
    "make_server",
    "run_viewer",
]

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")
"""Hosts that keep the viewer on this machine."""

IDLE_PERIOD = 0.25
"""Longest sleep of the loop when nothing plays [s]; any GUI event wakes it at once."""


def exposure_warning(host: str, port: int) -> str | None:
    """The warning printed when `host` exposes the viewer, or `None` for a local host."""
    if host in LOCAL_HOSTS:
        return None
    return (
        f"vompc viewer: WARNING: listening on {host}:{port}. Anyone who can reach this "
        "address can open the viewer and edit the session: there is no login. "
        "Use --host 127.0.0.1 to keep it on this machine."
    )


def _refuse_share_url(*_args, **_kwargs) -> None:
    """Stands in for `ViserServer.request_share_url`: share links are disabled."""
    return None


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
        reasons = []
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


def make_server(host: str = "127.0.0.1", port: int = 8080, *, verbose: bool = False):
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
    server.request_share_url = _refuse_share_url  # type: ignore[method-assign]
    server.gui.configure_theme(
        show_share_button=False,
        show_logo=False,
        control_width="large",
        brand_color=(31, 119, 180),
    )
    server.gui.set_panel_label("vompc-edu · VO-MPC")
    return server


class ViewerLoop(threading.Thread):
    """Calls `app.tick()` at up to 60 Hz while playing, and at once after any GUI event."""

    def __init__(self, app: ViewerApp) -> None:
        super().__init__(name="vompc-viewer-loop", daemon=True)
        self.app = app
        self._stop_event = threading.Event()

    def run(self) -> None:  # noqa: D102
        app = self.app
        while not self._stop_event.is_set():
            start = time.perf_counter()
            app.wake.clear()
            app.tick()
            if app.playing:
                app.wake.wait(max(0.0, FRAME_PERIOD - (time.perf_counter() - start)))
            else:
                app.wake.wait(IDLE_PERIOD)

    def stop(self, timeout: float = 2.0) -> None:
        """Ask the loop to end and wait for it."""
        self._stop_event.set()
        self.app.wake.set()
        if self.is_alive():
            self.join(timeout)


def run_viewer(
    scenario: Scenario | str = "paper_obstacles",
    *,
    host: str = "127.0.0.1",
    port: int = 8080,
    controller: str = "vompc",
    open_for: float | None = None,
    mode: str = "shared",
    max_sandboxes: int = DEFAULT_MAX_SANDBOXES,
    passcode: str | None = None,
) -> int:
    """Serve the viewer on `host:port` until Ctrl-C (or for `open_for` seconds); exit code 0.

    The scenario (a name, a `.toml` path or a `Scenario`) and the controller are checked
    before the server starts: a bad one raises `ScenarioError` / `ValueError` with one line.
    `mode` is one of `sessions.MODES` (see `SessionHub`); in `present` mode the passcode
    (`passcode`, or six random digits) is printed.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    if isinstance(max_sandboxes, bool) or not isinstance(max_sandboxes, int) or max_sandboxes < 1:
        raise ValueError(f"max sandboxes must be a positive integer, got {max_sandboxes!r}")
    if controller not in CONTROLLER_KINDS:
        raise ValueError(
            f"controller must be one of {', '.join(CONTROLLER_KINDS)}, got {controller!r}"
        )
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    try:
        Simulation(sc, controller).solve()
    except Exception as exc:  # one line, before any server starts
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"{sc.name} with {controller}: {text}") from exc
    warning = exposure_warning(host, port)
    if warning:
        print(warning, file=sys.stderr, flush=True)
    server = make_server(host, port)
    loop: ViewerLoop | HubLoop | None = None
    try:
        if mode == "shared":
            loop = ViewerLoop(ViewerApp(server, sc, controller))
        else:
            hub = SessionHub(
                server, sc, controller, mode=mode, max_sandboxes=max_sandboxes, passcode=passcode
            )
            loop = HubLoop(hub)
        loop.start()
        shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
        print(
            f"vompc viewer: {sc.name} ({controller}, {mode} mode) at "
            f"http://{shown}:{server.get_port()}  (Ctrl-C to stop)",
            flush=True,
        )
        if mode == "present":
            print(f"vompc viewer: presenter passcode {hub.passcode}", flush=True)
        elif mode == "sandbox":
            print(f"vompc viewer: at most {max_sandboxes} sandboxes at once", flush=True)
        deadline = None if open_for is None else time.monotonic() + float(open_for)
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.2 if deadline is None else min(0.2, max(0.0, deadline - time.monotonic())))
    except KeyboardInterrupt:
        pass
    finally:
        if loop is not None:
            loop.stop()
        with contextlib.suppress(Exception):
            server.stop()
    return 0
