"""A headless viser client: one websocket connection that behaves as a browser tab does.

`HeadlessClient` connects with viser's subprotocol, reports a camera (viser counts a client
as connected from its first camera message on), reads every message the server sends and
keeps what a browser's panel and scene would show: the value of each GUI field and the
position of each scene node set by position messages. It sends edits the way the browser
does: a GUI field's new value (`GuiUpdateMessage`), a gizmo drag (start, poses, end).

The tests use it where a real browser would be too slow (a soak of hundreds of connections)
or too coarse (two clients whose edits must cross on the wire). It relies on viser's wire
format (version-matched subprotocol, zstd-compressed msgpack frames) and is no part of the
viewer itself; the uuids of GUI handles come from `vompc_edu.viewer._viser_compat`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from vompc_edu.viewer._viser_compat import handle_uuid

__all__ = ["HeadlessClient"]

CAMERA = {
    "wxyz": (1.0, 0.0, 0.0, 0.0),
    "position": (0.0, -0.01, 30.0),
    "fov": 1.3,
    "near": 0.01,
    "far": 1000.0,
    "image_height": 800,
    "image_width": 1280,
    "look_at": (0.0, 0.0, 0.0),
    "up_direction": (0.0, 0.0, 1.0),
}
"""The camera the client reports: a 1280 x 800 view from 30 m above the origin."""


class HeadlessClient:
    """A websocket client of a viser server at `host:port` (see the module docstring).

    Parameters
    ----------
    port
        The server's port.
    host
        The server's host.
    timeout
        Longest wait for the connection to open [s].
    """

    def __init__(self, port: int, host: str = "127.0.0.1", *, timeout: float = 10.0) -> None:
        import msgspec.msgpack
        import viser
        import zstandard
        from websockets.sync.client import connect
        from websockets.typing import Subprotocol

        self._encode = msgspec.msgpack.encode
        self._decode = msgspec.msgpack.decode
        self._zstd = zstandard.ZstdDecompressor()
        self._lock = threading.RLock()  # the predicate of `wait_for` may read the values
        self._changed = threading.Condition(self._lock)
        self.values: dict[str, object] = {}
        """GUI values by uuid, as this client shows them."""
        self.updates: dict[str, dict] = {}
        """Every GUI property update received, by uuid (the latest value of each property)."""
        self.positions: dict[str, tuple[float, float, float]] = {}
        """Scene node positions set by position messages, by node name."""
        self.frames = 0
        """Websocket frames received."""
        self.messages = 0
        """viser messages received."""
        self.bytes = 0
        """Bytes received."""
        self.error: BaseException | None = None
        """What ended the reading thread, if not a normal close."""
        self._reading = threading.Event()
        self._reading.set()
        self._ws = connect(
            f"ws://{host}:{int(port)}",
            subprotocols=[Subprotocol(f"viser-v{viser.__version__}")],
            open_timeout=timeout,
            max_size=None,
        )
        self._reader = threading.Thread(target=self._read, name="headless-client", daemon=True)
        self._reader.start()
        self.send({"type": "ViewerCameraMessage", **CAMERA})

    # ----------------------------------------------------------------------- sending
    def send(self, message: dict) -> None:
        """Send one client-to-server message given as viser's wire dict (with `"type"`)."""
        self._ws.send(self._encode(message))

    def set_value(self, handle, value) -> None:
        """Type `value` into the GUI field `handle`, as a browser sends it."""
        uuid = handle_uuid(handle)
        with self._lock:
            self.values[uuid] = value
        self.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}})

    def drag(self, name: str, positions) -> None:
        """Drag the gizmo `name` through `positions` `(k, 3)` [m], then let go."""
        self.send({"type": "TransformControlsDragStartMessage", "name": name, "owner": ""})
        last = None
        for p in positions:
            last = tuple(float(x) for x in p)
            self.send(
                {
                    "type": "TransformControlsUpdateMessage",
                    "name": name,
                    "wxyz": (1.0, 0.0, 0.0, 0.0),
                    "position": last,
                    "owner": "",
                }
            )
        if last is not None:
            with self._lock:
                self.positions[name] = last
        self.send({"type": "TransformControlsDragEndMessage", "name": name, "owner": ""})

    # ----------------------------------------------------------------------- reading
    def value(self, handle):
        """The value this client shows for the GUI field `handle` (`None` if never sent)."""
        with self._lock:
            return self.values.get(handle_uuid(handle))

    def wait_for(self, predicate: Callable[[], bool], timeout: float = 10.0) -> bool:
        """Wait until `predicate()` holds, re-checked after every frame; whether it did."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                if predicate():
                    return True
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(min(left, 0.1))

    def pause_reading(self) -> None:
        """Leave received frames unread (as a busy browser tab would) until `resume_reading`.

        Edits sent meanwhile cross the server's echo of other clients' edits on the wire.
        """
        self._reading.clear()

    def resume_reading(self) -> None:
        """Read the frames held since `pause_reading`, in order, and go on reading."""
        self._reading.set()

    def _read(self) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            for raw in self._ws:
                self._reading.wait()
                if isinstance(raw, str):
                    continue
                self._frame(raw)
        except ConnectionClosed:
            pass
        except Exception as exc:  # kept for the test to report
            self.error = exc

    def _frame(self, raw: bytes) -> None:
        # [8 bytes msgpack size][8 bytes compressed size][zstd msgpack][binary buffers]
        size = int.from_bytes(raw[0:8], "little")
        compressed = int.from_bytes(raw[8:16], "little")
        payload = self._zstd.decompress(raw[16 : 16 + compressed], max_output_size=size)
        batch = self._decode(payload)
        with self._changed:
            self.frames += 1
            self.bytes += len(raw)
            for message in batch.get("messages", ()):
                self.messages += 1
                kind = message.get("type", "")
                if kind == "GuiUpdateMessage":
                    updates = message.get("updates", {})
                    self.updates.setdefault(message["uuid"], {}).update(updates)
                    if "value" in updates:
                        self.values[message["uuid"]] = updates["value"]
                elif kind.startswith("Gui") and "uuid" in message and "value" in message:
                    self.values[message["uuid"]] = message["value"]
                elif kind == "SetPositionMessage":
                    self.positions[message["name"]] = tuple(message["position"])
            self._changed.notify_all()

    # ----------------------------------------------------------------------- closing
    def close(self) -> None:
        """Close the connection and wait for the reading thread."""
        self._reading.set()
        self._ws.close()
        self._reader.join(5.0)

    def __enter__(self) -> HeadlessClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
