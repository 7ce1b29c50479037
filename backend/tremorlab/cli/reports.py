"""``tremorlab reports``: stored reports on the command line.

``tremorlab reports refresh [--patient ID] [--dry-run]`` makes anew, with the same parameters
(a trial's for its trial), every stored report made by an older version of the analysis
(:mod:`tremorlab.analysis`) that no report of this version answers yet: after an upgrade that
raised the version, a patient's trend shows those reports' points again, in today's figures
(the trend leaves an outdated report out only where a newer one describes the same request; the
report page's "Make it again" does one at a time). The old reports stay, marked outdated. A
report made for a trial whose span has changed since (superseded) is left as it is: made again
it would describe another span.

Beside a running server: it only adds reports, as the server's own requests do.
"""

import argparse
import sys
from typing import Any

from tremorlab.config import get_settings

__all__ = ["register"]


def register(sub: Any) -> None:
    p = sub.add_parser("reports", help="stored reports (refresh the outdated ones)")
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True)
    refresh = verbs.add_parser(
        "refresh", help="make anew the reports made by an older version of the analysis"
    )
    refresh.add_argument("--patient", type=int, metavar="ID", help="only this patient's reports")
    refresh.add_argument(
        "--dry-run", action="store_true", help="list what would be made anew, make nothing"
    )
    refresh.set_defaults(handler=run_refresh)


def run_refresh(args: argparse.Namespace) -> int:
    from sqlalchemy import select

    from tremorlab.analysis import ANALYSIS_VERSION
    from tremorlab.api.reporting import create_report, prepare_report
    from tremorlab.errors import TremorLabError
    from tremorlab.store import open_store
    from tremorlab.store import reports as store_reports
    from tremorlab.store.models import Recording, Report

    settings = get_settings()
    made = failed = 0
    with open_store(settings, migrate_older=False, existing=True) as store, store.session() as db:
        query = select(Report).join(Recording, Recording.id == Report.recording_id)
        if args.patient is not None:
            query = query.where(Recording.patient_id == args.patient)
        outdated = [
            (r.id, r.recording_id, r.trial_id, dict(r.params))
            for r in db.scalars(query.order_by(Report.id))
            if r.analysis_version < ANALYSIS_VERSION and not r.superseded
        ]
        todo = []
        for report_id, recording_id, trial_id, params in outdated:
            values = dict(params)
            if trial_id is not None:  # the trial gives its span
                values.pop("start_s", None)
                values.pop("end_s", None)
            request = prepare_report(
                db, recording_id=recording_id, values=values, trial_id=trial_id
            )
            if store_reports.stored_report(db, request) is None:
                todo.append((report_id, request))
        db.commit()
        if not todo:
            print(
                f"no report to refresh: none is older than the analysis version "
                f"{ANALYSIS_VERSION} without a newer one",
                file=sys.stderr,
            )
            return 0
        for k, (report_id, request) in enumerate(todo, start=1):
            what = f"[{k}/{len(todo)}] report {report_id} (recording {request.recording.id}"
            what += f", trial {request.trial.id})" if request.trial is not None else ")"
            if args.dry_run:
                print(f"{what}: would be made anew", file=sys.stderr)
                continue
            try:
                new, _cached = create_report(
                    db,
                    recordings_dir=store.recordings_dir,
                    actor=None,
                    request=request,
                    isolation="thread",
                )
            except TremorLabError as err:  # its recording unreadable now, say: said, next
                db.rollback()
                failed += 1
                print(f"{what}: not made anew: {err}", file=sys.stderr)
                continue
            made += 1
            print(f"{what}: made anew as report {new.id}", file=sys.stderr)
    if not args.dry_run:
        print(f"made {made} report(s) anew, {failed} could not be", file=sys.stderr)
    return 1 if failed else 0
