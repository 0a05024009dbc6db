"""The machine and software a benchmark ran on, and the BLAS thread pinning.

Import this module before numpy: `pin_threads()` sets the BLAS/OpenMP thread counts to one
(unless the environment already sets them). On a loaded two-core machine a 300 x 300
matrix product took 16 times longer with two OpenBLAS threads than with one, and each
robot's controller is a single-threaded loop anyway.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

__all__ = ["THREAD_VARIABLES", "describe", "machine_info", "pin_threads"]

THREAD_VARIABLES = (
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "BLIS_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
)

PACKAGES = (
    "vompc-edu",
    "numpy",
    "scipy",
    "cvxpy",
    "daqp",
    "piqp",
    "osqp",
    "clarabel",
    "qpsolvers",
    "casadi",
    "do-mpc",
)


def pin_threads(n: int = 1) -> dict[str, str]:
    """Set every BLAS/OpenMP thread variable not already set to `n`; return their values.

    Only before numpy is imported, when it can take effect: a process that imported numpy
    already (a test run, say) keeps its environment unchanged.
    """
    if "numpy" not in sys.modules:
        for name in THREAD_VARIABLES:
            os.environ.setdefault(name, str(n))
    return {name: os.environ.get(name, "") for name in THREAD_VARIABLES}


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _load() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "unknown"


def _git_commit() -> str:
    root = Path(__file__).resolve().parents[1]
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def machine_info() -> dict:
    """CPU model, logical cores, load average, Python and package versions, git commit."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "load_average": _load(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "packages": versions,
        "threads": {name: os.environ.get(name, "") for name in THREAD_VARIABLES},
        "commit": _git_commit(),
    }


def describe(info: dict) -> str:
    """Two lines naming the machine and the software."""
    pk = info["packages"]
    soft = ", ".join(f"{k} {v}" for k, v in pk.items() if v != "not installed")
    return (
        f"machine: {info['cpu']}, {info['cores']} logical cores, load {info['load_average']}, "
        f"BLAS threads {info['threads'].get('OPENBLAS_NUM_THREADS', '?')}\n"
        f"software: Python {info['python']}, {soft}; commit {info['commit']}"
    )
