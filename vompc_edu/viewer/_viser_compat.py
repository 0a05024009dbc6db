"""Every use the viewer makes of viser internals that have no public API, in one place.

Keeping several browsers on one state needs three messages viser's public handles do not
send: a GUI value sent again to every page (viser echoes a client's edit only to the
*other* pages, and its setter skips a value the handle already holds), a scene position
sent again (the same for a dragged gizmo), and a GUI property set on one page alone (a
control disabled on the pages that watch only). Each is a message of `viser._messages`
queued on a private queue. Share links are disabled by replacing the server's
`request_share_url`, which viser's share-request handler calls.

The module was written for the viser versions in `SUPPORTED` and checks the installed one
when it is imported: another version gives a `RuntimeWarning` (its internals may differ),
and a viser without the internals used here fails at once with an `ImportError` or an
`AttributeError` naming what is missing, never silently. `tests/test_viser_compat.py`
asserts that every internal named in `INTERNALS` exists in the installed viser.
"""

from __future__ import annotations

import re
import warnings

import viser

__all__ = [
    "INTERNALS",
    "SUPPORTED",
    "broadcast_buffer",
    "disable_share_links",
    "handle_uuid",
    "resend_position",
    "resend_value",
    "set_disabled_for",
    "version_supported",
]

SUPPORTED = ((1, 1), (1, 2))
"""The viser versions this module was written for: `SUPPORTED[0] <= (major, minor) <
SUPPORTED[1]`."""

INTERNALS = (
    "viser._messages.GuiUpdateMessage",
    "viser._messages.SetPositionMessage",
    "GuiHandle._impl.uuid",
    "GuiHandle._impl.value",
    "GuiHandle._impl.gui_api._websock_interface.queue_message",
    "SceneNodeHandle._impl.api._queue_scene_message",
    "ClientHandle._websock_connection.queue_message",
    "ViserServer.request_share_url",
    "ViserServer._websock_server._broadcast_buffer",
)
"""The internals used here (and by the tests' headless client), as checked by the test."""


def version_supported(version: str) -> bool:
    """Whether viser `version` (``"1.1.1"``) lies in `SUPPORTED`."""
    match = re.match(r"(\d+)\.(\d+)", version)
    if match is None:
        return False
    found = (int(match.group(1)), int(match.group(2)))
    return SUPPORTED[0] <= found < SUPPORTED[1]


if not version_supported(viser.__version__):
    warnings.warn(
        f"vompc_edu.viewer was written for viser >= {'.'.join(map(str, SUPPORTED[0]))}, "
        f"< {'.'.join(map(str, SUPPORTED[1]))}; viser {viser.__version__} is installed. "
        "Keeping several browsers in step relies on viser internals that may have changed "
        "(run tests/test_viser_compat.py).",
        RuntimeWarning,
        stacklevel=2,
    )

try:
    from viser._messages import GuiUpdateMessage, SetPositionMessage
except ImportError as exc:  # loud: the viewer cannot keep browsers in step without them
    raise ImportError(
        f"viser {viser.__version__} lacks the messages vompc_edu.viewer sends "
        f"(viser._messages.GuiUpdateMessage, SetPositionMessage): {exc}"
    ) from exc


def handle_uuid(handle) -> str:
    """The uuid by which viser's messages name the GUI `handle`."""
    return handle._impl.uuid


def resend_value(handle) -> None:
    """Send `handle`'s value to every page, the one that sent it included."""
    impl = handle._impl
    impl.gui_api._websock_interface.queue_message(
        GuiUpdateMessage(impl.uuid, {"value": impl.value})
    )


def set_disabled_for(client, handle, disabled: bool) -> None:
    """Show the GUI `handle` disabled (or not) on `client`'s page only."""
    message = GuiUpdateMessage(handle._impl.uuid, {"disabled": bool(disabled)})
    client._websock_connection.queue_message(message)


def resend_position(handle, name: str, position) -> None:
    """Send the scene node `name`'s `position` [m] to every page, even if it holds it."""
    x, y, z = (float(c) for c in position)
    message = SetPositionMessage(name, (x, y, z))
    handle._impl.api._queue_scene_message(message)


def disable_share_links(server) -> None:
    """Answer every share-link request of `server` with nothing."""
    if not callable(getattr(server, "request_share_url", None)):
        raise AttributeError(
            f"viser {viser.__version__}: ViserServer.request_share_url is gone; "
            "share links cannot be disabled"
        )
    server.request_share_url = _refuse_share_url


def _refuse_share_url(*_args, **_kwargs) -> None:
    """Stands in for `ViserServer.request_share_url`: share links are disabled."""
    return None


def broadcast_buffer(server):
    """The server's buffer of messages kept for pages that connect later (for measuring)."""
    return server._websock_server._broadcast_buffer
