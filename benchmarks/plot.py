"""The summary figure of a benchmark run (matplotlib, no pyplot)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["plot_results"]

COLOURS = {
    "library": "#1f77b4",
    "converged": "#9467bd",
    "peer": "#d62728",
    "floor": "#2ca02c",
    "split": "#7f7f7f",
}


def _finite(values):
    return [v if v is not None and math.isfinite(v) else np.nan for v in values]


def plot_results(results: dict, path: str) -> None:
    """Write a 2 x 2 figure: step paths, horizon, obstacles, robots (panels present only)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullFormatter

    fig = Figure(figsize=(13, 9.5), layout="constrained")
    canvas = FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2)
    ax = axes[0, 0]
    step = results.get("step")
    if step:
        rows = [(n, r) for n, r in step["paths"].items() if r["group"] != "split"]
        rows.sort(key=lambda kv: kv[1]["cpu_median"] if kv[1]["cpu_median"] else 1e9)
        names = [n for n, _ in rows]
        y = np.arange(len(rows))
        wall = _finite([1e3 * r["median"] for _, r in rows])
        cpu = _finite([1e3 * r["cpu_median"] for _, r in rows])
        colours = [COLOURS[r["group"]] for _, r in rows]
        ax.barh(y + 0.2, cpu, height=0.4, color=colours, label="CPU median")
        ax.barh(y - 0.2, wall, height=0.4, color=colours, alpha=0.45, label="wall median")
        for yi, (_, r) in zip(y, rows, strict=True):
            if not r["agrees"]:
                ax.text(
                    max(_finite([1e3 * r["median"]])[0], 1e-3) * 1.1,
                    yi,
                    "misses ref.",
                    va="center",
                    fontsize=7,
                    color="black",
                )
        ax.set_yticks(y, names, fontsize=7)
        ax.invert_yaxis()
        ax.set_xscale("log")
        ax.set_xlabel("one robot's control step [ms] (log)")
        ax.set_title("Scenario 2, ASR, N = 20, 4 sources: library (blue), peers (red), floor")
        ax.legend(fontsize=7, loc="upper right")
    else:
        ax.set_visible(False)
    scaling = results.get("scaling")
    ax = axes[0, 1]
    if scaling:
        hz = {int(k): v for k, v in scaling["horizon"].items()}
        Ns = sorted(int(k) for k in hz)
        names = sorted({n for per in hz.values() for n in per})
        for name in names:
            t = [1e3 * hz[N][name]["cpu_median"] if name in hz[N] else np.nan for N in Ns]
            ax.plot(Ns, t, "o-", label=name)
        ref = next(iter(hz[Ns[0]].values()))["cpu_median"] * 1e3
        ax.plot(Ns, [ref * N / Ns[0] for N in Ns], "k--", lw=0.8, label="linear in N")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xticks(Ns, [str(N) for N in Ns])
        ax.set_xlabel("horizon N")
        ax.set_ylabel("CPU per robot-step [ms]")
        ax.set_title("Horizon (scenario 2)")
        ax.legend(fontsize=7)
        ax = axes[1, 0]
        ob = {int(k): v for k, v in scaling["obstacles"].items()}
        Ms = sorted(int(k) for k in ob)
        names = sorted({n for per in ob.values() for n in per})
        for name in names:
            t = [1e3 * ob[M][name]["cpu_median"] if name in ob[M] else np.nan for M in Ms]
            ax.plot(Ms, t, "o-", label=name)
        ax.set_xscale("symlog", linthresh=2)
        ax.set_yscale("log")
        ax.set_xticks(Ms, [str(M) for M in Ms])
        ax.set_xlabel("obstacles (one robot, N = 20)")
        ax.set_ylabel("CPU per robot-step [ms]")
        ax.set_title("Obstacles (random, seed 0)")
        ax.legend(fontsize=7)
        ax = axes[1, 1]
        rb = {int(k): v for k, v in scaling["robots"].items()}
        ns = sorted(int(k) for k in rb)
        names = sorted({n for per in rb.values() for n in per})
        for name in names:
            t = [1e3 * rb[n][name]["cpu_median"] if name in rb[n] else np.nan for n in ns]
            ax.plot(ns, t, "o-", label=name)
        first = next(iter(rb[ns[0]].values()))["cpu_median"] * 1e3
        ax.plot(ns, [first * n / ns[0] for n in ns], "k--", lw=0.8, label="linear in robots")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xticks(ns, [str(n) for n in ns])
        ax.set_xlabel("robots")
        ax.set_ylabel("CPU per team step [ms]")
        ax.set_title("Whole team step (make_step of every robot + integration)")
        ax.legend(fontsize=7)
    else:
        axes[0, 1].set_visible(False)
        axes[1, 0].set_visible(False)
        axes[1, 1].set_visible(False)
    for ax in axes.flat:
        ax.xaxis.set_minor_formatter(NullFormatter())
    canvas.print_png(path)
