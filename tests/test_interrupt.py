"""Interrupts, "one line, always": a real Ctrl-C prints only ``geotrack: interrupted``.

The command runs in its own session and the SIGINT goes to the whole process
group, as a terminal sends it (Dask's worker processes included). The signal
is sent once the work has visibly started (a checkpoint or the output lock has
appeared), so the tests do not depend on timing. Afterwards nothing is
half-written: no staging folder, no lock, only complete checkpoints.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import write_box_city

pytestmark = pytest.mark.slow


def default_sigint() -> None:
    """In the child before exec: Ctrl-C as in a terminal's foreground job.

    A suite started in the background of a shell without job control
    (``make test &``) inherits SIGINT ignored, and a Python started with SIGINT
    ignored never raises KeyboardInterrupt; the user's terminal is not like that.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(args: list[str]) -> subprocess.Popen:
    """``geotrack ARGS`` in a new session (its own process group)."""
    return subprocess.Popen(
        [sys.executable, "-m", "geotrack_cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=default_sigint,
    )


def wait_for(proc: subprocess.Popen, pattern: str, folder: Path, timeout_s: float = 300) -> None:
    """Wait until a file matching ``pattern`` exists in ``folder`` (the process still running)."""
    deadline = time.monotonic() + timeout_s
    while not list(folder.glob(pattern)):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, f"no {pattern} after {timeout_s} s"
        time.sleep(0.02)


def interrupt(proc: subprocess.Popen) -> tuple[int, str]:
    """Ctrl-C to the process group; the exit status and stderr."""
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


def test_ctrl_c_during_a_monte_carlo_prints_one_line_and_keeps_whole_checkpoints(
    tmp_path: Path,
) -> None:
    out = tmp_path / "mc"
    proc = start(["montecarlo", "--workers", "1", "--chunk", "1", "--scenarios", "200",
                  "--out", str(out)])  # fmt: skip
    wait_for(proc, "parts/part-*.parquet", out)
    code, err = interrupt(proc)
    assert code == 130 and err == "geotrack: interrupted\n"
    # nothing half-written: the checkpoints only, each whole; no staging folder, no lock
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mc"]
    names = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    assert "run.json" in names and all(
        n == "run.json" or (n.startswith("parts/part-") and n.endswith(".parquet")) for n in names
    )
    done = pd.concat([pd.read_parquet(out / n) for n in names if n != "run.json"])
    assert len(done) >= 1 and done["status"].eq("ok").all()
    assert json.loads((out / "run.json").read_text())["n_scenarios"] == 200
    # (that --resume continues from such checkpoints: tests/test_montecarlo.py)


def test_ctrl_c_during_a_simulation_prints_one_line_and_writes_nothing(tmp_path: Path) -> None:
    boxes = np.array([[40, -30, 70, 30, 25.0], [-700, -700, -690, -690, 5.0],
                      [690, 690, 700, 700, 5.0]])  # fmt: skip
    city = write_box_city(tmp_path, boxes)
    before = city.read_bytes()
    out = tmp_path / "sim"
    proc = start(["simulate", "--buildings", str(city), "--duration", "3000", "--out", str(out)])
    wait_for(proc, ".sim.lock", tmp_path)  # the run holds its output: loading or simulating
    code, err = interrupt(proc)
    assert code == 130 and err == "geotrack: interrupted\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["city.geojson"]
    assert city.read_bytes() == before


def test_ctrl_c_inside_an_extensions_import_is_an_interruption() -> None:
    """A Ctrl-C while Open3D's pybind11 module initialises comes out as ``ImportError:
    initialization failed`` raised from the KeyboardInterrupt; it is an interruption (one
    line, 130), not an internal error, and Open3D's exit handlers do not change the status."""
    code = (
        "from geotrack_cli.main import cli\n"
        "@cli.command('boom')\n"
        "def boom():\n"
        "    try:\n"
        "        raise KeyboardInterrupt\n"
        "    except KeyboardInterrupt as stop:\n"
        "        raise ImportError('initialization failed') from stop\n"
        "cli(['boom'], prog_name='geotrack')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert (done.returncode, done.stderr, done.stdout) == (130, "geotrack: interrupted\n", "")
