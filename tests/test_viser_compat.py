"""The viser internals the viewer relies on exist in the installed viser, and do what it needs.

`vompc_edu.viewer._viser_compat` is the one module that reaches into viser's private
messages and handles. This test names each internal of its `INTERNALS` on real objects of
a running server, so an upgrade of viser that renames or removes one fails here, loudly,
instead of silently leaving several browsers out of step. The wire test checks the effect
with a headless client: a value sent again reaches the page that sent it.
"""

from __future__ import annotations

import importlib
import threading
import warnings

import pytest

viser = pytest.importorskip("viser")

from vompc_edu.viewer import _viser_compat as compat  # noqa: E402
from vompc_edu.viewer import make_server  # noqa: E402


def _resolve(root, path: str):
    """Follow the dotted attribute `path` from `root`, failing with the part that is missing."""
    value = root
    for part in path.split("."):
        assert hasattr(value, part), f"viser {viser.__version__}: no {part!r} in {path!r}"
        value = getattr(value, part)
    return value


@pytest.fixture
def served():
    server = make_server("127.0.0.1", 0)
    yield server
    server.stop()


def test_the_installed_viser_is_in_the_supported_range():
    assert compat.version_supported(viser.__version__), (
        f"viser {viser.__version__} is outside {compat.SUPPORTED}: check the internals below "
        "and widen the range"
    )


@pytest.mark.parametrize(
    ("version", "supported"),
    [("1.1.1", True), ("1.1.0rc2", True), ("1.0.9", False), ("1.2.0", False), ("dev", False)],
)
def test_version_check_reads_major_and_minor(version, supported):
    assert compat.version_supported(version) is supported


def test_every_internal_named_exists(served):
    from viewer_client import HeadlessClient

    handle = served.gui.add_number("x", 1.0)
    node = served.scene.add_frame("/probe")
    with HeadlessClient(served.get_port()):
        for _ in range(200):
            if served.get_clients():
                break
            threading.Event().wait(0.05)
        client = next(iter(served.get_clients().values()))
        roots = {
            "viser": viser,
            "GuiHandle": handle,
            "SceneNodeHandle": node,
            "ClientHandle": client,
            "ViserServer": served,
        }
        for name in compat.INTERNALS:
            root, _, path = name.partition(".")
            if root == "viser":
                importlib.import_module("viser._messages")
            target = _resolve(roots[root], path)
            if name.endswith(("queue_message", "_queue_scene_message", "request_share_url")):
                assert callable(target), name


def test_the_messages_take_the_fields_the_viewer_sends():
    from viser._messages import GuiUpdateMessage, SetPositionMessage

    update = GuiUpdateMessage("uuid", {"value": 1.5})
    assert (update.uuid, update.updates) == ("uuid", {"value": 1.5})
    position = SetPositionMessage("/node", (1.0, 2.0, 0.0))
    assert (position.name, tuple(position.position)) == ("/node", (1.0, 2.0, 0.0))


def test_a_value_sent_again_reaches_the_page_that_sent_it(served):
    """The oracle is the page: after `resend_value`, it shows the server's value, not its own."""
    from viewer_client import HeadlessClient

    handle = served.gui.add_number("x", 1.0)
    with HeadlessClient(served.get_port()) as page:
        assert page.wait_for(lambda: page.value(handle) == 1.0)
        page.set_value(handle, 7.0)  # the page shows what it typed
        assert page.wait_for(lambda: handle.value == 7.0)
        handle.value = 7.0  # the setter skips a value the handle holds: nothing is sent
        page.values[compat.handle_uuid(handle)] = 3.0  # what the page would show otherwise
        compat.resend_value(handle)
        assert page.wait_for(lambda: page.value(handle) == 7.0)


def test_a_position_sent_again_reaches_every_page(served):
    from viewer_client import HeadlessClient

    node = served.scene.add_frame("/probe", position=(1.0, 2.0, 0.0))
    with HeadlessClient(served.get_port()) as page:
        assert page.wait_for(lambda: page.positions.get("/probe") == (1.0, 2.0, 0.0))
        page.positions["/probe"] = (9.0, 9.0, 9.0)
        compat.resend_position(node, "/probe", (1.0, 2.0, 0.0))
        assert page.wait_for(lambda: page.positions.get("/probe") == (1.0, 2.0, 0.0))


def test_a_per_page_disable_reaches_that_page_only(served):
    from viewer_client import HeadlessClient

    handle = served.gui.add_number("x", 1.0)
    uuid = compat.handle_uuid(handle)
    with HeadlessClient(served.get_port()) as a:
        assert a.wait_for(lambda: len(served.get_clients()) == 1)
        (client_a,) = served.get_clients().values()
        with HeadlessClient(served.get_port()) as b:
            assert b.wait_for(lambda: len(served.get_clients()) == 2)
            compat.set_disabled_for(client_a, handle, True)
            assert a.wait_for(lambda: a.updates.get(uuid, {}).get("disabled") is True)
            handle.value = 2.0  # a later broadcast: b has seen everything sent before it
            assert b.wait_for(lambda: b.value(handle) == 2.0)
            assert "disabled" not in b.updates.get(uuid, {})
            assert handle.disabled is False  # the server-wide property is untouched


def test_share_links_stay_disabled(served):
    assert served.request_share_url() is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        compat.disable_share_links(served)  # twice is harmless
    assert served.request_share_url() is None


def test_another_viser_version_is_warned_of_loudly(monkeypatch):
    monkeypatch.setattr(viser, "__version__", "9.0.0")
    try:
        with pytest.warns(RuntimeWarning, match=r"viser 9\.0\.0 is installed"):
            importlib.reload(compat)
    finally:
        monkeypatch.undo()
        importlib.reload(compat)
