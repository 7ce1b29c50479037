"""Report workers leave the process group's SIGINT, SIGHUP and SIGQUIT to the server, which
answers them by stopping and storing its sessions (whose trials' reports the workers make):
a closed terminal had killed them, and the trials' reports were lost."""

import os
import signal
import time

from tremorlab.api import compute


def _pid() -> int:
    return os.getpid()


def test_a_report_worker_outlives_a_hangup_of_its_process_group() -> None:
    try:
        pid = compute.run(_pid, "process")
        for sig in (signal.SIGHUP, signal.SIGQUIT, signal.SIGINT):
            os.kill(pid, sig)
        time.sleep(0.3)
        os.kill(pid, 0)  # still there
        assert compute.run(_pid, "process") == pid  # and working
    finally:
        compute.shutdown()
