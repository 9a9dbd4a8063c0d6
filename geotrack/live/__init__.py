"""Live tracking over MAVLink: target fixes in, guided commands to ArduPlane and PX4 out.

A simulated vehicle and target speak the same protocol, for rehearsal.

Modules: :mod:`~geotrack.live.clock` (mission time, speed-up, senders' clocks),
:mod:`~geotrack.live.link` (a MAVLink connection, heartbeat watch),
:mod:`~geotrack.live.tlog` (the ``.tlog``), :mod:`~geotrack.live.commands` (the
command builders), :mod:`~geotrack.live.commander` (COMMAND_ACK, retries),
:mod:`~geotrack.live.vehicles` (what a vehicle reports: firmware, mode,
position), :mod:`~geotrack.live.frames` (map coordinates and altitude frames),
:mod:`~geotrack.live.loiter` (a loiter in either direction, the closed loop's model),
:mod:`~geotrack.live.orders` (a strategy's reference as each vehicle's orders),
:mod:`~geotrack.live.safety` (what may be commanded), :mod:`~geotrack.live.targets`
(target fixes: MAVLink, UDP JSON, a replayed file), :mod:`~geotrack.live.events`
(``events.jsonl``, the console), :mod:`~geotrack.live.status` (the status table),
:mod:`~geotrack.live.record` (the run's metrics, as ``simulate``'s),
:mod:`~geotrack.live.companion` (the loop of ``geotrack track``),
:mod:`~geotrack.live.sim_vehicle` and :mod:`~geotrack.live.sim_target` (the rehearsal
vehicle and target), :mod:`~geotrack.live.rehearsal` (the three on one machine, in threads).
"""
