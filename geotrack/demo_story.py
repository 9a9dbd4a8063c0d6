"""The demo's story in three lines: what circling the target sees, what the plan sees, and
how long each kept a moving target in view.

:func:`track_both` flies the centred orbit and the plan's method against one
target walk (the same track for both, so the comparison is paired: the two
strategies meet the same motion, the same streets, the same losses of
sight); :class:`DemoStory` tells the result.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from geotrack.closedloop import FixedWing, SimConfig, Simulation, simulate
from geotrack.closedloop.mission import target_motion
from geotrack.result import Plan

if TYPE_CHECKING:
    from geotrack.world import World

#: The compass point (of 8) of a bearing in degrees clockwise from north.
_COMPASS = (
    "north",
    "north-east",
    "east",
    "south-east",
    "south",
    "south-west",
    "west",
    "north-west",
)


def track_both(
    world: World,
    plan: Plan,
    duration_s: float,
    *,
    progress: Callable[[float], object] | None = None,
) -> Simulation:
    """The centred orbit and the plan's method, closed loop, on one target walk.

    Parameters
    ----------
    world : World
        The map the plan was made in.
    plan : Plan
        Gives the start of the walk (its target), the planner options and
        the UAVs' airspeed.
    duration_s : float
        Length of the walk and of the missions (s).
    progress : callable, optional
        Called with the simulated seconds of each finished segment.

    Returns
    -------
    Simulation
        Strategies ``"centred"`` and ``plan.config.method``, on one free walk
        of the target (bounded speed ``target_speed_mps``, seeded by the plan's seed).
    """
    config = plan.config
    track = target_motion(world, plan.target_xy, duration_s, config)
    sim = SimConfig(duration_s=duration_s, aircraft=FixedWing(config.airspeed_mps))
    return simulate(world, track, config, sim, ("centred", config.method), progress=progress)


@dataclass(frozen=True)
class DemoStory:
    """What the demo shows, from a plan and (optionally) its closed-loop comparison.

    Attributes
    ----------
    plan : Plan
        The demo's plan.
    simulation : Simulation or None
        :func:`track_both` of the plan, or None (no closed-loop line).
    """

    plan: Plan
    simulation: Simulation | None = None

    def lines(self) -> list[str]:
        """Two or three lines: the centred orbit, the plan, and (with a simulation) the loop."""
        p, cfg = self.plan, self.plan.config
        shift = p.centre_xy - p.target_xy
        bearing = float(np.degrees(np.arctan2(shift[0], shift[1])) % 360.0)
        where = _COMPASS[int((bearing + 22.5) // 45) % 8]
        gain = 100.0 * (p.visibility_optimised - p.visibility_initial)
        lines = [
            f"circling the target, {p.n_uavs} UAV(s) see {p.visibility_initial:.0%} of where it "
            f"can be {cfg.t_opt_s:g} s later (the {cfg.r_tgt_m:.0f} m target region)",
            f"geotrack's orbit ({cfg.method}), its centre {np.hypot(*shift):.0f} m {where}, "
            f"sees {p.visibility_optimised:.0%} ({gain:+.0f} points)",
        ]
        if self.simulation is not None:
            m = self.simulation.metrics()["strategies"]
            centred, planned = m["centred"], m[cfg.method]
            lines.append(
                f"tracking the same {self.simulation.sim_config.duration_s:.0f} s walk of the "
                f"target: circling it kept it in view {centred['fraction_seen']:.0%} of the time "
                f"(longest loss {centred['longest_loss_s']:.0f} s), replanning with "
                f"{cfg.method} {planned['fraction_seen']:.0%} "
                f"(longest loss {planned['longest_loss_s']:.0f} s)"
            )
        return lines
