"""Bad input everywhere gets one line and exit 2, like a bad plan: connection URLs and serial devices, forward
endpoints and system ids, vehicle files, signing keys, flight-log paths and log files, through the real CLI.

Each case runs ``offboard.cli.main`` in process (the code ``python -m offboard`` runs, without paying an interpreter
start per case); two cases run ``python -m offboard`` itself to show the entry point reports the same. The line
names the file, option or value and the cause; nothing goes to stdout, no flight log is left behind, and a key
never appears in the message.
"""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import pytest
from flight_helpers import PLANS

from offboard.cli import main

PLAN = str(PLANS / "hover.toml")
EXPECTED_KEY = "expected 64 hex digits (32 bytes)"
# A usable key (64 hex digits, not all zeros) that is no pattern, so any stretch of it in a message is a leak.
REAL_KEY = "3b7e151628aed2a6abf7158809cf4f3c762e7160f38b4da56a784d9045190cfe"
LEAK_DIGITS = 8  # a stretch of this many of a key's digits in a message counts as showing it


def _files(tmp: Path) -> dict[str, Path]:
    """The files the cases point at, made in ``tmp``."""
    made = {
        "text.mcap": b"hello, not a log",
        "empty.mcap": b"",
        "plan.mcap": (PLANS / "hover.toml").read_bytes(),
        "short.key": ("9f" * 20).encode(),
        "binary.key": bytes(range(32)),
        "zero.key": ("00" * 32).encode(),
        "a-file": b"",
    }
    for name, data in made.items():
        (tmp / name).write_bytes(data)
    (tmp / "folder").mkdir()
    return {name: tmp / name for name in (*made, "folder")}


# (args, the text the one line must hold); FILE:<name> is a path in the test's folder.
CASES = [
    # connection URLs
    (["fly", PLAN, "--connect", "udp://:14540"], "bad connection URL 'udp://:14540': udp:// is deprecated"),
    (["fly", PLAN, "--connect", "tcp://127.0.0.1:5760"], "tcp:// is deprecated; use tcpout://HOST:5760 to connect"),
    (["fly", PLAN, "--connect", "tcpout://0.0.0.0:5760"], "0.0.0.0 is not a destination; tcpout needs the address"),
    (["fly", PLAN, "--connect", "serial:///dev/ttyACM0"], "missing baud rate; expected serial:///dev/NAME:BAUD"),
    (["fly", PLAN, "--connect", "serial://COM3:57600"], "'COM3' is not absolute (POSIX only"),
    (["fly", PLAN, "--connect", "serial://FILE:ttyNONE:921600"], "ttyNONE:921600: No such file or directory"),
    (["fly", PLAN, "--connect", "serial://FILE:a-file:921600"], "a-file:921600: not a serial device"),
    (["fly", PLAN, "--connect", "udpin://:14540"], "empty host; use udpin://0.0.0.0:PORT"),
    (["fly", PLAN, "--connect", "udpout://0.0.0.0:14540"], "0.0.0.0 is not a destination"),
    (["fly", PLAN, "--connect", "udpin://127.0.0.1:70000"], "port 70000 is out of range 0-65535"),
    (["fly", PLAN, "--connect", "udpout://127.0.0.1:0"], "port 0 is out of range 1-65535"),
    (["fly", PLAN, "--connect", "udpin://127.0.0.1:x"], "port 'x' is not a number"),
    (["fly", PLAN, "--connect", "udpin://a b:1"], "host 'a b' is not a host name or IPv4 address"),
    (["fly", PLAN, "--connect", "127.0.0.1:14540"], "missing scheme"),
    (["fly", PLAN, "--connect", "udpin://127.0.0.1"], "missing port"),
    (["fly", PLAN, "--connect", ""], "bad connection URL '': empty"),
    (["fly", PLAN, "--connect", "quic://h:1"], "unknown scheme 'quic'"),
    # forwarding and several vehicles
    (["fly", PLAN, "--forward", "udp://:14550"], "--forward bad connection URL 'udp://:14550': udp:// is deprecated"),
    (["fly", PLAN, "--forward", "serial://FILE:ttyNONE:57600"], "--forward cannot open serial://"),
    (["fly", PLAN, "--forward", "udpout://h:1", "--forward", "udpout://h:1"], "--forward udpout://h:1 is given twice"),
    (["fly", PLAN, "--connect", "udpin://0.0.0.0:14540", "--sysid", "0"], "--sysid '0': expected a MAVLink system id"),
    (["fly", PLAN, "--connect", "udpin://0.0.0.0:14540", "--sysid", "256"], "--sysid '256': expected"),
    (["fly", PLAN, "--connect", "udpin://0.0.0.0:14540", "--sysid", "one"], "--sysid 'one': expected"),
    (["fly", PLAN, "--sysid", "2"], "--sysid picks one vehicle among several on the --connect link"),
    (["fly", PLAN, "--lockstep", "--speed", "max"], "--lockstep is for a simulator given with --connect"),
    # vehicle files
    (["fly", PLAN, "--vehicle", "FILE:missing.toml"], "missing.toml: cannot read: No such file or directory"),
    (["fly", PLAN, "--vehicle", "FILE:folder"], "folder: cannot read: Is a directory"),
    (["fly", PLAN, "--connect", "udpin://0.0.0.0:14540", "--vehicle", "FILE:a-file"], "drop them with --connect"),
    # signing keys
    (["fly", PLAN, "--signing-key", "9f" * 31], f"--signing-key has 62 hex digits: {EXPECTED_KEY}"),
    (["fly", PLAN, "--signing-key", "zz" * 32], f"--signing-key is not hexadecimal: {EXPECTED_KEY}"),
    (["fly", PLAN, "--signing-key", "00" * 32], "--signing-key is all zeros"),
    (["fly", PLAN, "--signing-key", ""], f"--signing-key is empty: {EXPECTED_KEY}"),
    (["fly", PLAN, "--signing-key-file", "FILE:missing.key"], "missing.key: cannot read the signing key file"),
    (["fly", PLAN, "--signing-key-file", "FILE:folder"], "folder: cannot read the signing key file: Is a directory"),
    (["fly", PLAN, "--signing-key-file", "FILE:short.key"], "short.key: the signing key has 40 hex digits"),
    (["fly", PLAN, "--signing-key-file", "FILE:binary.key"], "binary.key: 32 bytes, not hex digits"),
    (["fly", PLAN, "--signing-key-file", "FILE:zero.key"], "zero.key: the signing key is all zeros"),
    (["fly", PLAN, "--signing-key-file", "FILE:empty.mcap"], f"the signing key is empty: {EXPECTED_KEY}"),
    # where the flight log and summary go
    (["fly", PLAN, "--log", "FILE:folder"], "folder: cannot create the flight log: Is a directory"),
    (["fly", PLAN, "--log", "FILE:f.mcap", "--summary", "FILE:nowhere/s.json"], "s.json: folder"),
    # flight logs
    (["replay", "FILE:missing.mcap"], "missing.mcap: no such file"),
    (["replay", "FILE:folder"], "folder: is a directory, not a flight log"),
    (["replay", "FILE:empty.mcap"], "empty.mcap: empty file, not a flight log"),
    (["replay", "FILE:text.mcap"], "text.mcap: not an MCAP file"),
    (["replay", "FILE:plan.mcap"], "plan.mcap: not an MCAP file"),
    # checked before anything starts
    (["fly", PLAN, "--speed", "max", "--vehicle", "FILE:plan.mcap"], "plan.mcap"),
    (["fly", PLAN, "--log", "FILE:a-file/flight.mcap"], "a-file"),
]


def _resolve(args: list[str], files: dict[str, Path], tmp: Path) -> list[str]:
    def one(arg: str) -> str:
        # FILE:<name> anywhere in the argument, <name> up to a colon: serial://FILE:tty:57600 is a device path
        before, marker, rest = arg.partition("FILE:")
        if not marker:
            return arg
        name, colon, after = rest.partition(":")
        return before + str(files.get(name, tmp / name)) + colon + after

    return [one(a) for a in args]


def _keys_given(args: list[str]) -> list[str]:
    """The key text each case hands the CLI: the --signing-key value, or the text of the --signing-key-file."""
    keys = []
    for option, value in itertools.pairwise(args):
        if option == "--signing-key":
            keys.append(value)
        elif option == "--signing-key-file" and Path(value).is_file():
            keys.append(Path(value).read_bytes().decode("ascii", "replace"))
    return ["".join(key.split()) for key in keys if key.strip()]


def _leaked(key: str, text: str) -> list[str]:
    """Every stretch of ``LEAK_DIGITS`` of ``key``'s digits that ``text`` shows, in either case."""
    key, text = key.lower(), text.lower()
    n = min(LEAK_DIGITS, len(key))
    return [key[i : i + n] for i in range(len(key) - n + 1) if key[i : i + n] in text]


def _run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        code = main(args)
    except SystemExit as exc:  # argparse's own usage errors
        code = int(exc.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize(("args", "says"), CASES)
def test_bad_input_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys, args, says):
    monkeypatch.chdir(tmp_path)  # a default log would go to ./logs: it must not appear
    files = _files(tmp_path)
    before = set(tmp_path.rglob("*"))
    resolved = _resolve(args, files, tmp_path)
    code, stdout, stderr = _run(resolved, capsys)
    assert code == 2, stderr
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("offboard: error: ") and says in lines[0], stderr
    assert stdout == ""
    assert set(tmp_path.rglob("*")) == before  # no flight log, no logs/ folder
    for key in _keys_given(resolved):  # the (bad) key this case gave, however malformed, is not repeated
        assert key not in stderr, stderr


def _real_key_files(tmp: Path) -> dict[str, Path]:
    """Key files that hold REAL_KEY's 64 digits: alone, or with something that makes the file unusable."""
    made = {
        "real.key": f"{REAL_KEY}\n",
        "typo.key": f"{REAL_KEY}\nxyz\n",  # the key and a stray word: not hexadecimal
        "long.key": f"{REAL_KEY}ab\n",  # one byte too many
        "padded.key": REAL_KEY + " " * 4096,  # the digits, then more than a key file may hold
    }
    for name, text in made.items():
        (tmp / name).write_text(text)
    return {name: tmp / name for name in made}


# A full-length, usable key given with an error elsewhere (the key is parsed, or about to be, when the error is
# reported), or one typo or one digit away from usable: the message must not show any of the key's digits.
REAL_KEY_CASES = [
    (["fly", PLAN, "--signing-key", REAL_KEY, "--summary", "FILE:nowhere/s.json"], "s.json: folder"),
    (["fly", PLAN, "--signing-key", REAL_KEY, "--log", "FILE:a-file/f.mcap"], "f.mcap: cannot create its folder"),
    (["fly", PLAN, "--signing-key", REAL_KEY, "--speed", "fast"], "--speed must be 1 or max, got 'fast'"),
    (["fly", PLAN, "--signing-key", REAL_KEY, "--vehicle", "FILE:missing.toml"], "missing.toml: cannot read"),
    (["fly", PLAN, "--signing-key", f" {REAL_KEY.upper()} ", "--armable-timeout", "0"], "--armable-timeout must be"),
    (["fly", PLAN, "--signing-key", REAL_KEY + "0"], f"--signing-key has 65 hex digits: {EXPECTED_KEY}"),
    (["fly", PLAN, "--signing-key", REAL_KEY[:-1] + "g"], f"--signing-key is not hexadecimal: {EXPECTED_KEY}"),
    (["fly", PLAN, "--signing-key-file", "FILE:real.key", "--summary", "FILE:nowhere/s.json"], "s.json: folder"),
    (["fly", PLAN, "--signing-key-file", "FILE:typo.key"], "typo.key: the signing key is not hexadecimal"),
    (["fly", PLAN, "--signing-key-file", "FILE:long.key"], "long.key: the signing key has 66 hex digits"),
    (["fly", PLAN, "--signing-key-file", "FILE:padded.key"], "padded.key: too large for a signing key file"),
]


@pytest.mark.parametrize(("args", "says"), REAL_KEY_CASES)
def test_a_real_key_never_appears_in_the_error(tmp_path, monkeypatch, capsys, args, says):
    monkeypatch.chdir(tmp_path)
    files = {**_files(tmp_path), **_real_key_files(tmp_path)}
    before = set(tmp_path.rglob("*"))
    resolved = _resolve(args, files, tmp_path)
    # the case gives the key's digits (all 64, or all but the last one, in its typo case)
    assert any(REAL_KEY[:-1] in key.lower() for key in _keys_given(resolved))
    code, stdout, stderr = _run(resolved, capsys)
    assert code == 2, stderr
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("offboard: error: ") and says in lines[0], stderr
    assert stdout == ""
    assert _leaked(REAL_KEY, stderr + stdout) == [], stderr
    assert set(tmp_path.rglob("*")) == before


def test_the_leak_check_sees_a_key_in_a_message():
    """The check above is only as good as its eye: it must catch the key whole, in capitals or cut short."""
    assert _leaked(REAL_KEY, f"offboard: error: bad key {REAL_KEY}") != []
    assert _leaked(REAL_KEY, f"key {REAL_KEY.upper()[20:30]}...") == [REAL_KEY[20:28], REAL_KEY[21:29], REAL_KEY[22:30]]
    assert _leaked(REAL_KEY, f"offboard: error: --signing-key has 65 hex digits: {EXPECTED_KEY}") == []


def test_both_key_options_are_a_usage_error(capsys):
    code, stdout, stderr = _run(["fly", PLAN, "--signing-key", REAL_KEY, "--signing-key-file", "k"], capsys)
    assert code == 2 and stdout == ""
    assert stderr.splitlines()[-1].endswith("argument --signing-key-file: not allowed with argument --signing-key")
    assert _leaked(REAL_KEY, stderr) == []


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["fly", PLAN, "--connect", "udp://:14540"], "offboard: error: bad connection URL 'udp://:14540'"),
        (["replay", "no-such.mcap"], "offboard: error: no-such.mcap: no such file"),
    ],
)
def test_the_entry_point_says_the_same(tmp_path, args, says):
    out = subprocess.run([sys.executable, "-m", "offboard", *args], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 2
    assert out.stdout == "" and len(out.stderr.splitlines()) == 1 and out.stderr.startswith(says), out.stderr
