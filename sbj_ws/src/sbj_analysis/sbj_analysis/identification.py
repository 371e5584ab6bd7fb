"""System identification from held-paddle swings (paper Section II.B), by multiple shooting.

What the data can identify. With the paddle held at z (z' = 0, u = 0) Lagrange's equation of
sbj_model is

    (A(z) + B(z) cos((1 - c) phi)) phi'' - 1/2 (1 - c) B(z) sin((1 - c) phi) phi'^2
        + g (K1 sin phi - c (K2 + m3 z) sin(c phi)) + c_d phi' = 0,
    A(z) = A0 + 2 c^2 P z + c^2 m3 z^2,   B(z) = -2 c l1 (K2 + m3 z),

so the 11 physical parameters (g and c are fixed: gravity and the four-bar ratio) enter only
through seven combinations

    A0 = m1 lc1^2 + I1 + m2 (l1^2 + c^2 d2^2) + c^2 I2 + m3 (l1^2 + c^2 z0^2) + c^2 I3,
    P = m3 z0,  m3,  l1,  K1 = m1 lc1 + (m2 + m3) l1,  K2 = m2 d2 + m3 z0,  c_d,

and the moving-paddle terms (the coupling m3 l1 sin((1 - c) phi) u, dA/dz, dB/dz) need no
other. Multiplying every mass, inertia and c_d by one factor scales A0, P, m3, K1, K2 and c_d
alike and leaves phi'' unchanged: that direction is fixed by holding K1 at its seed value, and
the six others are fitted. Of the physical parameters only l1 and z0 = P / m3 are identifiable
one by one; the other nine only in the combinations (5 directions of the 11 are invisible).
`identifiability` shows this numerically: the SVD of the sensitivity Jacobian.

The fit: phi measured at every sample, states [phi, phi'] at shooting nodes every ~0.15 s as
decision variables, one RK4 step of sbj_model.dynamics_parametric() per sample, continuity
between nodes, parameters shared by all runs; Gauss-Newton on the condensed problem (Bock's
multiple shooting); the covariance from the Gauss-Newton Hessian at the solution.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import dataclasses
import itertools
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sbj_analysis.errors import IdentificationError
from sbj_analysis.topics import JointStates

FloatArray = NDArray[np.float64]

#: The combinations the dynamics depend on (g and c known), and those a uniform scale moves.
COMBINATIONS: tuple[str, ...] = ('A0', 'P', 'm3', 'l1', 'K1', 'K2', 'c_d')
SCALED: tuple[str, ...] = ('A0', 'P', 'm3', 'K1', 'K2', 'c_d')
SCALE_REFERENCE = 'K1'
#: The physical parameters identification changes (g and c stay).
PHYSICAL: tuple[str, ...] = ('l1', 'm1', 'lc1', 'I1', 'm2', 'd2', 'I2', 'm3', 'z0', 'I3', 'c_d')
COMBINATION_UNITS = {'A0': 'kg m^2', 'P': 'kg m', 'm3': 'kg', 'l1': 'm', 'K1': 'kg m',
                     'K2': 'kg m', 'c_d': 'N m s/rad'}

#: The scale-free identifiable quantities: name -> (numerator, denominator or None), unit.
RATIOS: dict[str, tuple[str, str | None, str]] = {
    'l1': ('l1', None, 'm'),
    'z0': ('P', 'm3', 'm'),
    'A0/K1': ('A0', 'K1', 'm'),
    'm3/K1': ('m3', 'K1', '1/m'),
    'K2/K1': ('K2', 'K1', '-'),
    'c_d/K1': ('c_d', 'K1', 's'),
}


def combinations(p: Mapping[str, Any]) -> dict[str, Any]:
    """Return the seven combinations of a parameter mapping (floats or CasADi symbols)."""
    c = p['c']
    return {
        'A0': (p['m1'] * p['lc1'] ** 2 + p['I1'] + p['m2'] * (p['l1'] ** 2 + c**2 * p['d2'] ** 2)
               + c**2 * p['I2'] + p['m3'] * (p['l1'] ** 2 + c**2 * p['z0'] ** 2)
               + c**2 * p['I3']),
        'P': p['m3'] * p['z0'],
        'm3': p['m3'],
        'l1': p['l1'],
        'K1': p['m1'] * p['lc1'] + (p['m2'] + p['m3']) * p['l1'],
        'K2': p['m2'] * p['d2'] + p['m3'] * p['z0'],
        'c_d': p['c_d'],
    }


def canonical_parameters(seed: Mapping[str, float], values: Mapping[str, Any]
                         ) -> dict[str, Any]:
    """Return physical parameters with the given combinations; m1, m2, I2, I3 from the seed.

    One point of the family of parameter sets with these combinations (all give the same
    dynamics); works on floats and CasADi symbols.
    """
    c = seed['c']
    m1, m2, i2, i3 = seed['m1'], seed['m2'], seed['I2'], seed['I3']
    l1, m3 = values['l1'], values['m3']
    z0 = values['P'] / m3
    d2 = (values['K2'] - values['P']) / m2
    lc1 = (values['K1'] - (m2 + m3) * l1) / m1
    i1 = values['A0'] - (m1 * lc1**2 + m2 * (l1**2 + c**2 * d2**2) + c**2 * i2
                         + m3 * (l1**2 + c**2 * z0**2) + c**2 * i3)
    return {'g': seed['g'], 'c': c, 'l1': l1, 'm1': m1, 'lc1': lc1, 'I1': i1, 'm2': m2,
            'd2': d2, 'I2': i2, 'm3': m3, 'z0': z0, 'I3': i3, 'c_d': values['c_d']}


def verify_combination_map(seed: Any) -> float:
    """Return the largest relative phi'' difference of sets with equal combinations.

    Checks this module's reading of sbj_model against its dynamics_parametric(): a perturbed
    seed, its canonical twin (other masses and inertias, same combinations) and a uniformly
    scaled copy must give the same phi'' for moving-paddle states. Raises if they do not.
    """
    import sbj_model

    base = seed.as_dict()
    perturbed = dict(base, m1=base['m1'] * 1.07, lc1=base['lc1'] * 0.97, I1=base['I1'] * 1.1,
                     m2=base['m2'] * 0.93, d2=base['d2'] * 1.04, I2=base['I2'] * 1.2,
                     m3=base['m3'] * 1.05, z0=base['z0'] * 0.96, I3=base['I3'] * 0.9)
    twin = canonical_parameters(base, combinations(perturbed))
    scaled = dict(perturbed)
    for name in ('m1', 'I1', 'm2', 'I2', 'm3', 'I3', 'c_d'):
        scaled[name] = perturbed[name] * 1.3
    f = sbj_model.dynamics_parametric()
    fields = sbj_model.DYNAMICS_FIELDS
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(8):
        s = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-1.5, 1.5), rng.uniform(0.0, 0.18),
                      rng.uniform(-1.0, 1.0)])
        u = rng.uniform(-20.0, 20.0)
        ref = float(f(s, u, [perturbed[k] for k in fields])[1])
        for other in (twin, scaled):
            value = float(f(s, u, [float(other[k]) for k in fields])[1])
            worst = max(worst, abs(value - ref) / max(abs(ref), 1e-3))
    if worst > 1e-9:
        raise IdentificationError(
            f"sbj_model's dynamics no longer depend on the parameters only through the "
            f'combinations {", ".join(COMBINATIONS)} (relative phi\'\' difference {worst:.2e}); '
            'update sbj_analysis.identification to the new model')
    return worst


# --- runs -------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class Segment:
    """A stretch of free swinging with the paddle held at z_p [m]."""

    source: str
    t: FloatArray
    phi: FloatArray
    phi_dot: FloatArray
    z_p: float
    z_p_spread: float

    @property
    def duration(self) -> float:
        """Return the length [s]."""
        return float(self.t[-1] - self.t[0])


def held_segments(states: JointStates, source: str, *, min_duration_s: float = 2.0,
                  z_tolerance_m: float = 5e-4, max_gap_s: float = 0.02,
                  max_rate_hz: float = 500.0, min_amplitude: float = math.radians(1.0)
                  ) -> tuple[list[Segment], list[str]]:
    """Return the stretches where the paddle is held (within z_tolerance) and phi swings.

    Split at sample gaps above max_gap_s; a leading rest (the pendulum held before release)
    is dropped; the samples are thinned to at most max_rate_hz.
    """
    notes: list[str] = []
    if not np.any(np.isfinite(states.z_p)):
        raise IdentificationError(f'{source}: the joint states have no paddle_joint position; '
                                  'identification needs the held paddle position z_p')
    t, phi, phi_dot, z = states.t, states.phi, states.phi_dot, states.z_p
    if not np.all(np.isfinite(phi_dot)):
        phi_dot = np.gradient(phi, t)
    cuts = [0]
    z_ref = z[0]
    for k in range(1, t.size):
        if t[k] - t[k - 1] > max_gap_s or not abs(z[k] - z_ref) <= z_tolerance_m:
            cuts.append(k)
            z_ref = z[k]
    cuts.append(t.size)
    segments = []
    moving = 0.0
    for a, b in itertools.pairwise(cuts):
        if b - a < 3:
            moving += float(t[min(b, t.size - 1)] - t[a])
            continue
        quantum = 2.0 * math.pi / 2**16
        still = np.flatnonzero(np.abs(phi[a:b] - phi[a]) > 2.0 * quantum)
        if still.size == 0:
            continue
        a += max(int(still[0]) - 1, 0)
        if t[b - 1] - t[a] < min_duration_s:
            moving += float(t[b - 1] - t[a])
            continue
        if np.max(np.abs(phi[a:b])) < min_amplitude:
            notes.append(f'{source}: a held stretch of {t[b - 1] - t[a]:.1f} s barely swings '
                         f'(below {math.degrees(min_amplitude):.1f} deg); skipped')
            continue
        step = max(1, round(1.0 / (max_rate_hz * float(np.median(np.diff(t[a:b]))))))
        idx = np.arange(a, b, step)
        segments.append(Segment(source, t[idx].copy(), phi[idx].copy(), phi_dot[idx].copy(),
                                float(np.median(z[a:b])), float(np.ptp(z[a:b]))))
    if moving > 0.0:
        notes.append(f'{source}: {moving:.1f} s with a moving paddle or too short were left out')
    return segments, notes


# --- the fit ----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class FitOptions:
    """Settings of the multiple-shooting fit."""

    interval_s: float = 0.15
    max_iterations: int = 30
    step_tolerance: float = 1e-9
    prior_std: float | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class FitResult:
    """The fitted combinations and what the data say about them.

    Attributes:
        seed_combinations, combinations: the seven combinations, seed and fitted (K1 fixed).
        log_change: log(fitted / seed) of each combination.
        covariance: covariance of log_change of the six fitted combinations (K1 fixed), with
            the prior if one was used; data_covariance: from the data alone.
        free: the names of the fitted combinations, in covariance order.
        sigma: residual standard deviation [rad]; rss, n_residuals, iterations, converged.
        segment_rms: per segment (source, z_p, duration, residual RMS [rad]).
        jacobian_combinations: sensitivity of the residuals to the log of all seven
            combinations, initial states projected out, divided by sigma (n x 7).

    """

    seed_combinations: dict[str, float]
    combinations: dict[str, float]
    log_change: dict[str, float]
    covariance: FloatArray
    data_covariance: FloatArray
    free: tuple[str, ...]
    sigma: float
    rss: float
    n_residuals: int
    iterations: int
    converged: bool
    segment_rms: list[tuple[str, float, float, float]]
    jacobian_combinations: FloatArray
    max_gap: float

    def std(self, name: str) -> float:
        """Return the standard deviation of log(fitted/seed) of a combination (0 if fixed)."""
        if name not in self.free:
            return 0.0
        i = self.free.index(name)
        return float(math.sqrt(max(self.covariance[i, i], 0.0)))

    def ratio(self, name: str) -> tuple[float, float]:
        """Return a scale-free quantity of RATIOS and its relative standard deviation."""
        numerator, denominator, _ = RATIOS[name]
        value = self.combinations[numerator]
        vector = np.zeros(len(self.free))
        if numerator in self.free:
            vector[self.free.index(numerator)] += 1.0
        if denominator is not None:
            value = value / self.combinations[denominator]
            if denominator in self.free:
                vector[self.free.index(denominator)] -= 1.0
        return float(value), math.sqrt(max(float(vector @ self.covariance @ vector), 0.0))


class _IntervalFunctions:
    """CasADi functions of one shooting interval of N samples, cached per N."""

    def __init__(self, seed: Mapping[str, float]) -> None:
        self.seed = dict(seed)
        self.seed_values = {k: float(v) for k, v in combinations(seed).items()}
        self._cache: dict[int, Any] = {}

    def __call__(self, n: int) -> Any:
        if n not in self._cache:
            self._cache[n] = self._build(n)
        return self._cache[n]

    def _build(self, n: int) -> Any:
        import casadi as ca
        import sbj_model

        s = ca.SX.sym('s', 2)
        lam = ca.SX.sym('lam', len(COMBINATIONS))
        z = ca.SX.sym('z')
        h = ca.SX.sym('h', n)
        values = {name: self.seed_values[name] * ca.exp(lam[i])
                  for i, name in enumerate(COMBINATIONS)}
        physical = canonical_parameters(self.seed, values)
        theta = ca.vertcat(*[physical[name] for name in sbj_model.DYNAMICS_FIELDS])
        f = sbj_model.dynamics_parametric()

        def rhs(x: Any) -> Any:
            return f(ca.vertcat(x[0], x[1], z, 0.0), 0.0, theta)[0:2]

        x = s
        outputs = []
        for j in range(n):
            k1 = rhs(x)
            k2 = rhs(x + 0.5 * h[j] * k1)
            k3 = rhs(x + 0.5 * h[j] * k2)
            k4 = rhs(x + h[j] * k3)
            x = x + h[j] / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            outputs.append(x[0])
        y = ca.vertcat(*outputs)
        return ca.Function('shooting_interval', [s, lam, z, h],
                           [y, x, ca.jacobian(y, s), ca.jacobian(y, lam), ca.jacobian(x, s),
                            ca.jacobian(x, lam)])


@dataclasses.dataclass
class _Problem:
    segment: Segment
    n: int
    k: int
    h: FloatArray
    y: FloatArray
    nodes: FloatArray
    function: Any
    mapped: Any = None


def _evaluate(problem: _Problem, lam: FloatArray) -> tuple[FloatArray, ...]:
    p = problem
    if p.mapped is None:
        p.mapped = p.function.map(p.k)
    out = p.mapped(p.nodes[:, :p.k], lam, p.segment.z_p, p.h)
    return tuple(np.asarray(o, dtype=float) for o in out)


def _linearise(problem: _Problem, lam: FloatArray, free: list[int]) -> dict[str, Any]:
    """Return the condensed linearisation of one segment around its nodes and lam."""
    y_pred, x_end, js, jl, es, el = _evaluate(problem, lam)
    p = problem
    n_free = len(free)
    residual = [np.array([p.nodes[0, 0] - p.segment.phi[0]])]
    j_s0 = [np.array([[1.0, 0.0]])]
    j_lam = [np.zeros((1, n_free))]
    j_all = [np.zeros((1, len(COMBINATIONS)))]
    gaps = x_end - p.nodes[:, 1:]
    a = np.zeros(2)
    b = np.eye(2)
    c = np.zeros((2, n_free))
    c_all = np.zeros((2, len(COMBINATIONS)))
    lifts = [(a.copy(), b.copy(), c.copy())]
    m = len(COMBINATIONS)
    for k in range(p.k):
        jsk = js[:, 2 * k:2 * k + 2]
        jlk = jl[:, m * k:m * (k + 1)]
        esk = es[:, 2 * k:2 * k + 2]
        elk = el[:, m * k:m * (k + 1)]
        residual.append(y_pred[:, k] - p.y[:, k] + jsk @ a)
        j_s0.append(jsk @ b)
        j_lam.append(jsk @ c + jlk[:, free])
        j_all.append(jsk @ c_all + jlk)
        a = gaps[:, k] + esk @ a
        b = esk @ b
        c = esk @ c + elk[:, free]
        c_all = esk @ c_all + elk
        lifts.append((a.copy(), b.copy(), c.copy()))
    raw = np.concatenate([[p.nodes[0, 0] - p.segment.phi[0]],
                          (y_pred - p.y).ravel(order='F')])
    return {'const': np.concatenate(residual), 'j_s0': np.vstack(j_s0),
            'j_lam': np.vstack(j_lam), 'j_all': np.vstack(j_all), 'lifts': lifts,
            'gaps': gaps, 'raw': raw}


def _setup(segments: Sequence[Segment], functions: _IntervalFunctions, interval_s: float
           ) -> list[_Problem]:
    problems = []
    for segment in segments:
        dt = float(np.median(np.diff(segment.t)))
        n = max(2, round(interval_s / dt))
        k = (segment.t.size - 1) // n
        if k < 2:
            raise IdentificationError(f'{segment.source}: a segment of {segment.duration:.2f} s '
                                      f'is too short for shooting intervals of {interval_s} s')
        used = k * n + 1
        steps = np.diff(segment.t[:used])
        nodes = np.vstack([segment.phi[:used:n], segment.phi_dot[:used:n]])
        problems.append(_Problem(segment, n, k, steps.reshape(k, n).T.copy(),
                                 segment.phi[1:used].reshape(k, n).T.copy(), nodes, functions(n)))
    return problems


def _assemble(lin: list[dict[str, Any]], lam: FloatArray, free: list[int],
              prior_std: float | None, sigma: float | None = None
              ) -> tuple[FloatArray, FloatArray]:
    """Return the condensed Jacobian [initial states | free lam] and the right-hand side.

    With prior_std, rows (sigma / prior_std) (lam - 0) pull the log-combinations towards the
    seed; sigma is the current residual RMS unless given.
    """
    n_seg = len(lin)
    rows = []
    rhs = []
    for i, part in enumerate(lin):
        block = np.zeros((part['const'].size, 2 * n_seg + len(free)))
        block[:, 2 * i:2 * i + 2] = part['j_s0']
        block[:, 2 * n_seg:] = part['j_lam']
        rows.append(block)
        rhs.append(-part['const'])
    if prior_std is not None:
        if sigma is None:
            raw = np.concatenate([part['raw'] for part in lin])
            sigma = float(np.sqrt(np.mean(raw**2)))
        weight = sigma / prior_std
        block = np.zeros((len(free), 2 * n_seg + len(free)))
        block[:, 2 * n_seg:] = weight * np.eye(len(free))
        rows.append(block)
        rhs.append(-weight * lam[free])
    return np.vstack(rows), np.concatenate(rhs)


def _covariance(jac: FloatArray, sigma: float) -> FloatArray:
    """Return sigma^2 (J^T J)^-1, the Gauss-Newton covariance, through the QR factor of J."""
    r = np.linalg.qr(jac, mode='r')
    r_inv = np.linalg.inv(r)
    return sigma**2 * (r_inv @ r_inv.T)


def fit(segments: Sequence[Segment], seed: Any, options: FitOptions | None = None
        ) -> FitResult:
    """Fit the six free combinations (K1 fixed) to the segments by multiple shooting."""
    opts = options or FitOptions()
    if not segments:
        raise IdentificationError('no held-paddle swing to fit')
    base = seed.as_dict()
    functions = _IntervalFunctions(base)
    problems = _setup(segments, functions, opts.interval_s)
    free = [i for i, name in enumerate(COMBINATIONS) if name != SCALE_REFERENCE]
    lam = np.zeros(len(COMBINATIONS))
    n_seg = len(problems)
    converged = False
    done = 0
    lin = [_linearise(p, lam, free) for p in problems]

    def merit(parts: list[dict[str, Any]]) -> float:
        return sum(float(part['raw'] @ part['raw']) + 1e4 * float(np.sum(part['gaps'] ** 2))
                   for part in parts)

    current = merit(lin)
    for _ in range(opts.max_iterations):
        done += 1
        jac, rhs = _assemble(lin, lam, free, opts.prior_std)
        q, r = np.linalg.qr(jac)
        step = np.linalg.solve(r, q.T @ rhs)
        d_lam = step[2 * n_seg:]
        alpha = 1.0
        saved = ([p.nodes.copy() for p in problems], lam.copy())
        for _ in range(8):
            for i, (p, part) in enumerate(zip(problems, lin, strict=True)):
                ds0 = step[2 * i:2 * i + 2]
                for k, (a, b, c) in enumerate(part['lifts']):
                    p.nodes[:, k] = saved[0][i][:, k] + alpha * (a + b @ ds0 + c @ d_lam)
            lam = saved[1].copy()
            lam[free] += alpha * d_lam
            trial = [_linearise(p, lam, free) for p in problems]
            value = merit(trial)
            if value <= current * (1.0 + 1e-9) or alpha < 1e-2:
                break
            alpha *= 0.5
        lin, current = trial, value
        if alpha == 1.0 and np.max(np.abs(d_lam)) < opts.step_tolerance:
            converged = True
            break
    max_gap = max(float(np.max(np.abs(part['gaps']))) for part in lin)
    rss = sum(float(part['raw'] @ part['raw']) for part in lin)
    n_res = sum(part['raw'].size for part in lin)
    # Residual degrees of freedom: the node states are fixed by continuity but the first.
    dof = max(n_res - 2 * n_seg - len(free), 1)
    sigma = math.sqrt(rss / dof)
    jac, _ = _assemble(lin, lam, free, opts.prior_std, sigma)
    covariance = _covariance(jac, sigma)[2 * n_seg:, 2 * n_seg:]
    jac_data, _ = _assemble(lin, lam, free, None)
    data_covariance = _covariance(jac_data, sigma)[2 * n_seg:, 2 * n_seg:]
    # Sensitivity to all seven combinations with the initial states projected out.
    j_states = np.zeros((n_res, 2 * n_seg))
    j_all = np.vstack([part['j_all'] for part in lin])
    offset = 0
    for i, part in enumerate(lin):
        j_states[offset:offset + part['j_s0'].shape[0], 2 * i:2 * i + 2] = part['j_s0']
        offset += part['j_s0'].shape[0]
    q, _ = np.linalg.qr(j_states)
    j_proj = (j_all - q @ (q.T @ j_all)) / sigma
    seed_values = functions.seed_values
    fitted = {name: seed_values[name] * math.exp(lam[i]) for i, name in enumerate(COMBINATIONS)}
    segment_rms = [(part_p.segment.source, part_p.segment.z_p, part_p.segment.duration,
                    float(np.sqrt(np.mean(part['raw'] ** 2))))
                   for part_p, part in zip(problems, lin, strict=True)]
    return FitResult(dict(seed_values), fitted,
                     {name: float(lam[i]) for i, name in enumerate(COMBINATIONS)},
                     covariance, data_covariance, tuple(COMBINATIONS[i] for i in free), sigma,
                     rss, n_res,
                     done, converged and max_gap < 1e-8, segment_rms, j_proj, max_gap)


# --- identifiability --------------------------------------------------------------------------


def _log_physical_jacobian(seed: Mapping[str, float]) -> FloatArray:
    """Return d log|combination| / d log|physical| at the seed (7 x 11)."""
    import casadi as ca

    xi = ca.SX.sym('xi', len(PHYSICAL))
    values: dict[str, Any] = {'g': seed['g'], 'c': seed['c']}
    for i, name in enumerate(PHYSICAL):
        values[name] = math.copysign(1.0, seed[name]) * abs(seed[name]) * ca.exp(xi[i])
    combos = combinations(values)
    expr = ca.vertcat(*[ca.log(ca.fabs(combos[name])) for name in COMBINATIONS])
    jac = ca.Function('d', [xi], [ca.jacobian(expr, xi)])
    return np.asarray(jac(np.zeros(len(PHYSICAL))), dtype=float)


def _describe(vector: FloatArray, names: Sequence[str]) -> str:
    order = np.argsort(-np.abs(vector))
    sign = 1.0 if vector[order[0]] >= 0 else -1.0
    parts = [f'{sign * vector[i]:+.2f} {names[i]}' for i in order if abs(vector[i]) >= 0.1]
    return ' '.join(parts)


def identifiability(result: FitResult, seed: Any, *, threshold: float = 1e-7
                    ) -> dict[str, Any]:
    """Return the SVD of the sensitivity Jacobian for the combinations and the physical set.

    Directions whose singular value is below threshold times the largest are unidentifiable
    (numerically zero); the rest are listed with the relative standard deviation they have.
    """
    j7 = result.jacobian_combinations
    _, sv7, vt7 = np.linalg.svd(j7, full_matrices=False)
    combos = []
    for value, vector in zip(sv7, vt7, strict=True):
        combos.append({'singular_value': float(value),
                       'std_along': float(1.0 / value) if value > 0 else math.inf,
                       'direction': {n: float(v) for n, v in zip(COMBINATIONS, vector,
                                                                  strict=True)},
                       'structurally_identifiable': bool(value > threshold * sv7[0]),
                       'description': _describe(vector, COMBINATIONS)})
    d = _log_physical_jacobian(seed.as_dict())
    j11 = j7 @ d
    # Reduced SVD: the residual count is far above 11, so Vt is the full 11 x 11 basis.
    _, sv_full, vt11 = np.linalg.svd(j11, full_matrices=False)
    rank = int(np.sum(sv_full > threshold * sv_full[0]))
    null = vt11[rank:]
    physical = []
    for i, name in enumerate(PHYSICAL):
        weight = float(np.linalg.norm(null[:, i])) if null.size else 0.0
        physical.append({'name': name, 'individually_identifiable': weight < 1e-6,
                         'null_space_weight': weight})
    scale = np.array([1.0 if n in SCALED else 0.0 for n in COMBINATIONS])
    scale /= np.linalg.norm(scale)
    smallest = vt7[-1]
    return {
        'threshold': threshold,
        'combinations': combos,
        'unidentifiable_combination_directions': [c['description'] for c in combos
                                                  if not c['structurally_identifiable']],
        'scale_direction_alignment': float(abs(smallest @ scale)),
        'physical': {
            'singular_values': [float(v) for v in sv_full],
            'rank': rank,
            'parameters': physical,
            'null_space': [{'description': _describe(v, PHYSICAL),
                            'direction': {n: float(x) for n, x in zip(PHYSICAL, v,
                                                                      strict=True)}}
                           for v in null],
        },
    }


# --- a parameter file from the combinations ---------------------------------------------------


def closest_parameters(seed: Any, fitted: Mapping[str, float]) -> tuple[Any, float, float]:
    """Return the parameter set closest to the seed with the fitted combinations.

    Closest in the sum of squared log changes of the 11 physical parameters; the common scale
    of masses, inertias and c_d is free (it is not identifiable), l1 and the ratios of the
    scaled combinations are matched. Returns (ModelParams, scale, largest relative mismatch).
    """
    import casadi as ca

    base = seed.as_dict()
    xi = ca.SX.sym('xi', len(PHYSICAL))
    zeta = ca.SX.sym('zeta')
    values: dict[str, Any] = {'g': base['g'], 'c': base['c']}
    for i, name in enumerate(PHYSICAL):
        values[name] = math.copysign(1.0, base[name]) * abs(base[name]) * ca.exp(xi[i])
    combos = combinations(values)
    constraints = []
    for name in COMBINATIONS:
        target = math.log(abs(fitted[name])) + (zeta if name in SCALED else 0.0)
        constraints.append(ca.log(ca.fabs(combos[name])) - target)
    nlp = {'x': ca.vertcat(xi, zeta), 'f': ca.sumsqr(xi), 'g': ca.vertcat(*constraints)}
    solver = ca.nlpsol('closest', 'ipopt', nlp, {'ipopt.print_level': 0, 'print_time': False,
                                                  'ipopt.sb': 'yes', 'ipopt.tol': 1e-12})
    solution = solver(x0=np.zeros(len(PHYSICAL) + 1), lbg=0.0, ubg=0.0)
    if not solver.stats()['success']:
        raise IdentificationError('no physical parameter set matches the fitted combinations '
                                  f'({solver.stats()["return_status"]})')
    x = np.asarray(solution['x'], dtype=float).ravel()
    result = dict(base)
    for i, name in enumerate(PHYSICAL):
        result[name] = math.copysign(1.0, base[name]) * abs(base[name]) * math.exp(x[i])
    scale = math.exp(x[-1])
    achieved = combinations(result)
    mismatch = max(abs(achieved[n] / (fitted[n] * (scale if n in SCALED else 1.0)) - 1.0)
                   for n in COMBINATIONS)
    import sbj_model

    try:
        params = sbj_model.params_from_mapping(result, source='the identified parameters')
    except sbj_model.ModelError as err:
        raise IdentificationError(f'the identified parameters are not valid: {err}') from err
    return params, scale, mismatch
