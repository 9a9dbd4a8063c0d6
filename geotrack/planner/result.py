"""The result of planning: :class:`Plan` and its ``plan.json`` form."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from geotrack.config import PlanConfig
from geotrack.errors import GeotrackError
from geotrack.los.costs import percent_change
from geotrack.orbit import Orbit, even_shifts
from geotrack.planner.shapes import Circle, Loop

#: Visibility differences (0..1) smaller than this are rounding, not a loss.
VISIBILITY_TOL = 1e-12
#: A loss of visibility (0..1) against an infeasible initial orbit from which the summary
#: says how the centred orbit could be made feasible (10 points).
FAR_WORSE = 0.10


@dataclass
class Plan:
    """An optimised orbit for ``n_uavs`` UAVs around one target.

    Coordinates are absolute, in the World CRS (metres); angles in radians,
    counter-clockwise from east. UAV ``i`` sits at orbit angle
    ``theta + phases_rad[i]`` when UAV 0 is at ``theta``.

    Attributes
    ----------
    config : PlanConfig
        The parameters the plan was made with.
    crs : str
        ``"EPSG:…"`` of the World CRS where it has one, else its WKT.
    target_xy, target_lonlat : ndarray (2,)
        Last known target position (m in the World CRS; degrees).
    centre_xy, centre_lonlat : ndarray (2,)
        Optimised orbit centre (m; degrees): the loop's centre for a loiter shape.
    radius_m : float
        Orbit radius (m); for a loiter shape its half-length (the radius of the
        circle around its centre that holds it).
    altitude_m : float
        Orbit altitude above mean sea level (m).
    phases_rad : ndarray (n_uavs,)
        Separation angles, ``phases_rad[0] == 0`` (rad); loop angles (arc
        length x 2 pi / length) for a loiter shape.
    theta : ndarray (n_theta,)
        Waypoint angles of UAV 0 (rad).
    samples_xyz : ndarray (N, 3)
        Target samples the plan was scored on (m).
    sample_weights : ndarray (N,)
        Weight of each sample in the visibility (sums to 1).
    profile_initial, profile_optimised : ndarray (n_theta,)
        Blocked fraction of the samples seen from UAV 0 at each waypoint, on
        the centred orbit and on the optimised one.
    cost_eq11_initial, cost_eq11_optimised : float
        The paper's eq. 11 cost of UAV 0 alone (m):
        ``sum(profile) * 2 pi r_uav / n_theta``.
    cost_eq23_initial, cost_eq23_optimised : float
        The paper's eq. 23 cost of the fleet (m): at each waypoint the
        smallest blocked fraction of the UAVs, summed, times
        ``2 pi r_uav / n_theta``; equal to eq. 11 for one UAV. This is the
        paper's cost for every method (``plan.json`` ``cost``).
    visibility_initial, visibility_optimised : float
        Weighted fraction of the target samples seen by at least one UAV
        (the joint measure: a sample counts when any UAV sees it), averaged
        over the orbit (0..1).
    clearance_m : float
        Minimum 3-D clearance of the optimised orbit over obstacles (m).
    timing_s : dict
        ``{"load": s, "plan": s}``.
    extra : dict
        Further JSON-ready facts (evaluations, centre shift, ...).
    initial_altitude_m : float or None
        Altitude (m AMSL) of the initial orbit, the configured one; None:
        ``altitude_m`` (the global method may change the altitude within
        ``config.altitude_range_m``).
    unknown_initial, unknown_optimised : float
        Weighted fraction (0..1) of the waypoint-sample pairs whose line of
        sight leaves the World's coverage (``plan.json`` ``visibility.unknown``),
        on the initial and the optimised orbit; they count as not seen under
        ``config.unknown == "blocked"``.
    shape : Loop or None
        The loiter shape flown (phases by UAV), None for the circle.
    shape_candidates : dict of str to Loop
        The best loop of each shape the loiter-shape search searched (UAV 0 alone on
        it; not in ``plan.json``): a later plan's warm starts (``plan(warm_loops=...)``).
    """

    config: PlanConfig
    crs: str
    target_xy: np.ndarray
    target_lonlat: np.ndarray
    centre_xy: np.ndarray
    centre_lonlat: np.ndarray
    radius_m: float
    altitude_m: float
    phases_rad: np.ndarray
    theta: np.ndarray
    samples_xyz: np.ndarray
    sample_weights: np.ndarray
    profile_initial: np.ndarray
    profile_optimised: np.ndarray
    cost_eq11_initial: float
    cost_eq11_optimised: float
    cost_eq23_initial: float
    cost_eq23_optimised: float
    visibility_initial: float
    visibility_optimised: float
    clearance_m: float
    timing_s: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)
    initial_altitude_m: float | None = None
    unknown_initial: float = 0.0
    unknown_optimised: float = 0.0
    shape: Loop | None = None
    shape_candidates: dict[str, Loop] = field(default_factory=dict)

    @property
    def n_uavs(self) -> int:
        """Number of UAVs on the orbit."""
        return len(self.phases_rad)

    @property
    def cost_definition(self) -> str:
        """The paper's cost in ``plan.json`` ``cost``: ``"eq11"`` (one UAV) or ``"eq23"``."""
        return "eq11" if self.n_uavs == 1 else "eq23"

    @property
    def cost_change_pct(self) -> float:
        """Change (%) of the paper's cost from the initial to the optimised orbit (eq. 23)."""
        return percent_change(self.cost_eq23_initial, self.cost_eq23_optimised)

    @property
    def orbit(self) -> Orbit:
        """The optimised orbit (centre, radius, altitude AMSL, phases; counter-clockwise).

        Raises
        ------
        GeotrackError
            The plan's loop is another shape than the circle (see :attr:`loop`).
        """
        if self.shape is not None:
            raise GeotrackError(f"a {self.shape.kind} plan has no circular orbit: use Plan.loop")
        return Orbit(self.centre_xy, self.radius_m, self.altitude_m, self.phases_rad)

    @property
    def loop(self) -> Loop:
        """The path the UAVs fly: :attr:`shape`, or the :class:`Circle` of :attr:`orbit`."""
        return Circle(self.orbit) if self.shape is None else self.shape

    @property
    def initial_orbit(self) -> Orbit:
        """The initial orbit, the same for every method (:meth:`Orbit.initial`).

        Centred on the target, at the configured radius ``config.radius_m``
        and altitude (:attr:`initial_altitude_m`), the ``n_uavs`` UAVs evenly
        spaced on the ``n_theta`` waypoints: the orbit of
        ``visibility_initial`` and the ``*_initial`` costs.
        """
        altitude = self.altitude_m if self.initial_altitude_m is None else self.initial_altitude_m
        cfg = self.config
        return Orbit.initial(self.target_xy, cfg.radius_m, altitude, self.n_uavs, cfg.n_theta)

    @property
    def notes(self) -> list[str]:
        """What the summary must say about this plan, when true (``plan.json`` ``notes``).

        - the initial orbit is infeasible, and why (terrain, building, no-fly
          zone, clearance, DEM edge);
        - the optimised orbit sees less of the target region than the initial
          one, and why (what the optimiser minimised instead of the joint
          visibility; or the initial orbit is infeasible, and when the loss
          reaches :data:`FAR_WORSE`, the altitude from which it would clear and
          the options that let the search go there);
        - the optimiser's move of the centre did not lower the fleet's cost, so
          the orbit stays centred on the target;
        - the loiter shape asked for sees less than the plan's circle would.

        Returns
        -------
        list of str
            One sentence each (no trailing period), in that order.
        """
        extra, out = self.extra, []
        if not extra.get("initial_feasible", True):
            why = ", ".join(extra.get("initial_infeasible_reasons") or ["fails a constraint"])
            out.append(f"the initial orbit (centred on the target) is infeasible: it {why}")
        if self.visibility_optimised < self.visibility_initial - VISIBILITY_TOL:
            if not extra.get("initial_feasible", True):
                out.append(self._infeasible_initial_note())
            else:
                out.append(
                    f"the optimised orbit sees less of the target region than the initial one "
                    f"({self.visibility_optimised:.1%} < {self.visibility_initial:.1%}): "
                    f"{self._worse_reason()}"
                )
        if extra.get("centre_kept"):
            out.append(
                f"the optimiser's centre {extra.get('dropped_shift_m', 0.0):.0f} m away did "
                "not lower the fleet's cost: the orbit stays centred on the target"
            )
        search = extra.get("shape_search") or {}
        seen = search.get("visibility") or {}
        asked = search.get("requested")
        if asked not in (None, "auto", "circle") and seen.get("circle") is not None:
            if self.visibility_optimised < seen["circle"] - VISIBILITY_TOL:
                out.append(
                    f"the {asked} sees less of the target region than the plan's circle would "
                    f"({self.visibility_optimised:.1%} < {seen['circle']:.1%}); --shape auto "
                    "keeps the better"
                )
        return out

    def _worse_reason(self) -> str:
        """What the optimiser minimised instead of the share seen (a feasible initial orbit)."""
        if self.config.los == "approx":
            return "the approximate line of sight steered the search"
        if self.config.method == "paper" and self.n_uavs > 1:
            return (
                "the paper's step 1 optimises UAV 0's eq. 11 cost and its step 2 the "
                "eq. 23 cost, not the share seen by at least one UAV"
            )
        return "the optimiser minimised another cost"

    def _infeasible_initial_note(self) -> str:
        """Why the optimised orbit sees less than the initial one when the latter is infeasible.

        The initial orbit is then no plan at all: the feasible orbits near the
        target break its constraints too. When the loss reaches
        :data:`FAR_WORSE` the note says (when the centred orbit fails for
        height) the altitude from which it would clear
        (``initial_clearing_altitude_m``) and what lets the search go there.
        """
        seen, initial = self.visibility_optimised, self.visibility_initial
        far = initial - seen >= FAR_WORSE
        if self.config.method == "paper":
            why = (
                "the paper's line search (eq. 20) looks for a feasible centre along one line "
                "only (--method global searches the whole area)"
            )
        else:
            why = (
                "the orbits nearer the target break the constraints the initial one breaks, "
                "and no feasible orbit the search met sees as much"
            )
        text = (
            f"the optimised orbit sees {'far ' if far else ''}less of the target region than the "
            f"infeasible initial one ({seen:.1%} < {initial:.1%}): {why}"
        )
        need = self.extra.get("initial_clearing_altitude_m")
        flown = self.initial_altitude_m if self.initial_altitude_m is not None else self.altitude_m
        if far and need is not None and need > flown:
            text += (
                f"; the centred orbit clears from {need:.1f} m AMSL ({need - flown:.1f} m higher): "
                "allow it with --altitude-range (or a higher --altitude), other radii with "
                "--radius-range, or a smaller --clearance"
            )
        return text

    def to_dict(self) -> dict:
        """The ``plan.json`` document (the keys of docs/architecture.md § Planner and Plan)."""
        cfg = self.config
        n, k = self.n_uavs, int(cfg.n_theta)
        return {
            "target": point_fields(self.target_lonlat, self.target_xy),
            "crs": self.crs,
            "method": cfg.method,
            "los": cfg.los,
            "n_uavs": self.n_uavs,
            **self.loop.plan_fields(),
            "n_theta": int(cfg.n_theta),
            "seed": int(cfg.seed),
            "r_tgt_m": float(cfg.r_tgt_m),
            "target_height_m": float(cfg.target_height_m),
            "centre": point_fields(self.centre_lonlat, self.centre_xy),
            "initial_orbit": {
                "radius_m": float(self.initial_orbit.radius_m),
                "altitude_m": float(self.initial_orbit.altitude_m),
                "phases_deg": [float(v) for v in 360.0 * even_shifts(n, k) / k],
            },
            "cost": {
                "initial": float(self.cost_eq23_initial),
                "optimised": float(self.cost_eq23_optimised),
                "definition": self.cost_definition,
            },
            "visibility": {
                "initial": float(self.visibility_initial),
                "optimised": float(self.visibility_optimised),
                "unknown": {
                    "initial": float(self.unknown_initial),
                    "optimised": float(self.unknown_optimised),
                },
            },
            "profile": [float(v) for v in self.profile_optimised],
            "profile_initial": [float(v) for v in self.profile_initial],
            "clearance_m": float(self.clearance_m),
            "timing_s": {k: float(v) for k, v in self.timing_s.items()},
            "config": cfg.to_dict(),
            **self.extra,
            "notes": self.notes,
        }


def point_fields(lonlat: np.ndarray, xy: np.ndarray) -> dict:
    """A point's ``plan.json`` fields: ``{lon, lat, x, y}`` (degrees; m, World CRS)."""
    return {
        "lon": float(lonlat[0]),
        "lat": float(lonlat[1]),
        "x": float(xy[0]),
        "y": float(xy[1]),
    }
