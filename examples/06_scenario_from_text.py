"""A scenario written as TOML text, checked, run, and an error in it reported.

Scenario files are plain TOML (see `vompc scenarios` for the packaged ones). The script
writes a two-robot scenario inline, runs it, and then shows what a mistake in such a file
gives: one line naming the file, the field and what is wrong.
"""

from __future__ import annotations

from vompc_edu import InputError, Simulation, compute_metrics, scenario_from_toml

SCENARIO = """
[scenario]
name = "two_robots"
duration = 20.0

[model]
name = "asr"

[leader]
kind = "line"
start = [0.0, 0.0]
velocity = [0.2, 0.0]

[[robots]]
name = "left"
position = [-1.0, 1.0]
radius = 0.15
safety_radius = 0.3
offset = [-1.0, 1.0]
neighbours = ["right"]

[[robots]]
name = "right"
position = [-1.0, -1.0]
radius = 0.15
safety_radius = 0.3
offset = [-1.0, -1.0]
neighbours = ["left"]

[[obstacles]]
position = [3.0, 0.0]
velocity = [-0.1, 0.0]
radius = 0.35
"""


def main() -> None:
    """Run the inline scenario, then show the error a broken copy gives."""
    scenario = scenario_from_toml(SCENARIO, source="two_robots.toml")
    m = compute_metrics(Simulation(scenario).run())
    print(
        f"{scenario.name}: {m.collisions} collisions, final tracking error "
        f"{float(max(m.final_tracking_error)):.3f} m"
    )
    try:
        scenario_from_toml(SCENARIO.replace("radius = 0.35", "radius = -0.35"), "broken.toml")
    except InputError as exc:
        print(f"error: {exc}")


if __name__ == "__main__":
    main()
