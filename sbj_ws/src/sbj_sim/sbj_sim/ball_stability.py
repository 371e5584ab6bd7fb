"""Local stability of the juggled ball: the impact-to-impact map and its eigenvalues.

The symmetric orbit alternates impacts at phi = +Phi and phi = -Phi, mirror images of each
other. The map goes from the state just after an impact on the +Phi side to the state just
after the next impact (on the -Phi side) mirrored back (x -> -x), so the orbit is a fixed point
of a single-step map. Its state is (time offset from the nominal impact [s], impact point x' on
the paddle [m] (positive: outward, away from the robot's centre), ball vx, vy [m/s]).

The paddle performs the nominal striking motion only: at the nominal impact time it is at the
nominal pose (phi = +-Phi, z_p = z_p,i) and moves along its normal with z_p' = z_p,i' and
z_p'' = -deceleration. The pendulum's own motion enters through its acceleration at the peak:
phi = +-(Phi + phi_ddot s^2 / 2) with phi_ddot the nominal f_phi(Phi, 0, z_p,i, z_p,i', -g/2)
from sbj_model (strike_setup_from_model); phi_ddot = 0 holds the pendulum at +-Phi. The
neglected jerk term moves the paddle by less than 1e-9 rad within the +-1 ms the impacts of the
analysis spread over. Flight and impact are computed exactly (the
flight in closed form, the impact time by brentq at machine precision, the impact law of
sbj_sim.ball), and the Jacobian by central differences.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable, Sequence
import dataclasses
import importlib
import math
from pathlib import Path
import sys
from typing import Any, Protocol

import numpy as np
from scipy.optimize import brentq

from sbj_sim.ball import (
    DEFAULT_BALL_RADIUS,
    BallConfig,
    BallError,
    BallState,
    NominalParamsLike,
    PaddleMotion,
    PaddlePose,
    contact_terms,
    impact_terms,
    paddle_pose,
)

FD_STEPS = np.array([1e-6, 1e-6, 1e-6, 1e-6])  # s, m, m/s, m/s
SEARCH_HALF_WINDOW = 0.12  # s: the next impact is sought this far around its nominal time
SEARCH_STEP = 0.002  # s: gap samples of the bracket search (the gap closes at ~5.5 m/s)
STATE_NAMES = ('time offset [s]', "impact point x' [m]", 'vx [m/s]', 'vy [m/s]')


class StrikeParamsLike(NominalParamsLike, Protocol):
    """Model parameters the strike setup needs (sbj_model.ModelParams qualifies)."""

    @property
    def e_z(self) -> float: ...  # noqa: D102

    @property
    def kappa(self) -> float: ...  # noqa: D102

    @property
    def paddle_radius(self) -> float: ...  # noqa: D102


class StabilityError(BallError, RuntimeError):
    """The impact map or its fixed point could not be computed; the message says why."""


@dataclasses.dataclass(frozen=True)
class StrikeSetup:
    """The nominal striking motion at one amplitude and the ball against it [SI, rad].

    Attributes:
        amplitude: pendulum amplitude Phi [rad].
        flight_time: nominal flight time t_F between impacts [s].
        paddle_speed: paddle velocity along its normal at the nominal impact, z_p,i' [m/s].
        deceleration: paddle deceleration during the strike, z_p'' = -deceleration [m/s^2].
        g, e_z, kappa, radius, paddle_radius: as in sbj_sim.ball.BallConfig.
        l1, c, z0, z_p_impact: paddle geometry and nominal paddle position [m, -, m, m].
        phi_ddot: pendulum acceleration at the +Phi impact, negative towards the centre; 0 holds
            the pendulum at +-Phi [rad/s^2].
        mu: Coulomb friction coefficient of the impact [-].

    """

    amplitude: float
    flight_time: float
    paddle_speed: float
    deceleration: float
    g: float
    e_z: float
    kappa: float
    radius: float
    paddle_radius: float
    l1: float
    c: float
    z0: float
    z_p_impact: float
    phi_ddot: float = 0.0
    mu: float = 0.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise StabilityError(f'strike setup {f.name} = {value} is not finite')
        if not self.flight_time > 0.0:
            raise StabilityError(f'flight_time = {self.flight_time} s must be positive')
        if not 0.0 < self.amplitude < 0.5 * math.pi:
            raise StabilityError(f'amplitude = {self.amplitude} rad must lie in (0, pi/2)')

    def ball_config(self) -> BallConfig:
        """Return the ball configuration of this setup."""
        return BallConfig(radius=self.radius, e_z=self.e_z, kappa=self.kappa,
                          paddle_radius=self.paddle_radius, g=self.g, mu=self.mu)

    def paddle(self, side: int, t_nominal: float) -> PaddleMotion:
        """Return the striking motion t -> PaddlePose at phi = side * Phi around t_nominal."""
        amplitude, alpha = side * self.amplitude, side * self.phi_ddot
        w, a = self.paddle_speed, self.deceleration
        z_i = self.z_p_impact

        def pose(t: float) -> PaddlePose:
            s = t - t_nominal
            return paddle_pose(self, amplitude + 0.5 * alpha * s * s, alpha * s,
                               z_i + (w - 0.5 * a * s) * s, w - a * s)

        return pose


def nominal_impact_velocity(params: StrikeParamsLike, amplitude: float, flight_time: float, *,
                            radius: float = 0.0) -> tuple[float, float]:
    """Return the ball velocity before the impact at phi = +amplitude of the symmetric orbit."""
    pose = paddle_pose(params, amplitude, 0.0, params.z_p_impact, 0.0)
    bx = pose.x - radius * math.sin(pose.theta)
    return 2.0 * bx / flight_time, -0.5 * params.g * flight_time


def strike_setup(params: StrikeParamsLike, amplitude: float, flight_time: float, *,
                 paddle_speed: float | None = None, kappa: float | None = None,
                 deceleration: float | None = None, radius: float = DEFAULT_BALL_RADIUS,
                 phi_ddot: float = 0.0, mu: float = 0.0) -> StrikeSetup:
    """Return the strike setup from model parameters and a flight time.

    paddle_speed defaults to eq. (16) with the point-ball velocity of eqs. (12)-(14),
    kappa to params.kappa and deceleration to g/2.
    """
    if paddle_speed is None:
        vx, vy = nominal_impact_velocity(params, amplitude, flight_time)
        paddle_speed = math.hypot(vx, vy) * (1.0 - params.e_z) / (1.0 + params.e_z)
    return StrikeSetup(
        amplitude=amplitude, flight_time=flight_time, paddle_speed=paddle_speed,
        deceleration=0.5 * params.g if deceleration is None else deceleration, g=params.g,
        e_z=params.e_z, kappa=params.kappa if kappa is None else kappa, radius=radius,
        paddle_radius=params.paddle_radius, l1=params.l1, c=params.c, z0=params.z0,
        z_p_impact=params.z_p_impact, phi_ddot=phi_ddot, mu=mu)


def _sbj_model_function(name: str, module: str) -> Callable[..., Any]:
    """Return sbj_model.<name> (or sbj_model.<module>.<name>), or raise a StabilityError."""
    try:
        import sbj_model
    except ImportError as err:
        raise StabilityError(f'sbj_model is not importable ({err}); source '
                             'sbj_ws/setup.bash after bash tools/setup.sh, or give the flight '
                             'time to strike_setup()') from err
    function = getattr(sbj_model, name, None)
    if function is None:
        function = getattr(importlib.import_module(f'sbj_model.{module}'), name)
    return function  # type: ignore[no-any-return]


def _model_api() -> tuple[Callable[..., Any], Callable[..., float]]:
    """Return sbj_model's juggling_constants and phi_ddot."""
    return (_sbj_model_function('juggling_constants', 'juggling'),
            _sbj_model_function('phi_ddot', 'model'))


def _load_params(path: Path | None) -> Any:
    """Return sbj_model.load_params(path)."""
    return _sbj_model_function('load_params', 'params')(path)


def strike_setup_from_model(params: StrikeParamsLike, amplitude: float, *,
                            hold_pendulum: bool = False, **options: float) -> StrikeSetup:
    """Return the strike setup with t_F, z_p,i' and the peak phi'' of sbj_model.

    phi_ddot is f_phi at the nominal impact state with u = -deceleration (the paddle's
    reaction included); hold_pendulum=True sets it to 0 instead.
    """
    juggling_constants, phi_ddot = _model_api()
    constants = juggling_constants(params, amplitude)
    speed = float(options.pop('paddle_speed', constants.paddle_velocity_at_impact))
    deceleration = float(options.pop('deceleration', 0.5 * params.g))
    accel = 0.0 if hold_pendulum else float(
        phi_ddot(params, amplitude, 0.0, params.z_p_impact, speed, -deceleration))
    return strike_setup(params, amplitude, float(constants.flight_time), paddle_speed=speed,
                        deceleration=deceleration, phi_ddot=accel, **options)


def ball_after_impact(setup: StrikeSetup, state: Sequence[float] | np.ndarray) -> BallState:
    """Return the ball of a map state: touching the +Phi paddle at x' at the state's time."""
    dt, xf, vx, vy = (float(v) for v in state)
    p = setup.paddle(1, 0.0)(dt)
    st, ct = math.sin(p.theta), math.cos(p.theta)
    yf = setup.kappa * xf * xf
    slope = 2.0 * setup.kappa * xf
    inv = 1.0 / math.sqrt(1.0 + slope * slope)
    npx, npy = -slope * inv, inv
    px, py = xf + setup.radius * npx, yf + setup.radius * npy
    return BallState(dt, p.x + ct * px - st * py, p.y + st * px + ct * py, vx, vy)


def impact_map(setup: StrikeSetup, state: Sequence[float] | np.ndarray) -> np.ndarray:
    """Return the next post-impact state, mirrored, from a post-impact state on the +Phi side."""
    state = np.asarray(state, dtype=float)
    ball = ball_after_impact(setup, state)
    t_nom = setup.flight_time
    paddle = setup.paddle(-1, t_nom)
    kappa, radius, g = setup.kappa, setup.radius, setup.g

    def contact(t: float) -> tuple[float, ...]:
        b = ball.at(t, g)
        return contact_terms(kappa, radius, b.x, b.y, b.vx, b.vy, paddle(t))

    def gap(t: float) -> float:
        return contact(t)[0]

    t_lo = max(t_nom - SEARCH_HALF_WINDOW, ball.t + 0.25 * t_nom)
    g_lo = gap(t_lo)
    if g_lo <= 0.0:
        raise StabilityError(f'the ball is already below the far paddle {t_nom - t_lo:.3f} s '
                             f'before the nominal impact (state {state.tolist()})')
    t_end = t_nom + SEARCH_HALF_WINDOW
    while t_lo < t_end:
        t_hi = t_lo + SEARCH_STEP
        g_hi = gap(t_hi)
        if g_hi <= 0.0:
            break
        t_lo = t_hi
    else:
        raise StabilityError(f'the ball does not meet the paddle within +-{SEARCH_HALF_WINDOW} '
                             f's of the nominal impact (state {state.tolist()})')
    t_hit = brentq(gap, t_lo, t_hi, xtol=1e-15, rtol=4.0 * np.finfo(float).eps)
    b = ball.at(t_hit, g)
    _gap, rate, xf, _qx, _qy, nx, ny, svx, svy = contact(t_hit)
    if rate >= 0.0:
        raise StabilityError(f'the ball touches the paddle without approaching it '
                             f'(state {state.tolist()})')
    vx, vy = impact_terms(b.vx, b.vy, nx, ny, svx, svy, setup.e_z, setup.mu)
    return np.array([t_hit - t_nom, -xf, -vx, vy])


def nominal_state(setup: StrikeSetup) -> np.ndarray:
    """Return the post-impact map state of the nominal orbit (x' = 0, velocity reversed)."""
    vx, vy = nominal_impact_velocity(setup, setup.amplitude, setup.flight_time,
                                     radius=setup.radius)
    return np.array([0.0, 0.0, -vx, -vy])


def map_jacobian(setup: StrikeSetup, state: Sequence[float] | np.ndarray) -> np.ndarray:
    """Return the 4x4 Jacobian of impact_map at state by central differences."""
    state = np.asarray(state, dtype=float)
    jac = np.empty((4, 4))
    for j in range(4):
        dx = np.zeros(4)
        dx[j] = FD_STEPS[j]
        jac[:, j] = (impact_map(setup, state + dx) - impact_map(setup, state - dx)) \
            / (2.0 * FD_STEPS[j])
    return jac


def fixed_point(setup: StrikeSetup, guess: Sequence[float] | np.ndarray | None = None, *,
                tol: float = 1e-12, max_iter: int = 30) -> np.ndarray:
    """Return the fixed point of impact_map (the steady symmetric orbit) by Newton's method."""
    state = nominal_state(setup) if guess is None else np.asarray(guess, dtype=float)
    residual = np.full(4, np.inf)
    for _ in range(max_iter):
        residual = impact_map(setup, state) - state
        if np.max(np.abs(residual)) < tol:
            return state
        jac = map_jacobian(setup, state) - np.eye(4)
        try:
            delta = np.linalg.solve(jac, -residual)
        except np.linalg.LinAlgError as err:
            raise StabilityError(f'the fixed-point Newton step is singular at {state.tolist()}'
                                 ) from err
        # Damp steps that would leave the region where the map is defined.
        limit = np.array([0.005, 0.02, 0.1, 0.1])
        ratio = np.max(np.abs(delta) / limit)
        state = state + (delta / ratio if ratio > 1.0 else delta)
    raise StabilityError(f'no fixed point found in {max_iter} Newton steps for amplitude '
                         f'{math.degrees(setup.amplitude):.2f} deg, kappa {setup.kappa} 1/m, '
                         f'deceleration {setup.deceleration} m/s^2 (last residual '
                         f'{np.max(np.abs(residual)):.3g})')


@dataclasses.dataclass(frozen=True)
class StabilityResult:
    """Linear stability of the symmetric orbit for one strike setup.

    Attributes:
        setup: the strike setup analysed.
        fixed_point: post-impact state of the steady orbit (see STATE_NAMES).
        eigenvalues: of the Jacobian at the fixed point, sorted by decreasing modulus.
        determinant: of the Jacobian (theory: e_z^2).
        jacobian: the 4x4 Jacobian, row-major.

    """

    setup: StrikeSetup
    fixed_point: tuple[float, float, float, float]
    eigenvalues: tuple[complex, ...]
    determinant: float
    jacobian: tuple[tuple[float, ...], ...]

    @property
    def max_abs_eigenvalue(self) -> float:
        """Return the spectral radius of the map (< 1: the orbit is locally stable)."""
        return abs(self.eigenvalues[0])

    @property
    def impact_point(self) -> float:
        """Return the steady impact point x' on the paddle, positive outward [m]."""
        return self.fixed_point[1]

    @property
    def time_offset(self) -> float:
        """Return the steady impact time minus the nominal impact time [s]."""
        return self.fixed_point[0]

    @property
    def on_paddle(self) -> bool:
        """Return whether the steady impact point lies on the paddle, |x'| <= paddle_radius."""
        return abs(self.impact_point) <= self.setup.paddle_radius

    @property
    def stable(self) -> bool:
        """Return whether the orbit exists on the paddle with every |eigenvalue| < 1."""
        return self.on_paddle and self.max_abs_eigenvalue < 1.0


def analyse(setup: StrikeSetup, guess: Sequence[float] | np.ndarray | None = None
            ) -> StabilityResult:
    """Return the fixed point, Jacobian and eigenvalues of the impact map of a setup."""
    point = fixed_point(setup, guess)
    jac = map_jacobian(setup, point)
    eig = sorted(np.linalg.eigvals(jac), key=lambda z: -abs(z))
    return StabilityResult(
        setup=setup, fixed_point=(float(point[0]), float(point[1]), float(point[2]),
                                  float(point[3])),
        eigenvalues=tuple(complex(z) for z in eig), determinant=float(np.linalg.det(jac)),
        jacobian=tuple(tuple(float(v) for v in row) for row in jac))


def sweep(setups: Iterable[StrikeSetup]) -> list[StabilityResult | None]:
    """Return analyse() of each setup in order (continuation); None where none is found."""
    results: list[StabilityResult | None] = []
    guess: tuple[float, ...] | None = None
    for setup in setups:
        result: StabilityResult | None = None
        for start in ((guess, None) if guess is not None else (None,)):
            try:
                result = analyse(setup, start)
                break
            except StabilityError:
                continue
        results.append(result)
        guess = result.fixed_point if result is not None else None
    return results


# ----------------------------------------------------------------------------------------- CLI


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='ball_stability',
        description='Eigenvalues of the ball\'s impact-to-impact map versus paddle curvature '
                    'and strike deceleration; prints a table, optionally plots it.')
    parser.add_argument('-o', '--output', type=Path, default=None,
                        help='write the figure to this file (png, pdf, svg)')
    parser.add_argument('--params', type=Path, default=None,
                        help='model parameter file (default: the nominal file of sbj_model)')
    parser.add_argument('--amplitudes-deg', type=float, nargs='+', default=[20.0, 25.0, 30.0],
                        help='pendulum amplitudes [deg] (default: 20 25 30)')
    parser.add_argument('--kappa-max', type=float, default=0.6,
                        help='largest curvature of the sweep [1/m] (default: 0.6)')
    parser.add_argument('--kappa-step', type=float, default=0.01,
                        help='curvature step of the sweep [1/m] (default: 0.01)')
    parser.add_argument('--kappa', type=float, default=None,
                        help='the chosen curvature, marked and used for the deceleration panel '
                             '[1/m] (default: kappa of the parameter file)')
    parser.add_argument('--deceleration-g', type=float, default=0.5,
                        help='strike deceleration of the curvature sweep, in g (default: 0.5)')
    parser.add_argument('--deceleration-max-g', type=float, default=1.2,
                        help='largest deceleration of the deceleration sweep, in g (default: '
                             '1.2)')
    parser.add_argument('--ball-radius', type=float, default=DEFAULT_BALL_RADIUS,
                        help=f'ball radius [m] (default: {DEFAULT_BALL_RADIUS}; 0: point ball)')
    parser.add_argument('--hold-pendulum', action='store_true',
                        help='hold the pendulum at +-Phi during the strike instead of using its '
                             'nominal acceleration')
    return parser


def _grid(stop: float, step: float) -> list[float]:
    n = round(stop / step)
    return [round(k * step, 12) for k in range(n + 1)]


def _fmt(result: StabilityResult | None) -> str:
    if result is None:
        return '    --   '
    mark = ' ' if result.on_paddle else '*'
    return f'{result.max_abs_eigenvalue:8.4f}{mark}'


def _table(title: str, label: str, values: Sequence[float], amplitudes_deg: Sequence[float],
           rows: Sequence[Sequence[StabilityResult | None]]) -> str:
    head = f'{label:>10} ' + ' '.join(f'{a:7.1f}deg' for a in amplitudes_deg) + '      worst'
    lines = [title, head]
    for i, value in enumerate(values):
        cells = [rows[j][i] for j in range(len(amplitudes_deg))]
        valid = [c.max_abs_eigenvalue for c in cells if c is not None and c.on_paddle]
        mark = ' ' if len(valid) == len(cells) else '*'
        worst = f'{max(valid):9.4f}{mark}' if valid else '     none'
        lines.append(f'{value:10.4f} ' + ' '.join(_fmt(c) for c in cells) + f'  {worst}')
    return '\n'.join(lines)


def _detail(results: Sequence[StabilityResult | None], amplitudes_deg: Sequence[float],
            e_z: float) -> str:
    lines = ['amplitude  t_F [s]  dt* [ms]  x\'* [mm]  det (e_z^2 = '
             f'{e_z * e_z:.4f})  |eigenvalues|']
    for amp, res in zip(amplitudes_deg, results, strict=True):
        if res is None:
            lines.append(f'{amp:7.1f}deg  no fixed point')
            continue
        moduli = ' '.join(f'{abs(z):.4f}' for z in res.eigenvalues)
        lines.append(f'{amp:7.1f}deg  {res.setup.flight_time:.4f}  {1e3 * res.time_offset:8.3f}  '
                     f'{1e3 * res.impact_point:8.2f}  {res.determinant:10.6f}            '
                     f'{moduli}')
    return '\n'.join(lines)


_Y_TOP = 1.5


def _plot(path: Path, kappas: Sequence[float], decels_g: Sequence[float],
          amplitudes_deg: Sequence[float], kappa_rows: Sequence[Sequence[StabilityResult | None]],
          decel_rows: Sequence[Sequence[StabilityResult | None]], kappa: float,
          deceleration_g: float, e_z: float, note: str) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.8), constrained_layout=True)
    for ax, xs, rows, chosen, unit, xlabel in (
            (ax1, kappas, kappa_rows, kappa, '1/m', 'paddle curvature kappa [1/m]'),
            (ax2, decels_g, decel_rows, deceleration_g, 'g', 'strike deceleration [g]')):
        for amp, row in zip(amplitudes_deg, rows, strict=True):
            ys = [r.max_abs_eigenvalue if r is not None and r.on_paddle else math.nan
                  for r in row]
            line, = ax.plot(xs, ys, '.-', label=f'{amp:g} deg')
            off = [(x, r.max_abs_eigenvalue) for x, r in zip(xs, row, strict=True)
                   if r is not None and not r.on_paddle]
            if off:
                ax.plot(*zip(*off, strict=True), 'x', color=line.get_color())
            at = [r for x, r in zip(xs, row, strict=True) if x == chosen and r is not None]
            if at:
                ax.plot([chosen], [at[0].max_abs_eigenvalue], '*', ms=11,
                        color=line.get_color())
        top = max((r.max_abs_eigenvalue for row in rows for r in row if r is not None),
                  default=1.0)
        if top > _Y_TOP:
            ax.annotate(f'off scale up to {top:.2f}', xy=(0.98, 0.97), xycoords='axes fraction',
                        ha='right', va='top', fontsize=8)
        ax.axhline(1.0, color='k', lw=1.0, label='|lambda| = 1')
        ax.axhline(math.sqrt(e_z), color='gray', lw=0.8, ls=':',
                   label=f'sqrt(e_z) = {math.sqrt(e_z):.3f} (lower bound)')
        ax.axvline(chosen, color='tab:red', lw=1.0, ls='--', label=f'chosen {chosen:g} {unit}')
        ax.set_ylim(0.8, _Y_TOP)
        ax.set_xlabel(xlabel)
        ax.set_ylabel('max |eigenvalue| of the impact map')
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize=8)
    ax1.set_title(f'curvature sweep, deceleration {deceleration_g:g} g')
    ax2.set_title(f'deceleration sweep, kappa {kappa:g} 1/m')
    fig.suptitle(f'Ball stability of the symmetric orbit ({note}; x: fixed point off the '
                 'paddle)', fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the curvature and deceleration sweeps; print the table; plot with -o."""
    args = _parser().parse_args(argv)
    expected: tuple[type[Exception], ...] = (BallError, ValueError, OSError)
    try:
        from sbj_model.errors import ModelError
    except ImportError:
        pass
    else:
        expected += (ModelError,)
    try:
        return _run(args)
    except expected as err:
        print(f'ball_stability: error: {err}', file=sys.stderr)
        return 1


def _run(args: argparse.Namespace) -> int:
    if not args.kappa_max >= 0.0 or not args.kappa_step > 0.0:
        raise ValueError(f'need --kappa-max >= 0 and --kappa-step > 0, got {args.kappa_max} '
                         f'and {args.kappa_step}')
    if not 0.0 <= args.deceleration_g <= 2.0 or not 0.0 < args.deceleration_max_g <= 2.0:
        raise ValueError('--deceleration-g must lie in [0, 2] and --deceleration-max-g in '
                         '(0, 2]')
    if not args.ball_radius >= 0.0:
        raise ValueError(f'--ball-radius must not be negative, got {args.ball_radius} m')
    amplitudes_deg = list(args.amplitudes_deg)
    for amp in amplitudes_deg:
        if not 0.0 < amp < 60.0:
            raise ValueError(f'amplitude {amp} deg is outside (0, 60) deg')
    params = _load_params(args.params)
    kappa = params.kappa if args.kappa is None else args.kappa
    if kappa < 0.0:
        raise ValueError(f'--kappa must not be negative, got {kappa} 1/m')
    deceleration = args.deceleration_g * params.g
    kappas = sorted(set(_grid(args.kappa_max, args.kappa_step)) | {kappa})
    decels_g = sorted(set(_grid(args.deceleration_max_g, 0.05)) | {args.deceleration_g})
    common = {'radius': args.ball_radius}

    def setups(amp_deg: float, **varying: Sequence[float]) -> list[StrikeSetup]:
        ((name, values),) = varying.items()
        out = []
        for v in values:
            options = dict(common, kappa=kappa, deceleration=deceleration)
            options[name] = v
            out.append(strike_setup_from_model(params, math.radians(amp_deg),
                                               hold_pendulum=args.hold_pendulum, **options))
        return out

    kappa_rows = [sweep(setups(a, kappa=kappas)) for a in amplitudes_deg]
    decel_rows = [sweep(setups(a, deceleration=[d * params.g for d in decels_g]))
                  for a in amplitudes_deg]
    note = (f'ball radius {args.ball_radius:g} m, e_z {params.e_z:g}, pendulum '
            + ('held at +-Phi' if args.hold_pendulum else 'at its nominal phi\'\''))
    print(f'max |eigenvalue| of the impact-to-impact map ({note}); '
          '* = fixed point off the paddle, -- = none found')
    print(_table(f'curvature sweep at deceleration {args.deceleration_g:g} g:', 'kappa',
                 kappas, amplitudes_deg, kappa_rows))
    print()
    print(_table(f'deceleration sweep at kappa {kappa:g} 1/m:', 'decel [g]', decels_g,
                 amplitudes_deg, decel_rows))
    print()
    at_kappa = [row[kappas.index(kappa)] for row in kappa_rows]
    print(f'at kappa {kappa:g} 1/m, deceleration {args.deceleration_g:g} g '
          '(x\' > 0: outward, away from the centre):')
    print(_detail(at_kappa, amplitudes_deg, params.e_z))
    if args.output is not None:
        _plot(args.output, kappas, decels_g, amplitudes_deg, kappa_rows, decel_rows, kappa,
              args.deceleration_g, params.e_z, note)
        print(f'wrote {args.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
