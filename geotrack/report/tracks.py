"""Flown tracks for the page's player: ``tracks.geojson``'s flights decimated, with lines of sight.

``tracks.geojson`` (``geotrack simulate``, one mission or ``--runs``) holds one
3-D LineString per run, strategy and vehicle (``target``, ``uav0``, ...), with
one time per vertex (``times_s``). Whatever a strategy flew — an orbit or a
free-form path — is in those positions. The page plays them back: every
``step``-th logged time is kept (at most :data:`MAX_FRAMES` frames a run), and
at each kept time the line of sight of each UAV to the target is decided by
the closed loop's own test (:func:`geotrack.los.sensing.seen_probability`,
with the mission's sensor and coverage policy; seen when its probability is
at least one half, i.e. clear for opaque obstacles). The flights are read by
:func:`geotrack.closedloop.tracks_file.read_tracks_file`.

After several targets a flight also holds every target's true track and
estimate, the line of sight of every UAV to every target, and the groups of
every replan (``metrics.json`` ``assignment``, :func:`group_timeline`): group
``g`` of a replan, in the order of its smallest target, is drawn in
:func:`geotrack.export.group_colours.group_colour` ``(g)``, the rule of a
several-target plan's ``orbits.geojson`` and ``plan.png``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from geotrack.closedloop.tracks_file import Flight, world_xyz
from geotrack.config import UnknownPolicy
from geotrack.export.group_colours import group_colour
from geotrack.los.sensing import seen_probability
from geotrack.report.scene import DECIMALS
from geotrack.sensor import Sensor

if TYPE_CHECKING:
    from geotrack.world import World

#: Most frames of one run the page holds.
MAX_FRAMES = 600
#: Most runs of an evaluation the page holds (the first ones).
MAX_RUNS = 5


def frame_step(n_times: int, max_frames: int = MAX_FRAMES) -> int:
    """Keep every ``step``-th logged time so that at most ``max_frames`` remain.

    Examples
    --------
    >>> frame_step(1201), frame_step(600), frame_step(1)
    (3, 1, 1)
    """
    return max(1, -(-n_times // max_frames))


def sight_lines(
    world: World,
    flight: Flight,
    frames: np.ndarray,
    sensor: Sensor,
    unknown: UnknownPolicy,
) -> np.ndarray:
    """Whether each UAV sees each target at the given frames: bool (F, n, K).

    ``K`` is 1 for one target (:attr:`Flight.target`), else every one of
    :attr:`Flight.targets`. The positions are taken back into the World CRS
    (``world.to_local``) and tested with
    :func:`geotrack.los.sensing.seen_probability` (seen at a probability of
    at least 0.5), all in one call.
    """
    targets = flight.target[:, None] if flight.targets is None else flight.targets
    target = world_xyz(world, targets[frames])
    uavs = world_xyz(world, flight.uavs[frames])
    return seen_probability(world, uavs[:, :, None], target[:, None], sensor, unknown) >= 0.5


def group_timeline(assignment: Sequence[dict], ids: Sequence[str]) -> list[dict]:
    """The groups of every replan, coloured as a several-target plan colours its groups.

    Parameters
    ----------
    assignment : list of dict
        ``metrics.json`` ``strategies.<name>.assignment``: ``{t_s, groups: [{targets:
        [id, ...], uavs: [...]}, ...]}`` per replan.
    ids : list of str
        The targets' ids, in the order of the flight's tracks.

    Returns
    -------
    list of dict
        Per replan ``{t, regrouped, groups: [{targets: [index, ...], uavs, colour}, ...]}``,
        groups in the order of their smallest target; ``regrouped`` whether they differ
        from the previous replan's.

    Examples
    --------
    >>> steps = [{"t_s": 0.0, "groups": [{"targets": ["b"], "uavs": [0]},
    ...                                  {"targets": ["a"], "uavs": [1, 2]}]},
    ...          {"t_s": 5.0, "groups": [{"targets": ["a", "b"], "uavs": [0, 1, 2]}]}]
    >>> [(r["t"], r["regrouped"], [(g["targets"], g["colour"]) for g in r["groups"]])
    ...  for r in group_timeline(steps, ["a", "b"])]
    [(0.0, False, [([0], '#1f77b4'), ([1], '#ff7f0e')]), (5.0, True, [([0, 1], '#1f77b4')])]
    """
    index = {name: k for k, name in enumerate(ids)}
    out: list[dict] = []
    for step in assignment:
        groups = sorted(
            ([sorted(index[t] for t in g["targets"]), sorted(int(u) for u in g["uavs"])]
             for g in step["groups"]),
            key=lambda g: g[0][0],
        )  # fmt: skip
        regrouped = bool(out) and groups != [[g["targets"], g["uavs"]] for g in out[-1]["groups"]]
        coloured = [{"targets": t, "uavs": u, "colour": group_colour(g)} for g, (t, u) in
                    enumerate(groups)]  # fmt: skip
        out.append({"t": round(float(step["t_s"]), 3), "regrouped": regrouped, "groups": coloured})
    return out


def animation(
    flights: Sequence[Flight],
    datum_m: float,
    *,
    world: World | None = None,
    sensor: Sensor | None = None,
    unknown: UnknownPolicy = "blocked",
    max_frames: int = MAX_FRAMES,
    max_runs: int = MAX_RUNS,
    assignments: Mapping[str, Sequence[dict]] | None = None,
) -> dict:
    """The player's data: per run and strategy, the kept frames of every vehicle.

    Parameters
    ----------
    flights : list of Flight
        :attr:`geotrack.closedloop.tracks_file.TracksFile.flights`.
    datum_m : float
        Height (m AMSL) of the page's map plane (:class:`geotrack.report.scene.Scene`).
    world : World, optional
        The map, for the lines of sight (without it the page draws them grey).
    sensor : Sensor, optional
        The mission's sensor (default :class:`Sensor()`).
    unknown : {"blocked", "open"}
        The mission's coverage policy.
    max_frames, max_runs : int
        Decimation: frames per run, runs kept (the first ones).
    assignments : mapping of strategy to list of dict, optional
        After several targets, each strategy's groups of every replan
        (``metrics.json`` ``assignment``, :func:`group_timeline`).

    Returns
    -------
    dict
        ``runs`` (the runs kept), ``n_runs`` (in the file), ``strategies``
        (in the file's order) and ``flights``: a list of ``{run, strategy,
        step, times, target, uavs, seen}`` with ``times`` (s) of the kept
        frames, ``target`` ``[[lon, lat, h], ...]``, ``uavs`` ``[uav][frame]
        -> [lon, lat, h]`` (``h`` m over the datum) and ``seen``
        ``[uav][frame] -> 0 | 1`` (None without a World). After several
        targets ``target`` is the first one's, ``seen`` is ``[uav][target][frame]``
        and a flight adds ``target_ids``, ``targets`` and ``estimates``
        (``[target][frame] -> [lon, lat, h]``; ``estimates`` None when not
        written) and ``replans`` (:func:`group_timeline`, None without the
        assignments).
    """
    runs = sorted({f.run for f in flights})
    kept = runs[:max_runs]
    out = []
    for f in flights:
        if f.run not in kept:
            continue
        step = frame_step(len(f.times_s), max_frames)
        frames = np.arange(0, len(f.times_s), step)
        seen = None
        if world is not None:
            flags = sight_lines(world, f, frames, sensor or Sensor(), unknown).astype(int)
            several = flags.transpose(1, 2, 0).tolist()  # [uav][target][frame]
            seen = several if f.targets is not None else flags[:, :, 0].T.tolist()
        flight = {
            "run": f.run,
            "strategy": f.strategy,
            "step": step,
            "times": [round(float(t), 3) for t in f.times_s[frames]],
            "target": _rounded(f.target[frames], datum_m),
            "uavs": [_rounded(f.uavs[frames, i], datum_m) for i in range(f.uavs.shape[1])],
            "seen": seen,
        }
        if f.targets is not None:
            flight |= _targets(f, frames, datum_m, (assignments or {}).get(f.strategy))
        out.append(flight)
    return {
        "runs": kept,
        "n_runs": len(runs),
        "strategies": list(dict.fromkeys(f.strategy for f in flights)),
        "flights": out,
    }


def _targets(
    f: Flight, frames: np.ndarray, datum_m: float, assignment: Sequence[dict] | None
) -> dict:
    """A several-target flight's targets, estimates and groups (:func:`animation`)."""
    assert f.targets is not None
    k = f.targets.shape[1]
    return {
        "target_ids": list(f.target_ids),
        "targets": [_rounded(f.targets[frames, t], datum_m) for t in range(k)],
        "estimates": None
        if f.estimates is None
        else [_rounded(f.estimates[frames, t], datum_m) for t in range(k)],
        "replans": None if assignment is None else group_timeline(assignment, f.target_ids),
    }


def _rounded(lonlatz: np.ndarray, datum_m: float) -> list[list[float]]:
    """``[[lon, lat, h], ...]``: degrees to :data:`DECIMALS`, ``h`` over the datum to 0.1 m."""
    lonlat = np.round(lonlatz[:, :2], DECIMALS)
    h = np.round(lonlatz[:, 2] - datum_m, 1)
    return np.column_stack([lonlat, h]).tolist()


def target_positions(flight: Flight) -> np.ndarray:
    """Every logged position (lon, lat, z AMSL) of a flight's target, or of all its targets."""
    return flight.target if flight.targets is None else flight.targets.reshape(-1, 3)


def tracks_extent(world: World, flights: Sequence[Flight]) -> tuple[float, float, float, float]:
    """Bounding box (m, World CRS) of every position of ``flights``."""
    pts = np.concatenate(
        [np.concatenate([target_positions(f), f.uavs.reshape(-1, 3)]) for f in flights]
    )
    x, y = world.to_local(pts[:, 0], pts[:, 1])
    return (float(np.min(x)), float(np.min(y)), float(np.max(x)), float(np.max(y)))
