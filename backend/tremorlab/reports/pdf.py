"""The report on paper: the summary and metrics table on page one, then one figure per page."""

import io
import textwrap
from typing import Any

import matplotlib.pyplot as plt
from matplotlib.backends.backend_pdf import PdfPages

from tremorlab.reports.plots import plain_text, report_figures
from tremorlab.reports.tables import METRIC_HEADERS, metric_rows, summary_lines

__all__ = ["render_pdf"]

_A4_LANDSCAPE_IN = (11.69, 8.27)


def render_pdf(report: dict[str, Any], *, title: str | None = None) -> bytes:
    """PDF bytes of ``report``."""
    name = report["recording"].get("source", {}).get("name") or "recording"
    heading = title or f"Tremor report: {name}"
    buf = io.BytesIO()
    with (
        plain_text(),
        PdfPages(buf, metadata={"Title": heading, "Creator": report["generator"]}) as pdf,
    ):
        fig = plt.figure(figsize=_A4_LANDSCAPE_IN)
        fig.text(0.05, 0.94, heading, fontsize=16, weight="bold")
        y = 0.89
        for line in summary_lines(report):
            for wrapped in textwrap.wrap(line, 130):
                fig.text(0.05, y, wrapped, fontsize=10)
                y -= 0.03
        rows = metric_rows(report)
        ax = fig.add_axes((0.05, 0.08, 0.9, max(0.1, y - 0.12)))
        ax.axis("off")
        table = ax.table(
            cellText=rows, colLabels=METRIC_HEADERS, loc="upper center", cellLoc="right"
        )
        table.auto_set_font_size(False)
        table.set_fontsize(8)
        table.scale(1.0, 1.4)
        notes = " ".join(report.get("notes", []))
        fig.text(0.05, 0.03, "\n".join(textwrap.wrap(notes, 170)), fontsize=7, color="0.35")
        pdf.savefig(fig)
        plt.close(fig)
        for _caption, figure in report_figures(report):
            figure.set_size_inches(_A4_LANDSCAPE_IN[0], _A4_LANDSCAPE_IN[1] * 0.55)
            pdf.savefig(figure)
            plt.close(figure)
    return buf.getvalue()
