"""TMDs coupled as extra DOF: the 2-DOF closed form, fixed points, and the reduced evaluator."""

import math

import numpy as np
import pytest

from tests.biomech.conftest import PRIMARY_K
from tremorlab.biomech.anthropometry import PAPER_ARM
from tremorlab.biomech.arm3 import Arm3
from tremorlab.biomech.linear import Attachment, LinearModel
from tremorlab.biomech.tmd import TMD, ReducedHost, absorber_impedance, couple
from tremorlab.errors import AnalysisError


def _den_hartog(g: np.ndarray, mu: float, f: float, zeta_dh: float) -> np.ndarray:
    """|x₁| / x_st of a damped absorber on an undamped primary (Den Hartog 1956, eq. 3.24).

    g = ω / ω_p, f = ω_a / ω_p, ζ_DH = c / (2 m_a ω_p) (Den Hartog's convention).
    """
    num = (2 * zeta_dh * g) ** 2 + (g**2 - f**2) ** 2
    den = (2 * zeta_dh * g) ** 2 * (g**2 - 1 + mu * g**2) ** 2 + (
        mu * f**2 * g**2 - (g**2 - 1) * (g**2 - f**2)
    ) ** 2
    return np.asarray(np.sqrt(num / den))


@pytest.mark.parametrize(("mu", "f", "zeta"), [(0.05, 0.95, 0.1), (0.02, 1.02, 0.03)])
def test_coupled_primary_matches_den_hartog(
    sdof: LinearModel, on_primary: Attachment, mu: float, f: float, zeta: float
) -> None:
    tmd = TMD.from_tuning(mu, f, zeta, on_primary)  # primary at 1 Hz, M = 1 kg
    g = np.array([0.5, 0.9, 0.97, 1.03, 1.2, 2.0])
    x = np.abs(couple(sdof, [tmd]).transfer(g)) * PRIMARY_K
    zeta_dh = zeta * f  # c / (2 m ω_a) -> c / (2 m ω_p)
    assert x == pytest.approx(_den_hartog(g, mu, f, zeta_dh), rel=1e-10)


def test_den_hartog_fixed_points(sdof: LinearModel, on_primary: Attachment) -> None:
    # Tuned at f = 1/(1+μ), every damping passes through two points of height sqrt(1 + 2/μ).
    mu = 0.05
    f = 1 / (1 + mu)
    g = np.sqrt((1 + np.array([-1, 1]) * math.sqrt(mu / (2 + mu))) / (1 + mu))
    for zeta in (0.02, 0.1, 0.4):
        x = np.abs(couple(sdof, [TMD.from_tuning(mu, f, zeta, on_primary)]).transfer(g)) * PRIMARY_K
        assert x == pytest.approx([math.sqrt(1 + 2 / mu)] * 2, rel=1e-9)


def test_tmd_properties() -> None:
    t = TMD.from_tuning(0.02, 6.6, 0.05, Attachment((1.0,)))
    assert t.frequency_hz == pytest.approx(6.6)
    assert t.damping_ratio == pytest.approx(0.05)
    assert t.stiffness_n_per_m == pytest.approx(0.02 * (2 * math.pi * 6.6) ** 2)
    with pytest.raises(AnalysisError, match="TMD mass"):
        TMD(0.0, 1.0, 0.0, Attachment((1.0,)))


@pytest.mark.parametrize(
    ("frequency_hz", "damping_ratio", "match"),
    [
        (0.0, 0.05, "frequency above 0 Hz"),  # had been a loose mass reading ζ = 0
        (-6.6, 0.0, "frequency above 0 Hz"),  # had been a 6.6 Hz TMD
        (math.nan, 0.05, "frequency above 0 Hz"),
        (6.6, -0.05, "damping ratio >= 0"),
    ],
)
def test_a_degenerate_tuning_is_refused(
    frequency_hz: float, damping_ratio: float, match: str
) -> None:
    with pytest.raises(AnalysisError, match=match):
        TMD.from_tuning(0.02, frequency_hz, damping_ratio, Attachment((1.0,)))


def test_impedance_limits() -> None:
    w = np.array([1.0, 10.0])
    rigid = absorber_impedance(w, 0.1, 1e12, 0.0)  # a stiff spring: the mass moves with the host
    assert rigid == pytest.approx(-(w**2) * 0.1, rel=1e-6)
    loose = absorber_impedance(w, 0.1, 0.0, 1e-12)  # nothing connects it
    assert np.abs(loose) == pytest.approx([0.0, 0.0], abs=1e-9)


def test_reduced_host_equals_the_coupled_model() -> None:
    arm = Arm3()
    theta = np.array([0.2, -0.5, 0.3])  # a bent posture: levers and carried directions nonzero
    lin = arm.linearize(theta)
    palm = arm.attachment(theta, "palm", 0.45 * PAPER_ARM.hand.length_m)
    fore = arm.attachment(theta, "forearm", 0.75 * PAPER_ARM.forearm.length_m)
    tmds = [
        TMD.from_tuning(0.025, 6.3, 0.1, palm),
        TMD.from_tuning(0.03, 6.9, 0.05, palm),
        TMD.from_tuning(0.02, 6.6, 0.2, fore),
    ]
    f = np.linspace(2, 12, 41)
    exact = couple(lin, tmds).transfer(f)
    params = (
        [[t.mass_kg for t in tmds]],
        [[t.stiffness_n_per_m for t in tmds]],
        [[t.damping_ns_per_m for t in tmds]],
    )
    for kwargs in ({"carried_masses_kg": params[0][0]}, {}):
        red = ReducedHost(lin, [t.attachment for t in tmds], f, **kwargs)  # type: ignore[arg-type]
        assert red.output(*params)[0] == pytest.approx(exact, rel=1e-9)
    # one shared point, the fast scalar path
    same = tmds[:2]
    red = ReducedHost(lin, [palm, palm], f, total_mass_kg=0.055)
    y = red.output(
        [[0.025, 0.03]],
        [[same[0].stiffness_n_per_m, same[1].stiffness_n_per_m]],
        [[same[0].damping_ns_per_m, same[1].damping_ns_per_m]],
    )
    assert y[0] == pytest.approx(couple(lin, same).transfer(f), rel=1e-9)


def test_lever_arms_must_fit_the_model(sdof: LinearModel) -> None:
    with pytest.raises(AnalysisError, match="lever arms for the model's 1 DOF"):
        couple(sdof, [TMD.from_tuning(0.01, 1.0, 0.1, Attachment((1.0, 0.0)))])
