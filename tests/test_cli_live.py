"""``geotrack sim-vehicle``, ``sim-target`` and ``track`` as processes on loopback: ephemeral ports,
``--json`` events, a real Ctrl-C (one line, exit 130, each vehicle left loitering), the output
folder (a ``.tlog`` pymavlink reads, ``events.jsonl``, ``metrics.json``); MAVProxy, where
installed, sees a simulated vehicle. Every child process is reaped."""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import DEFAULT_ORIGIN, one_error_line, write_box_city
from geotrack_cli.main import cli
from pymavlink import mavutil
from pyproj import Transformer

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]
LONLAT = Transformer.from_crs("EPSG:32633", "EPSG:4326", always_xy=True)


def default_sigint() -> None:
    """In the child: Ctrl-C as in a terminal's foreground job (see tests/test_interrupt.py)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class Procs:
    """Child processes of one test, each reaped at the end (terminated, then killed); a thread
    per child reads its stdout into a queue of lines."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []
        self.lines: dict[int, queue.Queue] = {}
        self.threads: list[threading.Thread] = []

    def start(self, *args: str, command: list[str] | None = None) -> subprocess.Popen:
        proc = subprocess.Popen(
            command or [sys.executable, "-m", "geotrack_cli", *args],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
            preexec_fn=default_sigint,
        )
        self.procs.append(proc)
        lines: queue.Queue = queue.Queue()
        self.lines[proc.pid] = lines

        def pump() -> None:
            assert proc.stdout is not None
            for line in proc.stdout:
                lines.put(line)
            lines.put(None)

        thread = threading.Thread(target=pump, daemon=True)
        thread.start()
        self.threads.append(thread)
        return proc

    def line(self, proc: subprocess.Popen, timeout_s: float = 120.0) -> str:
        """The next stdout line of ``proc`` (fails on a timeout or when it ended)."""
        try:
            line = self.lines[proc.pid].get(timeout=timeout_s)
        except queue.Empty:
            raise AssertionError("no output within the timeout") from None
        assert line is not None, f"the process ended ({proc.wait()}): {proc.stderr.read()}"
        return line

    def rest(self, proc: subprocess.Popen) -> str:
        """What ``proc`` wrote after the lines already read (it has ended)."""
        out = []
        while (line := self.lines[proc.pid].get(timeout=30)) is not None:
            out.append(line)
        return "".join(out)

    def reap(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.terminate()
        for proc in self.procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=20)
        for thread in self.threads:
            thread.join(10)


def lonlat(x: float, y: float) -> str:
    lon, lat = LONLAT.transform(DEFAULT_ORIGIN[0] + x, DEFAULT_ORIGIN[1] + y)
    return f"{lon:.7f},{lat:.7f}"


@pytest.fixture
def city(tmp_path: Path) -> Path:
    # two low blocks, and four sheds at the corners that make the map (its coverage) 4 km wide
    corners = [(x, y, x + 10, y + 10, 5.0) for x in (-2000, 1990) for y in (-2000, 1990)]
    return write_box_city(
        tmp_path, [(-400, -400, -360, -360, 20.0), (380, 380, 420, 420, 20.0), *corners]
    )


def test_the_three_commands_on_loopback_and_a_real_ctrl_c(tmp_path: Path, city: Path) -> None:
    procs = Procs()
    try:
        vehicles = []
        for sysid, (x, heading) in enumerate([(150.0, "0"), (-150.0, "180")], start=1):
            proc = procs.start(
                "sim-vehicle",
                "--link",
                "udpin:127.0.0.1:0",
                "--sysid",
                str(sysid),
                "--start",
                lonlat(x, 0.0),
                "--alt",
                "120",
                "--heading",
                heading,
                "--mode",
                "LOITER",
                "--speedup",
                "10",
            )
            vehicles.append(proc)
        addresses = [procs.line(p).split(" on ")[-1].strip() for p in vehicles]
        assert all(a.startswith("udpin:127.0.0.1:") and not a.endswith(":0") for a in addresses)
        out = tmp_path / "live"
        track = procs.start(
            "track",
            "--buildings",
            str(city),
            "--strategy",
            "centred",
            "--radius",
            "150",
            "--altitude",
            "120",
            "--speedup",
            "10",
            "--json",
            "--out",
            str(out),
            "--target-source",
            "udp:127.0.0.1:0",
            *[arg for a in addresses for arg in ("--vehicle", "udpout:" + a.split(":", 1)[1])],
        )
        start = json.loads(procs.line(track))
        while start["event"] != "start":
            start = json.loads(procs.line(track))
        source = start["source"]
        assert source.startswith("udp:127.0.0.1:") and not source.endswith(":0")
        procs.start(
            "sim-target",
            "--buildings",
            str(city),
            "--to",
            source,
            "--target",
            lonlat(0.0, 0.0),
            "--target-speed",
            "3",
            "--duration",
            "3000",
            "--speedup",
            "10",
        )
        accepted: set[str] = set()
        while len(accepted) < 2:  # both vehicles flying geotrack's orbit
            event = json.loads(procs.line(track, timeout_s=90))
            assert event["event"] != "safety", event
            if (
                event["event"] == "ack"
                and event["result"] == "ACCEPTED"
                and event["command"] == "DO_REPOSITION"
            ):
                accepted.add(event["vehicle"])
        time.sleep(1.0)
        os.killpg(track.pid, signal.SIGINT)
        track.wait(timeout=120)
        rest = procs.rest(track)
        assert track.stderr is not None
        err = track.stderr.read()
    finally:
        procs.reap()
    assert track.returncode == 130
    assert err == (
        f"geotrack: interrupted: stopped commanding; uav1 loitering at its last "
        f"point, uav2 loitering at its last point; wrote {out}\n"
    )
    events = [json.loads(line) for line in rest.splitlines()]
    stop = [e for e in events if e["event"] == "stop"]
    assert stop and stop[0]["reason"] == "interrupted"
    assert [(e["vehicle"], e["action"], e["result"]) for e in stop[0]["exit"]] == [
        ("uav1", "loiter", "ACCEPTED"),
        ("uav2", "loiter", "ACCEPTED"),
    ]
    assert sorted(p.name for p in out.iterdir()) == [
        "events.jsonl",
        "manifest.json",
        "mavlink.tlog",
        "metrics.json",
    ]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["stop"] == "interrupted" and "centred" in metrics["strategies"]
    log = mavutil.mavlink_connection(str(out / "mavlink.tlog"))
    seen = set()
    while (msg := log.recv_match(blocking=False)) is not None:
        seen.add((msg.get_srcSystem(), msg.get_type()))
    assert {
        (1, "GLOBAL_POSITION_INT"),
        (2, "GLOBAL_POSITION_INT"),
        (1, "COMMAND_ACK"),
        (254, "COMMAND_INT"),
        (254, "HEARTBEAT"),
    } <= seen


def test_bad_connections_and_sources_are_one_line_errors(city: Path) -> None:
    for args, message in [
        (["--vehicle", "bogus"], "no such serial device"),
        (["--vehicle", "udpin:127.0.0.1:99999"], "expected SCHEME:HOST:PORT"),
        (["--vehicle", "udpin:127.0.0.1:0", "--target-source", "tcp:x"], "--target-source"),
        (["--vehicle", "udpin:127.0.0.1:0", "--strategy", "oracle"], "oracle"),
    ]:
        full = ["track", "--buildings", str(city), "--target-source", "udp:127.0.0.1:0", *args]
        # in process (CliRunner: the same error boundary as the installed command)
        assert message in one_error_line(CliRunner().invoke(cli, full))


@pytest.mark.skipif(
    importlib.util.find_spec("MAVProxy") is None,
    reason="MAVProxy is not installed (pip install MAVProxy to run this interop check)",
)
def test_mavproxy_sees_a_simulated_vehicle(tmp_path: Path) -> None:
    procs = Procs()
    try:
        vehicle = procs.start(
            "sim-vehicle",
            "--link",
            "tcpin:127.0.0.1:0",
            "--start",
            "-119.05,40.85",
            "--alt",
            "1330",
            "--mode",
            "GUIDED",
        )
        address = procs.line(vehicle).split(" on ")[-1].strip()
        mavproxy = procs.start(
            command=[
                sys.executable,
                "-m",
                "MAVProxy.mavproxy",
                "--master",
                "tcp:" + address.split(":", 1)[1],
                "--daemon",
                "--non-interactive",
                "--logfile",
                str(tmp_path / "mav.tlog"),
            ]
        )
        lines: list[str] = []
        while not any("Mode GUIDED" in x for x in lines):
            lines.append(procs.line(mavproxy, timeout_s=60))
    finally:
        with contextlib.suppress(Exception):
            procs.reap()
    text = "".join(lines)
    assert "Detected vehicle 1:1" in text and "ARMED" in text, text
