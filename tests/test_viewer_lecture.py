"""The viewer in a lecture hall, without a browser: handshakes, palette, legend, framing,
the velocity-space panel, the session modes, animations and the swarm scenario."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("viser")


def test_a_bare_tcp_connection_logs_one_line_and_the_server_keeps_serving():
    # the terminal is the oracle: what a lecturer sees when a port scanner knocks
    script = textwrap.dedent(
        """
        import socket, time
        from vompc_edu.viewer import make_server
        from vompc_edu.viewer.client import HeadlessClient
        server = make_server("127.0.0.1", 0)
        port = server.get_port()
        upgrade = b"GET / HTTP/1.1\\r\\nUpgrade: websocket\\r\\n\\r\\n"
        for payload in (b"", b"hello\\r\\n\\r\\n", upgrade):
            c = socket.create_connection(("127.0.0.1", port))
            c.sendall(payload)
            time.sleep(0.3)
            c.close()
        time.sleep(0.5)
        with HeadlessClient(port) as client:
            ok = client.wait_for(lambda: client.messages > 0)
        print("served", ok, flush=True)
        server.stop()
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True
    )
    lines = [line for line in out.stderr.splitlines() if "handshake" in line]
    assert len(lines) == 3, out.stderr
    assert all(line.startswith("vompc viewer: handshake failed from 127.0.0.1:") for line in lines)
    assert "Traceback" not in out.stderr
    assert "invalid HTTP request line: hello" in out.stderr
    assert "served True" in out.stdout
