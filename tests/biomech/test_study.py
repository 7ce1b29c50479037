"""The paper's study: what eq. 1 read literally predicts, beside the paper's numbers."""

import pytest

from tremorlab.biomech.optimize import SearchSettings
from tremorlab.biomech.study import (
    PAPER_CASES,
    StudyCase,
    damping_from_report,
    damping_variants,
    paper_modal_damping_ratio,
    run_study,
)

FAST = SearchSettings(popsize=8, maxiter=100, polish_maxiter=60)


def test_paper_cases_and_numbers() -> None:
    published = {
        (c.segment, c.position, c.n, c.mass_ratio): c.paper_reduction_pct for c in PAPER_CASES
    }
    assert published[("forearm", 0.75, 5, 0.02)] == 37.6
    assert [published[("palm", 0.45, n, 0.02)] for n in (3, 4, 5)] == [47.2, 48.6, 51.8]
    assert len(PAPER_CASES) == 10


def test_eq1_literally_gives_a_few_percent_not_the_papers_47() -> None:
    # SCIENCE.md's independent checks: palm TMDs at 2%, 0.45 of the palm, wrist torque, 6.2-7.0 Hz:
    # about 4.5% with one TMD; with c = 0.1 N·m·s/rad the gain is under 1%.
    variants = damping_variants()
    by_name = {v.name: v for v in variants}
    cases = [StudyCase("palm", 0.45, 1, 0.02), StudyCase("palm", 0.45, 3, 0.02, 47.2)]
    out = run_study(cases=cases, variants=[by_name["eq1"], by_name["light"]], settings=FAST)
    one, three = out["cases"]
    assert one["reduction_pct"] == pytest.approx(4.5, abs=0.3)
    assert 3.0 < three["reduction_pct"] < 8.0
    assert three["paper_reduction_pct"] == 47.2
    assert three["by_damping"]["light"] < 1.0
    assert set(three) >= {
        "segment",
        "position",
        "n",
        "mass_ratio",
        "reduction_pct",
        "paper_reduction_pct",
    }


def test_a_mode_in_the_band_is_what_large_reductions_need() -> None:
    by_name = {v.name: v for v in damping_variants()}
    what_if = by_name["mode_in_band"]
    out = run_study(
        cases=[StudyCase("forearm", 0.75, 3, 0.02)],
        variants=[by_name["eq1"], what_if],
        settings=FAST,
    )
    modes = [m["frequency_hz"] for m in out["variants"][1]["modes"]]
    assert min(abs(f - 6.6) for f in modes) < 1e-6
    case = out["cases"][0]
    assert case["by_damping"]["mode_in_band"] > 30.0 > case["by_damping"]["eq1"]


def test_recording_damping_comes_from_the_ecr(paper_report: dict[str, object]) -> None:
    zeta, peak, channel = damping_from_report(paper_report)
    assert channel == "emg_ecr"
    # the mode's own (window-corrected), 1.25% as generated: the paper's 2.8% as read
    assert zeta == pytest.approx(paper_modal_damping_ratio(), abs=0.003)
    assert paper_modal_damping_ratio() == pytest.approx(0.0125, abs=0.0005)
    assert peak == pytest.approx(6.6, abs=0.05)
