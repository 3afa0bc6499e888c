"""ROS-free reading of rosbag2 bags (mcap or sqlite3) with rosbags and the copad typestore.

    from copad_bag.reader import Bag, read_track_arrays, track_table
    with Bag('bags/sample/sample.mcap') as bag:
        print(bag.topics)                       # {'/v2x/vehicle/tracks': TopicMeta(...), ...}
        for topic, bag_ns, msg in bag.messages(['/v2x/map']):
            ...
    frames = read_track_arrays(path, '/v2x/ground_truth/tracks')   # [(bag_ns, TrackArrays)]
    table = track_table(path, '/v2x/vehicle/tracks')                # one row per track and frame

``bag_ns`` is the bag (receive) time; the observation time is each message's ``header.stamp``
(``TrackArrays.stamp_ns``). ``path`` may be a bag folder or a single ``.mcap`` / ``.db3`` file.
"""
from __future__ import annotations

import heapq
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from copad_msgs_py import convert
from copad_msgs_py.arrays import TrackArrays
from copad_msgs_py.typestore import typestore

from . import topics as T
from . import mcapio
from .bagio import BagError

#: Cap on the size of a bag's metadata.yaml (read whole by rosbags).
MAX_METADATA_BYTES = 16 << 20


@dataclass
class TopicMeta:
    name: str
    msgtype: str
    count: int
    qos: list = field(default_factory=list)     # rosbags Qos of the recorded publishers


@dataclass
class RawMessage:
    topic: str
    bag_ns: int
    data: bytes
    msgtype: str
    qos: list


class Bag:
    """An open bag (use as a context manager). Errors name the bag and the reason."""

    def __init__(self, path, store=None):
        from rosbags.rosbag2 import Reader
        self.path = Path(path)
        self.store = store or typestore()
        if not self.path.exists():
            raise BagError(f'{self.path}: bag not found')
        #: .mcap / .db3 files in the bag folder that its metadata.yaml does not list (not read).
        self.ignored_files: list[Path] = []
        # mcap files are checked (footer, summary, chunk index: bounds and caps) before rosbags
        # opens them, and their messages are read by copad_bag.mcapio (bounded decompression).
        try:
            self._mcap = [mcapio.read_summary(f) for f in self._storage_files()
                          if f.suffix == '.mcap']
        except mcapio.McapError as e:
            raise BagError(f'{e}; copad-bag repair {self.path} rebuilds a bag from its intact '
                           'chunks') from None
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except Exception as e:  # noqa: BLE001 - rosbags raises several kinds
            raise BagError(f'{self.path}: cannot open as a rosbag2 bag '
                           f'({type(e).__name__}: {e})') from None
        self.topics: dict[str, TopicMeta] = {}
        for c in self._reader.connections:
            meta = self.topics.get(c.topic)
            qos = list(getattr(c.ext, 'offered_qos_profiles', []) or [])
            if meta is None:
                self.topics[c.topic] = TopicMeta(c.topic, c.msgtype, c.msgcount, qos)
            else:
                meta.count += c.msgcount
                meta.qos.extend(qos)

    def _storage_files(self) -> list[Path]:
        """The storage files of the bag: those its metadata.yaml lists (relative_file_paths, as
        rosbags reads them; BagError naming a listed file that is missing; another .mcap / .db3
        in the folder is left out and named in ``ignored_files``); IncompleteBag for a folder
        without metadata.yaml that holds storage files (a crashed / interrupted recording: also
        its ``<name>_0/`` folder)."""
        if self.path.is_file():
            return [self.path]
        meta = self.path / 'metadata.yaml'
        if not meta.is_file():
            found = mcapio.storage_files(self.path) + [
                f for d in sorted(self.path.iterdir()) if d.is_dir()
                for f in mcapio.storage_files(d)]
            if found:
                raise mcapio.IncompleteBag(self.path, f'no metadata.yaml; storage file '
                                                      f'{found[0]}')
            raise BagError(f'{self.path}: cannot open as a rosbag2 bag (no metadata.yaml, no '
                           '.mcap / .db3 file)')
        if meta.stat().st_size > MAX_METADATA_BYTES:
            raise BagError(f'{meta}: {meta.stat().st_size} bytes, over the cap of '
                           f'{MAX_METADATA_BYTES} for metadata.yaml')
        files, self.ignored_files = mcapio.bag_storage_files(self.path)
        return files

    # ------------------------------------------------------------------ metadata
    @property
    def start_ns(self) -> int:
        return int(self._reader.start_time) if self.message_count else 0

    @property
    def end_ns(self) -> int:
        """Bag time of the last message (inclusive)."""
        return int(self._reader.end_time) - 1 if self.message_count else 0

    @property
    def message_count(self) -> int:
        return int(self._reader.message_count)

    @property
    def custom_data(self) -> dict:
        meta = getattr(self._reader.storage, 'metadata', None)
        return dict(getattr(meta, 'custom', None) or {})

    def scenes(self) -> list[dict]:
        """The scene table a converted bag carries (see copad_bag.convert); [] for other bags."""
        text = self.custom_data.get('copad_bag.scenes')
        if not text:
            return []
        try:
            return json.loads(text)
        except json.JSONDecodeError as e:
            raise BagError(f'{self.path}: custom_data copad_bag.scenes is not JSON ({e})') from None

    # ------------------------------------------------------------------ messages
    def _connections(self, topics):
        if topics is None:
            return list(self._reader.connections)
        topics = [topics] if isinstance(topics, str) else list(topics)
        unknown = [t for t in topics if t not in self.topics]
        if unknown:
            raise BagError(f'{self.path}: no topic(s) {", ".join(unknown)} in the bag '
                           f'(it has: {", ".join(sorted(self.topics)) or "none"})')
        return [c for c in self._reader.connections if c.topic in set(topics)]

    def raw(self, topics=None, start_ns: int | None = None,
            stop_ns: int | None = None) -> Iterator[RawMessage]:
        """Serialized messages in bag-time order (ties in write order)."""
        conns = self._connections(topics)
        if not conns:
            return
        if self._mcap:
            try:
                yield from self._raw_mcap({c.topic for c in conns}, start_ns, stop_ns)
            except mcapio.McapError as e:
                raise BagError(f'{e}; copad-bag repair {self.path} rebuilds a bag from its '
                               'intact chunks') from None
            return
        try:
            for c, ts, data in self._reader.messages(connections=conns, start=start_ns,
                                                     stop=stop_ns):
                yield RawMessage(c.topic, int(ts), bytes(data), c.msgtype,
                                 self.topics[c.topic].qos)
        except BagError:
            raise
        except Exception as e:  # noqa: BLE001 - rosbags / sqlite raise several kinds
            raise BagError(f'{self.path}: cannot read its messages ({type(e).__name__}: '
                           f'{e})') from None

    def _raw_mcap(self, topics, start_ns, stop_ns) -> Iterator[RawMessage]:
        sources = []
        for k, summary in enumerate(self._mcap):
            chans = {cid: ch.topic for cid, ch in summary.channels.items() if ch.topic in topics}
            sources.append(_tagged(k, chans, mcapio.iter_messages(summary, chans, start_ns,
                                                                  stop_ns)))
        merged = sources[0] if len(sources) == 1 else heapq.merge(*sources,
                                                                 key=lambda m: m[:2])
        for t, _k, topic, data in merged:
            meta = self.topics.get(topic)
            if meta is None:
                continue
            yield RawMessage(topic, int(t), data, meta.msgtype, meta.qos)

    def decode(self, raw: RawMessage):
        if raw.msgtype not in self.store.types:
            raise BagError(f'{self.path}: topic {raw.topic}: type {raw.msgtype} is not in the '
                           'typestore (ROS 2 Jazzy + copad_msgs)')
        try:
            return self.store.deserialize_cdr(raw.data, raw.msgtype)
        except Exception as e:  # noqa: BLE001
            raise BagError(f'{self.path}: topic {raw.topic} at bag time {raw.bag_ns}: cannot '
                           f'decode {raw.msgtype} ({type(e).__name__}: {e})') from None

    def messages(self, topics=None, start_ns: int | None = None,
                 stop_ns: int | None = None) -> Iterator[tuple[str, int, object]]:
        """(topic, bag_ns, decoded rosbags message) in bag-time order."""
        for raw in self.raw(topics, start_ns, stop_ns):
            yield raw.topic, raw.bag_ns, self.decode(raw)

    def close(self) -> None:
        self._reader.close()

    def __enter__(self) -> 'Bag':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _tagged(k: int, chans: dict, messages) -> Iterator[tuple]:
    """(log_time, file index, topic, data) of one storage file's messages. A function, so each
    file keeps its own ``k`` and channel table (a generator expression in the loop over the
    files looked both up late: every file's channel ids were resolved with the last file's)."""
    for t, cid, data in messages:
        yield t, k, chans[cid], data


def read_messages(path, topics=None) -> Iterator[tuple[str, int, object]]:
    """(topic, bag_ns, msg) of a bag, decoded, in bag-time order."""
    with Bag(path) as bag:
        yield from bag.messages(topics)


def read_track_arrays(path, topic: str = T.VEHICLE_TRACKS, *,
                      strict: bool = True) -> list[tuple[int, TrackArrays]]:
    """[(bag_ns, TrackArrays)] of a TrackArray topic, in bag-time order."""
    with Bag(path) as bag:
        return [(ts, convert.track_array_to_arrays(m, strict=strict))
                for _, ts, m in bag.messages([topic])]


def read_predictions(path, topic: str = T.PREDICTIONS) -> list:
    """[(bag_ns, PredictionArrays)] of a PredictionArray topic (e.g. a recorded
    /v2x/predictions)."""
    with Bag(path) as bag:
        return [(ts, convert.prediction_array_to_arrays(m)) for _, ts, m in bag.messages([topic])]


def read_lane_maps(path, topic: str = T.MAP) -> list:
    """[(bag_ns, map_id, [LaneSegmentData])] of the map topic."""
    with Bag(path) as bag:
        return [(ts, str(m.map_id), convert.lane_map_to_lanes(m))
                for _, ts, m in bag.messages([topic])]


def read_traffic_lights(path, topic: str = T.TRAFFIC_LIGHTS) -> list:
    """[(bag_ns, dict of arrays)] (see copad_msgs_py.convert.lights_msg_to_arrays)."""
    with Bag(path) as bag:
        return [(ts, convert.lights_msg_to_arrays(m)) for _, ts, m in bag.messages([topic])]


def track_table(path, topic: str = T.VEHICLE_TRACKS, *, strict: bool = True) -> dict:
    """Every track of every frame of a TrackArray topic as one table (dict of equal-length
    arrays): ``frame`` (index of the message), ``bag_ns``, ``stamp_ns`` and every per-track field
    of :class:`TrackArrays` (``id``, ``position`` (R, 3), ``tag``, ...)."""
    frames = read_track_arrays(path, topic, strict=strict)
    return frames_to_table(frames)


def frames_to_table(frames: list[tuple[int, TrackArrays]]) -> dict:
    """[(bag_ns, TrackArrays)] -> the table of :func:`track_table`."""
    sizes = np.array([len(a) for _, a in frames], dtype=np.int64)
    out = {'frame': np.repeat(np.arange(len(frames)), sizes),
           'bag_ns': np.repeat(np.array([ts for ts, _ in frames], dtype=np.int64), sizes),
           'stamp_ns': np.repeat(np.array([a.stamp_ns for _, a in frames], dtype=np.int64), sizes)}
    empty = TrackArrays()
    for name in TrackArrays.PER_TRACK:
        parts = [getattr(a, name) for _, a in frames]
        out[name] = np.concatenate(parts) if parts else getattr(empty, name)
    return out
