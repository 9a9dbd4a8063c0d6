"""Closed-loop tracking of a moving target: replanning, flight, line of sight, metrics.

Modules: :mod:`~geotrack.closedloop.config` (:class:`SimConfig`, the
strategies), :mod:`~geotrack.closedloop.target` (target motion),
:mod:`~geotrack.closedloop.trackfile` (tracks from GeoJSON / GPX),
:mod:`~geotrack.closedloop.observation` (the target as the loop sees it),
:mod:`~geotrack.closedloop.flight` (fixed-wing flight and guidance),
:mod:`~geotrack.closedloop.loop` (the loop, :func:`simulate`),
:mod:`~geotrack.closedloop.sensing` (whether a UAV sees the target),
:mod:`~geotrack.closedloop.strategies` (the registry of the loop's own
strategies: :mod:`~geotrack.closedloop.visibility_volume`,
:mod:`~geotrack.closedloop.horizon` and the oracle),
:mod:`~geotrack.closedloop.metrics`, :mod:`~geotrack.closedloop.outputs`,
:mod:`~geotrack.closedloop.plots`, and the paired evaluation on Dask
(:mod:`~geotrack.closedloop.evaluation`, :func:`evaluate`;
:mod:`~geotrack.closedloop.evaluation_report`, :mod:`~geotrack.closedloop.stats`).
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

from geotrack.closedloop.config import REFERENCES, STRATEGIES, SimConfig
from geotrack.closedloop.flight import FixedWing, Guidance
from geotrack.closedloop.loop import simulate
from geotrack.closedloop.metrics import Simulation, StrategyRun
from geotrack.closedloop.outputs import write_outputs
from geotrack.closedloop.target import TargetTrack, free_walk, road_walk
from geotrack.closedloop.trackfile import read_track

if TYPE_CHECKING:
    from geotrack.closedloop.evaluation import evaluate
    from geotrack.closedloop.evaluation_spec import EvaluationSpec, GeneratedWorld

#: Names imported on first use (PEP 562): the evaluation loads Dask.
_LAZY = {
    "EvaluationSpec": "geotrack.closedloop.evaluation_spec",
    "GeneratedWorld": "geotrack.closedloop.evaluation_spec",
    "evaluate": "geotrack.closedloop.evaluation",
}

__all__ = [
    "REFERENCES",
    "STRATEGIES",
    "EvaluationSpec",
    "FixedWing",
    "GeneratedWorld",
    "Guidance",
    "SimConfig",
    "Simulation",
    "StrategyRun",
    "TargetTrack",
    "evaluate",
    "free_walk",
    "read_track",
    "road_walk",
    "simulate",
    "write_outputs",
]


def __getattr__(name: str) -> object:
    """A lazily imported public name (:data:`_LAZY`)."""
    if name not in _LAZY:
        raise AttributeError(f"module 'geotrack.closedloop' has no attribute {name!r}")
    value = getattr(import_module(_LAZY[name]), name)
    globals()[name] = value
    return value
