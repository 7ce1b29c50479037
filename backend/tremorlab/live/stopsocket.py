"""The stop listener's side of a session process's stop socket (the process serves it:
:mod:`tremorlab.live.process`). The standard library and the project's errors only, so that the
listener's process imports this and not the live runtime."""

import asyncio
import json
from pathlib import Path
from typing import Any, Literal

from tremorlab.errors import DeviceError

__all__ = ["stop_through_socket"]


async def stop_through_socket(
    path: Path, method: Literal["estop", "disable_fes"], *, timeout_s: float = 1.0
) -> dict[str, Any]:
    """Ask the session process listening at ``path`` to stop (``method``); its status after.

    ``timeout_s`` is the server's own wait (:data:`tremorlab.live.process.URGENT_ANSWER_S`,
    not imported: the listener's process does not import the live runtime); before, 0.5 s
    answered 503 for a stop the process was still confirming with a slow stimulator.

    Raises
    ------
    FileNotFoundError, ConnectionRefusedError
        No session process listens there (it has ended, or never had this socket).
    DeviceError
        The process did not answer within ``timeout_s``, or answered with an error.
    """
    try:
        async with asyncio.timeout(timeout_s):
            reader, writer = await asyncio.open_unix_connection(str(path))
            try:
                writer.write(json.dumps({"method": method}).encode() + b"\n")
                line = await reader.readline()
            finally:
                writer.close()
    except TimeoutError:
        raise DeviceError(
            f"the live session process did not answer '{method}' within {timeout_s:g} s"
        ) from None
    try:
        answer = json.loads(line or b"null")
    except ValueError:
        answer = None
    if not isinstance(answer, dict) or not answer.get("ok"):
        error = answer.get("error") if isinstance(answer, dict) else "no answer"
        raise DeviceError(f"the live session process could not {method}: {error}")
    status: dict[str, Any] = answer["status"]
    return status
