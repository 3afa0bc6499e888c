"""Conversions between copad_msgs messages and numpy arrays.

One implementation serves both message worlds: the rclpy classes (``copad_msgs.msg``) and the
rosbags typestore classes (:func:`copad_msgs_py.typestore.typestore`). Both have the same field names,
so *reading* a message is duck-typed, and *building* one goes through a :class:`MessageFactory`
that knows the classes (every field is passed by keyword; numeric arrays are passed as numpy arrays, which both accept).

Validation (``strict=True``, the default): NaN/inf in any float field, a covariance of the wrong
length and enum values outside the named constants raise :class:`MessageConversionError` naming
the field (``tracks[3].position.x``). With ``strict=False`` these are passed through unchanged
(NaN stays NaN, unknown codes stay as they are) so that a node can repair or drop each track and
report why; the nodes use that mode and :mod:`copad_fusion.validation`.

Bounds (both modes, ``limits``: :class:`copad_msgs_py.cdr_read.Limits`): the number of tracks,
agents, modes, points, lanes, lane points, lane references and lights, and the length of every
string, are checked *before* the message's elements are read or copied; a message beyond them
raises :class:`MessageConversionError` naming the field and the cap. Strings are copied once per
lane or light (never per point). For untrusted bytes use :mod:`copad_msgs_py.cdr_read`, which
checks the claimed lengths before rclpy allocates anything.
"""
from __future__ import annotations

import numpy as np

from copad_msgs_py import codes
from copad_msgs_py.arrays import PredictionArrays, TrackArrays
from copad_msgs_py.cdr_read import Limits
from copad_msgs_py.errors import MessageConversionError

NS = 1_000_000_000
DEFAULT_LIMITS = Limits()
#: Most modes / points per mode of one predicted agent (the model gives 6 x 50).
MAX_MODES, MAX_POINTS = 64, 1000


def _count(n: int, cap: int, field: str) -> int:
    if n > cap:
        raise MessageConversionError(field, f'{n} elements, at most {cap} allowed')
    return n


def _text(value, cap: int, field: str) -> str:
    """A string field, its length checked before it is copied."""
    if len(value) > cap:
        raise MessageConversionError(field, f'string of {len(value)} characters, at most {cap} '
                                            'allowed')
    return str(value)


# ----------------------------------------------------------------------------- factories
class MessageFactory:
    """The message classes of one world (rclpy or rosbags) under one interface."""

    def __init__(self, classes: dict):
        self.c = classes

    def time(self, ns: int):
        sec, nsec = divmod(int(ns), NS)
        return self.c['Time'](sec=sec, nanosec=nsec)

    def duration(self, ns: int):
        sec, nsec = divmod(int(ns), NS)
        return self.c['Duration'](sec=sec, nanosec=nsec)

    def header(self, stamp_ns: int, frame_id: str):
        return self.c['Header'](stamp=self.time(stamp_ns), frame_id=frame_id)

    def point(self, x, y, z=0.0):
        return self.c['Point'](x=float(x), y=float(y), z=float(z))

    def vector3(self, x, y, z=0.0):
        return self.c['Vector3'](x=float(x), y=float(y), z=float(z))


_RCLPY_FACTORY = None


def rclpy_factory() -> MessageFactory:
    """Factory for the live rclpy interfaces (needs the built copad_msgs)."""
    global _RCLPY_FACTORY
    if _RCLPY_FACTORY is None:
        from builtin_interfaces.msg import Duration, Time
        from geometry_msgs.msg import Point, Vector3
        from std_msgs.msg import Header

        import copad_msgs.msg as m
        classes = dict(Time=Time, Duration=Duration, Header=Header, Point=Point, Vector3=Vector3,
                       Track=m.Track, TrackArray=m.TrackArray, PredictedMode=m.PredictedMode,
                       AgentPrediction=m.AgentPrediction, PredictionArray=m.PredictionArray,
                       LaneSegment=m.LaneSegment, LaneMap=m.LaneMap, TrafficLight=m.TrafficLight,
                       TrafficLightArray=m.TrafficLightArray)
        _RCLPY_FACTORY = MessageFactory(classes)
    return _RCLPY_FACTORY


def rosbags_factory(store=None) -> MessageFactory:
    """Factory for rosbags typestore classes (offline bag writing, no rclpy needed)."""
    from copad_msgs_py.typestore import typestore
    store = store or typestore()
    t = store.types
    classes = dict(Time=t['builtin_interfaces/msg/Time'], Duration=t['builtin_interfaces/msg/Duration'],
                   Header=t['std_msgs/msg/Header'], Point=t['geometry_msgs/msg/Point'],
                   Vector3=t['geometry_msgs/msg/Vector3'])
    for name in ('Track', 'TrackArray', 'PredictedMode', 'AgentPrediction', 'PredictionArray',
                 'LaneSegment', 'LaneMap', 'TrafficLight', 'TrafficLightArray'):
        classes[name] = t[f'copad_msgs/msg/{name}']
    return MessageFactory(classes)


def stamp_ns(header) -> int:
    """header.stamp as integer nanoseconds."""
    return int(header.stamp.sec) * NS + int(header.stamp.nanosec)


# ----------------------------------------------------------------------------- validation
def _check_finite(values: np.ndarray, field: str, names: tuple[str, ...]) -> None:
    bad = ~np.isfinite(values)
    if bad.any():
        row, col = np.argwhere(bad.reshape(len(values), -1))[0]
        name = names[col] if col < len(names) else f'[{col}]'
        raise MessageConversionError(f'tracks[{row}].{field}{name}',
                                     f'not finite ({values.reshape(len(values), -1)[row, col]})')


def _check_enum(values: np.ndarray, limit: int, field: str, what: tuple[str, ...] | int) -> None:
    bad = values >= limit
    if bad.any():
        row = int(np.argmax(bad))
        raise MessageConversionError(f'tracks[{row}].{field}',
                                     f'unknown value {int(values[row])} (known: 0..{limit - 1})')


# ----------------------------------------------------------------------------- tracks
def track_array_to_arrays(msg, *, strict: bool = True, limits: Limits | None = None) -> TrackArrays:
    """TrackArray (rclpy or rosbags) -> :class:`TrackArrays`. See the module doc for ``strict``
    and ``limits``."""
    lim = limits or DEFAULT_LIMITS
    tracks = msg.tracks
    m = _count(len(tracks), lim.max_tracks, 'tracks')
    out = TrackArrays.empty(m, stamp_ns=stamp_ns(msg.header),
                            frame_id=_text(msg.header.frame_id, lim.max_string, 'header.frame_id'))
    if m == 0:
        return out
    # One pass over the tracks collecting plain tuples, then one numpy conversion per field.
    scalars = np.array([(t.id, t.source, t.type, t.sub_type, t.tag, t.agent_index) for t in tracks],
                       dtype=np.uint64)
    floats = np.array([(t.position.x, t.position.y, t.position.z, t.heading,
                        t.velocity.x, t.velocity.y, t.velocity.z,
                        t.size.x, t.size.y, t.size.z) for t in tracks], dtype=np.float64)
    cov = [np.asarray(t.covariance, dtype=np.float64) for t in tracks]
    bad_len = [i for i, c in enumerate(cov) if c.shape != (16,)]
    if bad_len:
        raise MessageConversionError(f'tracks[{bad_len[0]}].covariance',
                                     f'has {cov[bad_len[0]].size} values, expected 16')
    out.id = scalars[:, 0].astype(np.uint64)
    out.source, out.type, out.sub_type, out.tag, out.agent_index = (
        scalars[:, k].astype(np.uint8) if not strict or (scalars[:, k] < 256).all()
        else scalars[:, k] for k in range(1, 6))
    out.position = floats[:, 0:3]
    out.heading = floats[:, 3]
    out.velocity = floats[:, 4:7]
    out.size = floats[:, 7:10]
    out.covariance = np.stack(cov).reshape(m, 4, 4)
    prov = np.array([(t.vehicle_track_id, t.roadside_track_id) for t in tracks], dtype=np.uint64)
    out.vehicle_track_id, out.roadside_track_id = prov[:, 0].copy(), prov[:, 1].copy()
    if strict:
        validate_track_arrays(out)
    return out


def validate_track_arrays(a: TrackArrays) -> None:
    """Raise :class:`MessageConversionError` on non-finite floats or unknown enum codes."""
    _check_finite(a.position, 'position', ('.x', '.y', '.z'))
    _check_finite(a.heading, 'heading', ('',))
    _check_finite(a.velocity, 'velocity', ('.x', '.y', '.z'))
    _check_finite(a.size, 'size', ('.x', '.y', '.z'))
    _check_finite(a.covariance, 'covariance', ())
    _check_enum(a.source, len(codes.SOURCE_NAMES), 'source', codes.SOURCE_NAMES)
    _check_enum(a.type, len(codes.OBJECT_TYPES), 'type', codes.OBJECT_TYPES)
    _check_enum(a.sub_type, len(codes.SUB_TYPES), 'sub_type', codes.SUB_TYPES)
    _check_enum(a.tag, codes.TAG_AGENT + 1, 'tag', 4)


def arrays_to_track_array(a: TrackArrays, factory: MessageFactory | None = None, *,
                          strict: bool = True):
    """:class:`TrackArrays` -> TrackArray message of the factory's world (rclpy by default)."""
    f = factory or rclpy_factory()
    if strict:
        validate_track_arrays(a)
    Track = f.c['Track']
    ids, veh_ids, road_ids = a.id.tolist(), a.vehicle_track_id.tolist(), a.roadside_track_id.tolist()
    small = np.stack([a.source, a.type, a.sub_type, a.tag, a.agent_index], axis=1).tolist()
    pos, vel, size = a.position.tolist(), a.velocity.tolist(), a.size.tolist()
    heading = a.heading.tolist()
    cov = a.covariance.reshape(len(a), 16).astype(np.float64)
    tracks = [Track(id=ids[i], source=small[i][0], type=small[i][1], sub_type=small[i][2],
                    tag=small[i][3], agent_index=small[i][4],
                    position=f.point(*pos[i]), heading=heading[i],
                    velocity=f.vector3(*vel[i]), size=f.vector3(*size[i]),
                    covariance=cov[i].copy(),
                    vehicle_track_id=veh_ids[i], roadside_track_id=road_ids[i])
              for i in range(len(a))]
    return f.c['TrackArray'](header=f.header(a.stamp_ns, a.frame_id), tracks=tracks)


# ----------------------------------------------------------------------------- predictions
def arrays_to_prediction_array(p: PredictionArrays, factory: MessageFactory | None = None):
    """:class:`PredictionArrays` -> PredictionArray (modes ordered as given)."""
    f = factory or rclpy_factory()
    n, k, t, _ = p.positions.shape
    if p.probability.shape != (n, k):
        raise MessageConversionError('probability', f'shape {p.probability.shape}, expected {(n, k)}')
    if not np.isfinite(p.positions).all():
        raise MessageConversionError('positions', 'not finite')
    pos = p.positions.tolist()
    scl = p.scales.tolist() if p.scales is not None else None
    prob = p.probability.astype(np.float32).tolist()
    agents = []
    for i in range(n):
        modes = [f.c['PredictedMode'](
            probability=prob[i][j],
            positions=[f.point(x, y) for x, y in pos[i][j]],
            scales=[f.vector3(x, y) for x, y in scl[i][j]] if scl is not None else [])
            for j in range(k)]
        agents.append(f.c['AgentPrediction'](track_id=int(p.track_id[i]), type=int(p.type[i]),
                                             sub_type=int(p.sub_type[i]), modes=modes))
    return f.c['PredictionArray'](header=f.header(p.stamp_ns, p.frame_id),
                                  time_step=f.duration(p.time_step_ns), model=p.model,
                                  agents=agents)


def prediction_array_to_arrays(msg, *, limits: Limits | None = None) -> PredictionArrays:
    """PredictionArray -> :class:`PredictionArrays`; every agent must have the same K and T
    (at most ``limits.max_tracks`` agents, :data:`MAX_MODES` modes, :data:`MAX_POINTS` points)."""
    lim = limits or DEFAULT_LIMITS
    agents = msg.agents
    n = _count(len(agents), lim.max_tracks, 'agents')
    k = _count(len(agents[0].modes), MAX_MODES, 'agents[0].modes') if n else 0
    t = _count(len(agents[0].modes[0].positions), MAX_POINTS,
               'agents[0].modes[0].positions') if n and k else 0
    model = _text(msg.model, lim.max_string, 'model')
    frame_id = _text(msg.header.frame_id, lim.max_string, 'header.frame_id')
    for i, ag in enumerate(agents):
        if len(ag.modes) != k:
            raise MessageConversionError(f'agents[{i}].modes', f'{len(ag.modes)} modes, expected {k}')
        for j, mode in enumerate(ag.modes):
            if len(mode.positions) != t:
                raise MessageConversionError(f'agents[{i}].modes[{j}].positions',
                                             f'{len(mode.positions)} points, expected {t}')
            if len(mode.scales) not in (0, t):
                raise MessageConversionError(f'agents[{i}].modes[{j}].scales',
                                             f'{len(mode.scales)} scales, expected 0 or {t}')
    positions = np.array([[[(q.x, q.y) for q in mode.positions] for mode in ag.modes]
                          for ag in agents], dtype=np.float64).reshape(n, k, t, 2)
    has_scales = n > 0 and k > 0 and all(len(mode.scales) == t and t > 0
                                         for ag in agents for mode in ag.modes)
    scales = np.array([[[(q.x, q.y) for q in mode.scales] for mode in ag.modes] for ag in agents],
                      dtype=np.float64).reshape(n, k, t, 2) if has_scales else None
    return PredictionArrays(
        stamp_ns=stamp_ns(msg.header), frame_id=frame_id,
        time_step_ns=int(msg.time_step.sec) * NS + int(msg.time_step.nanosec), model=model,
        track_id=np.array([a.track_id for a in agents], dtype=np.uint64),
        type=np.array([a.type for a in agents], dtype=np.uint8),
        sub_type=np.array([a.sub_type for a in agents], dtype=np.uint8),
        probability=np.array([[m.probability for m in a.modes] for a in agents],
                             dtype=np.float32).reshape(n, k),
        positions=positions, scales=scales)


# ----------------------------------------------------------------------------- lane map
def lanes_to_lane_map(lanes, map_id: str, stamp_ns_: int = 0, frame_id: str = 'map',
                      origin=(0.0, 0.0), factory: MessageFactory | None = None):
    """Lane segments (copad_dataset.scene.LaneSegmentData) -> LaneMap."""
    f = factory or rclpy_factory()
    ox, oy = float(origin[0]), float(origin[1])
    turn = {name: i for i, name in enumerate(codes.TURN_DIRECTIONS)}
    msgs = []
    for lane in lanes:
        direction = str(lane.turn_direction).upper()
        if direction not in turn:
            raise MessageConversionError(f'lane {lane.lane_id}.turn_direction',
                                         f'unknown {direction!r}; known: {codes.TURN_DIRECTIONS}')
        msgs.append(f.c['LaneSegment'](
            id=str(lane.lane_id),
            centerline=[f.point(x - ox, y - oy) for x, y in np.asarray(lane.centerline).tolist()],
            is_intersection=bool(lane.is_intersection), turn_direction=turn[direction],
            has_traffic_control=bool(lane.has_traffic_control), lane_type=str(lane.lane_type or ''),
            predecessors=[str(x) for x in lane.predecessors],
            successors=[str(x) for x in lane.successors],
            left_neighbor_id=str(lane.l_neighbor_id or ''),
            right_neighbor_id=str(lane.r_neighbor_id or '')))
    return f.c['LaneMap'](header=f.header(stamp_ns_, frame_id), map_id=map_id, lanes=msgs)


def lane_map_to_lanes(msg, *, strict: bool = True, limits: Limits | None = None,
                      report: dict | None = None) -> list:
    """LaneMap -> list of copad_dataset.scene.LaneSegmentData.

    Every length is checked before the lane's fields are copied (``limits``). The lane count and
    the total of points always raise beyond their caps. A problem of one lane (unknown turn code,
    a non-finite point, too many points or references, a string too long) raises with
    ``strict=True``; with ``strict=False`` that lane is left out and counted in ``report``
    (``{reason: count}``, reasons ``bad_turn_direction``, ``nonfinite_point``, ``too_many_points``,
    ``too_many_refs``, ``string_too_long``)."""
    from copad_dataset.scene import LaneSegmentData
    lim = limits or DEFAULT_LIMITS
    lanes = msg.lanes
    _count(len(lanes), lim.max_lanes, 'lanes')
    total = sum(len(lane.centerline) for lane in lanes)
    _count(total, lim.max_points, 'lanes[].centerline (all lanes)')
    out = []
    for i, lane in enumerate(lanes):
        try:
            if lane.turn_direction >= len(codes.TURN_DIRECTIONS):
                raise MessageConversionError(f'lanes[{i}].turn_direction',
                                             f'unknown value {lane.turn_direction}')
            _count(len(lane.centerline), lim.max_lane_points, f'lanes[{i}].centerline')
            for name in ('predecessors', 'successors'):
                refs = getattr(lane, name)
                _count(len(refs), lim.max_lane_refs, f'lanes[{i}].{name}')
                for j, x in enumerate(refs):
                    _text(x, lim.max_string, f'lanes[{i}].{name}[{j}]')
            for name in ('id', 'lane_type', 'left_neighbor_id', 'right_neighbor_id'):
                _text(getattr(lane, name), lim.max_string, f'lanes[{i}].{name}')
            pts = np.array([(p.x, p.y) for p in lane.centerline], dtype=np.float64).reshape(-1, 2)
            if not np.isfinite(pts).all():
                raise MessageConversionError(f'lanes[{i}].centerline', 'not finite')
        except MessageConversionError as exc:
            if strict:
                raise
            if report is not None:
                key = ('bad_turn_direction' if 'turn_direction' in exc.field
                       else 'nonfinite_point' if 'finite' in exc.reason
                       else 'string_too_long' if 'string' in exc.reason
                       else 'too_many_points' if 'centerline' in exc.field else 'too_many_refs')
                report[key] = report.get(key, 0) + 1
            continue
        out.append(LaneSegmentData(
            lane_id=str(lane.id), centerline=pts, is_intersection=bool(lane.is_intersection),
            turn_direction=codes.TURN_DIRECTIONS[lane.turn_direction],
            has_traffic_control=bool(lane.has_traffic_control), lane_type=str(lane.lane_type),
            l_neighbor_id=str(lane.left_neighbor_id) or None,
            r_neighbor_id=str(lane.right_neighbor_id) or None,
            predecessors=[str(x) for x in lane.predecessors],
            successors=[str(x) for x in lane.successors]))
    return out


# ----------------------------------------------------------------------------- traffic lights
def lights_to_msg(stamp_ns_: int, position, direction, lane_id, color, remain,
                  frame_id: str = 'map', factory: MessageFactory | None = None):
    """Rows of one timestamp (R lights) -> TrafficLightArray. ``color``: (R, 3) strings."""
    f = factory or rclpy_factory()
    col = codes.color_codes(np.asarray(color).reshape(-1, 3)).tolist()
    rem = np.asarray(remain, dtype=np.float32).reshape(-1, 3)
    pos = np.asarray(position, dtype=np.float64).reshape(-1, 2).tolist()
    lights = [f.c['TrafficLight'](position=f.point(*pos[i]), direction=float(direction[i]),
                                  lane_id=str(lane_id[i]),
                                  colors=np.asarray(col[i], dtype=np.uint8),
                                  remaining=rem[i].copy())
              for i in range(len(pos))]
    return f.c['TrafficLightArray'](header=f.header(stamp_ns_, frame_id), lights=lights)


def lights_msg_to_arrays(msg, *, limits: Limits | None = None) -> dict:
    """TrafficLightArray -> dict of arrays: position (R,2), direction, lane_id, color (R,3) str,
    remaining (R,3). At most ``limits.max_tracks`` lights, lane ids of ``limits.max_string``."""
    lim = limits or DEFAULT_LIMITS
    lights = msg.lights
    _count(len(lights), lim.max_tracks, 'lights')
    for i, light in enumerate(lights):
        _text(light.lane_id, lim.max_string, f'lights[{i}].lane_id')
        if len(light.colors) != 3 or len(light.remaining) != 3:
            raise MessageConversionError(f'lights[{i}].colors', 'expected 3 colours and 3 times')
    colors = np.array([list(l.colors) for l in lights], dtype=np.int64).reshape(-1, 3)
    if (colors >= len(codes.COLORS)).any():
        row = int(np.argwhere(colors >= len(codes.COLORS))[0, 0])
        raise MessageConversionError(f'lights[{row}].colors', 'unknown colour code')
    return dict(stamp_ns=stamp_ns(msg.header),
                position=np.array([(l.position.x, l.position.y) for l in lights]).reshape(-1, 2),
                direction=np.array([l.direction for l in lights], dtype=np.float64),
                lane_id=np.array([l.lane_id for l in lights], dtype=str),
                color=np.asarray(codes.COLORS)[colors],
                remaining=np.array([list(l.remaining) for l in lights],
                                   dtype=np.float32).reshape(-1, 3))
