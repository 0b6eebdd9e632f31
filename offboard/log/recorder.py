"""Records a flight into one MCAP file without slowing the control loop.

The methods the control loop calls (``mavlink_in``, ``state``, ``reference``, ``control``, ``setpoint``, ...) only
stamp the record with the clock and append a tuple to a deque: a fraction of a microsecond each, no I/O, no
encoding. The data they hold are the loop's own immutable floats and tuples, so encoding can wait. A writer thread
drains the deque, encodes JSON, builds MCAP chunks, compresses them (zstd releases the GIL) and writes the file; it
works in slices of 0.2 ms and yields the GIL between them, so the loop never waits longer than that for the
interpreter. If the loop keeps the interpreter busy (a lockstep simulation at full speed) and records pile up, the
writer stops yielding and takes its fair share instead; a loop that still outruns it should call
:meth:`Recorder.flush` now and then (every simulated second), which waits for the writer and so bounds the queue.

Durability: the writer thread finishes a chunk, writes it and fsyncs every ``flush_interval_s`` (1 s), so a crash
(kill -9, power loss) loses at most about that much, and the reader recovers everything before it. ``close()`` (or
leaving the ``with`` block, also through KeyboardInterrupt or SystemExit) writes the MCAP summary and footer. A
KeyboardInterrupt cannot tear a record: the control loop's side of every call is a single deque append, and all MCAP
state lives in the writer thread, which signals never interrupt. If the main thread ends without ``close()`` the
writer thread notices and finishes the file itself (it is not a daemon, so the interpreter waits for it).

A recorder that cannot write (disk full) stops recording and lets the flight go on: the error is raised by
``close()``, never by a control-loop call.

Call the recording methods from one thread (the event loop's).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import platform
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, ClassVar, Protocol

import mcap
from mcap.writer import CompressionType, Writer

from offboard import __version__
from offboard.control.thrust import HoverThrustTracker
from offboard.geometry import Quat, Vec3, rot_to_quat
from offboard.log import schema
from offboard.log.schema import EventKind, LogError
from offboard.reference import AttitudePoint, TrajectoryPoint
from offboard.state import RigidBodyState

Clock = Callable[[], float]

_SLICE_S = 2e-4  # how long the writer thread works between GIL yields: the longest the loop waits for it
_YIELD_S = 1e-4  # a real sleep: sleep(0) re-takes the GIL before a waiting thread can (CPython 3.11 GIL)
# Past this many queued records the writer is falling behind (a busy loop, e.g. a lockstep flight at full speed):
# it stops yielding and takes its fair share of the GIL, so the queue and the data at risk stay bounded.
_BACKLOG = 4096
_TICK_S = 0.02  # how often the writer thread drains the queue
_CHUNK_SIZE = 128 << 10  # ~0.1 s of flight: finishing a chunk (its message index) is a short burst too
_VIEW_PERIOD_NS = 20_000_000  # the 3-D view channels at <= 50 Hz: smooth to the eye, a fifth of the messages
_MEDIA_TYPES = {".toml": "application/toml", ".plan": "application/json", ".json": "application/json"}


class ControlOutputLike(Protocol):
    """What :meth:`Recorder.control` reads (``offboard.control.lee.ControlOutput`` has these fields)."""

    f: float
    M: Vec3
    R_c: tuple[Vec3, Vec3, Vec3]
    Omega_c: Vec3
    dOmega_c: Vec3
    e_x: Vec3
    e_v: Vec3
    e_R: Vec3
    e_Omega: Vec3
    Psi: float


class SetpointLike(Protocol):
    """What :meth:`Recorder.step` reads of a setpoint (``offboard.control.setpoint``'s have ``q`` or ``rates``)."""

    TYPE_MASK: ClassVar[int]
    thrust: float


_LEVEL: Quat = (1.0, 0.0, 0.0, 0.0)
_ZERO3: Vec3 = (0.0, 0.0, 0.0)


class LinkFrame(Protocol):
    """What :meth:`Recorder.frame` reads (``offboard.link.transport.Frame`` has these fields)."""

    time: float
    direction: str
    data: bytes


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


def _refuse(item: tuple) -> None:
    raise ValueError("the flight recorder is closed")


def _discard(item: tuple) -> None:
    """Where records go once writing has failed: the flight must not stop because its log cannot be written."""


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
            self._file = open(self.path, "wb")  # noqa: SIM115 (owned by the writer thread until close)
        except OSError as exc:
            raise LogError(f"{self.path}: cannot create the flight log: {exc.strerror}") from None
        try:
            self._writer, self._channel = self._start(records, attachments)
        except BaseException as exc:
            with contextlib.suppress(OSError):
                self._file.close()
            if isinstance(exc, OSError):
                raise LogError(f"{self.path}: cannot write the flight log: {exc.strerror}") from None
            raise

        self._queue: deque[tuple] = deque()
        self._append: Callable[[tuple], None] = self._queue.append
        self._t = math.nan  # vehicle time of the latest state: stamps the rest of the control step
        self._paths: dict[str, tuple[Vec3, ...]] = {}
        self._wake = threading.Event()
        self._stopping = False
        self._closed = False
        self._failure: BaseException | None = None
        self._dropped = 0
        self._first_drop: Exception | None = None
        self._next_vehicle_view_ns = self._next_reference_view_ns = 0
        self._thread = threading.Thread(target=self._run, name=f"flight-log {self.path.name}", daemon=False)
        self._thread.start()

    # --- the control loop's side: stamp and enqueue ------------------------------------------------------------------

    def mavlink_in(self, t_recv: float, data: bytes) -> None:
        """A datagram exactly as received, at ``t_recv`` (s, on ``clock``)."""
        self._append((self._write_mavlink_in, round(t_recv * 1e9) + self._epoch_ns, bytes(data)))

    def mavlink_out(self, t_send: float, data: bytes) -> None:
        """A datagram exactly as sent, at ``t_send`` (s, on ``clock``)."""
        self._append((self._write_mavlink_out, round(t_send * 1e9) + self._epoch_ns, bytes(data)))

    def frame(self, frame: LinkFrame) -> None:
        """A datagram as the link hands it over (``MavlinkLink(..., on_frame=recorder.frame)``)."""
        handler = self._write_mavlink_in if frame.direction == "rx" else self._write_mavlink_out
        self._append((handler, round(frame.time * 1e9) + self._epoch_ns, bytes(frame.data)))

    def step(
        self,
        state: RigidBodyState,
        *,
        setpoint: SetpointLike | None = None,
        latency_s: float = math.nan,
        segment: str = "",
        reference: TrajectoryPoint | AttitudePoint | None = None,
        control: ControlOutputLike | None = None,
        hover_thrust: HoverThrustTracker | None = None,
    ) -> None:
        """One control step, recorded in one call: the state the controller used and, where the step produced them,
        the reference of ``segment``, the controller's output, the hover-thrust estimator and the SET_ATTITUDE_TARGET
        sent (``latency_s``: telemetry receive -> setpoint send, s). Call it after the setpoint is out."""
        self.state(state)
        if reference is not None:
            self.reference(reference, segment)
        if control is not None:
            self.control(control)
        if hover_thrust is not None:
            self.hover_thrust(hover_thrust)
        if setpoint is not None:
            q = getattr(setpoint, "q", _LEVEL)
            rates = getattr(setpoint, "rates", _ZERO3)
            self.setpoint(setpoint.TYPE_MASK, q, rates, setpoint.thrust, latency_s)

    def state(self, state: RigidBodyState) -> None:
        """The state the controller uses; its vehicle time also stamps the step's reference, control and setpoint."""
        self._t = state.t
        self._append((self._write_state, round(self._clock() * 1e9) + self._epoch_ns, state))

    def reference(self, point: TrajectoryPoint | AttitudePoint, segment: str) -> None:
        self._append((self._write_reference, round(self._clock() * 1e9) + self._epoch_ns, (self._t, segment, point)))

    def control(self, out: ControlOutputLike) -> None:
        """The controller's output; its fields are read now, so a reused object is recorded as it was."""
        fields = (self._t, out.f, out.M, out.R_c, out.Omega_c, out.dOmega_c, out.e_x, out.e_v, out.e_R, out.e_Omega,
                  out.Psi)  # fmt: skip
        self._append((self._write_control, round(self._clock() * 1e9) + self._epoch_ns, fields))

    def setpoint(self, type_mask: int, q: Quat, rates: Vec3, thrust: float, latency_s: float) -> None:
        """The SET_ATTITUDE_TARGET sent: ``latency_s`` is the telemetry receive -> setpoint send time, s."""
        fields = (self._t, type_mask, q, rates, thrust, latency_s)
        self._append((self._write_setpoint, round(self._clock() * 1e9) + self._epoch_ns, fields))

    def hover_thrust(self, tracker: HoverThrustTracker) -> None:
        """The hover-thrust estimator after this control step (``ControlPipeline``'s ``Step.hover_thrust``)."""
        self._append((self._write_hover_thrust, round(self._clock() * 1e9) + self._epoch_ns, (self._t, tracker)))

    def event(self, kind: str, text: str = "", *, t: float | None = None, **fields: object) -> None:
        """A flight event (see :class:`~offboard.log.schema.EventKind` for the kinds the summary reads and their
        fields), at vehicle time ``t`` (default: the latest state's). Encoded at once: events are rare, and a
        missing field or a value JSON cannot hold raises here rather than vanishing in the writer thread."""
        missing = [f for f in schema.REQUIRED_EVENT_FIELDS.get(kind, ()) if f not in fields]
        if missing:
            raise ValueError(f"event {kind!r} needs field(s) {', '.join(missing)}")
        t_vehicle = self._t if t is None else t
        body = schema.encode_event(t_vehicle, kind, text, fields)
        details = " ".join(f"{k}={v}" for k, v in fields.items())
        message = " ".join(part for part in (str(kind) + ":", text, details) if part)
        t_ns = round(self._clock() * 1e9) + self._epoch_ns
        self._append((self._write_event, t_ns, (body, schema.event_level(kind, fields), message)))

    def plan_path(self, segment: str, points: Sequence[Vec3]) -> None:
        """The planned path of a segment (NED points) for Foxglove's 3-D panel. Every update carries all paths given
        so far, so the panel shows the whole plan after a seek too."""
        self._paths[segment] = tuple(points)
        t_ns = round(self._clock() * 1e9) + self._epoch_ns
        self._append((self._write_raw, t_ns, (schema.PLAN_PATH, schema.encode_paths(t_ns, self._paths))))

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        """Attach a file to the log (a plan, a parameter dump, ...)."""
        self._append((self._write_attachment, round(self._clock() * 1e9) + self._epoch_ns, (name, media_type, data)))

    # --- control --------------------------------------------------------------------------------------------------

    def flush(self) -> None:
        """Write and fsync everything recorded so far, and return when it is on disk. The writer thread already does
        this every ``flush_interval_s``: call it only where a checkpoint matters, never from the control step."""
        done = threading.Event()
        self._append((self._write_flush, 0, done))
        self._wake.set()
        while not done.wait(0.05) and self._thread.is_alive():
            pass
        self._raise_failure()

    def close(self) -> None:
        """Finish the file (summary, indexes, footer). Idempotent; raises :class:`LogError` if writing failed."""
        if not self._closed:
            self._closed = True
            self._append = _refuse
            self._stopping = True
            self._wake.set()
        self._thread.join()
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

    # --- opening ------------------------------------------------------------------------------------------------

    def _start(self, metadata: Mapping[str, dict[str, str]], attachments: list[tuple[str, str, bytes]]):
        """The file up to the first data: header, schemas and channels, metadata, attachments, the static frame."""
        writer = Writer(self._file, chunk_size=_CHUNK_SIZE, compression=CompressionType.ZSTD)
        writer.start(library=f"offboard {__version__}, mcap-python {mcap.__version__}")
        channel: dict[str, int] = {}
        for spec in schema.CHANNELS:
            schema_json = json.dumps(spec.schema).encode()
            schema_id = writer.register_schema(spec.schema_name, schema.SCHEMA_ENCODING, schema_json)
            channel[spec.topic] = writer.register_channel(spec.topic, schema.MESSAGE_ENCODING, schema_id)
        for name, values in metadata.items():
            writer.add_metadata(name, values)
        t_ns = round(self._clock() * 1e9) + self._epoch_ns
        for name, media_type, data in attachments:
            writer.add_attachment(t_ns, t_ns, name, media_type, data)
        static = schema.encode_frame_transform(t_ns, schema.WORLD_FRAME, schema.NED_FRAME, (0.0, 0.0, 0.0),
                                               schema.NED_IN_WORLD)  # fmt: skip
        writer.add_message(channel[schema.TF_STATIC], t_ns, static, t_ns)
        writer.flush()  # a log killed before its first flush still has its metadata and the static frame
        return writer, channel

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
            "mcap": mcap.__version__,
            "pymavlink": str(pymavlink_version),
            "frames": "world ENU (root) -> ned (static) -> body FRD",
            **{str(k): str(v) for k, v in extra.items()},
        }

    # --- the writer thread ----------------------------------------------------------------------------------------

    def _run(self) -> None:
        next_flush = time.monotonic() + self._flush_interval_s
        main = threading.main_thread()
        try:
            while not self._stopping:
                self._wake.wait(_TICK_S)
                self._wake.clear()
                self._drain()
                if time.monotonic() >= next_flush:
                    self._flush_file()
                    next_flush = time.monotonic() + self._flush_interval_s
                if not main.is_alive():  # the program ended without close(): finish the file anyway
                    self._append = _refuse
                    break
            while self._queue:
                self._drain()
            self._writer.finish()
            self._sync()
            self._file.close()
        except BaseException as exc:
            self._failure = exc
            self._append = _discard
            self._queue.clear()
            with contextlib.suppress(OSError):
                self._file.close()

    def _drain(self) -> None:
        """Write what was queued when called (not what arrives meanwhile, so a backlog cannot hold off the periodic
        flush)."""
        queue = self._queue
        clock = time.perf_counter
        yield_at = clock() + _SLICE_S
        for _ in range(len(queue)):
            handler, t_ns, payload = queue.popleft()
            try:
                handler(t_ns, payload)
            except (TypeError, ValueError, AttributeError, IndexError, ArithmeticError) as exc:
                # A malformed record (a programming error upstream) is left out, counted, and reported at close.
                self._dropped += 1
                if self._first_drop is None:
                    self._first_drop = exc
            if clock() >= yield_at and 0 < len(queue) < _BACKLOG:
                time.sleep(_YIELD_S)  # let the control loop have the GIL if it is waiting for it
                yield_at = clock() + _SLICE_S

    def _sync(self) -> None:
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())

    def _flush_file(self) -> None:
        self._writer.flush()
        self._sync()

    def _raise_failure(self) -> None:
        if self._failure is not None:
            raise LogError(f"{self.path}: writing the flight log failed: {self._failure}") from self._failure

    def _add(self, topic: str, t_ns: int, data: bytes) -> None:
        self._writer.add_message(self._channel[topic], t_ns, data, t_ns)

    def _write_mavlink_in(self, t_ns: int, data: bytes) -> None:
        self._add(schema.MAVLINK_IN, t_ns, schema.encode_datagram(data))

    def _write_mavlink_out(self, t_ns: int, data: bytes) -> None:
        self._add(schema.MAVLINK_OUT, t_ns, schema.encode_datagram(data))

    def _write_state(self, t_ns: int, s: RigidBodyState) -> None:
        q = rot_to_quat(s.R)
        self._add(schema.STATE, t_ns, schema.encode_state(s, q))
        if t_ns >= self._next_vehicle_view_ns:
            self._next_vehicle_view_ns = t_ns + _VIEW_PERIOD_NS
            tf = schema.encode_frame_transform(t_ns, schema.NED_FRAME, schema.BODY_FRAME, s.x, q)
            self._add(schema.TF, t_ns, tf)
            self._add(schema.VEHICLE_POSE, t_ns, schema.encode_pose_in_frame(t_ns, s.x, q))

    def _write_reference(self, t_ns: int, payload: tuple) -> None:
        t, segment, point = payload
        if isinstance(point, TrajectoryPoint):
            self._add(schema.REFERENCE_TRAJECTORY, t_ns, schema.encode_trajectory_reference(t, segment, point))
            if t_ns >= self._next_reference_view_ns:
                self._next_reference_view_ns = t_ns + _VIEW_PERIOD_NS
                pose = schema.encode_pose_in_frame(t_ns, point.x, schema.heading_quat(point.b1))
                self._add(schema.REFERENCE_POSE, t_ns, pose)
        else:
            self._add(schema.REFERENCE_ATTITUDE, t_ns, schema.encode_attitude_reference(t, segment, point))

    def _write_control(self, t_ns: int, fields: tuple) -> None:
        self._add(schema.CONTROL, t_ns, schema.encode_control(*fields))

    def _write_setpoint(self, t_ns: int, fields: tuple) -> None:
        self._add(schema.SETPOINT, t_ns, schema.encode_setpoint(*fields))

    def _write_hover_thrust(self, t_ns: int, payload: tuple[float, HoverThrustTracker]) -> None:
        t, tr = payload
        e = tr.estimate
        data = schema.encode_hover_thrust(t, e.hover_thrust, e.hover_thrust_var, e.valid, tr.in_air, tr.accel_z,
                                          tr.thrust_z, e.innov, e.innov_var, e.test_ratio, e.accel_var)  # fmt: skip
        self._add(schema.HOVER_THRUST, t_ns, data)

    def _write_event(self, t_ns: int, payload: tuple) -> None:
        body, level, message = payload
        self._add(schema.EVENTS, t_ns, body)
        self._add(schema.LOG, t_ns, schema.encode_log(t_ns, level, message))

    def _write_raw(self, t_ns: int, payload: tuple) -> None:
        topic, data = payload
        self._add(topic, t_ns, data)

    def _write_attachment(self, t_ns: int, payload: tuple) -> None:
        name, media_type, data = payload
        self._writer.add_attachment(t_ns, t_ns, name, media_type, bytes(data))

    def _write_flush(self, t_ns: int, done: threading.Event) -> None:
        self._flush_file()
        done.set()


__all__ = ["ControlOutputLike", "EventKind", "LinkFrame", "Recorder", "SetpointLike"]
