"""Who edits what: the viewer's three modes for a room of browsers.

* `shared`: one session (one `ViewerApp` on the server's GUI and scene); every page edits it.
* `present`: one session, edited by the presenter only. The terminal shows a passcode; a
  page that enters it in its *Presenter* folder becomes a presenter. Every other page
  watches the presenter's state live, its editing controls disabled; an edit it sends
  anyway is refused (`ViewerApp.may_edit`) and nothing changes.
* `sandbox`: each page gets its own session (its own simulation, scene and GUI, on the
  page's `client.gui` and `client.scene`), started from the scenario; nobody else sees its
  edits. At most `max_sandboxes` exist at once: a page beyond the bound gets the scenario
  read-only (nothing plays, every edit refused) and is told why. A page's session is freed
  when the page leaves, so memory stays bounded however many pages come and go.

`SessionHub` owns the sessions; a `vompc_edu.viewer.loop.ViewerLoop` ticks all of them from
one thread.
"""

from __future__ import annotations

import contextlib
import secrets
import threading
import warnings
from types import SimpleNamespace

import viser

from vompc_edu import checks
from vompc_edu.scenario import Scenario
from vompc_edu.viewer import _viser_compat as compat
from vompc_edu.viewer.app import ViewerApp
from vompc_edu.viewer.jobs import FirstStep
from vompc_edu.viewer.options import DEFAULT_MAX_SANDBOXES, MODES

__all__ = [
    "DEFAULT_MAX_SANDBOXES",
    "MODES",
    "ClientView",
    "SessionHub",
    "check_mode",
    "new_passcode",
]

MAX_PASSCODE_TRIES = 5
"""Wrong passcodes a page may enter before its presenter field is locked."""
_WATCHER_CONTROLS = ("fit_view", "export_toml", "export_log", "export_gif")
"""Controls a watching page keeps: its own camera and the exports."""


def check_mode(mode, max_sandboxes) -> None:
    """Refuse (`InputError`) a mode not in `MODES` or a bound of sandboxes below 1."""
    checks.choice(mode, "mode", MODES)
    checks.integer(max_sandboxes, "max_sandboxes", minimum=1)


def new_passcode() -> str:
    """Six random digits (from `secrets`)."""
    return f"{secrets.randbelow(10**6):06d}"


class ClientView:
    """One page's GUI and scene, shaped like a server for a `ViewerApp` of its own.

    `ViewerApp` needs `gui`, `scene`, `atomic()`, `get_clients()`, `on_client_connect`,
    `initial_camera` and `get_port()`; here they are the page's own (`client.gui`,
    `client.scene`), so nothing drawn or typed reaches another page.
    """

    def __init__(self, server, client) -> None:
        self._server = server
        self.client = client
        self.gui = client.gui
        self.scene = client.scene
        self.initial_camera = SimpleNamespace(position=None, look_at=None)
        """Stands in for the server's: the page's camera is set on connect instead."""

    def atomic(self):
        """The page's own batch of messages."""
        return self.client.atomic()

    def get_clients(self) -> dict:
        """The page, while it is connected (else nothing)."""
        cid = self.client.client_id
        return {cid: self.client} if cid in self._server.get_clients() else {}

    def on_client_connect(self, callback) -> None:
        """The page is connected already: call `callback` for it now."""
        callback(self.client)

    def get_port(self) -> int:
        """The server's port."""
        return self._server.get_port()


class SessionHub:
    """The sessions of a viewer in `mode` (see the module docstring).

    Parameters
    ----------
    server
        A `viser.ViserServer` (`make_server`).
    scenario
        The `Scenario` every session starts from.
    controller
        One of `vompc_edu.controllers.CONTROLLER_KINDS`.
    mode
        One of `MODES`.
    max_sandboxes
        Most sandboxes at once (`sandbox` mode), at least 1.
    passcode
        The presenter's passcode (`present` mode); default `new_passcode()`.
    first
        The first step of `scenario`, already solved (`jobs.first_step`), for the one
        session of `shared` and `present` mode.
    """

    def __init__(
        self,
        server,
        scenario: Scenario,
        controller: str = "vompc",
        *,
        mode: str = "shared",
        max_sandboxes: int = DEFAULT_MAX_SANDBOXES,
        passcode: str | None = None,
        first: FirstStep | None = None,
    ) -> None:
        check_mode(mode, max_sandboxes)
        self.server = server
        self.scenario = scenario
        self.controller = controller
        self.mode = mode
        self.max_sandboxes = max_sandboxes
        self.passcode = passcode if passcode is not None else new_passcode()
        self.wake = threading.Event()
        self._lock = threading.RLock()
        self.presenters: set[int] = set()
        """Client ids of the pages that entered the passcode."""
        self.sandboxes: dict[int, ViewerApp] = {}
        """The sandbox of each page that has one, by client id."""
        self.watchers: dict[int, ViewerApp] = {}
        """`sandbox` mode: the read-only session of each page beyond the bound."""
        self._tries: dict[int, int] = {}
        self._building: set[int] = set()
        """Pages whose sandbox is being built (counted in the bound)."""
        self._panels: dict[int, SimpleNamespace] = {}
        self._relocked = 0
        self.app: ViewerApp | None = None
        """The one session of `shared` and `present` mode."""
        if mode in ("shared", "present"):
            may_edit = self._is_presenter if mode == "present" else None
            self.app = ViewerApp(
                server, scenario, controller, first=first, may_edit=may_edit, wake=self.wake
            )
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)

    # ------------------------------------------------------------------ sessions
    @property
    def apps(self) -> list[ViewerApp]:
        """Every session alive now."""
        with self._lock:
            out = [self.app] if self.app is not None else []
            return out + list(self.sandboxes.values()) + list(self.watchers.values())

    def session_of(self, client_id: int) -> ViewerApp | None:
        """The session page `client_id` sees."""
        with self._lock:
            return self.sandboxes.get(client_id) or self.watchers.get(client_id) or self.app

    def tick(self) -> None:
        """Tick every session once (and lock again what a tick enabled for every page)."""
        for app in self.apps:
            app.tick()
        shared = self.app
        if (
            self.mode == "present"
            and shared is not None
            and shared.disabled_writes != self._relocked
        ):
            self._relocked = shared.disabled_writes
            for cid, client in list(self.server.get_clients().items()):
                if cid not in self.presenters:
                    self._lock_controls(client, True)

    @property
    def playing(self) -> bool:
        """Whether some session plays."""
        return any(app.playing for app in self.apps)

    def _is_presenter(self, client) -> bool:
        return getattr(client, "client_id", None) in self.presenters

    # ------------------------------------------------------------------ connections
    def _on_connect(self, client) -> None:
        try:
            if self.mode == "present":
                self._add_presenter_panel(client)
                self._lock_controls(client, True)
            elif self.mode == "sandbox":
                self._add_sandbox(client)
        except Exception as exc:  # a page that left meanwhile, or a failed session
            self._notify(client, "Viewer", f"could not set this page up: {exc}", "red")
        self.wake.set()

    def _on_disconnect(self, client) -> None:
        cid = client.client_id
        with self._lock:
            self.presenters.discard(cid)
            self._tries.pop(cid, None)
            self._panels.pop(cid, None)
            app = self.sandboxes.pop(cid, None) or self.watchers.pop(cid, None)
        if app is not None:
            app.close()
        self.wake.set()

    def _add_sandbox(self, client) -> None:
        cid = client.client_id
        with self._lock:
            # connect callbacks run in parallel: a slot is reserved before it is built
            full = len(self.sandboxes) + len(self._building) >= self.max_sandboxes
            if not full:
                self._building.add(cid)
        try:
            app, slot = self._build(client, full)
        except BaseException:
            with self._lock:
                self._building.discard(cid)
            raise
        with self._lock:  # one step from reserved to held: the bound holds throughout
            self._building.discard(cid)
            if cid in self.server.get_clients():
                slot[cid] = app
                return
        app.close()  # the page left while its session was built

    def _build(self, client, full: bool) -> tuple[ViewerApp, dict]:
        """The page's sandbox, or its read-only session when `full`, and where it goes."""
        view = ClientView(self.server, client)
        if full:
            app = ViewerApp(
                view, self.scenario, self.controller, may_edit=lambda _c: False, wake=self.wake
            )
            self._notify(
                client,
                "All sandboxes in use",
                f"all {self.max_sandboxes} sandboxes are in use: this page shows the scenario "
                "read-only. Reload it when a sandbox is free.",
                "yellow",
            )
            app.show_banner(
                f"All {self.max_sandboxes} sandboxes are in use: this page shows the scenario "
                "read-only (reload when one is free)."
            )
            slot = self.watchers
        else:
            app = ViewerApp(view, self.scenario, self.controller, wake=self.wake)
            app.show_banner("Your sandbox: your edits are seen by nobody else.")
            slot = self.sandboxes
        return app, slot

    # ------------------------------------------------------------------ presenter
    def _add_presenter_panel(self, client) -> None:
        gui = client.gui
        panel = SimpleNamespace()
        with gui.add_folder("Presenter", order=-100):
            panel.status = gui.add_markdown(
                "**Watching** the presenter's session: editing is off. "
                "Enter the passcode to present."
            )
            panel.code = gui.add_text("Passcode", "")
            panel.enter = gui.add_button("Become presenter")
        panel.enter.on_click(lambda event: self._try_passcode(event.client, panel))
        self._panels[client.client_id] = panel

    def _try_passcode(self, client, panel) -> None:
        if client is None:
            return
        cid = client.client_id
        with self._lock:
            tries = self._tries.get(cid, 0)
            if tries >= MAX_PASSCODE_TRIES:
                self._notify(client, "Refused", "too many wrong passcodes", "red")
                return
            ok = secrets.compare_digest(str(panel.code.value).strip(), self.passcode)
            if not ok:
                self._tries[cid] = tries + 1
            else:
                self.presenters.add(cid)
        if not ok:
            self._notify(client, "Refused", "wrong passcode", "red")
            return
        panel.status.content = "**Presenting**: your edits reach every page."
        panel.code.value = ""
        panel.code.disabled = True
        panel.enter.disabled = True
        self._lock_controls(client, False)
        self._notify(client, "Presenter", "you are the presenter now", "green")

    def _lock_controls(self, client, locked: bool) -> None:
        """Disable (or enable) the session's editing controls on this page only."""
        app = self.app
        if app is None:
            return
        for name, handle in vars(app.gui).items():
            if name in _WATCHER_CONTROLS:
                continue
            if isinstance(handle, (viser.GuiInputHandle, viser.GuiUploadButtonHandle)):
                compat.set_disabled_for(client, handle, locked or bool(handle.disabled))

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _notify(client, title: str, text: str, color: str) -> None:
        with warnings.catch_warnings(), contextlib.suppress(Exception):
            warnings.filterwarnings("ignore", "Queued a .* on a closed connection")
            client.add_notification(title, text, auto_close_seconds=8.0, color=color)
