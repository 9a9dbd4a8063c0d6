"""``geotrack plan`` as one library call: :func:`plan_to_folder` (one target) and
:func:`fleet_to_folder` (several).

Check and lock the output folder, load the World (from its
:class:`~geotrack.world.source.WorldSource`, or take a World built from
files), read the roads and no-fly zones, choose the target model (roads with
roads, else the paper's), check that the target is near the roads, plan,
make the missions and write the plan's outputs with ``plan.json`` recording
every input (:class:`~geotrack.export.plan_inputs.PlanInputs`). A notebook
gets what the command writes; the command prints :attr:`PlanRun.summary`.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TypedDict

from geotrack.config import PlanConfig, TargetModel
from geotrack.crs import transform_xy
from geotrack.errors import InputError
from geotrack.export.missions import MissionConfig, Missions, plan_missions
from geotrack.export.plan_inputs import PlanInputs
from geotrack.export.plan_json import plan_document
from geotrack.export.plan_summary import fleet_summary_lines, plan_summary_lines
from geotrack.io.roads import ROAD_TOLERANCE_M, RoadNetwork
from geotrack.outputs import Inputs, OutputFolder, listing
from geotrack.planner.checks import check_resources
from geotrack.world.source import WorldSource

if TYPE_CHECKING:
    from typing_extensions import Unpack

    from geotrack.planner.fleet_result import FleetPlan, Objective
    from geotrack.planner.result import Plan
    from geotrack.planner.targets import Target as FleetTarget
    from geotrack.world import World

#: Where the target is: (lon, lat) degrees, (x, y) in ``target_crs``, or a function of
#: the loaded World giving (x, y) in the World CRS (m).
Target = tuple[float, float] | Callable[["World"], tuple[float, float]]


class PlanOptions(TypedDict, total=False):
    """The keywords :func:`plan_to_folder` and :func:`fleet_to_folder` share, each optional.

    Attributes
    ----------
    roads, no_fly : path-like or None
        Road lines (the target stays on them) and no-fly polygons.
    target_model : str or None
        Law of the target position (default: roads with ``roads``, else paper).
    mission : MissionConfig or None
        Home, altitude step and firmware of the missions.
    off_road : bool
        Plan on ``roads`` even for a target farther than ``road_tolerance_m`` from
        them (default False).
    road_tolerance_m : float
        Farthest a target may stand from the roads (m; default
        :data:`~geotrack.io.roads.ROAD_TOLERANCE_M`).
    basemap : path-like or None
        Local GeoTIFF drawn under the map of ``plan.png``.
    inputs : mapping of parameter name to path(s) or None
        Further input files that no output may replace (``replan``'s plan.json).
    on_step : callable or None
        Called with the name of each step as it starts: ``"loading <files>"``,
        ``"planning"``, ``"writing outputs"``.
    """

    roads: str | os.PathLike | None
    no_fly: str | os.PathLike | None
    target_model: TargetModel | None
    mission: MissionConfig | None
    off_road: bool
    road_tolerance_m: float
    basemap: str | os.PathLike | None
    inputs: Inputs | None
    on_step: Callable[[str], object] | None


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
        return "\n".join([*plan_summary_lines(self.document()), _wrote(self.files)])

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
    **options: Unpack[PlanOptions],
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
    **options : PlanOptions
        ``roads``, ``no_fly``, ``target_model``, ``mission``, ``off_road``,
        ``road_tolerance_m``, ``basemap``, ``inputs``, ``on_step``.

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
    (['kml', 'mission-uav0', 'mission-uav1'], 2)
    """
    from geotrack.export.plan_outputs import write_outputs
    from geotrack.planner import plan as make_plan

    with _planning(world, out, config, options) as (folder, setup):
        xy = _target_in_world(setup.world, target, target_crs)
        setup.check_near_roads([xy])
        setup.step("planning")
        result = make_plan(setup.world, xy, setup.config, load_s=setup.load_s)
        setup.step("writing outputs")
        missions = plan_missions(result, setup.world, options.get("mission"))
        written = write_outputs(
            result, setup.world, folder, missions=missions, plan_inputs=setup.record,
            basemap=options.get("basemap"),
        )  # fmt: skip
    return PlanRun(result, setup.world, missions, setup.record, written)


@dataclass(frozen=True)
class _Setup:
    """What :func:`_planning` prepared: the World, the config with the map's layers, the record."""

    world: World
    load_s: float
    config: PlanConfig
    network: RoadNetwork | None
    record: PlanInputs
    roads: str | os.PathLike | None
    road_tolerance_m: float
    off_road: bool
    step: Callable[[str], object]

    def check_near_roads(self, targets: Sequence[Sequence[float]]) -> None:
        """InputError when a target (m) is farther than the tolerance from the roads."""
        if self.network is not None and not self.off_road:
            for x, y in targets:
                self.network.check_near(
                    float(x), float(y), self.road_tolerance_m, name=str(self.roads)
                )


@contextlib.contextmanager
def _planning(
    world: World | WorldSource,
    out: str | os.PathLike,
    config: PlanConfig | None,
    options: PlanOptions,
    files: Mapping[str, str | os.PathLike | None] | None = None,
    recorded: Mapping[str, object] | None = None,
) -> Iterator[tuple[OutputFolder, _Setup]]:
    """The steps every planning workflow shares: the config checked, the output folder
    checked and locked, the World loaded, the inputs recorded (with further ``files`` and
    ``recorded`` options), the roads and no-fly zones read into the config."""
    from geotrack.io.vector import read_polygons, read_roads

    roads, no_fly = options.get("roads"), options.get("no_fly")
    off_road = options.get("off_road", False)
    road_tolerance_m = options.get("road_tolerance_m", ROAD_TOLERANCE_M)
    config = PlanConfig() if config is None else config
    check_resources(config)
    source = world if isinstance(world, WorldSource) else world.source
    if source is None:
        raise InputError("planning needs a World built from files (World.source)")
    step = options.get("on_step") or (lambda name: None)
    plan_files = {"roads": roads, "no_fly": no_fly, "basemap": options.get("basemap"),
                  **(files or {})}  # fmt: skip
    guarded: Inputs = {**source.file_paths(), **plan_files, **(options.get("inputs") or {})}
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
            world.source,
            plan_files,
            {"off_road": off_road, "road_tolerance_m": road_tolerance_m, **(recorded or {})},
        )
        network = RoadNetwork.from_lines(read_roads(roads, crs=world.crs)) if roads else None
        zones = read_polygons(no_fly, crs=world.crs) if no_fly is not None else None
        config = config.replace(
            target_model=options.get("target_model")
            or ("roads" if network is not None else "paper"),
            roads=network,
            no_fly=tuple(zones.geometry) if zones is not None else None,
        )
        yield (
            folder,
            _Setup(world, load_s, config, network, record, roads, road_tolerance_m, off_road, step),
        )


#: Where several targets are: ``targets(world) -> [Target, ...]`` (the planner's, m).
Targets = Callable[["World"], Sequence["FleetTarget"]]


@dataclass(frozen=True)
class FleetRun:
    """What :func:`fleet_to_folder` made.

    Attributes
    ----------
    fleet : FleetPlan
        The plan written.
    world : World
        The World it was made in.
    missions : tuple of Missions
        One per group.
    inputs : PlanInputs
        What ``plan.json`` records under ``inputs``.
    files : dict of str to Path
        The files written (:func:`geotrack.export.fleet_outputs.write_fleet_outputs`).
    """

    fleet: FleetPlan
    world: World
    missions: tuple[Missions, ...]
    inputs: PlanInputs
    files: dict[str, Path]

    def document(self) -> dict:
        """``plan.json`` as written (:func:`~geotrack.export.fleet_outputs.fleet_document`)."""
        from geotrack.export.fleet_outputs import fleet_document

        return fleet_document(self.fleet, missions=self.missions, inputs=self.inputs)

    @property
    def warnings(self) -> list[str]:
        """The groups' plans' and missions' warnings, each naming its group."""
        return list(self.document()["warnings"])

    @property
    def summary(self) -> str:
        """The lines ``geotrack plan`` prints for several targets
        (:func:`~geotrack.export.plan_summary.fleet_summary_lines`), then the files written."""
        return "\n".join([*fleet_summary_lines(self.document()), _wrote(self.files)])


def fleet_to_folder(
    world: World | WorldSource,
    targets: Targets,
    out: str | os.PathLike,
    config: PlanConfig | None = None,
    *,
    objective: Objective = "mean",
    targets_file: str | os.PathLike | None = None,
    targets_record: Sequence[Mapping[str, object]] = (),
    **options: Unpack[PlanOptions],
) -> FleetRun:
    """Plan for several targets (:func:`geotrack.planner.fleet.plan_fleet`) into ``out``.

    As :func:`plan_to_folder`, with the targets given as ``targets(world)``
    (checked there: :func:`~geotrack.planner.targets.check_targets`), the
    fleet's ``objective``, and the outputs of
    :func:`~geotrack.export.fleet_outputs.write_fleet_outputs`. ``plan.json``
    records ``targets_file`` (an input: never in ``out``) among its files and
    ``targets_record`` (the targets as given) and the objective among its options.

    Returns
    -------
    FleetRun
    """
    from geotrack.export.fleet_outputs import fleet_missions, write_fleet_outputs
    from geotrack.planner.fleet import plan_fleet

    with _planning(
        world, out, config, options, files={"targets": targets_file},
        recorded={"targets": [dict(t) for t in targets_record], "objective": objective},
    ) as (folder, setup):  # fmt: skip
        located = list(targets(setup.world))
        setup.check_near_roads([(float(t.xy[0]), float(t.xy[1])) for t in located])
        setup.step("planning")
        fleet = plan_fleet(
            setup.world, located, setup.config, objective=objective, load_s=setup.load_s
        )
        setup.step("writing outputs")
        missions = fleet_missions(fleet, setup.world, options.get("mission"))
        written = write_fleet_outputs(
            fleet, setup.world, folder, missions=missions, plan_inputs=setup.record,
            basemap=options.get("basemap"),
        )  # fmt: skip
    return FleetRun(fleet, setup.world, missions, setup.record, written)


def _wrote(files: Mapping[str, Path]) -> str:
    """The last line of a plan's summary: the output folder once, then the files written
    into it (:func:`geotrack.outputs.listing`, the one way every command lists them)."""
    return f"wrote    {listing(files.values(), files['plan_json'].parent)}"


def _target_in_world(world: World, target: Target, target_crs: str | None) -> tuple[float, float]:
    """The target (a function of the World, lon/lat, or x/y in ``target_crs``) in m."""
    if callable(target):
        return target(world)
    if target_crs is None:
        return world.to_local(*target)
    return transform_xy(*target, target_crs, world.crs, "target_crs")
