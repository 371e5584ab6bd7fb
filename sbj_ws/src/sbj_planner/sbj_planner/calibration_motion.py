"""The paddle's part of a self-calibration: swing up, then hold for free swings (pure, no ROS).

Identification (sbj_analysis, paper Section II.B) needs free swings with the paddle held still
at several stroke positions. This controller produces them from a pendulum at rest or swinging:

1. swing-up with the paddle alone (`sbj_planner.swing_up.SwingUpController`) to the release
   amplitude, planned with the seed (e.g. nominal) parameters; the hand-over band is wide,
   since identification needs a large swing, not a precise one;
2. from the hand-over peak, one plan: a rest-to-rest move to each hold position in turn
   (bang-bang at the planning acceleration limit, within the stroke less the planning reserve,
   checked against v_max with `swing_up.check_plan`), each held for `hold_s`.

The defaults are those of the identifiability analysis (docs/analysis.md): three positions
0.02, 0.09 and 0.16 m, 20 s each, released at 25 deg, which determine A0/K1, m3/K1, K2/K1 and
c_d/K1 to better than 1 % from a 2^16-count encoder (l1 to about 2.4 %, z0 not at all: it leans
on the seed). The samples of the hold windows (`HoldWindow`) are what identification reads.

Like the swing-up, the controller is fed measured samples and returns plans to command, so the
offline study and a node can drive the same object.
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import enum
import math

import numpy as np
from sbj_model import ModelParams, planning_acceleration_limit

from sbj_planner.cycle import PaddlePlan
from sbj_planner.deviation import StateSample
from sbj_planner.errors import PlannerError
from sbj_planner.swing_up import (
    SwingUpConfig,
    SwingUpController,
    SwingUpError,
    SwingUpPhase,
    check_plan,
)

__all__ = [
    'CalibrationMotion',
    'CalibrationMotionConfig',
    'HoldWindow',
    'MotionPhase',
    'NoSwingError',
    'hold_plan',
]

#: The identifiability analysis' hold positions [m] (docs/analysis.md).
DEFAULT_HOLD_POSITIONS_M: tuple[float, ...] = (0.02, 0.09, 0.16)
#: ... each held this long [s].
DEFAULT_HOLD_S = 20.0
#: ... with the swing released at this amplitude [deg].
DEFAULT_RELEASE_DEG = 25.0
#: The swing-up hands over anywhere in [release - this, release] [deg].
DEFAULT_RELEASE_TOLERANCE_DEG = 3.0
#: The first and last this long of each hold are left out of its window [s]: the paddle has
#: just stopped (the limiter's last cycle) or is about to move.
_WINDOW_MARGIN_S = 0.05
_GRID_S = 0.001


class NoSwingError(PlannerError):
    """The pendulum could not be swung up to the release amplitude (no free swing to fit)."""


class MotionPhase(enum.Enum):
    """Where the calibration motion is."""

    IDLE = 'idle'
    SWING_UP = 'swing_up'
    HOLDS = 'holds'
    DONE = 'done'
    FAILED = 'failed'


@dataclasses.dataclass(frozen=True)
class CalibrationMotionConfig:
    """Which swings to record (SI units; degrees where the name says so)."""

    hold_positions_m: tuple[float, ...] = DEFAULT_HOLD_POSITIONS_M
    hold_s: float = DEFAULT_HOLD_S
    release_deg: float = DEFAULT_RELEASE_DEG
    release_tolerance_deg: float = DEFAULT_RELEASE_TOLERANCE_DEG
    #: give up the swing-up after this long [s] (the no-swing failure)
    swing_up_timeout_s: float = 120.0
    latency_s: float = 0.01

    def __post_init__(self) -> None:
        if len(self.hold_positions_m) < 1:
            raise PlannerError('CalibrationMotionConfig.hold_positions_m needs at least one '
                               'position (identification wants three)')
        for name in ('hold_s', 'release_deg', 'release_tolerance_deg', 'swing_up_timeout_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise PlannerError(f'CalibrationMotionConfig.{name} = {value!r} must be positive')
        if self.hold_s < 2.0 + 2 * _WINDOW_MARGIN_S:
            raise PlannerError(f'CalibrationMotionConfig.hold_s = {self.hold_s} s: '
                               'identification uses holds of at least 2 s')


@dataclasses.dataclass(frozen=True)
class HoldWindow:
    """A stretch with the paddle held still at z_p [m] from t_start to t_end [s]."""

    z_p: float
    t_start: float
    t_end: float


def hold_plan(params: ModelParams, t0: float, z_from: float, positions: Sequence[float],
              hold_s: float) -> tuple[PaddlePlan, list[HoldWindow]]:
    """Return the plan from rest at z_from: move to each position and hold it for hold_s.

    Moves are rest-to-rest bang-bang at the planning acceleration limit on the 1 ms grid.

    Raises:
        SwingUpError: a position outside the stroke less the planning reserve, or a move the
            limits forbid (from check_plan).

    """
    a = planning_acceleration_limit(params)
    t, z = [float(t0)], [float(z_from)]
    v, u = [0.0], []
    windows = []

    def piece(acc: float, duration: float) -> None:
        u.append(acc)
        t.append(t[-1] + duration)
        z.append(z[-1] + v[-1] * duration + 0.5 * acc * duration**2)
        v.append(v[-1] + acc * duration)

    for z_to in positions:
        dz = float(z_to) - z[-1]
        if abs(dz) > 1e-9:
            half = _GRID_S * math.ceil(math.sqrt(abs(dz) / a) / _GRID_S - 1e-6)
            acc = math.copysign(abs(dz) / half**2, dz)
            piece(acc, half)
            piece(-acc, half)
            z[-1], v[-1] = float(z_to), 0.0
        start = t[-1]
        piece(0.0, hold_s)
        windows.append(HoldWindow(float(z_to), start + _WINDOW_MARGIN_S,
                                  t[-1] - _WINDOW_MARGIN_S))
    plan = PaddlePlan(np.array(t), np.array(z), np.array(v), np.array([*u, 0.0]))
    check_plan(params, plan)
    return plan, windows


class CalibrationMotion:
    """Swing up, then hold the paddle at each position: feed samples, command the plans.

    Usage: `plan = start(t, z_p)` with the paddle at rest (command it), then `update(sample,
    z_p)` for every measured sample, commanding each plan it returns. `phase` says where it
    is; when DONE, `windows` are the held stretches to identify from. A swing-up that fails
    or times out raises NoSwingError (the plan being commanded ends in a hold).
    """

    def __init__(self, params: ModelParams, config: CalibrationMotionConfig | None = None
                 ) -> None:
        self.params = params
        self.config = cfg = config or CalibrationMotionConfig()
        swing_up_config = SwingUpConfig(
            tolerance_below=math.radians(cfg.release_tolerance_deg),
            handover_z=float(cfg.hold_positions_m[0]), latency_s=cfg.latency_s,
            max_duration_s=cfg.swing_up_timeout_s)
        try:
            self.swing_up = SwingUpController(params, math.radians(cfg.release_deg),
                                              config=swing_up_config)
        except SwingUpError as err:
            raise PlannerError(f'calibration motion: {err}') from err
        self.phase = MotionPhase.IDLE
        self.windows: list[HoldWindow] = []
        self.plan: PaddlePlan | None = None
        self.swing_up_done_at: float | None = None
        self.started_at: float | None = None

    @property
    def done(self) -> bool:
        """Return whether every hold has been commanded and has ended."""
        return self.phase is MotionPhase.DONE

    @property
    def end_time(self) -> float | None:
        """Return when the last hold ends [s] (None before the holds are planned)."""
        return None if not self.windows else self.windows[-1].t_end

    def start(self, t: float, z_p: float) -> PaddlePlan:
        """Start at time t [s] with the paddle at rest at z_p [m]; return the plan to command."""
        self.started_at = float(t)
        self.phase = MotionPhase.SWING_UP
        self.plan = self.swing_up.start(t, z_p)
        return self.plan

    def update(self, sample: StateSample, z_p: float) -> PaddlePlan | None:
        """Feed one measured sample (and paddle position [m]); return a plan to command or None.

        Raises:
            NoSwingError: the swing-up timed out or could not plan.

        """
        if self.phase is MotionPhase.SWING_UP:
            try:
                plan = self.swing_up.update(sample, z_p)
            except SwingUpError as err:
                self.phase = MotionPhase.FAILED
                raise NoSwingError(f'the swing-up could not plan: {err}') from err
            if self.swing_up.status is SwingUpPhase.TIMED_OUT:
                self.phase = MotionPhase.FAILED
                peaks = self.swing_up.peaks
                best = max((abs(p.phi) for p in peaks), default=0.0)
                raise NoSwingError(
                    f'no swing: the paddle did not swing the pendulum up to '
                    f'{self.config.release_deg - self.config.release_tolerance_deg:g} deg '
                    f'within {self.config.swing_up_timeout_s:g} s (largest peak '
                    f'{math.degrees(best):.1f} deg); check that the paddle moves and the '
                    'pendulum is free')
            if plan is not None:
                self.plan = plan
                return plan
            handover = self.swing_up.handover
            if handover is None:
                return None
            self.swing_up_done_at = handover.peak.t
            t_plan = _GRID_S * math.ceil((sample.t + self.config.latency_s) / _GRID_S - 1e-6)
            try:
                plan, self.windows = hold_plan(self.params, t_plan, handover.z_hold,
                                               self.config.hold_positions_m,
                                               self.config.hold_s)
            except SwingUpError as err:
                self.phase = MotionPhase.FAILED
                raise PlannerError(f'calibration holds: {err}') from err
            self.phase = MotionPhase.HOLDS
            self.plan = plan
            return plan
        if self.phase is MotionPhase.HOLDS and self.windows and sample.t >= self.windows[-1].t_end:
            self.phase = MotionPhase.DONE
        return None
