"""Records a flight into one MCAP file, at a few microseconds per message, from the control loop itself.

Each recording method encodes its record at once (the binary channels of :mod:`offboard.log.schema`, a struct
pack each) and hands it to ``foxglove-sdk``'s MCAP writer, native code that builds and compresses the chunks. So
the data a call records are the values at the call, nothing waits in a queue, and a KeyboardInterrupt can never tear
a message (a signal handler runs between two calls, never inside one). Record after the setpoint is out: the
recorder's cost then never delays a command.

Durability: every ``flush_interval_s`` (1 s, on the recorder's clock) the current chunk is finished and written,
and the file is fsynced on a thread of its own (a slow card never stalls the loop), so a crash (kill -9, power loss)
loses at most about that much; the reader recovers everything before it. ``close()`` (or leaving the ``with``
block, also through KeyboardInterrupt or SystemExit, or the interpreter's exit) writes the summary and footer.

A recorder that cannot write (disk full) stops recording and lets the flight go on: the error is raised by
``close()``, never by a control-loop call. A record that cannot be encoded (a programming error upstream) is left
out, counted, and reported by ``close()`` as a warning.

Call the recording methods from one thread (the event loop's).
"""

from __future__ import annotations

import atexit
import contextlib
import dataclasses
import json
import logging
import math
import os
import platform
import re
import struct
import threading
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from datetime import UTC, datetime
from importlib.metadata import version as _version
from pathlib import Path
from typing import Any, ClassVar, Protocol

import foxglove
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from offboard import __version__
from offboard.control.lee import ControlOutput
from offboard.control.thrust import HoverThrustTracker
from offboard.geometry import Quat, Vec3, yaw_to_quat
from offboard.log import schema, views
from offboard.log.codec import MESSAGE_ENCODING, SCHEMA_ENCODING
from offboard.log.schema import EventKind, LogError
from offboard.reference import AttitudePoint, TrajectoryPoint
from offboard.state import RigidBodyState

Clock = Callable[[], float]

_CHUNK_SIZE = 128 << 10  # ~0.3 s of flight
_VIEW_PERIOD_NS = 20_000_000  # the 3-D view channels at <= 50 Hz: smooth to the eye, a fifth of the messages
_MEDIA_TYPES = {".toml": "application/toml", ".plan": "application/json", ".json": "application/json"}
# What encoding a malformed record raises (a wrong-sized tuple, a non-number): it is left out and counted.
_MALFORMED = (struct.error, TypeError, ValueError, AttributeError, IndexError, ArithmeticError)


class _SdkErrors(logging.Handler):
    """The SDK says why a write failed (the OS's words) only through Python logging, once per failed call, while
    its exception says "I/O error": this keeps the latest such line for the recorder's one-line error, and keeps
    them all off the user's terminal."""

    _OS_MESSAGE = re.compile(r'message: "([^"]+)"')

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.latest = ""

    def emit(self, record: logging.LogRecord) -> None:
        found = self._OS_MESSAGE.search(record.getMessage())
        if found:
            self.latest = found.group(1)


_SDK_ERRORS = _SdkErrors()
for _name in ("foxglove", "foxglove_py"):
    _logger = logging.getLogger(_name)
    _logger.addHandler(_SDK_ERRORS)
    _logger.propagate = False


class SetpointLike(Protocol):
    """What :meth:`Recorder.step` reads of a setpoint (``offboard.control.setpoint``'s have ``q`` or ``rates``)."""

    TYPE_MASK: ClassVar[int]
    thrust: float


class LinkFrame(Protocol):
    """What :meth:`Recorder.frame` reads (``offboard.link.transport.Frame`` has these fields)."""

    time: float
    direction: str
    data: bytes


_LEVEL: Quat = (1.0, 0.0, 0.0, 0.0)
_ZERO3: Vec3 = (0.0, 0.0, 0.0)


def _flatten(prefix: str, value: Any, out: dict[str, str]) -> None:
    if isinstance(value, Mapping):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    else:
        out[prefix] = value if isinstance(value, str) else json.dumps(value, default=str)


def _as_mapping(value: object) -> Mapping[str, Any]:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    if isinstance(value, Mapping):
        return value
    raise TypeError(f"settings must be dataclasses or mappings, not {type(value).__name__}")


class Recorder:
    """Writes one flight into the MCAP file ``path`` (see docs/logs.md for the channels).

    ``clock`` is the host clock in seconds that the link stamps datagrams with (``time.monotonic``, like
    ``offboard.link.transport``): ``mavlink_in``/``mavlink_out`` take times on it, and every other record is stamped
    with it when it is recorded. Log times are that clock plus ``epoch_ns``, by default the offset to UTC at open, so
    Foxglove shows the real date while differences stay exact.

    ``plan`` names the plan, ``plan_file`` is attached verbatim, each entry of ``settings`` (a dataclass or mapping,
    e.g. ``{"vehicle": ..., "controller": ...}``) is attached as ``<name>.json`` and also written as a metadata
    record, and ``metadata`` adds key/values to the ``offboard`` metadata record (version, start time, libraries).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        plan: str = "",
        plan_file: str | os.PathLike[str] | None = None,
        settings: Mapping[str, object] | None = None,
        metadata: Mapping[str, str] | None = None,
        clock: Clock = time.monotonic,
        epoch_ns: int | None = None,
        flush_interval_s: float = 1.0,
        fsync: bool = True,
    ) -> None:
        self.path = Path(path)
        self._clock = clock
        self._epoch_ns = time.time_ns() - round(clock() * 1e9) if epoch_ns is None else epoch_ns
        self._flush_interval_s = flush_interval_s
        self._fsync = fsync
        attachments = self._attachments(plan_file, settings or {})
        records: dict[str, dict[str, str]] = {"offboard": self._info(plan, metadata or {})}
        for name, value in (settings or {}).items():
            records[name] = {}
            _flatten("", _as_mapping(value), records[name])
        try:
            # Python's open() first, for an error a user can read ("No such file or directory", "Permission denied").
            with open(self.path, "wb"):
                pass
            self._fd = os.open(self.path, os.O_RDONLY)  # for fsync: it syncs the file, whichever descriptor
        except OSError as exc:
            raise LogError(f"{self.path}: cannot create the flight log: {exc.strerror}") from None
        _SDK_ERRORS.latest = ""
        self._channels: list[foxglove.Channel] = []
        self._context = foxglove.Context()
        options = MCAPWriteOptions(chunk_size=_CHUNK_SIZE, compression=MCAPCompression.Lz4)
        try:
            self._writer = foxglove.open_mcap(
                self.path, allow_overwrite=True, context=self._context, writer_options=options
            )
            self._open_channels()
            for name, values in records.items():
                self._writer.write_metadata(name, values)
            t_ns = self._now_ns()
            for name, media_type, data in attachments:
                self._writer.attach(log_time=t_ns, create_time=t_ns, name=name, media_type=media_type, data=data)
            static = views.frame_transform(t_ns, views.WORLD_FRAME, views.NED_FRAME, _ZERO3, views.NED_IN_WORLD)
            self._tf_static(static, t_ns)
            self._writer.flush()  # a log killed before its first flush still has its metadata and the static frame
        except RuntimeError as exc:
            reason = _reason(exc, self.path)
            self._abandon()
            raise LogError(f"{self.path}: cannot write the flight log: {reason}") from None

        self._paths: dict[str, tuple[Vec3, ...]] = {}
        self._t = math.nan  # vehicle time of the latest step: the default time of an event
        self._closed = False
        self._failure: BaseException | None = None
        self._dropped = 0
        self._first_drop: Exception | None = None
        self._next_vehicle_view_ns = self._next_reference_view_ns = 0
        self._next_flush_ns = self._now_ns() + round(flush_interval_s * 1e9)
        self._sync_thread: threading.Thread | None = None
        atexit.register(self.close)  # a program that ends without close() still gets a finished file

    def _open_channels(self) -> None:
        def binary(channel: schema.Channel) -> Callable[..., None]:
            data = channel.schema_text.encode()
            fg_schema = foxglove.Schema(name=channel.schema_name, encoding=SCHEMA_ENCODING, data=data)
            return opened(channel.topic, fg_schema, MESSAGE_ENCODING)

        def view(topic: str, fg_schema: foxglove.Schema) -> Callable[..., None]:
            return opened(topic, fg_schema, "protobuf")

        def opened(topic: str, fg_schema: foxglove.Schema, encoding: str) -> Callable[..., None]:
            channel = foxglove.Channel(topic, schema=fg_schema, message_encoding=encoding, context=self._context)
            self._channels.append(channel)
            # The native method: Channel.log's Python wrapper (type checks for dict and str messages) costs a
            # microsecond a message, a third of the whole.
            return channel.base.log

        self._in, self._out = binary(schema.DATAGRAM_IN), binary(schema.DATAGRAM_OUT)
        self._state = binary(schema.VEHICLE_STATE)
        self._trajectory = binary(schema.TRAJECTORY_REFERENCE)
        self._attitude = binary(schema.ATTITUDE_REFERENCE)
        self._control = binary(schema.CONTROL_OUTPUT)
        self._setpoint = binary(schema.SETPOINT_SENT)
        self._hover_thrust = binary(schema.HOVER_THRUST_ESTIMATE)
        self._vehicle_pose = view(schema.VEHICLE_POSE, views.POSE_IN_FRAME)
        self._tf = view(schema.TF, views.FRAME_TRANSFORM)
        self._tf_static = view(schema.TF_STATIC, views.FRAME_TRANSFORM)
        self._reference_pose = view(schema.REFERENCE_POSE, views.POSE_IN_FRAME)
        self._plan_path = view(schema.PLAN_PATH, views.SCENE_UPDATE)
        self._log_panel = view(schema.LOG, views.LOG)
        events = foxglove.Schema(
            name=schema.EVENT_SCHEMA_NAME, encoding="jsonschema", data=json.dumps(schema.EVENT_SCHEMA).encode()
        )
        self._events = opened(schema.EVENTS, events, "json")

    def _abandon(self) -> None:
        """Let go of a writer that failed while opening, quietly: the error raised says why."""
        with contextlib.suppress(RuntimeError):
            self._writer.close()
        for channel in self._channels:
            channel.close()
        os.close(self._fd)

    def _now_ns(self) -> int:
        return round(self._clock() * 1e9) + self._epoch_ns

    # --- the control loop's side ---------------------------------------------------------------------------------

    def mavlink_in(self, t_recv: float, data: bytes) -> None:
        """A datagram exactly as received, at ``t_recv`` (s, on ``clock``)."""
        self._datagram(self._in, t_recv, data)

    def mavlink_out(self, t_send: float, data: bytes) -> None:
        """A datagram exactly as sent, at ``t_send`` (s, on ``clock``)."""
        self._datagram(self._out, t_send, data)

    def frame(self, frame: LinkFrame) -> None:
        """A datagram as the link hands it over (``MavlinkLink(..., on_frame=recorder.frame)``)."""
        self._datagram(self._in if frame.direction == "rx" else self._out, frame.time, frame.data)

    def _datagram(self, log: Callable[..., None], t: float, data: bytes) -> None:
        if self._closed:
            self._open()
        try:
            log(schema.DATAGRAM_IN.encode(data), round(t * 1e9) + self._epoch_ns)
        except _MALFORMED as exc:
            self._drop(exc)

    def step(
        self,
        state: RigidBodyState,
        *,
        setpoint: SetpointLike | None = None,
        latency_s: float = math.nan,
        segment: str = "",
        reference: TrajectoryPoint | AttitudePoint | None = None,
        control: ControlOutput | None = None,
        hover_thrust: HoverThrustTracker | None = None,
    ) -> None:
        """One control step, recorded in one call: the state the controller used and, where the step produced them,
        the reference of ``segment``, the controller's output, the hover-thrust estimator and the SET_ATTITUDE_TARGET
        sent (``latency_s``: telemetry receive -> setpoint send, s). Call it after the setpoint is out."""
        if self._closed:
            self._open()
        t_ns = round(self._clock() * 1e9) + self._epoch_ns
        t = self._t = state.t
        try:
            self._state(schema.VEHICLE_STATE.encode(t, state.x, state.v, state.R, state.Omega), t_ns)
            if t_ns >= self._next_vehicle_view_ns:
                self._next_vehicle_view_ns = t_ns + _VIEW_PERIOD_NS
                q = schema.quat_of(state.R)
                tf = views.frame_transform(t_ns, views.NED_FRAME, views.BODY_FRAME, state.x, q)
                self._tf(tf, t_ns)
                self._vehicle_pose(views.pose_in_frame(t_ns, state.x, q), t_ns)
            if reference is not None:
                self._reference(t_ns, t, segment, reference)
            if control is not None:
                c = control
                data = schema.CONTROL_OUTPUT.encode(
                    t, c.f, c.M, c.R_c, c.Omega_c, c.dOmega_c, c.e_x, c.e_v, c.e_R, c.e_Omega, c.Psi
                )
                self._control(data, t_ns)
            if hover_thrust is not None:
                self._hover_thrust(_hover_thrust(t, hover_thrust), t_ns)
            if setpoint is not None:
                q = getattr(setpoint, "q", _LEVEL)
                rates = getattr(setpoint, "rates", _ZERO3)
                data = schema.SETPOINT_SENT.encode(t, setpoint.TYPE_MASK, q, rates, setpoint.thrust, latency_s)
                self._setpoint(data, t_ns)
        except _MALFORMED as exc:
            self._drop(exc)
        if t_ns >= self._next_flush_ns:
            self._checkpoint()

    def _reference(self, t_ns: int, t: float, segment: str, p: TrajectoryPoint | AttitudePoint) -> None:
        if isinstance(p, TrajectoryPoint):
            data = schema.TRAJECTORY_REFERENCE.encode(t, segment, p.x, p.v, p.a, p.j, p.s, p.b1, p.b1_dot, p.b1_ddot)
            self._trajectory(data, t_ns)
            if t_ns >= self._next_reference_view_ns:
                self._next_reference_view_ns = t_ns + _VIEW_PERIOD_NS
                heading = yaw_to_quat(math.atan2(p.b1[1], p.b1[0]))
                self._reference_pose(views.pose_in_frame(t_ns, p.x, heading), t_ns)
        else:
            self._attitude(schema.ATTITUDE_REFERENCE.encode(t, segment, p.R, p.Omega, p.dOmega), t_ns)

    def event(self, kind: str, text: str = "", *, t: float | None = None, **fields: object) -> None:
        """A flight event (see :class:`~offboard.log.schema.EventKind` for the kinds the summary reads and their
        fields), at vehicle time ``t`` (default: the latest step's). A missing field or a value JSON cannot hold raises
        here, at the call."""
        missing = [f for f in schema.REQUIRED_EVENT_FIELDS.get(kind, ()) if f not in fields]
        if missing:
            raise ValueError(f"event {kind!r} needs field(s) {', '.join(missing)}")
        body = schema.encode_event(self._t if t is None else t, kind, text, fields)
        self._open()
        details = " ".join(f"{k}={v}" for k, v in fields.items())
        message = " ".join(part for part in (str(kind) + ":", text, details) if part)
        t_ns = self._now_ns()
        self._events(body, t_ns)
        self._log_panel(views.log_line(t_ns, schema.event_level(kind, fields), message), t_ns)

    def plan_path(self, segment: str, points: Sequence[Vec3]) -> None:
        """The planned path of a segment (NED points) for Foxglove's 3-D panel. Every update carries all paths given
        so far, so the panel shows the whole plan after a seek too."""
        self._open()
        self._paths[segment] = tuple(points)
        t_ns = self._now_ns()
        self._plan_path(views.scene_of_paths(t_ns, self._paths), t_ns)

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        """Attach a file to the log (a plan, a parameter dump, ...)."""
        self._open()
        t_ns = self._now_ns()
        try:
            self._writer.attach(log_time=t_ns, create_time=t_ns, name=name, media_type=media_type, data=bytes(data))
        except RuntimeError as exc:
            self._fail(exc)

    # --- control ---------------------------------------------------------------------------------------------------

    def flush(self) -> None:
        """Write and fsync everything recorded so far, and return when it is on disk. The recorder already does
        this every ``flush_interval_s``: call it where a checkpoint matters."""
        self._open()
        self._write_chunk()
        self._join_sync()
        if self._fsync and self._failure is None:
            os.fsync(self._fd)
        self._raise_failure()

    def _checkpoint(self) -> None:
        """The periodic flush: the chunk written now, the fsync on a thread so the loop goes on."""
        self._next_flush_ns = self._now_ns() + round(self._flush_interval_s * 1e9)
        self._write_chunk()
        if self._fsync and self._failure is None and (self._sync_thread is None or not self._sync_thread.is_alive()):
            self._sync_thread = threading.Thread(target=os.fsync, args=(self._fd,), name="flight-log fsync")
            self._sync_thread.start()

    def _write_chunk(self) -> None:
        if self._failure is None:
            try:
                self._writer.flush()
            except RuntimeError as exc:
                self._fail(exc)

    def _join_sync(self) -> None:
        thread, self._sync_thread = self._sync_thread, None
        if thread is not None and thread.ident is not None:  # a Ctrl-C inside start() can leave it unstarted
            thread.join()

    def close(self) -> None:
        """Finish the file (summary, indexes, footer). Idempotent; raises :class:`LogError` if writing failed."""
        if not self._closed:
            self._closed = True
            atexit.unregister(self.close)
            try:
                self._writer.close()
            except RuntimeError as exc:
                self._fail(exc)
            for channel in self._channels:
                channel.close()  # the SDK keeps every open channel in a registry of its own
            self._join_sync()
            with contextlib.suppress(OSError):
                if self._fsync and self._failure is None:
                    os.fsync(self._fd)
            os.close(self._fd)
        self._raise_failure()
        if self._dropped:
            warnings.warn(
                f"{self.path}: {self._dropped} record(s) could not be encoded and were left out;"
                f" the first: {self._first_drop!r}",
                RuntimeWarning,
                stacklevel=2,
            )
            self._dropped = 0

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _open(self) -> None:
        if self._closed:
            raise ValueError("the flight recorder is closed")

    def _drop(self, exc: Exception) -> None:
        self._dropped += 1
        if self._first_drop is None:
            self._first_drop = exc

    def _fail(self, exc: BaseException) -> None:
        """Writing failed (a full disk): the flight goes on unrecorded, and close() says why. The SDK's writer
        refuses every write after a failed one, without raising, so the recording calls need no switch."""
        if self._failure is None:
            self._failure = exc

    def _raise_failure(self) -> None:
        if self._failure is not None:
            raise LogError(f"{self.path}: writing the flight log failed: {_reason(self._failure, self.path)}")

    @staticmethod
    def _attachments(plan_file: str | os.PathLike[str] | None, settings: Mapping[str, object]):
        files = []
        if plan_file is not None:
            plan_path = Path(plan_file)
            try:
                data = plan_path.read_bytes()
            except OSError as exc:
                raise LogError(f"{plan_path}: cannot attach the plan to the flight log: {exc.strerror}") from None
            files.append((plan_path.name, _MEDIA_TYPES.get(plan_path.suffix, "text/plain"), data))
        for name, value in settings.items():
            data = json.dumps(_as_mapping(value), indent=2, default=str).encode()
            files.append((f"{name}.json", "application/json", data))
        return files

    @staticmethod
    def _info(plan: str, extra: Mapping[str, str]) -> dict[str, str]:
        from pymavlink import __version__ as pymavlink_version  # type: ignore[attr-defined]

        return {
            "version": __version__,
            "plan": plan,
            "started_utc": datetime.now(UTC).isoformat(timespec="seconds"),
            "python": platform.python_version(),
            "platform": platform.platform(),
            "foxglove_sdk": _version("foxglove-sdk"),
            "pymavlink": str(pymavlink_version),
            "frames": "world ENU (root) -> ned (static) -> body FRD",
            **{str(k): str(v) for k, v in extra.items()},
        }


def _reason(exc: BaseException, path: Path) -> str:
    """Why writing ``path`` failed, in the OS's words ("No space left on device"): those the SDK logged, else those
    of one more byte written to the file (harmless: the reader ignores what follows the last whole record), else
    the SDK's error without its prefixes ("FoxgloveError: MCAP error: ...")."""
    if not isinstance(exc, RuntimeError):
        return str(exc)
    if _SDK_ERRORS.latest:
        return _SDK_ERRORS.latest
    try:
        with open(path, "ab") as file:
            file.write(b"\0")
    except OSError as probe:
        return probe.strerror or str(probe)
    return str(exc).rsplit(": ", 1)[-1]


def _hover_thrust(t: float, tracker: HoverThrustTracker) -> bytes:
    e = tracker.estimate
    return schema.HOVER_THRUST_ESTIMATE.encode(
        t, e.hover_thrust, e.hover_thrust_var, e.valid, tracker.in_air, tracker.accel_z, tracker.thrust_z, e.innov,
        e.innov_var, e.test_ratio, e.accel_var,
    )  # fmt: skip


__all__ = ["EventKind", "LinkFrame", "Recorder", "SetpointLike"]
