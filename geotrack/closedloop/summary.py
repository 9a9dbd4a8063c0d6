"""A simulation's table for people, made of ``metrics.json`` alone: the console's and the report's.

``geotrack simulate`` prints :func:`simulation_summary_lines` of the metrics it
writes (then the files written); ``report.html`` shows the same lines from the
``metrics.json`` it reads.
"""

from __future__ import annotations

from geotrack.closedloop.config import REFERENCES
from geotrack.closedloop.spacing import MIN_SEPARATION_M
from geotrack.sensor import Sensor


def simulation_summary_lines(metrics: dict) -> list[str]:
    """One header, one line per strategy (time seen, longest loss, losses, replan time, the
    closest two UAVs came), and the sensor the figures were made with.

    Parameters
    ----------
    metrics : dict
        :meth:`geotrack.closedloop.metrics.Simulation.metrics` (``metrics.json``).

    Returns
    -------
    list of str
        Fixed-width lines; references (the oracle) marked ``(reference)``; the last
        line ``sensor   <limits>`` (``metrics.json`` ``sensor``).
    """
    rows = [
        f"{'strategy':<29} {'seen':>7} {'longest loss':>13} {'losses':>7} {'mean loss':>10}"
        f" {'replan':>9} {'closest UAVs':>13}"
    ]
    for name, s in metrics["strategies"].items():
        label = f"{name} (reference)" if name in REFERENCES else name
        rows.append(
            f"{label:<29} {s['fraction_seen']:>7.1%} {s['longest_loss_s']:>11.1f} s"
            f" {s['n_losses']:>7d} {s['mean_loss_s']:>8.1f} s {s['replan_time_s']:>7.3f} s"
            f" {_closest(s):>13}"
        )
    if any(s.get("closest_approach_m") is not None for s in metrics["strategies"].values()):
        rows.append(
            f"closest UAVs: the smallest 3-D distance between two UAVs (* where some came "
            f"closer than the {MIN_SEPARATION_M:g} m separation)"
        )
    sensor = Sensor(**metrics["sensor"]) if "sensor" in metrics else Sensor()
    rows.append(f"sensor   {sensor.describe()} (seen: the target in view of at least one UAV)")
    return rows


def _closest(strategy: dict) -> str:
    """The closest approach (m) of one strategy's metrics, ``*`` below the separation; ``-``
    with one UAV or in a ``metrics.json`` written before it was reported."""
    d = strategy.get("closest_approach_m")
    if d is None:
        return "-"
    return f"{d:.1f} m" + ("*" if d < MIN_SEPARATION_M else " ")
