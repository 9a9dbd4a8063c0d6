"""Progress bars: on a terminal (a pseudo-terminal here), never in a pipe, never with --quiet.

The commands run as subprocesses with stderr attached to a pty (what a user's
terminal is), or in process through CliRunner, whose stderr is a pipe (what CI and
``2> file`` are). tqdm draws its bars
with carriage returns and a ``|`` frame; their labels name the step
(``loading``, ``planning``, ``simulating <strategy>``, ``visibility``).
"""

from __future__ import annotations

import fcntl
import os
import pty
import re
import select
import struct
import subprocess
import sys
import termios
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import write_box_city, write_coverage
from geotrack_cli.main import cli

GEOTRACK = str(Path(sys.executable).with_name("geotrack"))
BOXES = np.array([[40, -5, 60, 5, 20.0], [-300, -300, -280, -280, 10.0], [250, 250, 270, 270, 8.0]])
TARGET = "15.0,40.6506"  # lon/lat of the local origin (UTM 33N, E 500 000 m, N 4 500 000 m)


def run_on_pty(args: list[str]) -> tuple[int, str]:
    """Run ``geotrack ARGS`` with stderr on a pseudo-terminal; its exit code and what it drew."""
    master, slave = pty.openpty()
    # a terminal of 30 rows x 120 columns (a new pty has 0 x 0: tqdm would draw nothing)
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 120, 0, 0))
    proc = subprocess.Popen(
        [GEOTRACK, *args], stdout=subprocess.DEVNULL, stderr=slave, stdin=subprocess.DEVNULL
    )
    os.close(slave)
    chunks = []
    while True:
        ready, _, _ = select.select([master], [], [], 120)
        if not ready:
            proc.kill()
            raise AssertionError("no output for 120 s")
        try:
            data = os.read(master, 4096)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    return proc.wait(timeout=60), b"".join(chunks).decode("utf-8", "replace")


def run_in_pipe(args: list[str]) -> tuple[int, str]:
    """Run ``geotrack ARGS`` in process (CliRunner: stderr is a pipe, not a terminal)."""
    result = CliRunner().invoke(cli, args)
    return result.exit_code, result.stderr


@pytest.fixture(scope="module")
def city(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three boxes in empty surroundings, known everywhere (``known.geojson`` beside them)."""
    folder = tmp_path_factory.mktemp("city")
    write_coverage(folder)
    return write_box_city(folder, BOXES)


def plan_args(city: Path, out: Path, *extra: str) -> list[str]:
    return [
        "plan", "--buildings", str(city), "--target", TARGET, "--n-ground", "300",
        "--n-theta", "36", "--coverage", str(city.with_name("known.geojson")), "--out", str(out),
        *extra,
    ]  # fmt: skip


def test_plan_draws_bars_on_a_terminal_only(city: Path, tmp_path: Path) -> None:
    code, drawn = run_on_pty(plan_args(city, tmp_path / "tty"))
    assert code == 0, drawn
    assert "loading city.geojson" in drawn and "planning" in drawn
    assert "\r" in drawn and "|" in drawn  # a tqdm bar, redrawn in place
    code, err = run_in_pipe(plan_args(city, tmp_path / "pipe"))
    assert code == 0, err
    assert err == ""  # nothing but the bars would go to stderr
    code, drawn = run_on_pty(plan_args(city, tmp_path / "quiet", "--quiet"))
    assert code == 0, drawn
    assert "planning" not in drawn and "loading" not in drawn


@pytest.mark.slow
def test_simulate_names_each_strategy_and_visibility_counts(city: Path, tmp_path: Path) -> None:
    args = ["simulate", "--buildings", str(city), "--target", TARGET, "--duration", "10",
            "--n-ground", "200", "--strategies", "centred,paper",
            "--out", str(tmp_path / "s")]  # fmt: skip
    code, drawn = run_on_pty(args)
    assert code == 0, drawn
    assert "simulating centred" in drawn and "simulating paper" in drawn
    code, err = run_in_pipe([*args[:-1], str(tmp_path / "s2")])
    assert code == 0 and "simulating" not in err
    vis = ["visibility", "--buildings", str(city), "--centre", TARGET, "--radius", "100",
           "--altitude", "80", "--resolution", "5", "--out", str(tmp_path / "v.tif")]  # fmt: skip
    code, drawn = run_on_pty(vis)
    assert code == 0, drawn
    assert re.search(r"visibility: +\d+%\|", drawn)  # a bar, counting its steps
    code, drawn = run_on_pty([*vis, "-q"])
    assert code == 0 and "visibility:" not in drawn


@pytest.mark.slow
def test_simulate_runs_counts_the_runs_unless_quiet(city: Path, tmp_path: Path) -> None:
    args = ["simulate", "--buildings", str(city), "--target", TARGET, "--duration", "10",
            "--strategies", "centred", "--runs", "2", "--workers", "1"]  # fmt: skip
    code, drawn = run_on_pty([*args, "--out", str(tmp_path / "tty")])
    assert code == 0, drawn
    assert re.search(r"evaluating: +\d+%\|.*\| 2/2 ", drawn)  # a bar counting the runs
    code, drawn = run_on_pty([*args, "--out", str(tmp_path / "quiet"), "--quiet"])
    assert code == 0, drawn
    assert "evaluating" not in drawn and "loading" not in drawn
