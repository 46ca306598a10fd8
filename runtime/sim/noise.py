"""The measurement noise's draws: reproducible per run whatever runs beside it.

A run's noise is a stream of standard normal draws from NumPy's Philox, a
counter-based generator, keyed by the run's seed alone; the discrete
controller's j-th sample takes the stream's next three draws (one per joint),
in sample order, and the step scales them by ``noise_std``
(`..loop.graph`). The draws are precomputed here, per run, rather than
generated in the C loop: every engine (the whole-run C in any number of lanes,
CasADi's C and VM, the gradients) then reads the same numbers from the run's
inputs, and the step stays the SX graph that CasADi can differentiate (SX has
no integer arithmetic for a counter-based hash). A run's draws depend on its
seed only, not on its lane, its group, its worker or a resumed study.

A sweep gives each variant its own seed, `variant_seeds` (the study's seed and
the variant's index mixed by SplitMix64), recorded in its row's ``seed``:
``maryland simulate --seed`` with it reproduces the row.
"""

from __future__ import annotations

import numpy as np

from .settings import checked_seed


def standard_draws(seed: int, samples: int) -> np.ndarray:
    """The first ``samples`` samples' standard normal draws of the run of ``seed``, shape
    (samples, 3): row j is the controller's j-th sample, one column per joint."""
    generator = np.random.Generator(np.random.Philox(key=checked_seed(seed)))
    return generator.standard_normal((samples, 3))


def noise_inputs(seed: int, ticks: np.ndarray) -> np.ndarray:
    """The ``noise`` input of each of a run's rows, shape (rows, 3), from where its
    controller samples (``ticks``, bool (rows,)): the draws of the j-th sample at the j-th
    tick, zero between (the controller does not read them)."""
    rows = np.zeros((len(ticks), 3))
    rows[ticks] = standard_draws(seed, int(np.count_nonzero(ticks)))
    return rows


def variant_seeds(seed: int, variants: np.ndarray) -> np.ndarray:
    """The seeds of a study's variants ``variants`` (indices >= 0, (n,)) under the study's
    ``seed``, int64 (n,): SplitMix64's output for the variant's place in the seed's stream,
    so that every variant draws its own noise, the same on every run of the study."""
    with np.errstate(over="ignore"):  # (the mixing wraps modulo 2**64 by design)
        z = np.uint64(checked_seed(seed)) + (
            np.asarray(variants, dtype=np.uint64) + np.uint64(1)
        ) * np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z ^= z >> np.uint64(31)
    return (z >> np.uint64(1)).astype(np.int64)  # below SEED_LIMIT: a seed
