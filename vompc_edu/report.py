r"""Summary tables and figures of a sweep's results table (`vompc report DIR`).

Rates are over the runs that finished (`status == "ok"`); a run *collided* when any
robot-obstacle or robot-robot pair came closer than the sum of their body radii
(`vompc_edu.metrics`). Each rate $\hat p = k / n$ comes with its 95 % Wilson score interval
$$\frac{\hat p + \frac{z^2}{2n} \pm z \sqrt{\frac{\hat p (1 - \hat p)}{n} + \frac{z^2}{4n^2}}}
{1 + \frac{z^2}{n}}, \qquad z = 1.96,$$
which stays inside $[0, 1]$ and is not degenerate at $k = 0$ or $k = n$, where a study of
a good controller often ends up.

Written into `DIR/report/`: `summary.md` (every table, with the figures linked), one CSV per
table, and PNG figures (matplotlib `Figure` objects, no pyplot state).
"""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from vompc_edu import checks

__all__ = [
    "CONTROLLER_LABELS",
    "Report",
    "make_report",
    "markdown_table",
    "speed_bins",
    "summary_tables",
    "wilson_interval",
]

CONTROLLER_LABELS = {
    "vompc": "VO-MPC",
    "orca": "ORCA",
    "mpc": "MPC without VO",
    "orca_formation": "ORCA with formation coupling",
}
"""Names of the controller kinds in tables and legends."""

_COLOURS = {"vompc": "tab:blue", "orca": "tab:orange", "mpc": "tab:red"}
_MARKERS = {"vompc": "o", "orca": "s", "mpc": "^"}
_DODGE = 0.008
"""Horizontal shift between controllers in the speed plots [fraction of top speed], so
equal values (two controllers without a collision) stay visible side by side."""
_Z95 = 1.959963984540054
"""Two-sided 95 % quantile of the standard normal distribution."""

_NUMERIC_AXES_EXCLUDED = {"controller", "seed", "seed_index", "run"}


def wilson_interval(successes: int, n: int, z: float = _Z95) -> tuple[float, float]:
    """95 % Wilson score interval `(low, high)` of a proportion `successes / n` (module doc).

    `n = 0` gives `(nan, nan)`: there is no information.
    """
    n = checks.integer(n, "n", minimum=0)
    k = checks.integer(successes, "successes", checks.Bound(0, n))
    z = checks.number(z, "z", positive=True)
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    denominator = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denominator
    # at k = 0 (k = n) the low (high) end is exactly 0 (1); avoid the rounding residue
    low = 0.0 if k == 0 else max(0.0, centre - half)
    high = 1.0 if k == n else min(1.0, centre + half)
    return (low, high)


def _variants_as_controllers(df):
    """With `[variants]`, each variant is reported where a controller would be.

    The variant names take the `controller` column (the controller kind moves to
    `controller_kind`), so every per-controller table and figure compares the variants.
    """
    if "variant" not in df or not df["variant"].notna().any() or "controller_kind" in df:
        return df
    return df.assign(controller_kind=df["controller"], controller=df["variant"].astype(str))


def _variant_field(df, col: str) -> bool:
    """Whether `col` is set by the variants: it varies between them but not within one."""
    if "variant" not in df or "controller_kind" not in df:
        return False
    return bool(df.groupby("variant")[col].nunique(dropna=False).max() <= 1)


def _controllers(df) -> list[str]:
    present = [str(c) for c in df["controller"].dropna().unique()]
    known = [c for c in CONTROLLER_LABELS if c in present]
    return known + sorted(c for c in present if c not in CONTROLLER_LABELS)


def _label(controller: str) -> str:
    return CONTROLLER_LABELS.get(controller, controller)


def _rate_columns(group) -> dict[str, Any]:
    n = len(group)
    k = int(group["collided"].astype(bool).sum()) if n else 0
    low, high = wilson_interval(k, n)
    return {
        "runs": n,
        "collided": k,
        "collision_rate": k / n if n else math.nan,
        "rate_low": low,
        "rate_high": high,
    }


def _quantile(values, q: float) -> float:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.quantile(v, q)) if v.size else math.nan


def _column(group, name: str):
    """A column of `group`, or NaN for every row of a table written before it existed."""
    return group[name] if name in group else np.full(len(group), math.nan)


def _shape_columns(group, *, spread: bool = False) -> dict[str, float]:
    """Quantiles over runs of the shape error, of its mean and its encounter maximum.

    The encounter maximum is the largest shape error during a run's encounters; runs
    without one are left out of its quantiles.
    """
    whole = _column(group, "mean_shape_error")
    met = _column(group, "encounter_max_shape_error")
    out = {"shape_error_median": _quantile(whole, 0.5)}
    if spread:
        out["shape_error_p25"] = _quantile(whole, 0.25)
        out["shape_error_p75"] = _quantile(whole, 0.75)
    out["encounter_shape_error_median"] = _quantile(met, 0.5)
    out["encounter_shape_error_p90"] = _quantile(met, 0.9)
    return out


def speed_bins(fractions: ArrayLike, n_bins: int) -> np.ndarray:
    """`n_bins` equal-width bin edges over the obstacle speed fractions.

    The range is widened to multiples of 0.05, so a study drawn from [0.2, 0.8] gets edges
    at round numbers.
    """
    n_bins = checks.integer(n_bins, "n_bins", minimum=1)
    f = np.asarray(fractions, dtype=float)
    f = f[np.isfinite(f)]
    if f.size == 0:
        return np.zeros(0)
    lo = math.floor(f.min() / 0.05 + 1e-9) * 0.05
    hi = math.ceil(f.max() / 0.05 - 1e-9) * 0.05
    if hi <= lo:
        hi = lo + 0.05
    return np.linspace(lo, hi, int(n_bins) + 1)


def _bin_labels(edges: np.ndarray) -> list[str]:
    return [f"{a:.2f}-{b:.2f}" for a, b in itertools.pairwise(edges)]


def _numeric_axes(df) -> list[str]:
    """Varied numeric settings: grid columns with more than one value."""
    from vompc_edu.settings import MPCSettings

    candidates = {f.name for f in MPCSettings.__dataclass_fields__.values()} | {"duration"}
    out = []
    for col in df.columns:
        if col in _NUMERIC_AXES_EXCLUDED:
            continue
        if not (col in candidates or col.startswith("weights.")) or _variant_field(df, col):
            continue
        values = df[col].dropna()
        if values.nunique() < 2:
            continue
        try:
            values.astype(float)
        except (TypeError, ValueError):
            continue
        out.append(col)
    return out


def _categorical_axes(df) -> list[str]:
    """Varied non-numeric settings (solver, backend, ...) other than the controller."""
    from vompc_edu.settings import MPCSettings

    candidates = {f.name for f in MPCSettings.__dataclass_fields__.values()}
    out = []
    for col in df.columns:
        if col not in candidates or col in _numeric_axes(df) or _variant_field(df, col):
            continue
        if df[col].dropna().astype(str).nunique() >= 2:
            out.append(col)
    return out


def summary_tables(df) -> dict[str, Any]:
    """All summary tables of a results table, by name (pandas DataFrames).

    * `controllers`: per controller, runs, failures, collision rate with its Wilson
      interval, obstacle and robot collision rates, minimum clearance quantiles, tracking
      and formation error, shape error (`vompc_edu.metrics.shape_error`: the median over
      runs of its mean over the run, and the median and 90th percentile over runs with an
      encounter of its largest value during encounters), the share of runs with an
      encounter, with slack or with a fallback, solve time;
    * `speed`: collision rate, clearance and shape error per obstacle-speed bin and
      controller (when the study draws encounters);
    * `by_KEY`: per value of every varied setting (horizon, `tau`, weights, solver, ...),
      with the tracking and shape errors' medians and interquartile ranges;
    * `solvers`: solve-time statistics per solver actually used;
    * `failures`: failed runs per error message.
    """
    import pandas as pd

    if "status" not in df or "controller" not in df:
        raise ValueError("the results table needs 'status' and 'controller' columns")
    df = _variants_as_controllers(df)
    tables: dict[str, Any] = {}
    ok = df[df["status"] == "ok"]
    controllers = _controllers(df)

    rows = []
    for c in controllers:
        all_c = df[df["controller"] == c]
        g = ok[ok["controller"] == c]
        row = {"controller": _label(c), "failed": int((all_c["status"] != "ok").sum())}
        row.update(_rate_columns(g))
        n = max(len(g), 1)
        row.update(
            {
                "obstacle_collision_rate": float((g["obstacle_collisions"] > 0).sum()) / n,
                "robot_collision_rate": float((g["robot_collisions"] > 0).sum()) / n,
                "clearance_min": _quantile(g["min_obstacle_clearance"], 0.0),
                "clearance_p05": _quantile(g["min_obstacle_clearance"], 0.05),
                "clearance_median": _quantile(g["min_obstacle_clearance"], 0.5),
                "tracking_error_median": _quantile(g["mean_tracking_error"], 0.5),
                "formation_error_median": _quantile(g["final_formation_error"], 0.5),
                **_shape_columns(g),
                "runs_with_encounter": float((_column(g, "encounter_samples") > 0).sum()) / n,
                "runs_with_slack": float((g["steps_with_slack"] > 0).sum()) / n,
                "runs_with_fallback": float((g["fallbacks"] > 0).sum()) / n,
                "solve_time_median_ms": 1e3 * _quantile(g["solve_time_median"], 0.5),
            }
        )
        rows.append(row)
    tables["controllers"] = pd.DataFrame(rows)

    if "obstacle_speed_fraction" in ok and ok["obstacle_speed_fraction"].notna().any():
        # about 50 runs per bin and controller, between 1 and 8 bins
        per_controller = len(ok) / max(1, len(controllers))
        n_bins = int(np.clip(round(per_controller / 50), 1, 8))
        edges = speed_bins(ok["obstacle_speed_fraction"], n_bins)
        labels = _bin_labels(edges)
        binned = ok.assign(
            speed_bin=pd.cut(
                ok["obstacle_speed_fraction"].astype(float),
                edges.tolist(),  # the edges as a sequence of floats, as pandas-stubs declare
                labels=labels,
                include_lowest=True,
            )
        )
        rows = []
        for label, (a, b) in zip(labels, itertools.pairwise(edges), strict=True):
            for c in controllers:
                g = binned[(binned["speed_bin"] == label) & (binned["controller"] == c)]
                row = {"speed_bin": label, "speed_mid": (a + b) / 2, "controller": _label(c)}
                row.update(_rate_columns(g))
                row["clearance_median"] = _quantile(g["min_obstacle_clearance"], 0.5)
                row["clearance_p05"] = _quantile(g["min_obstacle_clearance"], 0.05)
                row.update(_shape_columns(g))
                rows.append(row)
        tables["speed"] = pd.DataFrame(rows)

    for key in [*_numeric_axes(ok), *_categorical_axes(ok)]:
        rows = []
        for value in sorted(ok[key].dropna().unique(), key=_sort_key):
            for c in controllers:
                g = ok[(ok[key] == value) & (ok["controller"] == c)]
                if not len(g):
                    continue
                row = {key: value, "controller": _label(c)}
                row.update(_rate_columns(g))
                row.update(
                    {
                        "clearance_median": _quantile(g["min_obstacle_clearance"], 0.5),
                        "tracking_error_median": _quantile(g["mean_tracking_error"], 0.5),
                        "tracking_error_p25": _quantile(g["mean_tracking_error"], 0.25),
                        "tracking_error_p75": _quantile(g["mean_tracking_error"], 0.75),
                        **_shape_columns(g, spread=True),
                        "solve_time_median_ms": 1e3 * _quantile(g["solve_time_median"], 0.5),
                    }
                )
                rows.append(row)
        tables[f"by_{key}"] = pd.DataFrame(rows)

    if "controller_kind" in df and "seed_index" in ok and ok["seed_index"].notna().any():
        tables["paired"] = _paired_table(ok, controllers)

    rows = []
    if "solver_used" in ok:
        for (solver, c), g in ok.groupby(["solver_used", "controller"], sort=True):
            rows.append(
                {
                    "solver": solver or "(none)",
                    "controller": _label(str(c)),
                    "runs": len(g),
                    "median_ms": 1e3 * _quantile(g["solve_time_median"], 0.5),
                    "p90_ms": 1e3 * _quantile(g["solve_time_p90"], 0.5),
                    "max_ms": 1e3 * _quantile(g["solve_time_max"], 1.0),
                    "runs_with_fallback": float((g["fallbacks"] > 0).mean()),
                }
            )
    tables["solvers"] = pd.DataFrame(rows)

    failed = df[df["status"] != "ok"]
    if len(failed):
        counts = failed.groupby(["controller", "error"]).size().reset_index(name="runs")
        counts["controller"] = counts["controller"].map(lambda c: _label(str(c)))
        tables["failures"] = counts.sort_values("runs", ascending=False).head(20)
    return tables


def _paired_table(ok, variants: list[str]):
    """Each variant against the reference on the same encounters (common random numbers).

    The reference is the first variant run by ORCA, else the first variant. An encounter is a
    seed together with the grid point's other axes (`encounters.count`, ...). Per variant:
    the encounters both finished, the share of them in which the variant's mean tracking error is
    lower than the reference's, the median of the per-seed difference [m], and the seeds in
    which only the variant or only the reference collided.
    """
    import pandas as pd

    kinds = ok.groupby("controller")["controller_kind"].first()
    orca = [v for v in variants if kinds.get(v) == "orca"]
    reference = orca[0] if orca else variants[0]
    # one encounter: its seed and the grid point apart from the variant's own settings
    axes = [
        c
        for c in ok.columns
        if (c.startswith(("encounters.", "weights.")) or c == "duration")
        and not _variant_field(ok, c)
    ]
    keys = ["seed_index", *axes]

    def by_encounter(frame):
        index = frame[keys].astype(str).agg("|".join, axis=1)
        return frame.set_index(index)

    ref = by_encounter(ok[ok["controller"] == reference])
    rows = []
    for v in variants:
        if v == reference:
            continue
        g = by_encounter(ok[ok["controller"] == v])
        common = g.index.intersection(ref.index)
        if not len(common):
            continue
        diff = g.loc[common, "mean_tracking_error"] - ref.loc[common, "mean_tracking_error"]
        mine = g.loc[common, "collided"].astype(bool)
        theirs = ref.loc[common, "collided"].astype(bool)
        rows.append(
            {
                "controller": _label(v),
                "reference": _label(reference),
                "seeds": len(common),  # encounters compared
                "tracks_better": float((diff < 0).mean()),
                "tracking_difference_median": float(diff.median()),
                "only_it_collided": int((mine & ~theirs).sum()),
                "only_reference_collided": int((~mine & theirs).sum()),
            }
        )
    return pd.DataFrame(rows)


def _sort_key(value: Any) -> tuple[int, Any]:
    try:
        return (0, float(value))
    except (TypeError, ValueError):
        return (1, str(value))


# ---------------------------------------------------------------------------------------------
# markdown


def _format(value: Any) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(value):
            return "-"
        if value != 0 and abs(float(value)) < 1e-3:
            return f"{value:.2e}"
        return f"{value:.3f}"
    return str(value).replace("|", "\\|")


def markdown_table(df, columns: dict[str, str] | None = None) -> str:
    """A pipe table of `df`; `columns` maps column names to headers (and selects them)."""
    cols = list(columns) if columns else list(df.columns)
    headers = [columns[c] if columns else c for c in cols]
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join(["---"] * len(cols)) + "|"]
    for _, row in df.iterrows():
        lines.append("| " + " | ".join(_format(row[c]) for c in cols) + " |")
    return "\n".join(lines)


_CONTROLLER_COLUMNS = {
    "controller": "controller",
    "runs": "runs",
    "failed": "failed",
    "collision_rate": "collision rate",
    "rate_low": "95 % low",
    "rate_high": "95 % high",
    "obstacle_collision_rate": "obstacle",
    "robot_collision_rate": "robot-robot",
    "clearance_min": "clearance min [m]",
    "clearance_p05": "p5 [m]",
    "clearance_median": "median [m]",
    "tracking_error_median": "tracking error [m]",
    "shape_error_median": "shape error [m]",
    "encounter_shape_error_median": "encounter shape max [m]",
    "runs_with_slack": "runs with slack",
    "runs_with_fallback": "runs with fallback",
    "solve_time_median_ms": "solve [ms]",
}


def _pivot_speed(table):
    rate = table.pivot(index="speed_bin", columns="controller", values="collision_rate")
    clear = table.pivot(index="speed_bin", columns="controller", values="clearance_median")
    runs = table.groupby("speed_bin", sort=False)["runs"].max()
    order = list(dict.fromkeys(table["speed_bin"]))
    controllers = list(dict.fromkeys(table["controller"]))
    out = rate.reindex(order)[controllers].add_suffix(" collisions")
    for c in controllers:
        out[f"{c} clearance [m]"] = clear.reindex(order)[c]
    out.insert(0, "runs per controller", runs.reindex(order).astype(int))
    return out.reset_index().rename(columns={"speed_bin": "speed / top speed"})


# ---------------------------------------------------------------------------------------------
# figures


def _figure(ncols: int = 1, width: float = 6.0, height: float = 4.0):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * ncols, height), layout="constrained")
    axes = [fig.add_subplot(1, ncols, k + 1) for k in range(ncols)]
    return fig, axes


def plot_collision_rate(speed_table, controllers: list[str]):
    """Collision rate against obstacle speed, one line per controller, Wilson bars."""
    fig, (ax,) = _figure()
    for k, c in enumerate(controllers):
        shift = (k - (len(controllers) - 1) / 2) * _DODGE
        g = speed_table[speed_table["controller"] == _label(c)]
        g = g[g["runs"] > 0]
        rate = g["collision_rate"].to_numpy(float)
        low, high = g["rate_low"].to_numpy(float), g["rate_high"].to_numpy(float)
        # the interval holds the rate; clip the rounding at k = 0 and k = n
        err = np.clip(np.vstack([rate - low, high - rate]), 0.0, None)
        ax.errorbar(
            g["speed_mid"] + shift,
            rate,
            yerr=err,
            marker=_MARKERS.get(c, "o"),
            capsize=3,
            label=_label(c),
            color=_COLOURS.get(c),
        )
    ax.set_xlabel("obstacle speed / robot top speed")
    ax.set_ylabel("collision rate (runs with a collision)")
    ax.set_ylim(-0.03, 1.03)
    ax.grid(alpha=0.3)
    fig.legend(loc="outside lower center", ncols=len(controllers))
    ax.set_title("Collision rate against obstacle speed (95 % Wilson intervals)")
    return fig


def plot_clearance(ok, speed_table, controllers: list[str]):
    """Minimum obstacle clearance of every run against its obstacle speed, with bin medians."""
    fig, (ax,) = _figure()
    for k, c in enumerate(controllers):
        shift = (k - (len(controllers) - 1) / 2) * _DODGE
        g = ok[ok["controller"] == c]
        colour = _COLOURS.get(c)
        ax.scatter(
            g["obstacle_speed_fraction"],
            g["min_obstacle_clearance"],
            s=8,
            alpha=0.35,
            color=colour,
        )
        m = speed_table[speed_table["controller"] == _label(c)]
        ax.plot(
            m["speed_mid"] + shift,
            m["clearance_median"],
            marker=_MARKERS.get(c, "o"),
            markeredgecolor="k",
            label=_label(c),
            color=colour,
        )
    ax.axhline(0.0, color="k", lw=1, ls="--")
    ax.text(ax.get_xlim()[0], 0.0, " collision below", va="bottom", fontsize=8)
    ax.set_xlabel("obstacle speed / robot top speed")
    ax.set_ylabel("minimum obstacle clearance [m]")
    ax.grid(alpha=0.3)
    fig.legend(title="bin median", loc="outside lower center", ncols=len(controllers))
    ax.set_title("Clearance left to the obstacle (per run; lines: bin medians)")
    return fig


def plot_by_setting(table, key: str, controllers: list[str]):
    """Tracking and shape error (medians, interquartile bands), clearance against a setting."""
    fig, (ax1, ax2, ax3) = _figure(3, width=4.5)
    for c in controllers:
        g = table[table["controller"] == _label(c)]
        if not len(g):
            continue
        x = g[key].astype(float)
        colour = _COLOURS.get(c)
        for ax, name in ((ax1, "tracking_error"), (ax2, "shape_error")):
            ax.plot(x, g[f"{name}_median"], marker="o", label=_label(c), color=colour)
            ax.fill_between(x, g[f"{name}_p25"], g[f"{name}_p75"], alpha=0.2, color=colour)
        ax3.plot(x, g["clearance_median"], marker="o", label=_label(c), color=colour)
    ax1.set_ylabel("mean tracking error [m] (median, IQR)")
    ax2.set_ylabel("mean shape error [m] (median, IQR)")
    ax3.set_ylabel("minimum obstacle clearance [m] (median)")
    for ax in (ax1, ax2, ax3):
        ax.set_xlabel(key)
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(f"Tracking error, shape error and clearance against {key}")
    return fig


def plot_solve_times(ok):
    """Per-run median solve time for each solver used (and controller), log scale."""
    fig, (ax,) = _figure(width=7.0)
    groups, labels = [], []
    for (solver, c), g in ok.groupby(["solver_used", "controller"], sort=True):
        values = 1e3 * g["solve_time_median"].to_numpy(float)
        values = values[np.isfinite(values) & (values > 0)]
        if values.size:
            groups.append(values)
            labels.append(f"{solver or '(none)'}\n{_label(str(c))}")
    if groups:
        ax.boxplot(groups, tick_labels=labels, showfliers=True)
        ax.set_yscale("log")
    ax.set_ylabel("median solve time per robot-step [ms]")
    ax.grid(alpha=0.3, axis="y")
    ax.set_title("Solve time per solver")
    return fig


# ---------------------------------------------------------------------------------------------
# the report


@dataclass
class Report:
    """What `make_report` wrote."""

    directory: Path
    markdown: Path
    tables: dict[str, Any] = field(default_factory=dict)
    figures: list[Path] = field(default_factory=list)


def _study_meta(directory: Path) -> dict[str, Any]:
    import json

    try:
        return json.loads((directory / "sweep.json").read_text("utf-8"))
    except (OSError, ValueError):
        return {}


def make_report(
    directory: str | os.PathLike[str],
    out: str | os.PathLike[str] | None = None,
    *,
    dpi: int = 110,
    image_prefix: str = "",
) -> Report:
    """Write the tables and figures of the sweep in `directory` into `out` (`DIR/report`).

    Parameters
    ----------
    directory
        A sweep's output directory (with `results.parquet` or `results.csv`).
    out
        Where to write; `directory/report` by default.
    dpi
        Resolution of the PNG figures.
    image_prefix
        Prefix of the figures' file names (for copies into the docs).

    Raises
    ------
    FileNotFoundError
        When `directory` holds no results.
    ValueError
        When the table holds no run.
    """
    from vompc_edu.sweep import read_results

    directory = Path(directory)
    df = read_results(directory)
    if not len(df):
        raise ValueError(f"{directory}: the results table holds no run")
    df = _variants_as_controllers(df)
    out_dir = Path(out) if out is not None else directory / "report"
    out_dir.mkdir(parents=True, exist_ok=True)
    tables = summary_tables(df)
    ok = df[df["status"] == "ok"]
    controllers = _controllers(df)
    report = Report(out_dir, out_dir / "summary.md", tables)

    for name, table in tables.items():
        table.to_csv(out_dir / f"{name}.csv", index=False)

    def save(fig, name: str) -> str:
        path = out_dir / f"{image_prefix}{name}.png"
        fig.savefig(path, dpi=dpi)
        report.figures.append(path)
        return path.name

    meta = _study_meta(directory)
    study = meta.get("study") or (str(df["study"].iloc[0]) if "study" in df else directory.name)
    lines = [f"# Study `{study}`", ""]
    if meta.get("description"):
        lines += [str(meta["description"]), ""]
    n_ok, n_all = len(ok), len(df)
    lines += [f"{n_all} runs, {n_ok} finished, {n_all - n_ok} failed.", ""]
    history = [h for h in meta.get("history") or [] if h.get("ran")]
    if history:
        wall = sum(float(h.get("wall_time", 0.0)) for h in history)
        runs = sum(int(h.get("ran", 0)) for h in history)

        def where(h: dict) -> str:
            scheduler = h.get("scheduler", "?")
            if scheduler == "in-process":
                return f"in one process on host {h.get('host', '?')}"
            kind = "a local cluster" if scheduler == "local" else f"the cluster at {scheduler}"
            return f"on {h.get('workers', '?')} workers of {kind}, host {h.get('host', '?')}"

        if len(history) == 1:
            lines += [f"Wall time: {wall:.1f} s for {runs} runs {where(history[0])}.", ""]
        else:
            parts = "; ".join(
                f"{h.get('ran')} runs in {float(h.get('wall_time', 0.0)):.1f} s {where(h)}"
                for h in history
            )
            lines += [f"Wall time: {wall:.1f} s for {runs} runs ({parts}).", ""]
    lines += [
        "## Per controller",
        "",
        "Collision rate: share of runs in which any pair came closer than the sum of body "
        "radii, with its 95 % Wilson interval; clearance: smallest distance to an obstacle "
        "minus the two body radii, over the run; tracking error: median over runs of the "
        "robots' mean distance from their slots; shape error: median over runs of the mean "
        "distance of the robots from the formation placed where it fits them best "
        "(translation invariant); encounter shape max: median over runs with an encounter "
        "(a robot within the VO horizon or 1 m of an obstacle) of the largest shape error "
        "during encounters.",
        "",
        markdown_table(tables["controllers"], _CONTROLLER_COLUMNS),
        "",
    ]
    if "paired" in tables and len(tables["paired"]):
        lines += [
            "## Paired with the reference",
            "",
            "The same encounters (seed by seed) against the reference: the share of seeds in "
            "which the variant's mean tracking error is lower, the median per-seed difference "
            "(negative: the variant tracks better), and the seeds in which only one of the two "
            "collided.",
            "",
            markdown_table(
                tables["paired"],
                {
                    "controller": "variant",
                    "reference": "reference",
                    "seeds": "seeds",
                    "tracks_better": "tracks better",
                    "tracking_difference_median": "median difference [m]",
                    "only_it_collided": "only it collided",
                    "only_reference_collided": "only the reference collided",
                },
            ),
            "",
        ]
    if "speed" in tables:
        lines += [
            "## Against obstacle speed",
            "",
            "Obstacle speed as a fraction of the robot model's top speed; cells: collision "
            "rate and median minimum clearance [m].",
            "",
            markdown_table(_pivot_speed(tables["speed"])),
            "",
        ]
        name = save(plot_collision_rate(tables["speed"], controllers), "collision_rate_vs_speed")
        lines += [f"![collision rate against obstacle speed]({name})", ""]
        name = save(plot_clearance(ok, tables["speed"], controllers), "clearance_vs_speed")
        lines += [f"![clearance against obstacle speed]({name})", ""]
    for key in [k[3:] for k in tables if k.startswith("by_")]:
        table = tables[f"by_{key}"]
        lines += [
            f"## Against `{key}`",
            "",
            markdown_table(
                table,
                {
                    key: key,
                    "controller": "controller",
                    "runs": "runs",
                    "collision_rate": "collision rate",
                    "clearance_median": "clearance [m]",
                    "tracking_error_median": "tracking error [m]",
                    "shape_error_median": "shape error [m]",
                    "encounter_shape_error_median": "encounter shape max [m]",
                    "solve_time_median_ms": "solve [ms]",
                },
            ),
            "",
        ]
        if key in _numeric_axes(ok):
            safe = key.replace(".", "_")
            name = save(plot_by_setting(table, key, controllers), f"by_{safe}")
            lines += [f"![tracking error against {key}]({name})", ""]
    if len(tables["solvers"]):
        lines += [
            "## Solve time per solver",
            "",
            "Per run, the median, 90th percentile and largest solve time of one robot-step; "
            "cells: the median over runs (max: the largest over runs).",
            "",
            markdown_table(
                tables["solvers"],
                {
                    "solver": "solver",
                    "controller": "controller",
                    "runs": "runs",
                    "median_ms": "median [ms]",
                    "p90_ms": "p90 [ms]",
                    "max_ms": "max [ms]",
                    "runs_with_fallback": "runs with fallback",
                },
            ),
            "",
        ]
        name = save(plot_solve_times(ok), "solve_time_per_solver")
        lines += [f"![solve time per solver]({name})", ""]
    if "failures" in tables:
        lines += ["## Failed runs", "", markdown_table(tables["failures"]), ""]
    report.markdown.write_text("\n".join(lines), encoding="utf-8")
    return report
