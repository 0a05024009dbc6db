import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vompc_edu.cli import main
from vompc_edu.report import make_report, speed_bins, summary_tables, wilson_interval
from vompc_edu.scenario import load_scenario
from vompc_edu.settings import MPCSettings
from vompc_edu.sweep import (
    TIMING_COLUMNS,
    EncounterSpec,
    ResultStore,
    SweepSpecError,
    execute_tasks,
    failed_row,
    load_spec,
    normalise,
    read_results,
    run_sweep,
    run_task,
    spec_from_toml,
)

ROOT = Path(__file__).resolve().parents[1]

# a small study: one ASR, 8 s, obstacles arriving at 3-6 s; 2 seeds x 3 controllers
SMALL = """
[study]
name = "small"
seeds = 2
base_seed = 11

[base]
scenario = "fast_crossing"
duration = 8.0

[grid]
controller = ["vompc", "orca", "mpc"]

[encounters]
count = 1
speed = [0.3, 0.7]
arrival = [3.0, 6.0]
heading = [120.0, 240.0]
"""


def write(tmp_path, text, name="study.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def comparable(df):
    """The table without machine-dependent columns, in run order, with one dtype per column."""
    df = normalise(df.copy())
    keep = [c for c in df.columns if c not in TIMING_COLUMNS]
    return df[keep].sort_values("run").reset_index(drop=True)


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        host="127.0.0.1",
    ) as c:
        yield c


# ------------------------------------------------------------------------------ the cluster


def test_cluster_table_equals_runs_one_by_one_in_process(tmp_path, cluster):
    spec = spec_from_toml(SMALL, "small.toml")
    summary = run_sweep(spec, tmp_path / "out", scheduler=cluster.scheduler_address, progress=False)
    assert (summary.total, summary.ran, summary.failed) == (6, 6, 0)
    assert summary.workers == 2
    table = read_results(tmp_path / "out")
    serial = pd.DataFrame([run_task(t) for t in spec.tasks()])
    assert set(table["status"]) == {"ok"}
    pd.testing.assert_frame_equal(comparable(table), comparable(serial), check_exact=True)
    # the comparison is not vacuous: the encounters and the outcomes differ between runs
    assert table["obstacle_speed_fraction"].nunique() == 2
    assert table["min_obstacle_clearance"].nunique() > 2


def test_task_that_raises_is_recorded_failed_and_the_others_complete(tmp_path, cluster):
    from distributed import Client

    from vompc_edu.backends import UnknownSolverError, resolve_solver

    spec = spec_from_toml(SMALL, "small.toml")
    tasks = spec.tasks()
    bad = dict(tasks[0])
    scenario = load_scenario("fast_crossing").with_mpc(solver="quadprog")
    bad["scenario"] = scenario.to_toml()
    bad["hash"] = "f" * 64
    bad["run"] = len(tasks)
    # the message the worker must report, from the solver registry itself
    with pytest.raises(UnknownSolverError) as expected:
        resolve_solver("direct", "quadprog", None)
    store = ResultStore(tmp_path / "out")
    with Client(cluster) as client:
        written, failed = execute_tasks([*tasks, bad], store, client, progress=False)
    table = store.consolidate()
    assert (written, failed) == (len(tasks) + 1, 1)
    row = table[table["hash"] == bad["hash"]].iloc[0]
    assert row["status"] == "failed"
    assert row["error"] == f"UnknownSolverError: {expected.value}"
    others = table[table["hash"] != bad["hash"]]
    assert len(others) == len(tasks)
    assert set(others["status"]) == {"ok"}


def test_run_task_turns_any_exception_into_a_failed_row():
    row = run_task({"run": 3, "hash": "h", "controller": "vompc", "scenario": "not = [toml"})
    assert row["status"] == "failed"
    assert row["run"] == 3
    assert row["error"].startswith("InputError: run 3: invalid TOML")
    assert "\n" not in row["error"]
    row = run_task(None)  # not even a mapping
    assert row["status"] == "failed"
    assert row["error"].startswith("TypeError")


@pytest.mark.slow
def test_killed_sweep_resumes_without_repeating_rows(tmp_path, cluster):
    text = SMALL.replace("seeds = 2", "seeds = 6")
    spec_path = write(tmp_path, text)
    out = tmp_path / "out"
    code = (
        "import sys; from vompc_edu.sweep import load_spec, run_sweep; "
        f"run_sweep(load_spec({str(spec_path)!r}), {str(out)!r}, workers=1, progress=False, "
        "flush_rows=1)"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-c", code],
        env=env,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    store = ResultStore(out)
    try:
        deadline = time.monotonic() + 120
        while len(store.part_files()) < 3 and proc.poll() is None:
            assert time.monotonic() < deadline, "the sweep wrote nothing"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep, its scheduler and its worker
        proc.wait(timeout=30)
    before = store.read()
    spec = load_spec(spec_path)
    assert 3 <= len(before) < spec.n_runs, "the sweep must be killed halfway"
    summary = run_sweep(spec, out, scheduler=cluster.scheduler_address, progress=False)
    assert summary.skipped == len(before)
    assert summary.ran == spec.n_runs - len(before)
    after = read_results(out)
    assert len(after) == spec.n_runs
    assert after["hash"].is_unique
    assert set(after["hash"]) == {t["hash"] for t in spec.tasks()}
    # rows finished before the kill were kept, not run again: their timings are unchanged
    kept = after.set_index("hash").loc[before["hash"], "run_time"].to_numpy()
    np.testing.assert_array_equal(kept, before["run_time"].to_numpy())


# ------------------------------------------------------------------------ resume in-process


def test_limit_then_rerun_completes_the_study_and_skips_done_rows(tmp_path):
    spec = spec_from_toml(SMALL, "small.toml")
    first = run_sweep(spec, tmp_path, workers=0, limit=2, progress=False)
    assert (first.ran, first.remaining) == (2, 4)
    second = run_sweep(spec, tmp_path, workers=0, progress=False)
    assert (second.skipped, second.ran, second.remaining) == (2, 4, 0)
    table = read_results(tmp_path)
    assert list(table["run"]) == list(range(6))
    third = run_sweep(spec, tmp_path, workers=0, progress=False)
    assert (third.skipped, third.ran) == (6, 0)
    history = json.loads((tmp_path / "sweep.json").read_text())["history"]
    assert [h["ran"] for h in history] == [2, 4, 0]


def test_failed_rows_are_retried_on_rerun(tmp_path):
    spec = spec_from_toml(SMALL.replace("seeds = 2", "seeds = 1"), "small.toml")
    tasks = spec.tasks()
    store = ResultStore(tmp_path)
    store.append([failed_row(tasks[1], RuntimeError("worker lost"))])
    store.append([run_task(tasks[0])])
    summary = run_sweep(spec, tmp_path, workers=0, progress=False)
    assert (summary.skipped, summary.ran) == (1, 2)
    table = read_results(tmp_path)
    assert len(table) == 3
    assert set(table["status"]) == {"ok"}


def test_existing_store_is_found_by_its_files_in_either_format(tmp_path):
    spec = spec_from_toml(SMALL.replace("seeds = 2", "seeds = 1"), "small.toml")
    row = failed_row(spec.tasks()[0], RuntimeError("worker lost"))
    assert ResultStore.existing(tmp_path) is None
    with pytest.raises(FileNotFoundError, match=r"no results\.parquet or results\.csv"):
        read_results(tmp_path)
    ResultStore(tmp_path, "csv").append([row])  # parts only, as an interrupted sweep leaves
    found = ResultStore.existing(tmp_path)
    assert (found.format, found.path.name) == ("csv", "results.csv")
    table = read_results(tmp_path)
    assert table["hash"].tolist() == [row["hash"]]
    assert table["error"].tolist() == ["RuntimeError: worker lost"]


def test_csv_format_round_trips_the_same_table(tmp_path):
    spec = spec_from_toml(SMALL.replace("seeds = 2", "seeds = 1"), "small.toml")
    run_sweep(spec, tmp_path / "p", workers=0, progress=False)
    run_sweep(spec, tmp_path / "c", workers=0, progress=False, fmt="csv")
    assert (tmp_path / "c" / "results.csv").exists()
    pd.testing.assert_frame_equal(
        comparable(read_results(tmp_path / "p")),
        comparable(read_results(tmp_path / "c")),
        check_exact=False,
        rtol=1e-12,
    )


def test_a_run_row_holds_the_shape_metrics_of_the_same_run(tmp_path):
    """The row's shape columns are the run's `Metrics`, and survive the store as floats."""
    from vompc_edu.metrics import compute_metrics
    from vompc_edu.scenario import scenario_from_toml
    from vompc_edu.sim import Simulation

    task = load_spec("encounters").tasks()[0]  # three robots meet one obstacle
    row = run_task(task)
    assert row["status"] == "ok", row["error"]
    log = Simulation(scenario_from_toml(task["scenario"], "run"), task["controller"]).run()
    m = compute_metrics(log)
    assert m.encounter_samples > 0
    assert m.max_shape_error > 0.0
    for name in (
        "mean_shape_error",
        "max_shape_error",
        "encounter_samples",
        "encounter_mean_shape_error",
        "encounter_max_shape_error",
    ):
        assert row[name] == getattr(m, name), name
    # a run without an encounter stores None, read back as NaN in a float column
    quiet = dict(row, hash="0" * 64, encounter_mean_shape_error=None, encounter_samples=0)
    quiet["encounter_max_shape_error"] = None
    store = ResultStore(tmp_path, fmt="csv")
    store.append([row, quiet])
    table = store.consolidate()
    for name in ("mean_shape_error", "encounter_mean_shape_error", "encounter_max_shape_error"):
        assert table[name].dtype == "float64"
    back = table.set_index("hash")
    assert back.loc[row["hash"], "encounter_max_shape_error"] == pytest.approx(
        m.encounter_max_shape_error, rel=1e-12
    )
    assert math.isnan(back.loc["0" * 64, "encounter_max_shape_error"])
    assert back.loc["0" * 64, "encounter_samples"] == 0


# ----------------------------------------------------------------------------- encounters


def test_encounter_reaches_its_aim_point_at_arrival():
    scenario = load_scenario("paper_formation")
    vmax = 0.47
    enc = EncounterSpec(count=(3, 3), offset=(-0.5, 0.5), min_clearance=0.0)
    for seed in range(20):
        drawn = enc.place(scenario, np.random.default_rng(seed), vmax)
        assert len(drawn) == 3
        for o in drawn:
            t = o["arrival"]
            k = scenario.robot_names.index(o["target"])
            slot = scenario.slot_positions(np.array([t]))[0, k]
            at_arrival = np.add(o["position"], t * np.asarray(o["velocity"]))
            # at t_a the centre is |offset| from the slot, across the direction of travel
            miss = at_arrival - slot
            np.testing.assert_allclose(np.hypot(*miss), abs(o["offset"]), atol=1e-9)
            np.testing.assert_allclose(np.dot(miss, o["velocity"]), 0.0, atol=1e-9)
            np.testing.assert_allclose(np.hypot(*o["velocity"]), o["speed_fraction"] * vmax)
            # heading relative to the leader's direction of travel (+x here)
            h = math.radians(o["heading"])
            np.testing.assert_allclose(
                np.asarray(o["velocity"]) / np.hypot(*o["velocity"]), [math.cos(h), math.sin(h)]
            )
            assert 0.2 <= o["speed_fraction"] <= 0.8
            assert 10.0 <= t <= 25.0


def test_encounter_distance_mode_sets_arrival_from_path_length():
    scenario = load_scenario("fast_crossing")
    enc = EncounterSpec(arrival=None, distance=(2.0, 4.0), min_clearance=0.0)
    for o in enc.place(scenario, np.random.default_rng(1), 0.47):
        travelled = o["arrival"] * np.hypot(*o["velocity"])
        assert 2.0 <= travelled <= 4.0


def test_encounter_start_keeps_min_clearance_from_every_robot():
    scenario = load_scenario("paper_formation")
    enc = EncounterSpec(count=(2, 2), min_clearance=1.5, arrival=(2.0, 6.0))
    starts = np.array([r.position for r in scenario.robots])
    safety = np.array([r.safety_radius for r in scenario.robots])
    for seed in range(30):
        for o in enc.place(scenario, np.random.default_rng(seed), 0.47):
            gap = np.hypot(*(starts - o["position"]).T) - safety - o["radius"]
            assert gap.min() >= 1.5


def test_impossible_clearance_is_a_spec_error_naming_the_field():
    text = SMALL + "min_clearance = 900.0\n"
    with pytest.raises(SweepSpecError) as err:
        spec_from_toml(text, "s.toml").tasks()
    assert str(err.value).startswith("s.toml: encounters.min_clearance: seed index 0:")


def test_seed_index_gives_every_controller_the_same_encounter_and_seeds_differ():
    tasks = spec_from_toml(SMALL, "s.toml").tasks()
    by_seed = {}
    for t in tasks:
        by_seed.setdefault(t["seed_index"], set()).add(json.dumps(t["encounter"]))
    assert all(len(v) == 1 for v in by_seed.values())
    assert len({next(iter(v)) for v in by_seed.values()}) == 2
    again = spec_from_toml(SMALL, "s.toml").tasks()
    assert [t["hash"] for t in again] == [t["hash"] for t in tasks]


# --------------------------------------------------------------------------- content hash


def test_content_hash_ignores_spelling_and_grid_order_but_not_content():
    a = SMALL.replace(
        'controller = ["vompc", "orca", "mpc"]', 'controller = ["vompc", "orca"]\ntau = [5, 3]'
    )
    b = SMALL.replace(
        'controller = ["vompc", "orca", "mpc"]', 'tau = [3.0, 5.0]\ncontroller = ["orca", "vompc"]'
    )
    c = a.replace("tau = [5, 3]", "tau = [5, 3.5]")
    d = a.replace('name = "small"', 'name = "renamed"')
    hashes = [{t["hash"] for t in spec_from_toml(x, "s.toml").tasks()} for x in (a, b, c, d)]
    assert len(hashes[0]) == 8
    assert hashes[0] == hashes[1] == hashes[3]
    assert len(hashes[0] & hashes[2]) == 4  # the tau = 5 runs agree, the others differ


# ----------------------------------------------------------------------------- bad specs

BAD_SPECS = [
    ("[study]\nseeds = 2\n", "study.name"),
    (SMALL.replace("seeds = 2", "seds = 2"), "study.seds"),
    (SMALL.replace("seeds = 2", "seeds = -1"), "study.seeds"),
    (
        SMALL.replace('controller = ["vompc", "orca", "mpc"]', 'controller = ["vompc", "orcaa"]'),
        "grid.controller[1]",
    ),
    (
        SMALL.replace('controller = ["vompc", "orca", "mpc"]', "horizon = [10, 0]"),
        "grid.horizon[1]",
    ),
    (SMALL.replace('controller = ["vompc", "orca", "mpc"]', "horizon = 10"), "grid.horizon"),
    (SMALL.replace('controller = ["vompc", "orca", "mpc"]', "horizn = [10]"), "grid.horizn"),
    (SMALL.replace('controller = ["vompc", "orca", "mpc"]', "tau = [1.0, 1.0]"), "grid.tau[1]"),
    (SMALL + "\n[grid.weights]\nposition = [1.0, -2.0]\n", "grid.weights.position[1]"),
    (SMALL.replace("speed = [0.3, 0.7]", "speed = [0.7, 0.3]"), "encounters.speed"),
    (SMALL.replace("speed = [0.3, 0.7]", 'speed = "fast"'), "encounters.speed"),
    (SMALL.replace("arrival = [3.0, 6.0]", "arrival = [3.0, 9.0]"), "encounters.arrival"),
    (SMALL.replace("count = 1", "count = [2, 1]"), "encounters.count"),
    (SMALL.replace('scenario = "fast_crossing"', 'scenario = "fast_crosing"'), "base.scenario"),
    (SMALL.replace("duration = 8.0", "duration = -8.0"), "base.duration"),
    (SMALL.replace("[encounters]", "[base.mpc]\nhorizon = 2.5\n[encounters]"), "base.mpc.horizon"),
    (
        SMALL.replace("[encounters]", "[base.mpc]\navoid_obstacles = 1\n[encounters]"),
        "base.mpc.avoid_obstacles",
    ),
    (SMALL.split("[encounters]")[0], "study.seeds"),
    (SMALL + "\n[robots]\n", "robots"),
    ('"\\r" = 1\n' + SMALL, "'\\r'"),  # a key no one can see: quoted, not blank
    ('"" = 1\n' + SMALL, "''"),
    ("[study\n", None),
]


@pytest.mark.parametrize(("text", "field"), BAD_SPECS)
def test_malformed_spec_is_one_line_naming_the_field(text, field):
    with pytest.raises(SweepSpecError) as err:
        spec_from_toml(text, "bad.toml").tasks()
    message = str(err.value)
    assert "\n" not in message
    prefix = f"bad.toml: {field}: " if field else "bad.toml: invalid TOML"
    assert message.startswith(prefix), message


def test_unknown_key_suggests_the_close_match():
    with pytest.raises(SweepSpecError, match=r"grid\.horizn: unknown key, did you mean 'horizon'"):
        spec_from_toml(
            SMALL.replace('controller = ["vompc", "orca", "mpc"]', "horizn = [10]"), "s.toml"
        )


def test_uninstalled_solver_is_refused_before_any_run(tmp_path):
    text = SMALL.replace('controller = ["vompc", "orca", "mpc"]', 'solver = ["daqp", "nosuch"]')
    spec = spec_from_toml(text, "s.toml")
    with pytest.raises(SweepSpecError, match=r"^s\.toml: grid\.solver: solver 'nosuch'"):
        run_sweep(spec, tmp_path, workers=0, progress=False)
    assert not (tmp_path / "results.parquet").exists()


# ------------------------------------------------------------------------------------- CLI


def test_cli_bad_spec_exits_2_with_one_line(tmp_path, capsys):
    path = write(tmp_path, SMALL.replace("seeds = 2", "seeds = 2.5"))
    assert main(["sweep", str(path), "--workers", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith(f"vompc: error: {path}: study.seeds: ")


@pytest.mark.parametrize(
    "argv",
    [
        ["sweep", "encounters", "--scheduler", "http://x:1"],
        ["sweep", "encounters", "--scheduler", "host-without-port"],
        ["sweep", "encounters", "--workers", "-1"],
        ["sweep", "no_such_study"],
        ["report", "/nonexistent/dir"],
    ],
)
def test_cli_bad_arguments_exit_2_with_one_line(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith("vompc: error: ")


def test_cli_unreachable_scheduler_exits_2(tmp_path, capsys, monkeypatch):
    import socket

    from vompc_edu.sweep import runner

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(runner, "CONNECT_TIMEOUT", 1.0)
    argv = ["sweep", "encounters", "--scheduler", f"tcp://127.0.0.1:{port}", "--out", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("vompc: error: cannot reach the Dask scheduler")


def test_cli_sweep_in_process_then_report(tmp_path, capsys):
    path = write(tmp_path, SMALL.replace("seeds = 2", "seeds = 1"))
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--workers", "0", "--out", str(out), "--no-progress"]) == 0
    assert "3 runs: 0 already done, 3 run now in this process" in capsys.readouterr().out
    assert main(["report", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "VO-MPC" in printed
    assert "ORCA" in printed
    assert "MPC without VO" in printed
    summary = (out / "report" / "summary.md").read_text()
    assert "collision_rate_vs_speed.png" in summary
    assert (out / "report" / "collision_rate_vs_speed.png").stat().st_size > 1000
    assert main(["sweep", str(path), "--dry-run"]) == 0
    assert capsys.readouterr().out.startswith("small: 3 runs = 3 grid points x 1 seeds")


# ------------------------------------------------------------------------------- studies


def test_packaged_encounters_study_is_200_encounters_for_three_controllers():
    spec = load_spec("encounters")
    tasks = spec.tasks()
    assert len(tasks) == 600
    assert spec.seeds == 200
    assert {t["controller"] for t in tasks} == {"vompc", "orca", "mpc"}
    speeds = np.array([o["speed_fraction"] for t in tasks for o in t["encounter"]])
    assert speeds.min() >= 0.2
    assert speeds.max() <= 0.8
    # drawn uniformly: each fifth of [0.2, 0.8] holds roughly a fifth of the 200 encounters
    counts, _ = np.histogram(speeds[::3], bins=5, range=(0.2, 0.8))
    assert counts.min() > 20
    assert all(o["arrival"] < spec.base.duration for t in tasks for o in t["encounter"])
    assert len({t["hash"] for t in tasks}) == 600


def test_packaged_studies_all_load():
    from vompc_edu.sweep import list_studies

    names = [n for n, _ in list_studies()]
    assert "encounters" in names
    for name in names:
        assert load_spec(name).n_runs >= 1


# -------------------------------------------------------------------------------- report


def test_wilson_interval_against_its_closed_form():
    z = 1.959963984540054
    for n in (1, 10, 200):
        low, high = wilson_interval(0, n)
        assert low == 0.0
        assert high == pytest.approx(z * z / (n + z * z))
        low2, high2 = wilson_interval(n, n)
        assert (low2, high2) == pytest.approx((1 - high, 1.0))
        for k in range(0, n + 1, max(1, n // 7)):
            lo, hi = wilson_interval(k, n)
            assert lo <= k / n <= hi
            assert wilson_interval(n - k, n) == pytest.approx((1 - hi, 1 - lo))
    assert all(math.isnan(x) for x in wilson_interval(0, 0))
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(3, 2)


def synthetic_results(rng, n=120):
    controllers = np.array(["vompc", "orca", "mpc"])[rng.integers(0, 3, n)]
    speed = rng.uniform(0.2, 0.8, n)
    collided = rng.random(n) < np.where(controllers == "mpc", 0.9, 0.1)
    clearance = np.where(collided, -rng.uniform(0, 0.3, n), rng.uniform(0, 0.3, n))
    status = np.where(rng.random(n) < 0.05, "failed", "ok")
    met = rng.random(n) < 0.8  # runs with an encounter
    return pd.DataFrame(
        {
            "run": np.arange(n),
            "hash": [f"{i:064x}" for i in range(n)],
            "study": "synthetic",
            "controller": controllers,
            "horizon": rng.choice([10, 20], n),
            "status": status,
            "error": np.where(status == "ok", "", "RuntimeError: boom"),
            "collisions": collided.astype(int),
            "collided": collided,
            "obstacle_collisions": collided.astype(int),
            "robot_collisions": 0,
            "min_obstacle_clearance": clearance,
            "obstacle_speed_fraction": speed,
            "mean_tracking_error": rng.uniform(0, 1, n),
            "final_formation_error": rng.uniform(0, 1, n),
            "mean_shape_error": rng.uniform(0, 0.5, n),
            "encounter_samples": np.where(met, rng.integers(1, 200, n), 0),
            "encounter_max_shape_error": np.where(met, rng.uniform(0, 1.5, n), np.nan),
            "steps_with_slack": rng.integers(0, 3, n),
            "fallbacks": 0,
            "solver_used": np.where(controllers == "orca", "orca", "daqp"),
            "solve_time_median": rng.uniform(1e-4, 1e-3, n),
            "solve_time_p90": rng.uniform(1e-4, 1e-3, n),
            "solve_time_max": rng.uniform(1e-3, 1e-2, n),
        }
    )


def test_report_collision_rates_equal_a_direct_count():
    df = synthetic_results(np.random.default_rng(0))
    tables = summary_tables(df)
    ok = df[df["status"] == "ok"]
    for _, row in tables["controllers"].iterrows():
        kind = {"VO-MPC": "vompc", "ORCA": "orca", "MPC without VO": "mpc"}[row["controller"]]
        g = ok[ok["controller"] == kind]
        assert row["runs"] == len(g)
        assert row["collision_rate"] == pytest.approx(np.mean(g["collisions"] > 0))
        assert row["failed"] == np.sum((df["controller"] == kind) & (df["status"] != "ok"))
        assert row["clearance_min"] == pytest.approx(g["min_obstacle_clearance"].min())
    # per speed bin: the bins partition the finished runs
    speed = tables["speed"]
    assert speed["runs"].sum() == len(ok)
    assert speed["collided"].sum() == ok["collided"].sum()
    by_h = tables["by_horizon"]
    assert by_h["runs"].sum() == len(ok)


def test_report_shape_error_quantiles_equal_a_direct_computation():
    df = synthetic_results(np.random.default_rng(2))
    tables = summary_tables(df)
    ok = df[df["status"] == "ok"]
    kinds = {"VO-MPC": "vompc", "ORCA": "orca", "MPC without VO": "mpc"}
    for _, row in tables["controllers"].iterrows():
        g = ok[ok["controller"] == kinds[row["controller"]]]
        met = g["encounter_max_shape_error"].dropna()  # runs with an encounter only
        assert 0 < len(met) < len(g)
        assert row["shape_error_median"] == pytest.approx(np.median(g["mean_shape_error"]))
        assert row["encounter_shape_error_median"] == pytest.approx(np.median(met))
        assert row["encounter_shape_error_p90"] == pytest.approx(np.percentile(met, 90))
        assert row["runs_with_encounter"] == pytest.approx(np.mean(g["encounter_samples"] > 0))
    for _, row in tables["by_horizon"].iterrows():
        g = ok[(ok["horizon"] == row["horizon"]) & (ok["controller"] == kinds[row["controller"]])]
        for q, name in ((25, "p25"), (50, "median"), (75, "p75")):
            expected = np.percentile(g["mean_shape_error"], q)
            assert row[f"shape_error_{name}"] == pytest.approx(expected)
    assert "encounter_shape_error_median" in tables["speed"]


def test_report_of_a_table_without_shape_columns_leaves_them_blank(tmp_path):
    """A results table written before the shape error existed still reports."""
    df = synthetic_results(np.random.default_rng(3))
    df = df.drop(columns=["mean_shape_error", "encounter_max_shape_error", "encounter_samples"])
    tables = summary_tables(df)
    assert tables["controllers"]["shape_error_median"].isna().all()
    df.to_csv(tmp_path / "results.csv", index=False)
    text = make_report(tmp_path).markdown.read_text()
    assert "| shape error [m] |" in text


def test_speed_bins_cover_the_range_on_round_edges():
    edges = speed_bins(np.array([0.21, 0.5, 0.79]), 4)
    np.testing.assert_allclose(edges, [0.2, 0.35, 0.5, 0.65, 0.8])
    with pytest.raises(ValueError, match="n_bins"):
        speed_bins([0.3], 0)


def test_make_report_writes_tables_and_figures(tmp_path):
    df = synthetic_results(np.random.default_rng(1))
    df.to_csv(tmp_path / "results.csv", index=False)
    report = make_report(tmp_path)
    names = {p.name for p in report.figures}
    assert {
        "collision_rate_vs_speed.png",
        "clearance_vs_speed.png",
        "by_horizon.png",
        "solve_time_per_solver.png",
    } <= names
    text = report.markdown.read_text()
    for label in ("VO-MPC", "ORCA", "MPC without VO", "## Failed runs"):
        assert label in text
    for header in ("tracking error [m]", "shape error [m]", "encounter shape max [m]"):
        assert f"| {header} |" in text
    controllers = pd.read_csv(tmp_path / "report" / "controllers.csv")
    assert {"shape_error_median", "encounter_shape_error_median"} <= set(controllers.columns)
    by_h = pd.read_csv(tmp_path / "report" / "by_horizon.csv")
    assert {"shape_error_p25", "shape_error_median", "shape_error_p75"} <= set(by_h.columns)


def test_docs_show_the_packaged_encounters_study_verbatim():
    docs = (ROOT / "docs" / "sweeps.md").read_text()
    study = (ROOT / "vompc_edu" / "studies" / "encounters.toml").read_text()
    assert f"```toml\n{study}```" in docs
    for image in ("encounters-collision_rate_vs_speed.png", "encounters-clearance_vs_speed.png"):
        assert f"(images/{image})" in docs
        assert (ROOT / "docs" / "images" / image).is_file()


# ------------------------------------------------------------------------------ variants

VARIANTS = SMALL.replace(
    '[grid]\ncontroller = ["vompc", "orca", "mpc"]\n',
    """[grid]
encounters.speed = [[0.3, 0.5], [0.5, 0.7]]

[variants.rows_everywhere]
controller = "vompc"
vo_steps = 20

[variants.lone]
controller = "vompc"
weights.formation = 0.0

[variants.reactive]
controller = "orca"
""",
)


def test_variants_expand_into_grid_points_with_their_own_values():
    spec = spec_from_toml(VARIANTS, "v.toml")
    assert [a.key for a in spec.grid] == ["variant", "encounters.speed"]
    points = spec.grid_points()
    assert len(points) == 3 * 2
    by_name = {(p["variant"], tuple(p["encounters.speed"])): p for p in points}
    assert by_name["rows_everywhere", (0.3, 0.5)]["vo_steps"] == 20
    assert by_name["lone", (0.5, 0.7)]["weights.formation"] == 0.0
    assert by_name["reactive", (0.3, 0.5)]["controller"] == "orca"
    tasks = spec.tasks()
    assert len(tasks) == spec.n_runs == 2 * 6
    # each variant's scenario carries its settings, and a seed draws one encounter for all
    from vompc_edu.scenario import scenario_from_toml

    for t in tasks:
        sc = scenario_from_toml(t["scenario"], "t")
        want = t["values"]
        assert sc.mpc.vo_steps == want.get("vo_steps", MPCSettings().vo_steps)
        assert sc.mpc.weights.formation == want.get("weights.formation", 2.0)
        assert t["controller"] == want["controller"]
    first = [t for t in tasks if t["seed_index"] == 0 and t["values"]["encounters.speed"][0] == 0.3]
    assert len({json.dumps(t["encounter"]) for t in first}) == 1


@pytest.mark.parametrize(
    ("text", "field"),
    [
        (VARIANTS.replace("vo_steps = 20", "vo_steps = -1"), "variants.rows_everywhere.vo_steps"),
        (VARIANTS.replace("vo_steps = 20", "vo_stepz = 2"), "variants.rows_everywhere"),
        (
            VARIANTS.replace('controller = "orca"', 'controller = "orc"'),
            "variants.reactive.controller",
        ),
        (
            VARIANTS.replace("[variants.lone]", "[variants.lone]\nencounters.speed = [0.3, 0.4]"),
            "variants.lone.encounters.speed",
        ),
    ],
)
def test_a_bad_variant_is_one_line_naming_its_field(text, field):
    with pytest.raises(SweepSpecError) as err:
        spec_from_toml(text, "v.toml").tasks()
    assert f"v.toml: {field}" in str(err.value)
    assert "\n" not in str(err.value)


def test_report_compares_variants_and_pairs_them_with_orca_seed_by_seed():
    rng = np.random.default_rng(3)
    seeds = 30
    rows = []
    for variant, kind in (("a", "vompc"), ("b", "vompc"), ("ref", "orca")):
        for k in range(seeds):
            rows.append({"variant": variant, "controller": kind, "seed_index": k})
    df = synthetic_results(rng, n=len(rows)).drop(columns=["controller", "horizon"])
    df = pd.concat([df, pd.DataFrame(rows)], axis=1)
    df["status"] = "ok"
    tables = summary_tables(df)
    assert set(tables["controllers"]["controller"]) == {"a", "b", "ref"}
    paired = tables["paired"].set_index("controller")
    assert set(paired.index) == {"a", "b"}
    assert set(paired["reference"]) == {"ref"}
    for v in ("a", "b"):
        mine = df[df["variant"] == v].set_index("seed_index")["mean_tracking_error"]
        ref = df[df["variant"] == "ref"].set_index("seed_index")["mean_tracking_error"]
        assert paired.loc[v, "seeds"] == seeds
        assert paired.loc[v, "tracks_better"] == pytest.approx(float((mine < ref).mean()))
        assert paired.loc[v, "tracking_difference_median"] == pytest.approx((mine - ref).median())
    # the variants' own setting columns are not reported as varied settings
    assert not any(k.startswith("by_") for k in tables)


def test_paired_table_pairs_each_seed_within_each_grid_point():
    rng = np.random.default_rng(4)
    seeds, counts = 10, ("[1, 1]", "[2, 2]")
    rows = [
        {"variant": v, "controller": kind, "seed_index": k, "encounters.count": c}
        for v, kind in (("a", "vompc"), ("ref", "orca"))
        for c in counts
        for k in range(seeds)
    ]
    df = synthetic_results(rng, n=len(rows)).drop(columns=["controller", "horizon"])
    df = pd.concat([df, pd.DataFrame(rows)], axis=1)
    df["status"] = "ok"
    paired = summary_tables(df)["paired"].set_index("controller")
    assert paired.loc["a", "seeds"] == seeds * len(counts)
    mine = df[df["variant"] == "a"].set_index(["seed_index", "encounters.count"])
    ref = df[df["variant"] == "ref"].set_index(["seed_index", "encounters.count"])
    diff = mine["mean_tracking_error"] - ref["mean_tracking_error"]
    assert paired.loc["a", "tracks_better"] == pytest.approx(float((diff < 0).mean()))
    assert paired.loc["a", "tracking_difference_median"] == pytest.approx(diff.median())
