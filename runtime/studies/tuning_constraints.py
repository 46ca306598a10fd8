"""What a tuned design must meet besides tracking (``tune --min-disk-margin ..``).

A tuner that optimises tracking alone runs to the stiffest gains its box allows: on a
robot with encoders, noise and delay those sit on the edge of stability and chatter.
`TuningConstraints` states the limits a candidate must meet, `check_design` measures a
candidate against them:

- the disk margin: the least balanced disk margin of any loop (broken at one joint's
  voltage, the other two closed) at ``points`` poses evenly spaced in time along the
  trajectory (`..sim.analysis.margins`, the frozen pose's linear loop in the controller's mode);
- the delay margin: the least delay margin of any loop at those poses, s, or the common
  delay margin (a delay in all three loops at once, what ``delay_samples`` adds) where
  that is less;
- the chatter: the largest motor's RMS voltage change per controller sample over the
  run, V, with the run's own sensing (encoder counts, noise): the run measures it.

`DesignCheck.shortfall` sums the squared relative violations, for a descent's penalty.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from ..errors import ParameterError
from ..loop.metrics import Metrics
from ..model.robot import Robot
from ..sim.analysis.margins import (
    DEFAULT_POINTS,
    common_delay_margin,
    linear_loops,
    loop_margins,
    trajectory_poses,
)
from ..sim.setup.settings import RunSettings

#: The largest balanced disk margin there is: |S - 1/2| >= 1/2 at w -> 0 and infinity.
LARGEST_DISK_MARGIN = 2.0


@dataclass(frozen=True)
class TuningConstraints:
    """Limits a tuned design must meet; None: no limit.

    Attributes
    ----------
    min_disk_margin : float or None
        In (0, 2): the least disk margin along the trajectory.
    min_delay_margin_s : float or None, s
        > 0: the least delay margin along the trajectory.
    max_chatter_V : float or None, V
        > 0: the largest motor's RMS voltage change per controller sample.
    points : int
        Poses along the trajectory the margins are taken at.
    """

    min_disk_margin: float | None = None
    min_delay_margin_s: float | None = None
    max_chatter_V: float | None = None
    points: int = DEFAULT_POINTS

    def __post_init__(self) -> None:
        limits = (  # the name, and the option of ``maryland tune``
            ("min_disk_margin (--min-disk-margin)", self.min_disk_margin, LARGEST_DISK_MARGIN, ""),
            ("min_delay_margin_s (--min-delay-margin)", self.min_delay_margin_s, math.inf, " s"),
            ("max_chatter_V (--max-chatter)", self.max_chatter_V, math.inf, " V"),
        )
        for name, value, high, unit in limits:
            if value is not None and not 0.0 < value < high:
                valid = f"above 0 and below {high:g}" if high < math.inf else "> 0 and finite"
                raise ParameterError(f"{name} = {value!r}{unit}: it must be {valid}")
        if isinstance(self.points, bool) or not isinstance(self.points, int) or self.points < 1:
            raise ParameterError(
                f"points (--points) = {self.points!r}: the poses along the trajectory, >= 1"
            )

    @property
    def active(self) -> bool:
        """True when any limit is set."""
        limits = (self.min_disk_margin, self.min_delay_margin_s, self.max_chatter_V)
        return any(limit is not None for limit in limits)

    @property
    def needs_margins(self) -> bool:
        """True when a margin is limited (the margins are then computed per candidate)."""
        return self.min_disk_margin is not None or self.min_delay_margin_s is not None

    def describe(self) -> str:
        """The limits as the command line states them, e.g. ``disk margin >= 0.5``."""
        parts = []
        if self.min_disk_margin is not None:
            parts.append(f"disk margin >= {self.min_disk_margin:g}")
        if self.min_delay_margin_s is not None:
            parts.append(f"delay margin >= {self.min_delay_margin_s * 1e3:g} ms")
        if self.max_chatter_V is not None:
            parts.append(f"chatter <= {self.max_chatter_V:g} V")
        return ", ".join(parts) if parts else "none"


@dataclass(frozen=True)
class DesignCheck:
    """A candidate measured against `TuningConstraints`.

    Attributes
    ----------
    disk_margin : float or None
        The least disk margin along the trajectory (None: not computed, no margin limit).
    delay_margin_s : float or None, s
        The least delay margin (one loop's or all loops' at once) along the trajectory (None:
        not computed, no delay limit).
    chatter_V : float, V
        The largest motor's RMS voltage change per controller sample.
    violated : tuple of str
        Each limit it misses, with its value, e.g. ``disk margin 0.41 < 0.5``.
    shortfall : float
        The sum of the squared relative violations (0 when it meets every limit).
    """

    disk_margin: float | None
    delay_margin_s: float | None
    chatter_V: float
    violated: tuple[str, ...]
    shortfall: float

    @property
    def ok(self) -> bool:
        """True when the candidate meets every limit."""
        return not self.violated


def disk_margin_text(margin: float) -> str:
    """A disk margin as printed: five digits (1.0004 is not 1), and 0 named for what it is."""
    return f"{margin:.5g}" + (" (the frozen loop is unstable at a pose)" if margin == 0 else "")


def least_margins(
    robot: Robot, settings: RunSettings, points: int, delay: bool = True
) -> tuple[float, float]:
    """(disk margin, delay margin s): the least of any loop's at ``points`` poses along the
    trajectory, the delay margin also the common one's where that is less (0, 0 where the
    loop is unstable at a pose); without ``delay`` the delay margin is left out (NaN: the
    common one takes most of the time)."""
    disk, least_delay = math.inf, math.inf if delay else math.nan
    for loop in linear_loops(robot, settings, trajectory_poses(settings, points)[1]):
        each = [loop_margins(loop, i) for i in range(3)]
        disk = min(disk, *(m.disk_margin for m in each))
        if delay:
            least_delay = min(least_delay, *(m.delay_margin_s for m in each),
                              common_delay_margin(loop))  # fmt: skip
    return disk, least_delay


#: One case a design is checked on: the robot, the run with the design's gains, and the
#: metrics that run gave.
Case = tuple[Robot, RunSettings, Metrics]


def check_design(
    cases: Sequence[Case], constraints: TuningConstraints, aim: float = 0.0
) -> DesignCheck:
    """Measure a design against ``constraints`` on each of ``cases`` (the nominal robot, or
    every variant of an uncertainty design): its least margins and largest chatter over
    them.

    Parameters
    ----------
    aim : float
        Tighten every limit by this fraction for the shortfall (a descent aims a little
        inside so that its end point meets the limits themselves); ``violated`` is
        always against the limits as given.
    """
    disk = delay = None
    if constraints.needs_margins:
        delay_limited = constraints.min_delay_margin_s is not None
        least = [
            least_margins(robot, settings, constraints.points, delay_limited)
            for robot, settings, _ in cases
        ]
        disk = min(margin for margin, _ in least)
        delay = min(margin for _, margin in least) if delay_limited else None
    chatter = max(max(metrics.rms_voltage_change_V) for _, _, metrics in cases)
    violated, shortfall = [], 0.0
    if constraints.min_disk_margin is not None and disk is not None:
        low = constraints.min_disk_margin
        if disk < low:
            violated.append(f"disk margin {disk_margin_text(disk)} < {low:g}")
        shortfall += max(0.0, (low * (1 + aim) - disk) / low) ** 2
    if constraints.min_delay_margin_s is not None and delay is not None:
        low = constraints.min_delay_margin_s
        if delay < low:
            violated.append(f"delay margin {delay * 1e3:.3g} ms < {low * 1e3:g} ms")
        shortfall += max(0.0, (low * (1 + aim) - delay) / low) ** 2
    if constraints.max_chatter_V is not None:
        high = constraints.max_chatter_V
        if chatter > high:
            violated.append(f"chatter {chatter:.3g} V > {high:g} V")
        shortfall += max(0.0, (chatter - high * (1 - aim)) / high) ** 2
    return DesignCheck(disk, delay, chatter, tuple(violated), shortfall)
