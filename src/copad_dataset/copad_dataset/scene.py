"""In-memory form of a V2X-Seq-TFD scene: plain numpy arrays, no ROS, no pandas.

One :class:`ViewTracks` holds the rows of one trajectory CSV (one view of one scene) as a struct of
arrays, sorted by (timestamp, id). :meth:`ViewTracks.to_grid` turns it into the per-agent form the
fusion and the model work on, :class:`AgentGrid` (N agents x T steps, with a validity mask).

Positions are float64 in the dataset's projected frame (values around 4e5 / 4.7e6 m). Subtract
:attr:`Scene.origin` before any float32 work.

Conventions (the same everywhere in the project):
- ``heading`` is radians, counter-clockwise from +x (the dataset's ``theta``).
- ``size`` is (length, width, height) in metres; position is the box centre.
- Track ids are strings, as in the CSV; they are unique only within one view of one scene.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

#: Sampling period of the dataset [s]; every timestamp lies on this grid.
STEP_S = 0.1
#: History and future length in steps (5 s each at 10 Hz).
HISTORY_STEPS = 50
FUTURE_STEPS = 50

#: The dataset's ``type`` strings, in the order of copad_msgs/Track TYPE_* constants.
OBJECT_TYPES = ('UNKNOWN', 'VEHICLE', 'BICYCLE', 'PEDESTRIAN', 'UNKNOWN_UNMOVABLE')
#: The dataset's ``sub_type`` strings, in the order of copad_msgs/Track SUB_TYPE_* constants.
SUB_TYPES = ('UNKNOWN', 'CAR', 'VAN', 'TRUCK', 'BUS', 'PEDESTRIAN', 'CYCLIST', 'TRICYCLIST',
             'MOTORCYCLIST', 'BARROWLIST', 'TRAFFICCONE')
#: Fixed tags; ``AGENT_<n>`` is also valid.
FIXED_TAGS = ('OTHERS', 'AV', 'TARGET_AGENT')


def _empty(shape_tail=(), dtype=np.float64):
    return np.zeros((0, *shape_tail), dtype=dtype)


#: ViewTracks fields that single views may leave as empty arrays (meaning '' on every row).
_OPTIONAL_COLUMNS = ('vic_tag', 'from_side', 'car_side_id', 'road_side_id')


@dataclass
class ViewTracks:
    """Rows of one view of one scene (struct of arrays, R rows, sorted by (timestamp, id)).

    Cooperative-view columns (``from_side``, ``car_side_id``, ``road_side_id``, ``vic_tag``) are
    empty strings for single views. ``from_side`` also labels provenance of fused rows written by
    this project ('veh', 'inf' or 'fused').
    """

    timestamp: np.ndarray = field(default_factory=_empty)                      # (R,) float64 [s]
    track_id: np.ndarray = field(default_factory=lambda: _empty(dtype='<U32'))  # (R,) str
    obj_type: np.ndarray = field(default_factory=lambda: _empty(dtype='<U24'))  # (R,) str, OBJECT_TYPES
    sub_type: np.ndarray = field(default_factory=lambda: _empty(dtype='<U24'))  # (R,) str, SUB_TYPES
    tag: np.ndarray = field(default_factory=lambda: _empty(dtype='<U24'))       # (R,) str
    position: np.ndarray = field(default_factory=lambda: _empty((3,)))         # (R, 3) x, y, z [m]
    size: np.ndarray = field(default_factory=lambda: _empty((3,)))             # (R, 3) l, w, h [m]
    heading: np.ndarray = field(default_factory=_empty)                        # (R,) [rad]
    velocity: np.ndarray = field(default_factory=lambda: _empty((2,)))         # (R, 2) v_x, v_y [m/s]
    vic_tag: np.ndarray = field(default_factory=lambda: _empty(dtype='<U24'))   # (R,) str or ''
    from_side: np.ndarray = field(default_factory=lambda: _empty(dtype='<U8'))  # (R,) str or ''
    car_side_id: np.ndarray = field(default_factory=lambda: _empty(dtype='<U32'))   # (R,) str or ''
    road_side_id: np.ndarray = field(default_factory=lambda: _empty(dtype='<U32'))  # (R,) str or ''

    def __len__(self) -> int:
        return int(self.timestamp.shape[0])

    def column(self, name: str) -> np.ndarray:
        """Field ``name`` with one entry per row: an optional cooperative column left empty
        (the default for single views) comes back as R empty strings."""
        arr = getattr(self, name)
        if name in _OPTIONAL_COLUMNS and len(arr) == 0 and len(self):
            return np.full(len(self), '', dtype=arr.dtype)
        return arr

    def take(self, index) -> 'ViewTracks':
        """Rows selected by an index array or boolean mask (a new ViewTracks)."""
        return ViewTracks(**{f.name: self.column(f.name)[index] for f in fields(self)})

    def sorted(self) -> 'ViewTracks':
        """Rows sorted by (timestamp, id); the reader returns sorted views."""
        order = np.lexsort((self.track_id, self.timestamp))
        return self.take(order)

    @staticmethod
    def concatenate(parts: list['ViewTracks']) -> 'ViewTracks':
        if not parts:
            return ViewTracks()
        return ViewTracks(**{f.name: np.concatenate([p.column(f.name) for p in parts])
                             for f in fields(ViewTracks)})

    def to_grid(self, timestamps: np.ndarray) -> 'AgentGrid':
        """Per-agent arrays on the given time grid (rows off the grid by > 1 ms are ignored)."""
        timestamps = np.asarray(timestamps, dtype=np.float64)
        ids, inverse = np.unique(self.track_id, return_inverse=True)
        n, t = len(ids), len(timestamps)
        step = np.rint((self.timestamp - timestamps[0]) / STEP_S).astype(np.int64) if t else \
            np.zeros(0, np.int64)
        on_grid = (step >= 0) & (step < t)
        on_grid[on_grid] &= np.abs(timestamps[step[on_grid]] - self.timestamp[on_grid]) < 1e-3
        a, s = inverse[on_grid], step[on_grid]
        grid = AgentGrid(
            timestamps=timestamps,
            track_id=ids,
            obj_type=np.full(n, 'UNKNOWN', dtype='<U24'),
            sub_type=np.full(n, 'UNKNOWN', dtype='<U24'),
            tag=np.full(n, 'OTHERS', dtype='<U24'),
            position=np.zeros((n, t, 3)),
            size=np.zeros((n, t, 3)),
            heading=np.zeros((n, t)),
            velocity=np.zeros((n, t, 2)),
            valid=np.zeros((n, t), dtype=bool),
        )
        grid.position[a, s] = self.position[on_grid]
        grid.size[a, s] = self.size[on_grid]
        grid.heading[a, s] = self.heading[on_grid]
        grid.velocity[a, s] = self.velocity[on_grid]
        grid.valid[a, s] = True
        # Per-agent labels from the agent's last row (type and tag do not change within a scene).
        grid.obj_type[inverse] = self.obj_type
        grid.sub_type[inverse] = self.sub_type
        grid.tag[inverse] = self.tag
        return grid


@dataclass
class AgentGrid:
    """N agents on a T-step time grid. Entries where ``valid`` is False are zeros."""

    timestamps: np.ndarray  # (T,) float64 [s]
    track_id: np.ndarray    # (N,) str
    obj_type: np.ndarray    # (N,) str
    sub_type: np.ndarray    # (N,) str
    tag: np.ndarray         # (N,) str
    position: np.ndarray    # (N, T, 3) float64 [m]
    size: np.ndarray        # (N, T, 3) [m]
    heading: np.ndarray     # (N, T) [rad]
    velocity: np.ndarray    # (N, T, 2) [m/s]
    valid: np.ndarray       # (N, T) bool

    @property
    def num_agents(self) -> int:
        return int(self.track_id.shape[0])


@dataclass
class LaneSegmentData:
    """One ``LANE`` entry of ``hdmap<N>.json``."""

    lane_id: str
    centerline: np.ndarray           # (P, 2) float64 [m]
    is_intersection: bool = False
    turn_direction: str = 'NONE'     # NONE / LEFT / RIGHT / UTURN
    has_traffic_control: bool = False
    lane_type: str = 'CITY_DRIVING'
    l_neighbor_id: str | None = None
    r_neighbor_id: str | None = None
    predecessors: list[str] = field(default_factory=list)
    successors: list[str] = field(default_factory=list)


@dataclass
class HDMap:
    """Lanes (and raw stop lines / crosswalks) of one intersection map file."""

    map_id: str                                   # e.g. 'hdmap4'
    lanes: dict[str, LaneSegmentData] = field(default_factory=dict)
    stoplines: dict = field(default_factory=dict)  # raw JSON of STOPLINE
    crosswalks: dict = field(default_factory=dict)  # raw JSON of CROSSWALK


@dataclass
class TrafficLights:
    """Rows of one traffic-light CSV (struct of arrays, R rows, sorted by timestamp)."""

    timestamp: np.ndarray = field(default_factory=_empty)                      # (R,) [s]
    position: np.ndarray = field(default_factory=lambda: _empty((2,)))         # (R, 2) [m]
    direction: np.ndarray = field(default_factory=_empty)                      # (R,) as in the CSV
    lane_id: np.ndarray = field(default_factory=lambda: _empty(dtype='<U32'))   # (R,) str
    color: np.ndarray = field(default_factory=lambda: _empty((3,), '<U12'))     # (R, 3) str
    remain: np.ndarray = field(default_factory=lambda: _empty((3,)))           # (R, 3) [s]

    def __len__(self) -> int:
        return int(self.timestamp.shape[0])


@dataclass
class Scene:
    """One scene: the views that exist for it, its map and lights, and (synthesized) ground truth."""

    scene_id: str
    split: str
    city: str = 'PEK'
    intersect_id: str = ''
    vehicle: ViewTracks | None = None          # cooperative-vehicle-infrastructure/vehicle-trajectories
    infrastructure: ViewTracks | None = None   # .../infrastructure-trajectories
    cooperative: ViewTracks | None = None      # .../cooperative-trajectories (the dataset's fusion)
    traffic_lights: TrafficLights | None = None
    hd_map: HDMap | None = None
    #: Noise-free truth (synthesized scenes only): ``track_id`` is the true agent id,
    #: ``car_side_id`` / ``road_side_id`` the id the agent had in each view at that row ('' = unseen).
    ground_truth: ViewTracks | None = None
    #: Local origin [m] (x, y) to subtract before float32 work (the AV position at the last
    #: history step when available).
    origin: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def timestamps(self) -> np.ndarray:
        """The scene's 10 Hz grid, from its earliest to its latest row over all views (the
        floats k/10 when the rows lie on the absolute 0.1 s grid, as the reader returns them)."""
        stamps = [v.timestamp for v in (self.vehicle, self.infrastructure, self.cooperative,
                                          self.ground_truth) if v is not None and len(v)]
        if not stamps:
            return np.zeros(0)
        all_t = np.concatenate(stamps)
        t0, t1 = all_t.min(), all_t.max()
        n = int(round((t1 - t0) / STEP_S)) + 1
        k0 = np.rint(t0 / STEP_S)
        if abs(t0 - k0 / 10.0) < 1e-6:
            # On the grid: the floats k/10, exactly what the text 'k/10' parses to (t0 + 0.1 * i
            # drifts to e.g. 1626000015.1999998).
            return (k0 + np.arange(n)) / 10.0
        return t0 + STEP_S * np.arange(n)
