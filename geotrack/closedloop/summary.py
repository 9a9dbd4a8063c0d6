"""A simulation's table for people, made of ``metrics.json`` alone: the console's and the report's.

``geotrack simulate`` prints :func:`simulation_summary_lines` of the metrics it
writes (then the files written); ``report.html`` shows the same lines from the
``metrics.json`` it reads.
"""

from __future__ import annotations

from geotrack.closedloop.config import REFERENCES


def simulation_summary_lines(metrics: dict) -> list[str]:
    """One header and one line per strategy: time seen, longest loss, losses, replan time.

    Parameters
    ----------
    metrics : dict
        :meth:`geotrack.closedloop.metrics.Simulation.metrics` (``metrics.json``).

    Returns
    -------
    list of str
        Fixed-width lines; references (the oracle) marked ``(reference)``.
    """
    rows = [
        f"{'strategy':<29} {'seen':>7} {'longest loss':>13} {'losses':>7} {'mean loss':>10}"
        f" {'replan':>9}"
    ]
    for name, s in metrics["strategies"].items():
        label = f"{name} (reference)" if name in REFERENCES else name
        rows.append(
            f"{label:<29} {s['fraction_seen']:>7.1%} {s['longest_loss_s']:>11.1f} s"
            f" {s['n_losses']:>7d} {s['mean_loss_s']:>8.1f} s {s['replan_time_s']:>7.3f} s"
        )
    return rows
