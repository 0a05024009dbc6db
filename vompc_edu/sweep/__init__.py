r"""Parameter sweeps and seeded Monte Carlo studies, run as tasks on Dask's distributed scheduler.

A *study* (a TOML file, format in `docs/sweeps.md`) names a base scenario and what varies:
a Cartesian grid over the controller kind, the scenario's duration, any `MPCSettings`
field or cost weight and the encounter parameters, times a number of seeds. Each seed
draws random obstacles (an *encounter*) with `numpy.random.default_rng`. One *run* is

    (base scenario with its variations and obstacles, controller kind, seed)
        -> Simulation(scenario, controller).run() -> compute_metrics(log)

flattened into one table row. A run is described by plain data (the scenario's TOML text,
the controller kind, the seed), so `run_task` can execute on any worker that has the
package installed; its content hash is the SHA-256 of the canonical JSON of that
description. Results are appended to `DIR/parts/` as runs finish and merged into
`DIR/results.parquet` (or `.csv`); a rerun skips every hash that already succeeded and
retries the failed ones.

The package's rooms: `encounters` (the random obstacles of each seed), `spec` (reading a
study into a `SweepSpec` and listing its runs), `task` (one run as plain data: its hash,
execution and row), `store` (the results table on disk) and `runner` (running the missing
runs on Dask).
"""

from vompc_edu.controllers import CONTROLLER_KINDS

from .encounters import MAX_ENCOUNTER_OBSTACLES, PLACEMENT_ATTEMPTS, EncounterSpec
from .runner import CONNECT_TIMEOUT, SweepSummary, execute_tasks, run_sweep
from .spec import (
    MAX_RUNS,
    MAX_SEEDS,
    PACKAGED_STUDIES,
    GridAxis,
    SweepSpec,
    SweepSpecError,
    list_studies,
    load_spec,
    packaged_study_path,
    spec_from_toml,
)
from .store import FORMATS, ResultStore, normalise, read_results
from .task import (
    ERROR_LENGTH,
    HASH_FORMAT,
    TIMING_COLUMNS,
    content_hash,
    failed_row,
    run_task,
    worker_info,
)

__all__ = [
    "CONNECT_TIMEOUT",
    "CONTROLLER_KINDS",
    "ERROR_LENGTH",
    "FORMATS",
    "HASH_FORMAT",
    "MAX_ENCOUNTER_OBSTACLES",
    "MAX_RUNS",
    "MAX_SEEDS",
    "PACKAGED_STUDIES",
    "PLACEMENT_ATTEMPTS",
    "TIMING_COLUMNS",
    "EncounterSpec",
    "GridAxis",
    "ResultStore",
    "SweepSpec",
    "SweepSpecError",
    "SweepSummary",
    "content_hash",
    "execute_tasks",
    "failed_row",
    "list_studies",
    "load_spec",
    "normalise",
    "packaged_study_path",
    "read_results",
    "run_sweep",
    "run_task",
    "spec_from_toml",
    "worker_info",
]
