"""Experiment designs: reproducible from the seed, bounds respected, errors named."""

from __future__ import annotations

import numpy as np
import pytest

from maryland import ParameterError
from maryland.runtime.studies.designs import Design, Factor


def test_grid_is_the_cartesian_product_last_factor_fastest():
    design = Design(
        "grid", (Factor("a", values=(1.0, 2.0)), Factor("b", values=(10.0, 20.0, 30.0)))
    )
    assert design.table().tolist() == [
        [1, 10], [1, 20], [1, 30], [2, 10], [2, 20], [2, 30],
    ]  # fmt: skip


@pytest.mark.parametrize("kind", ["random", "lhs"])
def test_sampled_designs_are_reproducible_and_bounded(kind):
    factors = (
        Factor("m_p", distribution="uniform", low=0.37, high=0.45),
        Factor("I_m", distribution="normal", mean=0.00434, std=0.0004, low=0.0039, high=0.0048),
    )
    first = Design(kind, factors, samples=500, seed=7).table()
    again = Design(kind, factors, samples=500, seed=7).table()
    other = Design(kind, factors, samples=500, seed=8).table()
    assert np.array_equal(first, again) and not np.array_equal(first, other)
    assert first.shape == (500, 2)
    assert (first[:, 0] >= 0.37).all() and (first[:, 0] < 0.45).all()
    assert (first[:, 1] >= 0.0039).all() and (first[:, 1] <= 0.0048).all()


def test_latin_hypercube_fills_every_stratum_once():
    n = 50
    design = Design(
        "lhs", (Factor("x", distribution="uniform", low=0.0, high=1.0),), samples=n, seed=3
    )
    strata = np.floor(design.table()[:, 0] * n).astype(int)
    assert sorted(strata.tolist()) == list(range(n))


def test_normal_samples_have_the_asked_moments():
    design = Design(
        "random", (Factor("g", distribution="normal", mean=9.81, std=0.1),), samples=20000, seed=1
    )
    values = design.table()[:, 0]
    assert values.mean() == pytest.approx(9.81, abs=0.005)
    assert values.std() == pytest.approx(0.1, rel=0.03)


def test_from_toml_mapping():
    design = Design.from_mapping(
        {
            "design": {"kind": "lhs", "samples": 10, "seed": 4},
            "factor": [
                {"name": "m_p", "distribution": "uniform", "low": 0.3, "high": 0.5},
                {"name": "K_p", "distribution": "normal", "mean": 16.78, "std": 1.0},
            ],
        }
    )
    assert design.names == ["m_p", "K_p"] and design.table().shape == (10, 2)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"factor": [{"name": "a", "values": [1]}]}, r"\[design\] table is missing"),
        (
            {"design": {"kind": "sobol"}, "factor": [{"name": "a", "values": [1]}]},
            "design kind = 'sobol'",
        ),
        ({"design": {"kind": "grid"}, "factor": []}, r"no \[\[factor\]\] tables"),
        (
            {
                "design": {"kind": "random", "samples": 0},
                "factor": [{"name": "a", "distribution": "uniform", "low": 0, "high": 1}],
            },
            "samples = 0 must be a positive integer",
        ),
        (
            {
                "design": {"kind": "lhs", "samples": 1e12},
                "factor": [{"name": "a", "distribution": "uniform", "low": 0, "high": 1}],
            },
            r"samples = 1000000000000.0 must be a positive integer \(written without a point "
            r"or exponent: 1000000000000\)",
        ),
        (
            {
                "design": {"kind": "grid"},
                "factor": [{"name": "a", "distribution": "uniform", "low": 0, "high": 1}],
            },
            "needs values for every factor",
        ),
        (
            {
                "design": {"kind": "random", "samples": 3},
                "factor": [{"name": "a", "distribution": "uniform", "low": 1, "high": 0}],
            },
            "low = 1.0 must be below high = 0.0",
        ),
        (
            {
                "design": {"kind": "random", "samples": 3},
                "factor": [{"name": "a", "distribution": "normal", "mean": 1, "std": -1}],
            },
            r"std = -1.0 must be positive",
        ),
        (
            {
                "design": {"kind": "random", "samples": 3},
                "factor": [{"name": "a", "distribution": "beta"}],
            },
            "distribution = 'beta'",
        ),
        (
            {"design": {"kind": "grid", "seed": 1.5}, "factor": [{"name": "a", "values": [1]}]},
            r"design.seed = 1.5 must be a whole number in \[0, 2\*\*64\)",
        ),
        (
            {"design": {"kind": "grid"}, "factor": [{"name": "a", "values": [1], "step": 2}]},
            r"unknown key factor 'a'.step",
        ),
        (
            {
                "design": {"kind": "grid"},
                "factor": [{"name": "a", "values": [1]}, {"name": "a", "values": [2]}],
            },
            "factor names repeat",
        ),
    ],
)
def test_bad_designs_name_the_problem(data, message):
    with pytest.raises(ParameterError, match=message):
        Design.from_mapping(data)


@pytest.mark.parametrize("kind", ["grid", "random", "lhs"])
def test_rows_are_the_same_whatever_the_stretches_asked_for(kind):
    if kind == "grid":
        factors = (Factor("a", values=tuple(range(90))), Factor("b", values=tuple(range(100))))
        design = Design(kind, factors)
    else:
        factors = (
            Factor("a", distribution="uniform", low=0.0, high=1.0),
            Factor("b", distribution="normal", mean=0.0, std=1.0),
        )
        design = Design(kind, factors, samples=9000, seed=11)
    whole = design.table()
    assert whole.shape == (9000, 2)
    pieces = [design.rows(start, start + 1000) for start in range(0, 9000, 1000)]
    assert np.array_equal(np.concatenate(pieces), whole)  # across the blocks of BLOCK rows
    assert np.array_equal(design.rows(4090, 4100), whole[4090:4100])
    assert design.rows(8990, 20000).shape == (10, 2) and design.rows(9000, 9100).shape == (0, 2)


def test_a_million_row_design_is_streamed_not_held():
    design = Design.from_mapping(
        {
            "design": {"kind": "lhs", "samples": 1_000_000, "seed": 5},
            "factor": [{"name": "m_p", "distribution": "uniform", "low": 0.3, "high": 0.5}],
        }
    )
    tail = design.rows(999_990, 1_000_000)
    assert tail.shape == (10, 1) and ((0.3 <= tail) & (tail < 0.5)).all()
    assert np.array_equal(design.rows(500_000, 500_100), design.rows(499_000, 501_000)[1000:1100])


@pytest.mark.parametrize("seed", [-1, 2**64, 18446744073709551616, True])
def test_a_seed_outside_64_bits_is_refused(seed):
    factor = Factor("a", distribution="uniform", low=0.0, high=1.0)
    with pytest.raises(ParameterError, match=r"must be a whole number in \[0, 2\*\*64\)"):
        Design("random", (factor,), samples=10, seed=seed)


def test_a_huge_design_is_refused_before_anything_is_allocated():
    """A 1e9-point grid and a 1e9-sample hypercube, each named with its size; allowed, a
    grid streams, a hypercube too big for half the memory is refused still."""
    values = {"values": list(range(1000))}
    grid = {"design": {"kind": "grid"}, "factor": [{"name": n, **values} for n in "abc"]}
    with pytest.raises(ParameterError) as refused:
        Design.from_mapping(grid)
    message = str(refused.value)
    assert "the design has 1,000,000,000 variants (a grid of 1000 a x 1000 b x 1000 c)" in message
    assert (
        "more than max_variants = 10,000,000" in message and "--max-variants 1000000000" in message
    )
    allowed = Design.from_mapping(grid, max_variants=10**9)
    assert allowed.rows(10**9 - 1, 10**9).tolist() == [[999.0, 999.0, 999.0]]
    uniform = {"distribution": "uniform", "low": 0.0, "high": 1.0}
    lhs = {"design": {"kind": "lhs", "samples": 10**12}, "factor": [{"name": "a", **uniform}]}
    with pytest.raises(ParameterError, match=r"samples = 1,000,000,000,000\), more than"):
        Design.from_mapping(lhs)
    with pytest.raises(ParameterError, match=r"a Latin hypercube of 1,000,000,000,000 samples "
                       r"keeps a permutation .* use kind = \"random\""):  # fmt: skip
        Design.from_mapping(lhs, max_variants=10**12)
    with pytest.raises(ParameterError, match=r"max_variants = 0 must be a positive whole"):
        Design.from_mapping(lhs, max_variants=0)
