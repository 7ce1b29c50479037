from typing import Any

import pytest

from tremorlab.recordings import Recording
from tremorlab.reports import build_report
from tremorlab.reports.html import render_html
from tremorlab.reports.pdf import render_pdf


@pytest.fixture(scope="module")
def report(paper_shaped: tuple[Recording, dict[str, Any]]) -> dict[str, Any]:
    return build_report(paper_shaped[0], source={"name": "paper<shaped>.edf"})


def test_html_is_self_contained_with_plots_and_table(report: dict[str, Any]) -> None:
    page = render_html(report)
    assert page.startswith("<!DOCTYPE html>")
    assert page.count("<svg") >= 4  # acc PSD, EMG PSD, frequency over time, coherence
    assert 'src="http' not in page and 'href="http' not in page
    assert "paper&lt;shaped&gt;.edf" in page  # escaped
    assert "Half-power band (Hz)" in page and "acc_principal" in page
    assert "6.6" in page


def test_pdf_has_pages(report: dict[str, Any]) -> None:
    data = render_pdf(report)
    assert data.startswith(b"%PDF")
    assert data.count(b"/Type /Page") >= 5


def test_params_refuse_unknown_windows_and_bad_bands() -> None:
    from tremorlab.errors import AnalysisError
    from tremorlab.reports import ReportParams

    with pytest.raises(AnalysisError, match="'hanning-ish' is not a window scipy.signal knows"):
        ReportParams(window="hanning-ish")
    with pytest.raises(AnalysisError, match="the EMG band 450.0-20.0 Hz must have 0 < low < high"):
        ReportParams(emg_band_hz=(450.0, 20.0))


@pytest.mark.parametrize("name", ["acc_x$^$", "emg_$\\frac$"])
def test_names_with_dollar_signs_are_drawn_as_text_not_parsed_as_mathtext(name: str) -> None:
    # matplotlib reads text between two '$' as mathtext: a channel (or file) named so had made
    # both renderings fail (ValueError: ParseSyntaxException; a traceback from the CLI)
    import numpy as np

    from tremorlab.recordings import Channel

    t = np.arange(3000) / 100.0
    rec = Recording.from_display_units(
        np.sin(2 * np.pi * 6.0 * t)[:, None], 100.0, [Channel.parse(name, "g")]
    )
    report = build_report(rec, source={"name": f"{name}.csv"})
    assert report["channels"][0]["name"] == name
    assert f"{name} [g]" in render_html(report)
    assert render_pdf(report).startswith(b"%PDF")


def test_a_report_without_tremor_renders_without_warnings() -> None:
    """No window held tremor: the frequency-over-time plot has nothing to name, and matplotlib
    printed 'No artists with labels found to put in legend' to the CLI's stderr."""
    import warnings

    import numpy as np

    from tremorlab.recordings import Channel

    rec = Recording.from_display_units(np.zeros((3000, 1)), 100.0, [Channel.parse("acc_x", "g")])
    report = build_report(rec)
    assert report["channels"][0]["peak_power_unit"] == "(m/s²)²"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert render_html(report).startswith("<!DOCTYPE html>")
        assert render_pdf(report).startswith(b"%PDF")
