"""The report as one self-contained HTML page (inline SVG plots, no external resources)."""

import html
import io
from typing import Any

import matplotlib.pyplot as plt

from tremorlab.reports.plots import plain_text, report_figures
from tremorlab.reports.tables import METRIC_HEADERS, fmt, metric_rows, summary_lines

__all__ = ["render_html"]

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;color:#1f2933;margin:0;
background:#f5f7fa}
main{max-width:980px;margin:0 auto;padding:24px}
h1{font-size:1.6rem;margin:0 0 4px} h2{font-size:1.15rem;margin:28px 0 8px}
.meta{color:#52606d;font-size:.9rem}
.summary{background:#fff;border-left:4px solid #1f5fa8;padding:12px 16px;border-radius:4px}
.summary p{margin:4px 0}
figure{background:#fff;margin:12px 0;padding:8px;border-radius:4px}
figure svg{width:100%;height:auto}
table{border-collapse:collapse;width:100%;background:#fff;font-size:.88rem}
th,td{padding:6px 8px;border-bottom:1px solid #e4e7eb;text-align:right}
th:first-child,td:first-child{text-align:left}
th{background:#e4e7eb;font-weight:600}
.notes{font-size:.85rem;color:#52606d}
"""


def _svg(fig: Any) -> str:
    buf = io.StringIO()
    fig.savefig(buf, format="svg")
    plt.close(fig)
    text = buf.getvalue()
    return text[text.index("<svg") :]


def render_html(report: dict[str, Any], *, title: str | None = None) -> str:
    """A complete HTML document for ``report`` (the dict of :func:`build_report`)."""
    rec = report["recording"]
    name = rec.get("source", {}).get("name") or "recording"
    heading = title or f"Tremor report: {name}"
    esc = html.escape
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{esc(heading)}</title><style>{_CSS}</style></head><body><main>",
        f"<h1>{esc(heading)}</h1>",
        f'<p class="meta">{esc(report["generator"])} · schema {report["schema_version"]}'
        + (f" · recorded {esc(rec['start_time'])}" if rec.get("start_time") else "")
        + "</p>",
        '<section class="summary" aria-label="Summary">',
        *(f"<p>{esc(line)}</p>" for line in summary_lines(report)),
        "</section>",
        "<h2>Metrics</h2>",
        '<table aria-label="Metrics per channel"><thead><tr>',
        *(f'<th scope="col">{esc(h)}</th>' for h in METRIC_HEADERS),
        "</tr></thead><tbody>",
    ]
    for row in metric_rows(report):
        parts.append("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in row) + "</tr>")
    parts.append("</tbody></table>")
    if report.get("coherence"):
        parts += [
            "<h2>Coherence with EMG at the dominant frequency</h2>",
            '<table aria-label="Coherence"><thead><tr><th scope="col">EMG</th>'
            '<th scope="col">Motion</th><th scope="col">Frequency (Hz)</th>'
            '<th scope="col">Coherence</th></tr></thead><tbody>',
            *(
                f"<tr><td>{esc(c['emg'])}</td><td>{esc(c['acc'])}</td>"
                f"<td>{c['frequency_hz']:.2f}</td><td>{fmt(c['value'], 3)}</td></tr>"
                for c in report["coherence"]
            ),
            "</tbody></table>",
        ]
    with plain_text():
        for caption, fig in report_figures(report):
            parts.append(f'<figure aria-label="{esc(caption)}">{_svg(fig)}</figure>')
    a = report["analysis"]
    parts += [
        "<h2>Analysis</h2>",
        '<p class="notes">'
        + esc(
            f"Resampled {a['input_fs_hz']:g} → {a['fs_hz']:g} Hz (anti-aliased), high-pass "
            f"{a['highpass_hz']:g} Hz zero-phase, Welch {a['window']} {a['nperseg']} points "
            f"({a['window_s']:.2f} s), {100 * a['overlap']:.0f}% overlap; analysis band "
            f"{a['analysis_band_hz'][0]:g}-{a['analysis_band_hz'][1]:g} Hz, tremor band "
            f"{a['tremor_band_hz'][0]:g}-{a['tremor_band_hz'][1]:g} Hz; EMG: {a['emg_processing']}."
        )
        + "</p>",
        *(f'<p class="notes">{esc(n)}</p>' for n in report.get("notes", [])),
        f'<p class="notes">{esc(a["power_convention"])}</p>',
        "</main></body></html>",
    ]
    return "\n".join(parts)
