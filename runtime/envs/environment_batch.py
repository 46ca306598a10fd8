"""n environments of the robot at once, stepped in the lanes of the generated C.

`EnvironmentBatch` is what the single environment (n = 1) and the vector
environment (n = N) share, so that the two agree step for step: one call of
the generated ``maryland_environment_step`` advances every environment's plant
and observes it (`..sim.execution.whole_run_c.RunLibrary.environment_step`); the rest
is whole-array NumPy, with no Python loop over the environments except at a
reset (which draws from each environment's own generator).

One step of an environment, of `EnvironmentOptions.period` T:

1. the action a (3,), in [-1, 1] (clipped there, as the driver saturates), is
   the voltage a V_max, V_max = ``voltage_limit``; with ``delay_samples`` = K the
   motor gets the voltage of K steps ago (0 V until then: an environment's step is
   its controller's sample);
2. the plant (the loop's, `..loop.graph.build_environment_step`: friction, the
   driver's torque limit) runs ``substeps`` RK4 steps of T / substeps under it;
3. the observation `OBSERVATION`: the angles as the discrete loop measures them
   (noise of ``noise_std``, then an encoder of ``encoder_counts``), their rates
   (the model's J p_dot when the sensing is ideal, else the backward difference
   of the measured angles over T: what a controller without a tachometer has),
   and the reference at the new time (theta_ref, theta_dot_ref);
4. the reward exp(-|theta_ref - theta1| / `ERROR_SCALE`) - ``effort_weight`` |a|^2
   on the true angles (|.| the norm of the three): at most 1 a step, so an
   episode's return counts the steps it tracked and one that ends early forfeits
   the rest; the episode terminates where the state is no longer finite, the IK
   has no solution (the platform left the workspace) or a joint turns faster than
   `VELOCITY_BOUND` (that step's reward is 0 and its observation the last one
   inside); it is truncated at the trajectory's end (``track``) or after
   ``episode_duration`` (``reach``).

Measurement noise: environment e's noise at its k-th observation (k = 0 at the
reset) is sample k of the run noise of a key drawn at the reset from its
generator (`..sim.execution.noise`): a function of (key, k) alone, so it does not
depend on the environments beside it.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..choices import EnvironmentTask, parse_choice
from ..errors import ParameterError
from ..loop.layout import Layout
from ..loop.settings import LOOP_SETTINGS, Motor, Sampling, Setting, declared
from ..loop.structure import ENVIRONMENT_CONSTANTS, ENVIRONMENT_OBSERVED
from ..model.params import Params
from ..model.robot import Robot
from ..sim.execution.whole_run_c import RunLibrary, batch_lanes, load_run_library, thread_pool
from ..sim.setup.settings import DEFAULT_DT, SEED_LIMIT, SETTINGS
from ..sim.setup.trajectory import DEFAULT_TRAJECTORY, checked_motion, load_trajectory
from ..studies.excitation import WAYPOINT_BOX
from ..studies.weight_search import DEFAULT_TUNE_VOLTAGE_LIMIT

#: What an environment observes: the measured angles (rad), their rates (rad/s) and the
#: reference's (rad, rad/s).
OBSERVATION = Layout((("theta1", 3), ("theta1_dot", 3), ("theta_ref", 3), ("theta_dot_ref", 3)))
#: The rates' bound in the observation space, rad/s: a joint faster than this ends its
#: episode (the paper run's joints stay under 2 rad/s).
VELOCITY_BOUND = 50.0
#: The joint error (the norm of the three) at which a step's tracking reward is 1/e, rad:
#: the paper run's errors earn about 0.8, a target across the workspace (0.5 rad) 0.007.
ERROR_SCALE = 0.1
#: The most RK4 steps per environment step, and the longest delay, environment steps
#: (the delay line holds that many actions per environment).
MAX_SUBSTEPS, MAX_DELAY = 1000, 1000
#: The weight of |a|^2 (the action, voltages over V_max) in the reward.
DEFAULT_EFFORT_WEIGHT = 0.01
#: The start's random offset from the trajectory's start (``track``) or the workspace
#: box's centre (``reach``), uniform per axis within +- this, m.
DEFAULT_START_SPREAD = 0.002
#: A ``reach`` episode's length, s.
DEFAULT_EPISODE_DURATION = 2.0


#: The run settings an environment takes, by their names, and their defaults (the runs',
#: `..loop.settings`; the voltage limit's is the environments' own, finite).
_DEFAULTS = {
    d.field: d.default for holder in (Motor, Sampling) for d in declared(holder)
    if d.field in ("K_m", "torque_limit", "encoder_counts", "noise_std", "delay_samples")
}  # fmt: skip
_DEFAULTS["voltage_limit"] = DEFAULT_TUNE_VOLTAGE_LIMIT


def observation_bounds() -> tuple[np.ndarray, np.ndarray]:
    """The observation space's low and high, (`OBSERVATION`.width,) each."""
    high = OBSERVATION.join(
        {"theta1": np.full(3, np.pi), "theta1_dot": np.full(3, VELOCITY_BOUND),
         "theta_ref": np.full(3, np.pi), "theta_dot_ref": np.full(3, VELOCITY_BOUND)}
    )  # fmt: skip
    return -high, high


def _whole(name: str, value: Any, low: int, high: int | None = None) -> int:
    valid = f"a whole number >= {low}" + ("" if high is None else f" and <= {high}")
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise ParameterError(f"{name} = {value!r} must be {valid}")
    if value < low or (high is not None and value > high):
        raise ParameterError(f"{name} = {value} must be {valid}")
    return int(value)


def _nonnegative(name: str, value: Any, unit: str) -> float:
    number = isinstance(value, int | float | np.integer | np.floating)
    if isinstance(value, bool | np.bool_) or not number or not 0 <= value < math.inf:
        raise ParameterError(f"{name} = {value!r} {unit} must be a finite number >= 0")
    return float(value)


@dataclass(frozen=True)
class EnvironmentOptions:
    """One environment's task, plant, sensing and reward (every default declared above or
    where the runs declare it).

    Parameters
    ----------
    task : EnvironmentTask or str
        ``track`` (a trajectory's joint reference) or ``reach`` (a random target in
        the workspace box, `..studies.excitation.WAYPOINT_BOX`, at each reset).
    trajectory : str, optional
        ``track`` only: a preset or a trajectory TOML file (default ``paper``).
    period : float, s
        One step of the environment (an action held over it).
    substeps : int
        RK4 steps per environment step.
    K_m, voltage_limit, torque_limit : float
        The motor (N m/V), the action's scale V_max (V, finite) and the driver's torque
        limit (N m, inf: none): the run's settings of these names.
    encoder_counts, noise_std, delay_samples :
        The sensing, the run's settings of these names: counts per revolution (None:
        none), rad, and the action's delay in environment steps (its samples; up to
        `MAX_DELAY`, a ring of actions, where a run's step carries 4).
    effort_weight, start_spread : float
        The reward's weight of |a|^2 and the start's random offset (m).
    episode_duration : float, optional
        ``reach`` only: an episode's length, s (default `DEFAULT_EPISODE_DURATION`; a
        ``track`` episode lasts its trajectory).
    """

    task: EnvironmentTask | str = EnvironmentTask.TRACK
    trajectory: str | None = None
    period: float = DEFAULT_DT
    substeps: int = 1
    K_m: float = _DEFAULTS["K_m"]
    voltage_limit: float = DEFAULT_TUNE_VOLTAGE_LIMIT
    torque_limit: float = _DEFAULTS["torque_limit"]
    encoder_counts: int | None = _DEFAULTS["encoder_counts"]
    noise_std: float = _DEFAULTS["noise_std"]
    delay_samples: int = _DEFAULTS["delay_samples"]
    effort_weight: float = DEFAULT_EFFORT_WEIGHT
    start_spread: float = DEFAULT_START_SPREAD
    episode_duration: float | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "task", parse_choice(EnvironmentTask, "task", self.task))
        track = self.task is EnvironmentTask.TRACK
        for name, given in (("trajectory", not track), ("episode_duration", track)):
            if given and getattr(self, name) is not None:  # an option the task would ignore
                raise ParameterError(f"{name} is not an option of the {self.task} task")
        if track:
            trajectory = DEFAULT_TRAJECTORY if self.trajectory is None else self.trajectory
            if not isinstance(trajectory, str | Path):
                raise ParameterError(f"trajectory = {trajectory!r} must be a preset or a file")
            set_(self, "trajectory", str(trajectory))
        else:
            duration = self.episode_duration
            duration = DEFAULT_EPISODE_DURATION if duration is None else duration
            episode = Setting("episode_duration", "s", SETTINGS["duration"].rule)
            set_(self, "episode_duration", episode.check(duration))
        # the runs' rules under these names: the period is a step, the episode a duration
        set_(self, "period", Setting("period", "s", SETTINGS["dt"].rule).check(self.period))
        for name in _DEFAULTS:  # the run's rules under the run's names
            if name != "delay_samples":
                set_(self, name, LOOP_SETTINGS[name].checked(getattr(self, name)))
        if not math.isfinite(self.voltage_limit):
            raise ParameterError("voltage_limit = inf V: the action's scale must be finite")
        set_(self, "substeps", _whole("substeps", self.substeps, 1, MAX_SUBSTEPS))
        set_(self, "delay_samples", _whole("delay_samples", self.delay_samples, 0, MAX_DELAY))
        set_(self, "effort_weight", _nonnegative("effort_weight", self.effort_weight, ""))
        set_(self, "start_spread", _nonnegative("start_spread", self.start_spread, "m"))

    @classmethod
    def of(cls, options: dict[str, Any]) -> EnvironmentOptions:
        """Options from keywords, an unknown one refused with the valid names."""
        valid = [field.name for field in dataclasses.fields(cls)]
        unknown = sorted(set(options) - set(valid))
        if unknown:
            raise ParameterError(f"unknown option {unknown[0]!r}; valid: {', '.join(valid)}")
        return cls(**options)

    @property
    def ideal_sensing(self) -> bool:
        """No encoder and no noise: the observed rates are the model's."""
        return self.encoder_counts is None and self.noise_std == 0.0

    def constants(self) -> np.ndarray:
        """`..loop.structure.ENVIRONMENT_CONSTANTS` of these options."""
        return ENVIRONMENT_CONSTANTS.join(
            {"K_m": self.K_m, "torque_limit": self.torque_limit, "dt": self.period / self.substeps,
             "encoder_counts": float(self.encoder_counts or 0), "noise_std": self.noise_std}
        )  # fmt: skip


def robot_params(robot: Params | str | Path) -> Params:
    """A robot given as `Params`, a preset's name or a parameter TOML file."""
    if isinstance(robot, Params):
        return robot
    if isinstance(robot, Path) or (isinstance(robot, str) and robot.endswith(".toml")):
        return Params.from_toml(robot)
    if isinstance(robot, str):
        return Params.preset(robot)
    raise ParameterError(f"robot = {robot!r} must be Params, a preset's name or a TOML file")


def environment_library() -> RunLibrary:
    """The build of the generated C the environments step in (the widest this CPU runs)."""
    library = load_run_library(batch_lanes())
    if library is None:
        raise ParameterError(
            "the environments need the generated C compiled (no build works here: "
            "see the warning above)"
        )
    return library


class EnvironmentBatch:
    """n environments of one robot and one set of options (the module's docstring).

    Parameters
    ----------
    n : int
    robot : Params, str or Path
        `robot_params`'s.
    options : EnvironmentOptions
    threads : int
        Threads the plant's call is split over (ctypes releases the GIL).

    Attributes
    ----------
    state : ndarray, shape (n, 6)
        p (m) and p_dot (m/s) per environment.
    steps : ndarray of int, shape (n,)
        Steps since each environment's reset.
    episode_steps : int
        The step at which an episode is truncated.
    """

    def __init__(
        self, n: int, robot: Params | str | Path, options: EnvironmentOptions, threads: int = 1
    ) -> None:
        self.n = _whole("num_envs", n, 1)
        self.threads = _whole("threads", threads, 1)
        self.options = options
        self.params = robot_params(robot)
        if not self.params.has_dynamics:
            raise ParameterError(
                f"robot {self.params.name!r} has no masses: an environment needs its dynamics"
            )
        self._robot = Robot(self.params)
        self._param_vector = np.ascontiguousarray(self.params.vector(), dtype=np.float64)
        self._constants = options.constants()
        self._library = environment_library()
        self.low, self.high = observation_bounds()
        # what ends an episode: a joint rate beyond the bound or a reach beyond [-1, 1]
        rates, reach = ENVIRONMENT_OBSERVED["theta1_dot"], ENVIRONMENT_OBSERVED["reach"]
        assert rates.stop == reach.start  # one slice of the observed
        self._checked = slice(rates.start, reach.stop)
        self._limits = np.r_[np.full(3, VELOCITY_BOUND), np.ones(reach.stop - reach.start)]
        T = options.period
        if options.task is EnvironmentTask.TRACK:
            assert options.trajectory is not None  # (the track task's default is set)
            trajectory = load_trajectory(options.trajectory)
            self.episode_steps = max(1, round(trajectory.duration / T))
            times = np.arange(self.episode_steps + 1) * T
            p, p_dot, _ = checked_motion(trajectory, np.minimum(times, trajectory.duration))
            theta = self._robot.ik(p)[:, :, 0]
            theta_dot = np.einsum("nij,nj->ni", self._robot.jacobian(p), p_dot)
            self._table = np.ascontiguousarray(np.hstack([theta, theta_dot]))
            self._start = np.hstack([p[0], p_dot[0]])
        else:
            assert options.episode_duration is not None  # (the reach task's default is set)
            self.episode_steps = max(1, round(options.episode_duration / T))
            centre = np.array([sum(side) / 2 for side in WAYPOINT_BOX])
            self._start = np.hstack([centre, np.zeros(3)])
            self._targets = np.zeros((self.n, 6))
        self.state = np.zeros((self.n, 6))
        self.steps = np.zeros(self.n, dtype=np.int64)
        self._keys = np.zeros(self.n, dtype=np.int64)
        self._pending = np.zeros((self.n, options.delay_samples, 3))  # a ring ...
        self._due = 0  # ... whose entry due now is this one (all environments step together)
        self._measured = np.zeros((self.n, 3))
        self._observation = np.zeros((self.n, OBSERVATION.width))

    def _reference(self, rows: np.ndarray | slice) -> np.ndarray:
        """(theta_ref, theta_dot_ref) of ``rows`` at their current steps, (m, 6)."""
        if self.options.task is EnvironmentTask.TRACK:
            return self._table[np.minimum(self.steps[rows], self.episode_steps)]
        return self._targets[rows]

    def _advance(
        self, rows: np.ndarray | slice, voltage: np.ndarray | None, substeps: int
    ) -> np.ndarray:
        """The plant call for ``rows`` (all: a slice, split over the threads)."""
        noisy = self.options.noise_std > 0.0
        if isinstance(rows, slice) and self.threads > 1 and self.n >= 2 * self.threads:
            # this thread steps the first part while the pool's step the rest: a hand-off
            # to a Python thread costs ~0.1 ms, so two cores pay from a few thousand rows
            edges = np.linspace(0, self.n, self.threads + 1).astype(int)
            parts = [slice(a, b) for a, b in itertools.pairwise(edges)]

            def advance(part: slice) -> np.ndarray:
                return self._library.environment_step(
                    self.state[part], None if voltage is None else voltage[part],
                    self._param_vector, self._constants, substeps,
                    (self._keys[part], self.steps[part]) if noisy else None,
                )  # fmt: skip

            pool = thread_pool(self.threads - 1)
            others = [pool.submit(advance, part) for part in parts[1:]]
            first = advance(parts[0])
            return np.concatenate([first, *(future.result() for future in others)])
        state = self.state[rows]
        noise = (self._keys[rows], self.steps[rows]) if noisy else None
        observed = self._library.environment_step(
            state, voltage, self._param_vector, self._constants, substeps, noise
        )
        self.state[rows] = state
        return observed

    def reset(
        self, rows: np.ndarray, generators: list[np.random.Generator]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Reset environments ``rows`` (int (m,)), drawing from their ``generators``.

        Returns
        -------
        observation : ndarray, shape (m, `OBSERVATION`.width)
        observed : ndarray, shape (m, `..loop.structure.ENVIRONMENT_OBSERVED`.width)
            What the plant's call gave at the start (the true angles, their rates).
        """
        spread = self.options.start_spread
        for row, generator in zip(rows, generators, strict=True):
            start = self._start.copy()
            start[:3] += generator.uniform(-spread, spread, 3)
            if self.options.task is EnvironmentTask.REACH:
                low, high = np.array(WAYPOINT_BOX).T
                target = generator.uniform(low, high)
                self._targets[row] = np.hstack([self._robot.ik(target)[:, 0], np.zeros(3)])
            self._keys[row] = generator.integers(0, SEED_LIMIT, dtype=np.int64)
            self.state[row] = start
        self.steps[rows] = 0
        self._pending[rows] = 0.0
        observed = self._advance(rows, None, 0)
        measured = observed[:, ENVIRONMENT_OBSERVED["theta1_measured"]]
        self._measured[rows] = measured
        rates = observed[:, ENVIRONMENT_OBSERVED["theta1_dot"]]
        if not self.options.ideal_sensing:
            rates = np.zeros_like(rates)  # no previous reading: at rest
        observation = np.clip(
            np.hstack([measured, rates, self._reference(rows)]), self.low, self.high
        )
        self._observation[rows] = observation
        return observation, observed

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step every environment under ``action`` (n, 3), finite.

        Returns
        -------
        observation : ndarray, shape (n, `OBSERVATION`.width)
        reward : ndarray, shape (n,)
        terminated, truncated : ndarray of bool, shape (n,)
        observed : ndarray, shape (n, `..loop.structure.ENVIRONMENT_OBSERVED`.width)
            What the plant's call gave (the true angles, their rates, the reach).
        """
        action = np.clip(action, -1.0, 1.0)
        voltage = action * self.options.voltage_limit
        if self.options.delay_samples:  # the voltage of delay_samples ago; this one joins the ring
            applied = self._pending[:, self._due].copy()
            self._pending[:, self._due] = voltage
            self._due = (self._due + 1) % self.options.delay_samples
            voltage = applied
        self.steps += 1
        observed = self._advance(slice(None), np.ascontiguousarray(voltage), self.options.substeps)
        measured = observed[:, ENVIRONMENT_OBSERVED["theta1_measured"]]
        theta1 = observed[:, ENVIRONMENT_OBSERVED["theta1"]]
        rates = observed[:, ENVIRONMENT_OBSERVED["theta1_dot"]]
        if not self.options.ideal_sensing:
            rates = (measured - self._measured) / self.options.period
        self._measured = measured
        reference = self._reference(slice(None))
        # NaN compares False: a diverged row fails the test too
        bad = ~(np.abs(observed[:, self._checked]) <= self._limits).all(axis=1)
        error = reference[:, :3] - theta1
        with np.errstate(invalid="ignore"):  # a diverged row's NaN: its reward is 0 below
            tracking = np.exp(-np.sqrt(np.einsum("ij,ij->i", error, error)) / ERROR_SCALE)
        reward = tracking - self.options.effort_weight * np.einsum("ij,ij->i", action, action)
        observation = np.empty((self.n, OBSERVATION.width))
        observation[:, OBSERVATION["theta1"]] = measured
        observation[:, OBSERVATION["theta1_dot"]] = rates
        observation[:, OBSERVATION["theta_ref"].start :] = reference
        np.clip(observation, self.low, self.high, out=observation)
        if bad.any():
            reward[bad] = 0.0
            observation[bad] = self._observation[bad]
        self._observation = observation.copy()  # (the caller's may be changed in place)
        truncated = (self.steps >= self.episode_steps) & ~bad
        return observation, reward, bad, truncated, observed
