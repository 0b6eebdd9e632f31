"""The simulator as one asyncio object: the plant, PX4's commander, the MAVLink endpoint, parameters, telemetry
streams and the clock.

    async with Simulator(port=14540, local_port=0, speed="max", vehicle=config, seed=0) as sim:
        print(sim.local_port)       # where the vehicle sends from (and listens)
        await sim.wait()            # runs until stopped (or until its task fails)

It talks as PX4's offboard link does (sysid 1 by default, compid 1; HEARTBEAT type 2, autopilot 12) and, with a
``gcs_port``, as PX4 SITL's ground-station link too: a second socket with the GCS stream rates, taking commands for
the same vehicle and acknowledging them there, while STATUSTEXTs go out on each link a ground station has been
heard on (a GCS HEARTBEAT), as PX4 v1.15 does. It answers as PX4's
``mavlink`` module (``mavlink_receiver.cpp``, ``handle_message_command_both``): a command whose target is not this
vehicle is acknowledged FAILED unless that target has been heard on the link (SITL forwards such commands, so they
are ignored); REQUEST_MESSAGE sends the message *before* its ACCEPTED; SET_MESSAGE_INTERVAL answers FAILED for
HEARTBEAT or an unknown message; commands neither the mavlink module nor the commander know are UNSUPPORTED.
TIMESYNC requests (``tc1 == 0``) are answered with the vehicle's time, PING requests (target 0/0) echoed.

Each control tick the commander runs on the estimate (:mod:`sitl_stub.estimator`; the truth with the estimator
off), as PX4's modes do, and chooses the plant's command, whose position setpoints are moved by the estimate's
error so that the plant's controller, which holds the truth, flies the estimate; the telemetry due goes out (of
the estimate), and the physics advances one tick; :mod:`sitl_stub.clock` paces the ticks. Messages are handled as
they arrive, against the state at the current tick. docs/simulator.md describes the warm-up, the links and the
estimator.

Only messages addressed to the vehicle act (PX4's rule): SET_ATTITUDE_TARGET, SET_MODE and the parameter protocol
for another system or component are ignored and counted as ``foreign``; the sender's own ids do not matter, except
that messages claiming to come from the vehicle itself (its sysid, compid 1) are ignored as PX4 ignores its own.

Link faults (``faults``) run on simulated time, so a 50 ms latency is 50 ms of the vehicle's time at any speed and in
lockstep; the flood limit (``flood_limit``) too. Both, and signing, are described in docs/faults.md.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import struct
import time
import zlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sitl_stub import commander, params, setpoint, streams
from sitl_stub.clock import DEFAULT_GRACE_S, TICK_S, TICK_US, LockstepClock, make_clock
from sitl_stub.commander import Mode, Result, Sample
from sitl_stub.estimator import Estimator
from sitl_stub.faults import ChannelStats, DuplexFaults
from sitl_stub.geo import GeoOrigin
from sitl_stub.mavlink_io import DEFAULT_FLOOD_LIMIT, Endpoint, FloodLimit, LinkCounters
from sitl_stub.plant import Plant, PositionCommand
from sitl_stub.rigid_body import BodyState
from sitl_stub.signing import LinkSigning
from sitl_stub.vehicle import VehicleConfig

SYSID = 1
"""The default MAV_SYS_ID (PX4 SITL instance 0; instance N is N + 1)."""
COMPID = 1
REMOTE_HOST = "127.0.0.1"
LOCKSTEP_MESSAGE = mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION

CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
CMD_REQUEST_PROTOCOL_VERSION = 519
CMD_GET_HOME_POSITION = 410
CMD_REQUEST_FLIGHT_INFORMATION = 528
CMD_SET_MESSAGE_INTERVAL = 511
CMD_GET_MESSAGE_INTERVAL = 510
CMD_INJECT_FAILURE = 420
# Legacy requests for one message: the message id they stand for (PROTOCOL_VERSION and FLIGHT_INFORMATION are not
# in the bundled dialect, so those requests are DENIED as PX4 does for a message it cannot send).
_LEGACY_REQUESTS = {
    CMD_REQUEST_AUTOPILOT_CAPABILITIES: mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    CMD_GET_HOME_POSITION: mavlink.MAVLINK_MSG_ID_HOME_POSITION,
    CMD_REQUEST_PROTOCOL_VERSION: 300,
    CMD_REQUEST_FLIGHT_INFORMATION: 264,
}
_BROADCAST_COMMANDS = frozenset({CMD_REQUEST_AUTOPILOT_CAPABILITIES, CMD_REQUEST_PROTOCOL_VERSION})
_GLOBAL_RELATIVE_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
_INT32_MAX = 2**31 - 1
_HASH_PARAM = "_HASH_CHECK"
_STATUSTEXT_LEN = 50
_THRUST_BODY = struct.Struct("<3f")
_NAN = math.nan
_SET_ATTITUDE_TARGET = mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
_TARGET_OFFSET = 36  # of target_system in SET_ATTITUDE_TARGET's payload; target_component follows


@dataclass(slots=True)
class SimCounters:
    """What the simulator did with the messages it received."""

    setpoints: int = 0  # SET_ATTITUDE_TARGETs addressed to the vehicle
    commands: int = 0  # COMMAND_LONG/INT addressed to the vehicle
    foreign: int = 0  # messages for another system or component, ignored


def _text(value: bytes | str) -> str:
    if isinstance(value, bytes):
        value = value.decode("ascii", "replace")
    return value.rstrip("\x00")


def carries_setpoint(data: bytes, sysid: int = SYSID) -> bool:
    """Whether a datagram holds a whole SET_ATTITUDE_TARGET for vehicle ``sysid``, judged from the frame headers and the
    target bytes alone (no checksum or signature): lockstep pacing on arrival, ahead of the link faults. MAVLink 2
    drops trailing zero bytes of a payload, so a target byte past the payload's length reads 0."""
    i, n = 0, len(data)
    while i < n:
        magic = data[i]
        if magic == mavlink.PROTOCOL_MARKER_V2 and i + 10 <= n:
            msg_id = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            start, length = i + 10, data[i + 1]
            end = start + length + 2 + (13 if data[i + 2] & mavlink.MAVLINK_IFLAG_SIGNED else 0)
        elif magic == mavlink.PROTOCOL_MARKER_V1 and i + 6 <= n:
            msg_id, start, length = data[i + 5], i + 6, data[i + 1]
            end = start + length + 2
        else:
            i += 1
            continue
        if end > n:
            return False  # a frame cut off by the datagram's end
        if msg_id == _SET_ATTITUDE_TARGET:
            at = start + _TARGET_OFFSET
            system = data[at] if length > _TARGET_OFFSET else 0
            component = data[at + 1] if length > _TARGET_OFFSET + 1 else 0
            if system in (0, sysid) and component in (0, COMPID):
                return True
        i = end
    return False


def _thrust_body(msg: mavlink.MAVLink_message) -> tuple[float, float, float]:
    """SET_ATTITUDE_TARGET's ``thrust_body`` extension, which the bundled dialect does not decode (zero if absent)."""
    buf = msg.get_msgbuf()
    if buf[0] != mavlink.PROTOCOL_MARKER_V2 or buf[1] <= 39:
        return (0.0, 0.0, 0.0)
    payload = bytes(buf[10 : 10 + buf[1]]).ljust(51, b"\x00")
    return _THRUST_BODY.unpack_from(payload, 39)


class _Link:
    """One MAVLink link of the vehicle: its UDP endpoint, whose messages go to ``handle`` with this link (so replies
    go back the way the request came), the schedule of the streams it gets, and whether a ground station (a GCS
    heartbeat) has been heard on it: PX4 v1.15 sends STATUSTEXT only to such links (measured: an onboard peer that
    never sent one gets no text, not even a refusal's)."""

    __slots__ = ("endpoint", "gcs_heard", "schedule")

    def __init__(
        self,
        remote: tuple[str, int],
        sysid: int,
        handle: Callable[[mavlink.MAVLink_message, _Link], None],
        *,
        gcs: bool,
        **endpoint_options: Any,
    ) -> None:
        self.schedule = streams.Schedule(TICK_US, gcs=gcs)
        self.gcs_heard = False
        self.endpoint = Endpoint(remote, lambda msg, addr: handle(msg, self), sysid, COMPID, **endpoint_options)

    def send(self, messages: Iterable[mavlink.MAVLink_message]) -> None:
        self.endpoint.send(messages)

    def texts(self, texts: list[mavlink.MAVLink_message]) -> list[mavlink.MAVLink_message]:
        """The STATUSTEXTs this link gets of ``texts``."""
        return texts if self.gcs_heard else []


class Simulator:
    """A PX4-like vehicle on UDP. ``speed`` is a real-time factor or ``"max"`` (lockstep, :mod:`sitl_stub.clock`);
    ``local_port`` 0 takes any free port; ``signing_key`` (32 bytes) turns on MAVLink 2 signing; ``faults`` makes the
    link bad, drawing from ``seed``; ``flood_limit`` (None: none) caps the parsing each source may cause.

    ``sysid`` is the vehicle's MAV_SYS_ID (PX4 SITL instance N: N + 1). ``gcs_port`` adds PX4's ground-station link:
    a second socket (``gcs_local_port``, 0 = any free port) sending the GCS streams to ``gcs_port`` until a ground
    station is heard, and taking commands there (acknowledged there) for the same vehicle; no faults or lockstep on
    it. ``warmup`` s of simulated time pass before the pre-arm checks can pass (:mod:`sitl_stub.commander`).
    ``failsafes`` are ``(t, mode)`` pairs: at simulated time ``t`` a failsafe switches the armed vehicle to ``mode``
    (Hold, Return or Land, :func:`sitl_stub.commander.inject_failsafe`)."""

    def __init__(
        self,
        port: int = 14540,
        local_port: int = 14580,
        speed: float | str = 1.0,
        vehicle: VehicleConfig | None = None,
        seed: int = 0,
        *,
        host: str = "127.0.0.1",
        origin: GeoOrigin | None = None,
        lockstep_message: int = LOCKSTEP_MESSAGE,
        lockstep_grace: float = DEFAULT_GRACE_S,
        idle_speed: float = 1.0,
        signing_key: bytes | None = None,
        faults: DuplexFaults | None = None,
        flood_limit: FloodLimit | None = DEFAULT_FLOOD_LIMIT,
        sysid: int = SYSID,
        gcs_port: int | None = None,
        gcs_local_port: int = 0,
        warmup: float = 0.0,
        failsafes: Iterable[tuple[float, Mode]] = (),
    ) -> None:
        ports = (("port", port, 1), ("local port", local_port, 0), ("GCS local port", gcs_local_port, 0))
        if gcs_port is not None:
            ports += (("GCS port", gcs_port, 1),)
        for name, value, lowest in ports:
            if not lowest <= value < 65536:
                raise ValueError(f"{name} must be {lowest}..65535, got {value}")
        if not 1 <= sysid <= 255:
            raise ValueError(f"system id must be 1..255, got {sysid}")
        if not 0.0 <= warmup < math.inf:
            raise ValueError(f"warm-up must be a finite number of seconds >= 0, got {warmup}")
        if lockstep_message not in streams.BY_ID:
            raise ValueError(f"lockstep message {lockstep_message} is not a stream the stub sends")
        self._failsafes: list[tuple[int, Mode]] = []  # (µs, mode), soonest first
        for t, mode in sorted(failsafes, key=lambda f: f[0]):
            if mode not in commander.FAILSAFE_MODES or not 0.0 <= t < math.inf:
                raise ValueError(f"a failsafe needs a time >= 0 and Hold, Return or Land, got {t} {mode.label}")
            self._failsafes.append((round(t * 1e6), mode))
        self.port = port
        self.seed = seed
        self.sysid = sysid
        self._host = host
        self._requested_local_port = local_port
        self._requested_gcs_local_port = gcs_local_port
        self._clock = make_clock(speed, lockstep_grace, idle_speed)
        self._lockstep_id = lockstep_message
        self._vehicle = vehicle or VehicleConfig()
        self._origin = origin or GeoOrigin()
        self._plant = Plant(self._vehicle, seed)
        estimator = self._vehicle.estimator
        self._estimator = Estimator(estimator, seed, warmup) if estimator.enabled else None
        self._estimate = self._plant.state
        self._params = params.Params.defaults(self._vehicle, commander.Settings()).with_sysid(sysid)
        self._settings = self._params.settings(commander.Settings())
        self._fwdextsp = True
        self._failure_injection = False
        self._time_us = 0
        self._epoch_us = int(time.time() * 1e6)
        self._commander = commander.boot(self._settings, self._origin, self._sample(), ready_at=warmup)
        self._attitude_at_us = round(max(0.0, warmup - streams.ATTITUDE_LEAD_S) * 1e6)
        self._seen: set[tuple[int, int]] = set()
        self.counters = SimCounters()
        self._text_id = 0
        # With uplink faults a setpoint may arrive late or never: lockstep pacing then takes it as it reaches the
        # socket, and its effect comes whenever the faulty link delivers it.
        self._answer_on_arrival = faults is not None and faults.uplink.active
        common = {"clock": self._sim_time, "seed": seed, "flood_limit": flood_limit}
        self._onboard = _Link(
            (REMOTE_HOST, port),
            sysid,
            self._on_message,
            gcs=False,
            signing=None if signing_key is None else LinkSigning(signing_key),
            faults=faults,
            on_arrival=self._on_arrival if self._answer_on_arrival else None,
            **common,
        )
        self._endpoint = self._onboard.endpoint
        self._gcs: _Link | None = None
        if gcs_port is not None:
            self._gcs = _Link(
                (REMOTE_HOST, gcs_port),
                sysid,
                self._on_message,
                gcs=True,
                signing=None if signing_key is None else LinkSigning(signing_key),
                **common,
            )
        self._links = (self._onboard,) if self._gcs is None else (self._onboard, self._gcs)
        self._task: asyncio.Task[None] | None = None
        self._handlers = {
            mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: self._on_set_attitude_target,
            mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: self._on_set_position_target_local_ned,
            mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT: self._on_set_position_target_global_int,
            mavlink.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command_long,
            mavlink.MAVLINK_MSG_ID_COMMAND_INT: self._on_command_int,
            mavlink.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_param_request_list,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._on_param_request_read,
            mavlink.MAVLINK_MSG_ID_PARAM_SET: self._on_param_set,
            mavlink.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync,
            mavlink.MAVLINK_MSG_ID_PING: self._on_ping,
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._on_heartbeat,
            mavlink.MAVLINK_MSG_ID_MANUAL_CONTROL: self._on_manual_control,
        }

    # --- lifecycle -----------------------------------------------------------------------------------------------
    async def start(self) -> None:
        """Bind the sockets and start simulating (the first HEARTBEAT goes out at once). An ``OSError`` from binding
        has the address it could not bind as its ``filename``."""
        await self._open(self._onboard, self._requested_local_port)
        if self._gcs is not None:
            try:
                await self._open(self._gcs, self._requested_gcs_local_port)
            except BaseException:
                self._endpoint.close()
                raise
        if isinstance(self._clock, LockstepClock):
            self._clock.poll = self._endpoint.poll
            self._clock.sent_any = lambda: self._endpoint.heartbeat_out
            self._clock.remind = lambda: self._endpoint.send([streams.heartbeat(self.telemetry())])
        self._task = asyncio.get_running_loop().create_task(self._run(), name="sitl-stub")

    async def _open(self, link: _Link, port: int) -> None:
        try:
            await link.endpoint.open(self._host, port)
        except OSError as e:
            raise OSError(e.errno, e.strerror, f"{self._host}:{port}") from e

    async def stop(self) -> None:
        """Stop simulating and close the sockets."""
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        for link in self._links:
            link.endpoint.close()

    async def wait(self) -> None:
        """Run until :meth:`stop` (returns) or a failure of the simulation (raises it)."""
        assert self._task is not None, "simulator not started"
        with contextlib.suppress(asyncio.CancelledError):
            await asyncio.shield(self._task)

    def inject(self, data: bytes, addr: tuple[str, int] = (REMOTE_HOST, 0)) -> None:
        """Handle ``data`` as a datagram from ``addr`` arriving now (flood limit, faults and all), without a socket:
        an in-process client, e.g. a fuzzer. Replies are dropped until :meth:`start`."""
        self._endpoint.datagram_received(data, addr)

    def step(self, ticks: int = 1) -> None:
        """Run ``ticks`` control ticks at once, unpaced, in a simulator that is not started (in-process use)."""
        if self._task is not None:
            raise RuntimeError("step() is for a simulator that is not started; a started one runs by itself")
        for _ in range(ticks):
            self._tick()

    async def __aenter__(self) -> Simulator:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    # --- observation ---------------------------------------------------------------------------------------------
    @property
    def local_port(self) -> int:
        return self._endpoint.local_address[1]

    @property
    def peer(self) -> tuple[str, int] | None:
        """The client's address once it has been heard."""
        return self._endpoint.peer

    @property
    def gcs_port(self) -> int | None:
        """Where the ground-station link sends until a ground station is heard (None: no such link)."""
        return None if self._gcs is None else self._gcs.endpoint.remote[1]

    @property
    def gcs_local_port(self) -> int | None:
        """The ground-station link's own port, once started (None: no such link)."""
        return None if self._gcs is None else self._gcs.endpoint.local_address[1]

    @property
    def time_s(self) -> float:
        """Simulated seconds since boot."""
        return self._time_us * 1e-6

    @property
    def origin(self) -> GeoOrigin:
        """Where the local NED frame's origin is on the globe."""
        return self._origin

    @property
    def commander(self) -> commander.Commander:
        return self._commander

    @property
    def plant(self) -> Plant:
        """The simulated vehicle; its ``state`` is the truth."""
        return self._plant

    @property
    def estimate(self) -> BodyState:
        """The state the telemetry reports at the current tick: the truth, or the estimator's view of it."""
        return self._estimate if self._estimator is not None else self._plant.state

    @property
    def link_counters(self) -> LinkCounters:
        """What the link read, parsed, refused and sent (:class:`sitl_stub.mavlink_io.LinkCounters`)."""
        return self._endpoint.counters

    @property
    def fault_stats(self) -> tuple[ChannelStats, ChannelStats] | None:
        """``(uplink, downlink)`` counters of the link faults, or None when the link has none."""
        return self._endpoint.fault_stats

    @property
    def stepping(self) -> bool:
        """Lockstep with a stepping client right now."""
        return isinstance(self._clock, LockstepClock) and self._clock.stepping

    # --- the tick ------------------------------------------------------------------------------------------------
    async def _run(self) -> None:
        end_tick = self._clock.end_tick
        while True:
            await end_tick(self._tick())

    def _sim_time(self) -> float:
        return self._time_us * 1e-6

    def _tick(self) -> int:
        """One control tick; returns how many datagrams carrying the lockstep message left the socket (with downlink
        faults, at a tick other than the one that sent them, or none)."""
        now_us = self._time_us
        plant = self._plant
        endpoint = self._endpoint
        endpoint.service()
        gcs = self._gcs
        if gcs is not None:
            gcs.endpoint.service()
        sample = self._sample()
        c, notices = commander.update(self._commander, sample)
        failsafes = self._failsafes
        while failsafes and failsafes[0][0] <= now_us:
            c, more = commander.inject_failsafe(c, failsafes.pop(0)[1], sample)
            notices += more
        self._commander = c
        command = commander.plant_command(c, sample)
        if self._estimator is not None and isinstance(command, PositionCommand):
            command = _on_the_estimate(command, self._estimator)
        if command is not plant.command:
            plant.set_command(command)
        if self._estimator is not None:
            self._estimate = self._estimator.step(sample.t, plant.state)
        texts = [m for n in notices for m in self._statustext(*n)] if notices else []
        due = self._onboard.schedule.due(now_us)
        blind = now_us < self._attitude_at_us
        if blind:
            due = [s for s in due if s.msg_id not in streams.NEED_ATTITUDE]
        tel = None
        if due or texts:
            out = self._onboard.texts(texts)
            tel = self.telemetry()
            lockstep_id = self._lockstep_id
            sync = False
            for stream in due:
                out.append(stream.encode(tel))
                sync = sync or stream.msg_id == lockstep_id
            endpoint.send(out, mark=sync)
        if gcs is not None:
            gcs_due = gcs.schedule.due(now_us)
            if blind:
                gcs_due = [s for s in gcs_due if s.msg_id not in streams.NEED_ATTITUDE]
            if gcs_due or texts:
                tel = tel or self.telemetry()
                gcs.send([*gcs.texts(texts), *(stream.encode(tel) for stream in gcs_due)])
        plant.advance(TICK_S)
        self._time_us = now_us + TICK_US
        return endpoint.take_marked()

    def _sample(self) -> Sample:
        """What the commander sees: the estimate's position and velocity (as PX4's modes do), the true contact."""
        p, e = self._plant, self.estimate
        return Sample(self._time_us * 1e-6, e.p, e.v, e.q, p.on_ground, p.attitude_setpoint_q, p.thrust_setpoint)

    def telemetry(self) -> streams.Telemetry:
        """What the vehicle reports now: the input of every message it sends (:class:`sitl_stub.streams.Telemetry`)."""
        p = self._plant
        return streams.Telemetry(
            self._time_us,
            self.estimate,
            p.state,
            p.acceleration_ned,
            p.specific_force_frd,
            self._commander,
            p.attitude_setpoint_q,
            p.rates_setpoint,
            p.thrust_setpoint,
            self._origin,
            self._epoch_us,
            0 if self._estimator is None else self._estimator.reset_counter,
            p.motor_commands,
        )

    # --- receiving -----------------------------------------------------------------------------------------------
    def _on_arrival(self, data: bytes) -> None:
        if carries_setpoint(data, self.sysid):
            self._clock.answer()

    def _on_message(self, msg: mavlink.MAVLink_message, link: _Link) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src == (self.sysid, COMPID):
            return  # our own messages looped back
        self._seen.add(src)
        handler = self._handlers.get(msg.get_msgId())
        if handler is not None:
            handler(msg, src, link)

    def _addressed(self, target_system: int, target_component: int) -> bool:
        """Whether a message is for this vehicle (PX4: its sysid and its compid or 0)."""
        if target_system == self.sysid and target_component in (COMPID, 0):
            return True
        self.counters.foreign += 1
        return False

    def _for_us(self, msg: mavlink.MAVLink_message) -> bool:
        """Whether a setpoint message is addressed to this vehicle (or to all), counted either way."""
        if msg.target_system not in (0, self.sysid) or msg.target_component not in (0, COMPID):
            self.counters.foreign += 1
            return False
        self.counters.setpoints += 1
        return True

    def _on_set_attitude_target(self, msg: mavlink.MAVLink_message, src: tuple[int, int], link: _Link) -> None:
        if not self._for_us(msg):
            return
        if not self._answer_on_arrival:
            self._clock.answer()
        if not self._fwdextsp:
            return
        rates = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
        sp = setpoint.decode(msg.type_mask, tuple(msg.q), rates, msg.thrust, _thrust_body(msg))
        self._commander = commander.on_setpoint(self._commander, sp, self._time_us * 1e-6)

    def _on_set_position_target_local_ned(
        self, msg: mavlink.MAVLink_message, src: tuple[int, int], link: _Link
    ) -> None:
        if not self._for_us(msg) or not self._fwdextsp:
            return
        sp = setpoint.decode_position_target(
            msg.coordinate_frame,
            msg.type_mask,
            (msg.x, msg.y, msg.z),
            (msg.vx, msg.vy, msg.vz),
            (msg.afx, msg.afy, msg.afz),
            msg.yaw,
            msg.yaw_rate,
            self.estimate.q,
        )
        self._on_position_target(sp)

    def _on_set_position_target_global_int(
        self, msg: mavlink.MAVLink_message, src: tuple[int, int], link: _Link
    ) -> None:
        if not self._for_us(msg) or not self._fwdextsp:
            return
        sp = setpoint.decode_position_target_global(
            msg.coordinate_frame,
            msg.type_mask,
            (msg.lat_int, msg.lon_int),
            msg.alt,
            (msg.vx, msg.vy, msg.vz),
            (msg.afx, msg.afy, msg.afz),
            msg.yaw,
            msg.yaw_rate,
            self._origin,  # PX4's EKF has its origin within seconds of boot, long before it is ready
            self._origin.alt - self._commander.home[2],
        )
        self._on_position_target(sp)

    def _on_position_target(self, sp: setpoint.OffboardSetpoint) -> None:
        """A decoded position target: PX4's refusal said on every link a ground station was heard on, or the
        setpoint to the commander."""
        if sp.refusal is not None:
            texts = self._statustext(mavlink.MAV_SEVERITY_CRITICAL, sp.refusal + "\t")
            for each in self._links:
                each.send(each.texts(texts))
            return
        self._commander = commander.on_setpoint(self._commander, sp, self._time_us * 1e-6)

    def _on_heartbeat(self, msg: mavlink.MAVLink_message, src: tuple[int, int], link: _Link) -> None:
        if msg.type == mavlink.MAV_TYPE_GCS:
            link.gcs_heard = True

    def _on_manual_control(self, msg: mavlink.MAVLink_message, src: tuple[int, int], link: _Link) -> None:
        if msg.target == self.sysid:
            self._commander = commander.on_manual_control(self._commander, self._time_us * 1e-6)
        else:
            self.counters.foreign += 1

    def _on_set_mode(self, msg: mavlink.MAVLink_message, src: tuple[int, int], link: _Link) -> None:
        if msg.target_system != self.sysid:
            self.counters.foreign += 1
            return
        self._commander, result = commander.set_mode_message(
            self._commander, msg.base_mode, msg.custom_mode, self._sample()
        )
        link.send([self._ack(commander.CMD_DO_SET_MODE, result, src)])

    def _on_command_long(self, msg: mavlink.MAVLink_message, src: tuple[int, int], link: _Link) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._on_command(msg.command, p, msg.target_system, msg.target_component, src, link)

    def _on_command_int(self, msg: mavlink.MAVLink_message, src: tuple[int, int], link: _Link) -> None:
        x = _NAN if msg.x == _INT32_MAX else msg.x * 1e-7
        y = _NAN if msg.y == _INT32_MAX else msg.y * 1e-7
        z = msg.z
        if msg.frame in _GLOBAL_RELATIVE_FRAMES:
            z += self._origin.alt - self._commander.home[2]
        p = (msg.param1, msg.param2, msg.param3, msg.param4, x, y, z)
        self._on_command(msg.command, p, msg.target_system, msg.target_component, src, link)

    def _on_command(
        self,
        command: int,
        p: tuple[float, ...],
        target_system: int,
        target_component: int,
        src: tuple[int, int],
        link: _Link,
    ) -> None:
        broadcast = command in _BROADCAST_COMMANDS
        if not (target_system == self.sysid or (broadcast and target_system == 0)) or not (
            broadcast or target_component in (COMPID, 0)
        ):
            if (target_system, target_component) in self._seen:
                self.counters.foreign += 1  # forwarded in PX4 SITL, so not for us to answer
            else:
                link.send([self._ack(command, Result.FAILED, src)])
            return
        self.counters.commands += 1
        out, result = self._execute(command, p, link)
        if result is not None:
            out.append(self._ack(command, result, src))
        link.send(out)

    def _execute(
        self, command: int, p: tuple[float, ...], link: _Link
    ) -> tuple[list[mavlink.MAVLink_message], Result | None]:
        """Messages to send back on ``link`` and the MAV_RESULT (None: no ack) for a command addressed to the vehicle;
        STATUSTEXTs the command causes go out on every link."""
        if command == CMD_REQUEST_MESSAGE:
            return self._request_message(round(p[0]) if math.isfinite(p[0]) else -1)
        if command in _LEGACY_REQUESTS:
            return self._request_message(_LEGACY_REQUESTS[command])
        if command == CMD_SET_MESSAGE_INTERVAL:
            msg_id = round(p[0]) if math.isfinite(p[0]) else -1
            ok = link.schedule.set_interval(msg_id, p[1], self._time_us)
            return [], Result.ACCEPTED if ok else Result.FAILED
        if command == CMD_GET_MESSAGE_INTERVAL:
            msg_id = round(p[0]) if math.isfinite(p[0]) else -1
            reply = mavlink.MAVLink_message_interval_message(msg_id & 0xFFFF, link.schedule.interval_us(msg_id))
            return [reply], Result.ACCEPTED
        if command == CMD_INJECT_FAILURE:
            return [], Result.UNSUPPORTED if self._failure_injection else Result.DENIED
        if command in commander.COMMANDS:
            self._commander, result, notices = commander.handle_command(self._commander, command, p, self._sample())
            texts = [m for n in notices for m in self._statustext(*n)]
            if texts:
                for other in self._links:
                    if other is not link and other.gcs_heard:
                        other.send(texts)
            return link.texts(texts), result
        return [], Result.UNSUPPORTED

    def _request_message(self, msg_id: int) -> tuple[list[mavlink.MAVLink_message], Result]:
        stream = streams.BY_ID.get(msg_id)
        if stream is None:
            return [], Result.DENIED
        return [stream.encode(self.telemetry())], Result.ACCEPTED

    def _statustext(self, severity: int, text: str) -> list[mavlink.MAVLink_message]:
        """STATUSTEXT, in 50-character chunks sharing an id when longer (a chunk shorter than 50 ends the text)."""
        data = text.encode("ascii", "replace")
        if len(data) <= _STATUSTEXT_LEN:
            return [mavlink.MAVLink_statustext_message(severity, data, 0, 0)]
        self._text_id = self._text_id % 0xFFFF + 1
        chunks = [data[i : i + _STATUSTEXT_LEN] for i in range(0, len(data), _STATUSTEXT_LEN)]
        if len(chunks[-1]) == _STATUSTEXT_LEN:
            chunks.append(b"")
        return [mavlink.MAVLink_statustext_message(severity, c, self._text_id, i) for i, c in enumerate(chunks)]

    @staticmethod
    def _ack(command: int, result: Result, src: tuple[int, int]) -> mavlink.MAVLink_message:
        return mavlink.MAVLink_command_ack_message(command, int(result), 0, 0, src[0], src[1])

    def _on_timesync(self, msg: mavlink.MAVLink_message, src: tuple[int, int], link: _Link) -> None:
        if msg.tc1 == 0:
            link.send([mavlink.MAVLink_timesync_message(self._time_us * 1000, msg.ts1)])

    def _on_ping(self, msg: mavlink.MAVLink_message, src: tuple[int, int], link: _Link) -> None:
        if msg.target_system == 0 and msg.target_component == 0:
            link.send([mavlink.MAVLink_ping_message(msg.time_usec, msg.seq, src[0], src[1])])

    # --- parameters ----------------------------------------------------------------------------------------------
    def _param_value(self, index: int) -> mavlink.MAVLink_message:
        spec = params.SPECS[index]
        value = params.encode_value(self._params.values[index], spec.type)
        return mavlink.MAVLink_param_value_message(
            spec.name.encode("ascii"), value, int(spec.type), len(self._params), index
        )

    def _param_hash(self) -> mavlink.MAVLink_message:
        """PX4's ``_HASH_CHECK`` pseudo-parameter: a CRC32 of every name and value, so a GCS can reuse a cache."""
        crc = 0
        for spec, value in zip(params.SPECS, self._params.values, strict=True):
            crc = zlib.crc32(spec.name.encode("ascii"), crc)
            crc = zlib.crc32(struct.pack("<f", params.encode_value(value, spec.type)), crc)
        as_float = struct.unpack("<f", struct.pack("<I", crc))[0]
        return mavlink.MAVLink_param_value_message(
            _HASH_PARAM.encode("ascii"), as_float, mavlink.MAV_PARAM_TYPE_UINT32, len(self._params), 0xFFFF
        )  # PX4 writes index -1 into the uint16

    def _on_param_request_list(self, msg: mavlink.MAVLink_message, src: tuple[int, int], link: _Link) -> None:
        if self._addressed(msg.target_system, msg.target_component):
            link.send([self._param_hash()] + [self._param_value(i) for i in range(len(self._params))])

    def _on_param_request_read(self, msg: mavlink.MAVLink_message, src: tuple[int, int], link: _Link) -> None:
        if not self._addressed(msg.target_system, msg.target_component):
            return
        if msg.param_index >= 0:
            if msg.param_index < len(self._params):
                link.send([self._param_value(msg.param_index)])
            else:
                link.send(
                    link.texts(self._statustext(mavlink.MAV_SEVERITY_INFO, f"[pm] unknown param ID: {msg.param_index}"))
                )
            return
        name = _text(msg.param_id)
        if name == _HASH_PARAM:
            link.send([self._param_hash()])
            return
        index = self._params.index(name)
        if index is not None:  # PX4 says nothing about an unknown name
            link.send([self._param_value(index)])

    def _on_param_set(self, msg: mavlink.MAVLink_message, src: tuple[int, int], link: _Link) -> None:
        if not self._addressed(msg.target_system, msg.target_component):
            return
        name = _text(msg.param_id)
        if name == _HASH_PARAM:
            return
        index = self._params.index(name)
        if index is None:
            link.send(link.texts(self._statustext(mavlink.MAV_SEVERITY_INFO, f"[pm] unknown param: {name}")))
            return
        spec = params.SPECS[index]
        value = params.decode_value(msg.param_value, spec.type)
        problem = params.invalid_reason(spec, value)
        if problem is None and spec.vehicle is not None and self._commander.armed:
            problem = "only while disarmed"
        if problem is not None:
            text = link.texts(self._statustext(mavlink.MAV_SEVERITY_WARNING, f"{name}: {problem}"))
            link.send([*text, self._param_value(index)])
            return
        self._params = self._params.with_value(index, value)
        self._apply(spec)
        link.send([self._param_value(index)])

    def _apply(self, spec: params.ParamSpec) -> None:
        """Make a changed parameter take effect."""
        if spec.setting is not None:
            self._settings = self._params.settings(commander.Settings())
            self._commander = commander.reconfigure(self._commander, self._settings)
        if spec.vehicle is not None:
            config = self._params.vehicle(self._vehicle)
            if config != self._plant.config:
                self._plant = Plant(config, self.seed, initial_state=self._plant.state)
        self._fwdextsp = self._params.get("MAV_FWDEXTSP") != 0.0
        self._failure_injection = self._params.get("SYS_FAILURE_EN") != 0.0


def _on_the_estimate(command: PositionCommand, estimator: Estimator) -> PositionCommand:
    """PX4's position controller holds the *estimate* on the setpoint; the plant's controller holds the truth, so
    the setpoint is moved by the estimate's error (velocity feed-forward likewise, NaN meaning none)."""
    dp, dv = estimator.position_error, estimator.velocity_error
    p, v = command.position, command.velocity
    return PositionCommand(
        (p[0] - dp[0], p[1] - dp[1], p[2] - dp[2]),
        tuple(  # type: ignore[arg-type]
            math.nan if x != x and y != y else (0.0 if x != x else x) - d  # an axis with neither stays free
            for x, y, d in zip(v, p, dv, strict=True)
        ),
        command.yaw,
        command.acceleration,
        command.yaw_rate,
    )
