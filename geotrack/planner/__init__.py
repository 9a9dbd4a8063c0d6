"""Orbit planning: the paper's method (eq. 20, 23) and a global optimiser.

:func:`plan` draws one sample set per plan (common random numbers: every
candidate orbit is scored on the same target samples, seeded by
``config.seed``), then

- ``method="paper"`` (Kim & Kim, the faithful baseline): step 1 (eq. 20) — from the orbit centred on
  the target, ``e_worst`` points from the centre to its worst waypoint; the
  centre moves by constant steps ``Δr`` along ``+e_worst`` while the eq. 11
  cost of UAV 0 improves, along ``-e_worst`` instead when the first step
  worsens it, and stops when a step does not improve. Step 2 (eq. 23) then
  chooses the phases of the ``n`` UAVs on that orbit minimising
  ``sum_k min_i f[k + s_i]``.
- ``method="global"`` (the default): coarse grid of centres (and radii and
  altitudes, when ``config.radius_range_m`` / ``altitude_range_m`` are set) over the disc of radius
  ``config.search_radius_m`` (default ``radius_m``) around the target, scored
  on the first :data:`~geotrack.planner.search.COARSE_SAMPLES` samples with the phases optimised
  jointly; compass pattern search (steps down to
  :data:`~geotrack.planner.search.MIN_STEP_M`) from the best grid points, from the
  previous centre (``warm_start``) and from the paper's result; the finalists are
  re-scored on the full sample set, the paper's centre among them, so the result is
  never worse than the paper's on the same samples.
  With exact lines of sight the global method minimises the *joint* cost (a sample counts
  as seen when at least one UAV sees it); with the approximate model, whose per-waypoint
  re-sampling makes per-sample agreement between UAVs meaningless, it minimises eq. 23.
  With a variable radius the objective is the mean blocked fraction (eq. 11 divided by ``2
  pi r``), so a smaller circle is not favoured by its length alone.

Phases (step 2, both methods): exhaustive over the waypoint grid for two UAVs
(every shift at once from the ``K x N`` blocked matrix), and for ``n >= 3``
exhaustive while the grid is small (:data:`~geotrack.planner.phases.EXHAUSTIVE_LIMIT`), else
coordinate descent (every UAV's best response over all shifts in turn) from a
greedy start, an evenly spaced start and :data:`~geotrack.planner.phases.RESTARTS` random starts.

Constraints: the circle must clear buildings and terrain by
``config.clearance_m`` everywhere (``world.clearance`` at points every
:data:`~geotrack.planner.problem.CIRCLE_SPACING_M` metres along it, with the
Lipschitz margin of half a spacing, so the bound holds between the points
too), must stay over the DEM when there is one (beyond it the terrain is
unknown, so no clearance can be shown), must not cross ``config.no_fly``
polygons; segments outside ``config.sensor``'s limits (range, elevation) count as blocked.
Infeasible centres are rejected; when none is feasible an
:class:`~geotrack.errors.InfeasibleError` gives the lowest altitude at which
the centred orbit clears the obstacles (or says that it leaves the DEM).

The figures of the returned :class:`~geotrack.planner.result.Plan` (cost, profile,
visibility) are always exact (ray cast on the full sample set); with
``los="approx"`` the approximation only steers the search and its own
estimates are in ``plan.extra["approx"]``.

Modules: :mod:`~geotrack.planner.problem` (orbit evaluation, feasibility,
caches), :mod:`~geotrack.planner.paper` (step 1), :mod:`~geotrack.planner.search`
(the global method), :mod:`~geotrack.planner.phases` (step 2),
:mod:`~geotrack.planner.checks` (input checks, the infeasibility message) and
:mod:`~geotrack.planner.planning` (:func:`plan`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from geotrack import lazy_exports

if TYPE_CHECKING:
    from geotrack.planner.planning import plan

__all__ = ["plan"]


#: :func:`plan`, imported on first use (PEP 562): importing :mod:`~geotrack.planner.result`
#: alone (the CLI's ``--help``) must not load the World and Open3D.
__getattr__ = lazy_exports(__name__, {"plan": "geotrack.planner.planning"})
