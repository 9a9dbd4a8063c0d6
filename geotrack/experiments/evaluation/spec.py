"""What a paired closed-loop evaluation depends on: its map, spec and table columns.

An :class:`EvaluationSpec` fixes everything a result depends on: the map (a
:class:`geotrack.world.source.WorldSource` of files (:attr:`World.source`), or a
:class:`GeneratedWorld`; rebuilt once per worker — Open3D scenes do not
pickle), the target's start, the planner and loop parameters, the strategies
and the run seed. :data:`COLUMNS` and :data:`TRACK_COLUMNS` are the columns
of ``runs.parquet`` and of the logged tracks; the records (``run.json``,
``metrics.json``) take the strict JSON form of :func:`geotrack.outputs.atomic.jsonable`.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, cast

import numpy as np

from geotrack.closedloop.config import STRATEGIES, SimConfig
from geotrack.closedloop.loop import check_mission_memory
from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.io.roads import RoadNetwork
from geotrack.outputs.atomic import jsonable
from geotrack.world.source import WorldSource

if TYPE_CHECKING:
    import geopandas as gpd

    from geotrack.world import World


#: The strategy every other is compared with (paired differences).
BASELINE = "centred"
#: The first columns of every paired evaluation's ``runs.parquet`` (one target or
#: several): the run, its seed, the strategy flown, whether it is a reference, and
#: ``status`` ``"ok"`` or ``"failed"`` with the loop's message in ``error``.
RUN_COLUMNS = ["run", "seed", "strategy", "reference", "status", "error"]
#: Columns of ``runs.parquet``.
COLUMNS = [
    *RUN_COLUMNS,
    "track_digest",
    "track_length_m",
    "fraction_seen",
    "longest_loss_s",
    "n_losses",
    "n_losses_over_30s",
    "mean_loss_s",
    "reacquire_mean_s",
    "reacquire_worst_s",
    "mean_range_m",
    "distance_flown_m",
    "min_clearance_m",
    "time_below_clearance_s",
    "closest_approach_m",
    "time_below_separation_s",
    "n_replans",
    "replan_failures",
    "replan_time_mean_s",
    "replan_time_p95_s",
    "replan_time_max_s",
    "replan_times_s",
]
#: Columns that measure the machine, not the result; left out when comparing runs.
TIMING_COLUMNS = ("replan_time_mean_s", "replan_time_p95_s", "replan_time_max_s", "replan_times_s")
#: Columns of the logged tracks (``parts/tracks-*.parquet``; positions in m, World CRS).
TRACK_COLUMNS = ["run", "strategy", "vehicle", "t", "x", "y", "z"]

_GENERATED: dict[str, World] = {}  # per worker process: the World of the last generated map


@dataclass(frozen=True)
class GeneratedWorld:
    """A map given as a building frame (a generated city), rebuilt on each worker.

    Parameters
    ----------
    frame : GeoDataFrame
        Buildings with ``height_m`` for :meth:`World.from_geodataframe`.
    label : str
        Its name in reports.
    """

    frame: gpd.GeoDataFrame = field(compare=False, hash=False, repr=False)
    label: str
    sha256: str = field(init=False)

    def __post_init__(self) -> None:
        digest = hashlib.sha256(self.frame.to_json(sort_keys=True).encode()).hexdigest()
        object.__setattr__(self, "sha256", digest)

    def to_dict(self) -> dict:
        """JSON-ready description: the label and a digest of the frame."""
        return {"generated": self.label, "sha256": self.sha256}

    def load(self) -> World:
        """The World (built once per process and frame)."""
        from geotrack.world import World

        if self.sha256 not in _GENERATED:
            _GENERATED.clear()
            _GENERATED[self.sha256] = World.from_geodataframe(self.frame)
        return _GENERATED[self.sha256]


def source_dict(source: WorldSource | GeneratedWorld) -> dict:
    """JSON-ready description of a map source (``run.json``, ``metrics.json``)."""
    if isinstance(source, GeneratedWorld):
        return source.to_dict()
    files, options = source.to_document()
    return cast("dict", jsonable({"files": files, "world": options}))


def load_world(source: WorldSource | GeneratedWorld) -> World:
    """The World of a map source, built once per process (a Dask worker's)."""
    if isinstance(source, GeneratedWorld):
        return source.load()
    from geotrack.world import World

    return World.from_source(source, shared=True)


@dataclass(frozen=True)
class EvaluationSpec:
    """What a paired evaluation computes (everything that changes its results).

    Parameters
    ----------
    world : WorldSource or GeneratedWorld
        The map.
    start_xy : (float, float)
        Start of the generated target motion (m, World CRS).
    n_runs : int
        Runs ``0 .. n_runs - 1``; run ``i`` uses seed ``seed + i``.
    seed : int
        Seed of run 0.
    strategies : tuple of str
        Strategies flown on every run (:data:`geotrack.closedloop.config.STRATEGIES`).
    plan_config : PlanConfig
        Planner parameters (its ``seed`` is replaced by each run's); with
        ``target_model == "roads"`` the target drives on ``plan_config.roads``.
    sim_config : SimConfig
        Loop parameters (duration, dt, wind, aircraft, start).
    track_file : str or None
        A given target track instead of generated motion (every run flies it).
    track_speed_mps : float or None
        Constant speed along ``track_file`` (m/s).

    Raises
    ------
    InputError
        ``n_runs < 1``, unknown or repeated strategies, or a mission whose logs
        would exceed the memory budget
        (:func:`geotrack.closedloop.loop.check_mission_memory`).
    """

    world: WorldSource | GeneratedWorld
    start_xy: tuple[float, float]
    n_runs: int
    seed: int = 0
    strategies: tuple[str, ...] = STRATEGIES
    plan_config: PlanConfig = field(default_factory=PlanConfig)
    sim_config: SimConfig = field(default_factory=SimConfig)
    track_file: str | None = None
    track_speed_mps: float | None = None

    def __post_init__(self) -> None:
        settle_runs(self, tuple(self.strategies))
        bad = [s for s in self.strategies if s not in STRATEGIES]
        if bad or not self.strategies or len(set(self.strategies)) != len(self.strategies):
            raise InputError(
                f"strategies {','.join(self.strategies)} is not a list of distinct "
                f"strategies from {', '.join(STRATEGIES)}",
                params=("strategies",),
            )
        # each run flies one strategy at a time: refuse logs over budget before any work
        check_mission_memory(self.sim_config, self.plan_config.n_uavs, 1)

    def to_dict(self) -> dict:
        """JSON-ready form (``run.json``; the roads by a digest of their graph)."""
        roads = self.plan_config.roads
        digest = None
        if isinstance(roads, RoadNetwork):
            h = hashlib.sha256(np.ascontiguousarray(roads.node_xy).tobytes())
            h.update(np.ascontiguousarray(roads.edges).tobytes())
            digest = h.hexdigest()
        doc = jsonable(
            {
                "world": source_dict(self.world),
                "start_xy": list(self.start_xy),
                "n_runs": self.n_runs,
                "seed": self.seed,
                "strategies": list(self.strategies),
                "plan_config": {**self.plan_config.to_dict(), "roads_sha256": digest},
                "simulation": self.sim_config.to_dict(),
                "track_file": self.track_file,
                "track_speed_mps": self.track_speed_mps,
            }
        )
        return cast("dict", doc)

    def resume_conflict(self, recorded: object, name: str) -> InputError | None:
        """Why the evaluation recorded in ``name`` (its ``run.json``, parsed) may not be
        continued by this spec, or None when it may: everything but ``n_runs`` must agree."""
        return resume_conflict(self.to_dict(), recorded, name, "target")


class _Runs(Protocol):
    """What :func:`settle_runs` reads of a spec."""

    @property
    def start_xy(self) -> tuple[float, float]: ...

    @property
    def n_runs(self) -> int: ...


def settle_runs(spec: _Runs, strategies: tuple[str, ...]) -> None:
    """The first checks of every paired evaluation's spec, in place (from a frozen
    dataclass's ``__post_init__``): ``strategies`` set, ``start_xy`` made floats (m).

    Raises
    ------
    InputError
        ``n_runs < 1``.
    """
    object.__setattr__(spec, "strategies", strategies)
    object.__setattr__(spec, "start_xy", tuple(float(v) for v in spec.start_xy))
    if spec.n_runs < 1:
        raise InputError(f"n_runs must be >= 1, got {spec.n_runs}", params=("n_runs",))


def resume_conflict(spec: dict, recorded: object, name: str, targets: str) -> InputError | None:
    """None when ``recorded`` (a ``run.json``, parsed) equals ``spec`` (a spec's
    ``to_dict()``) but for ``n_runs``; else the error naming ``name`` (``targets``: what
    the message calls the target motion)."""
    if isinstance(recorded, dict):
        a, b = dict(spec), dict(recorded)
        a.pop("n_runs", None)
        b.pop("n_runs", None)
        if a == b:
            return None
    return InputError(
        f"{name}: the recorded evaluation differs from this one; resume needs the "
        f"same map, {targets}, strategies, seed and parameters, or another out_dir",
        params=("out_dir",),
    )
