"""The measurement noise's draws: reproducible per run whatever runs beside it.

A run's noise is keyed by its seed alone. The discrete controller's j-th sample
(from 0) reads three standard normal draws, one per joint, made from words 2 j
and 2 j + 1 of Philox4x64-10 under key (seed, 0), a counter-based generator
(NumPy's ``Philox(key=seed)``, whose raw stream is its blocks of four 64-bit
words, counters 1, 2, ...): the top 23 bits k of each word's high and low 32-bit
halves give four uniforms u = (2 k + 1) 2^-24 in (0, 1), and Box-Muller in
single precision three normals, (n_1, n_2) = sqrt(-2 ln u_0) (cos, sin)(2 pi
u_1) and n_3 = sqrt(-2 ln u_2) cos(2 pi u_3). Single precision is ample for a
measurement's noise (7 digits of a draw whose size is noise_std; the tails end
at 5.8 sigma, probability 8e-9), and it halves the cost. The step scales the
draws by ``noise_std`` (`...loop.graph`).

The whole-run C makes the draws in its loop, each lane from its own seed at its
own controller's samples (`derive.run_c.NOISE_DRAWS`): a draw is a function of
(seed, sample) alone, so it does not depend on the lane, the group, the number
of lanes, the worker or a resumed study, and a Monte Carlo makes and copies no
per-run array of draws (in NumPy that cost a quarter of a noisy run;
scripts/README.md). Its logf, sinf and cosf are libmvec's same 8-lane routines
in every build, so every build draws the same bits. The engines that read the
draws from the run's inputs instead (CasADi's and the gradients', whose SX
graph has no integer arithmetic for the counter-based hash) take the loop's
own draws from the library (`loop_draws`); `standard_draws` is the definition
in NumPy: the same words, and draws within a few single-precision ulps (its
log, sin and cos are NumPy's), the check of the C and the draws where no build
of the C loads.

A sweep gives each variant its own seed, `variant_seeds` (the study's seed and
the variant's index mixed by SplitMix64), recorded in its row's ``seed``:
``maryland simulate --seed`` with it reproduces the row.
"""

from __future__ import annotations

import numpy as np

from ..setup.settings import checked_seed
from .whole_run_c import load_run_library

#: The uniforms' bits: the top 23 of each 32-bit half of a word.
_HALF_BITS, _UNIFORM_BITS = 32, 23


def standard_draws(seed: int, samples: int) -> np.ndarray:
    """The first ``samples`` samples' standard normal draws of the run of ``seed`` by the
    definition, in NumPy, shape (samples, 3): row j is the controller's j-th sample, one
    column per joint."""
    blocks = -(-samples // 2)  # two samples a block
    words = np.random.Philox(key=checked_seed(seed)).random_raw(4 * blocks)
    pairs = words.reshape(-1, 2)[:samples]  # sample j: words 2 j, 2 j + 1
    halves = np.stack([pairs >> np.uint64(_HALF_BITS), pairs], axis=2).reshape(-1, 4)
    top = (halves >> np.uint64(_HALF_BITS - _UNIFORM_BITS)) & np.uint64(2**_UNIFORM_BITS - 1)
    uniforms = (2 * top + 1).astype(np.float32) * np.float32(2.0 ** -(_UNIFORM_BITS + 1))
    radius = np.sqrt(np.float32(-2.0) * np.log(uniforms[:, [0, 2]]))
    angle = np.float32(2.0 * np.pi) * uniforms[:, [1, 3]]
    draws = [radius[:, 0] * np.cos(angle[:, 0]), radius[:, 0] * np.sin(angle[:, 0]),
             radius[:, 1] * np.cos(angle[:, 1])]  # fmt: skip
    return np.stack(draws, axis=1).astype(np.float64)


def loop_draws(seed: int, samples: int) -> np.ndarray:
    """The draws of `standard_draws` as the whole-run C makes them, bit for bit (any of
    its builds: the scalar one), or `standard_draws` where no build of it loads here."""
    library = load_run_library(1)
    if library is None:
        return standard_draws(seed, samples)
    return library.noise_draws(seed, samples)


def noise_inputs(seed: int, ticks: np.ndarray) -> np.ndarray:
    """The ``noise`` input of each of a run's rows, shape (rows, 3), from where its
    controller samples (``ticks``, bool (rows,)): the draws of the j-th sample at the j-th
    tick (`loop_draws`), zero between (the controller does not read them)."""
    rows = np.zeros((len(ticks), 3))
    rows[ticks] = loop_draws(seed, int(np.count_nonzero(ticks)))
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
