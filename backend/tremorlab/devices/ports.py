"""Serial port discovery (``serial.tools.list_ports``) for the CLI, the API and reconnects."""

import errno
import os
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import serial
from serial.tools import list_ports

__all__ = [
    "BY_ID_DIR",
    "SERIAL_ERRORS",
    "PortInfo",
    "find_port",
    "list_serial_ports",
    "port_trouble",
]

try:
    import termios

    _TERMIOS_ERRORS: tuple[type[Exception], ...] = (termios.error,)
except ImportError:  # (not POSIX)
    _TERMIOS_ERRORS = ()

SERIAL_ERRORS: tuple[type[Exception], ...] = (serial.SerialException, OSError, *_TERMIOS_ERRORS)
"""What opening, reading or writing a serial port raises when the port fails: pyserial's own
error, an ``OSError``, and ``termios.error``, which pyserial lets through from ``tcsetattr``
(a pty another program holds in another mode; not an ``OSError``: before, it escaped as a
traceback, a 500 for a session's start)."""

BY_ID_DIR = Path("/dev/serial/by-id")


@dataclass(frozen=True, slots=True)
class PortInfo:
    """A serial port the operating system knows.

    Attributes
    ----------
    path : str, the device (``/dev/ttyUSB0``, ``COM3``)
    description : str, the driver's or product's description
    serial_number : str or None, the USB serial number
    vid, pid : int or None, USB vendor and product ids
    manufacturer, product : str or None
    by_id : tuple of str, stable ``/dev/serial/by-id/...`` links that point at ``path``
    """

    path: str
    description: str
    serial_number: str | None = None
    vid: int | None = None
    pid: int | None = None
    manufacturer: str | None = None
    product: str | None = None
    by_id: tuple[str, ...] = ()

    @property
    def vid_pid(self) -> str | None:
        """``"VVVV:PPPP"`` in hex, as ``lsusb`` prints it, or None for a non-USB port."""
        if self.vid is None or self.pid is None:
            return None
        return f"{self.vid:04x}:{self.pid:04x}"

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "description": self.description,
            "serial_number": self.serial_number,
            "vid_pid": self.vid_pid,
            "manufacturer": self.manufacturer,
            "product": self.product,
            "by_id": list(self.by_id),
        }


def _by_id_links() -> dict[str, list[str]]:
    links: dict[str, list[str]] = {}
    if BY_ID_DIR.is_dir():
        for link in sorted(BY_ID_DIR.iterdir()):
            target = os.path.realpath(link)
            links.setdefault(target, []).append(str(link))
    return links


def list_serial_ports() -> list[PortInfo]:
    """Every serial port of the machine, sorted by path, with its USB identity where known."""
    links = _by_id_links()
    ports = []
    for p in list_ports.comports():
        ports.append(
            PortInfo(
                path=p.device,
                description=p.description or "",
                serial_number=p.serial_number,
                vid=p.vid,
                pid=p.pid,
                manufacturer=p.manufacturer,
                product=p.product,
                by_id=tuple(links.get(os.path.realpath(p.device), ())),
            )
        )
    return sorted(ports, key=lambda p: p.path)


def find_port(
    *,
    serial_number: str | None = None,
    vid_pid: str | None = None,
    ports: Iterable[PortInfo] | None = None,
) -> PortInfo | None:
    """The first port with this USB serial number (and ``"vvvv:pppp"`` ids, if given), or None.

    ``ports`` defaults to :func:`list_serial_ports` now; the match is case-insensitive.
    """
    candidates = list_serial_ports() if ports is None else ports
    for p in candidates:
        if serial_number is not None and (p.serial_number or "").lower() != serial_number.lower():
            continue
        if vid_pid is not None and (p.vid_pid or "") != vid_pid.lower():
            continue
        if serial_number is None and vid_pid is None:
            continue
        return p
    return None


# What the operating system's and pyserial's errors mean for the person at the bedside; the
# error's own text (pyserial's "device reports readiness to read but returned no data (device
# disconnected or multiple access on port?)", "[Errno 5] Input/output error") goes to the log.
_CUT = (
    "the connection to {port} was cut (the device was unplugged or switched off, or another "
    "program took its port)"
)
# at open, a port whose device is not there (a serial port of a board with no UART behind it,
# an unplugged adapter's stale node); once open, the same numbers are the connection cut
_ABSENT = "no device answers at {port} (plug it in and switch it on, or check the port's name)"
_BY_ERRNO = {
    errno.ENOENT: "there is no port {port} (plug the device in, or check the port's name)",
    errno.ENODEV: _CUT,
    errno.ENXIO: _CUT,
    errno.EIO: _CUT,
    errno.EACCES: (
        "permission to open {port} was denied (the account running TremorLab may not open "
        "serial ports; on Linux, add it to the dialout group)"
    ),
    errno.EPERM: "permission to open {port} was denied",
    errno.EBUSY: "{port} is busy (another program has it open)",
    errno.ENOTTY: "{port} is not a serial port",
}


def port_trouble(err: BaseException, port: str, *, opening: bool = False) -> str | None:
    """A clinician's words for the failure ``err`` of the serial port ``port`` (a
    ``SerialException`` or an ``OSError`` from opening it, with ``opening``, or from reading or
    writing it), as a clause without a final full stop; None when it is none of the known ones
    (the caller then says the error's own text)."""
    text = str(err)
    code = getattr(err, "errno", None)
    if code is None:  # pyserial's "read failed: [Errno 5] ..." carries the number in its text
        found = re.search(r"\[Errno (\d+)\]", text)
        code = int(found.group(1)) if found else None
    if code is None and "Inappropriate ioctl" in text:  # pyserial's "Could not configure port"
        code = errno.ENOTTY
    if opening and code in (errno.ENODEV, errno.ENXIO, errno.EIO):
        return _ABSENT.format(port=port)
    if code in _BY_ERRNO:
        return _BY_ERRNO[code].format(port=port)
    if "returned no data" in text or "socket disconnected" in text:
        return _CUT.format(port=port)
    return None
