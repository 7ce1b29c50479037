"""Helpers of the fuzz tests: byte mutations as a hypothesis strategy, a time bound per case, the
"one sentence" check, and the count of the cases each test ran (checked by the test itself, so
that it holds however pytest-xdist spreads the tests over its workers).

A mutation is a short list of edits of a real file (flip, set, insert, delete, duplicate,
truncate, splice an "interesting" token such as ``nan``, ``-1``, ``1e308``, ``0xFF``); positions
are drawn as integers and taken modulo the length, optionally inside a region (an EDF header, a
TSDF metadata file), so that shrinking moves towards small edits near the start.
"""

import functools
import math
import threading
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from typing import Any, TypeVar

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from tremorlab.errors import TremorLabError
from tremorlab.recordings import Recording

__all__ = [
    "CASE_TIMEOUT_S",
    "FUZZ",
    "MutationOps",
    "bounded",
    "check_one_sentence",
    "check_recording",
    "fuzz",
    "mutate",
    "mutations",
]

T = TypeVar("T")

CASE_TIMEOUT_S = 20.0
"""A case running longer than this is a hang (a bound against infinite loops, not a speed
target: cases take milliseconds)."""

FUZZ = settings(
    derandomize=True,  # the same cases every run: a failure is reproducible
    database=None,
    deadline=None,  # the time bound is `bounded`, which tolerates a busy shared machine
    suppress_health_check=list(HealthCheck),
    print_blob=False,
)


TOKENS: tuple[bytes, ...] = (
    b"\x00",
    b"\xff",
    b"\xff\xff\xff\xff",
    b"\x7f\xff\xff\xff",
    b"\x80\x00\x00\x00",
    b"-",
    b"-1",
    b"0",
    b".",
    b",",
    b";",
    b"\n",
    b"\r\n",
    b"\t",
    b" ",
    b'"',
    b"#",
    b"nan",
    b"inf",
    b"-inf",
    b"1e308",
    b"-1e308",
    b"1e-320",
    b"99999999",
    b"[",
    b"]",
    b"{",
    b"}",
    b"null",
    b"true",
    b"\xc3\x28",  # invalid UTF-8
    b"\xef\xbb\xbf",  # BOM
    b"TLBK",
    b"PK\x03\x04",
)

MutationOps = list[tuple[str, int, int, bytes]]
_KINDS = ("flip", "set", "insert", "delete", "duplicate", "truncate", "token", "token")


def mutations(max_ops: int = 6) -> st.SearchStrategy[MutationOps]:
    """Lists of edits: (kind, position, length or byte, payload)."""
    op = st.tuples(
        st.sampled_from(_KINDS),
        st.integers(0, 2**31),
        st.integers(0, 255),
        st.one_of(st.binary(min_size=1, max_size=8), st.sampled_from(TOKENS)),
    )
    return st.lists(op, min_size=1, max_size=max_ops)


def mutate(data: bytes, ops: MutationOps, *, region: tuple[int, int] | None = None) -> bytes:
    """Apply ``ops`` to ``data``; positions fall in ``region`` (start, end) when given."""
    buf = bytearray(data)
    for kind, pos_raw, arg, payload in ops:
        lo, hi = region if region is not None else (0, len(buf))
        hi = min(hi, len(buf))
        if hi <= lo:
            lo, hi = 0, len(buf)
        pos = lo + pos_raw % max(hi - lo, 1) if buf else 0
        if kind == "flip" and buf:
            buf[pos] ^= 1 << (arg % 8)
        elif kind == "set" and buf:
            buf[pos] = arg
        elif kind == "insert":
            buf[pos:pos] = payload
        elif kind == "delete":
            del buf[pos : pos + 1 + arg]
        elif kind == "duplicate":
            buf[pos:pos] = buf[pos : pos + 1 + arg * 4]
        elif kind == "truncate":
            del buf[pos:]
        elif kind == "token":
            buf[pos : pos + len(payload) if arg % 2 else pos] = payload
    return bytes(buf)


_executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="fuzz-case")
_executor_lock = threading.Lock()


def bounded(fn: Callable[[], T], timeout_s: float = CASE_TIMEOUT_S) -> T:
    """Run ``fn`` on a worker thread; a case longer than ``timeout_s`` fails as a hang."""
    with _executor_lock:
        future = _executor.submit(fn)
        try:
            return future.result(timeout=timeout_s)
        except FutureTimeout:
            raise AssertionError(
                f"the case did not finish within {timeout_s:g} s (a hang)"
            ) from None


def check_one_sentence(err: TremorLabError) -> str:
    """The error's text is one sentence: non-empty, one line, of a readable length."""
    text = str(err)
    assert text.strip(), f"{type(err).__name__} without a message"
    assert text.splitlines() == [text], f"a multi-line error: {text!r}"
    assert text.isprintable(), f"an error with control characters: {text!r}"
    assert len(text) <= 600, f"an error of {len(text)} characters: {text[:200]!r}..."
    assert "Traceback" not in text, text
    return text


def check_recording(rec: Any) -> None:
    """What every reader returns: samples (n, c) float64, one channel per column, a rate."""
    assert isinstance(rec, Recording)
    assert rec.samples.dtype == np.float64 and rec.samples.ndim == 2
    assert rec.samples.shape[1] == len(rec.channels) >= 1
    assert math.isfinite(rec.fs_hz) and rec.fs_hz > 0


def read_outcome(read: Callable[[], Recording], counter: Counter[str]) -> str:
    """Run one reader case: "read" or "refused" (a project error with one sentence)."""
    try:
        rec = bounded(read)
    except TremorLabError as err:
        check_one_sentence(err)
        counter["refused"] += 1
        return "refused"
    check_recording(rec)
    counter["read"] += 1
    return "read"


def fuzz(
    max_examples: int, counter: Counter[str], outcomes: tuple[str, ...]
) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """Above ``@given``: :data:`FUZZ` with ``max_examples`` cases, each of which counts its
    outcome in ``counter``; the test fails unless all of them ran and each of ``outcomes``
    came up at least once (a fuzz test that silently ran nothing, or never reached the code's
    success path, tests little). Counted within the test, so the check holds however
    pytest-xdist spreads the tests over its workers. The outermost decorator: hypothesis
    settings above it would not reach the test it wraps."""

    def wrap(test: Callable[..., None]) -> Callable[..., None]:
        cases = settings(FUZZ, max_examples=max_examples)(test)

        @functools.wraps(cases)
        def run(*args: Any, **kwargs: Any) -> None:
            before = counter.copy()
            cases(*args, **kwargs)
            ran = counter - before
            total = sum(ran.values())
            detail = ", ".join(f"{k} {v}" for k, v in sorted(ran.items())) or "none"
            print(f"{test.__name__}: {total} cases ({detail})")
            assert total >= max_examples, f"{total} cases ran ({detail}), not {max_examples}"
            missing = [k for k in outcomes if not ran[k]]
            assert not missing, f"no case was {' or '.join(missing)} ({detail})"

        return run

    return wrap
