"""The CLI's stage progress line: its time counts during a stage, and it ends cleanly."""

import io
import time

from tremorlab.cli._common import StageProgress


def test_the_time_counts_during_a_long_stage_and_stops_with_the_block() -> None:
    """Before, the line was drawn only when a stage began: a 7 s read showed 'reading... 0.0 s'
    for 7 s."""
    out = io.StringIO()
    with StageProgress("report x.csv", stream=out, force=True) as progress:
        progress.TICK_S = 0.01
        progress("reading")
        deadline = time.monotonic() + 5
        while out.getvalue().count("\r") < 4 and time.monotonic() < deadline:
            time.sleep(0.01)
        progress("spectra")
    drawn = out.getvalue()
    assert drawn.count("report x.csv: reading... ") >= 3  # redrawn as the time counts
    assert drawn.endswith("\n")  # the block ended the line (an error is said below it)
    after = len(drawn)
    time.sleep(0.05)
    assert len(out.getvalue()) == after  # and the count stopped


def test_done_ends_the_line_once_and_a_disabled_progress_writes_nothing() -> None:
    out = io.StringIO()
    with StageProgress("tmd", stream=out, force=True) as progress:
        progress("optimising")
        progress("done")
        progress("late")  # after done: nothing
    assert out.getvalue().count("\n") == 1 and "late" not in out.getvalue()
    quiet = io.StringIO()
    with StageProgress("tmd", stream=quiet) as progress:  # not a terminal
        progress("optimising")
    assert quiet.getvalue() == ""
