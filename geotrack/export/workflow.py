"""``geotrack plan`` as one library call: :func:`plan_to_folder`.

Check and lock the output folder, load the World (from its
:class:`~geotrack.world.source.WorldSource`, or take a World built from
files), read the roads and no-fly zones, choose the target model (roads with
roads, else the paper's), check that the target is near the roads, plan,
make the missions and write the plan's outputs with ``plan.json`` recording
every input (:class:`~geotrack.export.plan_inputs.PlanInputs`). A notebook
gets what the command writes; the command prints :attr:`PlanRun.summary`.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from geotrack.config import PlanConfig, TargetModel
from geotrack.crs import transform_xy
from geotrack.errors import InputError
from geotrack.export.missions import MissionConfig, Missions, plan_missions
from geotrack.export.plan_inputs import PlanInputs
from geotrack.export.plan_json import plan_document
from geotrack.export.plan_summary import plan_summary_lines
from geotrack.io.roads import ROAD_TOLERANCE_M, RoadNetwork
from geotrack.outputs import Inputs, OutputFolder
from geotrack.planner.checks import check_resources
from geotrack.world.source import WorldSource

if TYPE_CHECKING:
    from geotrack.planner.result import Plan
    from geotrack.world import World

#: Where the target is: (lon, lat) degrees, (x, y) in ``target_crs``, or a function of
#: the loaded World giving (x, y) in the World CRS (m).
Target = tuple[float, float] | Callable[["World"], tuple[float, float]]


@dataclass(frozen=True)
class PlanRun:
    """What :func:`plan_to_folder` made.

    Attributes
    ----------
    plan : Plan
        The plan written.
    world : World
        The World it was made in.
    missions : Missions
        The UAVs' missions.
    inputs : PlanInputs
        What ``plan.json`` records under ``inputs``.
    files : dict of str to Path
        The files written (:func:`geotrack.export.plan_outputs.write_outputs`).
    """

    plan: Plan
    world: World
    missions: Missions
    inputs: PlanInputs
    files: dict[str, Path]

    @property
    def warnings(self) -> list[str]:
        """The plan's and the missions' warnings (one line each)."""
        return [*self.plan.extra.get("warnings", []), *self.missions.warnings]

    @property
    def summary(self) -> str:
        """The lines ``geotrack plan`` prints: ``plan.json``'s summary (the report's headline
        too, :func:`~geotrack.export.plan_summary.plan_summary_lines`), then the files written."""
        files = ", ".join(str(f) for f in self.files.values())
        return "\n".join([*plan_summary_lines(self.document()), f"wrote    {files}"])

    def document(self) -> dict:
        """``plan.json`` as written."""
        return plan_document(self.plan, missions=self.missions, inputs=self.inputs)


def plan_to_folder(
    world: World | WorldSource,
    target: Target,
    out: str | os.PathLike,
    config: PlanConfig | None = None,
    *,
    target_crs: str | None = None,
    roads: str | os.PathLike | None = None,
    no_fly: str | os.PathLike | None = None,
    target_model: TargetModel | None = None,
    mission: MissionConfig | None = None,
    off_road: bool = False,
    road_tolerance_m: float = ROAD_TOLERANCE_M,
    basemap: str | os.PathLike | None = None,
    inputs: Inputs | None = None,
    on_step: Callable[[str], object] | None = None,
) -> PlanRun:
    """Plan the orbit around ``target`` and write the plan's outputs into ``out``.

    Parameters
    ----------
    world : World or WorldSource
        The map: a World built by :meth:`World.from_files`, or its record, loaded
        here once the output folder is checked and locked.
    target : (float, float) or callable
        (lon, lat) degrees; (x, y) in ``target_crs`` when it is given; or
        ``target(world) -> (x, y)`` (m, World CRS), which may check the target.
    out : path-like
        Output folder (its content is replaced as a whole).
    config : PlanConfig, optional
        Planner parameters (default ``PlanConfig()``); its ``target_model``,
        ``roads`` and ``no_fly`` are set here.
    target_crs : str, optional
        CRS of a pair ``target`` (default lon/lat).
    roads, no_fly : path-like, optional
        Road lines (the target stays on them) and no-fly polygons.
    target_model : str, optional
        Law of the target position (default: roads with ``roads``, else paper).
    mission : MissionConfig, optional
        Home, altitude step and firmware of the missions.
    off_road : bool
        Plan on ``roads`` even for a target farther than ``road_tolerance_m`` from them.
    road_tolerance_m : float
        Farthest a target may stand from the roads (m).
    basemap : path-like, optional
        Local GeoTIFF drawn under the map of ``plan.png``.
    inputs : mapping of parameter name to path(s), optional
        Further input files that no output may replace (``replan``'s plan.json).
    on_step : callable, optional
        Called with the name of each step as it starts: ``"loading <files>"``,
        ``"planning"``, ``"writing outputs"``.

    Returns
    -------
    PlanRun

    Raises
    ------
    InputError
        Bad options (before anything is read), a World not built from files,
        a target off the map or far from the roads, an infeasible plan, or
        anything the loaders and the output folder refuse.

    Examples
    --------
    >>> import tempfile
    >>> from geotrack.world.source import WorldSource
    >>> source = WorldSource.of(buildings="data/demo_city.geojson", dem="data/demo_dem.tif")
    >>> run = plan_to_folder(source, (-119.05, 40.85), tempfile.mkdtemp() + "/plan",
    ...                      PlanConfig(n_uavs=2, n_theta=24, n_ground=100))
    >>> sorted(run.files)[:3], run.plan.n_uavs
    (['kml', 'mission', 'mission-uav1'], 2)
    """
    from geotrack.export.plan_outputs import write_outputs
    from geotrack.io.vector import read_polygons, read_roads
    from geotrack.planner import plan as make_plan

    config = PlanConfig() if config is None else config
    check_resources(config)
    mission = MissionConfig() if mission is None else mission
    source = world if isinstance(world, WorldSource) else world.source
    if source is None:
        raise InputError("plan_to_folder needs a World built from files (World.source)")
    step = on_step or (lambda name: None)
    files = {"roads": roads, "no_fly": no_fly, "basemap": basemap}
    guarded: Inputs = {**source.file_paths(), **files, **(inputs or {})}
    with OutputFolder(out, inputs=guarded) as folder:
        load_s = 0.0
        if isinstance(world, WorldSource):
            from geotrack.world import World

            step(f"loading {source.describe()}")
            start = time.perf_counter()
            world = World.from_source(world)
            load_s = time.perf_counter() - start
        assert world.source is not None  # built from files: its record, every argument
        record = PlanInputs.record(
            world.source, files, {"off_road": off_road, "road_tolerance_m": road_tolerance_m}
        )
        network = RoadNetwork.from_lines(read_roads(roads, crs=world.crs)) if roads else None
        zones = read_polygons(no_fly, crs=world.crs) if no_fly is not None else None
        config = config.replace(
            target_model=target_model or ("roads" if network is not None else "paper"),
            roads=network,
            no_fly=tuple(zones.geometry) if zones is not None else None,
        )
        xy = _target_in_world(world, target, target_crs)
        if network is not None and not off_road:
            network.check_near(*xy, road_tolerance_m, name=str(roads))
        step("planning")
        result = make_plan(world, xy, config, load_s=load_s)
        step("writing outputs")
        missions = plan_missions(result, world, mission)
        written = write_outputs(
            result, world, folder, missions=missions, plan_inputs=record, basemap=basemap
        )
    return PlanRun(result, world, missions, record, written)


def _target_in_world(world: World, target: Target, target_crs: str | None) -> tuple[float, float]:
    """The target (a function of the World, lon/lat, or x/y in ``target_crs``) in m."""
    if callable(target):
        return target(world)
    if target_crs is None:
        return world.to_local(*target)
    return transform_xy(*target, target_crs, world.crs, "target_crs")
