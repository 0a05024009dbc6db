"""The default controller in closed loop against the converged iteration and ORCA.

The converged reference iterates the successive linearisation until the planned input
changes by less than 1e-4 N (with the line search); the closed-loop cost is the stage cost
of `vompc_edu.settings` on what happened (`vompc_edu.metrics.closed_loop_cost`).
The encounters are the first seeds of the packaged `encounters` study.
"""

import numpy as np
import pytest

from vompc_edu.metrics import closed_loop_cost, compute_metrics
from vompc_edu.scenario import load_scenario, scenario_from_toml
from vompc_edu.sim import Simulation
from vompc_edu.sweep import load_spec

CONVERGED = {"max_iterations": 50, "iteration_tol": 1e-4}
MARGIN = 0.15
"""Safety radius minus body radius of the packaged ASRs [m]."""


def closed_loop(scenario, controller="vompc", **changes):
    settings = scenario.mpc.with_changes(**changes) if changes else scenario.mpc
    log = Simulation(scenario, controller, settings=settings).run()
    return closed_loop_cost(log, scenario, settings)["total"], compute_metrics(log)


def encounters(n):
    tasks = [t for t in load_spec("encounters").tasks() if t["controller"] == "vompc"]
    return [scenario_from_toml(t["scenario"], f"encounter {k}") for k, t in enumerate(tasks[:n])]


@pytest.mark.slow
def test_default_is_within_five_percent_of_the_converged_iteration_on_scenario_2():
    sc = load_scenario("paper_obstacles")
    cost, m = closed_loop(sc)
    converged, _ = closed_loop(sc, **CONVERGED)
    assert cost <= 1.05 * converged
    assert m.collisions == 0
    assert m.steps_with_first_slack == 0
    assert np.min(m.min_obstacle_clearance) >= MARGIN - 0.005


@pytest.mark.slow
def test_default_is_within_five_percent_of_converged_and_no_worse_than_orca_on_encounters():
    ratios, ours, orca = [], [], []
    for sc in encounters(5):
        cost, m = closed_loop(sc)
        converged, _ = closed_loop(sc, **CONVERGED)
        _, m_orca = closed_loop(sc, "orca")
        ratios.append(cost / converged)
        ours.append(m)
        orca.append(m_orca)
    assert np.median(ratios) <= 1.05
    assert sum(m.collisions > 0 for m in ours) <= sum(m.collisions > 0 for m in orca)
    assert min(float(np.min(m.min_obstacle_clearance)) for m in ours) >= MARGIN - 0.005
