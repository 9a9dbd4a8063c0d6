"""Distributions of a run: ``improvement.png`` and ``time.png``."""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from geotrack.experiments.montecarlo.spec import PAPER


def paper_line_label() -> str:
    """The legend of the improvement histogram's reference line: Kim & Kim's published change
    of the mean cost, which is neither a mean of the per-scenario changes drawn nor the
    ``paper`` method's result here.

    >>> paper_line_label()
    'Kim & Kim (published): -3.68 % change of the mean cost'
    """
    return f"Kim & Kim (published): {float(PAPER['cost_change_pct']):.2f} % change of the mean cost"


#: A histogram: file name, column, axis label, logarithmic axis.
Histogram = tuple[str, str, str, bool]


def plot_results(table: pd.DataFrame) -> dict[str, Figure]:
    """Histograms of the per-scenario cost change and of the planning time per group.

    The time axis is logarithmic (the methods differ by orders of magnitude). The cost
    histogram marks Kim & Kim's published change of the mean cost (:func:`paper_line_label`).

    Parameters
    ----------
    table : DataFrame
        :func:`~geotrack.batch.checkpoints.final_table` output (cost change in %,
        planning time in s).

    Returns
    -------
    dict of str to Figure
        ``improvement.png`` and ``time.png`` (file name -> figure).
    """
    specs = (
        ("improvement.png", "cost_change_pct", "cost change (%)", False),
        ("time.png", "plan_time_s", "planning time (s)", True),
    )
    paper = {"cost_change_pct": (float(PAPER["cost_change_pct"]), paper_line_label())}
    return histograms(table, specs, paper)


def plot_targets(table: pd.DataFrame) -> dict[str, Figure]:
    """A ``K``-target run's histograms: per-scenario planner - split of the mean fraction
    seen over the targets (``improvement.png``, a line at 0) and the planning time
    (``time.png``, logarithmic)."""
    specs = (
        ("improvement.png", "gain_mean", "planner - split, mean fraction seen", False),
        ("time.png", "plan_time_s", "planning time (s)", True),
    )
    return histograms(table, specs, {"gain_mean": (0.0, "planner = split")})


def histograms(
    table: pd.DataFrame,
    specs: tuple[Histogram, ...],
    lines: dict[str, tuple[float, str]],
) -> dict[str, Figure]:
    """One histogram per spec of the ``ok`` rows, a step line per method x LOS mode;
    ``lines`` (column -> (x, label)) marks a reference value on a column's axis."""
    ok = table[table["status"] == "ok"]
    groups = list(ok.groupby(["method", "los"], sort=False))
    figures = {}
    for name, column, xlabel, log in specs:
        fig = Figure(figsize=(6.4, 4.0), layout="constrained")
        ax = fig.add_subplot()
        values = ok[column].to_numpy(float)
        bins: int | list[float]
        if not len(values):
            bins = 10
        elif log and values.min() > 0:
            bins = np.geomspace(values.min(), values.max() * (1 + 1e-9), 31).tolist()
            ax.set_xscale("log")
        else:
            bins = np.histogram_bin_edges(values, bins=30).tolist()
        for (method, los), g in groups:
            ax.hist(g[column], bins=bins, histtype="step", linewidth=1.5, label=f"{method}/{los}")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("scenarios")
        ax.set_title(f"{xlabel} of {table['index'].nunique()} scenarios", fontsize=10)
        if column in lines:  # e.g. the paper's one figure: not the `paper` method's
            x, label = lines[column]
            ax.axvline(x, color="k", linestyle="--", label=label)
        ax.legend()
        figures[name] = fig
    return figures
