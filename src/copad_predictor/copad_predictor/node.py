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

import threading
import time
from pathlib import Path

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import Marker, MarkerArray

from copad_msgs.msg import LaneMap, PredictionArray, TrackArray, TrafficLightArray
from copad_msgs_py import convert
from copad_msgs_py.cdr import encode_prediction_array
from copad_msgs_py.diagnostics import OK, WARN, DiagnosticsPublisher
from copad_msgs_py.spin import run_node
from copad_msgs_py.stamps import StampGuard
from copad_msgs_py.stats import LatencyStats, RateMeter
from copad_predictor.inference import Forecaster
from copad_predictor.live import LivePredictor

#: Fused tracks: reliable, a short queue (the newest frame is what matters).
TRACKS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST)
#: The map is latched: a node started late still gets it.
MAP_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
PREDICTIONS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                             history=HistoryPolicy.KEEP_LAST)

STEP_NS = 100_000_000


def _desc(text: str, *, read_only=False, frange=None, irange=None) -> ParameterDescriptor:
    d = ParameterDescriptor(description=text, read_only=read_only)
    if frange:
        d.floating_point_range = [FloatingPointRange(from_value=frange[0], to_value=frange[1])]
    if irange:
        d.integer_range = [IntegerRange(from_value=irange[0], to_value=irange[1], step=1)]
    return d


class PredictorNode(Node):

    def __init__(self, **kwargs):
        super().__init__('copad_predictor', **kwargs)
        p = self.declare_parameter
        self.checkpoint = p('checkpoint', '', _desc('checkpoint path; "" = shipped, "none" = CV',
                                                    read_only=True)).value
        self.device = p('device', 'cpu', _desc('torch device', read_only=True)).value
        self.num_threads = p('num_threads', 2, _desc('torch threads', read_only=True,
                                                     irange=(1, 64))).value
        self.map_file = p('map_file', '', _desc('hdmap json file (instead of /v2x/map)',
                                                read_only=True)).value
        self.frame_id = p('frame_id', 'map', _desc('world frame of input and output')).value
        self.min_history = p('min_history_steps', 2, _desc('valid steps needed to predict',
                                                           irange=(1, 50))).value
        drop_after = p('drop_after_s', 2.0, _desc('forget agents unseen this long [s]',
                                                  read_only=True, frange=(0.1, 60.0))).value
        self.max_agents = p('max_agents', 256, _desc('history capacity / per-frame cap',
                                                     read_only=True, irange=(1, 100000))).value
        self.rate_hz = p('predict_rate_hz', 0.0, _desc('0 = every frame', frange=(0.0, 100.0))).value
        self.markers = p('publish_markers', True, _desc('publish RViz markers')).value
        self.marker_rate_hz = p('marker_rate_hz', 2.0, _desc('markers published at most this often '
                                                             '(visualisation only)', read_only=True,
                                                             frange=(0.1, 100.0))).value
        self.line_width = p('marker_line_width', 0.3, _desc('marker line width [m]',
                                                            frange=(0.01, 5.0))).value
        self.max_future_s = p('max_future_stamp_s', 5.0, _desc(
            'a frame this far ahead is dropped unless the next confirms the jump [s]',
            read_only=True, frange=(0.1, 3600.0))).value
        self.stamp_guard = StampGuard(self.max_future_s)
        period = p('diagnostics_period_s', 1.0, _desc('diagnostics period [s]', read_only=True,
                                                      frange=(0.1, 60.0))).value
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.forecaster = Forecaster(self.checkpoint, device=self.device,
                                     num_threads=self.num_threads)
        self.live = LivePredictor(self.forecaster, max_agents=self.max_agents,
                                  drop_after_s=drop_after, min_history_steps=self.min_history,
                                  frame_id=self.frame_id)
        self.history = self.live.history
        self.lanes = None
        self.lights: dict[str, str] = {}
        if self.map_file:
            self._load_map_file(self.map_file)
        self.counts = dict(frames=0, predicted=0, skipped=0, dropped_messages=0, dropped_tracks=0,
                           bad_map=0, bad_lights=0, resets=0, model_failures=0)
        self.last_problem = ''
        self.rate = RateMeter()
        self.latency = LatencyStats()
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._pending = None            # (stamp_ns, receive_monotonic_ns, ids) of the newest frame
        self._last_predict = 0.0
        self._latest_for_markers = None
        self._closing = False

        self.pub = self.create_publisher(PredictionArray, 'v2x/predictions', PREDICTIONS_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, 'v2x/predictions/markers', 10)
        self.diag = DiagnosticsPublisher(self)
        self.create_subscription(TrackArray, 'v2x/fused/tracks', self._on_tracks, TRACKS_QOS)
        self.create_subscription(LaneMap, 'v2x/map', self._on_map, MAP_QOS)
        self.create_subscription(TrafficLightArray, 'v2x/traffic_lights', self._on_lights, 10)
        self.create_timer(period, self._publish_diagnostics)
        # Markers are built from Python objects (slow at 100+ agents): a timer in the executor
        # thread draws the newest prediction at marker_rate_hz, so inference never waits on them.
        self.create_timer(1.0 / self.marker_rate_hz, self._publish_markers)
        self._worker = threading.Thread(target=self._work, name='copad-inference', daemon=True)
        self._worker.start()
        self.get_logger().info(f'model: {self.forecaster.name}'
                               + (f' ({self.forecaster.problem})' if self.forecaster.problem else ''))

    # ----------------------------------------------------------------- parameters
    def _on_set_parameters(self, params):
        from rcl_interfaces.msg import SetParametersResult
        for prm in params:
            if prm.name == 'min_history_steps':
                self.min_history = self.live.min_history_steps = prm.value
            elif prm.name == 'predict_rate_hz':
                self.rate_hz = prm.value
            elif prm.name == 'publish_markers':
                self.markers = prm.value
            elif prm.name == 'frame_id':
                self.frame_id = self.live.frame_id = prm.value
        return SetParametersResult(successful=True)

    # ----------------------------------------------------------------- inputs
    def _problem(self, what: str) -> None:
        self.last_problem = what
        self.get_logger().warn(what, throttle_duration_sec=2.0)

    def _on_tracks(self, msg: TrackArray) -> None:
        received = time.monotonic_ns()
        try:
            arrays = convert.track_array_to_arrays(msg, strict=False)
        except Exception as exc:  # noqa: BLE001 - a malformed message must not stop the node
            self.counts['dropped_messages'] += 1
            self._problem(f'dropped fused frame: {exc}')
            return
        if arrays.frame_id != self.frame_id:
            self.counts['dropped_messages'] += 1
            self._problem(f'dropped fused frame in frame {arrays.frame_id!r} (expected '
                          f'{self.frame_id!r})')
            return
        before = self.stamp_guard.dropped
        frames = self.stamp_guard.admit(arrays.stamp_ns, arrays)
        if self.stamp_guard.dropped > before:
            self.counts['dropped_messages'] += self.stamp_guard.dropped - before
            self._problem(f'fused frame: {self.stamp_guard.last_reason}')
        for frame in frames:
            self._store(frame, received)

    def _store(self, arrays, received: int) -> None:
        with self._cond:
            report = self.live.add_frame(arrays)
            if report.dropped_tracks:
                self.counts['dropped_tracks'] += report.dropped_tracks
                self._problem(report.problem)
            if report.reset:
                self.counts['resets'] += 1
                self.get_logger().info('stamps went backwards: history reset')
            self.counts['frames'] += 1
            if self._pending is not None:
                self.counts['skipped'] += 1
            self._pending = (arrays.stamp_ns, received)
            self._cond.notify()

    def _on_map(self, msg: LaneMap) -> None:
        try:
            from copad_dataset.scene import HDMap
            lanes = convert.lane_map_to_lanes(msg)
            # An HDMap object: the model's lane vectors are computed once per map, not per frame.
            self.lanes = HDMap(map_id=msg.map_id, lanes={lane.lane_id: lane for lane in lanes})
            self.get_logger().info(f'map {msg.map_id!r}: {len(lanes)} lanes')
        except Exception as exc:  # noqa: BLE001
            self.counts['bad_map'] += 1
            self._problem(f'ignored map message (kept the previous map): {exc}')

    def _on_lights(self, msg: TrafficLightArray) -> None:
        try:
            d = convert.lights_msg_to_arrays(msg)
            self.lights = dict(zip(d['lane_id'].tolist(), d['color'][:, 0].tolist()))
        except Exception as exc:  # noqa: BLE001
            self.counts['bad_lights'] += 1
            self._problem(f'ignored traffic-light message: {exc}')

    def _load_map_file(self, path: str) -> None:
        from copad_dataset.reader import read_hdmap
        try:
            self.lanes = read_hdmap(Path(path))
        except Exception as exc:  # noqa: BLE001
            self.get_logger().error(f'map_file {path}: {exc}; waiting for /v2x/map instead')

    # ----------------------------------------------------------------- inference
    def _work(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._closing:
                    self._cond.wait(0.2)
                if self._closing:
                    return
                if self.rate_hz > 0 and time.monotonic() - self._last_predict < 1.0 / self.rate_hz:
                    self._cond.wait(max(0.0, 1.0 / self.rate_hz -
                                        (time.monotonic() - self._last_predict)))
                    continue
                stamp_ns, received = self._pending
                self._pending = None
                snap = self.live.snapshot()
                lanes, lights = self.lanes, dict(self.lights)
            self._last_predict = time.monotonic()
            try:
                self._predict_and_publish(snap, stamp_ns, received, lanes, lights)
            except Exception as exc:  # noqa: BLE001 - keep serving
                self.counts['model_failures'] += 1
                self._problem(f'prediction failed: {exc!r}')

    def _predict_and_publish(self, snap, stamp_ns, received, lanes, lights) -> None:
        arrays, fallback_reason = self.live.predict(lanes, lights, snapshot=snap)
        if fallback_reason:
            self.counts['model_failures'] += 1
            self._problem(f'model failed, constant velocity used: {fallback_reason}')
        # Serialized straight from numpy (copad_msgs_py.cdr): building ~20k Point objects per
        # frame would cost more than the model.
        self.pub.publish(encode_prediction_array(arrays))
        self.latency.add((time.monotonic_ns() - received) / 1e9)
        self.rate.tick()
        self.counts['predicted'] += 1
        if self.markers:
            self._latest_for_markers = arrays     # drawn by the marker timer, off this thread

    def _publish_markers(self) -> None:
        arrays, self._latest_for_markers = self._latest_for_markers, None
        if arrays is not None and self.markers:
            self.marker_pub.publish(self._markers(arrays))

    def _markers(self, p) -> MarkerArray:
        out = MarkerArray()
        clear = Marker(action=Marker.DELETEALL)      # stale markers of the previous frame go
        clear.header.frame_id = p.frame_id
        out.markers.append(clear)
        stamp = convert.rclpy_factory().time(p.stamp_ns)
        from geometry_msgs.msg import Point
        for i in range(len(p)):
            for k in range(p.positions.shape[1]):
                m = Marker(type=Marker.LINE_STRIP, action=Marker.ADD, ns='copad_predictions',
                           id=i * p.positions.shape[1] + k)
                m.header.frame_id, m.header.stamp = p.frame_id, stamp
                m.scale.x = float(self.line_width)
                m.pose.orientation.w = 1.0
                m.color.r, m.color.g, m.color.b = 0.1, 0.4, 1.0
                m.color.a = float(0.15 + 0.85 * p.probability[i, k])
                m.points = [Point(x=float(x), y=float(y)) for x, y in p.positions[i, k].tolist()]
                out.markers.append(m)
        return out

    # ----------------------------------------------------------------- diagnostics
    def _publish_diagnostics(self) -> None:
        with self._lock:
            agents = len(self.history)
        lat = self.latency.summary_ms()
        level = OK
        message = 'ok'
        if self.forecaster.is_fallback:
            level, message = WARN, f'constant-velocity fallback ({self.forecaster.problem})'
        if self.lanes is None:
            level = max(level, WARN)
            message = message if message != 'ok' else 'no map yet'
        values = dict(model=self.forecaster.name, rate_hz=self.rate.rate(), agents=agents,
                      latency_p50_ms=lat['p50_ms'], latency_p99_ms=lat['p99_ms'],
                      map_lanes=len(self.lanes.lanes) if self.lanes is not None else 0,
                      last_problem=self.last_problem, **self.counts)
        self.diag.publish([self.diag.status('copad_predictor: prediction', level, message, values,
                                            hardware_id='copad_predictor')])

    def close(self) -> None:
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        self._worker.join(timeout=5)

    def count_callback_error(self, exc: Exception) -> None:
        self.counts['callback_errors'] = self.counts.get('callback_errors', 0) + 1
        self.last_problem = f'callback failed: {type(exc).__name__}: {exc}'


def main(args=None) -> None:
    run_node(PredictorNode, args)


if __name__ == '__main__':
    main()
