"""copad_fusion node: vehicle + roadside TrackArrays -> fused TrackArray at the vehicle rate.

Subscribes ``/v2x/vehicle/tracks`` and ``/v2x/infrastructure/tracks`` (and ``/v2x/map``, latched,
for the plausibility bounds of untrusted roadside data); publishes ``/v2x/fused/tracks`` and
``/diagnostics``. All fusion logic is :class:`copad_fusion.online.OnlineFusion`; this node only
converts messages, holds parameters and reports.

Parameters: every field of :class:`copad_fusion.config.FusionConfig` under its dotted name (e.g.
``gate.max_distance``), loadable from ``config/fusion.yaml``, plus the node's own below.
"""
from __future__ import annotations

import collections
import functools
import time

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from copad_fusion import memory
from copad_fusion.config import ConfigError, FusionConfig, check_range
from copad_fusion.online import FusedFrame, OnlineFusion
from copad_fusion.tracks import TrackBatch
from copad_msgs.msg import LaneMap, TrackArray
from copad_msgs_py import convert
from copad_msgs_py.arrays import NO_TRACK, TrackArrays
from copad_msgs_py.autoware import (UuidIds, autoware_import_error, check_tracked_objects_cdr,
                                    rclpy_classes, tracked_objects_to_arrays)
from copad_msgs_py.codes import SOURCE_ROADSIDE, SOURCE_VEHICLE
from copad_msgs_py.cdr_read import Limits, decode_track_array, encode_track_array, scan_lane_map
from copad_msgs_py.diagnostics import ERROR, FUSION_STATUS, OK, WARN, DiagnosticsPublisher
from copad_msgs_py.errors import MessageConversionError, StartupError
from copad_msgs_py.qos import advertise, subscribe
from copad_msgs_py.spin import run_node
from copad_msgs_py.stamps import StampGuard
from copad_msgs_py.stats import LatencyStats, RateMeter

#: Input tracks: reliable with a short queue; a late frame is worth less than the newest one.
TRACKS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST)
MAP_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
NS = 1e9
#: The node's own parameters: (low, high, low_open, unit), checked at start-up and on every set.
NODE_RANGES = {'max_vehicle_rate_hz': (1.0, 10000.0, False, 'Hz'),
               'autoware_min_existence_probability': (0.0, 1.0, False, ''),
               'max_future_stamp_s': (0.0, 1.0e6, True, 's'),
               'diagnostics_period_s': (0.01, 3600.0, False, 's')}
MAX_FRAME_ID = 256
#: The Fast DDS profile of this process, as /diagnostics reports it (set by main()).
DDS_PROFILE = {'why': 'not chosen by this process (node built in-process)'}


def check_frame_id(value) -> None:
    """Raise ConfigError unless ``value`` is a usable frame name (non-empty, printable, short)."""
    if not isinstance(value, str) or not value or len(value) > MAX_FRAME_ID \
            or not value.isprintable() or value.strip() != value:
        raise ConfigError('frame_id', value if not isinstance(value, str) else value[:64],
                          f'must be a non-empty printable frame name of at most {MAX_FRAME_ID} '
                          'characters without surrounding spaces')


#: Message types an input may have (``vehicle_input_type`` / ``roadside_input_type``).
INPUT_TYPES = ('copad', 'autoware')


def check_node_param(name: str, value) -> None:
    if name == 'frame_id':
        check_frame_id(value)
    elif name in ('vehicle_input_type', 'roadside_input_type'):
        if value not in INPUT_TYPES:
            raise ConfigError(name, value, f'must be one of {", ".join(INPUT_TYPES)}')
    elif name in NODE_RANGES:
        check_range(name, value, NODE_RANGES)


def short(text: str, n: int = 64) -> str:
    """A string from the network as it may appear in a log line or /diagnostics."""
    text = str(text)
    return repr(text) if len(text) <= n else repr(text[:n]) + f'... ({len(text)} chars)'


def output_problems(a: TrackArrays) -> np.ndarray:
    """(M,) bool: tracks that must not be published (a non-finite number anywhere, or a
    covariance that is not symmetric positive semi-definite)."""
    m = len(a)
    if m == 0:
        return np.zeros(0, bool)
    with np.errstate(invalid='ignore', over='ignore'):
        bad = ~(np.isfinite(a.position).all(1) & np.isfinite(a.heading) & np.isfinite(a.velocity).all(1)
                & np.isfinite(a.size).all(1) & np.isfinite(a.covariance.reshape(m, 16)).all(1))
        c = np.where(bad[:, None, None], 0.0, a.covariance)
        bad |= ~(np.abs(c - np.swapaxes(c, 1, 2)) <= 1e-9 * (1.0 + np.abs(c))).all(axis=(1, 2))
        known = c.reshape(m, 16).any(axis=1) & ~bad
        if known.any():
            ev = np.linalg.eigvalsh(0.5 * (c[known] + np.swapaxes(c[known], 1, 2)))
            bad[np.flatnonzero(known)] |= ~(ev[:, 0] >= -1e-9 * (1.0 + np.abs(ev[:, -1])))
    return bad


def to_batch(a: TrackArrays) -> TrackBatch:
    """TrackArrays (message numpy form) -> the core's TrackBatch."""
    return TrackBatch(ids=a.id, obj_type=a.type, sub_type=a.sub_type, position=a.position,
                      heading=a.heading, velocity=a.velocity[:, :2].copy(), size=a.size,
                      covariance=a.covariance, tag=a.tag, agent_index=a.agent_index)


def from_frame(frame: FusedFrame, stamp_ns: int, frame_id: str) -> TrackArrays:
    """The core's FusedFrame -> TrackArrays with provenance (NO_TRACK where a side is absent)."""
    t = frame.tracks
    a = TrackArrays.empty(len(t), stamp_ns=stamp_ns, frame_id=frame_id)
    a.id[:], a.source[:], a.type[:], a.sub_type[:] = t.ids, frame.source, t.obj_type, t.sub_type
    a.tag[:], a.agent_index[:] = t.tag, t.agent_index
    a.position[:], a.heading[:], a.velocity[:, :2], a.size[:] = t.position, t.heading, \
        t.velocity, t.size
    a.covariance[:] = t.covariance
    a.vehicle_track_id[:] = np.where(frame.has_vehicle, frame.vehicle_id, NO_TRACK)
    a.roadside_track_id[:] = np.where(frame.has_roadside, frame.roadside_id, NO_TRACK)
    return a


#: The node's own parameters beside FusionConfig's: (name, default, description, read-only).
OWN_PARAMETERS = (
    ('frame_id', 'map', 'world frame expected on input and used on output '
     f'(non-empty, at most {MAX_FRAME_ID} characters)', False),
    ('max_vehicle_rate_hz', 50.0, 'flood guard: vehicle frames beyond this many per second are '
     'dropped [Hz], in [1, 10000]', False),
    ('max_future_stamp_s', 5.0, 'a frame this far ahead of the stream is dropped unless the '
     'next one confirms the jump [s], in (0, 1e6]', True),
    ('diagnostics_period_s', 1.0, 'diagnostics period [s], in [0.01, 3600]', True),
    ('vehicle_input_type', 'copad', "message type of v2x/vehicle/tracks: 'copad' "
     "(copad_msgs/TrackArray) or 'autoware' (autoware_perception_msgs/TrackedObjects)", True),
    ('roadside_input_type', 'copad', "message type of v2x/infrastructure/tracks: 'copad' or "
     "'autoware', as vehicle_input_type", True),
    ('autoware_min_existence_probability', 0.0, 'TrackedObjects input: objects with a lower '
     'existence_probability are dropped (low_existence), in [0, 1]', True),
)


class FusionNode(Node):
    NODE_NAME = 'copad_fusion'

    def __init__(self, **kwargs):
        # glibc: large blocks mmapped and returned when freed, 2 arenas (copad_fusion.memory)
        allocator = memory.configure_allocator()
        super().__init__('copad_fusion', **kwargs)
        self.allocator = allocator
        self._trimmer = memory.Trimmer()
        self._probe = memory.Probe.from_env()     # opt-in memory diagnostics (memory.PROBE_ENV)
        defaults = FusionConfig().to_ros_params()   # overridden by --params-file fusion.yaml
        from copad_fusion.config import RANGES, range_text
        values = {}
        p = self._declare
        for name, default in defaults.items():
            rng = f' in {range_text(name)}' if name in RANGES else ''
            values[name] = p(name, default, f'FusionConfig.{name}{rng}', read_only=True)
        try:
            self.config = FusionConfig.from_ros_params(values)
        except (KeyError, TypeError, ValueError) as exc:
            raise StartupError(str(exc).strip('"')) from None
        own = {name: p(name, default, text, read_only=ro)
               for name, default, text, ro in OWN_PARAMETERS}
        self.frame_id = own['frame_id']
        self.max_rate_hz = own['max_vehicle_rate_hz']
        self.max_future_s = own['max_future_stamp_s']
        period = own['diagnostics_period_s']
        # Autoware's tracker as an input (copad_msgs_py.autoware): one UUID -> id table per input.
        self.autoware: dict[str, UuidIds] = {}
        for source in ('vehicle', 'roadside'):
            if own[f'{source}_input_type'] == 'autoware':
                why = autoware_import_error()
                if why:
                    raise StartupError(f'{source}_input_type=autoware: {why}')
                self.autoware[source] = UuidIds()
        self.min_existence = own['autoware_min_existence_probability']
        caps = self.config.caps
        self.limits = Limits(max_tracks=caps.max_message_tracks, max_lanes=caps.max_map_lanes,
                             max_lane_points=caps.max_lane_points, max_points=caps.max_map_points,
                             max_string=caps.max_string_length)
        self.add_on_set_parameters_callback(self._on_set)

        self.fusion = OnlineFusion(self.config)
        self.counts = dict(vehicle_frames=0, roadside_frames=0, fused_frames=0,
                           dropped_messages=0, dropped_tracks=0, repaired_tracks=0,
                           rate_limited=0, resets=0, truncated=0)
        self.reasons: dict[str, int] = {}           # keys: a fixed set of reason names
        self._logged: dict[str, float] = {}
        self.last_problem = ''
        self.rates = {'vehicle': RateMeter(), 'roadside': RateMeter()}
        self.latency = LatencyStats()
        self.matched_fraction = float('nan')
        self.last_frame: FusedFrame | None = None
        self._accepted: collections.deque = collections.deque()   # vehicle frames accepted in the last 1 s
        self._stamp_guard = {s: StampGuard(self.max_future_s) for s in ('vehicle', 'roadside')}

        # QoS overridable from the params file (qos_overrides.<topic>...); a peer whose QoS
        # cannot connect is reported (copad_msgs_py.qos).
        qos_problem = functools.partial(self._problem, reason='incompatible_qos')
        self.pub = advertise(self, TrackArray, 'v2x/fused/tracks', TRACKS_QOS,
                             on_incompatible=qos_problem)
        self.diag = DiagnosticsPublisher(self)
        # Raw subscriptions: every length a message claims is checked on its bytes
        # (copad_msgs_py.cdr_read) before anything is allocated; no message objects are built.
        # the message class of each input, looked up once (not per message)
        self.in_type = in_type = {
            s: TrackArray if s not in self.autoware else rclpy_classes().TrackedObjects
            for s in ('vehicle', 'roadside')}
        subscribe(self, in_type['vehicle'], 'v2x/vehicle/tracks', self._on_vehicle, TRACKS_QOS,
                  raw=True, on_incompatible=qos_problem)
        subscribe(self, in_type['roadside'], 'v2x/infrastructure/tracks', self._on_roadside,
                  TRACKS_QOS, raw=True, on_incompatible=qos_problem)
        subscribe(self, LaneMap, 'v2x/map', self._on_map, MAP_QOS, raw=True,
                  on_incompatible=qos_problem)
        self.create_timer(period, self._publish_diagnostics)
        self.get_logger().info(
            f'fusing {self.resolve_topic_name("v2x/vehicle/tracks")} + '
            f'{self.resolve_topic_name("v2x/infrastructure/tracks")} -> '
            f'{self.resolve_topic_name("v2x/fused/tracks")} (gate {self.config.gate.max_distance} m, '
            f'max roadside age {self.config.online.max_roadside_age} s)')

    @classmethod
    def help_text(cls) -> str:
        from copad_fusion.config import RANGES, range_text
        from copad_msgs_py.spin import help_page
        rows = [(name, default, f'FusionConfig.{name}' + (f' in {range_text(name)}'
                                                           if name in RANGES else ''))
                for name, default in FusionConfig().to_ros_params().items()]
        rows += [(name, default, text) for name, default, text, _ in OWN_PARAMETERS]
        return help_page('copad-fusion-node', 'fusion.yaml', __doc__, rows)

    def _declare(self, name: str, default, description: str, read_only: bool = False):
        """Declare one parameter; a value that cannot work stops the start with one line."""
        try:
            value = self.declare_parameter(name, default, ParameterDescriptor(
                description=description, read_only=read_only)).value
            check_node_param(name, value)
        except ConfigError as exc:
            raise StartupError(str(exc)) from None
        except Exception as exc:  # noqa: BLE001 - rclpy type errors: one line, no traceback
            raise StartupError(f'parameter {name}: {type(exc).__name__}: {exc}') from None
        return value

    def _on_set(self, params):
        """Parameters set over the network: all checked first, applied only if all are valid."""
        for prm in params:
            try:
                check_node_param(prm.name, prm.value)
            except ConfigError as exc:
                self.reasons['parameter_refused'] = self.reasons.get('parameter_refused', 0) + 1
                self.last_problem = str(exc)
                self.get_logger().warn(str(exc))
                return SetParametersResult(successful=False, reason=str(exc))
        for prm in params:
            if prm.name == 'max_vehicle_rate_hz':
                self.max_rate_hz = float(prm.value)
            elif prm.name == 'frame_id':
                self.frame_id = prm.value
        return SetParametersResult(successful=True)

    # ----------------------------------------------------------------- inputs
    def _problem(self, text: str, reason: str) -> None:
        """Count ``reason``, keep ``text`` for /diagnostics and log it (at most once per 2 s per
        reason: a flood of one problem does not hide another)."""
        self.last_problem = text
        self.reasons[reason] = self.reasons.get(reason, 0) + 1
        now = time.monotonic()
        if now - self._logged.get(reason, -1e9) >= 2.0:
            self._logged[reason] = now
            self.get_logger().warn(text)

    def _admit(self, a: TrackArrays, source: str) -> list[TrackArrays]:
        """Frames to process now (a far-future frame is held until the next confirms it)."""
        guard = self._stamp_guard[source]
        before = guard.dropped
        frames = guard.admit(a.stamp_ns, a)
        if guard.dropped > before:
            self.counts['dropped_messages'] += guard.dropped - before
            self._problem(f'{source}: {guard.last_reason}', 'future_stamp')
        return frames

    def _convert(self, msg, source: str) -> TrackArrays | None:
        """Serialized TrackArray (bytes; a message object also works) -> TrackArrays, or None."""
        try:
            if source in self.autoware:
                a = self._from_autoware(msg, source)
            elif isinstance(msg, (bytes, bytearray, memoryview)):
                a = decode_track_array(msg, self.limits)
            else:
                a = convert.track_array_to_arrays(msg, strict=False)
        except MessageConversionError as exc:
            self.counts['dropped_messages'] += 1
            reason = 'too_many_tracks' if exc.field == 'tracks' and 'allowed' in exc.reason \
                else 'string_too_long' if 'string of' in exc.reason else 'malformed'
            self._problem(f'{source}: dropped message: {exc}', reason)
            return None
        except Exception as exc:  # noqa: BLE001 - a malformed message must not stop the node
            self.counts['dropped_messages'] += 1
            self._problem(f'{source}: dropped malformed message: {type(exc).__name__}: '
                          f'{short(exc, 200)}', 'malformed')
            return None
        if a.frame_id != self.frame_id:
            self.counts['dropped_messages'] += 1
            self._problem(f'{source}: dropped message in frame {short(a.frame_id)} (expected '
                          f'{self.frame_id!r})', 'wrong_frame_id')
            return None
        return a

    def _from_autoware(self, msg, source: str) -> TrackArrays:
        """Serialized TrackedObjects (or a message object) -> TrackArrays; the adapter's own
        counts (copad_msgs_py.autoware.TRACKED_REASONS) go to /diagnostics as autoware.<reason>."""
        if isinstance(msg, (bytes, bytearray, memoryview)):
            check_tracked_objects_cdr(msg, max_objects=self.limits.max_tracks,
                                      max_string=self.limits.max_string)
            msg = deserialize_message(bytes(msg), self.in_type[source])
        a, _, counts = tracked_objects_to_arrays(
            msg, self.autoware[source], source=SOURCE_ROADSIDE if source == 'roadside'
            else SOURCE_VEHICLE, max_objects=self.limits.max_tracks,
            max_string=self.limits.max_string, min_existence=self.min_existence)
        for k, v in counts.items():
            if v:
                self.reasons[f'autoware.{k}'] = self.reasons.get(f'autoware.{k}', 0) + v
                if k == 'low_existence':
                    self.counts['dropped_tracks'] += v
                elif k in ('empty_classification', 'bad_existence'):
                    self.counts['repaired_tracks'] += v
        return a

    def _count_report(self, rep) -> None:
        if rep is None:
            return
        self.counts['dropped_tracks'] += rep.n_dropped
        self.counts['repaired_tracks'] += rep.n_repaired
        for k, v in {**rep.dropped, **rep.repaired}.items():
            if v:
                self.reasons[k] = self.reasons.get(k, 0) + v
        if not rep.ok:
            self.last_problem = f'{rep.source}: ' + ', '.join(
                f'{k}={v}' for k, v in {**rep.dropped, **rep.repaired}.items() if v)
            key = f'tracks.{rep.source}'            # logged at most once per 2 s per source
            now = time.monotonic()
            if now - self._logged.get(key, -1e9) >= 2.0:
                self._logged[key] = now
                self.get_logger().warn(f'{self.last_problem} (tracks dropped or repaired in one '
                                       'frame; totals in /diagnostics reason.*)')

    def _note_input(self, msg) -> None:
        """Large inputs arm a malloc_trim (at most one per 2 s; copad_fusion.memory)."""
        if isinstance(msg, (bytes, bytearray, memoryview)):
            self._trimmer.note(len(msg))
        self._trimmer.maybe()
        if self._probe is not None:
            self._probe.maybe({'counts': self.counts, 'trims': self._trimmer.trims,
                               'state_tracks': self.fusion.num_tracks,
                               'dds_profile': DDS_PROFILE['why']})

    def _on_roadside(self, msg: TrackArray) -> None:
        self._note_input(msg)
        a = self._convert(msg, 'roadside')
        if a is not None:
            for frame in self._admit(a, 'roadside'):
                self._roadside_frame(frame)

    def _roadside_frame(self, a: TrackArrays) -> None:
        self.rates['roadside'].tick()
        self.counts['roadside_frames'] += 1
        try:
            self._count_report(self.fusion.update_roadside(a.stamp_ns / NS, to_batch(a)))
            # The vehicle side may be silent: keep publishing what the roadside sees.
            frame = self.fusion.tick(a.stamp_ns / NS)
        except Exception as exc:  # noqa: BLE001
            self._problem(f'fusion core failed on a roadside frame ({type(exc).__name__}: {exc}); '
                          'state reset', 'internal_error')
            self.fusion.reset()
            return
        if frame is not None:
            self._publish(frame, a.stamp_ns, time.monotonic_ns())

    def _on_vehicle(self, msg: TrackArray) -> None:
        received = time.monotonic_ns()
        self._note_input(msg)
        now = time.monotonic()
        # Flood guard on the average rate over the last second (arrival jitter of a legitimate
        # stream must not drop frames; a flood is cut to max_vehicle_rate_hz).
        while self._accepted and now - self._accepted[0] > 1.0:
            self._accepted.popleft()
        if self.max_rate_hz > 0 and len(self._accepted) >= self.max_rate_hz:
            self.counts['rate_limited'] += 1
            self.reasons['rate_limited'] = self.reasons.get('rate_limited', 0) + 1
            return
        a = self._convert(msg, 'vehicle')
        if a is None:
            return
        self._accepted.append(now)
        for frame in self._admit(a, 'vehicle'):
            self._vehicle_frame(frame, received)

    def _vehicle_frame(self, a: TrackArrays, received: int) -> None:
        self.rates['vehicle'].tick()
        self.counts['vehicle_frames'] += 1
        try:
            frame = self.fusion.update_vehicle(a.stamp_ns / NS, to_batch(a))
        except Exception as exc:  # noqa: BLE001 - keep serving: pass the vehicle tracks through
            self.counts['resets'] += 1
            self._problem(f'fusion core failed ({type(exc).__name__}: {exc}); state reset, vehicle '
                          'tracks passed through', 'internal_error')
            self.fusion.reset()
            self._publish_passthrough(a, received)
            return
        self._count_report(frame.vehicle_report)
        if frame.reset:
            self.counts['resets'] += 1
            self.get_logger().info('vehicle stamps went backwards: fusion state reset')
        self._publish(frame, a.stamp_ns, received)

    def _checked(self, a: TrackArrays) -> TrackArrays:
        """The output check: tracks with a non-finite number or a covariance that is not PSD
        are not published (counted as ``output_invalid``; the input checks should make this
        impossible, this makes the invariant hold by construction)."""
        bad = output_problems(a)
        if bad.any():
            self.counts['dropped_tracks'] += int(bad.sum())
            self.reasons['output_invalid'] = self.reasons.get('output_invalid', 0) + int(bad.sum())
            self._problem(f'output: {int(bad.sum())} fused track(s) with a non-finite value or a '
                          'covariance that is not PSD were not published', 'output_invalid_frames')
            a = a.take(~bad)
        return a

    def _publish(self, frame: FusedFrame, stamp_ns: int, received: int) -> None:
        self.counts['truncated'] += frame.n_truncated
        self.pub.publish(encode_track_array(self._checked(from_frame(frame, stamp_ns,
                                                                     self.frame_id))))
        self.latency.add((time.monotonic_ns() - received) / NS)
        self.counts['fused_frames'] += 1
        if frame.has_vehicle.any():
            self.matched_fraction = float((frame.has_vehicle & frame.has_roadside).sum()
                                          / max(frame.has_vehicle.sum(), 1))
        self.last_frame = frame

    def _publish_passthrough(self, a: TrackArrays, received: int) -> None:
        out = a.take(np.arange(len(a)))
        out.vehicle_track_id[:] = a.id
        out.roadside_track_id[:] = NO_TRACK
        out.frame_id = self.frame_id
        self.pub.publish(encode_track_array(self._checked(out)))
        self.latency.add((time.monotonic_ns() - received) / NS)
        self.counts['fused_frames'] += 1

    def _on_map(self, msg) -> None:
        """Only the map's bounding box is used (plausibility of roadside positions): it is read
        from the serialized bytes, every claimed length checked first; the map is not built."""
        self._note_input(msg)
        try:
            if not isinstance(msg, (bytes, bytearray, memoryview)):
                from rclpy.serialization import serialize_message
                msg = serialize_message(msg)
            scan = scan_lane_map(msg, self.limits)
            pts = scan.points
            if len(pts) == 0:
                self.fusion.bounds = None
                return
            with np.errstate(invalid='ignore'):
                ok = np.isfinite(pts).all() and np.abs(pts).max() <= self.config.caps.max_abs_position
            if not ok:
                raise MessageConversionError('lanes[].centerline', 'a point is not finite or '
                                             'beyond caps.max_abs_position')
            margin = self.config.plausibility.map_margin
            self.fusion.bounds = np.concatenate([pts.min(axis=0) - margin, pts.max(axis=0) + margin])
            self.get_logger().info(f'map {short(scan.map_id)}: {scan.n_lanes} lanes, '
                                   f'{len(pts)} points')
        except Exception as exc:  # noqa: BLE001
            self._problem(f'ignored map message: {short(exc, 200)}', 'bad_map')

    # ----------------------------------------------------------------- diagnostics
    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        statuses = []
        silent = {}
        for source, meter in self.rates.items():
            age = meter.age(now)
            silent[source] = age > (self.config.online.roadside_silent_after if source == 'roadside'
                                    else self.config.online.vehicle_silent_after)
            statuses.append(self.diag.status(
                f'copad_fusion: {source} input', WARN if silent[source] else OK,
                'silent' if silent[source] else 'ok',
                {'rate_hz': meter.rate(now), 'age_s': age if np.isfinite(age) else -1.0,
                 'frames': self.counts[f'{source}_frames']}, hardware_id='copad_fusion'))
        degraded = [s for s, v in silent.items() if v]
        level = ERROR if len(degraded) == 2 else WARN if degraded else OK
        message = ('degraded: ' + ' and '.join(f'{s} silent' for s in degraded)) if degraded \
            else 'ok'
        lat = self.latency.summary_ms()
        values = dict(degraded_mode=bool(degraded), roadside_silent=silent['roadside'],
                      vehicle_silent=silent['vehicle'], matched_fraction=self.matched_fraction,
                      fused_tracks=len(self.last_frame) if self.last_frame is not None else 0,
                      latency_p50_ms=lat['p50_ms'], latency_p99_ms=lat['p99_ms'],
                      last_problem=self.last_problem, malloc_trims=self._trimmer.trims,
                      dds_profile=DDS_PROFILE['why'],
                      **self.counts,
                      **{f'reason.{k}': v for k, v in sorted(self.reasons.items())})
        # Readers the fused-track writer has matched (DDS endpoint matching, which the ROS
        # graph can show before it is done): a frame published now reaches these, and only
        # these (copad_testing's wait_for_diagnostics waits on it).
        values[f'matched_subscribers.{self.pub.topic_name}'] = self.pub.get_subscription_count()
        statuses.append(self.diag.status(FUSION_STATUS, level, message, values,
                                         hardware_id='copad_fusion'))
        self.diag.publish(statuses)

    def count_callback_error(self, exc: Exception) -> None:
        self.counts['callback_errors'] = self.counts.get('callback_errors', 0) + 1
        self.last_problem = f'callback failed: {type(exc).__name__}: {exc}'


def main(args=None) -> None:
    from copad_msgs_py.spin import help_requested
    from copad_msgs_py.workdir import enter_private_workdir
    if not help_requested(args):
        # First: a private working directory, every configuration file named (Fast DDS reads
        # files from the working directory; copad_msgs_py/workdir.py)
        enter_private_workdir('copad_fusion', args)
        # before rclpy.init creates the participant: no Fast DDS payload pool that keeps every
        # slot at the largest message it held (copad_fusion.memory.choose_dds_profile)
        DDS_PROFILE['why'] = memory.apply_dds_profile()
    run_node(FusionNode, args)


if __name__ == '__main__':
    main()
