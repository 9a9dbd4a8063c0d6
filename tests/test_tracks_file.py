"""tracks.geojson read back once: flights by run and strategy, the references, refusals."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from geotrack.closedloop.tracks_file import read_tracks_file
from geotrack.errors import InputError


def _line(props: dict, coords: list) -> dict:
    return {"type": "Feature", "geometry": {"type": "LineString", "coordinates": coords},
            "properties": props}  # fmt: skip


def _write(path: Path, feats: list[dict]) -> Path:
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return path


def test_runs_strategies_and_references_are_told_apart(tmp_path: Path) -> None:
    a, b = [10.0, 50.0, 100.0], [10.001, 50.0, 110.0]
    feats = [
        _line({"run": run, "strategy": "centred", "vehicle": v, "times_s": [0.0, 1.0]}, [a, b])
        for run in (1, 0)
        for v in ("uav1", "target", "uav0")
    ]
    feats.append(_line({"strategy": "centred", "vehicle": "planned", "kind": "orbit"}, [a, b]))
    tracks = read_tracks_file(_write(tmp_path / "tracks.geojson", feats))
    assert [(f.run, f.strategy) for f in tracks.flights] == [(0, "centred"), (1, "centred")]
    assert tracks.flights[0].uavs.shape == (2, 2, 3) and tracks.inputs is None
    assert [r["properties"]["kind"] for r in tracks.references] == ["orbit"]
    with pytest.raises(InputError, match="2 runs of 'centred'"):
        tracks.flight("centred")
    with pytest.raises(InputError, match=r"no UAV track of strategy 'paper' \(has: centred\)"):
        tracks.flight("paper")


@pytest.mark.parametrize(
    ("uav", "message"),
    [
        ({"times_s": [0.0, 2.0]}, "do not share their times"),
        ({"coords": [[10.0, 50.0], [10.0, 50.0]]}, "3-D LineStrings"),
        ({"coords": [[10.0, 50.0, float("nan")]] * 2}, "non-finite coordinates"),
        ({"vehicle": "target2"}, "needs the target and at least one UAV"),
    ],
)
def test_malformed_flights_are_refused(tmp_path: Path, uav: dict, message: str) -> None:
    good = [[10.0, 50.0, 100.0], [10.0, 50.0, 100.0]]
    target = _line({"strategy": "paper", "vehicle": "target", "times_s": [0.0, 1.0]}, good)
    props = {"strategy": "paper", "vehicle": uav.get("vehicle", "uav0"),
             "times_s": uav.get("times_s", [0.0, 1.0])}  # fmt: skip
    path = _write(tmp_path / "t.geojson", [target, _line(props, uav.get("coords", good))])
    with pytest.raises(InputError, match=message):
        read_tracks_file(path)
