"""The fake autopilot (:mod:`fake_autopilot`) on a byte stream: a pseudo-terminal pair or a TCP connection.

:class:`StreamFake` is the same fake with its sends written to a stream and the stream's bytes fed to its parser
(pymavlink's, which keeps a frame cut between two reads for the next one). :class:`PtyAutopilot` holds both ends of
a pseudo-terminal: the app opens :attr:`PtyAutopilot.path` as its serial device, the fake speaks on the master end.
:class:`TcpAutopilot` listens (for a ``tcpout`` link) or connects (to a ``tcpin`` link).
"""

from __future__ import annotations

import asyncio
import os
import tty
from collections.abc import Callable

from fake_autopilot import Address, FakeAutopilot


class StreamFake(FakeAutopilot):
    """A :class:`FakeAutopilot` whose bytes go to ``write``; call :meth:`datagram_received` with what it reads."""

    def __init__(self, write: Callable[[bytes], None], system_id: int = 1) -> None:
        super().__init__(system_id)
        self._write = write

    def send_raw(self, data: bytes, to: Address | None = None) -> None:
        self._write(data)


class PtyAutopilot:
    """A pseudo-terminal pair: the app's serial device at :attr:`path`, the fake autopilot on the master end.

    The slave end is put in raw mode at once (no echo, no line editing) and held open by the test too, so that the
    master never sees a hang-up while the app has not opened the device yet."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.fake = StreamFake(self.write)
        asyncio.get_running_loop().add_reader(self.master, self._readable)

    def write(self, data: bytes) -> None:
        os.write(self.master, data)

    def _readable(self) -> None:
        try:
            data = os.read(self.master, 65536)
        except OSError:  # the slave end was closed by everyone
            asyncio.get_running_loop().remove_reader(self.master)
            return
        self.fake.datagram_received(data, (self.path, 0))

    def close(self) -> None:
        if self.master >= 0:
            asyncio.get_running_loop().remove_reader(self.master)
            os.close(self.master)
            os.close(self.slave)
            self.master = self.slave = -1


class TcpAutopilot:
    """The fake autopilot over TCP: :meth:`listen` for a tcpout link, or :meth:`connect` to a tcpin one."""

    def __init__(self, system_id: int = 1) -> None:
        self.fake = StreamFake(self.write, system_id)
        self.connections = 0
        self.disconnected = asyncio.Event()
        self._writer: asyncio.StreamWriter | None = None
        self._server: asyncio.Server | None = None
        self._tasks: set[asyncio.Task[None]] = set()

    async def listen(self, port: int = 0) -> int:
        self._server = await asyncio.start_server(self._serve, "127.0.0.1", port)
        return self._server.sockets[0].getsockname()[1]

    async def connect(self, port: int) -> None:
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        task = asyncio.create_task(self._serve(reader, writer))
        self._tasks.add(task)

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._writer = writer
        self.connections += 1
        peer = writer.get_extra_info("peername")[:2]
        try:
            while data := await reader.read(65536):
                self.fake.datagram_received(data, peer)
        except ConnectionError:
            pass
        finally:
            self.disconnected.set()
            writer.close()

    def write(self, data: bytes) -> None:
        assert self._writer is not None, "not connected"
        self._writer.write(data)

    def hang_up(self) -> None:
        """Close the current connection from this side."""
        assert self._writer is not None, "not connected"
        self._writer.close()

    async def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
