"""The poses to measure for a calibration (``maryland calibration-poses``).

The candidates. Random platform positions in the workspace's bounding box
(`.workspace.default_bounds`), or the user's own (their robot's safe region: the model
knows no collisions), kept where the robot works well: reachable `margin` away along
each axis and `margin` above the base plane (off the workspace's edge, where a limb is
stretched or folded flat, and off the plane where the FK's mirror image is near), and
with J's inverse condition number at least `.workspace.MIN_CONDITIONING` (away from
singularities): `.workspace.usable`.

The index. The predicted positioning error after the fit, averaged over the
candidates (which stand for the region the robot will work in): with M = sum_k B_k^T
Sigma_k^-1 B_k the fit's information (B_k the position's derivatives in the estimated
entries, `.calibration.position_jacobian`; Sigma_k = sd_p^2 I + sd_theta^2 J_k^-1
J_k^-T the position error plus the readings' error seen through the kinematics) and A the
mean of B_c^T B_c over the candidates, its RMS is sqrt(trace(M^-1 A)): I-optimality, the
average prediction variance. Why not D-optimality (det M, Borm and Menq's O1, reported
too): on the paper's robot its 30 poses at the workspace's far corners halved the
estimates' standard errors against 30 random ones but not the error of the positions
the robot is then sent to (a prototype's measurement over six seeded calibrations of a
robot 0.1-1 mm off its drawing: 18.8 against 19.1 um; the I-optimal 30: 11.9 against
19.1). It also takes the encoders' noise where J amplifies it. A greedy choice (each pose
the one that lowers the index most, a Woodbury update) then Fedorov's exchange choose from
thousands of candidates in seconds. The predicted standard errors are sqrt(diag(M^-1)).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..model.params import Params
from ..model.robot import Robot
from .calibration import FRAME_NAMES, position_jacobian, resolve_names
from .workspace import default_bounds, usable

#: Random candidates the poses are chosen from unless the user gives them.
DEFAULT_CANDIDATES = 3000
#: How far every axis-aligned step from a pose must stay reachable, m.
DEFAULT_EDGE_MARGIN = 0.01
#: The position error the prediction is for, m per coordinate, and the readings', rad.
DEFAULT_POSITION_SD = 20e-6
DEFAULT_READING_SD = 2e-5
#: Fedorov exchange passes at most (each tries to swap every chosen pose).
EXCHANGE_PASSES = 10


@dataclass
class PoseChoice:
    """What `choose_poses` found.

    Attributes
    ----------
    positions : ndarray, shape (N, 3), m
        The chosen platform positions (base frame).
    readings : ndarray, shape (N, 3), rad
        The start robot's encoder readings there (what to command).
    unknowns : tuple of str
        The entries (and frame entries) the index is for.
    positioning, random_positioning : float, m
        The index: the predicted RMS positioning error over the candidates after a fit on
        the chosen poses, and on as many random candidates.
    d_index, random_d_index : float
        The D index of both (the geometric mean of the whitened, scaled Jacobian's
        singular values; larger is more information).
    standard_errors, random_standard_errors : dict of str to float
        The fit's predicted standard errors (SI) on each set.
    candidates : int
        The candidates the choice was made from (after the margin and conditioning).
    """

    positions: np.ndarray
    readings: np.ndarray
    unknowns: tuple[str, ...]
    positioning: float
    random_positioning: float
    d_index: float
    random_d_index: float
    standard_errors: dict[str, float]
    random_standard_errors: dict[str, float]
    candidates: int


def random_candidates(robot: Robot, count: int, margin: float, seed: int) -> np.ndarray:
    """``count`` random usable positions (`usable`) in the workspace's box, m."""
    rng = np.random.default_rng(seed)
    low, high = (np.array(side) for side in zip(*default_bounds(robot), strict=True))
    found: list[np.ndarray] = []
    total, drawn = 0, 0
    while total < count:
        points = rng.uniform(low, high, (4 * count, 3))
        drawn += len(points)
        kept = points[usable(robot, points, margin)]
        found.append(kept)
        total += len(kept)
        if drawn > 400 * count and total == 0:
            raise ParameterError(
                f"no position of {robot.params.name} is reachable {margin:g} m from the "
                "workspace's edge with a well-conditioned J: a smaller --margin"
            )
    return np.concatenate(found)[:count]


def _gains(blocks: np.ndarray, information: np.ndarray, region: np.ndarray) -> np.ndarray:
    """What adding each candidate c takes off trace(M^-1 A) (Woodbury: trace(S_c^-1 U_c A
    U_c^T), U_c = B_c M^-1, S_c = I + U_c B_c^T), B_c whitened."""
    inverse = np.linalg.inv(information)
    u = blocks @ inverse
    s = np.eye(3) + np.einsum("cij,ckj->cik", u, blocks)
    return np.einsum("cij,cji->c", np.linalg.inv(s), np.einsum("cij,jk,clk->cil", u, region, u))


def _information(blocks: np.ndarray, chosen: Sequence[int] | np.ndarray) -> np.ndarray:
    picked = blocks[np.asarray(chosen, dtype=int)]
    return np.einsum("cji,cjk->ik", picked, picked)


def _d_index(blocks: np.ndarray, chosen: np.ndarray) -> float:
    sign, logdet = np.linalg.slogdet(_information(blocks, chosen))
    return math.exp(logdet / (2 * blocks.shape[2])) if sign > 0 else 0.0


def _predicted(blocks: np.ndarray, chosen: np.ndarray, region: np.ndarray) -> float:
    """sqrt(trace(M^-1 A)) of the ``chosen`` poses (whitened blocks: in the noise's units)."""
    return math.sqrt(float(np.trace(np.linalg.solve(_information(blocks, chosen), region))))


def _whitened(params: Params, blocks: np.ndarray, points: np.ndarray, position_sd: float,
              reading_sd: float) -> np.ndarray:  # fmt: skip
    """``blocks`` (n, 3, u) divided by each pose's error (Sigma_k^-1/2 B_k): the position's
    and the readings' seen through J^-1, in units of ``position_sd``."""
    inverse = np.linalg.inv(Robot(params).jacobian(points))  # dp = J^-1 dtheta1
    covariance = np.eye(3) + (reading_sd / position_sd) ** 2 * inverse @ inverse.transpose(0, 2, 1)
    cholesky = np.linalg.cholesky(np.linalg.inv(covariance))
    return cholesky.transpose(0, 2, 1) @ blocks


def choose_poses(
    params: Params,
    count: int,
    estimate: str | Sequence[str] = "geometry",
    frame: str = "base",
    candidates: np.ndarray | None = None,
    margin: float = DEFAULT_EDGE_MARGIN,
    position_sd: float = DEFAULT_POSITION_SD,
    reading_sd: float = DEFAULT_READING_SD,
    seed: int = 0,
    rows: Sequence[str] = (),
) -> PoseChoice:
    """The ``count`` poses of the candidates with the least predicted positioning error
    after a fit of ``estimate`` (the module's index).

    Parameters
    ----------
    params : Params
        The start robot (the drawing).
    count : int
        Poses to choose.
    estimate, frame
        As `.calibration.calibrate` takes them.
    candidates : ndarray, shape (n, 3), m, optional
        Positions to choose from (each must be reachable; those too near the edge or a
        singularity are left out); default `DEFAULT_CANDIDATES` random ones.
    margin : float, m
        The distance from the workspace's edge (`usable`).
    position_sd, reading_sd : float, m and rad
        The measurement's position error per coordinate and the readings' error.
    seed : int
        The random candidates' and the random comparison's seed.
    rows : sequence of str, optional
        Where each candidate came from, for messages (default "candidate row k").

    Raises
    ------
    ParameterError
        Too few poses for the unknowns, more than the candidates, an unreachable
        candidate (its row named), a bad margin or standard deviation.
    """
    names, _ = resolve_names(estimate, frame)
    unknowns = (*names, *(FRAME_NAMES if frame == "fit" else ()))
    needed = -(-(len(unknowns) + 1) // 3)
    if isinstance(count, bool) or not isinstance(count, int) or count < needed:
        raise ParameterError(
            f"--count {count!r}: {len(unknowns)} unknowns need at least {needed} poses (3 "
            "equations each, one more equation than unknowns)"
        )
    if not (math.isfinite(margin) and margin >= 0):
        raise ParameterError(f"--margin {margin!r} must be a distance >= 0 in m")
    if not (math.isfinite(position_sd) and position_sd > 0):
        raise ParameterError(f"--position-sd {position_sd!r} must be a positive length in m")
    if not (math.isfinite(reading_sd) and reading_sd >= 0):
        raise ParameterError(f"--reading-sd {reading_sd!r} must be an angle >= 0 in rad")
    robot = Robot(params)
    if candidates is None:
        pool = random_candidates(robot, DEFAULT_CANDIDATES, margin, seed)
    else:
        pool = np.asarray(candidates, dtype=float)
        reach = robot.reachable(pool)
        if not reach.all():
            row = int(np.argmin(reach))
            where = rows[row] if rows else f"candidate row {row + 1}"
            raise ParameterError(
                f"{where}: p = {pool[row].tolist()} m is not reachable by {params.name}"
            )
        pool = pool[usable(robot, pool, margin)]
    if len(pool) < count:
        raise ParameterError(
            f"--count {count}: only {len(pool)} candidates are {margin:g} m from the edge "
            "and well-conditioned; give more candidates, a smaller --margin or --count"
        )
    blocks = position_jacobian(params, names, frame, pool)
    scale = np.linalg.norm(blocks, axis=(0, 1)) / math.sqrt(len(pool))  # columns alike
    region = np.einsum("cji,cjk->ik", blocks / scale, blocks / scale) / len(pool)
    whitened = _whitened(params, blocks / scale, pool, position_sd, reading_sd)
    chosen = _exchange(whitened, _greedy(whitened, count, region), region)
    random = np.random.default_rng(seed + 1).choice(len(pool), size=count, replace=False)

    def errors(poses: np.ndarray) -> dict[str, float]:
        covariance = np.linalg.inv(_information(whitened, poses))
        values = position_sd * np.sqrt(np.diag(covariance)) / scale
        return dict(zip(unknowns, values.tolist(), strict=True))

    return PoseChoice(
        positions=pool[chosen], readings=params.readings(robot.ik(pool[chosen])[..., 0]),
        unknowns=unknowns,
        positioning=position_sd * _predicted(whitened, chosen, region),
        random_positioning=position_sd * _predicted(whitened, random, region),
        d_index=_d_index(whitened, chosen), random_d_index=_d_index(whitened, random),
        standard_errors=errors(chosen), random_standard_errors=errors(random),
        candidates=len(pool),
    )  # fmt: skip


def _regularised(blocks: np.ndarray, chosen: Sequence[int]) -> np.ndarray:
    """M of the ``chosen`` poses plus a small ridge, so that fewer poses than the unknowns
    need still have an index to lower."""
    return _information(blocks, chosen) + 1e-9 * np.eye(blocks.shape[2])


def _greedy(blocks: np.ndarray, count: int, region: np.ndarray) -> list[int]:
    """Poses added one by one, each the candidate that lowers trace(M^-1 A) most."""
    chosen: list[int] = []
    for _ in range(count):
        gains = _gains(blocks, _regularised(blocks, chosen), region)
        gains[chosen] = -np.inf
        chosen.append(int(np.argmax(gains)))
    return chosen


def _exchange(blocks: np.ndarray, chosen: list[int], region: np.ndarray) -> np.ndarray:
    """Fedorov's exchange: each chosen pose swapped for the candidate that lowers the
    index most without it, while a swap lowers it; at most `EXCHANGE_PASSES` passes."""
    chosen = list(chosen)
    for _ in range(EXCHANGE_PASSES):
        swapped = False
        for position in range(len(chosen)):
            rest = chosen[:position] + chosen[position + 1 :]
            gains = _gains(blocks, _regularised(blocks, rest), region)
            gains[rest] = -np.inf
            best = int(np.argmax(gains))
            if gains[best] > gains[chosen[position]] * (1 + 1e-9):
                chosen[position] = best
                swapped = True
        if not swapped:
            break
    return np.array(chosen)
