"""report.html in a real browser: headless Debian Chromium (SwiftShader WebGL) through Playwright.

The demo's report (a plan, two target walks flown by two strategies) is opened
from ``file://``: nothing may be requested beyond the file itself (and the
``blob:`` of MapLibre's worker, made in the page), no console error, a WebGL
canvas that is not blank, the time slider moving the UAV markers to the
positions ``tracks.geojson`` gives for that time, and a layer switch hiding
its layer. Playwright uses ``/usr/bin/chromium`` (installed by ``make test``'s
set-up); it never downloads a browser.
"""

from __future__ import annotations

import io
import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from geotrack_cli.main import cli

from geotrack.report.page import HEADLESS_CHROMIUM_ARGS

CHROMIUM = Path("/usr/bin/chromium")
#: Schemes a self-contained page may load: itself, and what it makes in memory.
LOCAL_SCHEMES = ("data:", "blob:")


@pytest.fixture(scope="module")
def demo_report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("demo") / "demo"
    args = ["demo", "--out", out, "--loop", "20", "--loop-runs", "2", "--n-ground", "150"]
    r = CliRunner().invoke(cli, [str(a) for a in args])
    assert r.exit_code == 0, r.output
    assert f"report   {out / 'report.html'}" in r.output  # the console names the page
    return out


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[object]:
    sync_api = pytest.importorskip(
        "playwright.sync_api",
        reason="Playwright for Python is not installed (pip install -e '.[dev]')",
    )
    if not CHROMIUM.is_file() or shutil.which(str(CHROMIUM)) is None:
        pytest.skip("Debian chromium is not installed (make test installs it as root with apt-get)")
    profile = tmp_path_factory.mktemp("chromium-profile")
    with sync_api.sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            str(profile), executable_path=str(CHROMIUM), headless=True,
            args=list(HEADLESS_CHROMIUM_ARGS), viewport={"width": 1280, "height": 900},
        )  # fmt: skip
        yield context
        context.close()


@pytest.fixture(scope="module")
def page(browser: object, demo_report: Path) -> Iterator[tuple[object, dict]]:
    """The demo's report, loaded, with what it requested and logged."""
    yield from opened(browser, demo_report / "report.html")


def opened(browser: object, path: Path) -> Iterator[tuple[object, dict]]:
    """The page at ``path`` loaded from disk (anything else refused), with what it requested
    and logged; closed when the generator is."""
    url = path.as_uri()
    log: dict = {"requests": [], "refused": [], "console": [], "errors": []}
    pg = browser.new_page()  # type: ignore[attr-defined]

    def route(r: object) -> None:
        req = r.request  # type: ignore[attr-defined]
        if req.url == url or req.url.startswith(LOCAL_SCHEMES):
            r.continue_()  # type: ignore[attr-defined]
        else:
            log["refused"].append(req.url)
            r.abort()  # type: ignore[attr-defined]

    pg.route("**/*", route)
    pg.on("request", lambda req: log["requests"].append(req.url))
    pg.on("console", lambda m: log["console"].append((m.type, m.text)))
    pg.on("pageerror", lambda e: log["errors"].append(str(e)))
    pg.goto(url)
    pg.wait_for_function("window.geotrackReport && window.geotrackReport.ready", timeout=90_000)
    yield pg, log
    pg.close()


def _idle(pg: object) -> None:
    """Wait until the map has drawn everything it was given."""
    pg.evaluate(  # type: ignore[attr-defined]
        "() => new Promise(r => { const m = window.geotrackReport.map;"
        " m.triggerRepaint(); m.once('idle', () => r(true)); })"
    )


def _map_pixels(pg: object) -> np.ndarray:
    from PIL import Image

    png = pg.locator("#map canvas").screenshot()  # type: ignore[attr-defined]
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def test_opens_from_disk_without_any_request_and_without_errors(page: tuple, demo_report: Path):
    pg, log = page
    url = (demo_report / "report.html").as_uri()
    assert log["refused"] == []
    assert all(u == url or u.startswith(LOCAL_SCHEMES) for u in log["requests"]), log["requests"]
    assert url in log["requests"]
    assert [m for m in log["console"] if m[0] == "error"] == [] and log["errors"] == []
    assert pg.evaluate("window.geotrackReport.map.getCanvas().getContext('webgl2') !== null")


def test_the_webgl_canvas_is_not_blank(page: tuple):
    pg, _ = page
    _idle(pg)
    px = _map_pixels(pg)
    background = np.array([0xE8, 0xE6, 0xE1])
    drawn = np.abs(px - background).sum(axis=2) > 30
    assert drawn.mean() > 0.15, f"only {drawn.mean():.1%} of the map is drawn"
    assert len(np.unique(px.reshape(-1, 3), axis=0)) > 200  # buildings, ground, raster, tracks
    assert px.std() > 20


def _expected_uavs(tracks: Path, strategy: str, run: int, t: float) -> list[list[float]]:
    """Each UAV's lon, lat at time ``t`` in tracks.geojson (a logged time)."""
    doc = json.loads(tracks.read_text())
    found = {}
    for f in doc["features"]:
        p = f["properties"]
        if p["strategy"] == strategy and p["run"] == run and p["vehicle"].startswith("uav"):
            k = p["times_s"].index(t)
            found[int(p["vehicle"][3:])] = f["geometry"]["coordinates"][k][:2]
    return [found[i] for i in sorted(found)]


def test_the_time_slider_moves_the_uavs_to_the_tracks(page: tuple, demo_report: Path):
    pg, _ = page
    flight = pg.evaluate(
        "(() => { const f = window.geotrackReport.flight;"
        " return {run: f.run, strategy: f.strategy, n: f.times.length}; })()"
    )
    seen_positions = []
    for frame in (0, flight["n"] // 2, flight["n"] - 1):
        pg.locator("#time").fill(str(frame))  # what a user's drag does: an input event
        _idle(pg)
        t = pg.evaluate(f"window.geotrackReport.times()[{frame}]")
        expected = _expected_uavs(
            demo_report / "tracks.geojson", flight["strategy"], flight["run"], t
        )
        drawn = pg.evaluate(
            "window.geotrackReport.map.queryRenderedFeatures({layers: ['uav-markers']})"
            ".map(f => ({uav: f.properties.uav, xy: f.geometry.coordinates}))"
        )
        by_uav = {d["uav"]: d["xy"] for d in drawn}
        assert sorted(by_uav) == list(range(len(expected)))
        for i, (lon, lat) in enumerate(expected):
            # drawn where the file says, to the tiles' precision (~0.1 m at this zoom)
            assert by_uav[i][0] == pytest.approx(lon, abs=2e-6)
            assert by_uav[i][1] == pytest.approx(lat, abs=2e-6)
        seen_positions.append(tuple(map(tuple, expected)))
        assert pg.locator("#clock").inner_text().startswith(f"t = {t:.1f} s")
    assert len(set(seen_positions)) == 3  # the markers did move


def test_a_layer_switch_hides_its_layer(page: tuple):
    pg, _ = page
    _idle(pg)
    count = "window.geotrackReport.map.queryRenderedFeatures({layers: ['buildings']}).length"
    before_px = _map_pixels(pg)
    assert pg.evaluate(count) > 0
    pg.get_by_label("Buildings (3-D)").uncheck()
    _idle(pg)
    assert (
        pg.evaluate("window.geotrackReport.map.getLayoutProperty('buildings', 'visibility')")
        == "none"
    )
    assert pg.evaluate(count) == 0
    changed = (np.abs(_map_pixels(pg) - before_px).sum(axis=2) > 30).mean()
    assert changed > 0.02
    pg.get_by_label("Buildings (3-D)").check()
    _idle(pg)
    assert pg.evaluate(count) > 0
