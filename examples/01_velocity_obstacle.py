"""A velocity obstacle and its OCA half-plane, the constraint of eq. (13).

A robot at the origin moves at 0.2 m/s along x; an obstacle 2 m ahead comes towards it.
The script builds the truncated velocity obstacle (eq. 11) of the pair, checks that the
robot's relative velocity lies inside it (a collision within the horizon `tau`), then
builds the OCA half-plane that the controller adds to its QP and shows that velocities on
its allowed side are collision-free for `tau` seconds.
"""

from __future__ import annotations

import numpy as np

from vompc_edu import TruncatedVO, oca_halfplane


def main() -> None:
    """Print the VO test, the OCA row and the sampled check."""
    p_robot, v_robot = np.array([0.0, 0.0]), np.array([0.2, 0.0])  # [m], [m/s]
    p_obstacle, v_obstacle = np.array([2.0, 0.1]), np.array([-0.1, 0.0])
    r_robot, r_obstacle, tau, dt = 0.3, 0.4, 10.0, 0.5  # [m], [m], [s], [s]

    vo = TruncatedVO.from_agents(p_robot, p_obstacle, r_robot, r_obstacle, tau)
    v_rel = v_robot - v_obstacle
    print(f"relative velocity {v_rel} inside the VO: {bool(vo.contains(v_rel))}")

    row = oca_halfplane(p_robot, v_robot, p_obstacle, v_obstacle, r_robot + r_obstacle, tau, dt)
    print(f"OCA row: {row.normal} . v <= {row.offset:.4f}")

    # Sample velocities on the allowed side and check none of them leads into the obstacle.
    rng = np.random.default_rng(0)
    candidates = rng.uniform(-0.5, 0.5, size=(2000, 2))
    allowed = candidates[row.contains(candidates)]
    inside = vo.contains(allowed - v_obstacle)
    print(f"{allowed.shape[0]} sampled velocities allowed, {int(np.sum(inside))} inside the VO")


if __name__ == "__main__":
    main()
