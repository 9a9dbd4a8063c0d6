"""Commands that wait for their COMMAND_ACK: a timeout, bounded retries, one outcome each.

:class:`CommandSender` keeps, for one vehicle, the commands sent and not yet
acknowledged (MAVLink's command protocol allows one in flight per command id;
a newer command of the same id replaces an older one, which then ends as
``SUPERSEDED``). A command without an ACK within ``timeout_s`` wall seconds is
sent again, at most ``retries`` times (a COMMAND_LONG with its confirmation
field counting the attempts); then it ends as ``NO_ACK``. ``IN_PROGRESS`` restarts
the wait without re-sending. Nothing blocks: the companion's loop calls
:meth:`CommandSender.on_ack` and :meth:`CommandSender.tick` as it runs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from geotrack.live.commands import Command, result_name
from geotrack.live.link import Link, mavlink

#: Wall seconds a command waits for its COMMAND_ACK before it is sent again.
ACK_TIMEOUT_S = 1.0
#: How many times a command without an ACK is sent again.
RETRIES = 2
#: Outcomes that are not refusals.
AGREED = frozenset({"ACCEPTED"})


@dataclass
class Pending:
    """A command sent and not yet acknowledged.

    Attributes
    ----------
    command : Command
        What was sent.
    purpose : str
        What it is for (``"orbit"``, ``"point"``, ``"roi"``, ``"exit"``, ...).
    sent_wall_s : float
        When it was first sent (wall clock, ``time.monotonic``).
    attempts : int
        How many times it was sent.
    meta : dict
        Anything the sender keeps with it (the decision it comes from).
    """

    command: Command
    purpose: str
    sent_wall_s: float
    attempts: int = 1
    last_wall_s: float = 0.0
    meta: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Outcome:
    """How a command ended: its ACK's result name, ``NO_ACK`` or ``SUPERSEDED``.

    Attributes
    ----------
    pending : Pending
        The command.
    result : str
        ``"ACCEPTED"``, ``"DENIED"``, ``"UNSUPPORTED"``, ``"FAILED"``,
        ``"TEMPORARILY_REJECTED"``, ``"NO_ACK"``, ``"SUPERSEDED"``, ...
    wall_s : float
        When it ended (``time.monotonic``).
    """

    pending: Pending
    result: str
    wall_s: float

    @property
    def refused(self) -> bool:
        """A refusal the operator should hear of (not ACCEPTED, not SUPERSEDED)."""
        return self.result not in AGREED and self.result != "SUPERSEDED"

    @property
    def round_trip_s(self) -> float:
        """Wall seconds from the first send to the outcome."""
        return self.wall_s - self.pending.sent_wall_s


class CommandSender:
    """Send commands to one vehicle and follow them to their COMMAND_ACK.

    Parameters
    ----------
    link : Link
        The vehicle's link.
    target_system, target_component : int
        The vehicle's MAVLink ids.
    timeout_s : float
        Wall seconds to wait for an ACK before sending again.
    retries : int
        Re-sends before giving up (``NO_ACK``).
    """

    def __init__(
        self,
        link: Link,
        target_system: int,
        target_component: int,
        *,
        timeout_s: float = ACK_TIMEOUT_S,
        retries: int = RETRIES,
    ) -> None:
        self.link = link
        self.target = (int(target_system), int(target_component))
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.pending: dict[int, Pending] = {}

    def send(self, command: Command, purpose: str, *, now: float | None = None,
             **meta: Any) -> tuple[Pending, Outcome | None]:  # fmt: skip
        """Send ``command``; the older command of the same id it replaces ends as SUPERSEDED.

        Returns
        -------
        (Pending, Outcome or None)
            The new command, and the outcome of the one it superseded.
        """
        wall = time.monotonic() if now is None else now
        old = self.pending.pop(command.command, None)
        job = Pending(command, purpose, wall, 1, wall, dict(meta))
        self.link.send(command.message(self.link.mav, *self.target))
        self.pending[command.command] = job
        return job, None if old is None else Outcome(old, "SUPERSEDED", wall)

    def on_ack(self, ack: Any, now: float | None = None) -> Outcome | None:
        """The outcome a COMMAND_ACK settles (None if it answers nothing pending or is partial).

        Parameters
        ----------
        ack : pymavlink COMMAND_ACK
            From the vehicle (its ``target_system``, when set, must be us).
        now : float, optional
            Its arrival (``time.monotonic``).
        """
        wall = time.monotonic() if now is None else now
        to = getattr(ack, "target_system", 0)
        if to not in (0, self.link.source_system) or ack.get_srcSystem() != self.target[0]:
            return None
        job = self.pending.get(int(ack.command))
        if job is None:
            return None
        if ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
            job.last_wall_s = wall  # the vehicle is on it: wait again, do not send again
            return None
        del self.pending[int(ack.command)]
        return Outcome(job, result_name(ack.result), wall)

    def tick(self, now: float | None = None) -> list[Outcome]:
        """Send again what waited ``timeout_s`` for its ACK; the ``NO_ACK`` outcomes of the rest."""
        wall = time.monotonic() if now is None else now
        ended = []
        for cmd_id, job in list(self.pending.items()):
            if wall - job.last_wall_s < self.timeout_s:
                continue
            if job.attempts > self.retries:
                del self.pending[cmd_id]
                ended.append(Outcome(job, "NO_ACK", wall))
                continue
            self.link.send(job.command.message(self.link.mav, *self.target, attempt=job.attempts))
            job.attempts += 1
            job.last_wall_s = wall
        return ended
