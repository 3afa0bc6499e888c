"""An rclpy node for tests: its own context on the isolated domain, spun in a background thread,
with collectors that wait with timeouts and fail with messages that say what was seen."""
from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)

#: Reliable, keep-all-ish: what a test wants to see every message.
RELIABLE_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_LAST)
#: Latched topics (/v2x/map): a late subscriber still gets the last message.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         history=HistoryPolicy.KEEP_LAST)
SENSOR_QOS = qos_profile_sensor_data


class CollectTimeout(AssertionError):
    """A collector did not see what it waited for in time (an AssertionError, so pytest shows it)."""


@dataclass
class Collected:
    """One received message with its receive time (monotonic and wall clock, ns)."""

    msg: object
    received_ns: int
    received_wall_ns: int


@dataclass
class TopicCollector:
    """Stores every message of one topic; ``wait_for`` blocks with a timeout."""

    topic: str
    type_name: str
    items: list[Collected] = field(default_factory=list)
    _cond: threading.Condition = field(default_factory=threading.Condition)
    subscription: object = None

    def _on_msg(self, msg) -> None:
        with self._cond:
            self.items.append(Collected(msg, time.monotonic_ns(), time.time_ns()))
            self._cond.notify_all()

    @property
    def messages(self) -> list:
        with self._cond:
            return [c.msg for c in self.items]

    def clear(self) -> None:
        with self._cond:
            self.items.clear()

    def wait_for(self, count: int = 1, timeout: float = 10.0, predicate=None,
                 what: str | None = None) -> list:
        """Wait until ``count`` messages (that satisfy ``predicate``, if given) have arrived.

        Raises :class:`CollectTimeout` naming the topic, what was waited for and what came.
        """
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                hits = [c.msg for c in self.items if predicate is None or predicate(c.msg)]
                if len(hits) >= count:
                    return hits
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(timeout=min(left, 0.1))
        pubs = self.subscription.handle and _count_publishers(self) if self.subscription else '?'
        raise CollectTimeout(
            f'timed out after {timeout:.1f} s waiting for {count} message(s) on {self.topic} '
            f'[{self.type_name}]{" (" + what + ")" if what else ""}: got {len(hits)} matching of '
            f'{len(self.items)} received; publishers on the topic: {pubs}')


def _count_publishers(collector: TopicCollector):
    try:
        return collector._node.count_publishers(collector.topic)  # type: ignore[attr-defined]
    except Exception:  # noqa: BLE001
        return '?'


class RosTestNode:
    """An rclpy context + node on ``domain_id``, spun by a background executor thread."""

    def __init__(self, domain_id: int, name: str = 'copad_test_client'):
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name=f'{name}-spin', daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - context shut down under us
                if not self.context.ok():
                    return
                raise

    def collect(self, topic: str, msg_type, qos: QoSProfile = RELIABLE_QOS) -> TopicCollector:
        """Subscribe to ``topic`` and keep every message."""
        c = TopicCollector(topic, f'{msg_type.__module__}.{msg_type.__name__}')
        c._node = self.node  # type: ignore[attr-defined]
        c.subscription = self.node.create_subscription(msg_type, topic, c._on_msg, qos)
        return c

    def publisher(self, topic: str, msg_type, qos: QoSProfile = RELIABLE_QOS):
        return self.node.create_publisher(msg_type, topic, qos)

    @staticmethod
    def _wait_until(count_now, count: int, timeout: float, what: str) -> None:
        """Poll ``count_now()`` until it reaches ``count``; CollectTimeout naming ``what``."""
        deadline = time.monotonic() + timeout
        while count_now() < count:
            if time.monotonic() > deadline:
                raise CollectTimeout(f'{what} after {timeout:.1f} s (wanted {count}, have '
                                     f'{count_now()})')
            time.sleep(0.02)

    def wait_for_subscribers(self, publisher, count: int = 1, timeout: float = 10.0) -> None:
        """Block until ``publisher`` has ``count`` matched subscriptions (discovery done)."""
        self._wait_until(publisher.get_subscription_count, count, timeout,
                         f'no subscriber on {publisher.topic_name}')

    def wait_for_publishers(self, topic: str, count: int = 1, timeout: float = 10.0) -> None:
        """Block until ``topic`` has ``count`` publishers in the graph (the node under test is up)."""
        self._wait_until(lambda: self.node.count_publishers(topic), count, timeout,
                         f'no publisher on {topic}')

    def wait_for_subscriptions(self, topic: str, count: int = 1, timeout: float = 10.0) -> None:
        """Block until ``topic`` has ``count`` subscriptions in the graph (e.g. the predictor
        subscribed to the fusion node's output, so no fused frame is published before it
        listens)."""
        self._wait_until(lambda: self.node.count_subscribers(topic), count, timeout,
                         f'no subscriber on {topic}')
        # The graph leads the publishers' match (by seconds at times, see wait_for_diagnostics,
        # which waits for the fusion node's writer itself).
        time.sleep(0.2)

    def wait_for_diagnostics(self, *names: str, timeout: float = 20.0) -> None:
        """Block until ``/diagnostics`` has carried a status of each node named (a status name
        starting with it, e.g. ``'copad_predictor'``). A node publishes them from a timer, so this
        says its executor is spinning: a node whose subscriptions are matched (``wait_for_*``)
        may still be finishing its start-up (loading the model, freezing start-up objects out of
        the garbage collector) while frames sent to it pile up in its reader queue, and a queue
        of 10 frames is 1 s of a 10 Hz stream. A status that reports
        ``matched_subscribers.<topic>`` (the fusion node: its fused-track writer) must also
        show as many matched readers as the graph shows subscriptions on that topic (so the
        fusion's first frame reaches the predictor, not only the graph entry of its
        subscription)."""
        from diagnostic_msgs.msg import DiagnosticArray
        if getattr(self, '_diagnostics', None) is None:
            self._diagnostics = self.collect('/diagnostics', DiagnosticArray)
        deadline = time.monotonic() + timeout
        seen = lambda: {n for n in names for m in self._diagnostics.messages  # noqa: E731
                        for st in m.status if st.name.startswith(n)}
        self._wait_until(lambda: len(seen()), len(names), timeout,
                         f'no /diagnostics status from {", ".join(sorted(set(names) - seen()))}')
        while (missing := self._unmatched(names)):
            if time.monotonic() > deadline:
                raise CollectTimeout(f'after {timeout:.1f} s a writer has not matched every '
                                     f'subscription the graph shows: {"; ".join(missing)}')
            time.sleep(0.02)

    def _unmatched(self, names) -> list[str]:
        """``matched_subscribers.<topic>`` values of the newest status of each node named that
        are below the subscriptions the graph shows on that topic: the ROS graph lists a
        subscription before the DDS writer of a node has matched it, and a frame that writer
        publishes before it has is not delivered to it (a predictor started just after the
        fusion node missed the first 0.2-0.6 s of fused frames, tests/test_readme_example.py).
        -> ['<status>: <topic> matched N of M', ...]"""
        from .matching import unmatched
        return unmatched(self._diagnostics.messages, names, self.node.count_subscribers)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        try:
            self.executor.shutdown(timeout_sec=1)
            self.node.destroy_node()
        finally:
            if self.context.ok():
                rclpy.shutdown(context=self.context)

    def __enter__(self) -> 'RosTestNode':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def latest_status_values(collector: TopicCollector, name: str) -> dict | None:
    """The key/values of the newest ``/diagnostics`` status called ``name`` (e.g.
    ``copad_msgs_py.diagnostics.FUSION_STATUS``) among a collector's messages, as strings;
    None if none yet."""
    from copad_msgs_py.diagnostics import values_of
    for msg in reversed(collector.messages):
        v = values_of(msg)
        if name in v:
            return v[name]
    return None


def predictor_topics(ros_client, markers: bool = False) -> dict:
    """What a test of copad-predictor-node listens to and feeds: collectors of
    ``/v2x/predictions`` ('preds'), ``/diagnostics`` ('diag') and, with ``markers``, the RViz
    markers ('markers'), and a publisher on ``/v2x/fused/tracks`` ('pub')."""
    from copad_msgs.msg import PredictionArray, TrackArray
    from diagnostic_msgs.msg import DiagnosticArray
    out = dict(preds=ros_client.collect('/v2x/predictions', PredictionArray),
               diag=ros_client.collect('/diagnostics', DiagnosticArray),
               pub=ros_client.publisher('/v2x/fused/tracks', TrackArray))
    if markers:
        from visualization_msgs.msg import MarkerArray
        out['markers'] = ros_client.collect('/v2x/predictions/markers', MarkerArray)
    return out


def wait_predictor_ready(ros_client, topics: dict, timeout: float = 20.0) -> None:
    """Block until the predictor started after :func:`predictor_topics` has subscribed to the
    fused tracks and advertised its predictions."""
    ros_client.wait_for_subscribers(topics['pub'], timeout=timeout)
    ros_client.wait_for_publishers('/v2x/predictions', timeout=timeout)
    ros_client.wait_for_diagnostics('copad_predictor', timeout=timeout)
