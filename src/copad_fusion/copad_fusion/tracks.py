"""``TrackBatch``: one frame of tracks of one source as a struct of arrays (the online input).

The fields mirror copad_msgs/Track so that the node converts a TrackArray with a few numpy calls:
codes are the message's constants (``TYPE_*`` in the order of
:data:`copad_dataset.scene.OBJECT_TYPES`, ``SUB_TYPE_*`` in the order of ``SUB_TYPES``,
``TAG_*`` below). Also: string <-> code conversion and ``ViewTracks`` rows -> batches.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from copad_dataset.scene import ViewTracks

from copad_msgs_py import codes
# copad_msgs/Track SOURCE_* and TAG_* constants (defined once, in copad_msgs_py.codes).
from copad_msgs_py.codes import (SOURCE_FUSED, SOURCE_GROUND_TRUTH, SOURCE_ROADSIDE,  # noqa: F401
                                 SOURCE_UNKNOWN, SOURCE_VEHICLE, TAG_AGENT, TAG_AV, TAG_OTHERS,
                                 TAG_TARGET_AGENT)

TYPE_UNKNOWN, TYPE_VEHICLE, TYPE_BICYCLE, TYPE_PEDESTRIAN, TYPE_UNKNOWN_UNMOVABLE = range(5)


def _z(shape, dtype=np.float64):
    return np.zeros(shape, dtype=dtype)


@dataclass
class TrackBatch:
    """M tracks of one source at one stamp. Covariance all zeros = unknown (use config noise)."""

    ids: np.ndarray = field(default_factory=lambda: _z(0, np.uint64))           # (M,) uint64
    obj_type: np.ndarray = field(default_factory=lambda: _z(0, np.uint8))       # (M,) TYPE_*
    sub_type: np.ndarray = field(default_factory=lambda: _z(0, np.uint8))       # (M,) SUB_TYPE_*
    position: np.ndarray = field(default_factory=lambda: _z((0, 3)))            # (M, 3) [m]
    heading: np.ndarray = field(default_factory=lambda: _z(0))                  # (M,) [rad]
    velocity: np.ndarray = field(default_factory=lambda: _z((0, 2)))            # (M, 2) [m/s]
    size: np.ndarray = field(default_factory=lambda: _z((0, 3)))                # (M, 3) l, w, h [m]
    covariance: np.ndarray = field(default_factory=lambda: _z((0, 4, 4)))       # (M, 4, 4) [x y vx vy]
    tag: np.ndarray = field(default_factory=lambda: _z(0, np.uint8))            # (M,) TAG_*
    agent_index: np.ndarray = field(default_factory=lambda: _z(0, np.uint8))    # (M,) n of AGENT_n

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def take(self, index) -> 'TrackBatch':
        return TrackBatch(**{f.name: getattr(self, f.name)[index] for f in fields(self)})

    @staticmethod
    def concatenate(parts: list['TrackBatch']) -> 'TrackBatch':
        if not parts:
            return TrackBatch()
        return TrackBatch(**{f.name: np.concatenate([getattr(p, f.name) for p in parts])
                             for f in fields(TrackBatch)})

    @classmethod
    def build(cls, ids, position, *, obj_type=None, sub_type=None, heading=None, velocity=None,
              size=None, covariance=None, tag=None, agent_index=None) -> 'TrackBatch':
        """Convenience constructor with defaults (VEHICLE/CAR, zero heading and velocity,
        4.5 x 1.9 x 1.6 m box, unknown covariance, OTHERS). ``position`` may be (M, 2)."""
        ids = np.asarray(ids, dtype=np.uint64).reshape(-1)
        m = ids.shape[0]
        pos = np.asarray(position, dtype=np.float64).reshape(m, -1)
        if pos.shape[1] == 2:
            pos = np.concatenate([pos, np.zeros((m, 1))], axis=1)

        def arr(v, default, dtype, shape):
            if v is None:
                return np.broadcast_to(np.asarray(default, dtype=dtype), shape).copy()
            return np.broadcast_to(np.asarray(v, dtype=dtype), shape).copy()
        return cls(
            ids=ids,
            obj_type=arr(obj_type, TYPE_VEHICLE, np.uint8, (m,)),
            sub_type=arr(sub_type, 1, np.uint8, (m,)),
            position=pos,
            heading=arr(heading, 0.0, np.float64, (m,)),
            velocity=arr(velocity, 0.0, np.float64, (m, 2)),
            size=arr(size, (4.5, 1.9, 1.6), np.float64, (m, 3)),
            covariance=arr(covariance, 0.0, np.float64, (m, 4, 4)),
            tag=arr(tag, TAG_OTHERS, np.uint8, (m,)),
            agent_index=arr(agent_index, 0, np.uint8, (m,)),
        )


# --------------------------------------------------------------------------- string <-> code
# One mapping for the whole suite (copad_msgs_py.codes); the fusion is lenient: unknown strings
# become UNKNOWN / OTHERS rather than errors (the reader has already rejected bad files).
def encode_types(names) -> np.ndarray:
    return codes.type_codes(names, strict=False)


def encode_sub_types(names) -> np.ndarray:
    return codes.sub_type_codes(names, strict=False)


def encode_tags(tags) -> tuple[np.ndarray, np.ndarray]:
    return codes.tag_codes(tags, strict=False)


decode_types = codes.type_names
decode_sub_types = codes.sub_type_names
decode_tags = codes.tag_names


def numeric_ids(ids: np.ndarray) -> np.ndarray:
    """String track ids -> uint64: the integer itself when every id is a non-negative integer,
    else the rank of the id among the sorted unique ids (stable within one view of one scene)."""
    ids = np.asarray(ids)
    if ids.size and all(str(s).isdigit() for s in np.unique(ids)):
        return ids.astype(np.uint64)
    _, inv = np.unique(ids, return_inverse=True)
    return inv.astype(np.uint64).reshape(ids.shape)


def batches_from_view(view: ViewTracks, timestamps: np.ndarray) -> list[TrackBatch]:
    """One TrackBatch per grid timestamp (rows within 1 ms of it), ids via :func:`numeric_ids`."""
    ts = np.asarray(timestamps, dtype=np.float64)
    if len(view) == 0:
        return [TrackBatch() for _ in ts]
    ids = numeric_ids(view.track_id)
    otype, stype = encode_types(view.obj_type), encode_sub_types(view.sub_type)
    tag, aidx = encode_tags(view.tag)
    step = np.searchsorted(ts, view.timestamp - 1e-3)
    step = np.clip(step, 0, len(ts) - 1)
    on = np.abs(ts[step] - view.timestamp) < 1e-3
    order = np.argsort(np.where(on, step, len(ts)), kind='stable')
    bounds = np.searchsorted(np.where(on, step, len(ts))[order], np.arange(len(ts) + 1))
    out = []
    for k in range(len(ts)):
        sel = order[bounds[k]:bounds[k + 1]]
        out.append(TrackBatch(ids=ids[sel], obj_type=otype[sel], sub_type=stype[sel],
                              position=view.position[sel], heading=view.heading[sel],
                              velocity=view.velocity[sel], size=view.size[sel],
                              covariance=np.zeros((len(sel), 4, 4)), tag=tag[sel],
                              agent_index=aidx[sel]))
    return out
