"""``tremorlab demo``: a report of a bundled example recording, with no hardware and no input.

The example is the paper-shaped synthetic recording (Gebai et al.'s data set in shape: 60 s at
5 kHz, 3-axis acceleration and ECR/FCR EMG, tremor at 6.6 Hz with its 13.2 Hz harmonic),
generated deterministically and written as EDF+ so the demo goes through the same reader as a
clinic's file.
"""

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from tremorlab.cli._common import StageProgress
from tremorlab.config import get_settings

__all__ = ["register", "run_demo"]


def register(sub: Any) -> None:
    p = sub.add_parser("demo", help="report of the bundled example recording (no hardware needed)")
    p.add_argument("--out-dir", type=Path, help="where to write (default: <data dir>/examples)")
    p.set_defaults(handler=run_demo)


def run_demo(args: argparse.Namespace) -> int:
    from tremorlab.recordings import read_recording, write_recording
    from tremorlab.recordings.synthetic import paper_shaped_recording
    from tremorlab.reports import build_report
    from tremorlab.reports.html import render_html
    from tremorlab.reports.tables import summary_lines

    out_dir: Path = args.out_dir or get_settings().data_dir / "examples"
    out_dir.mkdir(parents=True, exist_ok=True)
    edf = out_dir / "paper_shaped.edf"
    with StageProgress("demo") as progress:
        if not edf.exists():
            progress("generating the example recording")
            recording, _truth = paper_shaped_recording(seed=0)
            write_recording(recording, edf)
        progress("reading")
        recording = read_recording(edf)
        report = build_report(recording, source={"name": edf.name}, progress=progress)
    html_path = out_dir / "paper_shaped_report.html"
    json_path = out_dir / "paper_shaped_report.json"
    html_path.write_text(render_html(report), encoding="utf-8")
    json_path.write_text(json.dumps(report, indent=2, ensure_ascii=False), encoding="utf-8")
    for line in summary_lines(report):
        print(line)
    print(f"Report: {html_path.resolve()}", file=sys.stdout)
    print(f"JSON:   {json_path.resolve()}", file=sys.stdout)
    return 0
