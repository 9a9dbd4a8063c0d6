"""The ``geotrack`` package namespace: public names imported lazily (PEP 562)."""

from __future__ import annotations

import subprocess
import sys

import pytest

import geotrack


def test_public_names_resolve_to_their_modules():
    from geotrack.planner import plan
    from geotrack.sensor import Sensor
    from geotrack.world import World

    assert geotrack.plan is plan and geotrack.World is World and geotrack.Sensor is Sensor
    assert set(geotrack.__all__) <= set(dir(geotrack))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        geotrack.nope  # noqa: B018


def test_light_modules_and_command_help_do_not_load_open3d():
    # `geotrack plan --help` must not pay for Open3D: geotrack.errors, the CLI
    # options and the plan command import without it
    code = (
        "import sys, geotrack.errors, geotrack_cli.options, geotrack_cli.map_options, "
        "geotrack_cli.planner_options, geotrack_cli.plan; "
        "print('open3d' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
