"""geotrack.outputs: whole-set output folders, single files, input collisions, the lock."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest

import geotrack.outputs.folder as folder_module
from geotrack.errors import InputError
from geotrack.outputs import MANIFEST, OutputFiles, OutputFolder, check_not_inputs, read_manifest


def tree(folder: Path) -> dict[str, bytes | None]:
    """Every entry below ``folder``: file bytes, None for a folder."""
    return {
        p.relative_to(folder).as_posix(): (p.read_bytes() if p.is_file() else None)
        for p in sorted(folder.rglob("*"))
    }


def text_writer(text: str):
    return lambda p: p.write_text(text)


def write_set(out: Path, files: dict[str, str], **options) -> dict[str, Path]:
    with OutputFolder(out, argv=["test"], **options) as folder:
        return folder.write({name: text_writer(text) for name, text in files.items()})


def test_manifest_lists_every_file_with_size_and_digest(tmp_path: Path) -> None:
    out = tmp_path / "out"
    paths = write_set(out, {"a.txt": "alpha", "sub/b.txt": "beta!"})
    assert paths == {"a.txt": out / "a.txt", "sub/b.txt": out / "sub" / "b.txt"}
    doc = json.loads((out / MANIFEST).read_text())
    assert doc["argv"] == ["test"] and doc["geotrack_version"]
    assert doc["created_utc"].endswith("+00:00")
    assert doc["files"] == [
        {"name": "a.txt", "size": 5, "sha256": hashlib.sha256(b"alpha").hexdigest()},
        {"name": "sub/b.txt", "size": 5, "sha256": hashlib.sha256(b"beta!").hexdigest()},
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no lock, no staging


def test_a_new_set_replaces_the_old_one_as_a_whole(tmp_path: Path) -> None:
    out = tmp_path / "out"
    write_set(out, {"a.txt": "old a", "stale.txt": "old only"})
    write_set(out, {"a.txt": "new a"})
    assert tree(out) == {"a.txt": b"new a", MANIFEST: (out / MANIFEST).read_bytes()}
    assert [f["name"] for f in read_manifest(out)["files"]] == ["a.txt"]


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two-renames"])
def test_an_exception_mid_write_leaves_the_old_folder_intact(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, exchange: bool
) -> None:
    if not exchange:
        monkeypatch.setattr(folder_module, "_exchange", lambda a, b: False)
    out = tmp_path / "out"
    write_set(out, {"a.txt": "old", "b.txt": "old b"})
    before = tree(tmp_path)

    def half_then_fail(p: Path) -> None:
        p.write_text("partial")
        raise RuntimeError("disk full")

    for error in (RuntimeError, KeyboardInterrupt):
        writer = half_then_fail if error is RuntimeError else _interrupt
        with pytest.raises(error), OutputFolder(out) as folder:
            folder.write({"a.txt": text_writer("new"), "b.txt": writer})
        assert tree(tmp_path) == before  # old set, no staging folder, no lock file
    write_set(out, {"a.txt": "new"})  # and the swap itself works both ways
    assert (out / "a.txt").read_text() == "new" and not (out / "b.txt").exists()


def _interrupt(p: Path) -> None:
    raise KeyboardInterrupt


def test_a_failed_first_run_creates_no_folder(tmp_path: Path) -> None:
    out = tmp_path / "a" / "b" / "out"
    with pytest.raises(ValueError), OutputFolder(out) as folder:
        folder.write({"x.txt": lambda p: int("not a number")})
    assert list(tmp_path.iterdir()) == []  # nor its missing parents


def test_an_interrupted_two_rename_swap_is_undone_by_the_next_run(tmp_path: Path) -> None:
    out = tmp_path / "out"
    write_set(out, {"a.txt": "old"})
    old = tmp_path / ".out.old-1234abcd"  # killed between the two renames
    out.rename(old)
    staging = tmp_path / ".out.staging-zzzz"
    staging.mkdir()
    (staging / "a.txt").write_text("half")
    with OutputFolder(out):
        assert (out / "a.txt").read_text() == "old"  # the old set is back
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_files_geotrack_did_not_write_are_never_deleted(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match=r"holds files geotrack did not write \(notes.txt\)"):
        write_set(tmp_path, {"a.txt": "x"})
    out = tmp_path / "out"
    write_set(out, {"a.txt": "x"})
    (out / "extra.txt").write_text("added by hand")
    with pytest.raises(InputError, match="extra.txt"):
        write_set(out, {"a.txt": "y"})
    assert (out / "extra.txt").read_text() == "added by hand"
    assert (out / "a.txt").read_text() == "x"


def test_kept_files_are_carried_into_the_new_set(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.dat").write_text("checkpoint")  # written by the command, no manifest yet
    (out / ".tmp-scratch").write_text("cut short")
    write_set(
        out, {"a.txt": "x"}, keep=lambda n: n == "keep.dat", scratch=lambda n: n.startswith(".")
    )
    assert sorted(f["name"] for f in read_manifest(out)["files"]) == ["a.txt", "keep.dat"]
    assert (out / "keep.dat").read_text() == "checkpoint"
    assert not (out / ".tmp-scratch").exists()


def test_an_output_folder_holding_an_input_is_refused_through_symlinks(tmp_path: Path) -> None:
    data = tmp_path / "in"
    data.mkdir()
    (data / "city.geojson").write_text("{}")
    link = tmp_path / "link"
    link.symlink_to(data)
    for out in (data, link, tmp_path):
        with pytest.raises(InputError) as info:
            OutputFolder(out, inputs={"buildings": data / "city.geojson"}).__enter__()
        message = str(info.value)
        assert message.startswith(f"{out}: this output folder holds the input file")
        assert str(data / "city.geojson") in message and "(buildings)" in message
        assert info.value.params == ("buildings",)
    assert tree(tmp_path) == {"in": None, "in/city.geojson": b"{}", "link": None}


def test_single_files_refuse_inputs_and_are_renamed_as_a_set(tmp_path: Path) -> None:
    dem = tmp_path / "dem.tif"
    dem.write_bytes(b"DEM")
    alias = tmp_path / "alias.tif"
    alias.symlink_to(dem)
    for out in (dem, alias):
        with pytest.raises(InputError, match=rf"{out}: this output would overwrite the input"):
            check_not_inputs([out, out.with_suffix(".png")], {"dem": dem})
    tif, png = tmp_path / "v.tif", tmp_path / "v.tif.png"
    ours = {png: lambda p: p.read_bytes().startswith(b"P")}  # a side output geotrack wrote
    with OutputFiles([tif, png], owned=ours) as files:
        files.write({tif: lambda p: p.write_bytes(b"T1"), png: lambda p: p.write_bytes(b"P1")})
    with pytest.raises(RuntimeError), OutputFiles([tif, png], owned=ours) as files:
        files.write({tif: lambda p: p.write_bytes(b"T2"), png: _fail})
    assert (tif.read_bytes(), png.read_bytes()) == (b"T1", b"P1")
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "alias.tif", "dem.tif", "v.tif", "v.tif.png"
    ]  # fmt: skip


def _fail(p: Path) -> None:
    raise RuntimeError("preview failed")


def test_a_second_run_into_a_locked_output_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with OutputFolder(out) as first:
        with pytest.raises(InputError, match="another geotrack run is writing this output"):
            OutputFolder(out).__enter__()
        first.write({"a.txt": text_writer("first")})
    write_set(out, {"a.txt": "second"})  # released: the next run goes ahead
    assert (out / "a.txt").read_text() == "second"


def test_the_lock_is_released_by_the_kernel_when_its_holder_dies(tmp_path: Path) -> None:
    out = tmp_path / "out"
    pid = os.fork()
    if pid == 0:  # the child takes the lock and dies without releasing it
        folder = OutputFolder(out)
        folder.__enter__()
        os._exit(0)
    os.waitpid(pid, 0)
    write_set(out, {"a.txt": "after"})
    assert (out / "a.txt").read_text() == "after"


def test_library_writers_protect_the_worlds_files_without_being_told(tmp_path: Path) -> None:
    """export.write_outputs(plan, world, folder) refuses a folder holding the map it planned on."""
    from conftest import write_box_city

    import geotrack
    from geotrack.export.plan_outputs import write_outputs

    city = write_box_city(tmp_path, [[-60, -80, -20, 80, 30.0], [40, -30, 70, 30, 25.0]])
    world = geotrack.World.from_files(city)
    p = geotrack.plan(world, (500_000.0, 4_500_000.0), geotrack.PlanConfig(n_ground=100))
    before = city.read_bytes()
    with pytest.raises(InputError, match=rf"holds the input file {city} \(world\)"):
        write_outputs(p, world, tmp_path)
    assert city.read_bytes() == before
