"""``tremorlab report FILE``: the spectral tremor report as JSON, HTML or PDF."""

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

from tremorlab.cli._common import StageProgress, write_output
from tremorlab.config import get_settings

__all__ = ["register", "run_report"]


def register(sub: Any) -> None:
    p = sub.add_parser(
        "report",
        help="spectral tremor report of a recording (CSV, EDF+/BDF, TSDF)",
        description="Spectral tremor report of a recording. JSON on stdout by default.",
    )
    p.add_argument(
        "file", type=Path, help="recording: .csv, .edf, .bdf, .tlrec, TSDF *_meta.json, dir or .zip"
    )
    p.add_argument("--format", choices=("json", "html", "pdf"), default="json")
    p.add_argument("--out", type=Path, help="output file (default: stdout; PDF: FILE.report.pdf)")
    p.add_argument("--fs", type=float, help="sampling rate, Hz, for CSV files without time_s")
    p.add_argument("--start", type=float, help="analyse from this time, s")
    p.add_argument("--end", type=float, help="analyse up to this time, s")
    p.add_argument("--channels", help="comma-separated channel names to analyse")
    p.add_argument("--nperseg", type=int, help="Welch window length, points (default 256)")
    p.add_argument("--target-fs", type=float, help="analysis rate, Hz (default 50)")
    p.add_argument("--highpass", type=float, help="high-pass cut-off, Hz (default 1.5)")
    p.add_argument("--compact", action="store_true", help="JSON without the spectra arrays")
    p.set_defaults(handler=run_report)


def _sha256(path: Path) -> str | None:
    if not path.is_file():
        return None
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def run_report(args: argparse.Namespace) -> int:
    from tremorlab.recordings import marks_gaps, read_recording
    from tremorlab.reports import ReportParams, build_report

    if args.format == "pdf" and args.out is None:
        args.out = Path(args.file.name.split(".")[0] + ".report.pdf")
    options: dict[str, Any] = {
        "start_s": args.start,
        "end_s": args.end,
        "nperseg": args.nperseg,
        "target_fs_hz": args.target_fs,
        "highpass_hz": args.highpass,
        "channels": [c.strip() for c in args.channels.split(",")] if args.channels else None,
    }
    params = ReportParams.from_mapping(options)
    with StageProgress(f"report {args.file.name}") as progress:
        progress("reading")
        recording = read_recording(
            args.file, fs_hz=args.fs, max_bytes=get_settings().max_recording_bytes
        )
        source = {"name": args.file.name, "sha256": _sha256(args.file)}
        report = build_report(
            recording,
            params,
            source=source,
            progress=progress,
            include_spectra=not args.compact,
            gaps=marks_gaps(args.file),
        )
        if args.format == "json":
            text = json.dumps(report, indent=2, ensure_ascii=False, allow_nan=False)
            _emit_text(text + "\n", args.out)
        elif args.format == "html":
            from tremorlab.reports.html import render_html

            _emit_text(render_html(report), args.out)
        else:
            from tremorlab.reports.pdf import render_pdf

            data = render_pdf(report)
            _write(args.out, data)
            print(f"wrote {args.out}", file=sys.stderr)
    return 0


def _emit_text(text: str, out: Path | None) -> None:
    if out is None:
        sys.stdout.write(text)
    else:
        _write(out, text.encode("utf-8"))
        print(f"wrote {out}", file=sys.stderr)  # as the PDF's (before: nothing for JSON, HTML)


def _write(path: Path, data: bytes) -> None:
    write_output(path, data)
