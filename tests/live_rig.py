"""A rehearsal on loopback for the live tests: simulated vehicles and a target stream in threads,
``geotrack.live.companion.run_track`` in the test's own thread, every socket on 127.0.0.1 with
an ephemeral port, every thread joined at the end."""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from geotrack.closedloop import SimConfig
from geotrack.closedloop.flight import FlightState
from geotrack.closedloop.strategies.planner_orbits import centred_orbit
from geotrack.config import PlanConfig
from geotrack.io.tracks import TargetTrack
from geotrack.live.clock import MissionClock
from geotrack.live.companion import Companion, TrackConfig, TrackResult, run_track
from geotrack.live.link import Link
from geotrack.live.sim_target import JsonSink, SimTarget
from geotrack.live.sim_vehicle import SimVehicle, VehicleSetup
from geotrack.live.targets import parse_source


def free_udp_port() -> int:
    """An ephemeral UDP port of 127.0.0.1 (bound then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def on_orbit_setups(world, track: TargetTrack, config: PlanConfig, sim: SimConfig,
                    **options) -> list[VehicleSetup]:  # fmt: skip
    """Vehicles where ``simulate`` starts its fleet: on the centred orbit at its phases, flying
    it (GUIDED, loitering on it counter-clockwise)."""
    orbit = centred_orbit(world, track.position(0.0), config)
    state = FlightState.on_orbit(orbit, sim.aircraft)
    clon, clat = world.to_lonlat(*orbit.centre_xy)
    setups = []
    for i in range(config.n_uavs):
        lon, lat = world.to_lonlat(*state.xyz[i, :2])
        heading = 90.0 - math.degrees(float(state.heading_rad[i]))
        setups.append(VehicleSetup(
            "ardupilot", (float(lon), float(lat)), float(state.xyz[i, 2]), heading, sysid=i + 1,
            mode="GUIDED", loiter_at=(float(clon), float(clat)), loiter_radius_m=orbit.radius_m,
            loiter_ccw=True, aircraft=sim.aircraft, wind_xy=sim.wind_xy,
        ) if not options.get(f"uav{i + 1}") else options[f"uav{i + 1}"])  # fmt: skip
    return setups


@dataclass
class Rig:
    """Vehicles and a target stream around one ``run_track``.

    Attributes
    ----------
    events : list of dict
        Every event of the run.
    vehicles : list of SimVehicle
        The simulated vehicles.
    companion : Companion
        The loop (once open).
    """

    world: object
    config: PlanConfig
    sim: SimConfig
    setups: Sequence[VehicleSetup]
    track: TargetTrack
    speedup: float = 20.0
    unseen: str = "send"
    target_until_s: float | None = None
    events: list = field(default_factory=list)
    vehicles: list = field(default_factory=list)
    companion: Companion | None = None
    extra: list = field(default_factory=list)

    def run(self, loop: TrackConfig, *, stop: Callable[[Rig], bool] | None = None,
            during: Callable[[Rig], None] | None = None, out=None) -> TrackResult:  # fmt: skip
        """Start the vehicles and the target, run the loop, stop and join everything."""
        clock = MissionClock(self.speedup, start_unix=time.time() + 0.3)
        halt = threading.Event()
        links = [Link("udpin:127.0.0.1:0", source_system=s.sysid, source_component=1)
                 for s in self.setups]  # fmt: skip
        self.vehicles = [SimVehicle(s, [link], clock) for s, link in zip(self.setups, links,
                                                                         strict=True)]  # fmt: skip
        threads = [threading.Thread(target=v.run, kwargs={"stop": halt.is_set}, daemon=True)
                   for v in self.vehicles]  # fmt: skip
        port = free_udp_port()
        watch = [Link("udpout:" + link.address.split(":", 1)[1], source_system=200,
                      source_component=1) for link in links]  # fmt: skip
        target = SimTarget(self.track, self.world, clock, JsonSink("127.0.0.1", port),
                           unseen=self.unseen, watch=watch if self.unseen != "send" else (),
                           sensor=self.config.sensor, target_height_m=self.config.target_height_m,
                           unknown=self.config.unknown)  # fmt: skip
        threads.append(threading.Thread(target=target.run, daemon=True, kwargs={
            "stop": halt.is_set, "duration_s": self.target_until_s}))  # fmt: skip
        if during is not None:
            threads.append(threading.Thread(target=lambda: during(self), daemon=True))
        for t in threads:
            t.start()

        def opened(companion: Companion) -> None:
            self.companion = companion

        try:
            return run_track(
                self.world, self.config, self.sim, loop,
                ["udpout:" + link.address.split(":", 1)[1] for link in links],
                parse_source(f"udp:127.0.0.1:{port}"), clock, out=out,
                listeners=[self.events.append], on_open=opened,
                stop=None if stop is None else (lambda: stop(self)),
            )  # fmt: skip
        finally:
            halt.set()
            for t in threads:
                t.join(10)
            for link in links + watch:
                link.close()
            target.sink.close()
            assert not any(t.is_alive() for t in threads), "a rehearsal thread did not stop"

    def of(self, kind: str, **match) -> list[dict]:
        """The events of a kind whose fields match ``match``."""
        return [e for e in self.events
                if e["event"] == kind and all(e.get(k) == v for k, v in match.items())]  # fmt: skip


def straight_track(
    xy0: Sequence[float], velocity: Sequence[float], duration_s: float
) -> TargetTrack:
    """A target driving in a straight line (m, m/s)."""
    a = np.asarray(xy0, float)
    b = a + np.asarray(velocity, float) * duration_s
    return TargetTrack(np.array([0.0, duration_s]), np.stack([a, b]))
