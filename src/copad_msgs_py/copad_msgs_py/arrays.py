"""The numpy form of the copad_msgs arrays (ROS-free, so cores and offline tools can use it)."""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np


def _z(*tail, dtype=np.float64):
    return np.zeros((0, *tail), dtype=dtype)


@dataclass
class TrackArrays:
    """M tracks of one TrackArray message as a struct of arrays.

    Shapes and units follow ``msg/Track.msg``: positions/velocities/sizes in metres (per second),
    heading in radians, covariance (M, 4, 4) over [x, y, vx, vy] (all zeros = unknown).
    """

    stamp_ns: int = 0                       # header.stamp as integer nanoseconds
    frame_id: str = 'map'
    id: np.ndarray = field(default_factory=lambda: _z(dtype=np.uint64))        # (M,)
    source: np.ndarray = field(default_factory=lambda: _z(dtype=np.uint8))     # (M,) SOURCE_*
    type: np.ndarray = field(default_factory=lambda: _z(dtype=np.uint8))       # (M,) TYPE_*
    sub_type: np.ndarray = field(default_factory=lambda: _z(dtype=np.uint8))   # (M,) SUB_TYPE_*
    tag: np.ndarray = field(default_factory=lambda: _z(dtype=np.uint8))        # (M,) TAG_*
    agent_index: np.ndarray = field(default_factory=lambda: _z(dtype=np.uint8))  # (M,)
    position: np.ndarray = field(default_factory=lambda: _z(3))                # (M, 3) [m]
    heading: np.ndarray = field(default_factory=lambda: _z())                  # (M,) [rad]
    velocity: np.ndarray = field(default_factory=lambda: _z(3))                # (M, 3) [m/s]
    size: np.ndarray = field(default_factory=lambda: _z(3))                    # (M, 3) l, w, h [m]
    covariance: np.ndarray = field(default_factory=lambda: _z(4, 4))           # (M, 4, 4)
    vehicle_track_ids: list = field(default_factory=list)   # M arrays of uint64 (provenance)
    roadside_track_ids: list = field(default_factory=list)  # M arrays of uint64 (provenance)

    PER_TRACK = ('id', 'source', 'type', 'sub_type', 'tag', 'agent_index', 'position', 'heading',
                 'velocity', 'size', 'covariance')

    def __len__(self) -> int:
        return int(self.id.shape[0])

    @classmethod
    def empty(cls, n: int, stamp_ns: int = 0, frame_id: str = 'map') -> 'TrackArrays':
        """n tracks with zero fields (fill them in place)."""
        return cls(stamp_ns=stamp_ns, frame_id=frame_id,
                   id=np.zeros(n, np.uint64), source=np.zeros(n, np.uint8),
                   type=np.zeros(n, np.uint8), sub_type=np.zeros(n, np.uint8),
                   tag=np.zeros(n, np.uint8), agent_index=np.zeros(n, np.uint8),
                   position=np.zeros((n, 3)), heading=np.zeros(n), velocity=np.zeros((n, 3)),
                   size=np.zeros((n, 3)), covariance=np.zeros((n, 4, 4)),
                   vehicle_track_ids=[np.zeros(0, np.uint64) for _ in range(n)],
                   roadside_track_ids=[np.zeros(0, np.uint64) for _ in range(n)])

    def take(self, index) -> 'TrackArrays':
        """Tracks selected by an index array or boolean mask."""
        index = np.arange(len(self))[index]
        out = {name: getattr(self, name)[index] for name in self.PER_TRACK}
        return TrackArrays(stamp_ns=self.stamp_ns, frame_id=self.frame_id,
                           vehicle_track_ids=[self.vehicle_track_ids[i] for i in index],
                           roadside_track_ids=[self.roadside_track_ids[i] for i in index], **out)

    def equals(self, other: 'TrackArrays') -> bool:
        """Exact equality of every field (NaN == NaN)."""
        if (self.stamp_ns, self.frame_id, len(self)) != (other.stamp_ns, other.frame_id, len(other)):
            return False
        for name in self.PER_TRACK:
            if not np.array_equal(getattr(self, name), getattr(other, name), equal_nan=True):
                return False
        return all(np.array_equal(a, b) for a, b in zip(self.vehicle_track_ids,
                                                          other.vehicle_track_ids)) and \
            all(np.array_equal(a, b) for a, b in zip(self.roadside_track_ids,
                                                      other.roadside_track_ids))


@dataclass
class PredictionArrays:
    """Forecasts of N agents, K modes, T future points (the numpy form of PredictionArray)."""

    stamp_ns: int
    frame_id: str
    time_step_ns: int                 # spacing of the future points
    model: str
    track_id: np.ndarray              # (N,) uint64
    type: np.ndarray                  # (N,) uint8
    sub_type: np.ndarray              # (N,) uint8
    probability: np.ndarray           # (N, K) float32, rows sum to 1
    positions: np.ndarray             # (N, K, T, 2) float64 world frame [m]
    scales: np.ndarray | None = None  # (N, K, T, 2) Laplace scale [m], or None

    def __len__(self) -> int:
        return int(self.track_id.shape[0])


def struct_fields(obj) -> list[str]:
    return [f.name for f in fields(obj)]
