"""What ``tremorlab serve`` imports before it serves: the web stack and the store, not the
numerics (the live sessions, report workers and TMD recommendations import those in processes of
their own, or on the first request that needs them)."""

import subprocess
import sys
from pathlib import Path

_SERVER_IMPORTS = """
import sys
import tremorlab.cli.serve
from tremorlab.api.app import create_app
from tremorlab.config import Settings
create_app(Settings(data_dir=sys.argv[1]))
heavy = ["scipy", "filterpy", "matplotlib", "tremorlab.tracking", "tremorlab.signals",
         "tremorlab.reports"]
print([m for m in heavy if m in sys.modules])
"""


def test_the_server_imports_no_numerics_before_a_request_needs_them(tmp_path: Path) -> None:
    # scipy.signal (by the report parameters), the trackers and the TMD optimiser took 1.3 s of
    # the server's 3 s start here, before it answered a request
    out = subprocess.run(
        [sys.executable, "-c", _SERVER_IMPORTS, str(tmp_path)],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
