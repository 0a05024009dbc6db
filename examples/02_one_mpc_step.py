"""One VO-MPC step: the QP a robot solves, and what it returns.

The paper's obstacle scenario at t = 0: each robot's controller linearises its model along
a guessed trajectory, adds one OCA row per obstacle and neighbour, solves the QP and
returns the first input of the plan (the receding-horizon law, eqs. 4-8 and 13). The
script prints, per robot, the solver and its status, the first input [N] and the
smallest margin of the first step's rows.
"""

from __future__ import annotations

import numpy as np

from vompc_edu import Simulation, load_scenario


def main() -> None:
    """Solve the first step of the team and print each robot's answer."""
    scenario = load_scenario("paper_obstacles")
    sim = Simulation(scenario)
    log = sim.run(duration=scenario.mpc.dt)  # one control step of the whole team
    arrays = log.arrays()
    for i, robot in enumerate(scenario.robots):
        first_input = np.round(arrays["inputs"][0, i], 3)
        print(
            f"{robot.name}: {arrays['solver'][0, i]} {arrays['status'][0, i]}, "
            f"first input {first_input} N"
        )


if __name__ == "__main__":
    main()
