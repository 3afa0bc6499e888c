"""Topic names, types and QoS of CoPAD bags, and QoS translation rosbags <-> rclpy.

Everything here is ROS-free except :func:`to_rclpy_qos` / :func:`from_rclpy_qos`, which import
rclpy lazily.
"""
from __future__ import annotations

from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)

VEHICLE_TRACKS = '/v2x/vehicle/tracks'
ROADSIDE_TRACKS = '/v2x/infrastructure/tracks'
GROUND_TRUTH_TRACKS = '/v2x/ground_truth/tracks'
MAP = '/v2x/map'
TRAFFIC_LIGHTS = '/v2x/traffic_lights'
CLOCK = '/clock'
PREDICTIONS = '/v2x/predictions'

TRACK_ARRAY = 'copad_msgs/msg/TrackArray'
LANE_MAP = 'copad_msgs/msg/LaneMap'
TRAFFIC_LIGHT_ARRAY = 'copad_msgs/msg/TrafficLightArray'
PREDICTION_ARRAY = 'copad_msgs/msg/PredictionArray'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'

#: Topics a converted bag contains, with their types.
TOPIC_TYPES = {
    CLOCK: CLOCK_TYPE,
    MAP: LANE_MAP,
    TRAFFIC_LIGHTS: TRAFFIC_LIGHT_ARRAY,
    VEHICLE_TRACKS: TRACK_ARRAY,
    ROADSIDE_TRACKS: TRACK_ARRAY,
    GROUND_TRUTH_TRACKS: TRACK_ARRAY,
}

#: Depth a volatile topic is published with at least (the player may burst at high rates).
PLAY_DEPTH = 100

_DEFAULT_TIME = QosTime(0, 0)   # "unspecified": the middleware default (infinite)


def make_qos(*, reliable: bool = True, transient_local: bool = False,
             depth: int = PLAY_DEPTH) -> Qos:
    """A rosbags :class:`Qos` as written into ``offered_qos_profiles`` of the bag metadata."""
    return Qos(history=QosHistory.KEEP_LAST, depth=int(depth),
               reliability=QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               durability=(QosDurability.TRANSIENT_LOCAL if transient_local
                           else QosDurability.VOLATILE),
               deadline=_DEFAULT_TIME, lifespan=_DEFAULT_TIME,
               liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=_DEFAULT_TIME,
               avoid_ros_namespace_conventions=False)


#: Latched: a late subscriber still gets the last map.
LATCHED_QOS = make_qos(reliable=True, transient_local=True, depth=1)
#: Every other topic of a converted bag.
STREAM_QOS = make_qos(reliable=True, transient_local=False, depth=PLAY_DEPTH)

TOPIC_QOS = {topic: (LATCHED_QOS if topic == MAP else STREAM_QOS) for topic in TOPIC_TYPES}


def _finite_time(t: QosTime):
    """A recorded duration -> (sec, nsec) for rclpy, or None for 'unspecified / infinite'."""
    if (t.sec, t.nsec) == (0, 0) or t.sec >= 2**31 - 1:
        return None
    return t.sec, t.nsec


def to_rclpy_qos(profiles: list[Qos] | tuple = (), *, min_depth: int = PLAY_DEPTH):
    """rclpy QoSProfile to publish a recorded topic with.

    Like ``ros2 bag play``: reliability / durability of the recorded publishers when they all
    agree; when they differ, the more compatible choice (best effort, volatile). No recorded
    profile: reliable, volatile. Depth: the recorded depth for transient-local topics (depth 1 =
    latched), at least ``min_depth`` for volatile ones.
    """
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    profiles = list(profiles or ())
    reliable = all(p.reliability != QosReliability.BEST_EFFORT for p in profiles)
    latched = bool(profiles) and all(p.durability == QosDurability.TRANSIENT_LOCAL
                                     for p in profiles)
    depths = [p.depth for p in profiles if p.depth > 0]
    if latched:
        depth = max(depths) if depths else 1
    else:
        depth = max([min_depth, *depths])
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                     reliability=ReliabilityPolicy.RELIABLE if reliable
                     else ReliabilityPolicy.BEST_EFFORT,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                     else DurabilityPolicy.VOLATILE)
    if profiles:
        p = profiles[0]
        for name in ('deadline', 'lifespan'):
            t = _finite_time(getattr(p, name))
            if t is not None and all(getattr(q, name) == getattr(p, name) for q in profiles):
                setattr(qos, name, Duration(seconds=t[0], nanoseconds=t[1]))
    return qos


def from_rclpy_qos(profile) -> Qos:
    """rclpy QoSProfile (e.g. of a discovered publisher) -> rosbags :class:`Qos`."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    def time(d) -> QosTime:
        ns = int(d.nanoseconds) if d is not None else 0
        if ns <= 0 or ns >= 2**63 - 1:
            return _DEFAULT_TIME
        return QosTime(*divmod(ns, 1_000_000_000))

    history = {HistoryPolicy.KEEP_LAST: QosHistory.KEEP_LAST,
               HistoryPolicy.KEEP_ALL: QosHistory.KEEP_ALL}.get(profile.history,
                                                                 QosHistory.SYSTEM_DEFAULT)
    reliability = {ReliabilityPolicy.RELIABLE: QosReliability.RELIABLE,
                   ReliabilityPolicy.BEST_EFFORT: QosReliability.BEST_EFFORT}.get(
        profile.reliability, QosReliability.SYSTEM_DEFAULT)
    durability = {DurabilityPolicy.TRANSIENT_LOCAL: QosDurability.TRANSIENT_LOCAL,
                  DurabilityPolicy.VOLATILE: QosDurability.VOLATILE}.get(
        profile.durability, QosDurability.SYSTEM_DEFAULT)
    return Qos(history=history, depth=int(profile.depth), reliability=reliability,
               durability=durability, deadline=time(profile.deadline),
               lifespan=time(profile.lifespan), liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=time(profile.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


def import_rclpy_type(type_name: str):
    """'pkg/msg/Name' -> the rclpy message class (ImportError/AttributeError with the name)."""
    import importlib
    parts = type_name.split('/')
    if len(parts) != 3:
        raise ValueError(f'bad message type {type_name!r}; expected pkg/msg/Name')
    module = importlib.import_module(f'{parts[0]}.{parts[1]}')
    return getattr(module, parts[2])
