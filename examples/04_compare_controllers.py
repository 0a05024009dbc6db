"""VO-MPC, MPC without velocity obstacles, and ORCA on the same encounter.

A head-on encounter: the formation meets an obstacle on its path. The three controllers
run the same scenario and the script prints one row each: collisions, the smallest
obstacle clearance [m] and the mean tracking error [m]. MPC without the OCA rows (`mpc`) tracks
best and collides; ORCA avoids but leaves the formation; VO-MPC avoids and keeps it.
"""

from __future__ import annotations

import argparse

import numpy as np

from vompc_edu import Simulation, compute_metrics, load_scenario

CONTROLLERS = ("vompc", "mpc", "orca")


def main(argv: list[str] | None = None) -> None:
    """Run each controller on the scenario and print one row each."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="head_on")
    parser.add_argument("--duration", type=float, default=None, help="seconds to simulate")
    args = parser.parse_args(argv)

    scenario = load_scenario(args.scenario)
    print(f"{'controller':<12} {'collisions':>10} {'clearance [m]':>14} {'tracking [m]':>13}")
    for kind in CONTROLLERS:
        m = compute_metrics(Simulation(scenario, kind).run(duration=args.duration))
        clearance = float(np.min(m.min_obstacle_clearance))
        tracking = float(np.mean(m.mean_tracking_error))
        print(f"{kind:<12} {m.collisions:>10} {clearance:>14.3f} {tracking:>13.3f}")


if __name__ == "__main__":
    main()
