"""copad_predictor node: fused tracks + map -> 6-mode, 5 s predictions for every agent.

Topic names are relative (so ``--ros-args -r __ns:=/car1`` namespaces them).
Subscribes ``/v2x/fused/tracks`` (TrackArray), ``/v2x/map`` (LaneMap, latched) and
``/v2x/traffic_lights`` (TrafficLightArray); publishes ``/v2x/predictions`` (PredictionArray),
``/v2x/predictions/markers`` (MarkerArray) and ``/diagnostics``.

The subscription callback only stores the frame in the 5 s history (cheap); a worker thread
predicts the newest frame. When inference falls behind, older unprocessed frames are skipped
(counted), never queued. The model comes from a checkpoint; without one, or when it fails, the
constant-velocity fallback runs and ``/diagnostics`` says so.
"""
from __future__ import annotations

import os

# Idle OpenMP threads sleep instead of spinning: beside an AV stack a spinning torch thread
# steals a core, and under contention 2 spinning threads were 10-30x slower per frame than 2
# passive ones (docs/benchmarking.md, "Threads"). Must be set before torch is loaded.
os.environ.setdefault('OMP_WAIT_POLICY', 'PASSIVE')

import collections  # noqa: E402
import math  # noqa: E402
import re
import sys
import threading
import time
from dataclasses import dataclass

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException)
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import MarkerArray

from copad_msgs.msg import LaneMap, PredictionArray, TrackArray, TrafficLightArray
from copad_msgs_py import convert
from copad_msgs_py.cdr import encode_prediction_array
from copad_msgs_py.diagnostics import OK, PREDICTION_STATUS, WARN, DiagnosticsPublisher
from copad_msgs_py.qos import advertise, subscribe
from copad_msgs_py.spin import help_requested, run_node
from copad_msgs_py.stamps import StampGuard
from copad_msgs_py.stats import LatencyStats, RateMeter
from copad_msgs_py.workdir import enter_private_workdir, resolve
from copad_predictor.bounded_input import InputCaps, InputRefused, check_hdmap, check_lights_cdr
from copad_predictor.dds_profile import apply_profile
from copad_predictor.history import SMOOTHERS
from copad_predictor.inference import TIMING_WINDOW, Forecaster
from copad_predictor.live import LivePredictor, check_prediction
from copad_predictor.map_ingest import MapIngest
from copad_predictor.markers import encode_prediction_markers
from copad_predictor.publishers import TrackPublisherGate, node_fqn, parse_allowed

try:  # bounded reading of serialized messages (raw subscriptions)
    from copad_msgs_py import cdr_read
except ImportError:  # pragma: no cover - an older copad_msgs_py
    cdr_read = None
try:
    from copad_msgs_py.errors import StartupError
except ImportError:  # pragma: no cover - an older copad_msgs_py (main() prints it then)
    class StartupError(RuntimeError):
        """A parameter or file that keeps the node from starting (one line, no traceback)."""

#: Fused tracks: reliable, a short queue (the newest frame is what matters).
TRACKS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST)
#: The map is latched: a node started late still gets it.
MAP_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
PREDICTIONS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                             history=HistoryPolicy.KEEP_LAST)

#: The Fast DDS profile of this process, as /diagnostics reports it (set by main()).
DDS_PROFILE = {'why': 'not chosen by this process (node built in-process)'}
#: The working directory of this process, as /diagnostics reports it (set by main()).
WORKDIR = {'why': 'not chosen by this process (node built in-process)'}

STEP_NS = 100_000_000
#: Stamps a prediction header can carry (builtin_interfaces/Time.sec is an int32).
_STAMP_LIMIT_NS = (2 ** 31 - 1) * 1_000_000_000
_DEVICE = re.compile(r'^(cpu|cuda(:[0-9]{1,2})?)$')
_SMOOTHER = re.compile('^(%s)$' % '|'.join(SMOOTHERS))


@dataclass(frozen=True)
class Spec:
    """One parameter: default, description, and what a value must be (checked at start-up and
    on every set, so the node never runs with a value that makes no sense)."""

    name: str
    default: object
    text: str
    read_only: bool = False
    lo: float | None = None          # inclusive range of a number
    hi: float | None = None
    zero_ok: bool = False            # 0 is allowed beside [lo, hi] (a "disabled" value)
    pattern: re.Pattern | None = None
    expect: str = ''                 # what ``pattern`` accepts, in words
    nonempty: bool = False
    max_len: int = 4096

    def range_text(self) -> str:
        if self.lo is None:
            return ''
        return (f'0 or ' if self.zero_ok else '') + f'[{self.lo:g}, {self.hi:g}]'

    def check(self, value) -> str:
        """'' when ``value`` is acceptable, else a one-line reason naming the parameter."""
        head = f'parameter {self.name}={value!r}'
        want = type(self.default)
        if want is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if type(value) is not want:
            kind = {bool: 'a boolean', int: 'an integer', float: 'a number', str: 'a string'}
            return f'{head}: expects {kind.get(want, want.__name__)} ({self.text})'
        if want in (int, float):
            if not math.isfinite(value):
                return f'{head}: not finite; allowed {self.range_text()} ({self.text})'
            if self.lo is not None and not (self.lo <= value <= self.hi) and not (
                    self.zero_ok and value == 0):
                return f'{head}: out of range; allowed {self.range_text()} ({self.text})'
        if want is str:
            if len(value) > self.max_len:
                return f'{head[:60]}...: longer than {self.max_len} characters'
            if self.nonempty and not value.strip():
                return f'{head}: must not be empty ({self.text})'
            if self.pattern is not None and not self.pattern.match(value):
                return f'{head}: expected {self.expect or self.pattern.pattern} ({self.text})'
        return ''

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(description=self.text + (f'; allowed {self.range_text()}'
                                                         if self.lo is not None else ''),
                                read_only=self.read_only)
        if self.lo is not None and isinstance(self.default, float):
            d.floating_point_range = [FloatingPointRange(from_value=0.0 if self.zero_ok
                                                         else float(self.lo),
                                                         to_value=float(self.hi))]
        elif self.lo is not None and isinstance(self.default, int):
            d.integer_range = [IntegerRange(from_value=0 if self.zero_ok else int(self.lo),
                                            to_value=int(self.hi), step=1)]
        return d


#: Every parameter of the node (README "Nodes and parameters" and "Bounded resources").
PARAMETERS = [Spec(*a, **k) for *a, k in [
    ('checkpoint', '', 'checkpoint path; "" = shipped, "none" = constant velocity',
     dict(read_only=True)),
    ('device', 'cpu', 'torch device cpu | cuda | cuda:N (cuda without CUDA: the CPU, warned)',
     dict(read_only=True, pattern=_DEVICE, expect='cpu, cuda or cuda:N')),
    ('num_threads', 1, 'torch intra-op threads (1: the streaming model is many small ops; see '
     'docs/benchmarking.md)', dict(read_only=True, lo=1, hi=64)),
    ('map_file', '', 'hdmap json or Lanelet2 .osm file (instead of /v2x/map)',
     dict(read_only=True)),
    ('map_projector_type', '', 'Lanelet2 map_file: MGRS, LocalCartesianUTM, TransverseMercator or '
     'Local; "" = map_projector_info.yaml beside the map, else Local', dict(read_only=True)),
    ('map_origin_latitude', 0.0, 'Lanelet2 map_file: projector origin [deg]',
     dict(read_only=True, lo=-90.0, hi=90.0)),
    ('map_origin_longitude', 0.0, 'Lanelet2 map_file: projector origin [deg]',
     dict(read_only=True, lo=-180.0, hi=180.0)),
    ('map_origin_altitude', 0.0, 'Lanelet2 map_file: projector origin [m]', dict(read_only=True)),
    ('map_max_origin_distance_km', 100.0, 'Lanelet2 map_file: refused when a node lies farther '
     'from the origin [km]', dict(read_only=True, lo=0.001, hi=20000.0)),
    ('frame_id', 'map', 'world frame of input and output', dict(nonempty=True, max_len=256)),
    ('allowed_track_publishers', '', 'comma-separated node names (/ns/name) whose fused tracks are '
     'accepted; "" = any. Frames are dropped while any other publisher is on the topic (no '
     'authentication: README "Trust boundary")', dict(read_only=True)),
    ('smooth_history', 'kf', "the fused rows before they enter the history: kf = a causal "
     'constant-velocity Kalman filter per track (the offline fusion\'s forward filter; the model '
     'trained on filtered histories: MODEL_CARD "Issue 22"), none = as received, rts / rts_all '
     '= RTS over the buffered window, the newest step raw / smoothed too (rebuilds the streaming '
     'cache every frame)', dict(read_only=True, pattern=_SMOOTHER, expect='none, kf, rts or rts_all')),
    ('min_history_steps', 2, 'valid steps needed to predict', dict(lo=1, hi=50)),
    ('drop_after_s', 5.0, 'forget agents unseen this long [s] (5 s = the history: an agent that '
     'left was a neighbour at its steps, so the full recompute matches streaming)',
     dict(read_only=True, lo=0.1, hi=60.0)),
    ('max_agents', 256, 'history capacity / per-frame cap', dict(read_only=True, lo=1, hi=4096)),
    ('predict_rate_hz', 0.0, '0 = every frame, else at most this rate [Hz]',
     dict(lo=0.1, hi=100.0, zero_ok=True)),
    ('publish_markers', True, 'publish RViz markers', {}),
    ('autoware_output', False, 'also publish autoware_perception_msgs/PredictedObjects on '
     'autoware_topic (README "Beside Autoware")', dict(read_only=True)),
    ('autoware_topic', 'v2x/predictions/autoware', 'topic of the PredictedObjects (Autoware '
     'planning reads /perception/object_recognition/objects)', dict(read_only=True, nonempty=True,
                                                                 max_len=256)),
    ('autoware_frame_id', '', 'header.frame_id of the PredictedObjects ("" = frame_id; the '
     'positions are not transformed)', dict(read_only=True, max_len=256)),
    ('marker_rate_hz', 2.0, 'markers published at most this often (visualisation only) [Hz]',
     dict(read_only=True, lo=0.1, hi=100.0)),
    ('marker_line_width', 0.3, 'marker line width [m]', dict(lo=0.01, hi=5.0)),
    ('max_future_stamp_s', 5.0,
     'a frame this far ahead is dropped unless the next confirms the jump [s]',
     dict(read_only=True, lo=0.1, hi=3600.0)),
    ('diagnostics_period_s', 1.0, 'diagnostics period [s]', dict(read_only=True, lo=0.1, hi=60.0)),
    ('streaming', True, "encode only each frame's new step (cached past steps); false = full "
     'recompute every frame, for comparison', dict(read_only=True)),
    ('caps.max_tracks_per_message', 65536, 'a fused frame claiming more tracks is dropped before '
     'it is decoded', dict(read_only=True, lo=1, hi=1_000_000)),
    ('caps.max_map_lanes', 20000, 'a map with more lanes is refused', dict(read_only=True, lo=1,
                                                                           hi=1_000_000)),
    ('caps.max_lane_points', 10000, 'a map with a lane of more centreline points is refused',
     dict(read_only=True, lo=2, hi=1_000_000)),
    ('caps.max_map_points', 1_000_000, 'a map with more centreline points in all is refused',
     dict(read_only=True, lo=2, hi=50_000_000)),
    ('caps.max_map_vectors', 500_000, 'a map cut into more model lane vectors is refused',
     dict(read_only=True, lo=1, hi=50_000_000)),
    ('caps.max_string_bytes', 256, 'longest string (lane id, frame id...) a message may hold',
     dict(read_only=True, lo=8, hi=65536)),
    ('caps.max_lights', 4096, 'a traffic-light message with more lights is dropped',
     dict(read_only=True, lo=1, hi=1_000_000)),
    ('caps.max_map_file_mb', 128, 'largest map_file read [MiB]', dict(read_only=True, lo=1,
                                                                        hi=4096)),
]]
SPECS = {s.name: s for s in PARAMETERS}


class PredictorNode(Node):
    NODE_NAME = 'copad_predictor'

    def __init__(self, **kwargs):
        super().__init__('copad_predictor', **kwargs)
        v = self._declare_all()
        # paths relative to where the command was started (main() runs it from a private dir)
        self.checkpoint = v['checkpoint'] if v['checkpoint'] == 'none' else resolve(v['checkpoint'])
        self.num_threads = v['num_threads']
        self.map_file, self.frame_id = resolve(v['map_file']), v['frame_id']
        self.map_projector = {k: v[k] for k in ('map_projector_type', 'map_origin_latitude',
                                                'map_origin_longitude', 'map_origin_altitude',
                                                'map_max_origin_distance_km')}
        self.min_history, self.max_agents = v['min_history_steps'], v['max_agents']
        self.rate_hz, self.markers = v['predict_rate_hz'], v['publish_markers']
        self.marker_rate_hz, self.line_width = v['marker_rate_hz'], v['marker_line_width']
        self.max_future_s = v['max_future_stamp_s']
        self.caps = InputCaps(
            max_tracks_per_message=v['caps.max_tracks_per_message'],
            max_map_lanes=v['caps.max_map_lanes'], max_lane_points=v['caps.max_lane_points'],
            max_map_points=v['caps.max_map_points'], max_map_vectors=v['caps.max_map_vectors'],
            max_string_bytes=v['caps.max_string_bytes'],
            max_lights=v['caps.max_lights'], max_map_file_bytes=v['caps.max_map_file_mb'] << 20)
        self.device_requested = v['device']
        self.device = self._choose_device(v['device'])
        self.stamp_guard = StampGuard(self.max_future_s)
        try:
            self.track_gate = TrackPublisherGate(parse_allowed(v['allowed_track_publishers']))
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        self.unauthorised_publishers: list[str] = []
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.counts = dict(frames=0, predicted=0, skipped=0, dropped_messages=0, dropped_tracks=0,
                           bad_map=0, bad_lights=0, resets=0, model_failures=0, bad_stamps=0,
                           invalid_outputs=0, worker_restarts=0, refused_parameters=0,
                           incompatible_qos=0, unauthorised_frames=0)
        self.dropped_by_reason: dict[str, int] = {}
        self.invalid_by_reason: dict[str, int] = {}
        self.last_problem = ''

        kwargs = dict(device=self.device, num_threads=self.num_threads,
                      streaming=v['streaming'], max_agents=self.max_agents)
        self.forecaster = Forecaster(self.checkpoint, **kwargs)
        # The history filter's noise from the checkpoint, as copad-eval --histories online takes
        # it (the shipped checkpoints' fusion_config is empty: the defaults). Imported here, not
        # at module level (copad_predictor.data.preprocess would load torch and scipy before
        # rclpy.init).
        from copad_fusion.config import FusionConfig
        cfg = self.forecaster.cfg
        try:
            fusion_config = (FusionConfig.from_dict(cfg.fusion_config or None)
                             if cfg is not None else None)
        except (KeyError, TypeError, ValueError) as exc:
            raise StartupError(f'checkpoint {self.checkpoint}: its fusion_config is not a '
                               f'valid copad_fusion config ({type(exc).__name__}: {exc})') from None
        self.live = LivePredictor(self.forecaster, max_agents=self.max_agents,
                                  drop_after_s=v['drop_after_s'],
                                  min_history_steps=self.min_history, frame_id=self.frame_id,
                                  smooth_history=v['smooth_history'], fusion_config=fusion_config)
        self.history = self.live.history
        self.lanes = None
        self.lights: dict[str, str] = {}
        if self.map_file:
            self._load_map_file(self.map_file)
        self.rate = RateMeter()
        self.latency = LatencyStats()
        # Where a frame's time goes (recent frames): waiting for the worker (received -> picked
        # up) and the worker's whole step (model + output checks + serialization + publish).
        self.queue_time = LatencyStats(TIMING_WINDOW)
        self.work_time = LatencyStats(TIMING_WINDOW)
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        # Frames waiting for the worker, oldest first: (stamp_ns, receive_monotonic_ns, snapshot
        # taken when it entered the history, or None = take it at pick time: the newest frame).
        self._pending: collections.deque = collections.deque()
        self._last_predict = 0.0
        self._latest_for_markers = None
        self._closing = False
        # A map message is decoded and cut into the model's lane vectors (with a spatial index) in
        # a builder process (copad_predictor.map_ingest); the previous map serves until the worker
        # swaps the finished one in between two frames; a newer map supersedes one being built.
        self.map_ingest = MapIngest(
            self.caps, self.forecaster.cfg.lane_vector_length if self.forecaster.model is not None
            else None, on_ready=self._map_ready, on_refused=self._map_build_refused)

        # QoS overridable from the params file (qos_overrides.<topic>...); a peer whose QoS
        # cannot connect is counted and reported (copad_msgs_py.qos).
        qos = dict(on_incompatible=self._qos_problem)
        self.pub = advertise(self, PredictionArray, 'v2x/predictions', PREDICTIONS_QOS, **qos)
        self.marker_pub = advertise(self, MarkerArray, 'v2x/predictions/markers', 10, **qos)
        self.autoware_pub = self._autoware_output(v, qos)
        self.diag = DiagnosticsPublisher(self)
        self.tracks_topic = self.resolve_topic_name('v2x/fused/tracks')   # for the publisher gate
        if cdr_read is not None:
            # Raw bytes: every length a message claims is checked before anything is allocated
            # (rclpy's own deserialisation allocates whatever a length field says).
            subscribe(self, TrackArray, 'v2x/fused/tracks', self._on_tracks_raw, TRACKS_QOS,
                      raw=True, **qos)
            subscribe(self, LaneMap, 'v2x/map', self._on_map_raw, MAP_QOS, raw=True, **qos)
            subscribe(self, TrafficLightArray, 'v2x/traffic_lights', self._on_lights_raw, 10,
                      raw=True, **qos)
        else:
            self.get_logger().warn('copad_msgs_py.cdr_read not available: message lengths are not '
                                   'bounded before deserialisation')
            subscribe(self, TrackArray, 'v2x/fused/tracks', self._on_tracks, TRACKS_QOS, **qos)
            subscribe(self, LaneMap, 'v2x/map', self._on_map, MAP_QOS, **qos)
            subscribe(self, TrafficLightArray, 'v2x/traffic_lights', self._on_lights, 10, **qos)
        self.create_timer(v['diagnostics_period_s'], self._publish_diagnostics)
        # Markers are built from Python objects (slow at 100+ agents): a timer in the executor
        # thread draws the newest prediction at marker_rate_hz, so inference never waits on them.
        self.create_timer(1.0 / self.marker_rate_hz, self._publish_markers)
        self._worker = None
        self._start_worker()
        self.get_logger().info(f'model: {self.forecaster.name} on {self.device}'
                               + (f' ({self.forecaster.problem})' if self.forecaster.problem else ''))

    # ----------------------------------------------------------------- parameters
    @classmethod
    def help_text(cls) -> str:
        from copad_msgs_py.spin import help_page
        rows = [(p.name, p.default, p.text + (f'; allowed {p.range_text()}' if p.lo is not None
                                              else '') + (' (read-only)' if p.read_only else ''))
                for p in PARAMETERS]
        return help_page('copad-predictor-node', 'predictor.yaml', __doc__, rows)

    def _declare_all(self) -> dict:
        """Declare every parameter; a bad value (type, range, not finite, empty) is a
        StartupError: one line naming the parameter and what it may be."""
        values = {}
        overrides = getattr(self, '_parameter_overrides', {}) or {}
        for spec in PARAMETERS:
            try:
                value = self.declare_parameter(spec.name, spec.default, spec.descriptor()).value
            except (InvalidParameterValueException, InvalidParameterTypeException,
                    ParameterException) as exc:
                given = overrides.get(spec.name)
                given = given.value if given is not None else None
                reason = spec.check(given) if given is not None else ''
                raise StartupError(reason or f'parameter {spec.name}: '
                                   f'{str(exc).splitlines()[0]} ({spec.text})') from None
            reason = spec.check(value)
            if reason:
                raise StartupError(reason)
            if isinstance(spec.default, float):
                value = float(value)
            values[spec.name] = value
        return values

    def _choose_device(self, device: str) -> str:
        if device.startswith('cuda') and self.checkpoint != 'none':
            import torch
            if not torch.cuda.is_available():
                self.get_logger().warn(f'device {device!r} requested but CUDA is not available: '
                                       'running the model on the CPU')
                return 'cpu'
            index = int(device.split(':')[1]) if ':' in device else 0
            if index >= torch.cuda.device_count():
                raise StartupError(f'parameter device={device!r}: only '
                                   f'{torch.cuda.device_count()} CUDA device(s)')
        return device

    def _on_set_parameters(self, params):
        from rcl_interfaces.msg import SetParametersResult
        for prm in params:
            spec = SPECS.get(prm.name)
            if spec is None:
                continue                    # use_sim_time, QoS overrides: rclpy's own
            reason = ('parameter {} is read-only'.format(prm.name) if spec.read_only
                      else spec.check(prm.value))
            if reason:
                self.counts['refused_parameters'] += 1
                self._problem(f'refused: {reason}')
                return SetParametersResult(successful=False, reason=reason)
        for prm in params:
            if prm.name == 'min_history_steps':
                self.min_history = self.live.min_history_steps = prm.value
            elif prm.name == 'predict_rate_hz':
                self.rate_hz = float(prm.value)
            elif prm.name == 'publish_markers':
                self.markers = prm.value
            elif prm.name == 'marker_line_width':
                self.line_width = float(prm.value)
            elif prm.name == 'frame_id':
                self.frame_id = self.live.frame_id = prm.value
        return SetParametersResult(successful=True)

    # ----------------------------------------------------------------- inputs
    def _problem(self, what: str) -> None:
        self.last_problem = what
        self.get_logger().warn(what, throttle_duration_sec=2.0)

    def _qos_problem(self, what: str) -> None:
        self.counts['incompatible_qos'] += 1
        self._problem(what)

    def _publisher_allowed(self) -> bool:
        """allowed_track_publishers: every publisher on the fused-track topic is allowed
        (copad_predictor.publishers: Jazzy's rclpy says no per-message publisher)."""
        if not self.track_gate.enabled:
            return True
        topic = self.tracks_topic
        pubs = [(node_fqn(i.node_namespace, i.node_name), bytes(i.endpoint_gid))
                for i in self.get_publishers_info_by_topic(topic)]
        verdict = self.track_gate.check(pubs)
        self.unauthorised_publishers = verdict.intruders
        if verdict.accept:
            return True
        self.counts['dropped_messages'] += 1
        self.counts['unauthorised_frames'] += 1
        self._problem(f'dropped fused frame: {topic} has publishers not in '
                      f'allowed_track_publishers: {", ".join(verdict.intruders)[:200]}')
        return False

    def _on_tracks_raw(self, data: bytes) -> None:
        received = time.monotonic_ns()
        if not self._publisher_allowed():
            return
        try:
            arrays = cdr_read.decode_track_array(data, self.caps.cdr_limits())
        except Exception as exc:  # noqa: BLE001 - a malformed message must not stop the node
            self.counts['dropped_messages'] += 1
            self._problem(f'dropped fused frame: {exc}')
            return
        self._on_arrays(arrays, received)

    def _on_tracks(self, msg: TrackArray) -> None:
        received = time.monotonic_ns()
        if not self._publisher_allowed():
            return
        try:
            arrays = convert.track_array_to_arrays(msg, strict=False)
        except Exception as exc:  # noqa: BLE001 - a malformed message must not stop the node
            self.counts['dropped_messages'] += 1
            self._problem(f'dropped fused frame: {exc}')
            return
        self._on_arrays(arrays, received)

    def _on_arrays(self, arrays, received: int) -> None:
        if arrays.frame_id != self.frame_id:
            self.counts['dropped_messages'] += 1
            self._problem(f'dropped fused frame in frame {arrays.frame_id[:64]!r} (expected '
                          f'{self.frame_id!r})')
            return
        if not -_STAMP_LIMIT_NS <= arrays.stamp_ns < _STAMP_LIMIT_NS:
            self.counts['dropped_messages'] += 1
            self.counts['bad_stamps'] += 1
            self._problem(f'dropped fused frame: stamp {arrays.stamp_ns} ns out of range')
            return
        before = self.stamp_guard.dropped
        frames = self.stamp_guard.admit(arrays.stamp_ns, arrays)
        if self.stamp_guard.dropped > before:
            self.counts['dropped_messages'] += self.stamp_guard.dropped - before
            self.counts['bad_stamps'] += self.stamp_guard.dropped - before
            self._problem(f'fused frame: {self.stamp_guard.last_reason}')
        if self.autoware_pub is not None and frames:
            with self._lock:              # the fused states the PredictedObjects start from
                for f in frames:
                    self._autoware_frames[f.stamp_ns] = f
                while len(self._autoware_frames) > 32:
                    self._autoware_frames.popitem(last=False)
        self._store(frames, received)

    def _store(self, frames: list, received: int) -> None:
        """Frames released together (the stamp guard confirming a jump in time, e.g. the next
        scene of a replay) are all predicted, oldest first, each from the history as it was
        when it came in. A frame that arrives while earlier ones still wait for the worker
        replaces them (counted as skipped): the worker is behind and the newest frame matters."""
        if not frames:
            return
        with self._cond:
            self.counts['skipped'] += len(self._pending)
            self._pending.clear()
            for i, arrays in enumerate(frames):
                self._add_to_history(arrays)
                last = i == len(frames) - 1
                self._pending.append((arrays.stamp_ns, received,
                                      None if last else self.live.snapshot()))
            self._cond.notify()

    def _add_to_history(self, arrays) -> None:
        """One frame into the 5 s history (the caller holds the lock); counts and reports."""
        report = self.live.add_frame(arrays)
        if report.dropped_tracks:
            self.counts['dropped_tracks'] += report.dropped_tracks
            for reason, n in getattr(report, 'reasons', {}).items():
                self.dropped_by_reason[reason] = self.dropped_by_reason.get(reason, 0) + n
            self._problem(report.problem)
        if report.reset:
            self.counts['resets'] += 1
            self.get_logger().info(f'{report.reset_reason}: history reset')
        self.counts['frames'] += 1

    def _set_map(self, map_id: str, lanes: list, where: str) -> None:
        from copad_dataset.scene import HDMap
        # An HDMap object: the model's lane vectors are computed once per map, not per frame.
        hd_map = HDMap(map_id=map_id, lanes={lane.lane_id: lane for lane in lanes})
        check_hdmap(hd_map, self.caps, where)
        self.lanes = self._prepare(hd_map, where)
        self.get_logger().info(f'map {map_id[:64]!r}: {len(lanes)} lanes')

    def _prepare(self, hd_map, where: str):
        """A checked HDMap -> the PreparedMap the builder process makes of a map message (lane
        vectors, their index, caps.max_map_vectors): every map path gets the same checks, and
        the vectors are not cut on the inference thread at the first frame."""
        from copad_predictor.map_ingest import prepare_hdmap
        length = (self.forecaster.cfg.lane_vector_length if self.forecaster.model is not None
                  else None)
        return prepare_hdmap(hd_map, length, self.caps, where)

    def _map_refused(self, exc: Exception) -> None:
        self.counts['bad_map'] += 1
        self._problem(f'ignored map message (kept the previous map): {exc}')

    def _on_map_raw(self, data: bytes) -> None:
        # Decoded (every claimed length checked before use) and built in the builder process.
        self.map_ingest.submit('cdr', data)

    def _map_ready(self, prepared) -> None:
        with self._cond:
            self._cond.notify()          # the worker swaps it in before its next frame

    def _map_build_refused(self, where: str, reason: str) -> None:
        self._map_refused(reason)

    def _swap_map(self) -> None:
        """Between two frames (the worker, holding the lock): the map the builder finished."""
        m = self.map_ingest.take()
        if m is not None:
            self.lanes = m
            self.get_logger().info(f'map {m.map_id[:64]!r}: {m.lane_count} lanes, {len(m.start)} '
                                   f'vectors, built in {m.build_s:.2f} s beside the inference')

    def _on_map(self, msg: LaneMap) -> None:
        try:
            self._set_map(str(msg.map_id), convert.lane_map_to_lanes(msg), 'map message')
        except Exception as exc:  # noqa: BLE001
            self._map_refused(exc)

    def _on_lights_raw(self, data: bytes) -> None:
        try:
            check_lights_cdr(data, self.caps)
            msg = deserialize_message(data, TrafficLightArray)
        except Exception as exc:  # noqa: BLE001
            self.counts['bad_lights'] += 1
            self._problem(f'ignored traffic-light message: {exc}')
            return
        self._on_lights(msg)

    def _on_lights(self, msg: TrafficLightArray) -> None:
        try:
            if len(msg.lights) > self.caps.max_lights:
                raise InputRefused(f'{len(msg.lights)} lights, at most {self.caps.max_lights} '
                                   'allowed (caps.max_lights)')
            d = convert.lights_msg_to_arrays(msg)
            self.lights = dict(zip(d['lane_id'].tolist(), d['color'][:, 0].tolist()))
        except Exception as exc:  # noqa: BLE001
            self.counts['bad_lights'] += 1
            self._problem(f'ignored traffic-light message: {exc}')

    def _load_map_file(self, path: str) -> None:
        from copad_predictor.bounded_input import read_map_file
        try:
            if path.lower().endswith('.osm'):
                hd_map = self._read_lanelet2(path)
            else:
                hd_map = read_map_file(path, self.caps)
            self.lanes = self._prepare(hd_map, path)
            self.get_logger().info(f'map_file {path}: {len(hd_map.lanes)} lanes')
        except Exception as exc:  # noqa: BLE001 - one line, then the node waits for /v2x/map
            self.counts['bad_map'] += 1
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            if not reason.startswith(path):
                reason = f'{path}: {reason}'
            self.last_problem = f'map_file {reason}'
            self.get_logger().error(f'map_file {reason}; waiting for /v2x/map instead')

    def _read_lanelet2(self, path: str):
        """A Lanelet2 map_file (copad_map: checked before lanelet2 sees it, projected with the
        map_projector_* parameters); primitives it skipped are counted (map_file_skipped)."""
        from copad_map.node_map import read_lanelet2_for_node
        from copad_predictor.bounded_input import check_hdmap
        hd_map, skips = read_lanelet2_for_node(path, self.map_projector,
                                               self.caps.max_map_file_bytes)
        check_hdmap(hd_map, self.caps, path)
        self.counts['map_file_skipped'] = skips.total()
        if skips.total():
            self.get_logger().warning(f'map_file {path}: skipped {skips.total()}: '
                                      f'{skips.summary()[:500]}')
        return hd_map

    # ----------------------------------------------------------------- inference
    def _start_worker(self) -> None:
        self._worker = threading.Thread(target=self._worker_main, name='copad-inference',
                                        daemon=True)
        self._worker.start()

    def _worker_main(self) -> None:
        """The inference loop, restarted (and counted) whenever it fails: a failure is never
        left as a dead thread behind a live node."""
        while not self._closing:
            try:
                self._work()
                return
            except Exception as exc:  # noqa: BLE001
                self.counts['worker_restarts'] += 1
                self.last_problem = f'inference worker failed and was restarted: {exc!r}'
                self.get_logger().error(self.last_problem, throttle_duration_sec=2.0)
                time.sleep(0.05)

    def _work(self) -> None:
        while True:
            with self._cond:
                while not self._pending and not self._closing:
                    self._swap_map()
                    self._cond.wait(0.2)
                if self._closing:
                    return
                self._swap_map()
                rate = self.rate_hz
                if rate > 0:
                    left = 1.0 / rate - (time.monotonic() - self._last_predict)
                    if left > 0:
                        self._cond.wait(min(left, 1.0))    # bounded: never an overflow
                        continue
                stamp_ns, received, snap = self._pending.popleft()
                if snap is None:
                    snap = self.live.snapshot()
                lanes, lights = self.lanes, dict(self.lights)
            self._last_predict = time.monotonic()
            self.queue_time.add((time.monotonic_ns() - received) / 1e9)
            try:
                self._predict_and_publish(snap, stamp_ns, received, lanes, lights)
            except Exception as exc:  # noqa: BLE001 - keep serving
                self.counts['model_failures'] += 1
                self._problem(f'prediction failed: {exc!r}')

    def _predict_and_publish(self, snap, stamp_ns, received, lanes, lights) -> None:
        start = time.monotonic_ns()
        arrays, fallback_reason = self.live.predict(lanes, lights, snapshot=snap)
        if fallback_reason:
            self.counts['model_failures'] += 1
            self._problem(f'model failed, constant velocity used: {fallback_reason}')
        arrays, removed = check_prediction(arrays)       # every published number finite
        if removed:
            self.counts['invalid_outputs'] += sum(removed.values())
            for reason, n in removed.items():
                self.invalid_by_reason[reason] = self.invalid_by_reason.get(reason, 0) + n
            self._problem('removed agents from the output: ' + ', '.join(
                f'{k}: {n}' for k, n in removed.items()))
        # Serialized straight from numpy (copad_msgs_py.cdr): building ~20k Point objects per
        # frame would cost more than the model.
        self.pub.publish(encode_prediction_array(arrays))
        if self.autoware_pub is not None:
            self._publish_autoware(arrays)
        now = time.monotonic_ns()
        self.latency.add((now - received) / 1e9)
        self.work_time.add((now - start) / 1e9)
        self.rate.tick()
        self.counts['predicted'] += 1
        if self.markers:
            self._latest_for_markers = arrays     # drawn by the marker timer, off this thread

    def _autoware_output(self, v: dict, qos: dict):
        """The PredictedObjects publisher when ``autoware_output`` is on (None otherwise); the
        package missing stops the start with one line."""
        if not v['autoware_output']:
            return None
        from copad_msgs_py import autoware
        why = autoware.autoware_import_error()
        if why:
            raise StartupError(f'autoware_output: {why}')
        self._autoware_frames: collections.OrderedDict = collections.OrderedDict()
        self.autoware_frame_id = v['autoware_frame_id'] or v['frame_id']
        self._autoware_encoder = autoware.PredictedObjectsEncoder()   # keeps its buffer
        self.counts.update(autoware_published=0, autoware_missing_state=0)
        return advertise(self, autoware.rclpy_classes().PredictedObjects, v['autoware_topic'],
                         PREDICTIONS_QOS, **qos)

    def _publish_autoware(self, arrays) -> None:
        """The same forecast as PredictedObjects (copad_msgs_py.autoware, from numpy), each agent
        starting from its fused state of the predicted frame."""
        from copad_msgs_py.autoware import agent_states
        with self._lock:
            tracks = self._autoware_frames.get(arrays.stamp_ns)
        states, missing = agent_states(arrays, tracks)
        if missing:
            self.counts['autoware_missing_state'] += missing
        self.autoware_pub.publish(self._autoware_encoder.encode(
            arrays, states, frame_id=self.autoware_frame_id))
        self.counts['autoware_published'] += 1

    def _publish_markers(self) -> None:
        arrays, self._latest_for_markers = self._latest_for_markers, None
        if arrays is not None and self.markers:
            # Serialized from numpy (copad_predictor.markers): as rclpy objects, the 384 strips
            # of 64 agents cost ~100 ms of this thread and of the GIL per drawing.
            self.marker_pub.publish(encode_prediction_markers(arrays, self.line_width))

    # ----------------------------------------------------------------- diagnostics
    def _publish_diagnostics(self) -> None:
        if self._worker is not None and not self._worker.is_alive() and not self._closing:
            self.counts['worker_restarts'] += 1          # died outside the restart loop
            self.last_problem = 'inference worker thread had ended: restarted'
            self.get_logger().error(self.last_problem)
            self._start_worker()
        with self._lock:
            agents = len(self.history)
        lat, queue, work = (self.latency.summary_ms(), self.queue_time.summary_ms(),
                            self.work_time.summary_ms())
        level = OK
        message = 'ok'
        if self.forecaster.is_fallback:
            level, message = WARN, f'constant-velocity fallback ({self.forecaster.problem})'
        if self.lanes is None:
            level = max(level, WARN)
            message = message if message != 'ok' else 'no map yet'
        if self.unauthorised_publishers:
            level = max(level, WARN)
            message = ('fused tracks dropped: publishers not in allowed_track_publishers: '
                       + ', '.join(self.unauthorised_publishers)[:200])
        values = dict(model=self.forecaster.name, device=self.device, rate_hz=self.rate.rate(),
                      agents=agents, latency_p50_ms=lat['p50_ms'], latency_p99_ms=lat['p99_ms'],
                      queue_p50_ms=queue['p50_ms'],
                      work_p50_ms=work['p50_ms'], work_p99_ms=work['p99_ms'],
                      map_lanes=_lane_count(self.lanes),
                      map_building=self.map_ingest.busy, **self.map_ingest.counts,
                      map_build_s=round(getattr(self.map_ingest.last, 'build_s', 0.0), 2),
                      map_build_peak_mb=round(getattr(self.map_ingest.last, 'build_peak_mb', 0.0)),
                      dds_profile=DDS_PROFILE['why'], working_directory=WORKDIR['why'],
                      allowed_track_publishers=','.join(self.track_gate.allowed),
                      unauthorised_publishers=','.join(self.unauthorised_publishers)[:500],
                      last_problem=self.last_problem, **self.counts)
        values.update({f'dropped_tracks.{k}': n for k, n in sorted(self.dropped_by_reason.items())})
        values.update({f'invalid_outputs.{k}': n for k, n in sorted(self.invalid_by_reason.items())})
        stats = getattr(self.forecaster, 'stats', None)
        if callable(stats):                  # streaming inference: model time, cache, resets
            try:
                for k, val in dict(stats()).items():
                    values.setdefault(str(k), val)
            except Exception as exc:  # noqa: BLE001 - diagnostics must not fail with it
                values['forecaster_stats_error'] = f'{type(exc).__name__}: {exc}'
        self.diag.publish([self.diag.status(PREDICTION_STATUS, level, message, values,
                                            hardware_id='copad_predictor')])

    def close(self) -> None:
        self.map_ingest.close()
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        if self._worker is not None:
            self._worker.join(timeout=5)

    def count_callback_error(self, exc: Exception) -> None:
        self.counts['callback_errors'] = self.counts.get('callback_errors', 0) + 1
        self.last_problem = f'callback failed: {type(exc).__name__}: {exc}'


def _lane_count(lanes) -> int:
    if lanes is None:
        return 0
    return len(lanes.lanes) if hasattr(lanes, 'lanes') else len(lanes)


def main(args=None) -> None:
    if not help_requested(args):
        # First: a private working directory, every configuration file named (Fast DDS and
        # CUDA read files from the working directory; copad_msgs_py/workdir.py)
        WORKDIR['why'] = enter_private_workdir('copad_predictor', args)
        # before rclpy.init creates the participant (copad_predictor/dds_profile.py)
        DDS_PROFILE['why'] = apply_profile()
    try:
        run_node(PredictorNode, args)
    except StartupError as exc:     # a run_node that does not print StartupError itself
        print(f'[copad_predictor] cannot start: {exc}', file=sys.stderr, flush=True)
        raise SystemExit(2) from None


if __name__ == '__main__':
    main()
