"""The batch runner (geotrack.batch): checkpoints validated when read, resume, schedulers.

The runner is exercised with a trivial task on an in-process Dask client (the
machinery is under test; the Monte-Carlo and the evaluation use the same
runner on process clusters in their own tests). The CLI cases are the
hand-damaged checkpoints and the unusable schedulers of issue 26: exit 2,
one stderr line, the checkpoints unchanged (SHA-256).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from conftest import DEMO_CITY, one_error_line, sha256_of
from geotrack_cli.main import cli

from geotrack.batch.checkpoints import PARTS, RUN_JSON, Checkpoints, final_table
from geotrack.batch.runner import Batch, run_batch
from geotrack.errors import GeotrackWarning, InputError
from geotrack.experiments.montecarlo import COLUMNS, RunSpec, scenario_checkpoints
from geotrack.outputs import OutputFolder

distributed = pytest.importorskip("distributed")

SQUARES = ["item", "square"]


@dataclass(frozen=True)
class Squares:
    """A run of items whose result is their square: what run.json records."""

    n: int
    offset: int = 0

    def to_dict(self) -> dict:
        return asdict(self)

    def resume_conflict(self, recorded: object, name: str) -> InputError | None:
        same = isinstance(recorded, dict) and recorded.get("offset") == self.offset
        return None if same else InputError(f"{name}: another run")


def squares(spec: Squares, items: list[int]) -> pd.DataFrame:
    """The task: one row per item, computed independently of the runner."""
    return pd.DataFrame({"item": items, "square": [(i + spec.offset) ** 2 for i in items]})


def _checkpoints(out: Path) -> Checkpoints:
    return Checkpoints(out, "item", {"part": SQUARES}, "test run")


def _batch(spec: Squares, out: Path) -> Batch:
    return Batch(spec, spec.n, squares, lambda t: {"part": t}, _checkpoints(out))


@pytest.fixture(scope="module")
def client():
    """An in-process client (threads): the tasks are trivial."""
    with distributed.Client(
        processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None
    ) as c:
        yield c


def _run(out: Path, spec: Squares, client, **kw) -> tuple[pd.DataFrame, int]:
    with OutputFolder(out, keep=lambda name: True) as folder:
        run = run_batch(_batch(spec, folder.path), folder, client=client, progress=False, **kw)
        table = final_table(_checkpoints(folder.path).read(), "item", spec.n, SQUARES, ["item"])
    return table, run.n_computed


def _damage(out: Path) -> dict[str, str]:
    """Damage three parts (truncated, wrong columns, item numbers as text); their reasons."""
    parts = sorted((out / PARTS).glob("part-*.parquet"))
    truncated, renamed, texts = parts[0], parts[1], parts[2]
    truncated.write_bytes(truncated.read_bytes()[:40])
    pd.DataFrame({"item": [2], "cube": [8]}).to_parquet(renamed, index=False)
    pd.DataFrame({"item": ["4"], "square": [16]}).to_parquet(texts, index=False)
    return {
        truncated.name: "corrupted or truncated",
        renamed.name: "wrong schema (missing square; unexpected cube)",
        texts.name: "wrong schema (column item is not whole numbers",
    }


def test_final_table_orders_items_then_ranks() -> None:
    rows = pd.DataFrame({"run": [1, 0, 0, 3, 1], "s": ["a", "a", "b", "a", "b"]})
    t = final_table(rows, "run", 2, ["s", "run"], ["run", "s"], {"s": {"b": 0, "a": 1}})
    assert t.to_dict("list") == {"s": ["b", "a", "b", "a"], "run": [0, 0, 1, 1]}


def test_damaged_parts_are_named_and_computed_again(tmp_path: Path, client) -> None:
    out = tmp_path / "run"
    spec = Squares(8)
    table, computed = _run(out, spec, client, chunk_size=2)
    assert computed == 8 and table["square"].tolist() == [i * i for i in range(8)]
    reasons = _damage(out)
    with pytest.raises(InputError, match="pass resume"):
        _run(out, spec, client, chunk_size=2)
    with pytest.warns(GeotrackWarning) as caught:
        resumed, computed = _run(out, spec, client, resume=True, chunk_size=2)
    messages = [str(w.message) for w in caught]
    assert len(messages) == 3
    for name, reason in reasons.items():
        assert sum(name in m and reason in m for m in messages) == 1, messages
    assert computed == 6  # the three damaged chunks of two items, and only them
    pd.testing.assert_frame_equal(resumed, table)
    store = _checkpoints(out)
    assert len(store.read()) == 8 and store.bad == {}  # every part is whole again


def test_a_damaged_part_left_behind_is_not_carried_into_the_output_set(
    tmp_path: Path, client
) -> None:
    """Resumed with another chunk size, a damaged part is not overwritten: it stays out of
    the results (its items come from the new chunks) and of the folder written."""
    out = tmp_path / "run"
    _run(out, Squares(4), client, chunk_size=1)
    for item in (2, 3):
        (out / PARTS / f"part-000000{item}.parquet").write_bytes(b"PAR1 not parquet")
    with pytest.warns(GeotrackWarning, match="part-0000003.parquet: unreadable"):
        with OutputFolder(out, keep=lambda name: True) as folder:
            run_batch(_batch(Squares(4), out), folder, client=client, resume=True, chunk_size=2)
            table = _checkpoints(out).read()
            folder.write({"table.csv": lambda p: table.to_csv(p)})
    assert table["square"].tolist() == [0, 1, 4, 9]  # items 2 and 3 in the new part-0000002
    assert sorted(p.name for p in (out / PARTS).iterdir()) == [
        f"part-000000{item}.parquet" for item in (0, 1, 2)
    ]


def test_an_evaluation_chunk_needs_both_of_its_parts(tmp_path: Path) -> None:
    kinds = {"tracks": ["run", "x"], "part": ["run", "y"]}
    store = Checkpoints(tmp_path, "run", kinds, "evaluation")
    spec = Squares(2)
    for run in (0, 1):
        store.write(spec, {"tracks": pd.DataFrame({"run": [run], "x": [1.0]}),
                           "part": pd.DataFrame({"run": [run], "y": [2.0]})})  # fmt: skip
    (tmp_path / PARTS / "tracks-0000001.parquet").write_bytes(b"")
    assert store.read()["run"].tolist() == [0]  # run 1 is flown again
    assert list(store.bad) == [f"{PARTS}/tracks-0000001.parquet"]
    with pytest.warns(GeotrackWarning, match="tracks-0000001.parquet: unreadable"):
        store.warn_bad()


def test_another_runs_checkpoints_are_refused(tmp_path: Path, client) -> None:
    out = tmp_path / "run"
    _run(out, Squares(2), client)
    parts = sha256_of(*sorted((out / PARTS).iterdir()))
    with pytest.raises(InputError, match="run.json: another run"):
        _run(out, Squares(2, offset=1), client, resume=True)
    (out / RUN_JSON).write_text("{not json")
    with pytest.raises(InputError, match="not a test run description"):
        _run(out, Squares(2), client, resume=True)
    assert sha256_of(*parts) == parts and (out / RUN_JSON).read_text() == "{not json"


# ---------------------------------------------------------------------- the CLI
SPEC = RunSpec(n_scenarios=3, seed=1, config={"n_ground": 300, "n_theta": 36})
MC_ARGS = ["montecarlo", "--scenarios", "3", "--seed", "1", "--set", "n_ground=300",
           "--set", "n_theta=36"]  # fmt: skip


def _mc_checkpoints(out: Path, *, damaged: str | None = None) -> dict[str, str]:
    """Checkpoints of SPEC's first scenario (rows made up: nothing is planned), one part
    damaged as asked; the SHA-256 of every file."""
    row = {c: np.nan for c in COLUMNS} | {"index": 0, "method": "paper", "los": "exact",
                                          "n_uavs": 1, "status": "ok", "error": ""}  # fmt: skip
    scenario_checkpoints(out).write(SPEC, {"part": pd.DataFrame([row])})
    part = out / PARTS / "part-0000000.parquet"
    if damaged == "truncated":
        part.write_bytes(part.read_bytes()[:-30])
    elif damaged == "schema":
        pd.DataFrame({"index": [0.5], "status": ["ok"]}).to_parquet(part, index=False)
    return sha256_of(out / RUN_JSON, part)


@pytest.mark.parametrize(
    "scheduler, message",
    [
        ("inproc://x", "in-process (inproc://) address"),
        ("inproc://10.0.0.1/1/1", "in-process (inproc://) address"),
        ("tcp://127.0.0.1", "not an address"),
    ],
)
@pytest.mark.parametrize("damaged", [None, "truncated", "schema"])
def test_montecarlo_resume_on_a_bad_scheduler_changes_nothing(
    tmp_path: Path, scheduler: str, message: str, damaged: str | None
) -> None:
    out = tmp_path / "mc"
    before = _mc_checkpoints(out, damaged=damaged)
    files = sorted(p.relative_to(out) for p in out.rglob("*"))
    res = CliRunner().invoke(
        cli, [*MC_ARGS, "--resume", "--scheduler", scheduler, "--out", str(out)]
    )
    line = one_error_line(res)
    assert message in line and "--scheduler" in line
    assert sha256_of(*before) == before
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == files


def test_montecarlo_resume_on_an_unreachable_scheduler_changes_nothing(tmp_path: Path) -> None:
    from geotrack.experiments.montecarlo import run_montecarlo

    out = tmp_path / "mc"
    before = _mc_checkpoints(out, damaged="truncated")
    with pytest.raises(InputError, match="cannot connect"):
        run_montecarlo(SPEC, out, resume=True, scheduler="tcp://127.0.0.1:1",
                       connect_timeout_s=0.5)  # fmt: skip
    assert sha256_of(*before) == before


def test_simulate_runs_on_an_in_process_address_is_exit_2(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    res = CliRunner().invoke(
        cli,
        ["simulate", "--buildings", str(DEMO_CITY), "--runs", "2", "--duration", "20",
         "--strategies", "centred", "--scheduler", "inproc://127.0.0.1/1/1", "--out", str(out)],
    )  # fmt: skip
    assert "in-process (inproc://) address" in one_error_line(res)
    assert not out.exists()


def test_a_tiled_map_on_a_bad_scheduler_leaves_no_parts_folder(tmp_path: Path, monkeypatch) -> None:
    from geotrack.maps import tiled as tiled_maps

    monkeypatch.setattr(tiled_maps, "TILED_MIN_CELLS", 1_000)
    out = tmp_path / "cw.tif"
    res = CliRunner().invoke(
        cli,
        ["visibility", "--buildings", str(DEMO_CITY), "--centre", "-119.05,40.85",
         "--radius", "100", "--altitude", "80", "--around", "100", "--resolution", "4",
         "--n-theta", "4", "--scheduler", "inproc://x", "--out", str(out)],
    )  # fmt: skip
    assert "in-process (inproc://) address" in one_error_line(res)
    assert list(tmp_path.iterdir()) == []
