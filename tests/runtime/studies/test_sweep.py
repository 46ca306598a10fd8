"""Sweeps from TOML: designs run, failures reported, interrupted sweeps resume."""

from __future__ import annotations

import csv

import pytest

from maryland import ParameterError
from maryland.runtime.outputs.plots import sweep_summary
from maryland.runtime.studies import sweep as sweep_module
from maryland.runtime.studies.sweep import SweepSpec, run_sweep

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


def _rows(path):
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.fixture()
def sweep_file(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP)
    return path


def test_grid_sweep_reports_failed_variants_with_their_reason(tmp_path, sweep_file):
    table = run_sweep(SweepSpec.from_toml(sweep_file), tmp_path / "out", group_size=4)
    rows = _rows(table)
    assert [int(r["variant"]) for r in rows] == list(range(6))
    ok = [r for r in rows if r["status"] == "ok"]
    failed = [r for r in rows if r["status"] == "failed"]
    assert len(ok) == 3 and all(float(r["b"]) == 0.254 for r in ok)
    assert len(failed) == 3 and all(
        "leaves the workspace at t = 0.0000 s" in r["failure"] for r in failed
    )
    # higher K_p tracks better
    errors = [float(r["rms_error_1"]) for r in sorted(ok, key=lambda r: float(r["K_p"]))]
    assert errors[0] > errors[1] > errors[2]
    assert sweep_summary(table).startswith(b"\x89PNG")


def test_an_interrupted_sweep_resumes_without_recomputing(tmp_path, sweep_file, monkeypatch):
    spec = SweepSpec.from_toml(sweep_file)
    calls = []
    real = sweep_module.simulate_table

    def interrupted_after_one_group(table, *args, **kwargs):
        if calls:
            raise KeyboardInterrupt
        calls.append(len(table))
        return real(table, *args, **kwargs)

    monkeypatch.setattr(sweep_module, "simulate_table", interrupted_after_one_group)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path / "out", group_size=2)
    assert len(_rows(tmp_path / "out" / "sweep.csv")) == 2

    seen = []

    def counting(table, *args, **kwargs):
        seen.append(len(table))
        return real(table, *args, **kwargs)

    monkeypatch.setattr(sweep_module, "simulate_table", counting)
    rows = _rows(run_sweep(spec, tmp_path / "out", group_size=2))
    assert sum(seen) == 4 and len(rows) == 6


def test_a_folder_of_another_sweep_is_refused(tmp_path, sweep_file):
    run_sweep(SweepSpec.from_toml(sweep_file), tmp_path / "out")
    sweep_file.write_text(SWEEP.replace("30.0", "40.0"))
    with pytest.raises(ParameterError, match="holds results of a different sweep"):
        run_sweep(SweepSpec.from_toml(sweep_file), tmp_path / "out")


def test_lhs_designs_are_reproducible_from_the_seed(tmp_path):
    text = (
        SWEEP.replace('kind = "grid"', 'kind = "lhs"\nsamples = 4\nseed = 3')
        .replace("values = [0.254, 0.06]", 'distribution = "uniform"\nlow = 0.25\nhigh = 0.26')
        .replace("values = [10.0, 20.0, 30.0]", 'distribution = "normal"\nmean = 17.0\nstd = 1.0')
    )
    path = tmp_path / "lhs.toml"
    path.write_text(text)
    first = _rows(run_sweep(SweepSpec.from_toml(path), tmp_path / "a"))
    second = _rows(run_sweep(SweepSpec.from_toml(path), tmp_path / "b"))
    assert first == second and len(first) == 4


def test_unknown_factor_names_are_refused(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(SWEEP.replace('name = "K_p"', 'name = "colour"'))
    with pytest.raises(ParameterError, match="factor 'colour' is not sweepable; valid: a, b"):
        SweepSpec.from_toml(path)


def test_a_dask_cluster_gives_the_same_results_as_a_local_run(tmp_path, sweep_file):
    """A LocalCluster of 2 worker processes on loopback."""
    distributed = pytest.importorskip("distributed")
    spec = SweepSpec.from_toml(sweep_file)
    local = _rows(run_sweep(spec, tmp_path / "local", group_size=2))
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        remote = _rows(
            run_sweep(
                spec,
                tmp_path / "dask",
                group_size=2,
                scheduler=cluster.scheduler_address,
            )
        )
    assert remote == local


def test_an_automatic_step_suits_the_design_s_stiffest_variant(tmp_path, sweep_file):
    """dt = "auto": the base case's step, or smaller where a variant needs it (K_p = 30)."""
    auto = tmp_path / "auto.toml"
    auto.write_text(SWEEP.replace("duration = 0.5", 'duration = 0.5\ndt = "auto"'))
    spec = SweepSpec.from_toml(auto)
    assert spec.step_choice is not None and spec.settings.dt == spec.step_choice.dt
    fixed = SweepSpec.from_toml(sweep_file, dt=spec.settings.dt)
    assert _rows(run_sweep(spec, tmp_path / "a")) == _rows(run_sweep(fixed, tmp_path / "b"))
    with pytest.raises(ParameterError, match=r"base\.dt = 'fast' must be a step in s or 'auto'"):
        SweepSpec.from_toml(sweep_file, dt="fast")
