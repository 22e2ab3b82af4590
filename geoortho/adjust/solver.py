"""Levenberg-Marquardt on the reduced camera system (Schur complement), as Ceres's ``DENSE_SCHUR`` /
``SPARSE_SCHUR`` / ``ITERATIVE_SCHUR``.

Each iteration evaluates the whitened, robustified residuals and the block-sparse Jacobians
(:mod:`~geoortho.adjust.evaluation`: one ``(2, p)`` camera block and one ``(2, 3)`` point block per observation, never
a dense Jacobian) and solves

    [U + mu Dc    W       ] [dc]     [gc]
    [W^T          V + mu Dp] [dp] = - [gp]

by eliminating the points (:mod:`~geoortho.adjust.normal`: the reduced camera system, by a dense Cholesky, a sparse
factorization or block-Jacobi conjugate gradients). ``mu = 1 / radius`` with Ceres's trust-region radius update.
Convergence follows Ceres: relative cost change below ``function_tolerance``, gradient max-norm below
``gradient_tolerance``, step norm below ``parameter_tolerance * (|x| + parameter_tolerance)``.

**The first round.** Ceres starts at ``radius = 1e4`` (almost Gauss-Newton). On a block whose starting points are
poor that first step is unbounded along weakly constrained directions (a tie point's depth along nearly parallel rays,
a camera's height against a flat scene) and the solver used to spend its iterations on steps of 1e9 metres whose cost
could not even be evaluated. Two guards, both in :func:`_step`: the starting radius is
``initial_trust_region_radius`` (1e4, Ceres's), but **a step that moves any point by more than
``max_point_step`` times its distance to the nearest of its cameras' previous positions is not tried**: the radius
is cut until it stays within that bound (no cost evaluation, no NaN); and a step whose cost cannot be evaluated
(a point behind a camera, outside a model's domain) is an ordinary rejected step, logged with no cost change
(``n/a``), never ``-inf``.

Robust losses are applied as Ceres's ``Corrector`` does (see :mod:`geoortho.adjust.loss`). For ``huber``,
``cauchy`` and ``soft_l1``, ``rho'' <= 0`` everywhere, so this is exactly iteratively reweighted least squares with
weights ``rho'(s)``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
from threadpoolctl import threadpool_limits

from ..errors import ConfigError
from .evaluation import Evaluator
from .loss import Loss
from .normal import LINEAR_SOLVERS, Normal, choose_linear_solver
from .problem import Problem
from .structure import Structure, indicator, inv3_sym


@dataclass(frozen=True)
class SolverOptions:
    """Options of :func:`solve` (defaults are Ceres's, but for the step bound ``max_point_step``)."""

    max_iterations: int = 50
    function_tolerance: float = 1e-6
    gradient_tolerance: float = 1e-10
    parameter_tolerance: float = 1e-8
    initial_trust_region_radius: float = 1e4
    max_trust_region_radius: float = 1e16
    min_trust_region_radius: float = 1e-32
    min_relative_decrease: float = 1e-3
    #: ``auto`` (dense up to 600 camera parameters, else sparse), ``dense``, ``sparse`` or ``pcg``.
    linear_solver: str = "auto"
    pcg_max_iterations: int = 500
    #: Relative residual norm that ends conjugate gradients (Ceres's eta: an inexact LM step is enough).
    pcg_tolerance: float = 0.1
    #: A step may move a point by at most this fraction of its distance to its nearest camera (None: no bound; needs
    #: a model with ``camera_centres(cameras)``, else it is not applied).
    max_point_step: float | None = 0.5
    #: BLAS threads during the solve (the dense blocks are small; threads mostly wait). None: leave as is.
    blas_threads: int | None = 1
    loss: Loss = field(default_factory=Loss)
    #: Called with each :class:`IterationLog` as it is made, and with a :class:`SolveSummary` at the end of each
    #: solve (progress display).
    callback: Callable | None = None
    #: Shown in the :class:`SolveSummary` (e.g. ``"round 2"``).
    label: str = "solve"

    def __post_init__(self):
        if self.linear_solver not in LINEAR_SOLVERS:
            raise ConfigError(f"unknown linear solver {self.linear_solver!r} ({', '.join(LINEAR_SOLVERS)})",
                              field="linear_solver")
        if self.max_iterations < 0:
            raise ConfigError("max_iterations must be >= 0", field="max_iterations")
        if self.max_point_step is not None and not self.max_point_step > 0:
            raise ConfigError("max_point_step must be positive (or None)", field="max_point_step")


@dataclass(frozen=True)
class IterationLog:
    """One row of the per-iteration log (Ceres's columns). ``cost_change`` is NaN for a step whose cost could not be
    evaluated (printed ``n/a``)."""

    iteration: int
    cost: float
    cost_change: float
    gradient_norm: float
    step_norm: float
    tr_radius: float
    linear_iterations: int
    iteration_time_s: float
    total_time_s: float
    success: bool

    HEADER = "iter      cost      cost_change  |gradient|   |step|    tr_radius  ls_iter  iter_time  total_time"

    def line(self) -> str:
        change = f"{self.cost_change:12.2e}" if np.isfinite(self.cost_change) else f"{'n/a':>12}"
        return (f"{self.iteration:4d} {self.cost:14.6e} {change} {self.gradient_norm:10.2e} "
                f"{self.step_norm:10.2e} {self.tr_radius:10.2e} {self.linear_iterations:6d} "
                f"{self.iteration_time_s:10.2e} {self.total_time_s:10.2e}")


@dataclass(frozen=True)
class SolveSummary:
    """What one solve (one round of :func:`solve_with_rejection`) did, for progress lines."""

    label: str
    iterations: int
    initial_cost: float
    final_cost: float
    termination: str
    time_s: float
    linear_solver: str

    def line(self) -> str:
        return (f"adjustment {self.label}: {self.iterations} iterations ({self.linear_solver}), cost "
                f"{self.initial_cost:.6e} -> {self.final_cost:.6e}, {self.termination}, {self.time_s:.2f} s")


@dataclass
class SolverResult:
    """What :func:`solve` returns.

    Attributes
    ----------
    cameras, points : ndarray
        Adjusted parameters (check points: intersected from the adjusted cameras).
    initial_cost, final_cost : float
        ``0.5 * sum(rho(|r|^2))`` plus the prior terms, as Ceres reports it.
    iterations, successful_iterations : int
        Linear solves made and steps accepted.
    termination : str
        ``function_tolerance``, ``gradient_tolerance``, ``parameter_tolerance``, ``max_iterations`` or
        ``no_convergence`` (the trust region collapsed).
    solve_time_s : float
        Wall time of the solve.
    log : list of IterationLog
    residuals_px : ndarray, shape (nobs, 2)
        Final residuals ``predicted - observed`` of every observation (pixels, unweighted).
    check_point_errors : ndarray, shape (ncheck, 3)
        Intersected minus stated coordinates of the check points (empty when there are none).
    linear_solver : str
        The reduced camera system's solver that was used (``auto`` resolved).
    """

    cameras: np.ndarray
    points: np.ndarray
    initial_cost: float
    final_cost: float
    iterations: int
    successful_iterations: int
    termination: str
    solve_time_s: float
    log: list
    residuals_px: np.ndarray
    check_point_errors: np.ndarray
    rejected: np.ndarray = field(default_factory=lambda: np.zeros(0, np.intp))
    linear_solver: str = "dense"

    @property
    def converged(self) -> bool:
        return self.termination in ("function_tolerance", "gradient_tolerance", "parameter_tolerance")

    def summary(self) -> str:
        return (f"initial cost {self.initial_cost:.6e}, final cost {self.final_cost:.6e}, "
                f"{self.iterations} iterations ({self.successful_iterations} successful), "
                f"termination {self.termination}, solve time {self.solve_time_s:.3f} s")


def _prior_model_change(ev, cams, pts, dc, dp):
    ch = 0.0
    for prior, x, d in ((ev.prior_c, cams, dc), (ev.prior_p, pts, dp)):
        if prior is not None:
            mean, w = prior
            e = np.where(w > 0, x - mean, 0.0)
            ch -= float(np.sum(w * d * (e + 0.5 * d)))
    return ch


# -- the solver -----------------------------------------------------------------------------------------------------

def solve(problem: Problem, options: SolverOptions | None = None) -> SolverResult:
    """Adjust cameras and points by Levenberg-Marquardt on the reduced camera system (see the module docstring).

    Parameters
    ----------
    problem : Problem
        Starting values, observations, weights, fixed blocks, priors and check points.
    options : SolverOptions, optional

    Returns
    -------
    SolverResult
    """
    options = options or SolverOptions()
    if options.blas_threads is None:
        result = _solve(problem, options)
    else:
        with threadpool_limits(limits=options.blas_threads, user_api="blas"):
            result = _solve(problem, options)
    _announce(options, result)
    return result


class _LM:
    """The Levenberg-Marquardt state of one solve: the current point, its linearization and the trust region."""

    def __init__(self, problem: Problem, options: SolverOptions):
        self.t0 = time.perf_counter()
        self.problem, self.options = problem, options
        mask = problem.fit_mask()
        if not mask.any():
            raise ConfigError("no observation enters the fit", field="observed")
        self.ev = ev = Evaluator(problem, options.loss, mask)
        ncam, p = problem.cameras.shape
        self.method = choose_linear_solver(options.linear_solver, ncam * p)
        self.st = Structure(ev.cam_idx, ev.pt_idx, ncam, problem.n_points, pairs=self.method != "pcg")
        self.cams = problem.cameras.copy()
        self.pts = problem.points.copy()
        # Points without fitted observations (check points, unobserved) do not move.
        ev.fixed_p = problem.fixed_points | ~(np.bincount(ev.pt_idx, minlength=problem.n_points) > 0)
        self.radius = options.initial_trust_region_radius
        self.decrease = 2.0
        self.log: list[IterationLog] = []
        self.successes = 0
        self._linearize()
        self.initial_cost = self.cost

    def _linearize(self):
        self.cost, r, Jc, Jp = self.ev.linearize(self.cams, self.pts)
        self.ne = Normal(self.st, self.ev, self.cams, self.pts, r, Jc, Jp)
        self.gnorm = self.ne.gradient_norm()

    def record(self, cost_change, step_norm, its, t_iter, success):
        row = IterationLog(len(self.log), self.cost, cost_change, self.gnorm, step_norm, self.radius, its, t_iter,
                           time.perf_counter() - self.t0, success)
        self.log.append(row)
        if self.options.callback is not None:
            self.options.callback(row)

    def accept(self, new_cams, new_pts, rho, step_norm, its, t_iter):
        """Move to the new point; returns the relative cost change."""
        o = self.options
        self.successes += 1
        self.radius = min(self.radius / max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3), o.max_trust_region_radius)
        self.decrease = 2.0
        old = self.cost
        self.cams, self.pts = new_cams, new_pts
        self._linearize()
        self.record(old - self.cost, step_norm, its, t_iter, True)
        return abs(old - self.cost), old

    def reject(self, change, step_norm, its, t_iter):
        self.radius /= self.decrease
        self.decrease *= 2.0
        self.record(change, step_norm, its, t_iter, False)
        return self.radius < self.options.min_trust_region_radius


def _camera_centres(lm: _LM):
    """The cameras' centres at the start of the solve (point frame), or None when the model cannot say; they move
    little against their distance to the points, so once per solve is enough for the step bound."""
    model = lm.problem.model
    if lm.options.max_point_step is None or not hasattr(model, "camera_centres"):
        return None
    return np.asarray(model.camera_centres(lm.cams), dtype=np.float64)


def _point_step_limit(lm: _LM, centres):
    """Largest allowed move of each point (metres of the point frame): ``max_point_step`` times its distance to the
    nearest of its cameras; None without camera centres."""
    if centres is None:
        return None
    st = lm.st
    dist = np.linalg.norm(lm.pts[st.pt_idx] - centres[st.cam_idx], axis=1)
    near = np.full(lm.pts.shape[0], np.inf)
    np.minimum.at(near, st.pt_idx, np.where(np.isfinite(dist), dist, np.inf))
    return lm.options.max_point_step * near


def _step(lm: _LM, limit):
    """The LM step at the current radius, cut (radius halved, no cost evaluated) until no point moves more than
    ``limit`` allows; ``(step or None, cuts)``."""
    for cut in range(60):
        step = lm.ne.solve(1.0 / lm.radius, lm.method, lm.options)
        if step is None or limit is None:
            return step, cut
        moved = np.linalg.norm(step[1], axis=1)
        if np.all(moved <= limit):
            return step, cut
        lm.radius = max(lm.radius * 0.25, lm.options.min_trust_region_radius)
    return None, cut


def _iterate(lm: _LM) -> str:
    """Levenberg-Marquardt iterations until a convergence test or the iteration limit; the termination reason."""
    o = lm.options
    centres = _camera_centres(lm)
    limit = _point_step_limit(lm, centres)
    it = 0
    while it < o.max_iterations:
        ti = time.perf_counter()
        it += 1
        step, _ = _step(lm, limit)
        if step is None:
            if lm.reject(float("nan"), 0.0, 0, time.perf_counter() - ti):
                return "no_convergence"
            continue
        dc, dp, its = step
        step_norm = float(np.sqrt(np.sum(dc * dc) + np.sum(dp * dp)))
        xnorm = float(np.sqrt(np.sum(lm.cams * lm.cams) + np.sum(lm.pts * lm.pts)))
        if step_norm <= o.parameter_tolerance * (xnorm + o.parameter_tolerance):
            lm.record(0.0, step_norm, its, time.perf_counter() - ti, False)
            return "parameter_tolerance"
        model_change = lm.ne.model_cost_change(dc, dp) + _prior_model_change(lm.ev, lm.cams, lm.pts, dc, dp)
        new_cams, new_pts = lm.cams + dc, lm.pts + dp
        new_cost = lm.ev.cost(new_cams, new_pts)
        change = lm.cost - new_cost if np.isfinite(new_cost) else float("nan")
        rho = change / model_change if model_change > 0 and np.isfinite(change) else -np.inf
        if rho > o.min_relative_decrease:
            change, old = lm.accept(new_cams, new_pts, rho, step_norm, its, time.perf_counter() - ti)
            limit = _point_step_limit(lm, centres)
            if change <= o.function_tolerance * old:
                return "function_tolerance"
            if lm.gnorm <= o.gradient_tolerance:
                return "gradient_tolerance"
        elif lm.reject(change, step_norm, its, time.perf_counter() - ti):
            return "no_convergence"
    return "max_iterations"


def _solve(problem: Problem, options: SolverOptions) -> SolverResult:
    lm = _LM(problem, options)
    lm.record(0.0, 0.0, 0, time.perf_counter() - lm.t0, True)
    if not np.isfinite(lm.cost):
        termination = "no_convergence"
    elif lm.gnorm <= options.gradient_tolerance:
        termination = "gradient_tolerance"
    else:
        termination = _iterate(lm)
    cams, pts = lm.cams, lm.pts
    check_err = np.zeros((0, 3))
    if problem.check_points.any():
        pts, check_err = _intersect_check_points(problem, cams, pts)
    residuals = problem.model.project(cams, pts, problem.cam_idx, problem.pt_idx) - problem.observed
    iterations = len(lm.log) - 1
    result = SolverResult(cameras=cams, points=pts, initial_cost=lm.initial_cost, final_cost=lm.cost,
                          iterations=iterations, successful_iterations=lm.successes, termination=termination,
                          solve_time_s=time.perf_counter() - lm.t0, log=lm.log, residuals_px=residuals,
                          check_point_errors=check_err, linear_solver=lm.method)
    return result


def _announce(options: SolverOptions, result: SolverResult):
    if options.callback is not None:
        options.callback(SolveSummary(options.label, result.iterations, result.initial_cost, result.final_cost,
                                      result.termination, result.solve_time_s, result.linear_solver))


def _intersect_check_points(problem: Problem, cams, pts, iterations: int = 20):
    """Intersect check points from fixed cameras (Gauss-Newton per point, vectorized, from ``problem.check_start``
    where given, else from the stated coordinates); return (points, errors). The error is NaN for a point seen in
    fewer than two images or whose intersection does not converge (rays that do not meet: marks of different
    features)."""
    pts = pts.copy()
    check = problem.check_points
    if problem.check_start is not None:
        start = check & np.isfinite(problem.check_start).all(axis=1)
        pts[start] = problem.check_start[start]
    m = problem.active & check[problem.pt_idx]
    truth = problem.points[check]
    if not m.any():
        return pts, np.full(truth.shape, np.nan)
    ci, pi = problem.cam_idx[m], problem.pt_idx[m]
    obs = problem.observed[m]
    w = np.ones((m.sum(), 2)) if problem.sigma_px is None else 1.0 / problem.sigma_px[m]
    psum = indicator(pi, problem.n_points)
    # A check point needs two rays to be intersected; with fewer (e.g. after outlier rejection) its error is NaN.
    rays = np.bincount(pi, minlength=problem.n_points)
    solvable = check & (rays >= 2)
    for _ in range(iterations):
        pred, _, Jp = problem.model.project(cams, pts, ci, pi, jacobians=True)
        r = (pred - obs) * w
        Jp = Jp * w[:, :, None]
        V = (psum @ (Jp.transpose(0, 2, 1) @ Jp).reshape(-1, 9)).reshape(-1, 3, 3)
        g = psum @ np.einsum("nkp,nk->np", Jp, r)
        V[~solvable] = np.eye(3)
        V += 1e-12 * np.eye(3) * np.trace(V, axis1=1, axis2=2)[:, None, None]
        dp = -np.einsum("nij,nj->ni", inv3_sym(V), g)
        dp[~solvable] = 0.0
        pts += dp
        if not solvable.any() or np.max(np.abs(dp)) <= 1e-12 * (1 + np.max(np.abs(pts[solvable]))):
            break
    else:  # a point still moving after every iteration has no intersection (rays that do not meet): not measured
        solvable &= ~(np.abs(dp).max(axis=1) > 1e-6 * (1 + np.abs(pts).max(axis=1)))
    err = pts[check] - truth
    err[~solvable[check]] = np.nan
    return pts, err


def solve_with_rejection(problem: Problem, options: SolverOptions | None = None, *, threshold: float = 3.0,
                         max_rounds: int = 3) -> SolverResult:
    """Solve, then turn off observations whose whitened residual norm exceeds ``threshold`` and solve again.

    Parameters
    ----------
    threshold : float
        Rejection threshold on ``|r| / sigma`` (pixels when no sigma is given).
    max_rounds : int
        At most this many reject-and-resolve rounds (stops earlier when nothing more is rejected).

    Returns
    -------
    SolverResult
        The last solve's result, with ``rejected`` listing the indices of the turned-off observations (those turned
        off before the call included), the first solve's initial cost, and iterations, time and log of all rounds.
        The final cost is over the kept observations.
    """
    if not threshold > 0:
        raise ConfigError(f"rejection threshold must be positive, got {threshold}", field="threshold")
    base = options or SolverOptions()
    result = first = solve(problem, replace(base, label=f"{base.label}, round 1"))
    iterations, successes, seconds, log = result.iterations, result.successful_iterations, result.solve_time_s, \
        list(result.log)
    active = problem.active.copy()
    rounds = []
    for _ in range(max_rounds):
        r = result.residuals_px if problem.sigma_px is None else result.residuals_px / problem.sigma_px
        norm = np.sqrt(np.einsum("ij,ij->i", r, r))
        bad = active & (norm > threshold)
        if not bad.any():
            break
        active &= ~bad
        problem = problem.replace(cameras=result.cameras, points=_restore_checks(problem, result.points),
                                  active=active)
        label = f"{base.label}, round {len(rounds) + 2} ({int((~active).sum())} observations rejected)"
        rounds.append(label)
        result = solve(problem, replace(base, label=label))
        iterations += result.iterations
        successes += result.successful_iterations
        seconds += result.solve_time_s
        log += result.log
    result.initial_cost = first.initial_cost
    result.iterations, result.successful_iterations, result.solve_time_s, result.log = \
        iterations, successes, seconds, log
    result.rejected = np.flatnonzero(~active)
    return result


def _restore_checks(problem, points):
    pts = points.copy()
    pts[problem.check_points] = problem.points[problem.check_points]
    return pts
