"""A repeated run reuses its reference, by value and only where nothing it depends on differs."""

from __future__ import annotations

import dataclasses
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from helpers import short_trajectory
from maryland import Armature, Controller, Motor, RunSettings, Sampling, paper_gains, simulate
from maryland.runtime.sim.execution.inputs import REFERENCES, ReferenceCache, reference_inputs
from maryland.runtime.sim.setup.trajectory import Scaled


@pytest.fixture()
def settings(maryland_params) -> RunSettings:
    return RunSettings(short_trajectory(), Controller(paper_gains(maryland_params)))


def _same_run(a, b) -> bool:
    return all(np.array_equal(getattr(a, name), getattr(b, name))
               for name in ("p", "theta1", "voltage", "error", "position_error"))  # fmt: skip


def test_a_repeated_run_takes_its_reference_from_the_cache(maryland, settings):
    REFERENCES.clear()
    first = simulate(maryland, settings)
    again = simulate(maryland, dataclasses.replace(settings, trajectory=short_trajectory()))
    assert len(REFERENCES) == 1  # a new, equal trajectory object: the same key
    assert _same_run(first, again)
    reference = reference_inputs(maryland, settings)
    assert not reference.u.flags.writeable and not first.p_ref.flags.writeable  # shared


def test_what_the_reference_depends_on_is_in_its_key(maryland, settings):
    """Another loop structure (an armature, a discrete controller), step or scale of the
    same trajectory and geometry gets its own reference: the same run as uncached."""
    variants = [
        dataclasses.replace(settings, motor=Motor(armature=Armature(1.0, 1e-3, 0.99, 0.99))),
        dataclasses.replace(
            settings,
            controller=dataclasses.replace(settings.controller, sampling=Sampling(500.0)),
        ),
        dataclasses.replace(settings, dt=5e-4),
        dataclasses.replace(settings, trajectory=Scaled(settings.trajectory, 0.5)),
    ]
    simulate(maryland, settings)
    cached = [simulate(maryland, variant) for variant in variants]
    for variant, run in zip(variants, cached, strict=True):
        REFERENCES.clear()
        assert _same_run(run, simulate(maryland, variant))


def test_a_trajectory_without_a_cache_key_is_never_cached(maryland, settings):
    @dataclasses.dataclass(frozen=True)
    class Custom:
        inner: object
        name: str = "custom"

        @property
        def duration(self) -> float:
            return self.inner.duration

        def evaluate(self, t):
            return self.inner.evaluate(t)

    REFERENCES.clear()
    custom = dataclasses.replace(settings, trajectory=Custom(settings.trajectory))
    assert _same_run(simulate(maryland, custom), simulate(maryland, settings))
    assert len(REFERENCES) == 1  # the shipped trajectory's only


def test_runs_from_two_threads_at_once_get_the_numbers_of_one(maryland_params, settings):
    from maryland import Robot

    REFERENCES.clear()
    alone = simulate(Robot(maryland_params), settings)
    with ThreadPoolExecutor(2) as pool:
        runs = list(pool.map(lambda _: simulate(Robot(maryland_params), settings), range(4)))
    assert all(_same_run(alone, run) for run in runs)


def test_the_cache_keeps_the_most_recent_within_its_size(maryland, settings):
    reference = reference_inputs(maryland, settings)
    cache = ReferenceCache(max_bytes=int(2.5 * reference.nbytes))
    for key in ("a", "b", "c"):
        cache.put(key, reference)
    assert len(cache) == 2 and cache.get("a") is None and cache.get("c") is reference
    cache.get("b")  # now the most recent: "c" goes first
    cache.put("d", reference)
    assert cache.get("c") is None and cache.get("b") is reference
