"""Replay the serialized messages of one or more bags with rclpy, on schedule.

Scheduling: the first message (of the ``--start`` window) is due at a monotonic start time ``t0``;
a message at bag time ``b`` is due at ``t0 + (b - b_first) / rate``. Deadlines are absolute, so
small lateness never accumulates over a long bag. The bytes are published as recorded
(``Publisher.publish(raw_bytes)``), on the recorded topic and type, with the QoS of the recorded
publishers (the latched map: reliable + transient local, depth 1; see
:func:`copad_bag.topics.to_rclpy_qos`).

Several bags are merged by bag time. ``--start S`` skips the first S seconds of bag time; the last
skipped message of every latched topic is still published first, so late-joining nodes get the
map. ``--loop`` restarts from the beginning after the end, with a new ``t0``: stamps and /clock
repeat, so subscribers see them jump backwards once per loop.

/clock: without ``--clock`` a recorded /clock topic (converted bags have one) is played like any
other topic. ``--clock [HZ]`` instead generates /clock at HZ per wall-clock second (the bag's own
/clock is then not played). The generated time is the bag time, except in bags made by
``copad-bag convert``: there it is the observation (stamp) time of the scene being played (bag
time minus the scene's shift from the scene table in the metadata), i.e. the same time base as
the recorded /clock and the header stamps, so ``now() - header.stamp`` stays meaningful in every
scene; between two scenes it keeps the previous scene's time base, then jumps.
"""
from __future__ import annotations

import bisect
import heapq
import itertools
import json
import queue
import sys
import threading
import time
from array import array
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import topics as T
from .bagio import BagError
from .reader import Bag


@dataclass
class PlayOptions:
    rate: float = 1.0
    loop: bool = False
    start_s: float = 0.0
    duration_s: float | None = None      # play at most this much bag time per pass
    topics: list[str] | None = None
    clock_hz: float | None = None        # generate /clock at this wall rate; None: don't
    wait_for_subscribers: int = 0        # wait until every publisher has this many subscribers
    wait_timeout_s: float = 10.0
    delay_s: float = 0.0                 # sleep after creating the publishers
    linger_s: float = 0.5                # at the end, wait this long at most for acknowledgements
    max_loops: int | None = None         # with loop: stop after this many passes
    progress: bool = False
    ros_args: list[str] = field(default_factory=list)


@dataclass
class PlaySummary:
    published: int = 0
    per_topic: dict = field(default_factory=dict)
    passes: int = 0
    clock_published: int = 0
    wall_s: float = 0.0
    late_ns: array = field(default_factory=lambda: array('q'))  # publish - deadline [ns]
    interrupted: bool = False

    def stats(self) -> dict:
        late = np.asarray(self.late_ns, dtype=np.float64) / 1e6
        pct = (lambda q: float(np.percentile(late, q)) if len(late) else 0.0)
        return dict(published=self.published, per_topic=dict(self.per_topic), passes=self.passes,
                    clock_generated=self.clock_published, wall_s=round(self.wall_s, 3),
                    timing_error_ms_p50=round(pct(50), 3), timing_error_ms_p99=round(pct(99), 3),
                    timing_error_ms_max=round(float(late.max()) if len(late) else 0.0, 3),
                    interrupted=self.interrupted)

    def text(self) -> str:
        s = self.stats()
        lines = [f'published {s["published"]} messages in {s["passes"]} pass(es), '
                 f'{s["wall_s"]:.2f} s wall'
                 + (f', {s["clock_generated"]} generated /clock' if s['clock_generated'] else '')
                 + (' (interrupted)' if s['interrupted'] else ''),
                 f'timing error p50 {s["timing_error_ms_p50"]:.3f} ms, '
                 f'p99 {s["timing_error_ms_p99"]:.3f} ms, max {s["timing_error_ms_max"]:.3f} ms']
        lines += [f'  {topic}: {n}' for topic, n in sorted(s['per_topic'].items())]
        return '\n'.join(lines)


class Player:
    """Plays ``bags`` (paths) with ``options``; :meth:`run` blocks until done or stopped."""

    def __init__(self, bags, options: PlayOptions | None = None, stop=None, log=None):
        from copad_msgs_py.stop import StopRequest
        self.paths = [Path(p) for p in bags]
        if not self.paths:
            raise BagError('no bag given')
        self.opt = options or PlayOptions()
        if not (self.opt.rate > 0 and np.isfinite(self.opt.rate)):
            raise BagError(f'--rate must be > 0 (got {self.opt.rate})')
        if self.opt.start_s < 0:
            raise BagError(f'--start must be >= 0 s (got {self.opt.start_s})')
        if self.opt.clock_hz is not None and not self.opt.clock_hz > 0:
            raise BagError(f'--clock rate must be > 0 Hz (got {self.opt.clock_hz})')
        self.stop = stop or StopRequest()
        self.log = log or (lambda text: print(text, file=sys.stderr, flush=True))
        self.topic_types: dict[str, str] = {}
        self.topic_qos: dict[str, list] = {}
        for p in self.paths:
            with Bag(p) as bag:
                for name, meta in bag.topics.items():
                    known = self.topic_types.setdefault(name, meta.msgtype)
                    if known != meta.msgtype:
                        raise BagError(f'{p}: topic {name} has type {meta.msgtype}, but another '
                                       f'bag has it as {known}')
                    self.topic_qos.setdefault(name, []).extend(meta.qos)
        if self.opt.topics:
            missing = [t for t in self.opt.topics if t not in self.topic_types]
            if missing:
                raise BagError(f'topic(s) {", ".join(missing)} in none of the bags '
                               f'({", ".join(map(str, self.paths))}); they have: '
                               f'{", ".join(sorted(self.topic_types))}')
            self.play_topics = list(dict.fromkeys(self.opt.topics))
        else:
            self.play_topics = sorted(self.topic_types)
        if self.opt.clock_hz is not None and T.CLOCK in self.play_topics:
            self.play_topics.remove(T.CLOCK)     # generated instead
        self.topic_counts: dict[str, int] = {}
        for p in self.paths:
            with Bag(p) as bag:
                for name, meta in bag.topics.items():
                    self.topic_counts[name] = self.topic_counts.get(name, 0) + meta.count
        if not any(self.topic_counts.get(t, 0) for t in self.play_topics) and \
                self.opt.clock_hz is None:
            raise BagError(f'{", ".join(map(str, self.paths))}: no messages to play on '
                           f'{", ".join(self.play_topics) or "any topic"}')
        # Scene table of converted bags: (bag start, bag - stamp) to generate /clock in stamp time.
        self.scene_shifts: list[tuple[int, int]] = []
        for p in self.paths:
            with Bag(p) as bag:
                self.scene_shifts += [(int(sc['bag_start_ns']), int(sc['bag_minus_stamp_ns']))
                                      for sc in bag.scenes()]
        self.scene_shifts.sort()
        self.summary = PlaySummary()

    # ------------------------------------------------------------------ messages
    def _merged(self, bags, start_ns, stop_ns):
        iters = [((r.bag_ns, i, r) for r in b.raw(self._topics_in(b), start_ns, stop_ns))
                 for i, b in enumerate(bags)]
        for bag_ns, _, raw in heapq.merge(*iters, key=lambda x: (x[0], x[1])):
            yield raw

    def _topics_in(self, bag):
        return [t for t in self.play_topics if t in bag.topics]

    def _latched_before(self, bags, start_ns) -> list:
        """Last message before ``start_ns`` of every transient-local topic."""
        latched = [t for t in self.play_topics
                   if self.topic_qos.get(t) and all(q.durability.name == 'TRANSIENT_LOCAL'
                                                    for q in self.topic_qos[t])]
        last = {}
        for b in bags:
            topics = [t for t in latched if t in b.topics]
            if topics:
                for r in b.raw(topics, None, start_ns):
                    if r.topic not in last or r.bag_ns >= last[r.topic].bag_ns:
                        last[r.topic] = r
        return sorted(last.values(), key=lambda r: r.bag_ns)

    def clock_time(self, bag_ns: int) -> int:
        """Generated /clock value at bag time ``bag_ns`` (see the module doc)."""
        k = bisect.bisect_right(self.scene_shifts, (bag_ns, 2**63)) - 1
        return bag_ns - (self.scene_shifts[k][1] if k >= 0 else 0)

    # ------------------------------------------------------------------ timing
    def _sleep_until(self, deadline_ns: int) -> bool:
        """Sleep until the monotonic deadline; False if stopped meanwhile."""
        while True:
            if self.stop.is_set():
                return False
            left = deadline_ns - time.monotonic_ns()
            if left <= 0:
                return True
            if left > 60_000_000:
                self.stop.wait(0.05)
            else:
                time.sleep(left / 1e9)

    # ------------------------------------------------------------------ main
    def run(self) -> PlaySummary:
        from rclpy.executors import ExternalShutdownException

        from .rosutil import ros_node
        t_begin = time.monotonic()
        try:
            with ros_node('copad_bag_player', self.opt.ros_args) as (context, node):
                self._context = context
                pubs = self._make_publishers(node)
                self._wait_for_subscribers(pubs)
                if self.opt.delay_s > 0:
                    self.stop.wait(self.opt.delay_s)
                bags = [Bag(p) for p in self.paths]
                try:
                    while not self.stop.is_set() and context.ok():
                        before = self.summary.published + self.summary.clock_published
                        self._one_pass(bags, pubs)
                        self.summary.passes += 1
                        if self.summary.published + self.summary.clock_published == before:
                            break            # nothing in the window: do not spin on --loop
                        if not self.opt.loop or (self.opt.max_loops is not None
                                                 and self.summary.passes >= self.opt.max_loops):
                            break
                finally:
                    for b in bags:
                        b.close()
                self._flush(pubs)
        except (KeyboardInterrupt, ExternalShutdownException):
            self.summary.interrupted = True
        self.summary.interrupted |= self.stop.is_set()
        self.summary.wall_s = time.monotonic() - t_begin
        return self.summary

    def _flush(self, pubs) -> None:
        """Before the publishers go away: give reliable subscribers up to ``linger_s`` to
        acknowledge everything (returns early when they did), so the last messages of the bag are
        not lost when the player exits right after publishing them. (Fast DDS acknowledges on its
        heartbeat, about 1-2 s later, so a full wait would make every play that much longer.)"""
        from rclpy.duration import Duration
        deadline = time.monotonic() + self.opt.linger_s
        pending = list(pubs.values())
        while pending and time.monotonic() < deadline and not self.stop.is_set():
            pending = [p for p in pending if not p.wait_for_all_acked(Duration(nanoseconds=0))]
            if pending:
                self.stop.wait(0.01)

    def _make_publishers(self, node) -> dict:
        pubs = {}
        for topic in self.play_topics:
            type_name = self.topic_types[topic]
            try:
                cls = T.import_rclpy_type(type_name)
            except (ImportError, AttributeError, ValueError) as e:
                if self.opt.topics:
                    raise BagError(f'topic {topic}: message type {type_name} is not available '
                                   f'to rclpy here ({e})') from None
                self.log(f'copad-bag play: skipping {topic}: type {type_name} not available '
                         f'to rclpy ({e})')
                continue
            pubs[topic] = node.create_publisher(cls, topic, T.to_rclpy_qos(self.topic_qos[topic]))
        if self.opt.clock_hz is not None:
            from rosgraph_msgs.msg import Clock
            pubs[T.CLOCK] = node.create_publisher(Clock, T.CLOCK,
                                                  T.to_rclpy_qos([T.STREAM_QOS]))
        self.log(f'copad-bag play: publishing {len(pubs)} topic(s): {", ".join(sorted(pubs))}')
        return pubs

    def _wait_for_subscribers(self, pubs) -> None:
        n = self.opt.wait_for_subscribers
        if n <= 0:
            return
        deadline = time.monotonic() + self.opt.wait_timeout_s
        waiting = dict(pubs)
        while waiting and not self.stop.is_set():
            waiting = {t: p for t, p in waiting.items() if p.get_subscription_count() < n}
            if not waiting:
                break
            if time.monotonic() > deadline:
                self.log(f'copad-bag play: after {self.opt.wait_timeout_s:.1f} s still fewer than '
                         f'{n} subscriber(s) on {", ".join(sorted(waiting))}; playing anyway')
                break
            self.stop.wait(0.02)

    def _one_pass(self, bags, pubs) -> None:
        s = self.summary
        first = min(b.start_ns for b in bags if b.message_count) if any(
            b.message_count for b in bags) else 0
        start_ns = first + int(round(self.opt.start_s * 1e9))
        stop_ns = None if self.opt.duration_s is None else \
            start_ns + int(round(self.opt.duration_s * 1e9))
        rate = self.opt.rate
        if self.opt.start_s > 0:
            for r in self._latched_before(bags, start_ns):
                if r.topic in pubs:
                    pubs[r.topic].publish(r.data)
                    s.published += 1
                    s.per_topic[r.topic] = s.per_topic.get(r.topic, 0) + 1
        clock_pub = pubs.get(T.CLOCK) if self.opt.clock_hz is not None else None
        if clock_pub is not None:
            from builtin_interfaces.msg import Time
            from rosgraph_msgs.msg import Clock
            period_ns = int(1e9 / self.opt.clock_hz)
        end_ns = max(b.end_ns for b in bags)
        bar = None
        if self.opt.progress:
            from tqdm import tqdm
            total = (min(end_ns, stop_ns) if stop_ns else end_ns) - start_ns
            bar = tqdm(total=round(max(total, 0) / 1e9, 1), unit='s', desc='play')
        # Read ahead in a thread (chunk loading / decompression off the publishing path) and
        # take the first message before t0, so that opening the bag does not make it late.
        messages = _prefetch(self._merged(bags, start_ns, stop_ns), self.stop)
        first_raw = next(messages, None)
        t0 = time.monotonic_ns()
        next_tick = t0
        shown = 0.0
        try:
            for raw in itertools.chain([first_raw] if first_raw is not None else [], messages):
                if raw.topic not in pubs:
                    continue
                deadline = t0 + int((raw.bag_ns - start_ns) / rate)
                while clock_pub is not None and next_tick <= deadline:
                    if not self._sleep_until(next_tick):
                        return
                    now = self.clock_time(start_ns + int((next_tick - t0) * rate))
                    clock_pub.publish(Clock(clock=Time(sec=now // 1_000_000_000,
                                                       nanosec=now % 1_000_000_000)))
                    s.clock_published += 1
                    next_tick += period_ns
                if not self._sleep_until(deadline) or not self._context.ok():
                    return
                s.late_ns.append(time.monotonic_ns() - deadline)
                pubs[raw.topic].publish(raw.data)
                s.published += 1
                s.per_topic[raw.topic] = s.per_topic.get(raw.topic, 0) + 1
                if bar is not None:
                    pos = round((raw.bag_ns - start_ns) / 1e9, 1)
                    if pos > shown:
                        bar.update(pos - shown)
                        shown = pos
        finally:
            if bar is not None:
                bar.close()


_END = object()


def _prefetch(iterable, stop, size: int = 2000):
    """Iterate ``iterable`` in a daemon thread, ``size`` items ahead (exceptions re-raised)."""
    q: queue.Queue = queue.Queue(maxsize=size)

    def work():
        try:
            for item in iterable:
                while True:
                    if stop.is_set():
                        return
                    try:
                        q.put(item, timeout=0.1)
                        break
                    except queue.Full:
                        continue
        except BaseException as e:  # noqa: BLE001 - handed to the consumer
            q.put(e)
        finally:
            q.put(_END)

    threading.Thread(target=work, name='copad-bag-prefetch', daemon=True).start()
    while True:
        item = q.get()
        if item is _END:
            return
        if isinstance(item, BaseException):
            raise item
        yield item


def play(bags, options: PlayOptions | None = None, summary_json: str | None = None) -> PlaySummary:
    """Play and print the summary (and write it as JSON to ``summary_json`` when given)."""
    from copad_msgs_py.stop import StopRequest
    stop = StopRequest().install()
    try:
        player = Player(bags, options, stop=stop)
        summary = player.run()
    finally:
        stop.restore()
    print(summary.text(), flush=True)
    if summary_json:
        Path(summary_json).write_text(json.dumps(summary.stats(), indent=1))
    return summary
