"""The ball: ballistic flight, impacts on the moving concave paddle, drops.

World frame: x right, y up, pivot at the origin. The paddle frame has its origin at the paddle
centre C, x' along t = [cos theta, sin theta] and y' along the paddle normal
n = [-sin theta, cos theta]; the surface is the concave parabola y' = kappa x'^2 over
|x'| <= paddle_radius. The ball is a disc of radius r whose mass is negligible against the
paddle's; its spin is not modelled.

Impacts are the downward zero crossings of the signed gap: the true Euclidean distance of the
ball centre to the parabola (foot point by Newton on the closest-point cubic) minus r, evaluated
with the paddle pose of the same instant. The gap's time derivative is the relative normal
velocity of the ball against the material surface point, rotation term included. Newton's law
(paper eq. 15) acts along the local surface normal; the tangential relative velocity is kept
(optionally reduced by a Coulomb impulse).
"""

from __future__ import annotations

from collections.abc import Callable
import dataclasses
import enum
import math
from typing import Protocol

from scipy.optimize import brentq

DEFAULT_BALL_RADIUS = 0.03  # m: a 60 mm bounce-juggling ball (bounce balls are 60-70 mm)
DEFAULT_FLOOR_Y = -1.0  # m: 0.2 m below the lowest paddle centre of the nominal robot


class BallError(Exception):
    """Base of every error the ball simulation raises on purpose."""


class BallConfigError(BallError, ValueError):
    """A ball configuration value is unusable; the message names it."""


class BallSimulationError(BallError, RuntimeError):
    """The simulation was driven outside what the ball model covers."""


class PaddleGeometry(Protocol):
    """Anything with the paddle's kinematic lengths (sbj_model.ModelParams qualifies)."""

    @property
    def l1(self) -> float: ...  # noqa: D102

    @property
    def c(self) -> float: ...  # noqa: D102

    @property
    def z0(self) -> float: ...  # noqa: D102


class BallParamsLike(Protocol):
    """Anything with the ball-relevant model parameters (sbj_model.ModelParams qualifies)."""

    @property
    def g(self) -> float: ...  # noqa: D102

    @property
    def e_z(self) -> float: ...  # noqa: D102

    @property
    def kappa(self) -> float: ...  # noqa: D102

    @property
    def paddle_radius(self) -> float: ...  # noqa: D102


class NominalParamsLike(PaddleGeometry, Protocol):
    """Anything with the paddle geometry, g and z_p_impact (sbj_model.ModelParams qualifies)."""

    @property
    def g(self) -> float: ...  # noqa: D102

    @property
    def z_p_impact(self) -> float: ...  # noqa: D102


class Phase(enum.IntEnum):
    """Phase of the ball; the values are those of sbj_interfaces/BallState."""

    FLIGHT = 0
    CONTACT = 1  # momentarily, at an impact
    DROPPED = 2


class DropReason(enum.Enum):
    """Why the ball was lost."""

    OUTSIDE_RIM = 'outside_rim'  # came down beside the paddle, |x'| > paddle_radius
    FLOOR = 'floor'  # fell below the floor height
    RESTING = 'resting'  # came to rest on the paddle (impacts pile up), outside the model


@dataclasses.dataclass(frozen=True, slots=True)
class PaddlePose:
    """Pose and velocity of the paddle centre in the world frame [m, m/s, rad, rad/s]."""

    x: float
    y: float
    vx: float
    vy: float
    theta: float
    theta_dot: float


def paddle_pose(params: PaddleGeometry, phi: float, phi_dot: float, z_p: float,
                z_p_dot: float) -> PaddlePose:
    """Return the paddle centre pose P + (z0 + z_p) n and its velocity from the joint state."""
    c = params.c
    lever = params.z0 + z_p
    sp, cp = math.sin(phi), math.cos(phi)
    theta = c * phi
    theta_dot = c * phi_dot
    st, ct = math.sin(theta), math.cos(theta)
    l1 = params.l1
    # d e_r/dphi = [cos phi, sin phi]; d n/dtheta = -t = [-cos theta, -sin theta].
    vx = l1 * phi_dot * cp - z_p_dot * st - lever * theta_dot * ct
    vy = l1 * phi_dot * sp + z_p_dot * ct - lever * theta_dot * st
    return PaddlePose(l1 * sp - lever * st, -l1 * cp + lever * ct, vx, vy, theta, theta_dot)


PaddleMotion = Callable[[float], PaddlePose]


@dataclasses.dataclass(frozen=True, slots=True)
class HermitePaddle:
    """Paddle motion over one step: cubic Hermite in x, y, theta from the two end poses."""

    t0: float
    p0: PaddlePose
    t1: float
    p1: PaddlePose

    def __post_init__(self) -> None:
        if not self.t1 > self.t0:
            raise BallConfigError(f'HermitePaddle needs t1 > t0, got t0 = {self.t0} s and '
                                  f't1 = {self.t1} s')

    def __call__(self, t: float) -> PaddlePose:
        """Return the interpolated pose at time t [s]."""
        h = self.t1 - self.t0
        s = (t - self.t0) / h
        s2 = s * s
        s3 = s2 * s
        h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, 3 * s2 - 2 * s3, s3 - s2
        d00, d10, d11 = (6 * s2 - 6 * s) / h, 3 * s2 - 4 * s + 1, 3 * s2 - 2 * s
        a, b = self.p0, self.p1
        hx, hy, hth = h10 * h, h01, h11 * h
        x = h00 * a.x + hx * a.vx + hy * b.x + hth * b.vx
        y = h00 * a.y + hx * a.vy + hy * b.y + hth * b.vy
        th = h00 * a.theta + hx * a.theta_dot + hy * b.theta + hth * b.theta_dot
        vx = d00 * (a.x - b.x) + d10 * a.vx + d11 * b.vx
        vy = d00 * (a.y - b.y) + d10 * a.vy + d11 * b.vy
        w = d00 * (a.theta - b.theta) + d10 * a.theta_dot + d11 * b.theta_dot
        return PaddlePose(x, y, vx, vy, th, w)


@dataclasses.dataclass(frozen=True, slots=True)
class BallState:
    """Ball centre position and velocity at time t, world frame [s, m, m/s]."""

    t: float
    x: float
    y: float
    vx: float
    vy: float

    def at(self, t: float, g: float) -> BallState:
        """Return the ballistic state at time t [s] under gravity g [m/s^2]."""
        dt = t - self.t
        return BallState(t, self.x + self.vx * dt, self.y + (self.vy - 0.5 * g * dt) * dt,
                         self.vx, self.vy - g * dt)


@dataclasses.dataclass(frozen=True)
class BallConfig:
    """Ball, paddle surface and contact-detection settings [SI].

    Attributes:
        radius: ball radius [m].
        e_z: coefficient of restitution along the local surface normal [-].
        kappa: paddle curvature, surface y' = kappa x'^2 [1/m].
        paddle_radius: half-width of the paddle, |x'| <= paddle_radius [m].
        g: gravitational acceleration [m/s^2].
        mu: Coulomb friction coefficient of the impact impulse; 0 keeps the tangential
            relative velocity [-].
        floor_y: world height of the ball centre below which the ball is dropped [m].
        sub_steps: gap samples per step besides its start (grazing guard) [-].
        time_tol: absolute tolerance of the impact time [s].
        max_relative_accel: bound on |ball acceleration - paddle centre acceleration|, used by
            the far-field test that skips the root search [m/s^2].
        arm_distance: gap the ball must reach after an impact before another impact counts [m].
        penetration_tol: depth of a re-contact accepted before separation [m].
        max_unseparated_impacts: more consecutive impacts than this without the ball
            separating by arm_distance in between is resting contact, reported as a drop
            (DropReason.RESTING) [-].

    """

    radius: float = DEFAULT_BALL_RADIUS
    e_z: float = 0.7
    kappa: float = 0.09
    paddle_radius: float = 0.15
    g: float = 9.8
    mu: float = 0.0
    floor_y: float = DEFAULT_FLOOR_Y
    sub_steps: int = 4
    time_tol: float = 1e-10
    max_relative_accel: float = 200.0
    arm_distance: float = 1e-7
    penetration_tol: float = 1e-6
    max_unseparated_impacts: int = 8

    def __post_init__(self) -> None:
        checks = (
            ('radius', self.radius >= 0.0, 'must not be negative [m]'),
            ('e_z', 0.0 <= self.e_z <= 1.0, 'must lie in [0, 1]'),
            ('kappa', self.kappa >= 0.0, 'must not be negative (the paddle is concave) [1/m]'),
            ('kappa', 2.0 * self.kappa * self.radius < 0.5,
             'is so large that the ball (radius) no longer fits the paddle\'s vertex'),
            ('paddle_radius', self.paddle_radius > 0.0, 'must be positive [m]'),
            ('g', self.g > 0.0, 'must be positive [m/s^2]'),
            ('mu', self.mu >= 0.0, 'must not be negative'),
            ('sub_steps', self.sub_steps >= 1, 'must be at least 1'),
            ('time_tol', 0.0 < self.time_tol <= 1e-6, 'must lie in (0, 1e-6] s'),
            ('max_relative_accel', self.max_relative_accel > 0.0, 'must be positive [m/s^2]'),
            ('arm_distance', self.arm_distance > 0.0, 'must be positive [m]'),
            ('penetration_tol', self.penetration_tol > 0.0, 'must be positive [m]'),
            ('max_unseparated_impacts', self.max_unseparated_impacts >= 1,
             'must be at least 1'),
        )
        for name, ok, what in checks:
            value = getattr(self, name)
            if not (ok and math.isfinite(value)):
                raise BallConfigError(f'ball config {name} = {value} {what}')

    @classmethod
    def from_params(cls, params: BallParamsLike, **overrides: float) -> BallConfig:
        """Return the config with g, e_z, kappa and paddle_radius of a model parameter set."""
        values: dict[str, float] = {'g': params.g, 'e_z': params.e_z, 'kappa': params.kappa,
                                    'paddle_radius': params.paddle_radius}
        values.update(overrides)
        try:
            return cls(**values)  # type: ignore[arg-type]
        except TypeError as err:
            names = ', '.join(f.name for f in dataclasses.fields(cls))
            raise BallConfigError(f'{err}; the valid ball config names are {names}') from None


@dataclasses.dataclass(frozen=True, slots=True)
class SurfaceContact:
    """Ball centre against the paddle surface at one instant.

    Attributes:
        gap: distance of the ball centre to the parabola minus the ball radius; negative
            inside the paddle [m].
        gap_rate: relative normal velocity, ball minus the surface point at the foot [m/s].
        x_paddle: foot point on the surface, paddle frame x' [m].
        point: foot point, world frame [m].
        normal: unit surface normal at the foot point, world frame.
        surface_velocity: velocity of the material surface point at the foot [m/s].

    """

    gap: float
    gap_rate: float
    x_paddle: float
    point: tuple[float, float]
    normal: tuple[float, float]
    surface_velocity: tuple[float, float]


def contact_terms(kappa: float, radius: float, bx: float, by: float, bvx: float, bvy: float,
             p: PaddlePose) -> tuple[float, float, float, float, float, float, float, float,
                                     float]:
    """Return gap, gap rate, x_f, foot point x y, normal x y, surface velocity x y (hot path).

    Same quantities as surface_contact(), as a plain tuple of floats for inner loops.
    """
    st, ct = math.sin(p.theta), math.cos(p.theta)
    dx, dy = bx - p.x, by - p.y
    xp = ct * dx + st * dy
    yp = ct * dy - st * dx
    a = 1.0 - 2.0 * kappa * yp
    if kappa == 0.0:
        xf = xp
    elif a > 0.05:
        # Foot point: root of 2 kappa^2 x^3 + (1 - 2 kappa y') x - x' (monotonic for a > 0).
        k2 = 2.0 * kappa * kappa
        xf = xp / a
        for _ in range(30):
            step = (k2 * xf * xf * xf + a * xf - xp) / (3.0 * k2 * xf * xf + a)
            xf -= step
            if abs(step) < 1e-15:
                break
    else:
        # Far above the vertex's centre of curvature; used only far from any contact.
        xf = xp
    yf = kappa * xf * xf
    slope = 2.0 * kappa * xf
    inv = 1.0 / math.sqrt(1.0 + slope * slope)
    npx, npy = -slope * inv, inv
    gap = (xp - xf) * npx + (yp - yf) * npy - radius
    nx, ny = ct * npx - st * npy, st * npx + ct * npy
    rx, ry = ct * xf - st * yf, st * xf + ct * yf
    svx, svy = p.vx - p.theta_dot * ry, p.vy + p.theta_dot * rx
    rate = (bvx - svx) * nx + (bvy - svy) * ny
    return gap, rate, xf, p.x + rx, p.y + ry, nx, ny, svx, svy


def surface_contact(config: BallConfig, ball: BallState, pose: PaddlePose) -> SurfaceContact:
    """Return the signed gap, its rate and the foot point of the ball against the paddle."""
    gap, rate, xf, qx, qy, nx, ny, svx, svy = contact_terms(
        config.kappa, config.radius, ball.x, ball.y, ball.vx, ball.vy, pose)
    return SurfaceContact(gap, rate, xf, (qx, qy), (nx, ny), (svx, svy))


def impact_velocity(velocity: tuple[float, float], contact: SurfaceContact, e_z: float,
                    mu: float = 0.0) -> tuple[float, float]:
    """Return the ball velocity after an impact (eq. 15 along the local normal) [m/s]."""
    return impact_terms(velocity[0], velocity[1], contact.normal[0], contact.normal[1],
                   contact.surface_velocity[0], contact.surface_velocity[1], e_z, mu)


def impact_terms(vx: float, vy: float, nx: float, ny: float, svx: float, svy: float, e_z: float,
                 mu: float) -> tuple[float, float]:
    """Return the post-impact ball velocity from plain floats (hot path of impact_velocity)."""
    rx, ry = vx - svx, vy - svy
    vn = rx * nx + ry * ny
    vt = ry * nx - rx * ny  # along (-ny, nx)
    if vn >= 0.0:
        return vx, vy  # separating already: no impulse
    vn_after = -e_z * vn
    if mu > 0.0:
        slip = min(mu * (1.0 + e_z) * -vn, abs(vt))
        vt = vt - math.copysign(slip, vt)
    return svx + vn_after * nx - vt * ny, svy + vn_after * ny + vt * nx


@dataclasses.dataclass(frozen=True, slots=True)
class ImpactEvent:
    """One impact of the ball on the paddle.

    Attributes:
        t: impact time [s].
        x_paddle: impact point on the paddle surface, paddle frame x' [m].
        position: ball centre at impact, world frame [m].
        normal: unit surface normal at the impact point, world frame.
        normal_velocity_before: relative normal velocity before, negative [m/s].
        normal_velocity_after: relative normal velocity after, -e_z times the one before [m/s].
        velocity_before: ball velocity before, world frame [m/s].
        velocity_after: ball velocity after, world frame [m/s].
        index: number of impacts since the ball was launched, this one included.
        phase: always Phase.CONTACT.

    """

    t: float
    x_paddle: float
    position: tuple[float, float]
    normal: tuple[float, float]
    normal_velocity_before: float
    normal_velocity_after: float
    velocity_before: tuple[float, float]
    velocity_after: tuple[float, float]
    index: int
    phase: Phase = Phase.CONTACT


@dataclasses.dataclass(frozen=True, slots=True)
class DropEvent:
    """The ball was lost: where and why.

    Attributes:
        t: time the drop was detected [s].
        reason: DropReason.
        x_paddle: ball centre in the paddle frame, x' (beyond +-paddle_radius for a rim miss) [m].
        y_paddle: ball centre in the paddle frame, y' [m].
        position: ball centre, world frame [m].
        velocity: ball velocity, world frame [m/s].
        phase: always Phase.DROPPED.

    """

    t: float
    reason: DropReason
    x_paddle: float
    y_paddle: float
    position: tuple[float, float]
    velocity: tuple[float, float]
    phase: Phase = Phase.DROPPED


BallEvent = ImpactEvent | DropEvent


class BallSimulator:
    """Ballistic ball with exact event-located impacts on a moving paddle.

    Advance it with step(t0, t1, paddle) over contiguous intervals; the paddle over a step is
    a callable t -> PaddlePose or the pair of end poses (then interpolated by HermitePaddle).
    """

    def __init__(self, config: BallConfig, state: BallState) -> None:
        for name in ('t', 'x', 'y', 'vx', 'vy'):
            if not math.isfinite(getattr(state, name)):
                raise BallConfigError(f'initial ball state {name} = {getattr(state, name)} is '
                                      'not finite')
        self._config = config
        self._seg = (state.t, state.x, state.y, state.vx, state.vy)
        self._t = state.t
        self._phase = Phase.FLIGHT
        self._armed = False
        self._level = -config.penetration_tol  # gap below which an unarmed ball re-collides
        self._impacts = 0
        self._unseparated = 0  # impacts since the ball last separated from the paddle
        self._checked_start = False
        self._cache: tuple[float, PaddlePose] | None = None
        # Box around the paddle in its frame: |x'| <= rim, 0 <= y' <= kappa rim^2, with the rim
        # widened by a ball radius so that rim misses are located by the root search.
        self._box_x = config.paddle_radius + config.radius
        self._box_y = config.kappa * self._box_x * self._box_x
        self._clearance = config.radius + 1e-3

    @property
    def config(self) -> BallConfig:
        """Return the configuration."""
        return self._config

    @property
    def t(self) -> float:
        """Return the time the ball has been advanced to [s]."""
        return self._t

    @property
    def phase(self) -> Phase:
        """Return FLIGHT or DROPPED (CONTACT is reported on ImpactEvent only)."""
        return self._phase

    @property
    def impacts(self) -> int:
        """Return the number of impacts since the start."""
        return self._impacts

    @property
    def state(self) -> BallState:
        """Return the ball state at the current time."""
        return self.state_at(self._t)

    def state_at(self, t: float) -> BallState:
        """Return the ballistic state at time t of the current flight segment."""
        ts, x, y, vx, vy = self._seg
        return BallState(ts, x, y, vx, vy).at(t, self._config.g)

    def _pose(self, paddle: PaddleMotion, t: float) -> PaddlePose:
        cache = self._cache
        if cache is not None and cache[0] == t:
            return cache[1]
        return paddle(t)

    def step(self, t0: float, t1: float,
             paddle: PaddleMotion | tuple[PaddlePose, PaddlePose]) -> list[BallEvent]:
        """Advance the ball from t0 to t1 [s]; return the impacts and drops in order."""
        if not t1 > t0:
            raise BallSimulationError(f'step needs t1 > t0, got t0 = {t0} s, t1 = {t1} s')
        if abs(t0 - self._t) > 1e-9 * max(1.0, abs(t0)):
            raise BallSimulationError(f'steps must be contiguous: the ball is at t = {self._t} '
                                      f's, the step starts at t0 = {t0} s')
        motion: PaddleMotion | None
        if isinstance(paddle, tuple):
            p0, p1 = paddle
            motion = None  # HermitePaddle, built only when the ball is near the paddle
            self._cache = None
        else:
            motion = paddle
            p0 = self._pose(motion, t0)
            p1 = motion(t1)
        events: list[BallEvent] = []
        if self._phase is Phase.DROPPED:
            self._t = t1
            return events
        cfg = self._config
        g = cfg.g
        ta, pa = t0, p0
        while True:
            ts, sx, sy, svx, svy = self._seg
            # Far-field test: a lower bound over [ta, t1] of the distance between the ball
            # centre and a box around the paddle in the paddle frame; its rate is bounded by
            # the speed of the ball against the co-moving frame point.
            da = ta - ts
            ax, ay, avy = sx + svx * da, sy + (svy - 0.5 * g * da) * da, svy - g * da
            db = t1 - ts
            bx, by, bvy = sx + svx * db, sy + (svy - 0.5 * g * db) * db, svy - g * db
            dist_a, speed_a, _xa, _ya = self._box_distance(ax, ay, svx, avy, pa)
            dist_b, speed_b, xp, yp = self._box_distance(bx, by, svx, bvy, p1)
            h = t1 - ta
            speed = max(speed_a, speed_b) + 0.5 * cfg.max_relative_accel * h
            if 0.5 * (dist_a + dist_b - speed * h) > self._clearance:
                self._armed = True
                if yp < 0.0 and abs(xp) < 3.0 * cfg.paddle_radius:
                    # Came down beside the paddle, past the rim's level: missed.
                    events.append(self._drop(t1, DropReason.OUTSIDE_RIM, xp, yp))
                break
            if motion is None:
                motion = HermitePaddle(t0, p0, t1, p1)
            hit = self._find_contact(motion, ta, pa, t1, p1)
            if hit is None:
                break
            th, c = hit
            bs = self.state_at(th)
            gap, rate, xf, _qx, _qy, nx, ny, sux, suy = c
            if abs(xf) > cfg.paddle_radius:
                pose = motion(th)
                st, ct = math.sin(pose.theta), math.cos(pose.theta)
                xp = ct * (bs.x - pose.x) + st * (bs.y - pose.y)
                yp = ct * (bs.y - pose.y) - st * (bs.x - pose.x)
                events.append(self._drop(th, DropReason.OUTSIDE_RIM, xp, yp))
                break
            if rate >= 0.0:
                # A tangential touch located at its separating side: no impulse, but the ball
                # must now separate before another contact counts.
                self._disarm(gap)
                ta, pa = th, motion(th)
                continue
            vx, vy = impact_terms(bs.vx, bs.vy, nx, ny, sux, suy, cfg.e_z, cfg.mu)
            self._unseparated = 0 if self._armed else self._unseparated + 1
            self._seg = (th, bs.x, bs.y, vx, vy)
            self._disarm(gap)
            self._impacts += 1
            rate_after = (vx - sux) * nx + (vy - suy) * ny
            events.append(ImpactEvent(th, xf, (bs.x, bs.y), (nx, ny), rate, rate_after,
                                      (bs.vx, bs.vy), (vx, vy), self._impacts))
            if self._unseparated > cfg.max_unseparated_impacts:
                # Impacts without separation (a Zeno sequence, then a ball pressed on by the
                # paddle): resting contact, which the impact model does not cover.
                pose = motion(th)
                st, ct = math.sin(pose.theta), math.cos(pose.theta)
                xp = ct * (bs.x - pose.x) + st * (bs.y - pose.y)
                yp = ct * (bs.y - pose.y) - st * (bs.x - pose.x)
                events.append(self._drop(th, DropReason.RESTING, xp, yp))
                break
            ta, pa = th, motion(th)
        if not (events and isinstance(events[-1], DropEvent)):
            self._check_floor(t0, t1, events)
        self._cache = (t1, p1)
        self._t = t1
        self._checked_start = True
        return events

    def _box_distance(self, bx: float, by: float, bvx: float, bvy: float, p: PaddlePose
                      ) -> tuple[float, float, float, float]:
        """Return the distance to the paddle box, the speed bound and the ball's x', y'."""
        st, ct = math.sin(p.theta), math.cos(p.theta)
        dx, dy = bx - p.x, by - p.y
        xp = ct * dx + st * dy
        yp = ct * dy - st * dx
        ex = abs(xp) - self._box_x
        ey = yp - self._box_y if yp > self._box_y else (-yp if yp < 0.0 else 0.0)
        dist = math.hypot(ex, ey) if ex > 0.0 else ey
        speed = math.hypot(bvx - p.vx, bvy - p.vy) + abs(p.theta_dot) * math.hypot(dx, dy)
        return dist, speed, xp, yp

    def _disarm(self, gap: float) -> None:
        """Require separation before the next impact; until then re-contact only deeper."""
        self._armed = False
        self._level = min(gap, 0.0) - self._config.penetration_tol

    def _find_contact(self, motion: PaddleMotion, ta: float, pa: PaddlePose, t1: float,
                      p1: PaddlePose) -> tuple[float, tuple[float, ...]] | None:
        """Return the first downward gap crossing in [ta, t1] and the contact there, or None."""
        cfg = self._config
        kappa, radius = cfg.kappa, cfg.radius
        n = cfg.sub_steps
        ts, sx, sy, svx, svy = self._seg
        g = cfg.g

        def contact_at(t: float, pose: PaddlePose | None = None) -> tuple[float, ...]:
            dt = t - ts
            return contact_terms(kappa, radius, sx + svx * dt, sy + (svy - 0.5 * g * dt) * dt, svx,
                            svy - g * dt, motion(t) if pose is None else pose)

        def gap_below(t: float, level: float) -> float:
            return contact_at(t)[0] - level

        times = [ta + (t1 - ta) * k / n for k in range(n)] + [t1]
        prev = contact_at(ta, pa)
        if not self._checked_start:
            self._checked_start = True
            if prev[0] < -cfg.penetration_tol and abs(prev[2]) <= cfg.paddle_radius:
                raise BallSimulationError(
                    f'the ball starts {-prev[0]:.3g} m inside the paddle surface at t = {ta} s; '
                    'start it above the paddle')
        for k in range(n):
            if not self._armed and prev[0] > cfg.arm_distance:
                self._armed = True
            thr = 0.0 if self._armed else self._level
            tb = times[k + 1]
            cur = contact_at(tb, p1 if k + 1 == n else None)
            lo, hi = times[k], tb
            found = prev[0] > thr >= cur[0]
            if not found and prev[0] > thr and cur[0] > thr and prev[1] < 0.0 < cur[1]:
                # Gap has a minimum inside: a grazing pass can dip in and out between samples.
                tm = brentq(lambda t: contact_at(t)[1], lo, hi, xtol=cfg.time_tol)
                if contact_at(tm)[0] <= thr:
                    hi, found = tm, True
            if found:
                tr = brentq(gap_below, lo, hi, args=(thr,), xtol=cfg.time_tol)
                return tr, contact_at(tr)
            if not self._armed and cur[0] > cfg.arm_distance:
                self._armed = True
            prev = cur
        return None

    def _drop(self, t: float, reason: DropReason, xp: float, yp: float) -> DropEvent:
        self._phase = Phase.DROPPED
        bs = self.state_at(t)
        return DropEvent(t, reason, xp, yp, (bs.x, bs.y), (bs.vx, bs.vy))

    def _check_floor(self, t0: float, t1: float, events: list[BallEvent]) -> None:
        cfg = self._config
        ts, _x, y, _vx, vy = self._seg
        dt = t1 - ts
        if y + (vy - 0.5 * cfg.g * dt) * dt >= cfg.floor_y:
            return
        # Time the centre passes floor_y on the way down: y + vy s - g s^2 / 2 = floor_y.
        disc = vy * vy + 2.0 * cfg.g * (y - cfg.floor_y)
        tf = ts + (vy + math.sqrt(max(disc, 0.0))) / cfg.g
        tf = min(max(tf, t0), t1)
        bs = self.state_at(tf)
        self._phase = Phase.DROPPED
        events.append(DropEvent(tf, DropReason.FLOOR, math.nan, math.nan, (bs.x, bs.y),
                                (bs.vx, bs.vy)))


def nominal_ball_state(params: NominalParamsLike, amplitude: float, flight_time: float,
                       time_before_impact: float, *, radius: float = DEFAULT_BALL_RADIUS,
                       side: int = 1, impact_time: float = 0.0) -> BallState:
    """Return the nominal ball state time_before_impact [s] before its first impact.

    The impact is at the paddle centre at phi = side * amplitude [rad], z_p = z_p_impact at
    impact_time; the ball centre then sits radius above it along the paddle normal, and the
    flight is the symmetric one between the mirrored impact points with flight time
    flight_time (paper eqs. 10-13; with radius 0 and side -1 the velocity is
    juggling_constants' ball_velocity_pivot_frame).
    """
    if side not in (1, -1):
        raise BallConfigError(f'side must be +1 (phi = +amplitude) or -1, got {side}')
    if not flight_time > 0.0:
        raise BallConfigError(f'flight_time must be positive, got {flight_time} s')
    if time_before_impact < 0.0:
        raise BallConfigError(f'time_before_impact must not be negative, got '
                              f'{time_before_impact} s')
    g = params.g
    pose = paddle_pose(params, side * amplitude, 0.0, params.z_p_impact, 0.0)
    bx = pose.x - radius * math.sin(pose.theta)
    by = pose.y + radius * math.cos(pose.theta)
    vx = 2.0 * bx / flight_time
    vy = -0.5 * g * flight_time
    impact = BallState(impact_time, bx, by, vx, vy)
    return impact.at(impact_time - time_before_impact, g)
