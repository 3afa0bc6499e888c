"""The numpy form of the copad_msgs arrays (ROS-free, so cores and offline tools can use it)."""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

#: Track.NO_TRACK: "no source track" in the provenance fields.
NO_TRACK = np.uint64(2**64 - 1)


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
    # Provenance: the source track ids that fed each track at this frame, NO_TRACK where none.
    vehicle_track_id: np.ndarray = field(default_factory=lambda: _z(dtype=np.uint64))   # (M,)
    roadside_track_id: np.ndarray = field(default_factory=lambda: _z(dtype=np.uint64))  # (M,)

    PER_TRACK = ('id', 'source', 'type', 'sub_type', 'tag', 'agent_index', 'position', 'heading',
                 'velocity', 'size', 'covariance', 'vehicle_track_id', 'roadside_track_id')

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
                   vehicle_track_id=np.full(n, NO_TRACK, np.uint64),
                   roadside_track_id=np.full(n, NO_TRACK, np.uint64))

    def take(self, index) -> 'TrackArrays':
        """Tracks selected by an index array or boolean mask."""
        index = np.arange(len(self))[index]
        out = {name: getattr(self, name)[index] for name in self.PER_TRACK}
        return TrackArrays(stamp_ns=self.stamp_ns, frame_id=self.frame_id, **out)

    def equals(self, other: 'TrackArrays') -> bool:
        """Exact equality of every field (NaN == NaN)."""
        if (self.stamp_ns, self.frame_id, len(self)) != (other.stamp_ns, other.frame_id, len(other)):
            return False
        return all(np.array_equal(getattr(self, name), getattr(other, name),
                                  equal_nan=getattr(self, name).dtype.kind == 'f')
                   for name in self.PER_TRACK)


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
