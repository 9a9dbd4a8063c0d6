"""A rehearsal on one machine: simulated vehicles and a target stream in threads around one run of
the live loop, every socket on 127.0.0.1 with an ephemeral port.

:class:`Rehearsal` is the one-call twin of running ``sim-vehicle``, ``sim-target``
and ``track`` side by side (the tests and ``benchmarks/bench_live.py`` use it):
the vehicles fly their :class:`~geotrack.live.sim_vehicle.VehicleSetup` (for a
comparison with ``simulate``, :func:`vehicles_on_orbit` puts them where the closed
loop starts its fleet), the target streams its track as UDP JSON to the loop's
source (``unseen`` as :class:`~geotrack.live.sim_target.SimTarget` has it), and
:func:`~geotrack.live.companion.run_track` runs in the calling thread; everything
is stopped and joined when it returns.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from geotrack.closedloop.config import SimConfig
from geotrack.closedloop.loop import start_on_orbit
from geotrack.closedloop.strategies.planner_orbits import centred_orbit
from geotrack.config import PlanConfig
from geotrack.live.clock import MissionClock
from geotrack.live.companion import Companion, TrackConfig, TrackResult, run_track
from geotrack.live.link import Link
from geotrack.live.sim_target import JsonSink, SimTarget, Unseen
from geotrack.live.sim_vehicle import SimVehicle, VehicleSetup
from geotrack.live.targets import parse_source

if TYPE_CHECKING:
    from geotrack.io.tracks import TargetTrack
    from geotrack.outputs import OutputFolder
    from geotrack.world import World

#: Wall seconds between the loop listening and mission time 0.
START_DELAY_S = 0.05
#: Wall seconds the vehicles may wait for the loop to open before mission time 0.
OPEN_TIMEOUT_S = 600.0
#: Source id of the target stream on the vehicles' links.
TARGET_SYSID = 200


def vehicles_on_orbit(world: World, track: TargetTrack, plan_config: PlanConfig,
                      sim_config: SimConfig) -> list[VehicleSetup]:  # fmt: skip
    """ArduPlane vehicles where ``simulate`` starts its fleet: on the orbit centred on the
    target's start, at its phases, clear of obstacles (:func:`start_on_orbit`), flying it
    (GUIDED, loitering on it counter-clockwise).

    Parameters
    ----------
    world : World
        The map (lon/lat, the ground at the target).
    track : TargetTrack
        The target's motion (its start).
    plan_config : PlanConfig
        ``n_uavs``, radius and altitude of the orbit.
    sim_config : SimConfig
        The aircraft and the wind.

    Returns
    -------
    list of VehicleSetup
        Vehicle ``i`` has system id ``i + 1``.
    """
    orbit = centred_orbit(world, track.position(0.0), plan_config)
    state = start_on_orbit(
        world, orbit, sim_config.aircraft, plan_config.clearance_m, plan_config.t_opt_s
    )
    clon, clat = world.to_lonlat(*orbit.centre_xy)
    setups = []
    for i in range(plan_config.n_uavs):
        lon, lat = world.to_lonlat(*state.xyz[i, :2])
        setups.append(VehicleSetup(
            "ardupilot", (float(lon), float(lat)), float(state.xyz[i, 2]),
            90.0 - math.degrees(float(state.heading_rad[i])), sysid=i + 1, mode="GUIDED",
            loiter_at=(float(clon), float(clat)), loiter_radius_m=orbit.radius_m,
            loiter_ccw=True, aircraft=sim_config.aircraft, wind_xy=sim_config.wind_xy,
        ))  # fmt: skip
    return setups


@dataclass
class Rehearsal:
    """Vehicles and a target stream around one run of the live loop (see the module docstring).

    Attributes
    ----------
    world, plan_config, sim_config
        The map and the loop's parameters.
    setups : sequence of VehicleSetup
        The vehicles (uav1, uav2, ... in this order).
    track : TargetTrack
        The target's motion.
    speedup : float
        Mission seconds per wall second.
    unseen : {"send", "flag", "drop"}
        The target stream's unseen fixes.
    target_until_s : float, optional
        The stream stops at this mission time (default: at the track's end).
    events : list of dict
        Every event of the run.
    vehicles : list of SimVehicle
        The simulated vehicles (once started).
    companion : Companion
        The loop (once open).
    """

    world: World
    plan_config: PlanConfig
    sim_config: SimConfig
    setups: Sequence[VehicleSetup]
    track: TargetTrack
    speedup: float = 10.0
    unseen: Unseen = "send"
    target_until_s: float | None = None
    events: list[dict] = field(default_factory=list)
    vehicles: list[SimVehicle] = field(default_factory=list)
    companion: Companion | None = None

    def run(self, loop: TrackConfig, *, stop: Callable[[Rehearsal], bool] | None = None,
            during: Callable[[Rehearsal], Any] | None = None,
            out: OutputFolder | None = None) -> TrackResult:  # fmt: skip
        """Start the vehicles, run the loop (the target starts streaming once it listens), stop.

        Parameters
        ----------
        loop : TrackConfig
            The loop's options.
        stop : callable, optional
            ``stop(rehearsal)``, polled every turn of the loop: True ends it (it may
            raise KeyboardInterrupt: a Ctrl-C).
        during : callable, optional
            ``during(rehearsal)``, run in a thread of its own meanwhile.
        out : OutputFolder, optional
            Where the run's files go.

        Raises
        ------
        RuntimeError
            A thread of the rehearsal did not stop.
        """
        # the vehicles wait where they start until the loop listens: then the clock starts
        clock = MissionClock(self.speedup, start_unix=time.time() + OPEN_TIMEOUT_S)
        halt = threading.Event()
        links = [Link("udpin:127.0.0.1:0", source_system=s.sysid, source_component=1)
                 for s in self.setups]  # fmt: skip
        self.vehicles = [SimVehicle(s, [link], clock)
                         for s, link in zip(self.setups, links, strict=True)]  # fmt: skip
        peers = ["udpout:" + link.address.split(":", 1)[1] for link in links]
        watch = [Link(p, source_system=TARGET_SYSID, source_component=1) for p in peers]
        threads = [threading.Thread(target=v.run, kwargs={"stop": halt.is_set}, daemon=True)
                   for v in self.vehicles]  # fmt: skip
        if during is not None:
            threads.append(threading.Thread(target=during, args=(self,), daemon=True))
        sinks: list[JsonSink] = []

        def opened(companion: Companion) -> None:
            self.companion = companion
            clock.start_at(time.time() + START_DELAY_S)
            host, port = companion.source.address.split(":")[1:]
            sinks.append(JsonSink(host, int(port)))
            target = SimTarget(
                self.track, self.world, clock, sinks[0], unseen=self.unseen,
                watch=watch if self.unseen != "send" else (), sensor=self.plan_config.sensor,
                unknown=self.plan_config.unknown,
                target_height_m=self.plan_config.target_height_m, seed=self.plan_config.seed,
            )  # fmt: skip
            streamer = threading.Thread(target=target.run, daemon=True, kwargs={
                "stop": halt.is_set, "duration_s": self.target_until_s})  # fmt: skip
            threads.append(streamer)
            streamer.start()

        for t in threads:
            t.start()
        try:
            return run_track(
                self.world, self.plan_config, self.sim_config, loop, peers,
                parse_source("udp:127.0.0.1:0"), clock, out=out, listeners=[self.events.append],
                on_open=opened, stop=None if stop is None else (lambda: stop(self)),
            )  # fmt: skip
        finally:
            halt.set()
            for t in threads:
                t.join(10)
            for link in links + watch:
                link.close()
            for sink in sinks:
                sink.close()
            if any(t.is_alive() for t in threads):
                raise RuntimeError("a thread of the rehearsal did not stop")

    def of(self, kind: str, **match: Any) -> list[dict]:
        """The events of a kind whose fields equal ``match``."""
        return [e for e in self.events
                if e["event"] == kind and all(e.get(k) == v for k, v in match.items())]  # fmt: skip
