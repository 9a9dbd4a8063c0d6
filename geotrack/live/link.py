"""One MAVLink link (:class:`Link`): a pymavlink connection, its traffic logged, bad bytes counted;
and the watch on a peer's heartbeat (:class:`HeartbeatWatch`).

Connection strings are pymavlink's (``udpin:HOST:PORT`` listens, ``udpout:HOST:PORT``
sends first, ``tcp:HOST:PORT`` connects, ``tcpin:HOST:PORT`` accepts) or a serial
device with its baud rate, ``/dev/ttyUSB0,57600`` (MAVProxy's form). Port 0 of an
``udpin``/``tcpin`` link is an ephemeral port: :attr:`Link.address` names the one
bound. Everything speaks MAVLink 2 with the ``ardupilotmega`` dialect (which holds
the common messages PX4 uses).

Reading never blocks and never raises: frames that do not parse (bad CRC, bytes
that are not MAVLink) are counted in :attr:`Link.bad`, socket errors in
:attr:`Link.errors` (and the link may be re-opened, :meth:`Link.reopen`).
"""

from __future__ import annotations

import contextlib
import os
import socket
import time
from typing import Any

from geotrack.errors import InputError
from geotrack.live.tlog import TlogWriter

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink picks its wire protocol
from pymavlink import mavutil  # noqa: E402

mavutil.set_dialect("ardupilotmega")
#: The pymavlink dialect module: message classes and every MAVLink enum.
mavlink: Any = mavutil.mavlink

#: Seconds without a HEARTBEAT after which a link counts as lost.
LINK_TIMEOUT_S = 3.0
#: Most messages one :meth:`Link.poll` reads (the rest wait for the next).
MAX_POLL_MESSAGES = 500
#: Receive buffer asked for on every socket (bytes).
RECEIVE_BUFFER = 4 << 20

_SCHEMES = ("udpin:", "udpout:", "tcp:", "tcpin:")


def parse_address(address: str) -> tuple[str, int]:
    """``(device, baud)`` of a connection string; the baud only matters for a serial device.

    >>> parse_address("udpin:127.0.0.1:14550")
    ('udpin:127.0.0.1:14550', 57600)
    >>> parse_address("/dev/ttyUSB0,115200")
    ('/dev/ttyUSB0', 115200)
    """
    text = address.strip()
    if text.startswith(_SCHEMES):
        host_port = text.split(":", 1)[1]
        host, sep, port = host_port.rpartition(":")
        if not sep or not host or not port.isdigit() or int(port) > 65535:
            raise InputError(f"{address!r}: expected SCHEME:HOST:PORT (e.g. udpin:127.0.0.1:14550)")
        return text, 57600
    device, sep, baud = text.partition(",")
    if not device or (sep and not baud.isdigit()):
        raise InputError(
            f"{address!r}: not a connection (udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
            "tcpin:HOST:PORT or a serial device DEVICE,BAUD)"
        )
    return device, int(baud) if baud else 57600


def roomy(sock: object) -> None:
    """Ask for a large receive buffer on a socket (:data:`RECEIVE_BUFFER` bytes; the system may
    cap it): a burst of telemetry while the loop is busy must wait, not be dropped."""
    if isinstance(sock, socket.socket):
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)


class Link:
    """A MAVLink connection that logs what passes, counts what is bad and can be re-opened.

    Parameters
    ----------
    address : str
        Connection string (see the module docstring).
    source_system, source_component : int
        Our MAVLink system and component ids.
    tlog : TlogWriter, optional
        Where every frame received and sent is logged.
    name : str
        What messages call the link (``"--vehicle udpout:..."``).

    Raises
    ------
    InputError
        The connection cannot be opened (no such device, port in use, refused).
    """

    def __init__(
        self,
        address: str,
        *,
        source_system: int,
        source_component: int,
        tlog: TlogWriter | None = None,
        name: str = "link",
    ) -> None:
        self.given = address
        self.device, self.baud = parse_address(address)
        self.source_system, self.source_component = source_system, source_component
        self.tlog = tlog
        self.name = name
        self.received = self.sent = self.bad = self.errors = 0
        self.last_error = ""
        self.conn: Any = self._open()

    def _open(self) -> Any:
        if not self.device.startswith(_SCHEMES) and not os.path.exists(self.device):
            raise InputError(
                f"{self.name} {self.given!r}: no such serial device (a network link is "
                "udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or tcpin:HOST:PORT)"
            )
        try:
            conn = mavutil.mavlink_connection(
                self.device,
                baud=self.baud,
                source_system=self.source_system,
                source_component=self.source_component,
                retries=1,
                reconnect_delay=0.1,
            )
        except Exception as exc:  # OSError, serial errors, pymavlink's own
            raise InputError(f"{self.name} {self.given}: cannot open the link ({exc})") from None
        roomy(getattr(conn, "port", None))
        return conn

    @property
    def mav(self) -> Any:
        """The pymavlink ``MAVLink`` object (message encoders)."""
        return self.conn.mav

    @property
    def address(self) -> str:
        """The connection string, with the port bound when port 0 was asked for."""
        port = getattr(self.conn, "listen", None) or getattr(self.conn, "port", None)
        if self.device.startswith(("udpin:", "tcpin:")) and isinstance(port, socket.socket):
            host, bound = port.getsockname()[:2]
            return f"{self.device.split(':', 1)[0]}:{host}:{bound}"
        return self.given

    @property
    def reopenable(self) -> bool:
        """Whether re-opening can bring a lost peer back (TCP and serial; UDP needs nothing)."""
        return not self.device.startswith(("udpin:", "udpout:", "tcpin:"))

    def poll(self, limit: int = MAX_POLL_MESSAGES) -> list[Any]:
        """The messages that arrived since the last poll (never blocks, never raises).

        Parameters
        ----------
        limit : int
            Most messages to return.

        Returns
        -------
        list of pymavlink messages
            Well-formed messages, in arrival order (each logged to the tlog);
            bad frames are counted in :attr:`bad`, socket errors in :attr:`errors`.
        """
        out: list[Any] = []
        while len(out) < limit:
            try:
                msg = self.conn.recv_msg()
            except (OSError, ValueError, EOFError) as exc:
                self.errors += 1
                self.last_error = str(exc)
                break
            except Exception:  # a parser failure on bytes that are not MAVLink
                self.bad += 1
                continue
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                self.bad += 1
                continue
            self.received += 1
            if self.tlog is not None:
                self.tlog.write(msg, getattr(msg, "_timestamp", None))
            out.append(msg)
        return out

    def send(self, message: Any) -> bool:
        """Send one message (packed by pymavlink) and log it; False when the socket refused it."""
        try:
            self.conn.mav.send(message)
        except (OSError, ValueError) as exc:
            self.errors += 1
            self.last_error = str(exc)
            return False
        self.sent += 1
        if self.tlog is not None:
            self.tlog.write(message)
        return True

    def send_heartbeat(self, mav_type: int, autopilot: int, base_mode: int = 0,
                       custom_mode: int = 0, status: int | None = None) -> bool:  # fmt: skip
        """Send a HEARTBEAT (``status`` default ``MAV_STATE_ACTIVE``)."""
        state = mavlink.MAV_STATE_ACTIVE if status is None else status
        msg = self.mav.heartbeat_encode(mav_type, autopilot, base_mode, custom_mode, state)
        return self.send(msg)

    def reopen(self) -> bool:
        """Close and open the connection again (TCP, serial); False when it is still down."""
        try:
            self.conn.close()
        except Exception:  # a connection that is already broken may fail to close
            pass
        try:
            self.conn = self._open()
        except InputError as exc:
            self.errors += 1
            self.last_error = str(exc)
            return False
        return True

    def close(self) -> None:
        """Close the connection."""
        try:
            self.conn.close()
        except Exception:  # closing a broken socket or port
            pass


class HeartbeatWatch:
    """Whether a peer's HEARTBEATs keep coming: lost after ``timeout_s`` wall seconds without one.

    Parameters
    ----------
    timeout_s : float
        Wall seconds without a HEARTBEAT that make the peer lost.

    Examples
    --------
    >>> watch = HeartbeatWatch(3.0)
    >>> watch.update(0.0), watch.beat(0.0), watch.update(2.0), watch.update(3.5)
    (None, 'found', None, 'lost')
    >>> watch.beat(4.0), watch.lost
    ('restored', False)
    """

    def __init__(self, timeout_s: float = LINK_TIMEOUT_S) -> None:
        self.timeout_s = float(timeout_s)
        self.last_s: float | None = None
        self.lost = False

    def beat(self, wall_s: float | None = None) -> str | None:
        """A HEARTBEAT arrived: ``"found"`` the first time, ``"restored"`` after a loss."""
        now = time.monotonic() if wall_s is None else wall_s
        first, was_lost = self.last_s is None, self.lost
        self.last_s, self.lost = now, False
        return "found" if first else "restored" if was_lost else None

    def update(self, wall_s: float | None = None) -> str | None:
        """``"lost"`` once when the last HEARTBEAT is older than the timeout, else None."""
        now = time.monotonic() if wall_s is None else wall_s
        if self.last_s is None or self.lost or now - self.last_s <= self.timeout_s:
            return None
        self.lost = True
        return "lost"

    def silent_s(self, wall_s: float | None = None) -> float:
        """Wall seconds since the last HEARTBEAT (inf before the first)."""
        now = time.monotonic() if wall_s is None else wall_s
        return float("inf") if self.last_s is None else now - self.last_s
