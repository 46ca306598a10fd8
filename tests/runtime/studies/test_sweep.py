"""Sweeps from TOML: designs run, failures reported, results streamed, faults survived."""

from __future__ import annotations

import csv
import errno
import os
import sys
import threading
import time

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from maryland import ParameterError, load_sweep
from maryland.runtime.outputs.plots import sweep_summary
from maryland.runtime.studies import sweep as sweep_module
from maryland.runtime.studies import sweep_store
from maryland.runtime.studies.sweep import SweepSpec, run_sweep
from maryland.runtime.studies.sweep_store import (
    METRIC_COLUMNS,
    SEED_COLUMN,
    SweepRecordWarning,
    SweepStore,
    sweep_overview,
)

SWEEP = """
[base]
preset = "maryland"
duration = 0.5

[design]
kind = "grid"

[[factor]]
name = "b"
values = [0.254, 0.06]

[[factor]]
name = "K_p"
values = [10.0, 20.0, 30.0]
"""


def _same(a: pa.Table, b: pa.Table) -> bool:
    """Equal tables, column by column, NaN equal to NaN (the metrics of failed runs)."""
    if a.column_names != b.column_names or a.num_rows != b.num_rows:
        return False
    for name in a.column_names:
        x, y = a[name].to_numpy(zero_copy_only=False), b[name].to_numpy(zero_copy_only=False)
        same = np.array_equal(x, y, equal_nan=x.dtype.kind == "f")
        if not same:
            return False
    return True


def _csv_rows(folder):
    with (folder / "sweep.csv").open(newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.fixture()
def sweep_file(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP)
    return path


def test_grid_sweep_reports_failed_variants_with_their_reason(tmp_path, sweep_file):
    folder = run_sweep(SweepSpec.from_toml(sweep_file), tmp_path / "out", group_size=4)
    rows = _csv_rows(folder)
    assert [int(r["variant"]) for r in rows] == list(range(6))
    ok = [r for r in rows if r["status"] == "ok"]
    failed = [r for r in rows if r["status"] == "failed"]
    assert len(ok) == 3 and all(float(r["b"]) == 0.254 for r in ok)
    assert len(failed) == 3 and all(
        "leaves the workspace at t = 0.0000 s" in r["failure"] for r in failed
    )
    errors = [float(r["rms_error_1"]) for r in sorted(ok, key=lambda r: float(r["K_p"]))]
    assert errors[0] > errors[1] > errors[2]  # higher K_p tracks better
    table = load_sweep(folder)
    assert table.column_names == [
        "variant", "b", "K_p", "status", "failure", SEED_COLUMN, *METRIC_COLUMNS
    ]  # fmt: skip
    assert table.schema.field("K_p").type == pa.float64()
    assert table["rms_error_1"].to_pylist()[:3] == [float(r["rms_error_1"]) for r in rows[:3]]
    overview = sweep_overview(folder, points=4)
    assert (overview.rows, overview.failed) == (6, 3)
    even = [int(r["variant"]) for r in ok if int(r["variant"]) % 2 == 0]  # 2: 6 rows to 4
    assert overview.sample["variant"].to_pylist() == even
    assert sweep_summary(overview).startswith(b"\x89PNG")


def test_an_interrupted_sweep_resumes_without_recomputing(tmp_path, sweep_file, monkeypatch):
    spec = SweepSpec.from_toml(sweep_file)
    calls = []
    real = sweep_module.simulate_batch

    def interrupted_after_one_group(table, *args, **kwargs):
        if calls:
            raise KeyboardInterrupt
        calls.append(len(table))
        return real(table, *args, **kwargs)

    monkeypatch.setattr(sweep_module, "simulate_batch", interrupted_after_one_group)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path / "out", group_size=2)
    assert load_sweep(tmp_path / "out").num_rows == 2  # what finished was written

    seen = []

    def counting(table, *args, **kwargs):
        seen.append(len(table))
        return real(table, *args, **kwargs)

    monkeypatch.setattr(sweep_module, "simulate_batch", counting)
    folder = run_sweep(spec, tmp_path / "out", group_size=2)
    assert sum(seen) == 4 and [int(r["variant"]) for r in _csv_rows(folder)] == list(range(6))


def test_bad_group_sizes_and_foreign_folders_are_refused(tmp_path, sweep_file):
    spec = SweepSpec.from_toml(sweep_file)
    for size in (0, -3, 2.5):
        with pytest.raises(ParameterError, match=f"group_size = {size!r} must be a positive"):
            run_sweep(spec, tmp_path / "out", group_size=size)
    run_sweep(spec, tmp_path / "out")
    sweep_file.write_text(SWEEP.replace("30.0", "40.0"))
    with pytest.raises(ParameterError, match="holds results of a different sweep"):
        run_sweep(SweepSpec.from_toml(sweep_file), tmp_path / "out")


def test_a_comment_or_reordered_key_is_the_same_sweep_and_resumes(tmp_path, sweep_file):
    first = SweepSpec.from_toml(sweep_file)
    run_sweep(first, tmp_path / "out")
    sweep_file.write_text(
        "# the same sweep, said again\n"
        + SWEEP.replace(
            'preset = "maryland"\nduration = 0.5', 'duration = 0.5  # s\npreset = "maryland"'
        )
    )
    again = SweepSpec.from_toml(sweep_file)
    assert again.design_hash == first.design_hash
    run_sweep(again, tmp_path / "out")  # resumes: nothing left to run
    sweep_file.write_text(SWEEP.replace("duration = 0.5", "duration = 0.6"))
    assert SweepSpec.from_toml(sweep_file).design_hash != first.design_hash


def test_a_setting_written_at_its_default_is_the_same_sweep(sweep_file):
    """What a setting added later looks like to an older sweep file: left out, or at its
    default, the sweep's identity is the same (so an interrupted one resumes); moved, it
    is another sweep."""
    first = SweepSpec.from_toml(sweep_file)
    for words, same in (("setpoint_weights = [1.0, 1.0]", True), ("K_m = 0.99", True),
                        ("setpoint_weights = [0.5, 1.0]", False)):  # fmt: skip
        sweep_file.write_text(SWEEP.replace("duration = 0.5", f"duration = 0.5\n{words}"))
        assert (SweepSpec.from_toml(sweep_file).design_hash == first.design_hash) is same, words


def test_a_sweep_that_failed_at_its_start_does_not_block_the_fixed_one(tmp_path, sweep_file):
    """Its folder holds a record and no finished part: nothing to lose, so the next design
    takes it over; one with finished parts is refused."""
    SweepStore(tmp_path / "out", "a-design-that-never-ran", 6, ["b", "K_p"])
    folder = run_sweep(SweepSpec.from_toml(sweep_file), tmp_path / "out")
    assert load_sweep(folder).num_rows == 6
    with pytest.raises(ParameterError, match="holds results of a different sweep"):
        SweepStore(tmp_path / "out", "another-design", 6, ["b", "K_p"])


def test_a_sweep_and_a_simulate_run_never_share_a_folder(tmp_path, sweep_file):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "run.json").write_text("{}")
    with pytest.raises(ParameterError, match=r"holds a simulate run \(run.json\)"):
        run_sweep(SweepSpec.from_toml(sweep_file), tmp_path / "run")
    assert not (tmp_path / "run" / "sweep.json").exists()


def test_lhs_designs_are_reproducible_from_the_seed(tmp_path):
    text = (
        SWEEP.replace('kind = "grid"', 'kind = "lhs"\nsamples = 4\nseed = 3')
        .replace("values = [0.254, 0.06]", 'distribution = "uniform"\nlow = 0.25\nhigh = 0.26')
        .replace("values = [10.0, 20.0, 30.0]", 'distribution = "normal"\nmean = 17.0\nstd = 1.0')
    )
    path = tmp_path / "lhs.toml"
    path.write_text(text)
    first = _csv_rows(run_sweep(SweepSpec.from_toml(path), tmp_path / "a"))
    second = _csv_rows(run_sweep(SweepSpec.from_toml(path), tmp_path / "b", group_size=1))
    assert first == second and len(first) == 4


def test_unknown_factor_names_are_refused(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(SWEEP.replace('name = "K_p"', 'name = "colour"'))
    with pytest.raises(ParameterError, match="factor 'colour' is not sweepable; valid: a, b"):
        SweepSpec.from_toml(path)


def test_a_corrupt_part_is_set_aside_and_its_variants_run_again(tmp_path, sweep_file):
    spec = SweepSpec.from_toml(sweep_file)
    folder = run_sweep(spec, tmp_path / "out", group_size=2)
    expected = load_sweep(folder)
    store = SweepStore(folder, spec.design_hash, spec.design.size, spec.design.names)
    store.flush()
    for path in (folder / "parts").glob("*.parquet"):  # split into parts of two rows
        table = pq.read_table(path)
        path.unlink()
        for start in range(0, table.num_rows, 2):
            store.append(table.slice(start, 2))
            store.flush()
    store_parts = sorted((folder / "parts").glob("*.parquet"))
    truncated = store_parts[1]
    truncated.write_bytes(truncated.read_bytes()[:40])
    with pytest.raises(ParameterError, match=f"{truncated.name} cannot be read"):
        load_sweep(folder)  # the reader refuses it by name, never drops its rows
    with pytest.warns(SweepRecordWarning, match=f"{truncated.name} cannot be read"):
        again = run_sweep(spec, folder, group_size=2)
    assert (folder / "parts" / truncated.with_suffix(".corrupt").name).exists()
    assert _same(load_sweep(again), expected)


def test_load_sweep_gives_pandas_where_pandas_is_installed(tmp_path, sweep_file):
    pandas = pytest.importorskip("pandas")
    folder = run_sweep(SweepSpec.from_toml(sweep_file), tmp_path / "out")
    frame = load_sweep(folder, as_pandas=True)
    assert isinstance(frame, pandas.DataFrame) and list(frame["variant"]) == list(range(6))
    expected = load_sweep(folder)["rms_error_1"].to_numpy()
    assert np.array_equal(frame["rms_error_1"].to_numpy(), expected, equal_nan=True)


def test_load_sweep_without_pandas_says_what_to_install(tmp_path, sweep_file, monkeypatch):
    folder = run_sweep(SweepSpec.from_toml(sweep_file), tmp_path / "out")
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas now raises ImportError
    with pytest.raises(ParameterError, match="pip install pandas"):
        load_sweep(folder, as_pandas=True)
    with pytest.raises(ParameterError, match="holds no sweep"):
        load_sweep(tmp_path)


def test_a_full_disk_commits_nothing_and_resume_redoes_the_group(tmp_path, sweep_file, monkeypatch):
    spec = SweepSpec.from_toml(sweep_file)
    real = pq.write_table

    def full(table, where, *args, **kwargs):
        real(table.slice(0, 1), where, *args, **kwargs)  # a partial file, then the error
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(sweep_store.pq, "write_table", full)
    with pytest.raises(OSError, match="No space left"):
        run_sweep(spec, tmp_path / "out", group_size=2)
    assert not list((tmp_path / "out" / "parts").iterdir())  # no part, no temporary file
    monkeypatch.setattr(sweep_store.pq, "write_table", real)
    assert load_sweep(run_sweep(spec, tmp_path / "out")).num_rows == 6


def test_writing_costs_the_rows_written_not_the_rows_before(tmp_path):
    """100,000 synthetic rows in groups of 1,000: the last groups write as fast as the first."""
    names = ["m_p"]
    store = SweepStore(tmp_path, "synthetic", 100_000, names)
    rng = np.random.default_rng(0)
    for start in range(0, 100_000, 1000):
        columns = {"variant": np.arange(start, start + 1000), "m_p": rng.random(1000)}
        columns["status"] = ["ok"] * 1000
        columns["failure"] = [""] * 1000
        columns[SEED_COLUMN] = np.arange(start, start + 1000)
        columns.update({name: rng.random(1000) for name in METRIC_COLUMNS})
        store.append(pa.table(columns, schema=store.schema))
        store.flush()
    first, last = np.median(store.write_times[:10]), np.median(store.write_times[-10:])
    assert last < 3 * first
    assert (
        np.unpackbits(store.finished(), bitorder="little")[:100_000].all()
        and load_sweep(tmp_path).num_rows == 100_000
    )


def test_an_unreachable_scheduler_is_a_clear_error(tmp_path, sweep_file, monkeypatch):
    monkeypatch.setattr(sweep_module, "SCHEDULER_TIMEOUT", 2.0)
    start = time.monotonic()
    with pytest.raises(ParameterError, match=r"cannot reach the Dask scheduler at tcp://127\.0"):
        run_sweep(SweepSpec.from_toml(sweep_file), tmp_path / "out", scheduler="tcp://127.0.0.1:9")
    assert time.monotonic() - start < 20


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    # the dashboard on a free port: None means Dask's 8787, which another process may hold
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=":0"
    ) as local:
        yield local


def test_a_dask_cluster_gives_the_same_results_as_a_local_run(tmp_path, sweep_file, cluster):
    """A LocalCluster of 2 worker processes on loopback."""
    spec = SweepSpec.from_toml(sweep_file)
    local = load_sweep(run_sweep(spec, tmp_path / "local", group_size=2))
    remote = load_sweep(
        run_sweep(spec, tmp_path / "dask", group_size=2, scheduler=cluster.scheduler_address)
    )
    assert _same(remote, local)


def test_a_noisy_sweep_draws_the_same_noise_on_dask_and_in_other_groups(tmp_path, cluster):
    """Each variant's measurement noise is its seed's: one variant per Dask task, or
    three per local group, the same table."""
    path = tmp_path / "noisy.toml"
    path.write_text(
        '[base]\nmode = "discrete"\nrate = 1000.0\nduration = 0.3\nnoise_std = 2e-4\n'
        'encoder_counts = 4096\nseed = 9\n[design]\nkind = "grid"\n[[factor]]\nname = "K_p"\n'
        "values = [14.0, 15.0, 16.0, 17.0]\n"
    )
    spec = SweepSpec.from_toml(path)
    local = load_sweep(run_sweep(spec, tmp_path / "local", group_size=3))
    remote = load_sweep(
        run_sweep(spec, tmp_path / "dask", group_size=1, scheduler=cluster.scheduler_address)
    )
    assert _same(remote, local)
    assert len(set(local.column("seed").to_pylist())) == 4


def test_a_killed_worker_does_not_change_the_table(tmp_path, cluster):
    """One worker process killed mid-sweep: its group reruns elsewhere, no row twice."""
    distributed = pytest.importorskip("distributed")
    path = tmp_path / "mc.toml"
    path.write_text(
        '[base]\n[design]\nkind = "random"\nsamples = 120\nseed = 2\n'
        '[[factor]]\nname = "m_p"\ndistribution = "uniform"\nlow = 0.35\nhigh = 0.45\n'
    )  # the paper run, one variant per task: a few seconds of work in all
    spec = SweepSpec.from_toml(path)
    local = load_sweep(run_sweep(spec, tmp_path / "local", group_size=1))
    with distributed.Client(cluster.scheduler_address) as client:
        victim = next(iter(client.run(os.getpid).values()))
    sweep = threading.Thread(
        target=run_sweep,
        args=(spec, tmp_path / "dask"),
        kwargs={"group_size": 1, "scheduler": cluster.scheduler_address},
    )
    start = time.monotonic()
    sweep.start()
    time.sleep(1.0)
    assert sweep.is_alive(), "the sweep ended before the worker could be killed"
    os.kill(victim, 9)
    sweep.join(timeout=300)
    assert not sweep.is_alive() and time.monotonic() - start > 1.0
    remote = load_sweep(tmp_path / "dask")
    assert remote.num_rows == 120 and len(set(remote["variant"].to_pylist())) == 120
    assert _same(remote, local)


def test_a_task_that_raises_fails_its_group_not_the_sweep(
    tmp_path, sweep_file, monkeypatch, cluster
):
    real = sweep_module.evaluate_group

    def flaky(spec, indices, threads=None):
        if 2 in indices:
            raise RuntimeError("worker out of memory")
        return real(spec, indices, threads)

    monkeypatch.setattr(sweep_module, "evaluate_group", flaky)  # pickled by value to workers
    folder = run_sweep(
        SweepSpec.from_toml(sweep_file), tmp_path / "out", group_size=2,
        scheduler=cluster.scheduler_address,
    )  # fmt: skip
    rows = _csv_rows(folder)
    assert [r["status"] for r in rows[2:4]] == ["failed", "failed"]
    assert rows[2]["failure"] == "the group's task failed: RuntimeError: worker out of memory"
    assert rows[0]["status"] == "ok" and rows[4]["failure"].startswith("the trajectory leaves")


def test_an_automatic_step_suits_the_design_s_stiffest_variant(tmp_path, sweep_file):
    """dt = "auto": the base case's step, or smaller where a variant needs it (K_p = 30)."""
    auto = tmp_path / "auto.toml"
    auto.write_text(SWEEP.replace("duration = 0.5", 'duration = 0.5\ndt = "auto"'))
    spec = SweepSpec.from_toml(auto)
    assert spec.step_choice is not None and spec.settings.dt == spec.step_choice.dt
    fixed = SweepSpec.from_toml(sweep_file, dt=spec.settings.dt)
    a, b = run_sweep(spec, tmp_path / "a"), run_sweep(fixed, tmp_path / "b")
    assert _csv_rows(a) == _csv_rows(b)
    with pytest.raises(ParameterError, match=r"base\.dt = 'fast' must be a step in s or 'auto'"):
        SweepSpec.from_toml(sweep_file, dt="fast")


@pytest.mark.parametrize("group_size", [1, 7, 64, 1000])
def test_the_streamed_groups_are_the_groups_of_the_whole_list(monkeypatch, group_size):
    """Found a stretch of done-bits at a time, the groups are those of slicing the list of
    every variant not done, whatever the stretch."""
    monkeypatch.setattr(sweep_module, "_SCAN", 256)
    size = 5003
    done = np.random.default_rng(3).random(size) < 0.3
    packed = np.packbits(done, bitorder="little")
    todo = np.flatnonzero(~done)
    expected = [todo[k : k + group_size] for k in range(0, todo.size, group_size)]
    got = list(sweep_module._groups(packed, size, group_size))
    assert len(got) == len(expected) and all(map(np.array_equal, got, expected))


def test_a_length_factor_moves_its_limbs_and_a_limbs_factor_one(tmp_path):
    """``b`` sets the three limbs' b, ``a_2`` limb 2's a alone; both reach the variants'
    parameter vectors (and a_2 the PID's design: the single-link model of the limbs' mean a)."""
    from maryland import Params
    from maryland.runtime.model.params import PARAM_NAMES

    text = (
        '[base]\npreset = "maryland"\nduration = 0.2\n[design]\nkind = "grid"\n'
        '[[factor]]\nname = "b"\nvalues = [0.25, 0.26]\n'
        '[[factor]]\nname = "a_2"\nvalues = [0.2032, 0.21]\n'
    )
    path = tmp_path / "sweep.toml"
    path.write_text(text)
    spec = SweepSpec.from_toml(path)
    rows = np.array([[0.25, 0.2032], [0.26, 0.21]])
    table = spec.variant_table(rows)
    columns = {name: table.params[:, PARAM_NAMES.index(name)] for name in PARAM_NAMES}
    for i in (1, 2, 3):
        assert columns[f"b_{i}"].tolist() == [0.25, 0.26]
    assert columns["a_2"].tolist() == [0.2032, 0.21]
    assert columns["a_1"].tolist() == columns["a_3"].tolist() == [0.2032, 0.2032]
    built = Params.from_vector(table.params[1])
    assert built.a == (0.2032, 0.21, 0.2032) and built.b == (0.26,) * 3
    designed = table.settings["K_p"]
    assert designed[0] != designed[1]  # each variant designed its own PID


def test_an_encoder_zero_factor_reaches_its_limbs_and_the_variants_robot(tmp_path):
    """``zero_offset`` sets the three limbs' encoder zeros, ``zero_offset_2`` limb 2's; the
    variant's robot reads them back (rad, as the vector holds them)."""
    from maryland import Params
    from maryland.runtime.model.params import PARAM_NAMES

    text = (
        '[base]\npreset = "maryland"\nduration = 0.2\n[design]\nkind = "grid"\n'
        '[[factor]]\nname = "zero_offset"\nvalues = [0.0, 0.001]\n'
        '[[factor]]\nname = "zero_offset_2"\nvalues = [-0.002]\n'
    )
    path = tmp_path / "sweep.toml"
    path.write_text(text)
    table = SweepSpec.from_toml(path).variant_table(np.array([[0.0, -0.002], [0.001, -0.002]]))
    zeros = table.params[:, [PARAM_NAMES.index(f"zero_offset_{i}") for i in (1, 2, 3)]]
    assert zeros.tolist() == [[0.0, -0.002, 0.0], [0.001, -0.002, 0.001]]
    assert Params.from_vector(table.params[1]).zero_offset == (0.001, -0.002, 0.001)
