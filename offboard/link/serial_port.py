"""A serial device as a byte-stream port (:mod:`offboard.link.ports`), with pyserial and the asyncio event loop.

pyserial opens and configures the device: raw mode, the baud rate (any rate the driver takes, through termios2 on
Linux), RTS/CTS if asked (``serial_flowcontrol://``), and an exclusive lock (``flock``), so that a second program
opening the same port fails at once instead of stealing half the bytes. Reading and writing go through the event
loop on the device's file descriptor (``loop.add_reader`` / ``add_writer``, non-blocking ``os.read`` and
``os.write``), so the control loop never waits for the line. POSIX only (Linux, macOS): Windows has no file
descriptors to watch.

Writes follow the ports' rule: what the driver does not take at once waits in a buffer of at most a tenth of a second
of the line's rate (at least 1 KiB: 9.2 KB at 921600 baud), and a write that does not fit is refused whole. A line
slower than what is sent drops frames rather than queueing setpoints that would arrive seconds late.

When the device goes away (the autopilot reboots and its USB port re-enumerates, a cable is pulled: a read error
or end of file) the port closes it and opens it again every 0.5 s until it is back or the port is closed; the link
meanwhile sees a link loss after its 3 s, and a recovery when the autopilot speaks again. The first open must
succeed: a device that is not there is the user's mistake, said in one line.
"""

from __future__ import annotations

import asyncio
import errno
import os
import stat

import serial

from offboard.link.ports import Address, Handlers, LinkError, StreamPort
from offboard.link.url import SerialUrl

REOPEN_S = 0.5
_READ_SIZE = 65536


def check_device(url: SerialUrl) -> None:
    """LinkError in one line if ``url``'s device is missing, not a character device, or not readable and writable by
    this user; opens nothing (opening a port can reset the board behind it)."""
    try:
        mode = os.stat(url.path).st_mode
    except OSError as exc:
        raise LinkError(f"cannot open {url}: {exc.strerror or exc}") from None
    if not stat.S_ISCHR(mode):
        raise LinkError(f"cannot open {url}: not a serial device")
    if not os.access(url.path, os.R_OK | os.W_OK):
        raise LinkError(f"cannot open {url}: {os.strerror(errno.EACCES)} (is the user in the dialout group?)")


class SerialPort(StreamPort):
    """``serial:///dev/ttyACM0:921600``: the device at its baud rate; the address of every read is (path, baud)."""

    def __init__(self, url: SerialUrl, handlers: Handlers) -> None:
        super().__init__(url, handlers, max(1024, url.baud // 100))
        self._device: serial.Serial | None = None
        self._pending = bytearray()
        self._reopen: asyncio.Task[None] | None = None
        self._address: Address = (url.path, url.baud)

    async def open(self) -> None:
        self._open_device()

    def _open_device(self) -> None:
        url = self.url
        assert isinstance(url, SerialUrl)
        device = serial.Serial()
        device.port = url.path
        device.baudrate = url.baud
        device.rtscts = url.flow_control
        device.exclusive = True
        device.timeout = 0
        try:
            device.open()
        except serial.SerialException as exc:
            if exc.errno == errno.EWOULDBLOCK:  # the exclusive lock (flock) is held
                cause = "in use by another program (locked)"
            else:
                cause = os.strerror(exc.errno) if exc.errno else str(exc)
            raise LinkError(f"cannot open {url}: {cause}") from None
        except (OSError, ValueError) as exc:  # ValueError: a baud rate the driver refuses
            raise LinkError(f"cannot open {url}: {getattr(exc, 'strerror', None) or exc}") from None
        self._device = device
        asyncio.get_running_loop().add_reader(device.fileno(), self._readable)
        self._connected(self._address)

    async def close(self) -> None:
        if self._reopen is not None:
            self._reopen.cancel()
            await asyncio.gather(self._reopen, return_exceptions=True)
            self._reopen = None
        self._close_device()

    def _close_device(self) -> None:
        device, self._device = self._device, None
        if device is not None:
            loop = asyncio.get_running_loop()
            loop.remove_reader(device.fileno())
            loop.remove_writer(device.fileno())
            device.close()
        self._pending.clear()
        self._disconnected()

    def write(self, data: bytes, to: Address | None = None) -> bool:
        device = self._device
        if device is None:
            return False
        if self._pending:
            if len(self._pending) + len(data) > self.write_limit:
                return False
            self._pending += data
            return True
        try:
            sent = os.write(device.fileno(), data)
        except BlockingIOError:
            sent = 0
        except OSError as exc:
            self._lost(exc)
            return False
        if sent < len(data):
            self._pending += data[sent:]
            asyncio.get_running_loop().add_writer(device.fileno(), self._writable)
        return True

    def _writable(self) -> None:
        device = self._device
        assert device is not None
        try:
            sent = os.write(device.fileno(), self._pending)
        except BlockingIOError:
            return
        except OSError as exc:
            self._lost(exc)
            return
        del self._pending[:sent]
        if not self._pending:
            asyncio.get_running_loop().remove_writer(device.fileno())

    def _readable(self) -> None:
        device = self._device
        assert device is not None
        try:
            data = os.read(device.fileno(), _READ_SIZE)
        except BlockingIOError:
            return
        except OSError as exc:
            self._lost(exc)
            return
        if not data:  # end of file: the other end hung up
            self._lost(None)
            return
        self._handlers.data(data, self._address)

    def _lost(self, exc: OSError | None) -> None:
        self._close_device()
        if exc is not None:
            self._handlers.error(exc)
        if self._reopen is None:
            self._reopen = asyncio.create_task(self._reopen_device(), name=f"reopen {self.url}")

    async def _reopen_device(self) -> None:
        try:
            while self._device is None:
                await asyncio.sleep(REOPEN_S)
                try:
                    self._open_device()
                except LinkError:
                    continue
        finally:
            self._reopen = None

    @property
    def local_address(self) -> Address:
        return self._address

    def status(self) -> str:
        return "" if self._device is not None else "the device is closed (it went away; reopening)"


__all__ = ["SerialPort", "check_device"]
