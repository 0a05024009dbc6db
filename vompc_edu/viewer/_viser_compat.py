"""The viewer's uses of viser internals that have no public API, kept in one place.

viser sends a GUI property change of a server-wide handle to every page; a per-page value
(a control disabled on the pages that watch only) is a `GuiUpdateMessage` queued on that
page's connection alone. A viser without these internals leaves the property as it is.
"""

from __future__ import annotations

import contextlib

__all__ = ["set_disabled_for"]


def set_disabled_for(client, handle, disabled: bool) -> bool:
    """Show the GUI `handle` disabled (or not) on `client`'s page only; whether it was sent."""
    with contextlib.suppress(AttributeError, ImportError, TypeError):
        from viser._messages import GuiUpdateMessage

        message = GuiUpdateMessage(handle._impl.uuid, {"disabled": bool(disabled)})
        client._websock_connection.queue_message(message)
        return True
    return False
