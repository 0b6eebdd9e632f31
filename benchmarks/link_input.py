"""Cost of the app's input path per datagram: ``python benchmarks/link_input.py [--json]``.

Prints microseconds per datagram (median over repeats) for ``MavlinkLink.handle_datagram`` (framing, decoding,
signature check, discovery filters; no socket) on random bytes, on bit-flipped real frames and on genuine
telemetry, unsigned and signed, next to pymavlink's own ``parse_buffer`` in robust mode on the same random bytes,
which is what the link used before :mod:`offboard.link.framing`. The numbers behind docs/link.md's "Hostile input".
"""

from __future__ import annotations

import argparse
import asyncio
import json
import random
import socket
import statistics
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from offboard.link.signing import MessageSigning
from offboard.link.transport import MavlinkLink
from offboard_bench.measure import per_call_s

KEY = bytes(range(1, 33))
_RNG = random.Random(1)
RANDOM = [_RNG.randbytes(_RNG.randint(0, 1400)) for _ in range(512)]


def _telemetry(codec: mavlink.MAVLink, n: int) -> list[bytes]:
    out = []
    for i in range(n):
        data = mavlink.MAVLink_local_position_ned_message(i, 1, 2, -3, 0, 0, 0).pack(codec)
        data += mavlink.MAVLink_attitude_quaternion_message(i, 1, 0, 0, 0, 0, 0, 0, [0.0] * 4).pack(codec)
        out.append(data)
    return out


def _flipped(frames: list[bytes]) -> list[bytes]:
    out = []
    for frame in frames:
        data = bytearray(frame)
        for bit in _RNG.sample(range(8 * len(data)), 3):
            data[bit // 8] ^= 1 << bit % 8
        out.append(bytes(data))
    return out


def _cycle(datagrams: list[bytes], take: Callable[[bytes], object]) -> Callable[[], object]:
    state = {"i": 0}

    def call() -> object:
        i = state["i"] = (state["i"] + 1) % len(datagrams)
        return take(datagrams[i])

    return call


async def _measure(number: int, repeats: int) -> dict[str, float]:
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the autopilot's address; the link's replies go here
    sink.bind(("127.0.0.1", 0))
    address = sink.getsockname()
    results: dict[str, float] = {}
    for signed in (False, True):
        autopilot = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        if signed:
            MessageSigning(KEY).attach(autopilot)
        link = await MavlinkLink("udpin://127.0.0.1:0", signing_key=KEY if signed else None).start()
        link.handle_datagram(mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3).pack(autopilot), address)
        genuine = _telemetry(autopilot, number + number // 10 + 1)  # signed frames cannot be replayed: one each
        cases = {"random": RANDOM, "flipped": _flipped(genuine[:512])} if not signed else {}
        cases["telemetry"] = genuine
        for name, datagrams in cases.items():
            take = _cycle(datagrams, lambda d, link=link: link.handle_datagram(d, address))
            runs = per_call_s(take, number, 1 if name == "telemetry" and signed else repeats)
            results[f"{'signed ' if signed else ''}{name}"] = statistics.median(runs) * 1e6
        await link.close()
    sink.close()
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True

    def pymavlink_parse(data: bytes) -> object:
        messages = parser.parse_buffer(data)
        parser.buf, parser.buf_index = bytearray(), 0
        return messages

    runs = per_call_s(_cycle(RANDOM, pymavlink_parse), number // 10, repeats)
    results["pymavlink parse_buffer, random"] = statistics.median(runs) * 1e6
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print {case: microseconds per datagram}")
    parser.add_argument("--number", type=int, default=5_000, help="datagrams per repeat")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    results = asyncio.run(_measure(args.number, args.repeats))
    if args.json:
        print(json.dumps(results))
        return
    for name, us in results.items():
        print(f"{name:<34} {us:8.1f} us per datagram")


if __name__ == "__main__":
    main()
