"""The optimiser against closed forms: Den Hartog and the exact H∞ optimum, multiple TMDs.

Convention (SCIENCE.md): undamped primary of mass M, absorber mass μM, tuning ratio
f = ω_a / ω_p, and the absorber's own damping ratio ζ = c / (2 μ M ω_a); harmonic force,
displacement response normalised by the static deflection, peak over all frequencies.
"""

import itertools
import math

import numpy as np
import pytest

from tests.biomech.conftest import PRIMARY_HZ, PRIMARY_K
from tremorlab.biomech.anthropometry import PAPER_ARM
from tremorlab.biomech.arm3 import Arm3
from tremorlab.biomech.excitation import flat_band
from tremorlab.biomech.linear import Attachment, LinearModel
from tremorlab.biomech.optimize import (
    OptimizationResult,
    SearchSettings,
    _grid_peak,
    optimize_tmds,
)

# A lighter search than the default keeps the tests fast; the closed forms still hold.
FAST = SearchSettings(popsize=10, maxiter=150, polish_maxiter=100)
ALL_FREQUENCIES = flat_band((0.6, 1.5), resolution_hz=0.001)  # the primary is at 1 Hz

# SCIENCE.md table: μ -> exact H∞ peak (Nishihara & Asami 2002).
EXACT_PEAK = {0.01: 14.17964, 0.02: 10.05296, 0.05: 6.40792, 0.10: 4.58917}
# SCIENCE.md, μ = 0.02 split equally over N absorbers (computed, a check): N -> peak.
MULTI_PEAK = {1: 10.053, 2: 8.904, 3: 8.445, 4: 8.190, 5: 8.026}


def exact_hinf(mu: float) -> tuple[float, float]:
    """Nishihara & Asami's exact optimum: tuning ratio f and the absorber's damping ratio ζ."""
    f = (2 / (1 + mu)) * math.sqrt(
        2
        * (16 + 23 * mu + 9 * mu**2 + 2 * (2 + mu) * math.sqrt(4 + 3 * mu))
        / (3 * (64 + 80 * mu + 27 * mu**2))
    )
    zeta = 0.25 * math.sqrt((8 + 9 * mu - 4 * math.sqrt(4 + 3 * mu)) / (1 + mu))
    return f, zeta


def _run(
    sdof: LinearModel, on_primary: Attachment, n: int, mu: float, **kw: object
) -> OptimizationResult:
    return optimize_tmds(
        sdof, [on_primary] * n, ALL_FREQUENCIES, total_mass_kg=mu, settings=FAST, **kw
    )  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def single(sdof: LinearModel, on_primary: Attachment) -> dict[float, OptimizationResult]:
    return {mu: _run(sdof, on_primary, 1, mu) for mu in EXACT_PEAK}


@pytest.fixture(scope="module")
def multi(sdof: LinearModel, on_primary: Attachment) -> dict[int, OptimizationResult]:
    return {n: _run(sdof, on_primary, n, 0.02) for n in MULTI_PEAK}


def test_exact_formulas_match_the_table() -> None:
    assert exact_hinf(0.02) == pytest.approx((0.980391, 0.085829), abs=2e-6)
    assert exact_hinf(0.10) == pytest.approx((0.909058, 0.185470), abs=2e-6)


@pytest.mark.parametrize("mu", list(EXACT_PEAK))
def test_one_tmd_reaches_the_exact_hinf_optimum(
    single: dict[float, OptimizationResult], mu: float
) -> None:
    res = single[mu]
    (tmd,) = res.tmds
    f_exact, zeta_exact = exact_hinf(mu)
    den_hartog_f = 1 / (1 + mu)
    assert tmd.frequency_hz / PRIMARY_HZ == pytest.approx(f_exact, rel=0.01)
    assert tmd.frequency_hz / PRIMARY_HZ == pytest.approx(den_hartog_f, rel=0.01)
    assert tmd.damping_ratio == pytest.approx(zeta_exact, rel=0.10)
    assert tmd.damping_ratio == pytest.approx(math.sqrt(3 * mu / (8 * (1 + mu))), rel=0.10)
    assert res.peak_after * PRIMARY_K == pytest.approx(EXACT_PEAK[mu], rel=1e-3)
    # nothing beats the exact optimum (beyond the refinement's accuracy)
    assert res.peak_after * PRIMARY_K >= EXACT_PEAK[mu] * (1 - 1e-5)


def test_more_mass_is_never_worse(single: dict[float, OptimizationResult]) -> None:
    peaks = [single[mu].peak_after for mu in sorted(single)]
    assert all(b < a for a, b in itertools.pairwise(peaks))


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_multiple_tmds_reach_the_computed_peaks(
    multi: dict[int, OptimizationResult], n: int
) -> None:
    assert multi[n].peak_after * PRIMARY_K == pytest.approx(MULTI_PEAK[n], rel=0.01)


def test_more_tmds_at_the_same_mass_are_never_worse(multi: dict[int, OptimizationResult]) -> None:
    peaks = [multi[n].peak_after for n in sorted(multi)]
    assert all(b <= a * (1 + 1e-6) for a, b in itertools.pairwise(peaks))
    # N = 3 spreads its frequencies (0.926, 0.983, 1.047 of the primary in SCIENCE.md)
    freqs = [t.frequency_hz for t in multi[3].tmds]
    assert freqs == pytest.approx([0.926, 0.983, 1.047], abs=0.01)


def test_the_search_is_deterministic(sdof: LinearModel, on_primary: Attachment) -> None:
    a = _run(sdof, on_primary, 2, 0.02, seed=3)
    b = _run(sdof, on_primary, 2, 0.02, seed=3)
    assert a.tmds == b.tmds


def test_an_optimised_mass_split_is_never_worse(
    multi: dict[int, OptimizationResult], sdof: LinearModel, on_primary: Attachment
) -> None:
    res = _run(sdof, on_primary, 2, 0.02, mass_split="optimize")
    assert sum(t.mass_kg for t in res.tmds) == pytest.approx(0.02)
    assert res.peak_after <= multi[2].peak_after * (1 + 1e-3)


def test_on_the_arm_more_mass_and_more_tmds_help() -> None:
    arm = Arm3()
    lin = arm.linearize()
    band = flat_band((6.2, 7.0))
    fore = arm.attachment((0, 0, 0), "forearm", 0.75 * PAPER_ARM.forearm.length_m)
    total = PAPER_ARM.total_mass_kg
    by_mass = [
        optimize_tmds(lin, [fore] * 3, band, total_mass_kg=mu * total, settings=FAST).reduction_pct
        for mu in (0.02, 0.03, 0.04)
    ]
    assert by_mass[0] < by_mass[1] < by_mass[2]
    by_n = [
        optimize_tmds(
            lin, [fore] * n, band, total_mass_kg=0.02 * total, settings=FAST
        ).reduction_pct
        for n in (1, 3)
    ]
    assert by_n[1] >= by_n[0] - 1e-4


def test_bad_requests_are_refused(sdof: LinearModel, on_primary: Attachment) -> None:
    from tremorlab.errors import AnalysisError

    with pytest.raises(AnalysisError, match="at least one TMD"):
        optimize_tmds(sdof, [], ALL_FREQUENCIES, total_mass_kg=0.02)
    with pytest.raises(AnalysisError, match="total TMD mass"):
        optimize_tmds(sdof, [on_primary], ALL_FREQUENCIES, total_mass_kg=-1.0)


def test_the_grid_peak_is_the_vertex_of_the_parabola_through_the_top_three_samples() -> None:
    # the objective reads the band's maximum "with a parabola through the three samples around
    # the maximum": exact on a parabola, here 2 - (x - 0.3)² sampled at x = -2..2 (vertex 2)
    x = np.arange(-2.0, 3.0)
    rows = np.array([2.0 - (x - 0.3) ** 2, 5.0 - 3.0 * (x + 0.45) ** 2])
    assert _grid_peak(rows) == pytest.approx([2.0, 5.0], rel=1e-12)
    assert _grid_peak(rows[0]) == pytest.approx(2.0, rel=1e-12)
    # a maximum on the grid's edge has no parabola: the sample itself
    assert _grid_peak(np.array([3.0, 2.0, 1.0])) == 3.0


def test_the_damping_ratio_bounds_are_the_absorbers_own_damping_ratios(
    sdof: LinearModel, on_primary: Attachment
) -> None:
    # SearchSettings.damping_ratio_bounds are "absorber damping ratios searched", Den Hartog's
    # c / (2 sqrt(k m)): below the optimum's 0.0858 (μ = 0.02) the peak falls as the damping
    # rises, so a search capped at 0.05 ends on the cap, in that convention
    capped = SearchSettings(
        popsize=10, maxiter=150, polish_maxiter=100, damping_ratio_bounds=(0.01, 0.05)
    )
    res = optimize_tmds(sdof, [on_primary], ALL_FREQUENCIES, total_mass_kg=0.02, settings=capped)
    (tmd,) = res.tmds
    assert tmd.damping_ratio == pytest.approx(0.05, rel=1e-6)
    assert res.peak_after * PRIMARY_K > EXACT_PEAK[0.02]  # worse than the free optimum
