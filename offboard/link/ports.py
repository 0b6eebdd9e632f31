"""The bytes under a MAVLink link: UDP datagrams, or a byte stream over TCP or a serial line, on asyncio.

A port moves bytes and nothing else: MAVLink is the caller's (:mod:`offboard.link.transport`,
:mod:`offboard.link.forward`). It reports (:class:`Handlers`) what it reads, ``data(bytes, address)``; socket errors
that do not end it (ICMP "port unreachable" on UDP), ``error(exc)``; and, on a byte stream, each connection that
comes up or goes, ``connection(address or None)``, so that the caller can forget a frame the old connection left
half sent. :meth:`Port.write` never blocks and never raises for the peer's sake: it returns False when the bytes
cannot go (nobody to send to yet, or the stream is backed up), and the caller counts that.

- **UDP** (``udpin``, ``udpout``): one socket that both receives and sends, so a peer that replies to a datagram's
  source (PX4, MAVSDK) reaches us. Each datagram is written and read whole. Where a datagram goes is the caller's
  choice (``write(data, to)``): the link answers wherever the autopilot last spoke from.
- **tcpout**: connects to the URL's address and, when it cannot or the connection drops, tries again after 0.1 s,
  doubling up to 2 s, until the port is closed; how long to wait for an autopilot is the caller's timeout.
- **tcpin**: listens, and takes one client at a time: a new client replaces the one before, whose connection is
  closed (a ground station or simulator that reconnects after a crash gets the link at once, and nobody can hold a
  second, silent, connection).
- **serial** (:mod:`offboard.link.serial_port`): the device opened with pyserial, read and written through the
  event loop.

A byte stream writes whole calls or nothing: what the kernel does not take at once waits in a buffer of
``write_limit`` bytes, and a write that would overflow it is refused whole, so a frame is never cut on the wire and a
slow link drops frames instead of delivering stale ones seconds late. asyncio sets TCP_NODELAY on every TCP
connection (Python docs, ``loop.create_connection``, since 3.7), so a frame goes out when it is written.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

from offboard.errors import OffboardError
from offboard.link.url import AnyUrl, LinkUrl, SerialUrl

Address = tuple[str, int]

TCP_WRITE_LIMIT = 64 * 1024
RETRY_FIRST_S = 0.1
RETRY_MAX_S = 2.0


class LinkError(OffboardError):
    """The link cannot do what was asked (bind, resolve, open, send, find an autopilot); the message is one line."""

    exit_code = 1


def _ignore(_: object) -> None:
    """The default handler of errors and connections: a caller that does not care."""


@dataclass(frozen=True, slots=True)
class Handlers:
    """What a port calls: ``data(bytes, address)`` for each read, ``error(exc)`` for a socket error that does not
    end it, ``connection(address or None)`` when a byte stream's connection comes up or goes."""

    data: Callable[[bytes, Address], None]
    error: Callable[[OSError], None] = _ignore
    connection: Callable[[Address | None], None] = _ignore


class Port:
    """Bytes in and out of one URL. ``await port.open()``, ``port.write(data, to)``, ``await port.close()``."""

    stream: bool = False

    def __init__(self, url: AnyUrl, handlers: Handlers) -> None:
        self.url = url
        self._handlers = handlers

    async def open(self) -> None:
        raise NotImplementedError

    async def close(self) -> None:
        raise NotImplementedError

    def write(self, data: bytes, to: Address | None = None) -> bool:
        """Send ``data`` (to ``to`` on UDP; a stream has one peer); False if it could not go."""
        raise NotImplementedError

    @property
    def local_address(self) -> Address:
        raise NotImplementedError

    @property
    def peer(self) -> Address | None:
        """Where writes go without a ``to``: the udpout address, or a stream's connected peer (None: nobody)."""
        return None

    def status(self) -> str:
        """Why nothing can be heard, if the port knows (a stream that is not connected), else ''."""
        return ""


def make_port(url: AnyUrl, handlers: Handlers) -> Port:
    """The port for ``url``, not yet open."""
    if isinstance(url, SerialUrl):
        from offboard.link.serial_port import SerialPort  # pyserial is loaded only for a serial link

        return SerialPort(url, handlers)
    kinds: dict[str, type[Port]] = {"udpin": UdpPort, "udpout": UdpPort, "tcpout": TcpOutPort, "tcpin": TcpInPort}
    return kinds[url.mode](url, handlers)


async def resolve(url: LinkUrl) -> Address:
    """The IPv4 address of ``url``'s host and port; LinkError naming the URL otherwise."""
    kind = socket.SOCK_STREAM if url.stream else socket.SOCK_DGRAM
    try:
        infos = await asyncio.get_running_loop().getaddrinfo(url.host, url.port, family=socket.AF_INET, type=kind)
    except OSError as exc:
        raise LinkError(f"cannot resolve {url.host!r} in {url}: {exc.strerror or exc}") from None
    host, port = infos[0][4][:2]
    return host, port


def _cause(exc: OSError) -> str:
    """The OS's words for an error: asyncio's TCP errors wrap them ("Connect call failed ('127.0.0.1', 5760)")."""
    return os.strerror(exc.errno) if exc.errno else str(exc)


# -- UDP ------------------------------------------------------------------------------------------------------------


class UdpPort(Port):
    """udpin binds the URL's address; udpout binds an ephemeral port and knows its destination."""

    def __init__(self, url: AnyUrl, handlers: Handlers) -> None:
        super().__init__(url, handlers)
        self._transport: asyncio.DatagramTransport | None = None
        self._destination: Address | None = None

    async def open(self) -> None:
        url = cast(LinkUrl, self.url)
        if url.mode == "udpin":
            local: Address = (url.host, url.port)
        else:
            local = ("0.0.0.0", 0)
            self._destination = await resolve(url)
        try:
            self._transport, _ = await asyncio.get_running_loop().create_datagram_endpoint(
                lambda: _Datagrams(self._handlers), local_addr=local, family=socket.AF_INET
            )
        except OSError as exc:
            raise LinkError(f"cannot open {url}: {exc.strerror or exc}") from None

    async def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def write(self, data: bytes, to: Address | None = None) -> bool:
        to = to or self._destination
        if self._transport is None or to is None:
            return False
        self._transport.sendto(data, to)
        return True

    @property
    def local_address(self) -> Address:
        if self._transport is None:
            raise LinkError(f"{self.url} is not open")
        host, port = self._transport.get_extra_info("sockname")[:2]
        return host, port

    @property
    def peer(self) -> Address | None:
        return self._destination


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self, handlers: Handlers) -> None:
        self._handlers = handlers

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self._handlers.data(data, addr[:2])

    def error_received(self, exc: OSError) -> None:
        self._handlers.error(exc)


# -- byte streams ---------------------------------------------------------------------------------------------------


class StreamPort(Port):
    """A byte stream with at most one connection at a time, and the bounded write of the module's rules."""

    stream = True

    def __init__(self, url: AnyUrl, handlers: Handlers, write_limit: int) -> None:
        super().__init__(url, handlers)
        self.write_limit = write_limit
        self._peer: Address | None = None

    @property
    def peer(self) -> Address | None:
        return self._peer

    def _connected(self, address: Address) -> None:
        self._peer = address
        self._handlers.connection(address)

    def _disconnected(self) -> None:
        if self._peer is not None:
            self._peer = None
            self._handlers.connection(None)


class _TcpStream(StreamPort):
    """The TCP side shared by tcpout and tcpin: one asyncio transport, its writes bounded."""

    def __init__(self, url: AnyUrl, handlers: Handlers) -> None:
        super().__init__(url, handlers, TCP_WRITE_LIMIT)
        self._connection: _Connection | None = None

    def write(self, data: bytes, to: Address | None = None) -> bool:
        connection = self._connection
        if connection is None or connection.transport is None:
            return False
        transport = connection.transport
        if transport.get_write_buffer_size() + len(data) > self.write_limit:
            return False
        transport.write(data)
        return True

    def _attach(self, connection: _Connection) -> None:
        old, self._connection = self._connection, connection
        if old is not None:
            old.abort()
        peer = connection.peer
        assert peer is not None
        self._connected(peer)

    def _detach(self, connection: _Connection, exc: Exception | None) -> None:
        if connection is self._connection:  # not a client that a newer one replaced
            self._connection = None
            self._disconnected()
            if isinstance(exc, OSError):
                self._handlers.error(exc)

    def _received(self, connection: _Connection, data: bytes) -> None:
        if connection is self._connection and connection.peer is not None:
            self._handlers.data(data, connection.peer)

    def _drop_connection(self) -> None:
        if self._connection is not None:
            self._connection.abort()
            self._connection = None
        self._disconnected()


class _Connection(asyncio.Protocol):
    """One TCP connection of a port; reports to the port, which knows whether it is still the current one."""

    def __init__(self, port: _TcpStream) -> None:
        self._port = port
        self.transport: asyncio.Transport | None = None
        self.peer: Address | None = None
        self.closed: asyncio.Future[None] = asyncio.get_running_loop().create_future()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.Transport, transport)
        host, port = transport.get_extra_info("peername")[:2]
        self.peer = (host, port)
        self._port._attach(self)

    def data_received(self, data: bytes) -> None:
        self._port._received(self, data)

    def connection_lost(self, exc: Exception | None) -> None:
        self.transport = None
        self._port._detach(self, exc)
        if not self.closed.done():
            self.closed.set_result(None)

    def abort(self) -> None:
        if self.transport is not None:
            self.transport.abort()


class TcpOutPort(_TcpStream):
    """Connects to the URL's address, and again whenever the connection is refused or lost."""

    def __init__(self, url: AnyUrl, handlers: Handlers) -> None:
        super().__init__(url, handlers)
        self._task: asyncio.Task[None] | None = None
        self._tries = 0
        self._last_error = ""

    async def open(self) -> None:
        address = await resolve(cast(LinkUrl, self.url))
        self._task = asyncio.create_task(self._keep_connected(address), name=f"connect {self.url}")

    async def _keep_connected(self, address: Address) -> None:
        loop = asyncio.get_running_loop()
        delay = RETRY_FIRST_S
        while True:
            try:
                _, connection = await loop.create_connection(lambda: _Connection(self), *address)
            except OSError as exc:
                self._tries += 1
                self._last_error = _cause(exc)
                await asyncio.sleep(delay)
                delay = min(2 * delay, RETRY_MAX_S)
                continue
            delay = RETRY_FIRST_S
            self._tries = 0
            await connection.closed

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
            self._task = None
        self._drop_connection()

    @property
    def local_address(self) -> Address:
        connection = self._connection
        if connection is None or connection.transport is None:
            raise LinkError(f"{self.url} is not connected")
        host, port = connection.transport.get_extra_info("sockname")[:2]
        return host, port

    def status(self) -> str:
        if self._connection is not None or not self._tries:
            return ""
        return f"not connected: {self._last_error} ({self._tries} tries)"


class TcpInPort(_TcpStream):
    """Listens on the URL's address; the newest client is the connection."""

    def __init__(self, url: AnyUrl, handlers: Handlers) -> None:
        super().__init__(url, handlers)
        self._server: asyncio.Server | None = None

    async def open(self) -> None:
        url = cast(LinkUrl, self.url)
        try:
            self._server = await asyncio.get_running_loop().create_server(
                lambda: _Connection(self), url.host, url.port, family=socket.AF_INET
            )
        except OSError as exc:
            raise LinkError(f"cannot open {url}: {_cause(exc)}") from None

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
            self._drop_connection()
            with contextlib.suppress(Exception):
                await self._server.wait_closed()
            self._server = None
        else:
            self._drop_connection()

    @property
    def local_address(self) -> Address:
        if self._server is None:
            raise LinkError(f"{self.url} is not open")
        host, port = self._server.sockets[0].getsockname()[:2]
        return host, port

    def status(self) -> str:
        return "" if self._connection is not None else "no client has connected"


__all__ = [
    "Address",
    "Handlers",
    "LinkError",
    "Port",
    "StreamPort",
    "TcpInPort",
    "TcpOutPort",
    "UdpPort",
    "make_port",
    "resolve",
]
