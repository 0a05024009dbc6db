"""The `vompc` command: bad input ends with exit code 2 and one line naming the field.

Run in-process through `vompc_edu.cli.main` (stdout/stderr captured by `capsys`), and once
as a subprocess to see that no traceback escapes.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vompc_edu.backends import available_solvers, solver_table
from vompc_edu.cli import main
from vompc_edu.metrics import compute_metrics
from vompc_edu.scenario import list_scenarios, load_scenario, packaged_scenario_path
from vompc_edu.sim import SimLog, Simulation

ROOT = Path(__file__).resolve().parents[1]
BASE = packaged_scenario_path("head_on").read_text()

MALFORMED = {
    # kind: (edit of head_on.toml, words the one error line must contain)
    "missing_key": (("radius = 0.15\n", ""), ("robots[0].radius", "missing")),
    "wrong_type": (("radius = 0.15", 'radius = "big"'), ("robots[0].radius", "number")),
    "nan": (("position = [-4.0, 0.0]", "position = [nan, 0.0]"), ("robots[0].position",)),
    "negative_radius": (("radius = 0.35", "radius = -0.35"), ("obstacles[0].radius",)),
    "unknown_neighbour": (("neighbours = []", 'neighbours = ["ghost"]'), ("neighbours", "ghost")),
    "unknown_model": (('name = "asr"', 'name = "submarine"'), ("model.name", "submarine")),
    "unknown_solver": (
        ("tau = 2.0", 'tau = 2.0\nsolver = "nonexistent"'),
        ("mpc.solver", "nonexistent"),
    ),
    "unknown_backend": (
        ("tau = 2.0", 'tau = 2.0\nbackend = "fortran"'),
        ("mpc.backend", "fortran"),
    ),
    "toml_syntax": (("[model]", "[model"), ()),
}


def write_malformed(tmp_path: Path, kind: str) -> Path:
    (old, new), _ = MALFORMED[kind]
    assert old in BASE
    path = tmp_path / f"{kind}.toml"
    path.write_text(BASE.replace(old, new, 1))
    return path


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("kind", sorted(MALFORMED))
def test_malformed_scenario_file_exits_2_with_one_line_naming_the_field(tmp_path, capsys, kind):
    path = write_malformed(tmp_path, kind)
    code = main(["run", str(path), "--no-progress", "--duration", "1"])
    line = one_error_line(capsys)
    assert code == 2
    assert line.startswith("vompc: error:")
    assert str(path) in line  # which file
    for word in MALFORMED[kind][1]:
        assert word in line


def test_malformed_file_in_a_subprocess_has_no_traceback(tmp_path):
    path = write_malformed(tmp_path, "negative_radius")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(
        [sys.executable, "-m", "vompc_edu.cli", "run", str(path), "--no-progress"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert "obstacles[0].radius" in lines[0]


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["run", "paper_formation", "--duration", "-1"], ("duration",)),
        (["run", "paper_formation", "--duration", "soon"], ("duration",)),
        (["run", "paper_formation", "--controller", "pid"], ("controller",)),
        (["run", "no_such_scenario"], ("no_such_scenario",)),
        (["frobnicate"], ("frobnicate",)),
        ([], ()),
    ],
    ids=["negative_duration", "text_duration", "controller", "unknown_scenario", "command", "none"],
)
def test_bad_command_lines_exit_2_with_one_line(capsys, argv, words):
    assert main(argv) == 2
    line = one_error_line(capsys)
    for word in words:
        assert word in line


def test_unknown_solver_option_lists_the_available_solvers(capsys):
    code = main(["run", "paper_formation", "--solver", "nonexistent", "--no-progress"])
    line = one_error_line(capsys)
    assert code == 2
    assert "nonexistent" in line
    for name in available_solvers("direct"):
        assert name in line


def test_run_writes_figures_log_and_metrics(tmp_path, capsys):
    out, json_file = tmp_path / "out", tmp_path / "m" / "metrics.json"
    argv = ["run", "paper_formation", "--out", str(out), "--json", str(json_file)]
    code = main([*argv, "--no-progress", "--duration", "5"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert captured.err == ""  # no progress bar, no warnings
    assert "paper_formation" in captured.out
    assert "collisions" in captured.out
    summary_lines = [line for line in captured.out.splitlines() if line.startswith("  ")]
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert pngs == ["inputs.png", "snapshots.png", "tracking_errors.png", "trajectories.png"]
    for name in pngs:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The log round-trips and is the run itself: an in-process run gives the same arrays.
    loaded = SimLog.load(out / "log.npz")
    fresh = Simulation(load_scenario("paper_formation")).run(5.0)
    a, b = loaded.arrays(), fresh.arrays()
    assert set(a) == set(b)
    for key in a:
        if key in ("solve_time", "build_time"):
            continue
        assert np.array_equal(a[key], b[key]), key
    assert loaded.n_steps == 10
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics == json.loads(json_file.read_text())
    assert metrics == json.loads(json.dumps(compute_metrics(loaded).to_dict()))
    assert metrics["scenario"] == "paper_formation"
    assert metrics["duration"] == pytest.approx(5.0)
    # The summary prints the shape error of the run; the paper's formation meets no obstacle.
    m = compute_metrics(loaded)
    printed = {line.split("  ")[1].strip(): line.rsplit("  ", 1)[1] for line in summary_lines}
    assert m.max_shape_error > 0.1  # the robots start off their formation
    shape = f"{m.mean_shape_error:.3f} / {m.max_shape_error:.3f}"
    assert printed["shape error mean / max [m]"] == shape
    assert printed["encounter shape error mean / max [m]"] == "no encounter"
    assert metrics["encounter_mean_shape_error"] is None


def test_run_accepts_a_scenario_file_and_backend(tmp_path, capsys):
    path = tmp_path / "scenario.toml"
    path.write_text(load_scenario("head_on").to_toml())
    argv = ["run", str(path), "--backend", "qpsolvers", "--solver", "piqp", "--no-progress"]
    assert main([*argv, "--duration", "1", "--json", str(tmp_path / "m.json")]) == 0
    data = json.loads((tmp_path / "m.json").read_text())
    assert data["status_counts"] == {"solved": 2}


def test_scenarios_lists_every_packaged_scenario(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out.splitlines()
    listed = [line.split()[0] for line in out if line.strip()]
    assert listed == [name for name, _ in list_scenarios()]


def test_solvers_lists_every_installed_solver(capsys):
    assert main(["solvers"]) == 0
    out = capsys.readouterr().out.splitlines()
    rows = [line.split()[:3] for line in out[1:] if line.strip()]
    assert rows == [[r["backend"], r["solver"], r["form"]] for r in solver_table()]
