"""``tremorlab serve`` limits glibc's malloc arenas (Settings.malloc_arena_max)."""

import os
import platform
import subprocess
import sys

import pytest

_PROBE = (
    "import os, sys; from tremorlab.cli.serve import limit_malloc_arenas as f; "
    "print(f(int(sys.argv[1])), os.environ.get('MALLOC_ARENA_MAX'))"
)


def _probe(arenas: int, env_value: str | None) -> str:
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_ARENA_MAX"}
    if env_value is not None:
        env["MALLOC_ARENA_MAX"] = env_value
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, str(arenas)],
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt")
def test_arenas_are_limited_and_children_inherit_the_limit() -> None:
    assert _probe(2, None) == "True 2"


def test_the_environment_and_zero_leave_malloc_alone() -> None:
    assert _probe(2, "4") == "False 4"  # the operator's choice wins
    assert _probe(0, None) == "False None"


def test_the_glibc_tunable_is_the_operators_choice_too() -> None:
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_ARENA_MAX"}
    env["GLIBC_TUNABLES"] = "glibc.malloc.arena_max=3"
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, "2"], env=env, capture_output=True, text=True, check=False
    )
    assert out.stdout.strip() == "False None", out.stderr
