"""The paper's obstacle scenario in closed loop, its metrics, and a figure of the paths.

Runs `paper_obstacles` (three ASRs in a triangle behind a straight-line leader, crossed by
moving obstacles) with the default VO-MPC controller and prints the numbers a study reads:
collisions, the smallest clearance to an obstacle and between robots [m], and the mean
tracking error [m]. With `--figure PATH` it saves the trajectories.
"""

from __future__ import annotations

import argparse

import numpy as np

from vompc_edu import Simulation, compute_metrics, load_scenario


def main(argv: list[str] | None = None) -> None:
    """Run the scenario and print its metrics (and save the figure)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, help="seconds to simulate")
    parser.add_argument("--figure", default=None, help="save the trajectories to this file")
    args = parser.parse_args(argv)

    scenario = load_scenario("paper_obstacles")
    log = Simulation(scenario).run(duration=args.duration)
    m = compute_metrics(log)
    print(f"collisions: {m.collisions}")
    print(f"smallest obstacle clearance: {float(np.min(m.min_obstacle_clearance)):.3f} m")
    print(f"smallest robot clearance: {float(np.min(m.min_robot_clearance)):.3f} m")
    print(f"mean tracking error: {float(np.mean(m.mean_tracking_error)):.3f} m")
    if args.figure:
        from vompc_edu.plots import plot_trajectories

        plot_trajectories(log).savefig(args.figure, dpi=120)
        print(f"trajectories saved to {args.figure}")


if __name__ == "__main__":
    main()
