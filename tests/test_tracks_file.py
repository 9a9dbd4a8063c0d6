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


def test_several_targets_are_read_by_id_in_file_order(tmp_path: Path) -> None:
    times = [0.0, 1.0]
    track = {"b": [[10.0, 50.0, 1.0], [10.1, 50.0, 2.0]], "a": [[11.0, 50.0, 3.0]] * 2}
    feats = []
    for name, coords in track.items():  # b first: the file's order is kept
        for vehicle, shift in (("target", 0.0), ("estimate", 0.5)):
            moved = [[x + shift, y, z] for x, y, z in coords]
            feats.append(_line({"strategy": "split", "vehicle": vehicle, "target": name,
                                "times_s": times}, moved))  # fmt: skip
    feats.append(_line({"strategy": "split", "vehicle": "uav0", "times_s": times,
                        "targets": [["a", "b"]]}, track["a"]))  # fmt: skip
    (flight,) = read_tracks_file(_write(tmp_path / "tracks.geojson", feats)).flights
    assert flight.target_ids == ("b", "a")
    assert flight.targets is not None and flight.estimates is not None
    assert flight.targets.shape == flight.estimates.shape == (2, 2, 3)
    assert flight.targets[:, 1].tolist() == track["a"] and flight.target.tolist() == track["b"]
    assert flight.estimates[0, 0].tolist() == [10.5, 50.0, 1.0]
    single = read_tracks_file(_write(tmp_path / "one.geojson", [
        _line({"strategy": "split", "vehicle": v, "times_s": times}, track["a"])
        for v in ("target", "uav0")
    ])).flights[0]  # fmt: skip
    assert single.target_ids == () and single.targets is None and single.estimates is None
