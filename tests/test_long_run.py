"""Ten simulated minutes in closed loop: the run stays finite, bounded and on its slots.

Two scenarios, each run for 600 s: `paper_formation` (the cheaper of the two paper
scenarios; its robots settle within the first minute and then track a straight line for
nine more) and `circle_leader` (its leader laps a circle every 126 s, so asr1 meets the
static buoy again on every lap: five encounters in ten minutes).

The bounds come from the scenario's own run (60 s and 80 s), which the loop reproduces
exactly as the first part of the long one: the steady-state tracking error of its last
10 s, the peak tracking error once the formation has settled, its yaw rates, and its
fallbacks. Speeds are bounded by the model's top speed driving diagonally, both body
forces at their bound (at most sqrt(2) times `max_speed`, which is along one axis). The
ASR's heading is not wrapped by the model, so it is checked for drift instead: between
encounters it may turn no faster than it did in the short run.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from vompc_edu.metrics import compute_metrics
from vompc_edu.scenario import load_scenario
from vompc_edu.sim import Simulation

LONG = 600.0
"""[s] ten simulated minutes."""
STEADY_WINDOW = 10.0
"""[s] the last seconds of a run, taken as its steady state."""
SETTLED = 10.0
"""The formation has settled while every robot's tracking error is below this many times
the steady-state error."""
MARGIN = 1.5
"""The long run may be this much worse than the short one, and no more."""


def settled_stretches(metrics, level: float, start: float = 0.0, shortest: float = 10.0):
    """`(first, last)` step indices of each stretch from `start` [s] on, at least `shortest`
    [s] long, in which every robot's tracking error is below `level` [m]."""
    calm = (metrics.tracking_error.max(axis=1) < level) & (metrics.times >= start)
    stretches, first = [], None
    for k, ok in enumerate([*calm, False]):
        if ok and first is None:
            first = k
        elif not ok and first is not None:
            if metrics.times[k - 1] - metrics.times[first] >= shortest:
                stretches.append((first, k - 1))
            first = None
    return stretches


def heading_rate(model, log, metrics, stretches) -> float:
    """Largest mean |d psi / dt| [rad/s] of any robot over the stretches."""
    psi = model.heading(log.arrays()["states"])
    rates = [np.abs(psi[b] - psi[a]) / (metrics.times[b] - metrics.times[a]) for a, b in stretches]
    return float(np.max(rates))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper_formation", "circle_leader"])
def test_ten_simulated_minutes_are_numerically_stable(name):
    scenario = load_scenario(name)
    short = Simulation(scenario).run()
    sim = Simulation(scenario)
    start = time.perf_counter()
    log = sim.run(LONG)
    seconds = time.perf_counter() - start
    model = sim.model
    ms, m = compute_metrics(short), compute_metrics(log)
    a, s = log.arrays(), short.arrays()
    K = short.n_steps
    T = scenario.duration

    # the short run is the long one's first part, bit for bit
    assert log.n_steps == round(LONG / scenario.mpc.dt)
    assert np.array_equal(a["states"][: K + 1], s["states"])
    assert np.array_equal(a["inputs"][:K], s["inputs"])

    # finite, and within the bounds of the model
    for key in ("states", "inputs", "predictions", "sample_positions", "objective"):
        assert np.all(np.isfinite(a[key])), key
    assert np.all(np.abs(a["inputs"]) <= np.asarray(log.meta["input_bound"]) + 1e-9)
    speed = np.linalg.norm(model.world_velocity(a["states"]), axis=2)
    assert speed.max() <= math.sqrt(2.0) * model.max_speed()

    # every QP solved: no fallback beyond what the first minute had (none), no collision
    assert ms.fallbacks == 0
    assert m.fallback_counts == {
        "none": a["status"].size,
        "backend": 0,
        "shifted_plan": 0,
        "brake": 0,
    }
    assert set(a["status"][K:].reshape(-1)) == {"solved"}
    assert m.collisions == 0

    # the tracking error at the end is the short run's steady state
    steady = float(ms.tracking_error[ms.times >= T - STEADY_WINDOW].max())
    end = float(m.tracking_error[m.times >= LONG - STEADY_WINDOW].max())
    assert end <= MARGIN * steady
    # and after the first minute it never strays further than in the short run once settled
    # (the buoy's later encounters deviate at most 1.24 times as far as the first, measured)
    calm = settled_stretches(ms, SETTLED * steady)
    assert calm, "the short run never settles"
    settle = ms.times[calm[0][0]]
    peak = float(ms.tracking_error[ms.times >= settle].max())
    assert m.tracking_error[m.times >= T].max() <= MARGIN * peak

    # the heading does not drift: at the end the yaw rate is the short run's steady one, and
    # between encounters the heading turns no faster than in the short run
    yaw_rate = model.state_names.index("r")
    r_short = np.abs(s["states"][ms.times >= T - STEADY_WINDOW, :, yaw_rate]).max()
    r_end = np.abs(a["states"][m.times >= LONG - STEADY_WINDOW, :, yaw_rate]).max()
    assert r_end <= MARGIN * r_short + 1e-12
    rate_short = heading_rate(model, short, ms, calm)
    later = settled_stretches(m, SETTLED * steady, start=T)
    assert later
    assert heading_rate(model, log, m, later) <= MARGIN * rate_short + 1e-12

    print(
        f"\n{name}: {LONG:.0f} s simulated in {seconds:.1f} s wall; final tracking error "
        f"{np.array2string(m.final_tracking_error, precision=6)} m (short run's steady state "
        f"{steady:.3g} m); max speed {speed.max():.3f} m/s (axis top speed "
        f"{model.max_speed():.3f}); heading range {np.ptp(model.heading(a['states'])):.2f} rad"
    )
