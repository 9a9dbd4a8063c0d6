"""Distributions of a run: ``improvement.png`` and ``time.png``."""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from geotrack.experiments.montecarlo.spec import PAPER


def plot_results(table: pd.DataFrame) -> dict[str, Figure]:
    """Histograms of the per-scenario cost change and of the planning time per group.

    The time axis is logarithmic (the methods differ by orders of magnitude).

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
    ok = table[table["status"] == "ok"]
    groups = list(ok.groupby(["method", "los"], sort=False))
    specs = (
        ("improvement.png", "cost_change_pct", "cost change (%)", False),
        ("time.png", "plan_time_s", "planning time (s)", True),
    )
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
        if column == "cost_change_pct":
            paper_mean = float(PAPER["cost_change_pct"])
            ax.axvline(paper_mean, color="k", linestyle="--", label="paper mean")
        ax.legend()
        figures[name] = fig
    return figures
