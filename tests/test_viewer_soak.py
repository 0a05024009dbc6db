"""Soak of the viewer: thousands of edits and a long playback while clients come and go.

One session of the `app` fixture runs `CYCLES` cycles. A cycle is a lecture in small: a few
hundred edits of every kind, each followed by a tick (an edit of the simulation re-solves
every robot), some refused; a playback of the whole scenario and past its end at 20x speed
with the 60 Hz frame clock of the viewer loop, scrubbing through the recording and replaying
it; then another scenario and the first one again, which drops the run. Meanwhile a
`HeadlessClient` connects, stays for part of the cycle (sending edits of its own) and
disconnects, and one connects and drops at once. The first cycle is the warm-up: it creates
every scene node the session can need (all overlays shown, the most obstacles present).

Measured after the warm-up and at the end, each time on the freshly loaded scenario with the
same view: the scene nodes (the app's registry and viser's), the messages viser keeps for
browsers that connect later, the process's resident memory, threads and file descriptors.
The figures are printed (`pytest -s` or `-rA` shows them) and are in the assertion messages.
"""

from __future__ import annotations

import gc
import os
import threading
import time
from dataclasses import dataclass

import numpy as np
import pytest

pytest.importorskip("viser")

from test_viewer import BAD_VALUES, SCENARIO, _serves
from viewer_client import HeadlessClient

from vompc_edu.settings import CostWeights
from vompc_edu.viewer import gui as viewer_gui
from vompc_edu.viewer.loop import FRAME_PERIOD

CYCLES = 7
"""Cycles of edits and playback; the first is the warm-up."""
EDITS_PER_CYCLE = 380
"""Edits of the test thread per cycle (the client's own edits and the refused edits of the
recorded run come on top)."""
CLIENT_EDIT_EVERY = 20
"""While a client is connected, every this many edits one is sent by the client."""
PAST_END_STEPS = 60
"""Steps played after the scenario's end (Play continues the run) [control periods]."""
SCRUBS_PER_CYCLE = 30
"""Moves of the time slider per cycle."""
REPLAY_STEPS = 30
"""Recorded steps replayed by Play from an earlier step, per cycle."""
MAX_OBSTACLES = 4
"""Most obstacles present at once (the warm-up reaches it)."""
PLAY_SPEED = 20.0
"""Playback speed [simulated s per wall s]: the Speed slider's largest value."""
OTHER_SCENARIO = "head_on"
"""Loaded at the end of each cycle (one robot: the others' nodes are hidden), then
`SCENARIO` again, fresh."""

RSS_GROWTH_MIB = 16.0
"""Largest growth of the resident memory from the warm-up to the end [MiB].

Measured, it is 2 to 6 MiB, and no more after 16 cycles: a run's log (some 33 KB per step,
6.5 MB for a cycle's 200 steps) is dropped with the run and its memory reused by the next,
not all of it handed back to the system; the Python objects alive (tracemalloc) stay flat
after the warm-up. Each of
these leaks over the six cycles after the warm-up would exceed the bound: 8 KB per edit
(some 2,350 edits: 18 MiB), 16 KB per step (some 1,200 steps: 19 MiB), 1 MiB per connection
(18 connects), or a run's log kept per cycle (6 x 6.5 MB).
"""
KEPT_MESSAGES_SLACK = 40
"""Messages viser may keep for later browsers beyond the warm-up's count: a property of a
node or a field set for the first time after the warm-up. A message per edit or per step
kept would add thousands."""
THREADS_SLACK = 2
"""Threads beyond the warm-up's count at the end: the solve worker (it ends after 2 s idle)
and a client's reader being joined."""
FDS_SLACK = 4
"""File descriptors beyond the warm-up's count at the end (a socket closing)."""

VIEW_SWITCHES = viewer_gui.VIEW_FIELDS
"""The view checkboxes the app creates."""
WEIGHTS = viewer_gui.WEIGHT_FIELDS
"""The cost weights the GUI edits."""
SOLVERS = ("auto", "piqp", "daqp")
# how often each kind of edit is drawn (the bad values cycle through BAD_VALUES)
EDIT_KINDS = {
    "drag": 34,
    "velocity": 9,
    "radius": 6,
    "select_obstacle": 5,
    "tau": 6,
    "horizon": 3,
    "weight": 6,
    "add_remove": 3,
    "robot": 5,
    "view": 9,
    "scale": 2,
    "speed": 2,
    "solver": 1,
    "time_limit": 1,
    "step": 1,
    "bad": 7,
}


def _other(draw, current):
    """A value of `draw()` other than `current` (a field assigned the value it holds sends
    nothing, so the edit would not happen)."""
    value = draw()
    while value == current:
        value = draw()
    return value


def _rss_mib() -> float:
    """The process's resident set size now (not the peak) [MiB]."""
    try:
        import psutil
    except ImportError:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    return psutil.Process().memory_info().rss / 2**20


def _open_fds() -> int:
    try:
        return len(os.listdir("/proc/self/fd"))
    except OSError:
        return -1


def _viser_internals(app):
    """viser's websocket server and its buffer of kept messages (`None` for another viser)."""
    from vompc_edu.viewer._viser_compat import broadcast_buffer

    ws = app.server._websock_server
    return ws, broadcast_buffer(app.server)


@dataclass
class Sample:
    nodes: int
    viser_nodes: int
    visible: frozenset
    kept_messages: int
    rss: float
    threads: int
    fds: int

    @classmethod
    def take(cls, app) -> Sample:
        gc.collect()
        viser_nodes = getattr(app.server.scene, "_handle_from_node_name", None)
        _, buffer = _viser_internals(app)
        with app.lock:
            nodes = app.scene.nodes.nodes
            hidden = {name for name, h in nodes.items() if not getattr(h, "visible", True)}
            # shown: the node and each node above it visible (a child of a hidden node keeps
            # its own flag)
            visible = frozenset(
                name
                for name in nodes
                if not any(name == h or name.startswith(f"{h}/") for h in hidden)
            )
            return cls(
                nodes=app.node_count,
                viser_nodes=-1 if viser_nodes is None else len(viser_nodes),
                visible=visible,
                kept_messages=-1 if buffer is None else len(buffer.message_from_id),
                rss=_rss_mib(),
                threads=threading.active_count(),
                fds=_open_fds(),
            )


def node_bound(n_robots: int, n_obstacles: int) -> int:
    """Most scene nodes for `n_robots` robots and at most `n_obstacles` obstacles.

    From the node names of `vompc_edu.viewer.scene`: 4 of the plane (grid, leader path and
    dot, links); 14 per robot (frame, body, heading, label, velocity; slot; horizon and its
    points; trail; the /vo and /oca frames; speed circle, its label, planned velocity); 6 per
    obstacle (gizmo, body, safety, velocity, label; trail); 9 per robot and half-plane
    source, the obstacles and the other robots (cone frame, fill, edge, vrel, escape;
    half-plane frame, line, shade, later). The velocity-space panel of `vompc_edu.viewer.vspace`
    adds 11 (frame, box, axes, ticks, three labels, speed circle, preferred and chosen
    velocity, its arrow) and 7 per source of one robot (cone frame, fill, edge; half-plane
    frame, line, shade, later).
    """
    sources = n_obstacles + n_robots - 1
    scene = 4 + 14 * n_robots + 6 * n_obstacles + 9 * n_robots * sources
    return scene + 11 + 7 * sources


class Soak:
    """The session's driver: the edits, the playback, the client, and what was counted."""

    def __init__(self, app) -> None:
        self.app = app
        self.g = app.gui
        self.rng = np.random.default_rng(2024)
        self.clock = 0.0
        """The frame clock passed to every tick [s]: the viewer loop's 60 Hz."""
        kinds = list(EDIT_KINDS)
        weights = np.array([EDIT_KINDS[k] for k in kinds], dtype=float)
        self.kinds, self.p = kinds, weights / weights.sum()
        self.bad = [(field, bad) for field, values in BAD_VALUES.items() for bad in values]
        self.client: HeadlessClient | None = None
        self.counts = {
            "edits": 0,
            "refused": 0,
            "re-solves": 0,
            "client edits": 0,
            "steps": 0,
            "replayed": 0,
            "scrubs": 0,
            "connects": 0,
            "client messages": 0,
            "loads": 0,
        }
        self.most_obstacles = len(app.sim.obstacles)
        self.most_robots = app.sim.n_robots
        self.seconds = {"edits": 0.0, "playback": 0.0}
        """Wall time of the edit phases and of the playbacks [s]."""

    # ------------------------------------------------------------------ ticking
    def tick(self) -> bool:
        """One tick, one frame of the clock later."""
        self.clock += FRAME_PERIOD
        drew = self.app.tick(now=self.clock)
        self.most_obstacles = max(self.most_obstacles, len(self.app.sim.obstacles))
        self.most_robots = max(self.most_robots, self.app.sim.n_robots)
        return drew

    def tick_until(self, predicate, what: str, timeout: float = 20.0) -> None:
        """Tick until `predicate()` (an edit sent by the client has come in)."""
        deadline = time.monotonic() + timeout
        while not predicate():
            assert time.monotonic() < deadline, f"{what}: not applied in {timeout} s"
            self.tick()
            time.sleep(0.002)

    # ------------------------------------------------------------------- edits
    def edit(self) -> None:
        """One edit of a kind drawn at random, one tick, and its effect checked."""
        app, g, rng = self.app, self.g, self.rng
        kind = str(rng.choice(self.kinds, p=self.p))
        expect = self._make_edit(kind)
        before = app.results
        drew = self.tick()
        self.counts["edits"] += 1
        what = f"edit {self.counts['edits']} ({kind})"
        if expect == "refused":
            self.counts["refused"] += 1
            assert app.message.startswith("Refused"), (what, app.message)
        elif expect == "solve":
            # re-solved for the edit: a new set of results (a refusal solves nothing)
            assert app.results is not before, (what, app.message)
            self.counts["re-solves"] += 1
        else:
            assert drew, (what, app.message)
        assert g.message.visible == bool(app.message)

    def _make_edit(self, kind: str) -> str:
        app, g, rng = self.app, self.g, self.rng
        sim = app.sim
        m = len(sim.obstacles)
        if kind == "select_obstacle" and m < 2:
            kind = "drag"
        if kind == "drag":
            center = sim.model.position(sim.states).mean(axis=0)
            app.move_obstacle(int(rng.integers(m)), center + rng.uniform(-4.0, 4.0, size=2))
            return "solve"
        if kind == "velocity":
            g.obs_velocity.value = _other(
                lambda: tuple(round(float(x), 3) for x in rng.uniform(-0.4, 0.4, 2)),
                tuple(g.obs_velocity.value),
            )
            return "solve"
        if kind == "radius":
            g.obs_radius.value = _other(
                lambda: round(float(rng.uniform(0.2, 0.8)), 3), g.obs_radius.value
            )
            return "solve"
        if kind == "select_obstacle":
            others = [n for n in app.obstacle_names if n != g.obstacle.value]
            g.obstacle.value = str(rng.choice(others))
            return "view"
        if kind == "tau":
            g.tau.value = _other(lambda: round(float(rng.uniform(2.0, 8.0)), 2), g.tau.value)
            return "solve"
        if kind == "horizon":
            g.horizon.value = _other(lambda: int(rng.integers(10, 21)), g.horizon.value)
            return "solve"
        if kind == "weight":
            w = str(rng.choice(WEIGHTS))
            value = getattr(CostWeights(), w) * float(rng.uniform(0.5, 2.0))
            getattr(g, f"w_{w}").value = value
            return "solve"
        if kind == "add_remove":
            add = m <= 1 or (m < MAX_OBSTACLES and rng.random() < 0.5)
            app.request("add_obstacle" if add else "remove_obstacle")
            return "solve"
        if kind == "robot":
            g.robot.value = _other(lambda: str(rng.choice(g.robot.options)), g.robot.value)
            return "view"
        if kind == "view":
            switch = getattr(g, str(rng.choice(VIEW_SWITCHES)))
            switch.value = not switch.value
            return "view"
        if kind == "scale":
            g.scale.value = _other(lambda: float(rng.choice((2.0, 3.0, 4.0, 5.0))), g.scale.value)
            return "view"
        if kind == "speed":
            g.speed.value = _other(lambda: float(rng.choice((0.5, 1.0, 2.0, 5.0))), g.speed.value)
            return "view"
        if kind == "solver":
            options = [s for s in SOLVERS if s in g.solver.options]
            g.solver.value = _other(lambda: str(rng.choice(options)), g.solver.value)
            return "solve"
        if kind == "time_limit":
            # a limit no solve reaches: the work goes to the solve worker and is waited for
            g.time_limit.value = 0.0 if g.time_limit.value else 10.0
            return "solve"
        if kind == "step":
            app.request("step")
            self.counts["steps"] += 1
            return "solve"
        field, bad = self.bad[self.counts["refused"] % len(self.bad)]
        getattr(g, field).value = bad
        return "refused"

    def client_edit(self) -> None:
        """An edit sent by the connected client (a typed radius or a gizmo drag)."""
        app, g, c = self.app, self.g, self.client
        assert c is not None
        j = app.selected_obstacle
        if self.counts["client edits"] % 2:
            r = round(float(self.rng.uniform(0.2, 0.8)), 3)
            c.set_value(g.obs_radius, r)
            self.tick_until(lambda: float(app.sim.obstacles.radii[j]) == r, "client radius")
            assert g.obs_radius.value == r
        else:
            sim = app.sim
            p = sim.model.position(sim.states).mean(axis=0) + self.rng.uniform(-4.0, 4.0, 2)
            p = np.round(p, 3)
            c.drag(f"/obstacles/{j}", [(p[0] - 0.2, p[1], 0.0), (p[0], p[1], 0.0)])
            self.tick_until(
                lambda: np.allclose(app.sim.obstacles.positions[j], p) and not app.scene.dragging,
                "client drag",
            )
        self.counts["client edits"] += 1
        self.counts["edits"] += 1

    # ----------------------------------------------------------------- clients
    def connect(self) -> None:
        assert self.client is None
        self.client = HeadlessClient(self.app.server.get_port())
        self.counts["connects"] += 1
        c, g = self.client, self.g
        assert c.wait_for(lambda: len(self.app.server.get_clients()) == 1)
        assert c.wait_for(lambda: c.value(g.obs_velocity) is not None)  # the panel came

    def disconnect(self) -> None:
        c, self.client = self.client, None
        assert c is not None
        c.close()
        assert c.error is None, c.error
        assert c.messages > 0
        self.counts["client messages"] += c.messages
        self.wait_no_client()

    def flash_client(self) -> None:
        """A client that connects and drops at once, while the server sends it the scene."""
        HeadlessClient(self.app.server.get_port()).close()
        self.counts["connects"] += 1
        self.wait_no_client()

    def wait_no_client(self, timeout: float = 10.0) -> None:
        """Wait until viser holds nothing of any client: none counted, no buffer, no cursor."""
        ws, buffer = _viser_internals(self.app)

        def held() -> dict[str, int]:
            out = {"clients": len(self.app.server.get_clients())}
            if ws is not None:
                out["client buffers"] = len(getattr(ws, "_client_state_from_id", {}))
                out["connections"] = len(getattr(ws, "_live_connections", {}))
            if buffer is not None:
                out["cursors"] = len(getattr(buffer, "generator_cursors", {}))
            return out

        deadline = time.monotonic() + timeout
        while any(held().values()) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not any(held().values()), (held(), self.counts)

    # ---------------------------------------------------------------- playback
    def play_steps(self, steps: int | None) -> None:
        """Play `steps` live steps (`None`: until the scenario's end pauses the run)."""
        app = self.app
        start = app.sim.log.n_steps
        app.request("play")
        for _ in range(100_000):
            self.tick()
            if steps is None and not app.playing:
                break
            if steps is not None and app.sim.log.n_steps - start >= steps:
                break
        app.request("pause")
        self.tick()
        assert not app.playing
        assert app.view_step is None
        self.counts["steps"] += app.sim.log.n_steps - start

    def playback(self) -> None:
        """Play to the end and past it, scrub through the recording, replay part of it."""
        app, g, rng = self.app, self.g, self.rng
        if g.speed.value != PLAY_SPEED:
            g.speed.value = PLAY_SPEED
            self.tick()
        end = app.scenario.duration
        self.play_steps(None)
        assert app.message.startswith("End of the scenario"), app.message
        assert app.sim.t == pytest.approx(end)
        self.play_steps(PAST_END_STEPS)
        n = app.sim.log.n_steps
        for s in range(SCRUBS_PER_CYCLE):
            k = int(rng.integers(0, n))
            if k == app.view_step:
                k = (k + 1) % n
            g.time.value = k
            self.tick()
            self.counts["scrubs"] += 1
            assert app.view_step == k
            assert app.frame.step == k
            assert not app.frame.live
            if s % 10 == 0:  # the recorded run is read-only
                positions = app.sim.obstacles.positions.copy()
                app.move_obstacle(0, positions[0] + 1.0)
                self.tick()
                self.counts["edits"] += 1
                self.counts["refused"] += 1
                assert app.message.startswith("Refused: the recorded run is read-only")
                np.testing.assert_array_equal(app.sim.obstacles.positions, positions)
        # Play from an earlier step replays the recording, then the live run goes on
        k = n - REPLAY_STEPS - (1 if app.view_step == n - REPLAY_STEPS else 0)
        g.time.value = k
        self.tick()
        assert app.view_step == k
        app.request("play")
        for _ in range(100_000):
            self.tick()
            if app.view_step is None:
                break
            assert app.sim.log.n_steps == n  # replaying records nothing
        self.counts["replayed"] += n - k
        app.request("pause")
        self.tick()
        self.counts["steps"] += app.sim.log.n_steps - n
        app.request("live")
        self.tick()
        assert app.view_step is None

    def reload(self) -> None:
        """The other scenario, then `SCENARIO` afresh, shown with one fixed view."""
        app, g = self.app, self.g
        for name, robots in ((OTHER_SCENARIO, 1), (SCENARIO, 3)):
            g.scenario.value = name
            self.tick()
            self.counts["edits"] += 1
            self.counts["loads"] += 1
            assert app.scenario.name == name, app.message
            assert app.sim.n_robots == robots
            assert app.sim.t == 0.0
        # the same view for every sample
        for switch in VIEW_SWITCHES:
            getattr(g, switch).value = switch != "show_unreachable"
        g.robot.value = g.robot.options[0]
        g.scale.value = 4.0
        self.tick()

    # -------------------------------------------------------------------- cycle
    def cycle(self, warm_up: bool) -> None:
        app = self.app
        if warm_up:  # every node the session can need: all overlays, the most obstacles
            self.g.all_robots.value = True
            self.g.show_robot_vo.value = True
            self.tick()
            while len(app.sim.obstacles) < MAX_OBSTACLES:
                app.request("add_obstacle")
                self.tick()
        self.connect()
        t0 = time.perf_counter()
        for e in range(EDITS_PER_CYCLE):
            if e == EDITS_PER_CYCLE // 2:
                self.disconnect()
                app.request("reset")  # back to t = 0 with the edited scenario
                self.tick()
                assert app.sim.t == 0.0
            if e == 3 * EDITS_PER_CYCLE // 4:
                self.flash_client()
            if self.client is not None and e % CLIENT_EDIT_EVERY == CLIENT_EDIT_EVERY - 1:
                self.client_edit()
            self.edit()
        self.g.time_limit.value = 0.0
        self.tick()
        self.seconds["edits"] += time.perf_counter() - t0
        self.connect()
        t0 = time.perf_counter()
        self.playback()
        self.seconds["playback"] += time.perf_counter() - t0
        self.disconnect()
        self.reload()


@pytest.mark.soak
@pytest.mark.timeout(600)
def test_thousands_of_edits_and_a_long_playback_keep_scene_and_memory_bounded(app):
    t_start = time.perf_counter()
    soak = Soak(app)
    start = Sample.take(app)
    soak.cycle(warm_up=True)
    warm = Sample.take(app)
    per_cycle = [warm.rss]
    for _ in range(CYCLES - 1):
        soak.cycle(warm_up=False)
        per_cycle.append(Sample.take(app).rss)
    end = Sample.take(app)
    elapsed = time.perf_counter() - t_start
    c = soak.counts
    bound = node_bound(soak.most_robots, soak.most_obstacles)
    figures = (
        f"viewer soak: {c['edits']} edits ({c['refused']} refused, {c['re-solves']} re-solves, "
        f"{c['client edits']} from a client), {c['steps']} steps played, {c['replayed']} "
        f"replayed, {c['scrubs']} scrubs, {c['loads']} scenario loads, {c['connects']} client "
        f"connects ({c['client messages']} messages received) in {elapsed:.1f} s (edits "
        f"{soak.seconds['edits']:.1f} s, playback {soak.seconds['playback']:.1f} s)\n"
        f"  scene nodes start / warm-up / end: {start.nodes} / {warm.nodes} / {end.nodes} "
        f"(bound {bound} for {soak.most_robots} robots, {soak.most_obstacles} obstacles); "
        f"visible {len(warm.visible)} / {len(end.visible)}; viser nodes {start.viser_nodes} / "
        f"{warm.viser_nodes} / {end.viser_nodes}\n"
        f"  messages kept for later browsers: {start.kept_messages} / {warm.kept_messages} / "
        f"{end.kept_messages}\n"
        f"  RSS start / warm-up / end: {start.rss:.1f} / {warm.rss:.1f} / {end.rss:.1f} MiB "
        f"(growth after warm-up {end.rss - warm.rss:+.1f} MiB, bound {RSS_GROWTH_MIB:g}); "
        f"after each cycle {', '.join(f'{r:.1f}' for r in per_cycle)}\n"
        f"  threads {start.threads} / {warm.threads} / {end.threads}; "
        f"open files {start.fds} / {warm.fds} / {end.fds}"
    )
    print(figures)
    # the scene: created once up to the warm-up's high mark, then only reused
    assert end.nodes == warm.nodes, figures
    assert warm.nodes <= bound, figures
    assert end.visible == warm.visible, (figures, end.visible ^ warm.visible)
    assert end.viser_nodes == warm.viser_nodes, figures
    assert end.kept_messages <= warm.kept_messages + KEPT_MESSAGES_SLACK, figures
    # the process
    assert end.rss - warm.rss < RSS_GROWTH_MIB, figures
    assert end.threads <= warm.threads + THREADS_SLACK, figures
    assert end.fds <= warm.fds + FDS_SLACK, figures
    # the session still answers, with one consistent state
    soak.wait_no_client()
    assert _serves(app)
    sim = app.sim
    assert all(np.all(np.isfinite(np.asarray(r.states))) for r in app.results)
    assert np.all(np.isfinite(sim.states))
    for _ in range(3):
        app.request("step")
        soak.tick()
    assert sim.log.n_steps == 3
    assert np.all(np.isfinite(sim.states))
    assert np.all(np.isfinite(np.asarray(sim.log.records["states"], dtype=float)))
    # a browser that connects now is sent the state as it is
    g = app.gui
    j = app.selected_obstacle
    target = np.round(sim.model.position(sim.states).mean(axis=0) + np.array([1.5, -1.0]), 3)
    app.move_obstacle(j, target)
    soak.tick()
    with HeadlessClient(app.server.get_port()) as client:

        def shown() -> bool:
            gizmo = client.positions.get(f"/obstacles/{j}", (np.nan,) * 3)
            return (
                client.value(g.obs_radius) == g.obs_radius.value
                and client.value(g.tau) == g.tau.value
                and np.allclose(client.value(g.obs_position) or (np.nan, np.nan), target)
                and np.allclose(gizmo[:2], target)
            )

        assert client.wait_for(shown), (client.values, client.positions)
    soak.wait_no_client()
