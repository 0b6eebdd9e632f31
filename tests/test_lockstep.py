"""Strict lockstep: the simulator's side (``sitl-stub --speed lockstep`` holds every tick for its answer, the first
one included) and the app's (:class:`offboard.link.lockstep.Stepper` answers each tick once, after everything the
tick caused), and the two together: the same seed gives the same flight, bit for bit, however loaded the machine."""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import os
import subprocess
import sys
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import pytest
from flight_helpers import PLANS, fly, fly_connected, free_port, sent_messages, stop_process
from pymavlink.dialects.v20 import common as mavlink

from offboard.flight.session import FlightSetup, SimulatorOptions, fly_plan
from offboard.link.lockstep import NOOP_TYPE_MASK, Stepper
from offboard.log.reader import open_log
from offboard.log.schema import EventKind, EventRecord, MavlinkRecord
from offboard.plan.load import load_plan
from sitl_stub.clock import STRICT_GRACE_S, TICK_US, LockstepClock, make_clock
from sitl_stub.simulator import Simulator

CODEC = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)  # a companion computer's ids


def attitude(ms: int) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_attitude_quaternion_message(ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [0.0] * 4)


def setpoint(thrust: float) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, thrust)


class Rig:
    """A Stepper whose 'link' handles a datagram by handing its messages (given as lists) to the stepper, and
    records what goes out, in order."""

    def __init__(self) -> None:
        self.sent: list[str] = []
        self.handled: list[str] = []
        self.reactions: list[Callable[[str, int], object]] = []
        self.stepper = Stepper(self._handle, self._send, self._noop, lambda: self.sent.append("HEARTBEAT"))

    def _handle(self, data: bytes, _address: object) -> None:
        name, ms = data.decode().split(":")
        self.handled.append(name)
        messages = [attitude(int(ms))] if name.startswith("tick") else []
        self.stepper.on_messages(messages, 0.0)
        for react in self.reactions:
            react(name, int(ms))

    def _send(self, msg: mavlink.MAVLink_message) -> None:
        if msg.get_type() == "SET_ATTITUDE_TARGET":
            self.sent.append("noop" if msg.type_mask == NOOP_TYPE_MASK else f"setpoint {msg.thrust:g}")
        else:
            self.sent.append(msg.get_type())

    @staticmethod
    def _noop() -> mavlink.MAVLink_message:
        return mavlink.MAVLink_set_attitude_target_message(0, 1, 1, NOOP_TYPE_MASK, [1.0, 0, 0, 0], 0, 0, 0, 0)

    def arrive(self, name: str, ms: int = 0) -> None:
        self.stepper.arrive(f"{name}:{ms}".encode(), ("127.0.0.1", 1))

    def send(self, msg: mavlink.MAVLink_message) -> None:
        """What MavlinkLink.send does with a message: held as the answer, or sent at once."""
        if not self.stepper.hold(msg):
            self._send(msg)


async def settle() -> None:
    for _ in range(200):
        await asyncio.sleep(0)


async def test_nothing_is_answered_before_the_flight_listens_then_the_first_tick_is():
    rig = Rig()
    rig.arrive("tick", 4)
    await settle()
    assert rig.handled == ["tick"] and rig.sent == []
    rig.stepper.start()
    await settle()
    assert rig.sent == ["HEARTBEAT", "noop"]  # the simulator's first tick, held until now, and the vehicle's second 0


async def test_each_tick_gets_one_answer_the_setpoint_when_there_is_one():
    rig = Rig()
    rig.stepper.start()
    await settle()
    seen: set[int] = set()

    def control(name: str, ms: int) -> None:  # as the telemetry does, a repeated sample is dropped: no setpoint
        if ms not in seen:
            seen.add(ms)
            rig.send(setpoint(0.5))

    rig.reactions.append(control)
    rig.arrive("tick", 4)
    rig.arrive("tick", 4)  # the same tick again (a duplicating link): not a tick to answer
    await settle()
    rig.reactions.clear()
    rig.arrive("tick", 8)
    await settle()
    assert rig.sent == ["noop", "HEARTBEAT", "setpoint 0.5", "noop"]


async def test_what_a_tick_causes_goes_out_before_its_answer_however_many_task_switches_it_takes():
    rig = Rig()
    rig.stepper.start()
    await settle()
    woken = asyncio.Event()

    async def sequence() -> None:  # a task that reacts to a tick through a chain of awaits, as the flight does
        await woken.wait()
        for _ in range(10):
            await asyncio.sleep(0)
        rig.send(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))

    task = asyncio.create_task(sequence())
    rig.reactions.append(lambda name, ms: (rig.send(setpoint(0.4)), woken.set()))
    rig.arrive("tick", 4)
    rig.arrive("tick", 8)  # already waiting: handled only once the first one's reactions are done
    await settle()
    await task
    assert rig.sent == ["noop", "COMMAND_LONG", "HEARTBEAT", "setpoint 0.4", "setpoint 0.4"]
    assert rig.handled == ["tick", "tick"]


async def test_a_setpoint_with_no_tick_waiting_goes_out_at_once():
    rig = Rig()
    rig.stepper.start()
    await settle()
    rig.send(setpoint(0.3))
    assert rig.sent == ["noop", "setpoint 0.3"]


async def test_heartbeats_and_timeouts_keep_to_the_vehicle_clock():
    rig = Rig()
    rig.stepper.start()
    await settle()
    never: asyncio.Future[None] = asyncio.get_running_loop().create_future()
    waiting = asyncio.create_task(rig.stepper.wait_for(never, 0.5))  # 500 ms of vehicle time
    for ms in range(20, 1020, 20):
        rig.arrive("tick", ms)
        await settle()
        if ms < 500:
            assert not waiting.done(), ms
        elif ms == 500:
            assert waiting.done()  # expired at the tick that reached the deadline, however long it took
    with pytest.raises(TimeoutError):
        await waiting
    assert rig.sent.count("HEARTBEAT") == 2  # vehicle seconds 0 and 1
    assert len([s for s in rig.sent if s == "noop"]) == 1 + 50
    done = asyncio.get_running_loop().create_future()
    done.set_result("ack")
    assert await rig.stepper.wait_for(done, 0.5) == "ack"


# -- the simulator's side -------------------------------------------------------------------------------------------


def test_lockstep_speed_is_strict_with_a_long_grace():
    clock = make_clock("lockstep")
    assert isinstance(clock, LockstepClock) and clock.strict and clock.stepping and clock.grace == STRICT_GRACE_S
    assert not make_clock("max").strict
    with pytest.raises(ValueError, match="'max' or 'lockstep'"):
        make_clock("fast")


class _Client(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.datagrams: asyncio.Queue[bytes] = asyncio.Queue()
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        self.datagrams.put_nowait(data)


def _ids(data: bytes) -> set[int]:
    parser = mavlink.MAVLink(None)
    return {m.get_msgId() for m in parser.parse_buffer(data) or []}


async def test_the_strict_simulator_holds_its_first_tick_and_then_every_sync_tick_for_the_answer():
    loop = asyncio.get_running_loop()
    transport, client = await loop.create_datagram_endpoint(_Client, local_addr=("127.0.0.1", 0))
    sim = Simulator(port=transport.get_extra_info("sockname")[1], local_port=0, speed="lockstep", warmup=1.0)
    await sim.start()
    try:
        first = await client.datagrams.get()
        assert mavlink.MAVLINK_MSG_ID_HEARTBEAT in _ids(first)
        await settle()
        # tick 0 ran (its telemetry went out, its physics ran) and nothing after it before the first answer
        assert sim._time_us == TICK_US and client.datagrams.empty()
        answer = setpoint(0.0).pack(CODEC)
        transport.sendto(answer, ("127.0.0.1", sim.local_port))
        # The warm-up's ticks carry no attitude and run without waiting; the first ATTITUDE_QUATERNION then waits.
        while mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION not in _ids(await client.datagrams.get()):
            pass
        held = sim._time_us
        await settle()
        assert sim._time_us == held and client.datagrams.empty()
        transport.sendto(answer, ("127.0.0.1", sim.local_port))
        await client.datagrams.get()
        assert sim._time_us > held
    finally:
        await sim.stop()
        transport.close()


async def test_while_the_first_tick_waits_the_heartbeat_goes_out_again_each_second():
    """A client that lost the first HEARTBEAT (a serial port flushed when opened, a client a moment late) is sent
    another one a second later, at the same held tick: nothing has been simulated that it could miss."""
    loop = asyncio.get_running_loop()
    transport, client = await loop.create_datagram_endpoint(_Client, local_addr=("127.0.0.1", 0))
    sim = Simulator(port=transport.get_extra_info("sockname")[1], local_port=0, speed="lockstep", warmup=1.0)
    await sim.start()
    try:
        assert mavlink.MAVLINK_MSG_ID_HEARTBEAT in _ids(await client.datagrams.get())  # "lost": not answered
        again = await asyncio.wait_for(client.datagrams.get(), 3.0)
        assert _ids(again) == {mavlink.MAVLINK_MSG_ID_HEARTBEAT} and sim._time_us == TICK_US
        transport.sendto(setpoint(0.0).pack(CODEC), ("127.0.0.1", sim.local_port))
        await client.datagrams.get()
        assert sim._time_us > TICK_US  # the answer, a second late, released the hold
    finally:
        await sim.stop()
        transport.close()


# -- the two together -----------------------------------------------------------------------------------------------


def _flight(log) -> list[object]:
    """What the vehicle did and the app sent, with every wall-clock stamp left out (the counters of the link hold
    the app's heartbeats, sent on the wall clock)."""
    kept = []
    for r in open_log(log).records():
        if isinstance(r, MavlinkRecord) or (isinstance(r, EventRecord) and r.kind == EventKind.COUNTERS):
            continue
        fields = dataclasses.asdict(r)
        for wall in ("log_time_ns", "latency_s", "rx_time"):
            fields.pop(wall, None)
        kept.append((type(r).__name__, fields))
    return kept


@pytest.mark.slow
def test_a_seed_gives_the_same_whole_flight_bit_for_bit_on_a_loaded_machine_with_a_child_process_and_with_connect(
    tmp_path, caplog, started
):
    """``offboard fly --speed max`` alone (the simulator in the app's event loop, UDP between the two); then, all at
    once on a machine loaded past its cores, the same again, the flight with the simulator a child process
    (:func:`offboard.flight.session.fly_plan` from the test, as a signed ``offboard fly --speed max`` flies), and
    ``offboard fly --connect URL --lockstep`` against ``sitl-stub --speed lockstep`` started by hand: one flight,
    record for record."""
    quiet, loaded, connected = tmp_path / "quiet", tmp_path / "loaded", tmp_path / "connected"
    quiet.mkdir(), loaded.mkdir(), connected.mkdir()
    plan = PLANS / "hover.toml"
    first = fly(quiet, plan, "--speed", "max", "--seed", "3")
    assert first.returncode == 0, first.stderr[-2000:]
    port = free_port()
    sim = [sys.executable, "-m", "sitl_stub", "--port", str(port), "--local-port", "0", "--speed", "lockstep"]
    sim_out = connected / "sim.txt"

    def start_sim() -> None:
        with sim_out.open("w") as out:
            started(subprocess.Popen([*sim, "--seed", "3"], stdout=out, stderr=subprocess.STDOUT))

    # each flight keeps about one core busy (in one process, or two taking turns): three flights and a busy loop on
    # every core but two are one more than the cores, and every flight is preempted at random
    # (a busy loop ends when its parent does, so a killed test leaves none)
    burn = "import os\nparent = os.getppid()\nwhile os.getppid() == parent: pass"
    burners = [started(subprocess.Popen([sys.executable, "-c", burn])) for _ in range((os.cpu_count() or 2) - 2)]
    child_log = tmp_path / "child.mcap"
    setup = FlightSetup(simulator=SimulatorOptions(speed="max", seed=3, in_process=False))
    try:
        with ThreadPoolExecutor(2) as threads:
            second = threads.submit(fly, loaded, plan, "--speed", "max", "--seed", "3", on_start=started)
            url = f"udpin://127.0.0.1:{port}"
            third = threads.submit(fly_connected, connected, plan, url, "--lockstep", started=started, then=start_sim)
            with caplog.at_level(logging.ERROR, logger="asyncio"):
                assert asyncio.run(fly_plan(load_plan(plan), child_log, setup)).completed
            second, third = second.result(), third.result()
    finally:
        for burner in burners:
            stop_process(burner)
    assert not caplog.records  # nothing left running into a closed log once the flight is over
    assert second.returncode == 0, second.stderr[-2000:]
    assert third.returncode == 0, third.stderr[-2000:]
    assert "real time" not in sim_out.read_text()  # the simulator never stopped stepping
    a, b, c, d = _flight(first.log), _flight(second.log), _flight(child_log), _flight(third.log)
    assert len(a) == len(b) == len(c) == len(d) and a == b and a == c and a == d
    assert first.summary["rms_position_error_m"] == second.summary["rms_position_error_m"]
    kinds = [fields["kind"] for name, fields in a if name == "EventRecord"]
    assert kinds[-2:] == [EventKind.DISARMED, EventKind.PLAN_COMPLETED]  # start to disarm, all of it in lockstep


@pytest.mark.slow
def test_a_bad_link_in_lockstep_gives_the_same_flight_for_the_same_seed(tmp_path):
    """Loss, latency and jitter each way (jitter reorders datagrams and releases two ticks' telemetry at once: each
    is answered, each answer counted), and the commands' retries on the vehicle's clock: flown twice, one flight."""
    faults = {"loss": "0.2", "latency": "20", "jitter": "8"}
    setup = FlightSetup(simulator=SimulatorOptions(speed="max", seed=5, faults=faults))
    flights = []
    for i in range(2):
        log = tmp_path / f"flight{i}.mcap"
        result = asyncio.run(fly_plan(load_plan(PLANS / "hover.toml"), log, setup))
        assert result.completed and not result.failsafes, result
        flights.append(_flight(log))
    assert flights[0] == flights[1]
    retried = [m for m in sent_messages(tmp_path / "flight0.mcap") if m.get_type() == "COMMAND_LONG" and m.confirmation]
    assert retried  # 20 % loss each way: some command was sent again, at the same tick both times
