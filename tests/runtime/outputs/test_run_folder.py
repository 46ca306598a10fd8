"""A run folder never mixes two runs, and never deletes what the user put there."""

from __future__ import annotations

import hashlib
import json

import pytest

from maryland import Controller, RunSettings, paper_gains, paper_trajectory, simulate
from maryland.runtime.errors import OutputError
from maryland.runtime.outputs import run_folder
from maryland.runtime.outputs.run_folder import MANIFEST, RunFolder, settings_hash, write_results
from maryland.runtime.version import PACKAGE_VERSION


@pytest.fixture(scope="module")
def result(maryland):
    settings = RunSettings(paper_trajectory(), Controller(paper_gains(maryland.params)))
    return simulate(maryland, settings)


def _manifest(folder) -> dict:
    return json.loads((folder / MANIFEST).read_text())


def test_the_manifest_lists_the_run_with_digests_hash_version_and_command(tmp_path, result):
    written = write_results(result, tmp_path, plots=False, command="maryland simulate --out x")
    manifest = _manifest(tmp_path)
    assert written[-1] == tmp_path / MANIFEST and manifest["status"] == "complete"
    assert sorted(manifest["files"]) == sorted(p.name for p in written[:-1])
    for name, digest in manifest["files"].items():
        assert hashlib.sha256((tmp_path / name).read_bytes()).hexdigest() == digest
    assert manifest["settings_hash"] == settings_hash(result)
    assert manifest["maryland_version"] == PACKAGE_VERSION
    assert manifest["command"] == "maryland simulate --out x"


def test_a_rerun_without_plots_removes_the_old_pictures_but_not_the_users_files(tmp_path, result):
    write_results(result, tmp_path, plots=True, report=True)
    assert (tmp_path / "report.html").exists() and (tmp_path / "voltages.png").exists()
    (tmp_path / "notes.txt").write_text("mine\n")
    (tmp_path / "my_plot.png").write_bytes(b"mine")
    write_results(result, tmp_path, plots=False)
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted([*_manifest(tmp_path)["files"], MANIFEST, "notes.txt", "my_plot.png"])
    assert not list(tmp_path.glob("*.html")) and (tmp_path / "my_plot.png").read_bytes() == b"mine"


def test_a_file_changed_since_its_run_is_kept_with_a_warning(tmp_path, result):
    write_results(result, tmp_path, plots=True)
    (tmp_path / "voltages.png").write_bytes(b"edited by hand")
    with pytest.warns(UserWarning, match=r"voltages\.png was changed after the run .* kept"):
        write_results(result, tmp_path, plots=False)
    assert (tmp_path / "voltages.png").read_bytes() == b"edited by hand"
    assert "voltages.png" not in _manifest(tmp_path)["files"]


def test_an_interrupted_run_says_so_and_the_next_run_cleans_up(tmp_path, result, monkeypatch):
    write_results(result, tmp_path, plots=True)
    old_pictures = sorted(p.name for p in tmp_path.glob("*.png"))
    real_write = run_folder.atomic_write_bytes
    calls = []

    def write_then_die(path, data):
        calls.append(path.name)
        if len(calls) == 3:  # the manifest (writing), results.csv, then: killed
            raise KeyboardInterrupt
        real_write(path, data)

    monkeypatch.setattr(run_folder, "atomic_write_bytes", write_then_die)
    with pytest.raises(KeyboardInterrupt):
        write_results(result, tmp_path, plots=False)
    monkeypatch.setattr(run_folder, "atomic_write_bytes", real_write)
    interrupted = _manifest(tmp_path)
    assert interrupted["status"] == "writing"
    assert interrupted["files"]["results.csv"] is None  # being written by the dead run
    assert set(old_pictures) <= set(interrupted["files"])  # the old run's, still listed

    (tmp_path / ".results.csv.k3j2x1ab.csv").write_bytes(b"0" * 1000)  # a kill mid-write's
    (tmp_path / ".my-notes.txt").write_text("mine")  # not a temporary of the run's
    # an editor's swap and undo files of a run's file: the user's (before: removed too)
    (tmp_path / ".params.toml.swp").write_text("vim")
    (tmp_path / ".results.csv.un~").write_text("vim")
    write_results(result, tmp_path, plots=False)
    assert _manifest(tmp_path)["status"] == "complete"
    assert not list(tmp_path.glob("*.png"))
    left = sorted(p.name for p in tmp_path.glob(".*"))
    assert left == [".my-notes.txt", ".params.toml.swp", ".results.csv.un~"]


def test_two_runs_into_one_folder_at_once_leave_the_last_whole(tmp_path, result, monkeypatch):
    """The second commit waits for the first's lock: the folder is one run, never a mix."""
    import threading

    inside, release = threading.Event(), threading.Event()
    real_write = run_folder.atomic_write_bytes
    order = []

    def slow_first(path, data):
        if threading.current_thread().name == "first" and path.name == "results.csv":
            inside.set()
            release.wait(10)
        order.append((threading.current_thread().name, path.name))
        real_write(path, data)

    monkeypatch.setattr(run_folder, "atomic_write_bytes", slow_first)
    first = threading.Thread(target=write_results, args=(result, tmp_path), name="first")
    second = threading.Thread(target=write_results, args=(result, tmp_path), name="second")
    first.start()
    assert inside.wait(10)
    second.start()
    second.join(0.5)
    assert second.is_alive()  # waiting for the folder
    release.set()
    first.join(10)
    second.join(10)
    names = [name for name, _ in order]
    assert names == sorted(names, key=lambda who: who == "second")  # one run, then the other
    assert _manifest(tmp_path)["status"] == "complete"


def test_an_added_animation_belongs_to_the_run_and_is_replaced_with_it(tmp_path, result):
    write_results(result, tmp_path, plots=False)
    animation = tmp_path / "animation.gif"
    animation.write_bytes(b"GIF89a")
    RunFolder(tmp_path).add(animation.name, animation)
    assert _manifest(tmp_path)["files"]["animation.gif"] == hashlib.sha256(b"GIF89a").hexdigest()
    write_results(result, tmp_path, plots=False)
    assert not animation.exists()


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{not json", r"run\.json is not a run manifest"),
        ('{"files": {"../../etc/passwd": null}}', r"its files are not names in the folder"),
        ('{"status": "complete"}', r"run\.json is not a run manifest \('files'\)"),
    ],
)
def test_a_manifest_that_is_not_ours_is_refused_and_nothing_removed(
    tmp_path, result, content, message
):
    (tmp_path / MANIFEST).write_text(content)
    (tmp_path / "results.csv").write_text("mine\n")
    with pytest.raises(OutputError, match=message):
        write_results(result, tmp_path, plots=False)
    assert (tmp_path / "results.csv").read_text() == "mine\n"
    assert (tmp_path / MANIFEST).read_text() == content


def test_a_sweep_folder_is_refused(tmp_path, result):
    (tmp_path / "sweep.json").write_text("{}")
    with pytest.raises(OutputError, match=r"holds a sweep \(sweep\.json\): choose another folder"):
        write_results(result, tmp_path, plots=False)


def test_a_file_edited_since_its_run_that_the_next_run_writes_is_refused_not_replaced(
    tmp_path, result
):
    """The README's promise, "one edited by hand is kept", for a file the next run writes
    too (before: metrics.json replaced silently): refused before anything is drawn or
    written, the edit and the manifest untouched; with force, replaced."""
    write_results(result, tmp_path, plots=False)
    metrics = tmp_path / "metrics.json"
    metrics.write_text('{"mine": "edited"}')
    manifest = (tmp_path / MANIFEST).read_bytes()
    with pytest.raises(OutputError, match=r"metrics\.json changed since maryland wrote it "
                       r"\(by hand\?\), and this run would replace it: .* --force"):  # fmt: skip
        write_results(result, tmp_path, plots=True)
    assert metrics.read_text() == '{"mine": "edited"}'
    assert (tmp_path / MANIFEST).read_bytes() == manifest
    assert not (tmp_path / "voltages.png").exists()
    write_results(result, tmp_path, plots=False, force=True)
    assert json.loads(metrics.read_text())["steps"] == result.metrics.steps


def test_a_file_of_the_same_name_that_is_no_runs_is_refused(tmp_path, result):
    (tmp_path / "results.csv").write_text("my own log\n")
    with pytest.raises(OutputError, match=r"results\.csv is not a run's, and this run would "
                       r"replace it"):  # fmt: skip
        write_results(result, tmp_path, plots=False)
    assert (tmp_path / "results.csv").read_text() == "my own log\n"
    assert write_results(result, tmp_path, plots=False, csv=False)  # not written: no conflict
    assert (tmp_path / "results.csv").read_text() == "my own log\n"


def test_the_plots_names_are_the_ones_a_folder_is_checked_for(result):
    from maryland.runtime.outputs.plots import render_all

    assert sorted(render_all(result)) == sorted(run_folder.PLOT_FILES)


def test_the_csv_reads_back_to_the_npz_bit_for_bit(tmp_path, result):
    """Shortest round-trip text (before: 10 significant digits), the same columns."""
    import numpy as np

    write_results(result, tmp_path, plots=False)
    header = (tmp_path / "results.csv").read_text().split("\n", 1)[0].split(",")
    table = np.loadtxt(tmp_path / "results.csv", delimiter=",", skiprows=1)
    with np.load(tmp_path / "results.npz") as npz:
        assert header == list(npz.files)
        for k, name in enumerate(header):
            assert np.array_equal(table[:, k], npz[name]), name
