"""Node-level fuzz test (issue 12): both nodes as processes in an isolated domain, the sample bag
as the valid traffic, and a seeded mix of hostile messages on every input topic at the same time.

Asserts: both nodes alive; every output valid (fused tracks: every number finite, covariances
symmetric PSD; predictions: finite positions and scales, probabilities >= 0 summing to 1;
markers: finite points); after the mix, valid input gives a valid prediction stamped within the
first 1 s (10 frames) of that input; peak RSS of each node bounded.

Short and seeded in ``make test`` (~15 s of mix). ``make fuzz`` runs it long
(``COPAD_FUZZ_SECONDS=300``, ``COPAD_FUZZ_SEED``) and prints the fusion node's RSS slope.
"""
import os
import random
import struct
import threading
import time

import numpy as np
import pytest

from copad_msgs_py.diagnostics import FUSION_STATUS
from copad_testing import pid_exists, play_bag, start_fusion, start_predictor
from copad_testing.assertions import stamp_ns
from copad_testing.frames import make_tracks
from copad_testing.ros import LATCHED_QOS, latest_status_values

pytestmark = [pytest.mark.integration, pytest.mark.slow]
SECONDS = float(os.environ.get('COPAD_FUZZ_SECONDS', '15'))
SEED = int(os.environ.get('COPAD_FUZZ_SEED', '12'))
STEP = 100_000_000
SPOOF_NS = 777            # stamp mark of our own spoofed /v2x/fused/tracks frames
X0, Y0 = 419_000.0, 4_730_000.0


def _rss_mb(pid, key='VmRSS'):
    try:
        with open(f'/proc/{pid}/status') as f:
            for line in f:
                if line.startswith(key + ':'):
                    return int(line.split()[1]) / 1024
    except FileNotFoundError:
        pass
    return float('nan')


class Hostile:
    """Seeded hostile messages (message objects or raw CDR bytes) for one topic kind."""

    def __init__(self, seed):
        self.rng = random.Random(seed)
        self.np = np.random.default_rng(seed)

    def tracks(self, source, stamp):
        from rclpy.serialization import serialize_message
        r, g = self.rng, self.np
        n = r.choice([1, 3, 20, 200])
        ids = g.integers(0, 2**64 - 1, n, dtype=np.uint64, endpoint=True) if r.random() < 0.5 \
            else np.arange(n, dtype=np.uint64)
        pos = np.stack([X0 + g.uniform(0, 200, n), Y0 + g.uniform(0, 200, n)], 1)
        kind = r.choice(['huge', 'nonfinite', 'stamp', 'frame', 'garbage', 'claim', 'many',
                         'cov', 'codes'])
        if kind == 'stamp':
            stamp = r.choice([0, 1, -5 * 10**9, stamp - 5 * 10**7 * 10**9,
                              stamp + 10**7 * 10**9, stamp])
        if source == 3:                              # our spoofed fused frames: marked
            stamp = (stamp // 1000) * 1000 + SPOOF_NS
        frame_id = 'map'
        if kind == 'frame':
            frame_id = r.choice(['', 'odom', 'm' * 10000, 'map\u00e9'])
        msg = make_tracks(stamp, ids, pos, velocities=g.normal(0, 5, (n, 2)), source=source,
                          frame_id=frame_id)
        if kind == 'many':                           # beyond caps.max_tracks_per_frame
            msg = make_tracks(stamp, np.arange(2000), np.tile([X0, Y0], (2000, 1)),
                              source=source)
        bad = [1e39, -1e39, 1e308, -1e308, float('nan'), float('inf'), -float('inf')]
        for t in msg.tracks[:5]:
            if kind == 'huge':
                t.position.x, t.velocity.y = r.choice(bad[:4]), r.choice(bad[:4])
            elif kind == 'nonfinite':
                t.position.y, t.heading, t.size.x = r.choice(bad[4:]), r.choice(bad), r.choice(bad)
            elif kind == 'cov':
                t.covariance = np.full(16, r.choice(bad))
            elif kind == 'codes':
                t.type, t.sub_type, t.tag, t.agent_index = 200, 255, 77, 255
        if kind == 'garbage':
            # (never 0 bytes: rclpy publishing an empty serialized message stalls that
            # publisher's own stream to reliable readers in other processes -- a test artefact)
            return bytes(self.np.integers(0, 256, r.choice([1, 3, 40, 5000]), dtype=np.uint8))
        if kind == 'claim':
            buf = bytearray(serialize_message(msg))
            struct.pack_into('<I', buf, 20, r.choice([2**22, 2**32 - 1, n + 1]))
            return bytes(buf[:r.choice([len(buf), len(buf) // 2])])
        return msg

    def lane_map(self):
        from rclpy.serialization import serialize_message

        from copad_dataset.scene import LaneSegmentData
        from copad_msgs_py.convert import lanes_to_lane_map
        r = self.rng
        kind = r.choice(['claim', 'long_id', 'garbage', 'nonfinite'])
        if kind == 'claim':                          # lanes length field says 2^22, 4 MiB total
            buf = serialize_message(lanes_to_lane_map([], 'hostile'))
            return bytes(buf[:-4]) + struct.pack('<I', 2**22) + bytes(4 * 2**20)
        if kind == 'garbage':
            # (never 0 bytes: rclpy publishing an empty serialized message stalls that
            # publisher's own stream to reliable readers in other processes -- a test artefact)
            return bytes(self.np.integers(0, 256, 2000, dtype=np.uint8))
        lane = LaneSegmentData(lane_id='L' * (2**20 if kind == 'long_id' else 3),
                               centerline=np.array([[X0, Y0], [X0 + 10.0,
                                                    float('nan') if kind == 'nonfinite' else Y0]]),
                               is_intersection=False, turn_direction='NONE',
                               has_traffic_control=False, lane_type='', l_neighbor_id=None,
                               r_neighbor_id=None, predecessors=[], successors=[])
        return lanes_to_lane_map([lane], 'hostile')

    def lights(self):
        return bytes(self.np.integers(0, 256, self.rng.choice([1, 10, 3000]), dtype=np.uint8))


def _check_fused(msgs):
    """Problems of the fusion node's output (our spoofed frames on the same topic skipped)."""
    bad = []
    for m in msgs:
        if stamp_ns(m) % 1000 == SPOOF_NS:
            continue
        for t in m.tracks:
            nums = np.array([t.position.x, t.position.y, t.position.z, t.heading, t.velocity.x,
                             t.velocity.y, t.size.x, t.size.y, t.size.z, *t.covariance])
            c = np.asarray(t.covariance, np.float64).reshape(4, 4)
            if not np.isfinite(nums).all() or not np.allclose(c, c.T) \
                    or np.linalg.eigvalsh(c)[0] < -1e-9 * (1 + np.abs(c).max()):
                bad.append(f'fused stamp {stamp_ns(m)} track {t.id}: {nums.tolist()}')
    return bad


def _check_predictions(msgs):
    bad = []
    for m in msgs:
        for a in m.agents:
            p = np.array([mo.probability for mo in a.modes], np.float64)
            pts = np.array([(q.x, q.y) for mo in a.modes for q in mo.positions], np.float64)
            sc = np.array([(q.x, q.y) for mo in a.modes for q in mo.scales], np.float64)
            if not (np.isfinite(p).all() and (p >= 0).all() and abs(p.sum() - 1) <= 1e-4
                    and np.isfinite(pts).all() and np.isfinite(sc).all() and (sc >= 0).all()):
                bad.append(f'prediction stamp {stamp_ns(m)} agent {a.track_id}: p={p.tolist()}')
    return bad


def _check_markers(msgs):
    return [f'marker {mk.id}' for m in msgs for mk in m.markers
            if not all(np.isfinite([q.x, q.y, q.z]).all() for q in mk.points)]


def test_fuzz_both_nodes_with_the_sample_bag_and_hostile_input(ros_isolation, ros_client):
    from copad_msgs.msg import LaneMap, PredictionArray, TrackArray, TrafficLightArray
    from visualization_msgs.msg import MarkerArray
    preds = ros_client.collect('/v2x/predictions', PredictionArray)
    fused = ros_client.collect('/v2x/fused/tracks', TrackArray)
    markers = ros_client.collect('/v2x/predictions/markers', MarkerArray)
    from diagnostic_msgs.msg import DiagnosticArray
    diag = ros_client.collect('/diagnostics', DiagnosticArray)
    fusion = start_fusion(ros_isolation, {'diagnostics_period_s': 0.5})
    predictor = start_predictor(ros_isolation)
    pubs = {'veh': ros_client.publisher('/v2x/vehicle/tracks', TrackArray),
            'road': ros_client.publisher('/v2x/infrastructure/tracks', TrackArray),
            'fused': ros_client.publisher('/v2x/fused/tracks', TrackArray),
            'map': ros_client.publisher('/v2x/map', LaneMap, LATCHED_QOS),
            'lights': ros_client.publisher('/v2x/traffic_lights', TrafficLightArray)}
    for key in ('veh', 'road', 'fused', 'map'):
        ros_client.wait_for_subscribers(pubs[key], timeout=90)     # start-up under load
    ros_client.wait_for_publishers('/v2x/predictions', timeout=90)
    time.sleep(1.0)

    # --- the mix: the bag (valid) and a hostile thread on every input topic
    hostile = Hostile(SEED)
    stop = threading.Event()
    sent = {'n': 0, 'errors': []}

    def attack():
        t_bag = 1_626_155_000 * 10**9
        maps = 0
        while not stop.is_set():
            key = hostile.rng.choice(['veh', 'veh', 'road', 'road', 'fused', 'map', 'lights'])
            try:
                if key == 'map':
                    if maps >= 3:                   # a few maps (each up to 4 MiB)
                        continue
                    maps += 1
                    msg = hostile.lane_map()
                elif key == 'lights':
                    msg = hostile.lights()
                else:                               # fused: spoofed, stamps marked
                    msg = hostile.tracks({'veh': 1, 'road': 2, 'fused': 3}[key], t_bag)
                pubs[key].publish(msg)
                sent['n'] += 1
            except Exception as exc:  # noqa: BLE001 - a test bug, reported below
                sent['errors'].append(repr(exc))
            t_bag += STEP
            time.sleep(hostile.rng.choice([0.005, 0.02, 0.05]))

    thread = threading.Thread(target=attack, daemon=True)
    thread.start()
    rss = []
    deadline = time.monotonic() + SECONDS
    bag = None
    try:
        while time.monotonic() < deadline:
            if bag is None or bag.popen.poll() is not None:
                bag = play_bag(ros_isolation, rate=1.0,
                               duration=min(30.0, max(1.0, deadline - time.monotonic())),
                               name=f'play_{len(rss)}')
            rss.append((time.monotonic(), _rss_mb(fusion.pid), _rss_mb(predictor.pid)))
            time.sleep(1.0)
    finally:
        stop.set()
        thread.join(timeout=10)
    if bag is not None and bag.popen.poll() is None:
        ros_isolation.processes.stop(bag)
    assert not sent['errors'], sent['errors'][:3]
    assert sent['n'] >= 10                      # a real mix was sent (fewer under heavy load)
    assert fusion.alive(), fusion.output()[-3000:]
    assert predictor.alive(), predictor.output()[-3000:]

    # --- valid input after the mix: a clean scene, vehicle + roadside at 10 Hz
    time.sleep(1.0)
    diag_before = latest_status_values(diag, FUSION_STATUS)
    n_before = len(preds.items)
    t0 = (1_626_155_000 + 100_000) * 10**9            # a fresh time, after everything sent
    ids = [11, 12, 13]
    stamps = []
    for k in range(30):
        s = t0 + k * STEP
        pos = np.stack([X0 + 1.0 * k + np.zeros(3), Y0 + 8.0 * np.arange(3)], 1)
        pubs['road'].publish(make_tracks(s, [501, 502, 503], pos + [0.3, 0.0],
                                         velocities=np.tile([10.0, 0.0], (3, 1)), source=2))
        pubs['veh'].publish(make_tracks(s, ids, pos, velocities=np.tile([10.0, 0.0], (3, 1))))
        stamps.append(s)
        time.sleep(0.1)
    first_second = set(stamps[:10])
    try:
        got = preds.wait_for(1, timeout=20, predicate=lambda m: stamp_ns(m) in first_second and
                             len(m.agents) > 0, what='a prediction within 1 s of valid input')
    except AssertionError as exc:
        f_after = sorted(((stamp_ns(m) - t0) / STEP, len(m.tracks), sorted(t.id for t in m.tracks)[:4]) for m in fused.messages if t0 <= stamp_ns(m) < t0 + 30 * STEP)
        p_after = [((stamp_ns(m) - t0) / STEP, len(m.agents)) for m in preds.messages[n_before:]]
        raise AssertionError(f'{exc}\nfused frames of the valid input (steps): {f_after}\n'
                             f'predictions after the mix (step, agents): {p_after}\n'
                             f'fusion diagnostics before: {diag_before}\n'
                             f'after: {latest_status_values(diag, FUSION_STATUS)}\n'
                             f'fusion log tail:\n{fusion.output()[-1500:]}\n'
                             f'predictor log tail:\n{predictor.output()[-2500:]}') from None
    after = [c.msg for c in preds.items[n_before:]]
    assert not _check_predictions(got)

    # --- every output valid, both nodes alive, memory bounded
    problems = (_check_fused(fused.messages) + _check_predictions(preds.messages)
                + _check_markers(markers.messages))
    assert not problems, f'{len(problems)} invalid outputs:\n' + '\n'.join(problems[:10])
    assert any(stamp_ns(m) in set(stamps) for m in after)
    assert fusion.alive() and predictor.alive()
    peak = (_rss_mb(fusion.pid, 'VmHWM'), _rss_mb(predictor.pid, 'VmHWM'))
    assert peak[0] < 1024 and peak[1] < 2048, f'peak RSS fusion/predictor {peak} MB'
    if len(rss) >= 60:                                   # the long run: report the RSS slope
        t, f_mb, p_mb = (np.array(c) for c in zip(*rss))
        half = len(t) // 2                               # after warm-up
        slope_f = np.polyfit((t[half:] - t[0]) / 60, f_mb[half:], 1)[0]
        slope_p = np.polyfit((t[half:] - t[0]) / 60, p_mb[half:], 1)[0]
        print(f'\nfuzz {SECONDS:.0f} s, seed {SEED}, {sent["n"]} hostile messages: RSS slope '
              f'(second half) fusion {slope_f:.2f} MB/min, predictor {slope_p:.2f} MB/min; '
              f'peak fusion {peak[0]:.0f} MB, predictor {peak[1]:.0f} MB')
    for proc in (fusion, predictor):
        assert ros_isolation.processes.stop(proc) == 0, proc.output()[-3000:]
        assert not pid_exists(proc.pid)
