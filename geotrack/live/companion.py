"""The loop of ``geotrack track``: target fixes in, the strategy's decisions out as guided commands.

:func:`run_track` opens the vehicles' links and the target source, runs a
:class:`Companion` until ``duration_s`` (mission s), the end of a replayed track
or Ctrl-C, and writes the run (``mavlink.tlog``, ``events.jsonl``,
``metrics.json``). The loop, in one thread and never blocking:

- reads every link: HEARTBEATs (firmware, mode, the link's health),
  positions, COMMAND_ACKs, STATUSTEXTs; and the target source: fixes feed the
  same :class:`~geotrack.closedloop.observation.TargetEstimate` as the closed
  loop (seen fixes are observations; the first fix starts the estimate, as the
  start is known in ``simulate``; while the target is unseen its region grows);
- every ``t_opt`` mission seconds asks the strategy (the fleet's reported state,
  the estimate) for a reference and sends each vehicle its orders
  (:mod:`~geotrack.live.orders`) through the safety checks
  (:mod:`~geotrack.live.safety`); a flight path's guided points are re-sent
  every ``1 / path_rate_hz`` mission seconds in between (a loiter shape,
  ``PlanConfig.shape``, is such a path: a
  :class:`~geotrack.closedloop.references.LoopPath`);
- a decision still running when the next is due (slower than ``t_opt``) is
  ``late`` (the first a warning): the vehicles keep flying their orders, the
  next decision starts as soon as it is in, and the decision times it ran past
  are ``skipped`` (an event listing them; both counted in the figures and on
  the status table);
- follows each command to its COMMAND_ACK (:mod:`~geotrack.live.commander`): a
  refusal is one warning (once per vehicle, command and result) and the vehicle
  keeps its previous command;
- watches the heartbeats (a link silent for ``link_timeout_s`` wall seconds is
  lost; TCP and serial links are re-opened until the vehicle returns; a lost
  vehicle is not commanded), the source (silent for ``source_timeout_s``) and the
  target (unseen for more than ``max_lost_s``: ``lost="hold"`` stops deciding and
  holds every vehicle on the orbit centred on the last observation until the
  target is seen again; ``"search"`` keeps deciding, the strategy's region growing
  with the time lost);
- on Ctrl-C (or the end) stops deciding and leaves each vehicle it commanded
  loitering at its last point (the last accepted order sent once more) or, with
  ``on_exit="rtl"``, returning to launch.

A malformed report or frame, an unexpected message or a strategy that refuses
is counted and logged; none stops the loop.
"""

from __future__ import annotations

import contextlib
import json
import math
import select
import shutil
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, get_args

import numpy as np

from geotrack.closedloop import strategies
from geotrack.closedloop.config import (
    BEST_FLYABLE,
    REFERENCES,
    SHAPE_STRATEGIES,
    STRATEGIES,
    SimConfig,
    shape_ignored_message,
)
from geotrack.closedloop.flight import FlightState
from geotrack.closedloop.observation import TargetEstimate
from geotrack.closedloop.references import FlightPath, LoopPath, Reference
from geotrack.closedloop.strategies.base import Situation
from geotrack.closedloop.strategies.planner_orbits import centred_orbit, shape_config
from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.limits import MAX_DURATION_S, check_integer, check_number
from geotrack.live.clock import ClockAlignment, MissionClock
from geotrack.live.commander import ACK_TIMEOUT_S, RETRIES, CommandSender, Outcome
from geotrack.live.commands import Command, request_message, return_to_launch
from geotrack.live.events import EventLog
from geotrack.live.frames import ALT_FRAMES, AltFrame, MapFrame
from geotrack.live.link import LINK_TIMEOUT_S, HeartbeatWatch, Link, mavlink
from geotrack.live.loiter import fly_loiter
from geotrack.live.orders import Flying, Order, commands_for, orders_for
from geotrack.live.record import LiveRecord, LoggedDecision, live_figures, live_simulation
from geotrack.live.safety import Control, ControlRule, SafetyCheck
from geotrack.live.status import StatusRow, status_lines
from geotrack.live.targets import (
    FileSource,
    Malformed,
    MavlinkTargetSource,
    SourceSpec,
    TargetFix,
    open_source,
)
from geotrack.live.tlog import TlogWriter
from geotrack.live.vehicles import VehicleState, is_vehicle_heartbeat
from geotrack.orbit import Orbit
from geotrack.outputs.atomic import jsonable

if TYPE_CHECKING:
    from geotrack.outputs import OutputFolder
    from geotrack.world import World

LostPolicy = Literal["hold", "search"]
LOST_POLICIES: tuple[LostPolicy, ...] = get_args(LostPolicy)
ExitAction = Literal["loiter", "rtl"]
EXIT_ACTIONS: tuple[ExitAction, ...] = get_args(ExitAction)
FIRMWARE_CHOICES = ("auto", "ardupilot", "px4")
#: Our MAVLink ids: a ground-side companion (MAV_COMP_ID_ONBOARD_COMPUTER).
SOURCE_SYSTEM, SOURCE_COMPONENT = 254, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
#: Wall seconds between our HEARTBEATs.
HEARTBEAT_S = 1.0
#: Longest wall wait of one loop turn for a message (s).
TURN_S = 0.005
#: Malformed reports warned of one by one before they are only counted.
MALFORMED_WARNINGS = 3
#: Integration step (mission s) of the fleet's prediction to the moment a decision acts.
PREDICT_STEP_S = 0.1
#: Decisions whose median wall time predicts the next one's.
LEAD_DECISIONS = 5


@dataclass(frozen=True)
class TrackConfig:
    """Options of the live loop (the planner's are in PlanConfig, the flight model's in SimConfig).

    Parameters
    ----------
    strategy : str
        A flyable strategy of :data:`~geotrack.closedloop.config.STRATEGIES`.
    duration_s : float or None
        Mission seconds to run; None: until Ctrl-C (or a replayed track's end).
    firmware : {"auto", "ardupilot", "px4"}
        The vehicles' autopilot; ``"auto"``: from their HEARTBEAT.
    alt_frame : {"amsl", "relative"}
        ArduPilot's altitude frame (:mod:`~geotrack.live.frames`).
    take_control : bool
        Command vehicles out of any mode (:mod:`~geotrack.live.safety`).
    max_lost_s : float
        Seconds unseen after which the target counts as lost.
    lost : {"hold", "search"}
        What a lost target makes the fleet do.
    on_exit : {"loiter", "rtl"}
        What the vehicles are left doing at the end.
    lookahead_s : float
        How far ahead on a flight path the guided point is (mission s; a loiter shape's
        tangent circle touches it ``0.5 / path_rate_hz`` ahead of each vehicle).
    path_rate_hz : float
        Guided points (tangent circles) sent per mission second on a flight path.
    loiter_radius_m : float or None
        Loiter radius around a guided point (m); None: the aircraft's turn radius.
    roi : bool
        Point ArduPlane's cameras at the target estimate (DO_SET_ROI_LOCATION).
    ack_timeout_s, retries : float, int
        COMMAND_ACK wait (wall s) and re-sends.
    link_timeout_s, source_timeout_s : float
        Wall seconds without a HEARTBEAT (a link) or a fix (the source) that make it lost.
    """

    strategy: str = BEST_FLYABLE
    duration_s: float | None = None
    firmware: str = "auto"
    alt_frame: AltFrame = "amsl"
    take_control: bool = False
    max_lost_s: float = 30.0
    lost: LostPolicy = "search"
    on_exit: ExitAction = "loiter"
    lookahead_s: float = 10.0
    path_rate_hz: float = 1.0
    loiter_radius_m: float | None = None
    roi: bool = True
    ack_timeout_s: float = ACK_TIMEOUT_S
    retries: int = RETRIES
    link_timeout_s: float = LINK_TIMEOUT_S
    source_timeout_s: float = LINK_TIMEOUT_S

    def __post_init__(self) -> None:
        if self.strategy in REFERENCES:
            raise InputError(
                f"strategy {self.strategy!r} is an upper reference that knows the target's "
                "future: it cannot fly live",
                params=("strategy",),
            )
        if self.strategy not in STRATEGIES:
            raise InputError(f"unknown strategy {self.strategy!r}", params=("strategy",))
        for name, choices in (("firmware", FIRMWARE_CHOICES), ("alt_frame", ALT_FRAMES),
                              ("lost", LOST_POLICIES), ("on_exit", EXIT_ACTIONS)):  # fmt: skip
            if getattr(self, name) not in choices:
                raise InputError(f"{name} must be one of {', '.join(choices)}", params=(name,))
        check_number("duration_s", self.duration_s, low=0.0, low_open=True,
                     high=MAX_DURATION_S, optional=True)  # fmt: skip
        for name in ("max_lost_s", "lookahead_s", "ack_timeout_s", "link_timeout_s",
                     "source_timeout_s", "path_rate_hz"):  # fmt: skip
            check_number(name, getattr(self, name), low=0.0, low_open=True, high=MAX_DURATION_S)
        check_number("loiter_radius_m", self.loiter_radius_m, low=0.0, low_open=True,
                     optional=True)  # fmt: skip
        check_integer("retries", self.retries, low=0, high=20)


class Decision:
    """One strategy decision running in a worker thread (a daemon: Ctrl-C does not wait for it).

    Attributes
    ----------
    t_s, lead_s : float
        Mission time it was asked at, and the lead it plans for (s).
    fix_wall_s : float
        When the last fix it knows came in (``time.monotonic``).
    estimate : TargetEstimate
        The estimate it decides from.
    how : str
        ``"strategy"`` or ``"hold"``.
    reference, error, wall_s
        Its result (or the exception it raised) and its wall time (s), once done.
    began_wall : float
        When it started (``time.monotonic``).
    overran : bool
        Still running when the next decision was due.
    """

    def __init__(self, t_s: float, lead_s: float, fix_wall_s: float, estimate: TargetEstimate,
                 how: str) -> None:  # fmt: skip
        self.t_s, self.lead_s, self.fix_wall_s = t_s, lead_s, fix_wall_s
        self.estimate, self.how = estimate, how
        self.reference: Reference | None = None
        self.error: BaseException | None = None
        self.wall_s = math.nan
        self.began_wall = math.nan
        self.overran = False
        self._thread: threading.Thread | None = None

    def start(self, decide: Callable[[], Reference]) -> None:
        """Run ``decide()`` in a daemon thread."""

        self.began_wall = time.monotonic()

        def work() -> None:
            began = time.perf_counter()
            try:
                self.reference = decide()
            except BaseException as exc:  # handed to the loop, which decides what it means
                self.error = exc
            self.wall_s = time.perf_counter() - began

        self._thread = threading.Thread(target=work, name="geotrack-decision", daemon=True)
        self._thread.start()

    def done(self) -> bool:
        """Whether it has finished."""
        return self._thread is not None and not self._thread.is_alive()


@dataclass
class Slot:
    """One commanded vehicle: its link and what geotrack knows and did with it."""

    index: int
    link: Link
    watch: HeartbeatWatch
    state: VehicleState | None = None
    sender: CommandSender | None = None
    control: Control = field(default_factory=Control)
    order: Order | None = None
    command: str = "-"
    ack: str = "-"
    said: set = field(default_factory=set)
    last_reopen_s: float = -math.inf
    position_t: float = -math.inf

    @property
    def name(self) -> str:
        """``uav1``, ``uav2``, ... in the order of the links."""
        return f"uav{self.index + 1}"

    def once(self, key: object) -> bool:
        """True the first time ``key`` is asked about (a warning said once)."""
        if key in self.said:
            return False
        self.said.add(key)
        return True


@dataclass
class RunResult:
    """How a live run ended and what it logged.

    Attributes
    ----------
    reason : str
        ``"duration"``, ``"track_end"``, ``"interrupted"`` or ``"stopped"``.
    record : LiveRecord
        Positions, fixes, decisions.
    figures : dict
        :func:`~geotrack.live.record.live_figures`.
    exit : list of dict
        What each vehicle was left doing (vehicle, action, result).
    """

    reason: str
    record: LiveRecord
    figures: dict
    exit: list[dict]


class Companion:
    """The live loop over open links and a target source (see the module docstring).

    Parameters
    ----------
    world : World
        The map.
    plan_config : PlanConfig
        The planner's parameters (``n_uavs`` = the vehicles; ``t_opt_s`` the decision period).
    sim_config : SimConfig
        The flight model the strategy predicts with (aircraft, wind, dt).
    config : TrackConfig
        The loop's options.
    links : sequence of Link
        One per vehicle (uav1, uav2, ... in this order).
    source : UdpJsonSource, MavlinkTargetSource or FileSource
        The target's fixes.
    events : EventLog
        Where events go.
    clock : MissionClock
        Mission time.
    """

    def __init__(
        self, world: World, plan_config: PlanConfig, sim_config: SimConfig, config: TrackConfig,
        links: Sequence[Link], source: Any, events: EventLog, clock: MissionClock,
    ) -> None:  # fmt: skip
        if len(links) != plan_config.n_uavs:
            raise InputError(f"{len(links)} vehicles for n_uavs = {plan_config.n_uavs}",
                             params=("n_uavs",))  # fmt: skip
        period = float(plan_config.t_opt_s)
        per = round(period / sim_config.dt_s)
        if per < 1 or abs(per * sim_config.dt_s - period) > 1e-9 * period:
            raise InputError(f"t_opt = {period:g} s must be a whole multiple of dt = "
                             f"{sim_config.dt_s:g} s", params=("t_opt_s", "dt_s"))  # fmt: skip
        self.world, self.plan_config, self.sim_config, self.config = (
            world, plan_config, sim_config, config)  # fmt: skip
        self.source, self.events, self.clock = source, events, clock
        self.frame = MapFrame(world, config.alt_frame)
        self.safety = SafetyCheck(world, plan_config)
        self.rule = ControlRule(config.take_control)
        self.slots = [Slot(i, link, HeartbeatWatch(config.link_timeout_s))
                      for i, link in enumerate(links)]  # fmt: skip
        if config.strategy in SHAPE_STRATEGIES:  # a wind no loop holds: refused up front, as
            shape_config(plan_config, sim_config)  # simulate's first replan refuses it
        self.strategy = strategies.make(config.strategy, world, plan_config, sim_config, None)
        self.loiter_radius_m = config.loiter_radius_m or sim_config.aircraft.min_turn_radius_m
        self.record = LiveRecord(len(links))
        self.align = ClockAlignment()
        self.estimate: TargetEstimate | None = None
        self.orbit: Orbit | None = None
        self.reference: Reference | None = None
        self.next_decision_s = 0.0
        self.next_point_s = math.inf
        self.last_fix_wall = math.nan
        self.last_fix_received = math.nan
        self.target_lost = False
        self.source_silent = False
        self.counts: dict[str, Any] = dict.fromkeys(
            ("commands", "resent", "malformed", "link_losses", "other_messages",
             "late_decisions", "skipped_decisions"), 0
        )  # fmt: skip
        self.counts["results"] = {}
        self.counts["longest_turn_s"] = 0.0  # the longest wall gap between two turns of the loop
        self._last_turn = math.nan
        self._last_heartbeat = -math.inf
        self._waiting_said: set = set()
        self._decision_wall_s: list[float] = []
        self.decision: Decision | None = None

    # ------------------------------------------------------------------ the loop
    def run(self, stop: Callable[[], bool] | None = None) -> RunResult:
        """Run until the duration, the track's end, Ctrl-C or ``stop()``; then leave the vehicles.

        Parameters
        ----------
        stop : callable, optional
            Polled every turn; True ends the run (reason ``"stopped"``).
        """
        wall0 = self._last_turn = time.monotonic()
        t0 = self.clock.now()
        self.events.emit("start", strategy=self.config.strategy,
                         vehicles=[s.link.address for s in self.slots],
                         source=self.source.address,
                         speedup=self.clock.speedup, clock_start=self.clock.start_unix,
                         t_opt_s=self.plan_config.t_opt_s, alt_frame=self.config.alt_frame,
                         lost=self.config.lost, max_lost_s=self.config.max_lost_s)  # fmt: skip
        ignored = shape_ignored_message((self.config.strategy,), self.plan_config.shape)
        if ignored is not None:  # the strategy flies what it chooses, as in simulate
            self.events.warn("shape", ignored, params=["shape"])
        if self.world.terrain is None and self.config.alt_frame == "amsl":
            self.events.warn("start", "the map has no DEM (its ground is 0 m): altitudes are "
                             "commanded above sea level (alt_frame amsl); over real terrain use "
                             "the relative frame", params=["alt_frame"])  # fmt: skip
        reason = "stopped"
        try:
            while True:
                if stop is not None and stop():
                    break
                now, wall = self.clock.now(), time.monotonic()
                self.counts["longest_turn_s"] = max(self.counts["longest_turn_s"],
                                                    wall - self._last_turn)  # fmt: skip
                self._last_turn = wall
                if self.config.duration_s is not None and now >= self.config.duration_s:
                    reason = "duration"
                    break
                self._turn(now, wall)
                if isinstance(self.source, FileSource) and self.source.finished:
                    reason = "track_end"
                    break
                self._wait()
        except KeyboardInterrupt:
            reason = "interrupted"
        left = self._leave(reason)
        mission_s, wall_s = self.clock.now() - max(t0, 0.0), time.monotonic() - wall0
        figures = live_figures(self.record, self.counts, mission_s, wall_s)
        self.events.emit("stop", reason=reason, exit=left)
        return RunResult(reason, self.record, figures, left)

    def _turn(self, now: float, wall: float) -> None:
        """One pass: read, watch, acknowledge, decide."""
        for slot in self.slots:
            for msg in slot.link.poll():
                self._dispatch(slot, msg, now, wall)
        self._read_source(now, wall)
        self._watch(now, wall)
        if wall - self._last_heartbeat >= HEARTBEAT_S:
            self._last_heartbeat = wall
            for slot in self.slots:
                slot.link.send_heartbeat(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID)
        for slot in self.slots:
            if slot.sender is not None:
                for outcome in slot.sender.tick(wall):
                    self._outcome(slot, outcome)
        if self.decision is not None:
            if self.decision.done():
                self._decided(self.decision)
            elif now >= self.next_decision_s and not self.decision.overran:
                self._overran(self.decision, now)
        elif now >= self.next_decision_s:
            self._decide(now)
        if now >= self.next_point_s:
            self._send_points(now)

    def _wait(self) -> None:
        """Wait for the next message at most :data:`TURN_S` wall seconds."""
        fds = [getattr(s.link.conn, "fd", None) for s in self.slots]
        sock = getattr(self.source, "sock", None)
        link = getattr(self.source, "link", None)
        fds += [sock.fileno() if sock is not None else None]
        if link is not None:
            fds.append(getattr(link.conn, "fd", None))
        ready = [fd for fd in fds if isinstance(fd, int) and fd >= 0]
        try:
            select.select(ready, [], [], TURN_S) if ready else time.sleep(TURN_S)
        except (OSError, ValueError):  # a descriptor closed under us (a link re-opened)
            time.sleep(TURN_S)

    # ------------------------------------------------------------------ reading
    def _dispatch(self, slot: Slot, msg: Any, now: float, wall: float) -> None:
        """Take in one message from a vehicle's link."""
        if isinstance(self.source, MavlinkTargetSource) and self.source.link is None:
            if self.source.take(msg):
                return
        kind, src = msg.get_type(), msg.get_srcSystem()
        if kind == "HEARTBEAT" and is_vehicle_heartbeat(msg):
            state = slot.state if slot.state is not None else self._found(slot, msg)
            if src != state.sysid:
                self.counts["other_messages"] += 1
                return
            if slot.watch.beat(wall) == "restored":
                self.events.warn("link_restored", f"{slot.name}: link restored",
                                 vehicle=slot.name)  # fmt: skip
            self._update(slot, msg, now)
            return
        if slot.state is None or src != slot.state.sysid:
            self.counts["other_messages"] += 1
            return
        if kind == "COMMAND_ACK" and slot.sender is not None:
            outcome = slot.sender.on_ack(msg, wall)
            if outcome is not None:
                self._outcome(slot, outcome)
        elif kind == "STATUSTEXT":
            text = str(msg.text).strip()
            if msg.severity <= mavlink.MAV_SEVERITY_WARNING:
                self.events.warn("statustext", f"{slot.name} says: {text}", vehicle=slot.name,
                                 severity=int(msg.severity), text=text)  # fmt: skip
            else:
                self.events.emit("statustext", vehicle=slot.name, severity=int(msg.severity),
                                 text=text)  # fmt: skip
        else:
            self._update(slot, msg, now)

    def _found(self, slot: Slot, msg: Any) -> VehicleState:
        """The first HEARTBEAT of a vehicle on its link: its state."""
        state = VehicleState(msg.get_srcSystem(), msg.get_srcComponent())
        slot.state = state
        slot.sender = CommandSender(slot.link, state.sysid, state.compid,
                                    timeout_s=self.config.ack_timeout_s,
                                    retries=self.config.retries)  # fmt: skip
        state.update(msg)
        self._force_firmware(slot)
        self.events.emit("vehicle", vehicle=slot.name, sysid=state.sysid, compid=state.compid,
                         firmware=state.firmware, mode=state.mode, plane=state.plane,
                         link=slot.link.address)  # fmt: skip
        if state.firmware is None:
            self.events.warn("vehicle", f"{slot.name}: autopilot {msg.autopilot} is neither "
                             "ArduPilot nor PX4; it is not commanded",
                             vehicle=slot.name)  # fmt: skip
        if not state.plane:
            self.events.warn("vehicle", f"{slot.name}: MAV_TYPE {msg.type} is not a fixed wing; "
                             "it is not commanded", vehicle=slot.name)  # fmt: skip
        if self.frame.relative(state.firmware):
            self._request_home(slot)
        return state

    def _force_firmware(self, slot: Slot) -> None:
        """Apply ``--firmware`` over the HEARTBEAT's autopilot (a warning when they disagree)."""
        state = slot.state
        if self.config.firmware == "auto" or state is None:
            return
        if state.firmware not in (None, self.config.firmware) and slot.once("firmware"):
            self.events.warn("vehicle", f"{slot.name}: its HEARTBEAT says {state.firmware}, "
                             f"--firmware says {self.config.firmware}; commanding it as "
                             f"{self.config.firmware}", vehicle=slot.name)  # fmt: skip
        state.firmware = self.config.firmware

    def _request_home(self, slot: Slot) -> None:
        if slot.sender is not None:
            self._send(slot, request_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION), "home")

    def _update(self, slot: Slot, msg: Any, now: float) -> None:
        """A vehicle's report (heartbeat, position, attitude, airspeed, home)."""
        state = slot.state
        assert state is not None
        change = state.update(msg)
        self._force_firmware(slot)
        if change == "mode":
            self.events.emit("mode", vehicle=slot.name, mode=state.mode)
            if self.rule.observe(state, slot.control) == "released":
                self.events.warn("control", f"{slot.name}: switched to {state.mode} (not by "
                                 "geotrack): no longer commanded", vehicle=slot.name,
                                 mode=state.mode)  # fmt: skip
        elif change == "position":
            slot.position_t = now
            xyz = self.frame.position(state)
            if xyz is not None and np.isfinite(xyz).all():
                x, y, z = (float(v) for v in xyz)
                self.record.positions[slot.index].append((now, x, y, z))

    def _read_source(self, now: float, wall: float) -> None:
        for item in self.source.poll():
            if isinstance(item, Malformed):
                self._malformed(str(item))
            else:
                self._fix(item, now, wall)

    def _malformed(self, why: str) -> None:
        self.counts["malformed"] += 1
        if self.counts["malformed"] <= MALFORMED_WARNINGS:
            self.events.warn("malformed", f"target report ignored: {why}", reason=why)
        else:
            self.events.emit("malformed", reason=why)

    def _fix(self, fix: TargetFix, now: float, wall: float) -> None:
        """One target fix: logged; a seen one (or the first) moves the estimate."""
        try:  # a UNIX time runs on the wall clock: the mission's is speedup times faster
            t = self.align.to_mission(self.clock.at(fix.t_s) if fix.unix else fix.t_s, now)
        except InputError as exc:
            self._malformed(str(exc))
            return
        xy = self.frame.xy(fix.lon_deg, fix.lat_deg)
        if not (np.isfinite(xy).all() and math.isfinite(self.frame.ground(*xy))):
            self._malformed(f"fix at {fix.lon_deg:.6f}, {fix.lat_deg:.6f} is off the map")
            return
        self.last_fix_wall, self.last_fix_received = wall, time.monotonic()
        self.record.fixes.append((t, float(xy[0]), float(xy[1]), bool(fix.seen)))
        self.events.emit("fix", t_fix=round(t, 3), lon=fix.lon_deg, lat=fix.lat_deg,
                         seen=fix.seen)  # fmt: skip
        if self.estimate is None:
            self.estimate = TargetEstimate.start(xy, t)
            self.orbit = centred_orbit(self.world, xy, self.plan_config)
        elif fix.seen:
            self.estimate = self.estimate.observe(np.array([t]), xy[None])
        if fix.seen and self.target_lost:
            self.target_lost = False
            self.events.emit("target_found", lon=fix.lon_deg, lat=fix.lat_deg)

    # ------------------------------------------------------------------ watching
    def _watch(self, now: float, wall: float) -> None:
        for slot in self.slots:
            if slot.watch.update(wall) == "lost":
                self.counts["link_losses"] += 1
                self.events.warn("link_lost", f"{slot.name}: link lost (no HEARTBEAT for "
                                 f"{self.config.link_timeout_s:g} s)",
                                 vehicle=slot.name)  # fmt: skip
            if slot.watch.lost and slot.link.reopenable and \
                    wall - slot.last_reopen_s >= self.config.link_timeout_s:  # fmt: skip
                slot.last_reopen_s = wall
                slot.link.reopen()
        if math.isfinite(self.last_fix_wall):
            silent = wall - self.last_fix_wall > self.config.source_timeout_s
            if silent and not self.source_silent:
                self.events.warn("source_silent", f"target source silent for "
                                 f"{self.config.source_timeout_s:g} s")  # fmt: skip
            elif not silent and self.source_silent:
                self.events.emit("source_back")
            self.source_silent = silent
        if self.estimate is not None and not self.target_lost:
            age = self.estimate.age_s(now)
            if age > self.config.max_lost_s:
                self.target_lost = True
                what = (
                    "holding every UAV on the orbit centred on its last position"
                    if self.config.lost == "hold"
                    else "searching its growing region"
                )
                self.events.warn("target_lost", f"target not seen for {age:.0f} s (max lost "
                                 f"{self.config.max_lost_s:g} s): {what}", age_s=age,
                                 policy=self.config.lost)  # fmt: skip

    # ------------------------------------------------------------------ deciding
    def _fleet_state(self, t_s: float) -> FlightState | None:
        """The fleet at mission time ``t_s``, as the strategies see it; None while a vehicle is
        unknown.

        Each vehicle's last report, flown forward to ``t_s`` on the order it accepted
        (:func:`~geotrack.live.loiter.fly_loiter`, the strategy's flight model and wind).
        """
        sim = self.sim_config
        xyz, heading, speed = [], [], []
        for slot in self.slots:
            state = slot.state
            pos = None if state is None else self.frame.position(state)
            if state is None or pos is None:
                return None
            one = FlightState(pos[None], np.array([state.heading_rad()]),
                              np.array([state.speed_mps()]), np.zeros(1))  # fmt: skip
            steps = round((t_s - slot.position_t) / PREDICT_STEP_S)
            if slot.order is not None and steps > 0:
                o = slot.order
                one, _ = fly_loiter(one, o.centre_xy, o.radius_m, o.altitude_m, o.ccw,
                                    steps * PREDICT_STEP_S, sim.aircraft, guidance=sim.guidance,
                                    wind_xy=sim.wind_xy, dt_s=PREDICT_STEP_S,
                                    substeps=1)  # fmt: skip
            xyz.append(one.xyz[0])
            heading.append(float(one.heading_rad[0]))
            speed.append(float(one.airspeed_mps[0]))
        n = len(self.slots)
        return FlightState(np.array(xyz), np.array(heading), np.array(speed), np.zeros(n))

    def _lead_s(self) -> float:
        """Mission seconds a decision is expected to take (its commands act that much later):
        the median of the last :data:`LEAD_DECISIONS` decisions' wall times, at most ``t_opt``."""
        if not self._decision_wall_s:
            return 0.0
        wall = float(np.median(self._decision_wall_s[-LEAD_DECISIONS:]))
        return min(wall * self.clock.speedup, float(self.plan_config.t_opt_s))

    def _waiting(self, what: str) -> None:
        if what not in self._waiting_said:
            self._waiting_said.add(what)
            self.events.emit("waiting", reason=what)

    def _decide(self, now: float) -> None:
        """Start a decision: the strategy (or the hold orbit) runs in a worker thread, so the
        loop keeps reading its links (ACKs, heartbeats) while it thinks."""
        if self.estimate is None:
            return self._waiting("the first target fix")
        lead = self._lead_s()
        state = self._fleet_state(now + lead)
        if state is None:
            return self._waiting("every vehicle's position")
        period = float(self.plan_config.t_opt_s)
        due = self.next_decision_s
        self.next_decision_s = max(due + period, math.floor(now / period) * period + period)
        if self.record.decisions or self.record.failures:  # the times passed since, skipped
            passed = round((self.next_decision_s - due) / period)
            self._skipped([due + k * period for k in range(1, passed)], now)
        hold = self.target_lost and self.config.lost == "hold"
        assert self.orbit is not None  # set with the estimate, by the first fix
        job = Decision(now, lead, self.last_fix_received, self.estimate, "hold" if hold else
                       "strategy")  # fmt: skip
        situation = Situation(now + lead, self.estimate, state, self.orbit, self.reference)
        job.start(lambda: centred_orbit(self.world, job.estimate.last_xy, self.plan_config)
                  if hold else self.strategy.replan(situation))  # fmt: skip
        self.decision = job

    def _decided(self, job: Decision) -> None:
        """A decision is in: send every vehicle its orders."""
        self.decision = None
        if isinstance(job.error, InputError):
            self.record.failures += 1
            self.events.warn("decision", f"the strategy refused to replan ({job.error}); the "
                             "vehicles keep their orders")  # fmt: skip
            return
        if job.error is not None:
            raise job.error
        reference = job.reference
        assert reference is not None
        self._decision_wall_s.append(job.wall_s)
        self.reference = reference
        if not isinstance(reference, FlightPath):
            self.orbit = reference
        orders = self._orders(self.clock.now())
        ox, oy = (float(v) for v in job.estimate.last_xy)
        self.record.decisions.append(LoggedDecision(job.t_s, job.wall_s, reference, (ox, oy)))
        self.events.emit("decision", how=job.how, plan_s=round(job.wall_s, 4),
                         lead_s=round(job.lead_s, 3), t_decided=round(job.t_s, 3),
                         **self._described(reference),
                         target_age_s=round(job.estimate.age_s(job.t_s), 3),
                         observed=self.frame.lonlat(*job.estimate.last_xy),
                         orders=[o.to_dict(self.frame) for o in orders])  # fmt: skip
        first = self._command_all(orders, purpose_roi=True)
        if first is not None and math.isfinite(job.fix_wall_s):
            self.record.latency_s.append(first - job.fix_wall_s)
        self.next_point_s = (self.clock.now() + 1.0 / self.config.path_rate_hz
                             if isinstance(reference, FlightPath) else math.inf)  # fmt: skip

    def _described(self, reference: Reference) -> dict:
        """A decision event's ``reference`` (``orbit``, ``path`` or ``loop``) and, for a loop,
        ``loop``: its centre (lon, lat) and ``plan.json``'s ``shape`` fields."""
        if isinstance(reference, LoopPath):
            lon, lat = self.frame.lonlat(*reference.loop.centre_xy)
            loop = {"lon": round(lon, 7), "lat": round(lat, 7), **reference.loop.shape_fields()}
            return {"reference": "loop", "loop": loop}
        return {"reference": "path" if isinstance(reference, FlightPath) else "orbit"}

    def _overran(self, job: Decision, now: float) -> None:
        """A decision still running when the next is due: said (the first time a warning)."""
        job.overran = True
        self.counts["late_decisions"] += 1
        period = float(self.plan_config.t_opt_s)
        message = (f"the decision of t = {job.t_s:.1f} s is still running "
                   f"({time.monotonic() - job.began_wall:.1f} wall s) at t = {now:.1f} s, when the "
                   f"next was due (t_opt {period:g} s): the vehicles keep their orders until it "
                   "is in, and the decision times it runs past are skipped")  # fmt: skip
        self.events.emit("late", message=message, warning=self.counts["late_decisions"] == 1,
                         t_decided=round(job.t_s, 3))  # fmt: skip

    def _skipped(self, due_s: list[float], now: float) -> None:
        """Decision times that passed while the previous decision ran: logged and counted."""
        if not due_s:
            return
        self.counts["skipped_decisions"] += len(due_s)
        times = ", ".join(f"{t:g}" for t in due_s)
        self.events.emit("skipped", message=f"decision times {times} s skipped (the previous "
                         f"decision ran past them); deciding at t = {now:.1f} s",
                         due_s=[round(t, 3) for t in due_s])  # fmt: skip

    def _orders(self, now: float) -> list[Order]:
        assert self.reference is not None
        flying = None
        if isinstance(self.reference, LoopPath):  # a loop is joined where each vehicle is
            flying = [self._flying(slot, now) for slot in self.slots]
        return orders_for(self.reference, now, len(self.slots), lookahead_s=self.config.lookahead_s,
                          loiter_radius_m=self.loiter_radius_m,
                          loop_lead_s=0.5 / self.config.path_rate_hz, flying=flying)  # fmt: skip

    def _flying(self, slot: Slot, now: float) -> Flying | None:
        """A vehicle's position at ``now`` (its last report, flown on at its ground velocity),
        course and ground speed: ``(x, y, course_rad, speed_mps)``; None while unknown."""
        state = slot.state
        pos = None if state is None else self.frame.position(state)
        if state is None or pos is None or not np.isfinite(pos[:2]).all():
            return None
        vn, ve, _ = state.velocity_ned_mps
        speed, course = math.hypot(ve, vn), math.atan2(vn, ve)
        if speed < 1.0:  # no ground velocity reported: its heading and airspeed
            speed, course = state.speed_mps(), state.heading_rad()
        if not (math.isfinite(speed) and math.isfinite(course)):
            return None
        ahead = max(now - slot.position_t, 0.0) * speed
        return (float(pos[0]) + ahead * math.cos(course), float(pos[1]) + ahead * math.sin(course),
                course, speed)  # fmt: skip

    def _send_points(self, now: float) -> None:
        """Re-send the guided points ahead on the current flight path."""
        self.next_point_s = now + 1.0 / self.config.path_rate_hz
        self._command_all(self._orders(now), purpose_roi=False)

    def _roi(self) -> np.ndarray | None:
        if not self.config.roi or self.estimate is None:
            return None
        x, y = self.estimate.last_xy
        return np.array([x, y, self.frame.ground(x, y) + self.plan_config.target_height_m])

    def _command_all(self, orders: list[Order], purpose_roi: bool) -> float | None:
        """Send each vehicle its order; the wall time of the first command sent (None: none)."""
        first = None
        roi = self._roi() if purpose_roi else None
        for slot, order in zip(self.slots, orders, strict=True):
            sent = self._command(slot, order, roi)
            if sent is not None and first is None:
                first = sent
        return first

    def _command(self, slot: Slot, order: Order, roi: np.ndarray | None) -> float | None:
        """Send one vehicle its order if it may be; the wall time it went out."""
        state = slot.state
        if state is None or slot.sender is None or slot.watch.lost:
            return None
        if not self.rule.may_command(state, slot.control):
            if slot.control.released:  # its take-over was reported when it happened
                return None
            if slot.once(("mode", state.mode)):
                hint = "" if self.config.take_control else " (--take-control commands it anyway)"
                self.events.warn("control", f"{slot.name}: in {state.mode}: not commanded{hint}",
                                 vehicle=slot.name, mode=state.mode)  # fmt: skip
            return None
        why = self.safety.refusal(order)
        if why is not None:
            if slot.once(("safety", why)):
                self.events.warn("safety", f"{slot.name}: {order.kind} not sent, it {why}; the "
                                 "vehicle keeps its previous command", vehicle=slot.name,
                                 reason=why, order=order.to_dict(self.frame))  # fmt: skip
            else:
                self.events.emit("safety", vehicle=slot.name, reason=why)
            return None
        commands = commands_for(order, state, self.frame, change_mode=state.mode != "GUIDED",
                                roi_xyz=roi)  # fmt: skip
        if commands is None:
            if slot.once("home"):
                self.events.warn("waiting", f"{slot.name}: no HOME_POSITION yet (needed by the "
                                 "relative altitude frame): not commanded",
                                 vehicle=slot.name)  # fmt: skip
            self._request_home(slot)
            return None
        sent = time.monotonic()
        for cmd in commands:
            self._send(slot, cmd, order.kind if cmd.name != "DO_SET_ROI_LOCATION" else "roi",
                       order=order)  # fmt: skip
        return sent

    def _send(self, slot: Slot, cmd: Command, purpose: str, **meta: Any) -> None:
        assert slot.sender is not None
        _, superseded = slot.sender.send(cmd, purpose, **meta)
        self.counts["commands"] += 1
        if purpose != "home":
            slot.command, slot.ack = cmd.name, "waiting"
        self.events.emit("command", vehicle=slot.name, purpose=purpose, **cmd.to_dict())
        if superseded is not None:
            self._outcome(slot, superseded)

    def _outcome(self, slot: Slot, outcome: Outcome) -> None:
        """A command's end: logged; a refusal warned of once per command and result."""
        job = outcome.pending
        results = self.counts["results"]
        results[outcome.result] = results.get(outcome.result, 0) + 1
        self.counts["resent"] += job.attempts - 1
        self.events.emit("ack", vehicle=slot.name, command=job.command.name,
                         purpose=job.purpose, result=outcome.result, attempts=job.attempts,
                         round_trip_s=round(outcome.round_trip_s, 4))  # fmt: skip
        if outcome.result == "SUPERSEDED" or job.purpose == "home":
            return
        if job.purpose != "roi" or slot.command == job.command.name:
            slot.ack = outcome.result
        if outcome.refused:
            if slot.once(("refused", job.command.name, outcome.result)):
                self.events.warn("refused", f"{slot.name}: {job.command.name} "
                                 f"{outcome.result.replace('_', ' ')}; it keeps its previous "
                                 "command", vehicle=slot.name, command=job.command.name,
                                 result=outcome.result)  # fmt: skip
            return
        if job.purpose in ("orbit", "point", "loop", "exit"):
            slot.control.taken = True
            slot.order = job.meta.get("order", slot.order)
        # accepted again: a later refusal of this command is worth a new warning
        slot.said = {k for k in slot.said if k[:2] != ("refused", job.command.name)}

    # ------------------------------------------------------------------ leaving
    def _leave(self, reason: str) -> list[dict]:
        """Stop deciding; leave each vehicle geotrack flew loitering (or returning); wait for
        the ACKs."""
        left: list[tuple[Slot, dict]] = []
        for slot in self.slots:
            state = slot.state
            if state is None or slot.sender is None or not slot.control.taken or slot.watch.lost:
                continue
            if self.config.on_exit == "rtl":
                self._send(slot, return_to_launch(), "exit")
                left.append((slot, {"vehicle": slot.name, "action": "rtl"}))
                continue
            if slot.order is None:
                continue
            commands = commands_for(slot.order, state, self.frame,
                                    change_mode=state.mode != "GUIDED")  # fmt: skip
            for cmd in commands or []:
                self._send(slot, cmd, "exit", order=slot.order)
            left.append((slot, {"vehicle": slot.name, "action": "loiter",
                                **slot.order.to_dict(self.frame)}))  # fmt: skip
        deadline = time.monotonic() + self.config.ack_timeout_s * (self.config.retries + 1) + 0.5
        while time.monotonic() < deadline and any(
            s.sender and s.sender.pending for s in self.slots
        ):
            wall = time.monotonic()
            for slot in self.slots:
                for msg in slot.link.poll():
                    self._dispatch(slot, msg, self.clock.now(), wall)
                if slot.sender is not None:
                    for outcome in slot.sender.tick(wall):
                        self._outcome(slot, outcome)
            time.sleep(TURN_S)
        return [{**entry, "result": slot.ack} for slot, entry in left]

    # ------------------------------------------------------------------ status
    def status(self) -> list[str]:
        """The status table now (:func:`geotrack.live.status.status_lines`)."""
        now = self.clock.now()
        est = self.estimate
        if est is None:
            target = "no fix yet"
        else:
            age = est.age_s(now)
            target = ("LOST " if self.target_lost else "") + f"seen {age:.1f} s ago"
        rows = []
        for slot in self.slots:
            st = slot.state
            pos = None if st is None else self.frame.position(st)
            rng = math.nan
            if pos is not None and est is not None:
                rng = float(np.hypot(*(pos[:2] - est.last_xy)))
            mode = "LINK LOST" if slot.watch.lost else ("?" if st is None else st.mode)
            rows.append(StatusRow(slot.name, mode,
                                  math.nan if st is None else st.lon_deg,
                                  math.nan if st is None else st.lat_deg,
                                  math.nan if pos is None else float(pos[2]),
                                  rng, slot.command, slot.ack))  # fmt: skip
        late, skipped = self.counts["late_decisions"], self.counts["skipped_decisions"]
        decisions = f"{len(self.record.decisions)} decisions" + (
            f", {late} late, {skipped} skipped" if late or skipped else "")  # fmt: skip
        return status_lines(now, target, rows, decisions)


def link_options(tlog: TlogWriter | None) -> dict:
    """The :class:`Link` options of ``track``'s links (our ids, the tlog)."""
    return {"source_system": SOURCE_SYSTEM, "source_component": SOURCE_COMPONENT, "tlog": tlog}


@dataclass
class TrackResult:
    """A finished ``track`` run: how it ended, its metrics, the files written.

    Attributes
    ----------
    run : RunResult
        The loop's result.
    metrics : dict or None
        ``simulate``'s metrics document of the logged run plus ``live`` figures
        (None when too little was logged).
    files : dict of str to Path
        The output files (empty without an output folder).
    """

    run: RunResult
    metrics: dict | None
    files: dict[str, Path]


def run_track(
    world: World, plan_config: PlanConfig, sim_config: SimConfig, config: TrackConfig,
    vehicles: Sequence[str], source: SourceSpec, clock: MissionClock, *,
    out: OutputFolder | None = None, listeners: Sequence[Callable[[dict], None]] = (),
    on_open: Callable[[Companion], None] | None = None, stop: Callable[[], bool] | None = None,
) -> TrackResult:  # fmt: skip
    """Open the links and the source, run the live loop, write the run.

    Parameters
    ----------
    world : World
        The map.
    plan_config : PlanConfig
        The planner's parameters (``n_uavs`` must be ``len(vehicles)``).
    sim_config : SimConfig
        The strategy's flight model (aircraft, wind, dt: the metrics' step).
    config : TrackConfig
        The loop's options.
    vehicles : sequence of str
        One connection string per vehicle.
    source : SourceSpec
        The target source (:func:`geotrack.live.targets.parse_source`).
    clock : MissionClock
        Mission time (speed-up, start).
    out : OutputFolder, optional
        An entered output folder: ``mavlink.tlog``, ``events.jsonl`` and
        ``metrics.json`` are written into it when the run ends (Ctrl-C included).
    listeners : sequence of callables
        Receive each event (the console).
    on_open : callable, optional
        Called with the :class:`Companion` once everything is open (the status table).
    stop : callable, optional
        Polled every turn; True ends the run.

    Returns
    -------
    TrackResult

    Raises
    ------
    InputError
        A link or the source cannot be opened, options that do not fit.
    """
    scratch = None if out is None else Path(tempfile.mkdtemp(prefix=f".{out.path.name}.live-",
                                                             dir=out.path.parent))  # fmt: skip
    tlog = None if scratch is None else TlogWriter(scratch / "mavlink.tlog")
    events = EventLog(clock.now, None if scratch is None else scratch / "events.jsonl")
    events.listeners.extend(listeners)
    opened: list[Any] = []
    try:
        links = []
        for i, address in enumerate(vehicles):
            links.append(Link(address, name=f"--vehicle {i + 1}", **link_options(tlog)))
            opened.append(links[-1])
        src = open_source(source, world, clock, interval_s=sim_config.dt_s,
                          link_options=link_options(tlog))  # fmt: skip
        opened.append(src)
        companion = Companion(world, plan_config, sim_config, config, links, src, events, clock)
        if on_open is not None:
            on_open(companion)
        result = companion.run(stop)
        metrics = _metrics(result, world, plan_config, sim_config, config.strategy)
        if metrics is not None:
            events.emit("metrics", fraction_seen=metrics["strategies"][config.strategy]
                        ["fraction_seen"], latency_s=result.figures["latency_s"])  # fmt: skip
        files = {} if out is None else _write(out, scratch, tlog, events, metrics)
        return TrackResult(result, metrics, files)
    finally:
        for thing in opened:
            with contextlib.suppress(Exception):
                thing.close()
        events.close()
        if tlog is not None:
            tlog.close()
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)


def _metrics(result: RunResult, world: World, plan_config: PlanConfig, sim_config: SimConfig,
             strategy: str) -> dict | None:  # fmt: skip
    """``simulate``'s metrics of the logged run plus the live figures (None: too little logged)."""
    try:
        sim = live_simulation(result.record, world, plan_config, sim_config, strategy)
    except InputError:
        return None
    doc = sim.metrics()
    doc["live"] = result.figures
    doc["stop"] = result.reason
    return doc


def _write(out: OutputFolder, scratch: Path | None, tlog: TlogWriter | None, events: EventLog,
           metrics: dict | None) -> dict[str, Path]:  # fmt: skip
    """Move the live files into the output set, with ``metrics.json``."""
    assert scratch is not None and tlog is not None
    tlog.close()
    events.close()

    def move(name: str) -> Callable[[Path], object]:
        return lambda dest: shutil.move(str(scratch / name), dest)

    writers: dict[str, Callable[[Path], object]] = {
        "mavlink.tlog": move("mavlink.tlog"),
        "events.jsonl": move("events.jsonl"),
    }
    if metrics is not None:
        writers["metrics.json"] = lambda dest: dest.write_text(
            json.dumps(jsonable(metrics), indent=2, allow_nan=False) + "\n", encoding="utf-8"
        )
    return out.write(writers)
