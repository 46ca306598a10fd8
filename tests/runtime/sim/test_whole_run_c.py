"""The generated whole-run C, every build, against CasADi's C for the same step.

Every build of ``generated/maryland_run.c`` (W = 1, 2, 4, 8 lanes; libmvec
where the CPU runs its variant, libm lane by lane everywhere) runs the paper
run and perturbed variants of it (masses, gains, a saturating voltage limit,
an initial error, a diverging and a discrete controller, joint friction) and is held to
CasADi's compiled chunked path: traces and metrics to 1e-12 relative, the
same divergence time, and lanes that do not disturb each other.

Without a limit and with the continuous controller everything is held to
1e-12. With a limit or a discrete controller the law itself is not smooth
(the anti-windup switch; the derivative K_d (e_k - e_(k-1)) / T, which
multiplies the last-bit differences of the two evaluation orders by K_d/T =
1e4 to 3e4 here): there the tracked quantities (p, theta1, the joint error,
the integral) are held to 1e-11, the voltage and what it drives (tau, lam,
p_dot) to 1e-8 under the limit; the discrete controller's are compared
through what they move (the tracked quantities and their metrics). A stiff
variant that chatters against the limit is chaotic and not compared.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from helpers import short_trajectory
from maryland import (
    Controller,
    PIDGains,
    Robot,
    RunSettings,
    Sampling,
    paper_gains,
    paper_trajectory,
)
from maryland.runtime.loop.structure import needs_general
from maryland.runtime.model.manifest import load_manifest
from maryland.runtime.model.params import MASS_NAMES, PARAM_NAMES, Friction
from maryland.runtime.sim.execution import executor, whole_run_c
from maryland.runtime.sim.execution.executor import execute
from maryland.runtime.sim.execution.inputs import prepare_batch, reference_inputs
from maryland.runtime.sim.execution.whole_run_c import cpu_levels

LEVELS = cpu_levels()
BUILDS = [
    pytest.param(
        lanes, libmvec,
        marks=[] if not libmvec or ("x86-64-v4" if lanes == 8 else "x86-64-v3") in LEVELS
        else [pytest.mark.skip(reason=f"this CPU has no libmvec variant for W = {lanes}")],
        id=f"W{lanes}-{'libmvec' if libmvec else 'libm'}",
    )
    for lanes in (1, 2, 4, 8)
    for libmvec in (False, True)
]  # fmt: skip


def _variants(robot, settings):
    """The paper run and perturbed variants, as one batch: the last two diverge; with a
    voltage limit or a discrete controller some others fail later (they fall out of
    the workspace, or their stiffer gains are too fast for the rate). A robot with
    friction has one frictionless variant among them (it runs in the ideal build)."""
    rng = np.random.default_rng(3)
    count = 11
    params = np.tile(robot.params.vector(), (count, 1))
    masses = [PARAM_NAMES.index(name) for name in MASS_NAMES]
    params[:, masses] *= rng.uniform(0.8, 1.2, size=(count, 4))
    params[0] = robot.params.vector()
    frictionless = Friction().entries()
    params[1, [PARAM_NAMES.index(name) for name in frictionless]] = list(frictionless.values())
    gains = np.tile(settings.controller.gains.as_array(), (count, 1))
    gains[3:6] *= rng.uniform(0.5, 3.0, size=(3, 3))
    gains[-2] = (1e4, 1e5, 1e4)  # too stiff for the step: diverges (chatters when limited)
    offsets = np.zeros((count, 3))
    offsets[6] = (0.0, 0.004, -0.003)
    offsets[-1] = (0.0, 0.0, 0.5)  # starts outside the workspace: non-finite at once
    reference = reference_inputs(robot, settings)
    overrides = dict(zip(("K_i", "K_p", "K_d", "offset_x", "offset_y", "offset_z"),
                         np.hstack([gains, offsets]).T, strict=True))  # fmt: skip
    return prepare_batch([reference], np.zeros(count, dtype=int), params, settings, overrides)


@pytest.fixture(scope="module", params=["unlimited", "limited", "discrete", "friction"])
def case(request, maryland):
    controller = Controller(paper_gains(maryland.params))
    if request.param == "friction":  # the whole law at work (smooth: held to 1e-12)
        friction = Friction(viscous=0.003, coulomb=0.02, static=0.03, stribeck_velocity=0.05)
        maryland = Robot(maryland.params.replace(friction=friction))
    if request.param == "limited":
        # The paper run peaks at 1.21 V: at 1.0 V every variant saturates (and holds).
        controller = dataclasses.replace(controller, voltage_limit=1.0)
    if request.param == "discrete":
        controller = dataclasses.replace(controller, sampling=Sampling(1000.0))
    settings = RunSettings(paper_trajectory(), controller)
    batch = _variants(maryland, settings)
    return batch, execute(batch, engine="casadi", threads=2)


def _time(failure: str) -> float:
    return float(failure.split("t = ")[1].split(" s")[0])


def _relative(a: np.ndarray, b: np.ndarray, scale: float | None = None) -> float:
    """max |a - b| over ``scale``, by default max |b|."""
    return float(np.abs(a - b).max() / (scale or max(np.abs(b).max(), 1e-300)))


@pytest.mark.parametrize(("lanes", "libmvec"), BUILDS)
def test_every_build_matches_casadi(case, lanes, libmvec):
    batch, expected = case
    library = whole_run_c._compile(load_manifest(), lanes, libmvec)
    got = executor._execute_generated(library, batch, 2, set(range(len(batch))))
    limited = batch.constants[0, batch.structure.constants["voltage_limit"]][0] < np.inf
    compared = [k for k in range(len(batch)) if not (limited and k == len(batch) - 2)]
    assert [got.failures[k] is None for k in compared] == [
        expected.failures[k] is None for k in compared
    ]
    assert got.failures[-1] == expected.failures[-1] == executor.divergence_message(0.001)
    for k in compared:
        if got.failures[k] is not None:
            assert _time(got.failures[k]) == pytest.approx(_time(expected.failures[k]), rel=0.01)
    succeeded = [k for k in compared if got.failures[k] is None]
    assert 0 in succeeded and len(succeeded) >= 6, got.failures
    discrete = batch.structure.mode == "discrete"
    smooth = not limited and not discrete
    tracked_states = ("p", "integral", "error_previous")
    for run in succeeded:
        mine, theirs = got.traces[run], expected.traces[run]
        angle = np.abs(theirs.outputs["theta1"]).max()  # joint errors: relative to the angles
        for name in batch.structure.state.names:
            if discrete and name not in tracked_states:
                continue
            tracked = name in tracked_states
            tolerance = 1e-12 if smooth else 1e-11 if tracked else 1e-8
            scale = angle if name == "error_previous" else None
            assert _relative(mine.states[name], theirs.states[name], scale) < tolerance, name
        for name in (
            ("theta1", "error") if discrete else ("theta1", "error", "voltage", "tau", "lam")
        ):
            tracked = name in ("theta1", "error")
            tolerance = 1e-12 if smooth else 1e-11 if tracked else 1e-8
            scale = angle if name == "error" else None
            assert _relative(mine.outputs[name], theirs.outputs[name], scale) < tolerance, name
        tracked_metrics = slice(0, 6)  # RMS and max joint errors
        compared_metrics = tracked_metrics if discrete else slice(0, -1)
        tolerance = 1e-12 if smooth else 1e-11 if discrete else 1e-8
        assert (
            _relative(got.metrics[run, compared_metrics], expected.metrics[run, compared_metrics])
            < tolerance
        )


def test_lanes_do_not_disturb_each_other(case):
    """Each run alone, and its batch reversed, give it the same numbers, bit for bit."""
    batch, _ = case
    together = execute(batch, threads=2, traces=False)
    order = np.arange(len(batch))[::-1]
    reversed_batch = dataclasses.replace(
        batch, reference_index=batch.reference_index[order], x0=batch.x0[order],
        params=batch.params[order], constants=batch.constants[order],
    )  # fmt: skip
    backwards = execute(reversed_batch, threads=1, traces=False)
    assert np.array_equal(backwards.metrics[order], together.metrics, equal_nan=True)
    for run in (0, 4, len(batch) - 1):
        alone = dataclasses.replace(
            batch, reference_index=batch.reference_index[[run]], x0=batch.x0[[run]],
            params=batch.params[[run]], constants=batch.constants[[run]],
        )  # fmt: skip
        single = execute(alone, traces=False)
        assert np.array_equal(single.metrics[0], together.metrics[run], equal_nan=True)
        assert single.failures[0] == together.failures[run]


@pytest.fixture(scope="module")
def split_and_scalar():
    """The 8-lane build for x86-64-v3 (an AVX2 CPU's W = 8: GCC splits the vectors into
    256-bit halves, libm lane by lane), built on every CPU with AVX2, AVX-512 ones too,
    and the scalar build (libmvec's packed calls). On an AVX2 CPU the first is BUILDS'
    W8-libm, from the cache."""
    if "x86-64-v3" not in LEVELS:
        pytest.skip("this CPU has no AVX2: no x86-64-v3 build")
    manifest = load_manifest()
    split = whole_run_c._compile(manifest, 8, False, level="x86-64-v3")
    return split, whole_run_c._compile(manifest, 1, True)


def _eleven(robot, controller, seeds=None, **overrides):
    """Eleven runs of the short trajectory (a group of 8 lanes, then one of 3 and 5 spare),
    the masses varied; the sixth, too stiff, diverges at once amid its group."""
    settings = RunSettings(short_trajectory(), controller, seed=5)
    count = 11
    params = np.tile(robot.params.vector(), (count, 1))
    masses = [PARAM_NAMES.index(name) for name in MASS_NAMES]
    params[:, masses] *= np.random.default_rng(5).uniform(0.8, 1.2, size=(count, 4))
    gains = np.tile(controller.gains.as_array(), (count, 1))
    gains[5] = (1e4, 1e5, 1e4)
    overrides |= dict(zip(("K_i", "K_p", "K_d"), gains.T, strict=True))
    reference = reference_inputs(robot, settings)
    return prepare_batch(
        [reference], np.zeros(count, dtype=int), params, settings, overrides, seeds=seeds
    )


@pytest.mark.parametrize("step", ["exact", "ideal"])
def test_the_split_8_lane_build_gives_the_scalar_builds_numbers(split_and_scalar, maryland, step):
    """The 8 lanes as an AVX2 CPU runs them (lane arrays, masks, each lane's noise drawn 16
    samples at a time, two groups of lanes on two threads) against the scalar build, each
    run alone. The exact step (friction, an encoder, noise of four seeds and one quiet
    run, a delay): every trace and metric bit for bit. The ideal one (libm's sin, cos and
    atan2 against libmvec's): test_every_build_matches_casadi's smooth case, 1e-12."""
    split, scalar = split_and_scalar
    gains = PIDGains(10.0, 16.78, 3.0)
    if step == "exact":
        friction = Friction(viscous=0.003, coulomb=0.02, static=0.03, stribeck_velocity=0.05)
        robot = Robot(maryland.params.replace(friction=friction))
        sampling = Sampling(1000.0, 0.002, encoder_counts=16384, noise_std=2e-4, delay_samples=1)
        noise = np.full(11, 2e-4)
        noise[8] = 0.0
        seeds = np.array([3, 4, 3, 9, 4, 3, 7, 8, 3, 5, 6])
        batch = _eleven(robot, Controller(gains, sampling), seeds, noise_std=noise)
    else:
        batch = _eleven(maryland, Controller(gains))
    general = needs_general(batch.structure, batch.params, batch.constants)
    assert general.all() if step == "exact" else not general.any()
    everything = set(range(len(batch)))
    got = executor._execute_generated(split, batch, 2, everything)
    expected = executor._execute_generated(scalar, batch, 1, everything)
    assert got.failures == expected.failures
    assert [k for k, failure in enumerate(got.failures) if failure is not None] == [5]
    if step == "exact":
        for run in range(len(batch)):
            for part in ("states", "outputs"):
                mine, theirs = getattr(got.traces[run], part), getattr(expected.traces[run], part)
                for name in theirs:
                    np.testing.assert_array_equal(mine[name], theirs[name], f"run {run}: {name}")
        np.testing.assert_array_equal(got.metrics, expected.metrics, "the metrics")
        return
    for run in (k for k in everything if got.failures[k] is None):
        mine, theirs = got.traces[run], expected.traces[run]
        angle = np.abs(theirs.outputs["theta1"]).max()  # joint errors: relative to the angles
        for name in batch.structure.state.names:
            scale = angle if name == "error_previous" else None
            assert _relative(mine.states[name], theirs.states[name], scale) < 1e-12, (run, name)
        for name in ("theta1", "error", "voltage", "tau", "lam"):
            scale = angle if name == "error" else None
            assert _relative(mine.outputs[name], theirs.outputs[name], scale) < 1e-12, (run, name)
        assert _relative(got.metrics[run, :-1], expected.metrics[run, :-1]) < 1e-12
        assert got.metrics[run, -1] == expected.metrics[run, -1] == -1


FALLBACK = textwrap.dedent(
    """
    import os, sys, warnings
    from maryland.runtime.sim.execution.whole_run_c import load_run_library
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        first = load_run_library(int(sys.argv[1]))
        again = load_run_library(int(sys.argv[1]))
    print(first.lanes if first else None, first.libmvec if first else None, len(caught),
          caught[0].message if caught else "")
    """
)


def _refusing_compiler(tmp_path, refused: str) -> str:
    """A C compiler that fails when ``refused`` is among its arguments."""
    wrapper = tmp_path / "cc"
    wrapper.write_text(
        f'#!/bin/sh\nfor a in "$@"; do [ "$a" = "{refused}" ] && '
        f'{{ echo "cc: {refused} refused" >&2; exit 1; }}; done\nexec gcc "$@"\n'
    )
    wrapper.chmod(0o755)
    return str(wrapper)


@pytest.mark.parametrize(
    ("refused", "expected"),
    [("-lmvec", "4 False"), ("-march=x86-64-v3", "1 False"), ("-O3", "None None")],
    ids=["no libmvec", "no vector compiler", "no build"],
)
def test_missing_libmvec_or_vector_compiler_falls_back_with_one_warning(
    tmp_path, refused, expected
):
    if "x86-64-v3" not in LEVELS:
        pytest.skip("this CPU has no AVX2: the vector builds are not tried")
    env = {
        **os.environ, "CC": _refusing_compiler(tmp_path, refused), "MARYLAND_LANES": "4",
        "MARYLAND_CACHE_DIR": str(tmp_path / "cache"),
    }  # fmt: skip
    result = subprocess.run(
        [sys.executable, "-c", FALLBACK, "4"], env=env, capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    lanes, libmvec, warned, message = result.stdout.split(" ", 3)
    assert f"{lanes} {libmvec}" == expected
    assert warned == "1" and (refused in message or expected == "None None")
