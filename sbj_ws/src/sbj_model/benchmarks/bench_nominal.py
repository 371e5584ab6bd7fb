"""Benchmark the nominal solve (22): sbj_model's compiled nlpsol against a plain CasADi Opti.

Run: python sbj_ws/src/sbj_model/benchmarks/bench_nominal.py [--repeats 20] [--intervals 60]

Both formulations use the same model Function, the same RK4 step, the same initial guess, the
same bounds and tolerances; the Opti one is what one would write first (MX variables declared
stage by stage, constraints with subject_to, opti.solve() per call). Times are the wall time of
one solve call, median over the repeats: "cold" starts from the default initial guess, "warm"
re-solves the same problem from the previous primal-dual solution; "build" is the first
construction and solve; "hessian" is the time one cold solve spends evaluating the Hessian of
the Lagrangian (the solver's own statistics).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
import math
import statistics
import sys
import time
from typing import Any

import casadi as ca
import numpy as np
import sbj_model as sm
from sbj_model import ocp


def _median_ms(run: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    times = []
    result = None
    for _ in range(repeats):
        started = time.perf_counter()
        result = run()
        times.append(time.perf_counter() - started)
    return 1e3 * statistics.median(times), result


class OptiNominal:
    """The same transition problem (22) written with ca.Opti, for comparison only."""

    def __init__(self, params: sm.ModelParams, problem: sm.TransitionProblem, solver: str,
                 *, warm: bool) -> None:
        n = problem.n_intervals
        dt = problem.duration / n
        step = sm.integrator_step(params, dt, problem.substeps)
        opti = ca.Opti()
        # Stage-wise declaration and constraint order, which fatrop's structure detection needs.
        xs = [opti.variable(sm.STATE_SIZE)]
        us = []
        for _ in range(n):
            us.append(opti.variable())
            xs.append(opti.variable(sm.STATE_SIZE))
        self.start = opti.parameter(sm.STATE_SIZE)
        for k in range(n):
            opti.subject_to(xs[k + 1] == step(xs[k], us[k]))
            if k == 0:
                opti.subject_to(xs[0] == self.start)
            opti.subject_to(opti.bounded(-params.u_max, us[k], params.u_max))
            opti.subject_to(opti.bounded(params.z_p_min, xs[k][2], params.z_p_max))
        opti.subject_to(opti.bounded(params.z_p_min, xs[n][2], params.z_p_max))
        opti.subject_to(xs[n] == problem.target_state)
        opti.minimize(dt * ca.sumsqr(ca.vertcat(*us)))
        options = ocp._solver_options(solver, 0, warm=warm)
        if solver == 'fatrop':
            options.pop('equality')  # Opti tags equality rows itself
        opti.solver(solver, options)
        self.opti, self.xs, self.us = opti, xs, us

    def set_guess(self, w: np.ndarray) -> None:
        """Set the primal initial guess from a stage-wise vector x0, u0, x1, ..."""
        stage = sm.STATE_SIZE + 1
        for k, x in enumerate(self.xs):
            self.opti.set_initial(x, w[k * stage:k * stage + sm.STATE_SIZE])
        for k, u in enumerate(self.us):
            self.opti.set_initial(u, w[k * stage + sm.STATE_SIZE])

    def solve(self, start: np.ndarray) -> Any:
        """Solve from start; return the OptiSol."""
        self.opti.set_value(self.start, start)
        return self.opti.solve()


def main(argv: Sequence[str] | None = None) -> int:
    """Time the solves and print a table; return the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeats', type=int, default=20)
    parser.add_argument('--intervals', type=int, default=sm.DEFAULT_INTERVALS)
    parser.add_argument('--amplitude-deg', type=float, default=20.0)
    args = parser.parse_args(argv)
    params = sm.load_params()
    amplitude = math.radians(args.amplitude_deg)
    print(f'nominal solve (22) at {args.amplitude_deg:g} deg, N = {args.intervals}, RK4 '
          f'substeps = {sm.DEFAULT_SUBSTEPS}, median of {args.repeats} solves [ms]')
    print(f'{"formulation":<22}{"solver":<8}{"build":>9}{"cold":>9}{"warm":>9}'
          f'{"it cold":>9}{"it warm":>9}{"cost":>14}{"hessian":>9}')
    for solver in ('ipopt', 'fatrop'):
        started = time.perf_counter()
        problem = sm.transition_problem(params, amplitude, n_intervals=args.intervals,
                                        solver=solver)  # type: ignore[arg-type]
        start = problem.constants.state_after_left_strike
        first = problem.solve(start)
        problem.solve(start, warm_start=first.warm_start)  # builds the warm instance
        build_ms = 1e3 * (time.perf_counter() - started)
        cold_ms, cold = _median_ms(lambda: problem.solve(start), args.repeats)  # noqa: B023
        warm_ms, warm = _median_ms(
            lambda: problem.solve(start, warm_start=first.warm_start),  # noqa: B023
            args.repeats)
        problem.solve(start)
        stats = problem._nlp.solver(warm=False).stats()
        hessian_ms = 1e3 * stats['t_wall_nlp_hess_l']
        print(f'{"sbj_model nlpsol (SX)":<22}{solver:<8}{build_ms:>9.0f}{cold_ms:>9.1f}'
              f'{warm_ms:>9.1f}{cold.iterations:>9d}{warm.iterations:>9d}{cold.cost:>14.8f}'
              f'{hessian_ms:>9.1f}')

        guess = problem.initial_guess(start)
        started = time.perf_counter()
        opti_cold = OptiNominal(params, problem, solver, warm=False)
        opti_cold.set_guess(guess)
        opti_cold.solve(start)
        opti_warm = OptiNominal(params, problem, solver, warm=True)
        opti_warm.set_guess(guess)
        reference = opti_warm.solve(start)
        build_ms = 1e3 * (time.perf_counter() - started)
        lam_g = reference.value(opti_warm.opti.lam_g)

        def run_cold() -> Any:
            opti_cold.set_guess(guess)  # noqa: B023
            return opti_cold.solve(start)  # noqa: B023

        def run_warm() -> Any:
            opti_warm.opti.set_initial(reference.value_variables())  # noqa: B023
            opti_warm.opti.set_initial(opti_warm.opti.lam_g, lam_g)  # noqa: B023
            return opti_warm.solve(start)  # noqa: B023

        cold_ms, opti_sol = _median_ms(run_cold, args.repeats)
        iterations_cold = opti_sol.stats()['iter_count']
        warm_ms, opti_sol_warm = _median_ms(run_warm, args.repeats)
        iterations_warm = opti_sol_warm.stats()['iter_count']
        cost = float(opti_sol.value(opti_cold.opti.f))
        stats = opti_sol.stats()
        hessian_ms = 1e3 * stats['t_wall_nlp_hess_l']
        print(f'{"plain ca.Opti (MX)":<22}{solver:<8}{build_ms:>9.0f}{cold_ms:>9.1f}'
              f'{warm_ms:>9.1f}{iterations_cold:>9d}{iterations_warm:>9d}{cost:>14.8f}'
              f'{hessian_ms:>9.1f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
