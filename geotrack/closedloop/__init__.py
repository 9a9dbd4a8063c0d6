"""Closed-loop tracking of a moving target: replanning, flight, line of sight, metrics.

Modules: :mod:`~geotrack.closedloop.config` (:class:`SimConfig`, the
strategies), :mod:`~geotrack.closedloop.walks` (target motion),
:mod:`~geotrack.io.tracks` (tracks from GeoJSON / GPX),
:mod:`~geotrack.closedloop.observation` (the target as the loop sees it),
:mod:`~geotrack.closedloop.flight` (fixed-wing flight and guidance),
:mod:`~geotrack.closedloop.loop` (the loop, :func:`simulate`),
:mod:`~geotrack.los.sensing` (whether a UAV sees the target),
:mod:`~geotrack.closedloop.strategies` (the registry of the loop's own
strategies: :mod:`~geotrack.closedloop.strategies.visibility_volume`,
:mod:`~geotrack.closedloop.strategies.horizon` and the oracle),
:mod:`~geotrack.closedloop.metrics`, :mod:`~geotrack.closedloop.outputs`,
:mod:`~geotrack.closedloop.plots`, and the paired evaluation on Dask
(:mod:`~geotrack.experiments.evaluation.run`, :func:`evaluate`;
:mod:`~geotrack.experiments.evaluation.report`, :mod:`~geotrack.experiments.stats`).
"""

from __future__ import annotations

from geotrack.closedloop.config import DEFAULT_STRATEGIES, REFERENCES, STRATEGIES, SimConfig
from geotrack.closedloop.flight import FixedWing, Guidance
from geotrack.closedloop.loop import simulate
from geotrack.closedloop.metrics import Simulation, StrategyRun
from geotrack.closedloop.outputs import write_outputs
from geotrack.closedloop.walks import free_walk, road_walk
from geotrack.io.tracks import TargetTrack, read_track

__all__ = [
    "DEFAULT_STRATEGIES",
    "REFERENCES",
    "STRATEGIES",
    "FixedWing",
    "Guidance",
    "SimConfig",
    "Simulation",
    "StrategyRun",
    "TargetTrack",
    "free_walk",
    "read_track",
    "road_walk",
    "simulate",
    "write_outputs",
]
