"""Streaming multipart uploads: the file part goes straight to a staging file, with a limit.

FastAPI's ``UploadFile`` would spool the whole body to a temporary file before the handler
runs and enforces no size limit; recordings can be hundreds of MB, so ``POST /recordings`` reads
the request stream itself with python-multipart's push parser. The file part is written to a
staging path (beside the recordings, so moving it into place is a rename) while its SHA-256 is
computed; the upload is refused with 413 as soon as it passes the limit (or at once when the
Content-Length says so), and a truncated or malformed body with 422. Whatever goes wrong, the
staging file is removed.
"""

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field
from io import BufferedWriter
from pathlib import Path

import anyio.to_thread
from fastapi import Request
from python_multipart import MultipartParser
from python_multipart.exceptions import FormParserError
from python_multipart.multipart import parse_options_header
from starlette.requests import ClientDisconnect

from tremorlab.recordings.io import human_bytes
from tremorlab.store.errors import InvalidInputError, PayloadTooLargeError
from tremorlab.store.recordings import clean_original_name, discard_staged

__all__ = ["ReceivedUpload", "receive_upload"]

MAX_FIELD_BYTES = 64 * 1024
MAX_FIELDS = 16
FORM_OVERHEAD_BYTES = 1024 * 1024
"""Allowance for the form's boundaries and fields on top of the file limit."""


@dataclass
class ReceivedUpload:
    """A parsed upload: the text fields and the staged file (``None`` if no file part came)."""

    fields: dict[str, str] = field(default_factory=dict)
    file: Path | None = None
    filename: str = ""
    size_bytes: int = 0
    sha256: str = ""

    def discard(self) -> None:
        """Remove the staging file if it is still there (after ingest moved it, a no-op)."""
        if self.file is not None:
            discard_staged(self.file)


def _limit_sentence(size: int, limit: int, *, at_least: bool = False) -> str:
    """``at_least``: ``size`` is what had arrived when the limit was passed (the upload was cut
    off there), not the file's size."""
    if at_least:
        return f"the upload passed the {human_bytes(limit)} limit (TREMORLAB_MAX_RECORDING_BYTES)"
    return (
        f"the upload is {human_bytes(size)}, over the {human_bytes(limit)} limit "
        "(TREMORLAB_MAX_RECORDING_BYTES)"
    )


class _Collector:
    """The parser's callbacks: headers and field values in memory, file data queued."""

    def __init__(self, file_field: str, staging: Callable[[str], Path], max_file_bytes: int):
        self.file_field = file_field
        self.staging = staging
        self.max_file_bytes = max_file_bytes
        self.upload = ReceivedUpload()
        self.digest = hashlib.sha256()
        self.out: BufferedWriter | None = None
        self.pending: list[bytes] = []
        self.ended = False
        self._header_name = b""
        self._header_value = b""
        self._disposition = b""
        self._name = ""
        self._is_file = False
        self._value = bytearray()

    def on_part_begin(self) -> None:
        self._disposition, self._name, self._is_file = b"", "", False
        self._value = bytearray()

    def on_header_field(self, data: bytes, start: int, end: int) -> None:
        self._header_name += data[start:end]

    def on_header_value(self, data: bytes, start: int, end: int) -> None:
        self._header_value += data[start:end]

    def on_header_end(self) -> None:
        if self._header_name.strip().lower() == b"content-disposition":
            self._disposition = self._header_value
        self._header_name, self._header_value = b"", b""

    def on_headers_finished(self) -> None:
        _, options = parse_options_header(self._disposition)
        if b"name" not in options:
            raise InvalidInputError("every part of the upload needs a Content-Disposition name")
        self._name = options[b"name"].decode("utf-8", "replace")
        if self._name == self.file_field:
            if self.out is not None:
                raise InvalidInputError(f"the upload has more than one '{self.file_field}' part")
            filename = options.get(b"filename", b"").decode("utf-8", "replace")
            self.upload.filename = clean_original_name(filename)
            self.upload.file = self.staging(self.upload.filename)
            self.out = self.upload.file.open("wb")
            self._is_file = True
        elif len(self.upload.fields) >= MAX_FIELDS:
            raise InvalidInputError(f"the upload has more than {MAX_FIELDS} form fields")

    def on_part_data(self, data: bytes, start: int, end: int) -> None:
        chunk = data[start:end]
        if self._is_file:
            self.upload.size_bytes += len(chunk)
            if self.upload.size_bytes > self.max_file_bytes:
                raise PayloadTooLargeError(
                    _limit_sentence(self.upload.size_bytes, self.max_file_bytes, at_least=True)
                )
            self.digest.update(chunk)
            self.pending.append(chunk)
            return
        if len(self._value) + len(chunk) > MAX_FIELD_BYTES:
            raise InvalidInputError(
                f"the form field '{self._name}' is over {MAX_FIELD_BYTES // 1024} KiB"
            )
        self._value.extend(chunk)

    def on_part_end(self) -> None:
        if self._is_file:
            self._is_file = False
        else:
            self.upload.fields[self._name] = self._value.decode("utf-8", "replace")

    def on_end(self) -> None:
        self.ended = True


async def receive_upload(
    request: Request,
    *,
    staging: Callable[[str], Path],
    max_file_bytes: int,
    file_field: str = "file",
) -> ReceivedUpload:
    """Parse a ``multipart/form-data`` request, staging its file part on disk.

    Parameters
    ----------
    staging : callable
        ``staging(filename) -> Path``: where to write the file part.
    max_file_bytes : int
        Largest file part accepted, bytes.

    Raises
    ------
    PayloadTooLargeError
        The file (or the Content-Length) is over the limit (413).
    InvalidInputError
        Not multipart, malformed or truncated (422).
    """
    content_type, params = parse_options_header(request.headers.get("content-type"))
    if content_type != b"multipart/form-data" or b"boundary" not in params:
        found = content_type.decode("latin-1") or "none"
        raise InvalidInputError(
            f"expected a multipart/form-data upload with a '{file_field}' part but found "
            f"Content-Type {found}"
        )
    declared = request.headers.get("content-length")
    if declared and declared.isdigit() and int(declared) > max_file_bytes + FORM_OVERHEAD_BYTES:
        raise PayloadTooLargeError(_limit_sentence(int(declared), max_file_bytes))
    collector = _Collector(file_field, staging, max_file_bytes)
    parser = MultipartParser(
        params[b"boundary"],
        {
            "on_part_begin": collector.on_part_begin,
            "on_part_data": collector.on_part_data,
            "on_part_end": collector.on_part_end,
            "on_header_field": collector.on_header_field,
            "on_header_value": collector.on_header_value,
            "on_header_end": collector.on_header_end,
            "on_headers_finished": collector.on_headers_finished,
            "on_end": collector.on_end,
        },
    )
    complete = False
    try:
        async for chunk in request.stream():
            parser.write(chunk)
            if collector.pending and collector.out is not None:
                block = b"".join(collector.pending)
                collector.pending.clear()
                await anyio.to_thread.run_sync(collector.out.write, block)
        parser.finalize()
        if not collector.ended:
            raise InvalidInputError(
                "the upload ended before the closing boundary of its form: it was truncated"
            )
        complete = True
    except FormParserError as err:
        raise InvalidInputError(f"the upload is not valid multipart/form-data ({err})") from None
    except ClientDisconnect:
        raise InvalidInputError("the client disconnected before the upload was complete") from None
    finally:
        if collector.out is not None:
            collector.out.close()
        if not complete:
            collector.upload.discard()
    collector.upload.sha256 = collector.digest.hexdigest()
    return collector.upload
