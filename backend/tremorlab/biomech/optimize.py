"""Per-TMD stiffness and damping that minimise the peak wrist response over the tremor band.

At a given total mass and placement, the design variables are each absorber's tuned frequency
``f_i = sqrt(k_i / m_i) / 2π`` and damping ratio ``ζ_i = c_i / (2 sqrt(k_i m_i))``, searched in
log space (and, with ``mass_split="optimize"``, the share of the total mass each one gets). The
objective is the H∞ norm over the band, ``max_f |Θ_wrist(f)| w(f)``, read on the excitation's
grid with a parabola through the three samples around the maximum.

A global search (scipy's ``differential_evolution``, seeded, its whole population evaluated in
one vectorised call through :class:`~tremorlab.biomech.tmd.ReducedHost`) is followed by a local
Nelder-Mead polish from the best point. Both are deterministic for a given ``seed``. The initial
population mixes a Latin hypercube with designs whose frequencies are spread evenly over the
band at a few damping levels, the shape good multiple-TMD designs take.

The peaks reported are then recomputed on the exactly coupled model
(:func:`~tremorlab.biomech.tmd.couple`) and refined between grid points
(:func:`peak_response`).
"""

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal, cast

import numpy as np

from tremorlab.biomech.excitation import Excitation
from tremorlab.biomech.linear import Attachment, FloatArray, LinearModel
from tremorlab.biomech.tmd import TMD, ReducedHost, couple
from tremorlab.errors import AnalysisError

__all__ = [
    "MassSplit",
    "OptimizationResult",
    "SearchSettings",
    "optimize_tmds",
    "peak_response",
]

MassSplit = Literal["equal", "optimize"]
_MIN_SHARE = 0.1  # with an optimised split, each absorber keeps at least this raw weight


@dataclass(frozen=True, slots=True)
class SearchSettings:
    """How hard the optimiser searches (defaults: a few tenths of a second for 3-5 TMDs).

    Attributes
    ----------
    popsize : int, DE population per design variable
    maxiter : int, DE generations at most
    tol : float, DE relative convergence tolerance
    polish_maxiter : int, Nelder-Mead iterations per design variable
    frequency_bounds : (lo, hi) as multiples of the band's edges (tuned frequencies searched in
        ``[lo f1, hi f2]``)
    damping_ratio_bounds : (lo, hi) absorber damping ratios searched
    """

    popsize: int = 12
    maxiter: int = 200
    tol: float = 1e-7
    polish_maxiter: int = 200
    frequency_bounds: tuple[float, float] = (0.6, 1.5)
    damping_ratio_bounds: tuple[float, float] = (0.01, 1.0)


@dataclass(frozen=True)
class OptimizationResult:
    """The optimised absorbers and what they do.

    Attributes
    ----------
    tmds : tuple of TMD
    peak_before, peak_after : float, max over the band of ``|Θ_wrist| w`` (rad per unit of w)
    reduction_pct : float, ``100 (1 − after / before)``
    n_evaluations : int, designs evaluated (DE + polish)
    """

    tmds: tuple[TMD, ...]
    peak_before: float
    peak_after: float
    reduction_pct: float
    n_evaluations: int


def peak_response(
    model: LinearModel,
    excitation: Excitation,
    tmds: Sequence[TMD] = (),
    *,
    refine: bool = True,
) -> float:
    """``max_f |Θ_out(f)| w(f)`` over the band on the exactly coupled model.

    With ``refine``, every local maximum of the grid is refined by a bounded scalar search
    between its neighbours (``w`` interpolated linearly), so the value does not depend on the
    grid spacing.
    """
    coupled = couple(model, tmds) if tmds else model
    f, w = excitation.frequency_hz, excitation.weight
    vals = np.abs(coupled.transfer(f)) * w
    best = float(vals.max())
    if not refine or f.size < 3:
        return best
    inner = np.flatnonzero((vals[1:-1] >= vals[:-2]) & (vals[1:-1] >= vals[2:])) + 1
    from scipy import optimize  # here: the server imports this package

    for i in inner:
        if vals[i] < 0.98 * best:
            continue

        def neg(x: float) -> float:
            return -float(np.abs(coupled.transfer([x])[0]) * np.interp(x, f, w))

        res = optimize.minimize_scalar(
            neg, bounds=(f[i - 1], f[i + 1]), method="bounded", options={"xatol": 1e-10}
        )
        best = max(best, -float(res.fun))
    return best


def _grid_peak(vals: FloatArray) -> FloatArray:
    """Max along the last axis, refined by a parabola through the maximum and its neighbours."""
    v = np.atleast_2d(vals)
    n = v.shape[-1]
    rows = np.arange(v.shape[0])
    i = np.argmax(v, axis=-1)
    top = v[rows, i]
    left = v[rows, np.maximum(i - 1, 0)]
    right = v[rows, np.minimum(i + 1, n - 1)]
    curv = left - 2.0 * top + right
    ok = (i > 0) & (i < n - 1) & (curv < 0)
    # vertex height of the parabola through (−1, left), (0, top), (1, right)
    lift = np.where(ok, (left - right) ** 2 / (-8.0 * np.where(ok, curv, -1.0)), 0.0)
    out = np.asarray(top + lift, dtype=np.float64)
    return out if np.ndim(vals) > 1 else out[0]


class _Objective:
    """Decodes design vectors and evaluates the band peak for a population at once."""

    def __init__(
        self,
        host: ReducedHost,
        weight: FloatArray,
        n: int,
        total_mass_kg: float,
        mass_split: MassSplit,
        scale: float,
    ) -> None:
        self.host, self.weight, self.n = host, weight, n
        self.total_mass_kg, self.mass_split = total_mass_kg, mass_split
        self.scale = scale
        self.n_evaluations = 0

    def decode(self, x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(P, dim) design vectors -> masses, stiffnesses, dampings (P, N)."""
        n = self.n
        freq = np.exp(x[:, :n])
        zeta = np.exp(x[:, n : 2 * n])
        if self.mass_split == "optimize":
            raw = x[:, 2 * n : 3 * n]
            mass = self.total_mass_kg * raw / raw.sum(axis=1, keepdims=True)
        else:
            mass = np.full_like(freq, self.total_mass_kg / n)
        w = 2 * np.pi * freq
        return mass, mass * w**2, 2 * zeta * mass * w

    def __call__(self, xt: FloatArray) -> FloatArray:
        x = np.atleast_2d(np.asarray(xt, dtype=np.float64).T)  # DE passes (dim, P)
        self.n_evaluations += x.shape[0]
        m, k, c = self.decode(x)
        vals = np.abs(self.host.output(m, k, c)) * self.weight[None]
        return _grid_peak(vals) / self.scale

    def scalar(self, x: FloatArray) -> float:
        return float(self(np.asarray(x, dtype=np.float64)[:, None])[0])


def _initial_population(
    rng: np.random.Generator,
    size: int,
    lows: FloatArray,
    highs: FloatArray,
    n: int,
    band_log: tuple[float, float],
    mass_split: MassSplit,
) -> FloatArray:
    """Latin hypercube plus frequency spreads over the band at a few damping levels."""
    from scipy.stats import qmc  # here: the server imports this package

    dim = lows.size
    lhs = qmc.LatinHypercube(d=dim, seed=rng).random(size)
    pop = lows + lhs * (highs - lows)
    seeds = []
    for spread in (0.0, 0.5, 1.0, 1.4):
        centre = 0.5 * (band_log[0] + band_log[1])
        half = 0.5 * (band_log[1] - band_log[0]) * spread
        freqs = np.linspace(centre - half, centre + half, n) if n > 1 else np.array([centre])
        for zeta in (0.03, 0.08, 0.2, 0.5):
            row = np.concatenate([freqs, np.full(n, math.log(zeta))])
            if mass_split == "optimize":
                row = np.concatenate([row, np.full(n, 1.0)])
            seeds.append(np.clip(row, lows, highs))
    k = min(len(seeds), size // 2)
    pop[:k] = np.array(seeds[:k])
    return pop


def optimize_tmds(
    model: LinearModel,
    attachments: Sequence[Attachment],
    excitation: Excitation,
    *,
    total_mass_kg: float,
    mass_split: MassSplit = "equal",
    seed: int = 0,
    settings: SearchSettings | None = None,
) -> OptimizationResult:
    """Optimise ``len(attachments)`` TMDs of total mass ``total_mass_kg`` (kg) on ``model``.

    Parameters
    ----------
    model : LinearModel, the arm (its input DOF is driven, its output DOF minimised)
    attachments : one per TMD (several may be the same point)
    excitation : band, grid and torque weights
    total_mass_kg : float, kg
    mass_split : "equal" (each gets total / N) or "optimize" (shares are design variables)
    seed : int, for the global search
    settings : SearchSettings
    """
    n = len(attachments)
    if n < 1:
        raise AnalysisError("expected at least one TMD, found none")
    if not (math.isfinite(total_mass_kg) and total_mass_kg > 0):
        raise AnalysisError(f"expected a total TMD mass > 0 kg, found {total_mass_kg!r}")
    if mass_split not in ("equal", "optimize"):
        raise AnalysisError(f"expected mass_split 'equal' or 'optimize', found {mass_split!r}")
    s = settings or SearchSettings()
    f = excitation.frequency_hz
    fixed = mass_split == "equal"
    host = ReducedHost(
        model,
        attachments,
        f,
        carried_masses_kg=[total_mass_kg / n] * n if fixed else None,
        total_mass_kg=total_mass_kg,
    )
    with np.errstate(invalid="ignore"):
        before_grid = float(_grid_peak(np.abs(model.transfer(f)) * excitation.weight))
    if not before_grid > 0:
        raise AnalysisError("expected a wrist response in the band, found none")
    scale = before_grid if math.isfinite(before_grid) else 1.0  # undamped host: unnormalised
    symmetric = fixed and len({(a.normal_m_per_rad, a.carried_m_per_rad) for a in attachments}) == 1
    obj = _Objective(host, excitation.weight, n, total_mass_kg, mass_split, scale)

    f_lo, f_hi = s.frequency_bounds[0] * f[0], s.frequency_bounds[1] * f[-1]
    z_lo, z_hi = s.damping_ratio_bounds
    lows = np.array(
        [math.log(f_lo)] * n + [math.log(z_lo)] * n + ([_MIN_SHARE] * n if not fixed else [])
    )
    highs = np.array([math.log(f_hi)] * n + [math.log(z_hi)] * n + ([1.0] * n if not fixed else []))
    dim = lows.size
    rng = np.random.default_rng(seed)
    init = _initial_population(
        rng, s.popsize * dim, lows, highs, n, (math.log(f[0]), math.log(f[-1])), mass_split
    )
    # With vectorized=True DE passes (dim, P) and expects (P,): the stubs know only scalars.
    fun = cast(Callable[[FloatArray], float], obj)
    from scipy import optimize  # here: the server imports this package

    de = optimize.differential_evolution(
        fun,
        bounds=optimize.Bounds(lows, highs),
        init=init,
        maxiter=s.maxiter,
        tol=s.tol,
        atol=0.0,
        seed=rng,
        polish=False,
        vectorized=True,
        updating="deferred",
        mutation=(0.5, 1.0),
        recombination=0.9,
    )
    x_best = np.asarray(de.x, dtype=np.float64)
    if s.polish_maxiter > 0:

        def clipped(x: FloatArray) -> float:
            return obj.scalar(np.clip(x, lows, highs))

        pol = optimize.minimize(
            clipped,
            x_best.tolist(),
            method="Nelder-Mead",
            options={
                "maxiter": s.polish_maxiter * dim,
                "xatol": 1e-7,
                "fatol": 1e-10,
                "adaptive": dim > 4,
            },
        )
        x_pol = np.clip(np.asarray(pol.x, dtype=np.float64), lows, highs)
        if obj.scalar(x_pol) <= obj.scalar(x_best):
            x_best = x_pol
    m, k, c = obj.decode(x_best[None])
    order = np.argsort(k[0] / m[0]) if symmetric else np.arange(n)
    tmds = tuple(TMD(float(m[0, i]), float(k[0, i]), float(c[0, i]), attachments[i]) for i in order)
    with np.errstate(invalid="ignore"):
        before = peak_response(model, excitation, refine=math.isfinite(before_grid))
    after = peak_response(model, excitation, tmds)
    return OptimizationResult(
        tmds=tmds,
        peak_before=before,
        peak_after=after,
        reduction_pct=100.0 * (1.0 - after / before) if math.isfinite(before) else 100.0,
        n_evaluations=obj.n_evaluations,
    )
