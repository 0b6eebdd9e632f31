"""Connection URLs: MAVSDK's spellings parse; everything else is refused in one line that quotes the URL.

``parse_link_url`` takes every link form (UDP, TCP, serial); ``parse_url`` only the UDP ones, for what speaks
nothing else (re-streaming a log), and says so for the others.
"""

import pytest

from offboard.link.url import LinkUrl, LinkUrlError, SerialUrl, parse_link_url, parse_url

GOOD_UDP = [
    ("udpin://0.0.0.0:14540", LinkUrl("udpin", "0.0.0.0", 14540)),
    ("udpin://127.0.0.1:0", LinkUrl("udpin", "127.0.0.1", 0)),
    ("udpout://127.0.0.1:14580", LinkUrl("udpout", "127.0.0.1", 14580)),
    ("udpout://localhost:65535", LinkUrl("udpout", "localhost", 65535)),
    ("udpout://drone-1.local:1", LinkUrl("udpout", "drone-1.local", 1)),
    ("UDPIN://0.0.0.0:14540", LinkUrl("udpin", "0.0.0.0", 14540)),
]
GOOD_OTHER = [
    ("tcpout://127.0.0.1:5760", LinkUrl("tcpout", "127.0.0.1", 5760)),
    ("tcpout://px4-box.local:4560", LinkUrl("tcpout", "px4-box.local", 4560)),
    ("tcpin://0.0.0.0:5760", LinkUrl("tcpin", "0.0.0.0", 5760)),
    ("tcpin://127.0.0.1:0", LinkUrl("tcpin", "127.0.0.1", 0)),
    ("TCPOUT://localhost:1", LinkUrl("tcpout", "localhost", 1)),
    ("serial:///dev/ttyACM0:921600", SerialUrl("/dev/ttyACM0", 921600)),
    ("serial:///dev/serial/by-id/usb-PX4-if00:57600", SerialUrl("/dev/serial/by-id/usb-PX4-if00", 57600)),
    ("serial_flowcontrol:///dev/ttyUSB0:115200", SerialUrl("/dev/ttyUSB0", 115200, flow_control=True)),
]

EXPECTED_UDP = "expected udpin://HOST:PORT or udpout://HOST:PORT"
EXPECTED = "expected udpin, udpout, tcpin or tcpout://HOST:PORT, or serial:///dev/NAME:BAUD"
EXPECTED_SERIAL = "expected serial:///dev/NAME:BAUD, e.g. serial:///dev/ttyACM0:921600"
# (URL, cause): the message is "bad connection URL '<URL>': <cause>".
BAD_ANY = [
    ("udp://:14540", "udp:// is deprecated; use udpin://0.0.0.0:14540 to listen or udpout://HOST:14540 to send"),
    ("udpin://:14540", "empty host; use udpin://0.0.0.0:PORT to listen on all interfaces"),
    ("udpout://:14540", "empty host; udpout needs the address to send to"),
    ("udpout://0.0.0.0:14540", "0.0.0.0 is not a destination; udpout needs the address to send to (e.g. 127.0.0.1)"),
    ("udpin://0.0.0.0:", "port '' is not a number"),
    ("udpin://0.0.0.0:port", "port 'port' is not a number"),
    ("udpin://0.0.0.0:-1", "port '-1' is not a number"),
    ("udpin://0.0.0.0:١٢", "port '١٢' is not a number"),  # Arabic-Indic digits: str.isdigit, but not a port
    ("udpin://0.0.0.0:65536", "port 65536 is out of range 0-65535"),
    ("udpout://127.0.0.1:0", "port 0 is out of range 1-65535"),
    ("udpin://0.0.0.0:14540/x", "port '14540/x' is not a number"),
    ("udpout://[::1]:14540", "host '[::1]' is not a host name or IPv4 address"),
    ("udpout://a b:14540", "host 'a b' is not a host name or IPv4 address"),
]
BAD_UDP = [
    ("", f"empty; {EXPECTED_UDP}"),
    ("   ", f"empty; {EXPECTED_UDP}"),
    ("127.0.0.1:14540", f"missing scheme; {EXPECTED_UDP}"),
    ("tcp://127.0.0.1:5760", f"tcp is not supported here (UDP only); {EXPECTED_UDP}"),
    ("tcpout://127.0.0.1:5760", f"tcp is not supported here (UDP only); {EXPECTED_UDP}"),
    ("tcpin://0.0.0.0:5760", f"tcp is not supported here (UDP only); {EXPECTED_UDP}"),
    ("serial:///dev/ttyACM0:57600", f"serial ports are not supported here (UDP only); {EXPECTED_UDP}"),
    ("http://x:1", f"unknown scheme 'http'; {EXPECTED_UDP}"),
    ("udpin://0.0.0.0", f"missing port; {EXPECTED_UDP}"),
]
BAD_LINK = [
    ("", f"empty; {EXPECTED}"),
    ("127.0.0.1:14540", f"missing scheme; {EXPECTED}"),
    ("http://x:1", f"unknown scheme 'http'; {EXPECTED}"),
    ("udpin://0.0.0.0", f"missing port; {EXPECTED}"),
    ("tcp://h:5760", "tcp:// is deprecated; use tcpout://HOST:5760 to connect or tcpin://0.0.0.0:5760 to listen"),
    ("tcpin://:5760", "empty host; use tcpin://0.0.0.0:PORT to listen on all interfaces"),
    ("tcpout://:5760", "empty host; tcpout needs the address to connect to"),
    ("tcpout://0.0.0.0:5760", "0.0.0.0 is not a destination; tcpout needs the address to connect to (e.g. 127.0.0.1)"),
    ("tcpout://127.0.0.1:0", "port 0 is out of range 1-65535"),
    ("tcpin://0.0.0.0:70000", "port 70000 is out of range 0-65535"),
    ("serial:///dev/ttyACM0", f"missing baud rate; {EXPECTED_SERIAL}"),
    ("serial://ttyACM0", f"missing baud rate; {EXPECTED_SERIAL}"),
    ("serial://:57600", f"empty device path; {EXPECTED_SERIAL}"),
    ("serial://COM3:57600", "device path 'COM3' is not absolute (POSIX only: Windows COM ports are not supported)"),
    ("serial:///dev/ttyACM0:fast", "baud rate 'fast' is not a number"),
    ("serial:///dev/ttyACM0:0", "baud rate 0 is out of range 1-20000000"),
    ("serial:///dev/ttyACM0:921600000", "baud rate 921600000 is out of range 1-20000000"),
]


@pytest.mark.parametrize(("text", "url"), GOOD_UDP)
def test_good_udp_urls_parse_with_both(text, url):
    assert parse_url(text) == url
    assert parse_link_url(text) == url


@pytest.mark.parametrize(("text", "url"), GOOD_OTHER)
def test_tcp_and_serial_urls_parse_as_links(text, url):
    assert parse_link_url(text) == url


@pytest.mark.parametrize(("text", "cause"), [*BAD_ANY, *BAD_UDP])
def test_bad_udp_urls_are_refused_in_one_line(text, cause):
    with pytest.raises(LinkUrlError) as info:
        parse_url(text)
    assert str(info.value) == f"bad connection URL {text!r}: {cause}"
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(("text", "cause"), [*BAD_ANY, *BAD_LINK])
def test_bad_link_urls_are_refused_in_one_line(text, cause):
    with pytest.raises(LinkUrlError) as info:
        parse_link_url(text)
    assert str(info.value) == f"bad connection URL {text!r}: {cause}"
    assert "\n" not in str(info.value)


def test_url_error_is_a_value_error_and_urls_print_canonically():
    assert issubclass(LinkUrlError, ValueError)
    assert str(parse_url("UDPOUT://localhost:14580")) == "udpout://localhost:14580"
    for text, _ in GOOD_OTHER:
        assert str(parse_link_url(text)) == text.replace("TCPOUT", "tcpout")


def test_only_tcp_and_serial_are_byte_streams():
    assert [parse_link_url(text).stream for text in ("udpin://0.0.0.0:1", "udpout://h:1")] == [False, False]
    assert all(url.stream for _, url in GOOD_OTHER)
