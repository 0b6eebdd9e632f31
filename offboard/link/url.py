"""Connection URLs as MAVSDK spells them: UDP, TCP and serial.

- ``udpin://HOST:PORT`` binds ``HOST:PORT`` and learns where the autopilot is from its first datagram, as MAVSDK and
  PX4's offboard link expect (PX4 SITL sends to 127.0.0.1:14540 before it has heard anything);
- ``udpout://HOST:PORT`` sends the app's heartbeat to ``HOST:PORT`` from an ephemeral local port, for an autopilot
  that waits to be spoken to;
- ``tcpout://HOST:PORT`` connects to ``HOST:PORT`` (retrying until it answers); ``tcpin://HOST:PORT`` listens there
  and takes one client at a time;
- ``serial:///dev/ttyACM0:921600`` opens a serial device (an absolute POSIX path) at a baud rate;
  ``serial_flowcontrol://`` is the same with RTS/CTS hardware flow control.

MAVSDK's rules are kept so that a URL that works here works there: an empty host is rejected for the listening
forms (use 0.0.0.0), 0.0.0.0 is rejected as a destination, and the deprecated ``udp://`` and ``tcp://`` forms are
refused with the spelling to use instead. One extension: ``udpin`` and ``tcpin`` accept port 0, "any free port", so
that a caller can bind first and then tell a simulator where to send. Windows COM ports are not supported (the
serial link is POSIX only).

:func:`parse_link_url` takes every form; :func:`parse_url` only the UDP ones, for what speaks nothing else (the
re-stream of a flight log).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, cast

from offboard.errors import OffboardError

Mode = Literal["udpin", "udpout", "tcpin", "tcpout"]
_NET_MODES: tuple[Mode, ...] = ("udpin", "udpout", "tcpin", "tcpout")
_SERIAL_SCHEMES = ("serial", "serial_flowcontrol")

_EXPECTED_UDP = "expected udpin://HOST:PORT or udpout://HOST:PORT"
_EXPECTED = "expected udpin, udpout, tcpin or tcpout://HOST:PORT, or serial:///dev/NAME:BAUD"
_EXPECTED_SERIAL = "expected serial:///dev/NAME:BAUD, e.g. serial:///dev/ttyACM0:921600"
# A DNS name or a dotted IPv4 address: letters, digits, '-', '.', '_' (no spaces, slashes or brackets).
_HOST = re.compile(r"[A-Za-z0-9_.-]+")
_DEPRECATED = {
    "udp": "udp:// is deprecated; use udpin://0.0.0.0:{port} to listen or udpout://HOST:{port} to send",
    "tcp": "tcp:// is deprecated; use tcpout://HOST:{port} to connect or tcpin://0.0.0.0:{port} to listen",
}
_NOT_UDP = {
    "tcp": "tcp is not supported here (UDP only)",
    "tcpin": "tcp is not supported here (UDP only)",
    "tcpout": "tcp is not supported here (UDP only)",
    "serial": "serial ports are not supported here (UDP only)",
    "serial_flowcontrol": "serial ports are not supported here (UDP only)",
}
MAX_BAUD = 20_000_000  # above any UART a flight controller has (PX4's fastest is 3 Mbaud); catches typos


class LinkUrlError(OffboardError, ValueError):
    """A connection URL that cannot be used; the message is one line and quotes the URL."""


_Bad = Callable[[str], LinkUrlError]  # the cause -> the error quoting the URL


@dataclass(frozen=True, slots=True)
class LinkUrl:
    """A network link: ``mode`` udpin/tcpin (listen on ``host:port``) or udpout/tcpout (send to, or connect to,
    ``host:port``)."""

    mode: Mode
    host: str
    port: int

    @property
    def stream(self) -> bool:
        """A byte stream (TCP), not datagrams (UDP)."""
        return self.mode in ("tcpin", "tcpout")

    def __str__(self) -> str:
        return f"{self.mode}://{self.host}:{self.port}"


@dataclass(frozen=True, slots=True)
class SerialUrl:
    """A serial device ``path`` at ``baud``, with RTS/CTS hardware flow control if ``flow_control``."""

    path: str
    baud: int
    flow_control: bool = False

    @property
    def stream(self) -> bool:
        return True

    def __str__(self) -> str:
        return f"{'serial_flowcontrol' if self.flow_control else 'serial'}://{self.path}:{self.baud}"


AnyUrl = LinkUrl | SerialUrl


def parse_link_url(text: str) -> AnyUrl:
    """Parse any connection URL (UDP, TCP or serial); raise :class:`LinkUrlError` naming the URL otherwise."""
    return _parse(text, udp_only=False)


def parse_url(text: str) -> LinkUrl:
    """Parse ``udpin://HOST:PORT`` or ``udpout://HOST:PORT``; raise :class:`LinkUrlError` naming the URL otherwise
    (TCP and serial URLs too, which are refused as not supported here)."""
    url = _parse(text, udp_only=True)
    assert isinstance(url, LinkUrl)
    return url


def _parse(text: str, *, udp_only: bool) -> AnyUrl:
    expected = _EXPECTED_UDP if udp_only else _EXPECTED

    def bad(cause: str) -> LinkUrlError:
        return LinkUrlError(f"bad connection URL {text!r}: {cause}")

    if not text.strip():
        raise bad(f"empty; {expected}")
    scheme, sep, rest = text.partition("://")
    if not sep:
        raise bad(f"missing scheme; {expected}")
    scheme = scheme.lower()
    if udp_only and scheme in _NOT_UDP:
        raise bad(f"{_NOT_UDP[scheme]}; {expected}")
    if scheme in _DEPRECATED:
        raise bad(_DEPRECATED[scheme].format(port=rest.rpartition(":")[2] or "PORT"))
    if scheme in _SERIAL_SCHEMES:
        return _parse_serial(rest, scheme == "serial_flowcontrol", bad)
    if scheme not in _NET_MODES:
        raise bad(f"unknown scheme {scheme!r}; {expected}")
    mode = cast(Mode, scheme)
    listens = mode in ("udpin", "tcpin")
    host, colon, port_text = rest.rpartition(":")
    if not colon:
        raise bad(f"missing port; {expected}")
    if not host:
        if listens:
            raise bad(f"empty host; use {mode}://0.0.0.0:PORT to listen on all interfaces")
        raise bad(f"empty host; {mode} needs the address to {'send' if mode == 'udpout' else 'connect'} to")
    if not _HOST.fullmatch(host):
        raise bad(f"host {host!r} is not a host name or IPv4 address")
    if not listens and host == "0.0.0.0":
        verb = "send" if mode == "udpout" else "connect"
        raise bad(f"0.0.0.0 is not a destination; {mode} needs the address to {verb} to (e.g. 127.0.0.1)")
    port = _number(port_text, "port", bad)
    lowest = 0 if listens else 1
    if not lowest <= port <= 65535:
        raise bad(f"port {port} is out of range {lowest}-65535")
    return LinkUrl(mode, host, port)


def _parse_serial(rest: str, flow_control: bool, bad: _Bad) -> SerialUrl:
    path, colon, baud_text = rest.rpartition(":")
    if not colon:
        raise bad(f"missing baud rate; {_EXPECTED_SERIAL}")
    if not path:
        raise bad(f"empty device path; {_EXPECTED_SERIAL}")
    if not path.startswith("/"):
        raise bad(f"device path {path!r} is not absolute (POSIX only: Windows COM ports are not supported)")
    baud = _number(baud_text, "baud rate", bad)
    if not 1 <= baud <= MAX_BAUD:
        raise bad(f"baud rate {baud} is out of range 1-{MAX_BAUD}")
    return SerialUrl(path, baud, flow_control)


def _number(text: str, what: str, bad: _Bad) -> int:
    if not text.isascii() or not text.isdigit():
        raise bad(f"{what} {text!r} is not a number")
    return int(text)


__all__ = ["AnyUrl", "LinkUrl", "LinkUrlError", "SerialUrl", "parse_link_url", "parse_url"]
