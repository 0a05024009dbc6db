"""The same closed loop on several QP solvers: the controller does not depend on one.

Every installed solver of the `direct` backend (DAQP, PIQP, OSQP) and, through
qpsolvers, any other backend solves the same matrices. The script runs a short stretch
of the paper's obstacle scenario on each and prints how far the robots' final positions
differ from the default solver's [m], with the median solve time [ms].
"""

from __future__ import annotations

import argparse

import numpy as np

from vompc_edu import Simulation, available_solvers, compute_metrics, load_scenario


def main(argv: list[str] | None = None) -> None:
    """Run the scenario on every installed solver and print the gaps."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="seconds to simulate")
    args = parser.parse_args(argv)

    scenario = load_scenario("paper_obstacles")
    reference = Simulation(scenario).run(duration=args.duration).arrays()["states"][-1]
    for backend in ("direct", "qpsolvers"):
        for solver in available_solvers(backend):
            if solver == "auto":
                continue
            settings = scenario.mpc.with_changes(backend=backend, solver=solver)
            log = Simulation(scenario, "vompc", settings).run(duration=args.duration)
            final = log.arrays()["states"][-1]
            gap = float(np.max(np.linalg.norm(final[:, :2] - reference[:, :2], axis=1)))
            median = 1e3 * compute_metrics(log).solve_time_median
            print(f"{backend:>10}/{solver:<10} final positions {gap:.1e} m off, {median:.2f} ms")


if __name__ == "__main__":
    main()
