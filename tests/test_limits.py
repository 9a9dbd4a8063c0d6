"""Limits, "finite or refused": the field checks, the limits and the memory budget.

Every configuration object checks its fields when it is made, with the same
message whatever the caller (library, CLI, ``montecarlo --set``).
"""

from __future__ import annotations

import dataclasses
import math
import re

import pytest

from geotrack.closedloop import SimConfig
from geotrack.closedloop.flight import FixedWing, Guidance
from geotrack.config import PlanConfig
from geotrack.errors import InputError, fmt_number
from geotrack.experiments.montecarlo import RunSpec
from geotrack.experiments.scenarios import ScenarioParams
from geotrack.limits import (
    DEFAULT_MEMORY_BUDGET_BYTES,
    MAX_SIM_STEPS,
    check_integer,
    check_memory,
    check_number,
    format_bytes,
    memory_budget,
)
from geotrack.planner.checks import check_resources, plan_memory_bytes
from geotrack.sensor import Sensor

BAD_FLOATS = [math.nan, math.inf, -math.inf]


def float_fields(cls: type, instance: object) -> list[str]:
    """Fields of ``cls`` whose value on ``instance`` is a float (the ones NaN must not pass)."""
    return [
        f.name
        for f in dataclasses.fields(cls)
        if isinstance(getattr(instance, f.name), float) and f.name != "min_separation_deg"
    ]


def test_fmt_number_rounds_and_never_prints_300_digits() -> None:
    assert fmt_number(150.0) == "150"
    assert fmt_number(-119.05) == "-119.05"
    assert fmt_number(1e300) == "1e+300"
    assert fmt_number(4_500_000.123456789) == "4500000.123457"
    assert fmt_number(1e-12) == "1e-12"
    assert [fmt_number(v) for v in BAD_FLOATS] == ["nan", "inf", "-inf"]
    assert fmt_number(-0.0) == "0"


@pytest.mark.parametrize(
    ("text", "size"),
    [("4G", 4 * 2**30), ("512M", 512 * 2**20), ("1.5GiB", int(1.5 * 2**30)), ("1000", 1000)],
)
def test_memory_budget_from_the_environment(monkeypatch, text: str, size: int) -> None:
    monkeypatch.setenv("GEOTRACK_MEMORY_BUDGET", text)
    assert memory_budget() == size


def test_memory_budget_default_and_bad_values(monkeypatch) -> None:
    monkeypatch.delenv("GEOTRACK_MEMORY_BUDGET", raising=False)
    assert memory_budget() == DEFAULT_MEMORY_BUDGET_BYTES == 4 * 2**30
    for bad in ("lots", "-1G", "0", "nanG"):
        monkeypatch.setenv("GEOTRACK_MEMORY_BUDGET", bad)
        with pytest.raises(InputError, match="GEOTRACK_MEMORY_BUDGET"):
            memory_budget()


def test_check_memory_says_what_is_needed_and_what_fits(monkeypatch) -> None:
    monkeypatch.setenv("GEOTRACK_MEMORY_BUDGET", "1M")
    check_memory(2**20, "exactly the budget")
    with pytest.raises(InputError) as info:
        check_memory(3 * 2**30, "a thing", "at most 2 things fit", params=("n",))
    assert str(info.value) == (
        "a thing needs about 3 GiB of memory, more than the budget of 1 MiB "
        "(set GEOTRACK_MEMORY_BUDGET to change it); at most 2 things fit"
    )
    assert info.value.params == ("n",)
    assert format_bytes(512) == "512 B" and format_bytes(1536) == "1.5 kiB"


@pytest.mark.parametrize("value", [*BAD_FLOATS, "12", None, True])
def test_check_number_refuses_non_finite_and_non_numbers(value: object) -> None:
    with pytest.raises(InputError, match=r"^x must be finite and > 0, got ") as info:
        check_number("x", value, low=0.0, low_open=True)
    assert info.value.params == ("x",)


def test_check_number_bounds() -> None:
    check_number("x", 0.0, low=0.0)
    check_number("x", None, low=0.0, optional=True)
    with pytest.raises(InputError, match=r"x must be finite and > 0 and <= 10, got 0"):
        check_number("x", 0.0, low=0.0, low_open=True, high=10.0)
    with pytest.raises(InputError, match=r"x must be finite and > 0 and <= 10, got 10.5"):
        check_number("x", 10.5, low=0.0, low_open=True, high=10.0)
    with pytest.raises(InputError, match=r"^a: n must be an integer >= 1, got 2.5$"):
        check_integer("n", 2.5, low=1, where="a: ")
    with pytest.raises(InputError, match=r"n must be an integer >= 1, got True"):
        check_integer("n", True, low=1)


@pytest.mark.parametrize("name", float_fields(PlanConfig, PlanConfig()))
@pytest.mark.parametrize("value", BAD_FLOATS)
def test_every_float_field_of_plan_config_refuses_nan_and_inf(name: str, value: float) -> None:
    with pytest.raises(InputError, match=rf"^{name} must be finite") as info:
        PlanConfig(**{name: value})
    assert name in info.value.params


@pytest.mark.parametrize(
    ("cls", "where"),
    [(SimConfig, ""), (FixedWing, "aircraft: "), (Guidance, "guidance: "), (ScenarioParams, "")],
)
@pytest.mark.parametrize("value", BAD_FLOATS)
def test_every_float_field_of_the_other_configs_refuses_nan_and_inf(
    cls: type, where: str, value: float
) -> None:
    names = float_fields(cls, cls())
    assert names  # the parametrisation would be empty otherwise
    for name in names:
        with pytest.raises(InputError, match=rf"{name} must be finite"):
            cls(**{name: value})


def test_tuple_fields_refuse_non_finite_members() -> None:
    with pytest.raises(InputError, match="wind_xy must be finite"):
        SimConfig(wind_xy=(0.0, math.nan))
    with pytest.raises(InputError, match="scenario parameter side_m must be finite"):
        ScenarioParams(side_m=(12.0, math.inf))
    with pytest.raises(InputError, match="radius_range_m must be"):
        PlanConfig(radius_range_m=(100.0, math.nan))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"n_uavs": 5, "n_theta": 4}, "n_uavs (5) must be <= n_theta (4)"),
        ({"seed": -1}, "seed must be an integer >= 0, got -1"),
        ({"radius_m": 1e-9}, "radius_m must be finite and >= 10 and <= 10000, got 1e-09"),
        ({"radius_m": 1e7}, "radius_m must be finite and >= 10 and <= 10000, got 10000000"),
        ({"clearance_m": 1e9}, "clearance_m must be finite and >= 0 and <= 2000, got 1e+09"),
        ({"n_theta": 10_000_000}, "n_theta must be an integer >= 4 and <= 3600"),
        ({"n_ground": 0}, "n_ground must be an integer >= 1 and <= 1000000, got 0"),
        ({"n_uavs": 4, "min_separation_deg": 100.0}, "at most 90 degrees fits"),
        ({"target_speed_mps": 1e6}, "target region's radius) must be <= 10000 m"),
    ],
)
def test_plan_config_domains(change: dict, message: str) -> None:
    with pytest.raises(InputError, match=re.escape(message)):
        PlanConfig(**change)


def test_a_replaced_config_is_checked_again() -> None:
    with pytest.raises(InputError, match="n_ground"):
        PlanConfig().replace(n_ground=-3)


def test_default_separation_is_a_quarter_of_the_even_spacing() -> None:
    for n in (1, 2, 3, 7, 72):
        c = PlanConfig(n_uavs=n)
        assert c.min_separation == pytest.approx(360.0 / (4 * n))
        assert c.min_gap_waypoints == max(1, math.ceil(72 / (4 * n)))
        assert n * c.min_gap_waypoints <= c.n_theta
    assert PlanConfig(n_uavs=2, min_separation_deg=50.0).min_gap_waypoints == 10  # 50/5 = 10
    assert PlanConfig(n_uavs=2, min_separation_deg=51.0).min_gap_waypoints == 11  # rounded up


def test_sim_config_steps_are_bounded() -> None:
    SimConfig(duration_s=86_400.0, dt_s=0.5)
    with pytest.raises(InputError, match="duration_s must be finite and > 0 and <= 86400"):
        SimConfig(duration_s=1e9)
    with pytest.raises(InputError, match=f"at most {MAX_SIM_STEPS:,} fit"):
        SimConfig(duration_s=86_400.0, dt_s=0.01)


def test_run_spec_checks_its_planner_settings_like_plan_config() -> None:
    for settings in ({"radius_m": math.nan}, {"radius_m": math.inf}, {"radius_m": -5.0}):
        with pytest.raises(InputError) as mc:
            RunSpec(n_scenarios=3, config=settings)
        with pytest.raises(InputError) as direct:
            PlanConfig(**settings)
        assert str(mc.value) == f"config: {direct.value}"
        assert mc.value.params == ("config",)
    with pytest.raises(InputError, match="config: n_ground must be an integer >= 1"):
        RunSpec(n_scenarios=3, config={"n_ground": 0})
    with pytest.raises(InputError, match=r"config: n_uavs \(5\) must be <= n_theta \(4\)") as info:
        RunSpec(n_scenarios=3, n_uavs=5, config={"n_theta": 4})
    assert info.value.params == ("config", "n_uavs")


def test_the_plan_memory_estimate_grows_with_every_size_and_refuses_what_does_not_fit(
    monkeypatch,
) -> None:
    base = PlanConfig(n_uavs=2, method="global")
    estimate = plan_memory_bytes(base)
    limited = {"sensor": Sensor(max_range_m=1e3)}
    for change in ({"n_theta": 144}, {"n_ground": 2000}, {"radius_m": 300.0}, limited):
        assert plan_memory_bytes(base.replace(**change)) > estimate
    monkeypatch.delenv("GEOTRACK_MEMORY_BUDGET", raising=False)
    check_resources(base)  # the defaults fit easily
    big = base.replace(n_theta=3600, n_ground=1_000_000)
    with pytest.raises(InputError, match=r"at most n_ground = (\d+) fits") as info:
        check_resources(big)
    fits = int(info.value.args[0].rsplit("n_ground = ", 1)[1].split()[0])
    assert plan_memory_bytes(big.replace(n_ground=fits)) <= memory_budget()
    assert plan_memory_bytes(big.replace(n_ground=fits + 1)) > memory_budget()
    check_resources(big.replace(n_ground=fits))


def test_the_raster_budget_is_the_one_memory_budget(monkeypatch, tmp_path) -> None:
    from conftest import write_dem

    from geotrack.io.rasters import read_dem

    path = write_dem(tmp_path, lambda x, y: 10.0 + 0 * x, (0, 0, 500, 500))
    monkeypatch.setenv("GEOTRACK_MEMORY_BUDGET", "1000")
    with pytest.raises(InputError, match="dem.tif: the DEM window is 50 x 50 cells"):
        read_dem(path)
    monkeypatch.setenv("GEOTRACK_MEMORY_BUDGET", "1G")
    assert read_dem(path).z.shape == (50, 50)


def test_the_infeasibility_search_is_bounded_whatever_the_clearance(monkeypatch) -> None:
    import geopandas as gpd
    import numpy as np
    import shapely

    from geotrack.planner import checks
    from geotrack.world import World

    origin = np.array([500_000.0, 4_500_000.0])
    boxes = [(95, -5, 105, 5, 35.0), (-300, 250, -290, 260, 50.0)]
    geoms = [shapely.box(*(np.array(b[:4]) + np.tile(origin, 2))) for b in boxes]
    gdf = gpd.GeoDataFrame({"height_m": [b[4] for b in boxes]}, geometry=geoms, crs="EPSG:32633")
    world = World.from_geodataframe(gdf)
    sizes: list[int] = []
    surface = world.surface_z

    def counted(x, y):
        sizes.append(np.size(x))
        return surface(x, y)

    monkeypatch.setattr(world, "surface_z", counted)
    # within 10 m of the 100 m circle: the 35 m box only; within 1e9 m: the whole map
    assert checks.highest_surface_near(world, origin, 100.0, 10.0) == pytest.approx(35.0)
    assert checks.highest_surface_near(world, origin, 100.0, 1e9) == pytest.approx(50.0)
    assert max(sizes) <= checks.BAND_CHUNK + 2 * np.pi * 1e3  # chunks (plus one ring)
    assert sum(sizes) <= 2 * checks.BAND_POINTS
