"""The outputs of a several-target plan: ``plan.json`` with ``targets[]``, ``orbits.geojson``,
``plan.kml``, the missions and ``plan.png``, each group in its own colour.

Each group of a :class:`~geotrack.planner.fleet_result.FleetPlan` has its own
:class:`~geotrack.planner.result.Plan`; its files are made by the
single-target writers and put together, with the fleet's UAV numbers (the
group's UAV ``k`` is the fleet's ``group.uavs[k]``) and each target's own
mark and region in place of the point the group's orbit was planned around:

- ``plan.json`` (:func:`fleet_document`): :meth:`FleetPlan.to_dict` (``targets[]``:
  position, region, group, UAVs, visibility planned and split; ``groups[]``
  with each group's single-target plan document) plus ``vehicles`` (per UAV:
  group, targets, phase, start, mission files, entry, altitude),
  ``missions`` (one per group), ``inputs``, ``files`` and ``format_version``
  (:data:`~geotrack.export.plan_json.FORMAT_VERSION`: the single-target form
  is unchanged, a several-target document is told apart by its ``groups``);
- ``orbits.geojson`` (:func:`fleet_geojson`): each group's features of
  :func:`~geotrack.export.plan_outputs.orbits_geojson` with ``group``,
  ``targets`` and ``colour``, and each target's ``target`` and
  ``target_region`` with ``target`` (its id) and its fractions seen;
- ``plan.kml`` (:func:`fleet_kml`): one folder per group, made of
  :func:`~geotrack.export.kml.plan_kml`'s placemarks, styled in the group's colour;
- the missions (:func:`fleet_missions`): one :class:`~geotrack.export.missions.Missions`
  per group (its own default home near its orbit), files named by the fleet's UAV numbers;
- ``plan.png``: :func:`geotrack.export.fleet_figures.save_fleet_png`.
"""

from __future__ import annotations

import dataclasses
import os
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from geotrack.export.group_colours import group_colour, kml_colour
from geotrack.export.kml import KML_NS, AltitudeMode, plan_kml
from geotrack.export.missions import MissionConfig, Missions, plan_missions
from geotrack.export.plan_inputs import PlanInputs
from geotrack.export.plan_json import (
    FORMAT_VERSION,
    files_record,
    mission_file_name,
    waypoints_file_name,
)
from geotrack.export.plan_outputs import orbits_geojson, region_around, write_plan_set
from geotrack.outputs import Inputs, OutputFolder
from geotrack.planner.fleet_result import FleetGroup, FleetPlan
from geotrack.planner.result import Plan

if TYPE_CHECKING:
    from geotrack.world import World

#: The kinds of a group plan's features that are about its target (replaced per target).
TARGET_KINDS = ("target", "target_region")


def _plan(group: FleetGroup) -> Plan:
    if group.plan is None:
        raise ValueError("a group without a plan (a split baseline's) has no outputs")
    return group.plan


def fleet_missions(
    fleet: FleetPlan, world: World, config: MissionConfig | None = None
) -> tuple[Missions, ...]:
    """The missions of each group (:func:`~geotrack.export.missions.plan_missions`)."""
    return tuple(plan_missions(_plan(g), world, config) for g in fleet.groups)


def fleet_document(
    fleet: FleetPlan,
    *,
    missions: tuple[Missions, ...] | None = None,
    inputs: PlanInputs | None = None,
) -> dict:
    """The several-target ``plan.json`` document.

    Parameters
    ----------
    fleet : FleetPlan
        The plan.
    missions : tuple of Missions, optional
        One per group (:func:`fleet_missions`): adds ``missions``, each
        vehicle's ``entry`` and ``altitude_m``, and their warnings (naming the
        group) to ``warnings``.
    inputs : PlanInputs, optional
        What it was made from: adds ``inputs`` (its ``plan_config`` the fleet's).

    Returns
    -------
    dict
        :meth:`FleetPlan.to_dict` with ``vehicles`` (by UAV number: ``uav``,
        ``group``, ``targets``, ``phase_deg``, ``start``, ``mission``,
        ``waypoints``, with missions ``entry`` and ``altitude_m``),
        ``warnings``, ``files`` and ``format_version``.
    """
    doc = fleet.to_dict()
    vehicles, warnings = [], list(doc.get("warnings", []))
    for i, g in enumerate(fleet.groups):
        start = g.orbit.uav_positions(0.0)
        for k, uav in enumerate(g.uavs):
            vehicles.append(
                {
                    "uav": int(uav),
                    "group": i,
                    "targets": [fleet.targets[t].id for t in g.targets],
                    "phase_deg": float(np.degrees(g.orbit.phases_rad[k])),
                    "start": {"x": float(start[k, 0]), "y": float(start[k, 1])},
                    "mission": mission_file_name(uav),
                    "waypoints": waypoints_file_name(uav),
                    **(missions[i].vehicle_fields(k) if missions is not None else {}),
                }
            )
        if missions is not None:
            numbers = ", ".join(f"{k} = {u}" for k, u in enumerate(g.uavs))
            warnings += [
                f"group {i} (its UAVs {numbers} of the fleet): {w}" for w in missions[i].warnings
            ]
    doc["vehicles"] = sorted(vehicles, key=lambda v: v["uav"])
    if missions is not None:
        doc["missions"] = [m.to_dict() for m in missions]
    doc["warnings"] = warnings
    if inputs is not None:
        first = None if missions is None else missions[0]
        doc["inputs"] = {
            **inputs.document(_plan(fleet.groups[0]), first),
            "plan_config": fleet.config.to_dict(),
        }
    doc["files"] = files_record(fleet.n_uavs)
    doc["format_version"] = FORMAT_VERSION
    return doc


def _at_target(fleet: FleetPlan, group: FleetGroup, target: int) -> Plan:
    """The group's plan with one of its targets in place of the point it was planned around."""
    t = fleet.targets[target]
    return dataclasses.replace(
        _plan(group), target_xy=np.asarray(t.xy, float), target_lonlat=fleet.target_lonlat[target]
    )


def fleet_geojson(fleet: FleetPlan, world: World, n_vertices: int = 181) -> dict:
    """The plan's geometry as an RFC 7946 FeatureCollection (EPSG:4326), groups coloured.

    Every feature of :func:`~geotrack.export.plan_outputs.orbits_geojson` for
    each group (``orbit``, ``start``, ``centre``, ``initial_orbit``; ``uav`` the
    fleet's number), with ``group``, ``targets`` (ids) and ``colour``
    (``#rrggbb``, :func:`~geotrack.export.group_colours.group_colour`); then
    each target's ``target`` and ``target_region`` with ``group``,
    ``target`` (its id), ``colour``, ``visibility`` and ``visibility_split``
    (the fractions of its region seen, planned and by the split baseline).
    """
    features: list[dict] = []
    fractions, split = fleet.fractions, fleet.split_fractions
    for i, g in enumerate(fleet.groups):
        style = {
            "group": i,
            "targets": [fleet.targets[t].id for t in g.targets],
            "colour": group_colour(i),
        }
        for f in orbits_geojson(_plan(g), world, n_vertices)["features"]:
            props = f["properties"]
            if props["kind"] in TARGET_KINDS:
                continue
            if props.get("uav") is not None:
                props["uav"] = int(g.uavs[props["uav"]])
            props.update(style)
            features.append(f)
        for t in g.targets:
            for f in orbits_geojson(_at_target(fleet, g, t), world, n_vertices)["features"]:
                props = f["properties"]
                if props["kind"] in TARGET_KINDS:
                    props.update(
                        style,
                        target=fleet.targets[t].id,
                        visibility=float(fractions[t]),
                        visibility_split=float(split[t]),
                    )
                    features.append(f)
    return {"type": "FeatureCollection", "features": features}


def _strip_namespace(element: ET.Element) -> ET.Element:
    """``element`` with the KML namespace taken off its tags (the root declares it once)."""
    for el in element.iter():
        el.tag = el.tag.rpartition("}")[2]
    return element


def fleet_kml(fleet: FleetPlan, world: World, *, altitude_mode: AltitudeMode = "absolute") -> str:
    """The KML document of a several-target plan: one folder per group, in its colour.

    Each folder holds :func:`~geotrack.export.kml.plan_kml`'s placemarks of
    the group's plan (orbit, UAVs named by the fleet's numbers, centre) and,
    for each of its targets, its ``target`` and ``target region``
    (:func:`~geotrack.export.plan_outputs.region_around`), named by its id.
    The styles are :mod:`~geotrack.export.kml`'s, recoloured per group.
    """
    root = ET.Element("kml", xmlns=KML_NS)
    document = ET.SubElement(root, "Document")
    ET.SubElement(document, "name").text = "geotrack plan"
    ET.SubElement(document, "description").text = (
        f"{fleet.n_uavs} UAV(s) over {fleet.n_targets} targets in {len(fleet.groups)} group(s); "
        f"objective {fleet.objective} {fleet.value:.3f} (split {fleet.split_value:.3f})"
    )
    for i, g in enumerate(fleet.groups):
        colour, fill = kml_colour(group_colour(i)), kml_colour(group_colour(i), "55")
        ids = [fleet.targets[t].id for t in g.targets]
        folder = ET.SubElement(document, "Folder")
        ET.SubElement(
            folder, "name"
        ).text = f"group {i}: target(s) {', '.join(ids)}; UAV(s) {', '.join(map(str, g.uavs))}"
        for j, t in enumerate(g.targets):
            at_t = _at_target(fleet, g, t)
            text = plan_kml(
                at_t,
                region=region_around(world, at_t.target_xy, at_t.config),
                altitude_mode=altitude_mode,
            )
            kml = _strip_namespace(ET.fromstring(text.split("\n", 1)[1]))
            if j == 0:
                for style in kml.iter("Style"):
                    style.set("id", f"{style.get('id')}-{i}")
                    for part in style:
                        col = part.find("color")
                        if col is not None:
                            col.text = fill if part.tag == "PolyStyle" else colour
                    document.insert(2, style)
            for mark in kml.iter("Placemark"):
                name = mark.find("name")
                assert name is not None and name.text is not None
                kind = name.text
                if kind in ("target", "target region"):
                    name.text = f"{kind} {fleet.targets[t].id}"
                elif j > 0:
                    continue  # the orbit's marks once per group
                elif kind.startswith("UAV "):
                    name.text = f"UAV {g.uavs[int(kind.split()[1])]}"
                url = mark.find("styleUrl")
                assert url is not None and url.text is not None
                url.text = f"{url.text}-{i}"
                folder.append(mark)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode")


def write_fleet_outputs(
    fleet: FleetPlan,
    world: World,
    out_dir: str | os.PathLike | OutputFolder,
    *,
    inputs: Inputs | None = None,
    missions: tuple[Missions, ...] | None = None,
    plan_inputs: PlanInputs | None = None,
    basemap: str | os.PathLike | None = None,
) -> dict[str, Path]:
    """Write ``plan.json``, ``orbits.geojson``, every UAV's missions, ``plan.png`` and ``plan.kml``.

    As :func:`geotrack.export.plan_outputs.write_outputs` for one target: the
    set replaces the folder's content as a whole, with a ``manifest.json``;
    UAV ``u``'s missions are ``mission.plan`` / ``mission-uav{u}.plan`` and
    ``mission-uav{u}.waypoints``, made from its group's missions.

    Parameters
    ----------
    fleet : FleetPlan
        The plan.
    world : World
        The World it was planned in.
    out_dir : path-like or OutputFolder
        Output folder, or one already entered.
    inputs : mapping of parameter name to path, optional
        Input files no output may replace.
    missions : tuple of Missions, optional
        One per group (default :func:`fleet_missions` with the default options).
    plan_inputs : PlanInputs, optional
        What the plan was made from (``plan.json`` ``inputs``).
    basemap : path-like, optional
        A local GeoTIFF under the map of ``plan.png``.

    Returns
    -------
    dict of str to Path
        Key -> file written (``plan_json``, ``orbits_geojson``, ``mission``,
        ``mission-uavK``..., ``waypoints-uavK``..., ``plot``, ``kml``).
    """
    from geotrack.export.fleet_figures import save_fleet_png  # matplotlib only when writing

    group_missions = fleet_missions(fleet, world) if missions is None else missions
    places = sorted((u, i, k) for i, g in enumerate(fleet.groups) for k, u in enumerate(g.uavs))
    return write_plan_set(
        out_dir,
        world,
        inputs,
        document=lambda: fleet_document(fleet, missions=group_missions, inputs=plan_inputs),
        geojson=lambda: fleet_geojson(fleet, world),
        missions=[(uav, group_missions[i], k) for uav, i, k in places],
        figure=lambda p: save_fleet_png(fleet, world, p, basemap=basemap),
        kml=lambda mode: fleet_kml(fleet, world, altitude_mode=mode),
    )
