"""Parameters of the fusion core, as nested dataclasses with defaults.

One :class:`FusionConfig` holds everything the association, the Kalman filter, the offline scene
fusion, the online core and the input validation read. It converts to and from

- a nested ``dict`` (:meth:`FusionConfig.from_dict` / :meth:`FusionConfig.to_dict`), and
- the flat dotted names of a ROS 2 parameters file (``gate.max_distance``, ...):
  :meth:`FusionConfig.from_ros_params` / :meth:`FusionConfig.to_ros_params`. The shipped file
  ``copad_fusion/config/fusion.yaml`` is ``copad_fusion: ros__parameters: {<dotted name>: value}``.

Unknown keys raise ``KeyError`` (a typo in a parameters file should not pass silently); ints are
accepted where floats are expected (ROS parameter files often write ``4`` for ``4.0``).

Units: metres, seconds, radians, m/s, m/s^2.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: Default parameters file shipped with the package.
DEFAULT_YAML = Path(__file__).with_name('config') / 'fusion.yaml'
#: Node name used as the top-level key of the ROS 2 parameters file.
NODE_NAME = 'copad_fusion'


@dataclass
class GateConfig:
    """Gates of the vehicle/roadside association (a pair outside any gate is infeasible)."""

    max_distance: float = 4.0          # [m] Euclidean centre distance
    max_mahalanobis: float = 3.5       # [-] Mahalanobis distance gate (cost.metric == 'mahalanobis')
    max_heading_diff: float = math.pi / 2   # [rad] |heading difference| mod pi, in [0, pi/2]
    #: Headings of objects slower than this are not compared (tracker headings of slow or
    #: standing objects are noise) [m/s]. Applies when velocities are known.
    heading_min_speed: float = 1.0


@dataclass
class CostConfig:
    """Association cost = distance + heading_weight * |dheading mod pi|."""

    #: 'mahalanobis' [-] on the summed 2x2 position covariances (configured noise where a track has
    #: none; the Euclidean gate still caps the radius), or 'euclidean' [m].
    metric: str = 'mahalanobis'
    heading_weight: float = 0.5        # [cost unit / rad]; 0 disables the heading term
    infeasible: float = 1.0e6          # cost written into infeasible cells before the assignment


@dataclass
class SourceNoise:
    """Measurement noise of one source when its tracks carry no covariance (all zeros)."""

    position_std: float = 0.3          # [m] per axis
    velocity_std: float = 0.5          # [m/s] per axis
    use_velocity: bool = True          # fuse the source's velocity (else position only)


def _vehicle_noise() -> SourceNoise:
    return SourceNoise(position_std=0.3, velocity_std=0.5, use_velocity=True)


def _roadside_noise() -> SourceNoise:
    return SourceNoise(position_std=0.6, velocity_std=1.5, use_velocity=True)


@dataclass
class NoiseConfig:
    """Measurement noise per source and the constant-velocity process noise."""

    vehicle: SourceNoise = field(default_factory=_vehicle_noise)
    roadside: SourceNoise = field(default_factory=_roadside_noise)
    #: White-noise acceleration of the CV model (piecewise-constant, Bar-Shalom 6.3.3) [m/s^2].
    process_accel_std: float = 4.0
    #: Initial velocity std when a track starts from a position-only measurement [m/s].
    initial_velocity_std: float = 5.0


@dataclass
class OfflineConfig:
    """Scene fusion of the paper (:mod:`copad_fusion.offline`)."""

    history_steps: int = 50            # grid steps fused (the future is never fused)
    #: 'scene': match on the scene's first and last history timestamps (the paper), a pair seen
    #: together at neither falling back to its first/last common step; 'scene_strict': without
    #: that fall-back; 'overlap': always the first and last step the two tracks have in common.
    anchor_mode: str = 'scene'
    include_future: bool = True        # copy the vehicle-side future rows into the fused view
    #: Second matching rounds that absorb a source tracker's id switch (see offline._groups).
    stitch: bool = True
    roadside_id_prefix: str = 'inf-'   # id prefix of roadside-only tracks
    #: Rauch-Tung-Striebel smoothing of the fused pairs over the history (the filter alone lags
    #: at steps only one view saw; the last history step is the same either way).
    smooth: bool = True
    #: Tracks that only one view saw go through the same filter (and smoother, with ``smooth``)
    #: with that view's measurements alone, instead of being copied raw. Off by default (what the
    #: shipped checkpoints trained on); for a vehicle-only baseline filtered as the fused tracks.
    filter_unmatched: bool = False


@dataclass
class OnlineConfig:
    """Streaming fusion (:mod:`copad_fusion.online`)."""

    max_roadside_age: float = 0.5      # [s] roadside states older than this are not used
    #: Hysteresis: an existing binding is kept while its cost stays within this factor of the
    #: gates (distance and Mahalanobis); new pairs must pass the plain gates.
    keep_gate_factor: float = 1.5
    #: A fused track none of whose source tracks is in the frame is kept (not output) this long,
    #: so it gets its id back when a source track returns (blinking objects) [s].
    max_coast: float = 2.0
    #: A vehicle track whose roadside partner (bound in a pair) is missing from the roadside
    #: frame is not paired with another roadside track for this long after it was last bound, so
    #: that one roadside miss does not pair it with a neighbour the vehicle does not see (e.g.
    #: pedestrians of a group 0.7 m apart); 0 disables [s].
    partner_hold: float = 0.5
    vehicle_silent_after: float = 0.5  # [s] no vehicle frame for this long -> vehicle_silent
    roadside_silent_after: float = 1.0  # [s] no usable roadside frame -> roadside_silent
    backward_tolerance: float = 1.0e-3  # [s] a stamp this much older than the last one resets
    min_speed_for_unflip: float = 1.0  # [m/s] roadside heading flipped to agree with velocity
    validate_inputs: bool = True       # run copad_fusion.validation on every input frame
    #: True: each pair runs a CV Kalman filter across frames (predict, then the vehicle and the
    #: roadside update). False: per-frame track-to-track fusion, one Kalman update of the vehicle
    #: estimate with the propagated roadside estimate (the vehicle track is already filtered by
    #: its own tracker). See README ("Online fused state") for the measured difference.
    temporal_filter: bool = False


@dataclass
class ClassLimits:
    """Plausibility limits of one object class (validation of untrusted input)."""

    max_speed: float = 70.0            # [m/s]
    max_accel: float = 20.0            # [m/s^2]
    max_length: float = 30.0           # [m]
    max_width: float = 6.0             # [m]
    max_height: float = 6.0            # [m]
    default_length: float = 4.5        # [m] used to repair a bad box
    default_width: float = 1.9         # [m]
    default_height: float = 1.6        # [m]


def _lim(speed, accel, length, width, height, dl, dw, dh) -> ClassLimits:
    return ClassLimits(speed, accel, length, width, height, dl, dw, dh)


@dataclass
class PlausibilityConfig:
    """Per-class limits (keys = lower-case OBJECT_TYPES) and the untrusted-source checks."""

    unknown: ClassLimits = field(default_factory=lambda: _lim(70., 20., 30., 6., 6., 4.5, 1.9, 1.6))
    vehicle: ClassLimits = field(default_factory=lambda: _lim(70., 15., 30., 6., 6., 4.5, 1.9, 1.6))
    bicycle: ClassLimits = field(default_factory=lambda: _lim(20., 8., 4., 2.5, 3., 1.8, 0.7, 1.6))
    pedestrian: ClassLimits = field(default_factory=lambda: _lim(8., 6., 2.5, 2.5, 2.5, 0.6, 0.6, 1.7))
    unknown_unmovable: ClassLimits = field(
        default_factory=lambda: _lim(5., 10., 30., 10., 10., 0.5, 0.5, 1.0))
    #: Allowed jump between consecutive frames beyond max_speed * dt [m] (teleport check).
    teleport_margin: float = 3.0
    #: Allowed velocity change between consecutive frames beyond max_accel * dt [m/s]
    #: (tracker velocities are noisy; without it, noise alone looks like 10-20 m/s^2 at 10 Hz).
    velocity_margin: float = 3.0
    #: Consecutive frames further apart than this are not compared [s].
    max_compare_dt: float = 1.0
    map_margin: float = 50.0           # [m] added around the lane-map bounding box
    check_roadside: bool = True        # speed/accel/teleport/map checks on roadside input
    check_vehicle: bool = False        # same checks on vehicle input (trusted by default)

    def limits(self, type_name: str) -> ClassLimits:
        return getattr(self, type_name.lower())


@dataclass
class CapsConfig:
    """Hard caps protecting the real-time path."""

    max_tracks_per_frame: int = 512    # tracks beyond this are dropped (truncated), reported
    max_fused_tracks: int = 1024       # output cap of the online core
    #: Coasting tracks kept by the online core (the most recently seen first); bounds its state
    #: under id churn with frozen or repeated stamps (where max_coast never expires).
    max_coasting_tracks: int = 1024
    #: |x|, |y|, |z| beyond this are not a position on Earth's surface in any projected frame [m]:
    #: dropped (``position_out_of_range``). Finite huge values (1e39) never reach the filter.
    max_abs_position: float = 1.0e8
    #: Speeds beyond this [m/s] are not measurements: the velocity is treated as unknown
    #: (``velocity_out_of_range``, repaired like a NaN velocity).
    max_abs_velocity: float = 300.0
    #: Covariance diagonal entries beyond this [m^2 or m^2/s^2] make the covariance unknown
    #: (``bad_covariance``); so do non-finite, asymmetric or non-PSD matrices.
    max_variance: float = 1.0e6
    #: TrackArray messages claiming more tracks than this are dropped before anything is
    #: allocated (``too_many_tracks``).
    max_message_tracks: int = 65536
    #: LaneMap caps, checked on the serialized bytes before anything is allocated
    #: (``bad_map``): lanes, points per lane, points in all, bytes of one string.
    max_map_lanes: int = 100000
    max_lane_points: int = 10000
    max_map_points: int = 2000000
    max_string_length: int = 256


@dataclass
class FusionConfig:
    gate: GateConfig = field(default_factory=GateConfig)
    cost: CostConfig = field(default_factory=CostConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    offline: OfflineConfig = field(default_factory=OfflineConfig)
    online: OnlineConfig = field(default_factory=OnlineConfig)
    plausibility: PlausibilityConfig = field(default_factory=PlausibilityConfig)
    caps: CapsConfig = field(default_factory=CapsConfig)

    # ----------------------------------------------------------------- nested dict
    @classmethod
    def from_dict(cls, data: dict | None) -> 'FusionConfig':
        """Defaults overridden by a (partial) nested dict; unknown keys raise KeyError."""
        cfg = _build(cls, data or {}, prefix='')
        cfg.validate()
        return cfg

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    # ----------------------------------------------------------------- ROS 2 params
    @classmethod
    def from_ros_params(cls, flat: dict[str, Any]) -> 'FusionConfig':
        """From flat dotted names (``{'gate.max_distance': 4.0, ...}``), as rclpy lists them.

        A leading ``<node name>.`` or ``ros__parameters.`` is tolerated; names the node declares
        for itself (``use_sim_time``, ``qos_overrides...``) must be filtered by the caller.
        """
        nested: dict = {}
        for key, value in flat.items():
            parts = key.split('.')
            while parts and parts[0] in (NODE_NAME, 'ros__parameters'):
                parts = parts[1:]
            node = nested
            for p in parts[:-1]:
                node = node.setdefault(p, {})
            node[parts[-1]] = value
        return cls.from_dict(nested)

    def to_ros_params(self) -> dict[str, Any]:
        """Flat dotted names -> values (scalars only)."""
        out: dict[str, Any] = {}

        def walk(prefix, d):
            for k, v in d.items():
                if isinstance(v, dict):
                    walk(prefix + k + '.', v)
                else:
                    out[prefix + k] = v
        walk('', self.to_dict())
        return out

    # ----------------------------------------------------------------- YAML
    @classmethod
    def from_yaml(cls, path: str | Path = DEFAULT_YAML) -> 'FusionConfig':
        """From a ROS 2 parameters file (``copad_fusion: ros__parameters: {...}``) or a plain
        nested YAML mapping."""
        import yaml
        with open(path, encoding='utf-8') as f:
            data = yaml.safe_load(f) or {}
        if NODE_NAME in data:
            data = data[NODE_NAME]
        if 'ros__parameters' in data:
            return cls.from_ros_params(data['ros__parameters'])
        return cls.from_dict(data)

    def to_yaml(self) -> str:
        """The ROS 2 parameters file text for this configuration."""
        import yaml
        body = yaml.safe_dump({NODE_NAME: {'ros__parameters': self.to_ros_params()}},
                              sort_keys=False, default_flow_style=False)
        return ('# copad_fusion parameters (ROS 2 params file). Generated from '
                'copad_fusion.config.FusionConfig defaults;\n# see src/copad_fusion/README.md '
                'for the meaning of each name.\n'
                '# QoS of a topic, for peers that publish with other QoS (README "Connecting a '
                'stack with\n# other QoS"; resolved topic names), e.g. a best-effort tracker '
                'and a volatile map:\n'
                '#     qos_overrides:\n'
                '#       /v2x/vehicle/tracks: {subscription: {reliability: best_effort}}\n'
                '#       /v2x/map: {subscription: {durability: volatile}}\n'
                '# Autoware\'s tracker as an input (README "Beside Autoware"; node parameters, off '
                'by default):\n'
                '#     vehicle_input_type: copad    # copad (copad_msgs/TrackArray) | autoware '
                '(autoware_perception_msgs/TrackedObjects)\n'
                '#     roadside_input_type: copad   # the same for v2x/infrastructure/tracks\n'
                '#     autoware_min_existence_probability: 0.0   # TrackedObjects below it are '
                'dropped, in [0, 1]\n' + body)

    def validate(self) -> None:
        """Raise :class:`ConfigError` (a ValueError naming the parameter and its range) on values
        that cannot work: every number must be finite and inside :data:`RANGES`."""
        for name, value in self.to_ros_params().items():
            check_range(name, value)
        for t in ('unknown', 'vehicle', 'bicycle', 'pedestrian', 'unknown_unmovable'):
            lim = self.plausibility.limits(t)
            for dim in ('length', 'width', 'height'):
                if getattr(lim, 'default_' + dim) > getattr(lim, 'max_' + dim):
                    raise ConfigError(f'plausibility.{t}.default_{dim}', getattr(lim, 'default_' + dim),
                                      f'must be <= plausibility.{t}.max_{dim} '
                                      f'({getattr(lim, "max_" + dim)})')
        if self.cost.metric not in ('euclidean', 'mahalanobis'):
            raise ValueError(f"cost.metric must be 'euclidean' or 'mahalanobis', got {self.cost.metric!r}")
        if self.offline.anchor_mode not in ('scene', 'scene_strict', 'overlap'):
            raise ValueError("offline.anchor_mode must be 'scene', 'scene_strict' or 'overlap', "
                             f'got {self.offline.anchor_mode!r}')
        if self.gate.max_distance <= 0 or self.gate.max_mahalanobis <= 0:
            raise ValueError('gates must be positive')
        if self.online.keep_gate_factor < 1.0:
            raise ValueError('online.keep_gate_factor must be >= 1 (hysteresis loosens the gate)')
        if self.caps.max_tracks_per_frame < 1:
            raise ValueError('caps.max_tracks_per_frame must be >= 1')
        for src in (self.noise.vehicle, self.noise.roadside):
            if src.position_std <= 0 or src.velocity_std <= 0:
                raise ValueError('noise standard deviations must be positive')


class ConfigError(ValueError):
    """A parameter value that cannot work; ``str()`` is one line naming it and its range."""

    def __init__(self, name: str, value, reason: str):
        self.name, self.value, self.reason = name, value, reason
        super().__init__(f'parameter {name} = {value!r} refused: {reason}')


# Allowed values of every numeric parameter: (low, high, low_open, unit). Finite always.
_POS = (0.0, 1000.0, True, '')
_CLASS = {'max_speed': (0.0, 1000.0, True, 'm/s'), 'max_accel': (0.0, 1000.0, True, 'm/s^2'),
          **{f'{k}_{d}': (0.0, 1000.0, True, 'm') for k in ('max', 'default')
             for d in ('length', 'width', 'height')}}
RANGES: dict[str, tuple] = {
    'gate.max_distance': (0.0, 1000.0, True, 'm'),
    'gate.max_mahalanobis': (0.0, 1000.0, True, ''),
    'gate.max_heading_diff': (0.0, math.pi / 2, False, 'rad'),
    'gate.heading_min_speed': (0.0, 100.0, False, 'm/s'),
    'cost.heading_weight': (0.0, 1000.0, False, '/rad'),
    'cost.infeasible': (1.0, 1.0e15, False, ''),
    **{f'noise.{s}.{k}': (0.0, 100.0, True, u) for s in ('vehicle', 'roadside')
       for k, u in (('position_std', 'm'), ('velocity_std', 'm/s'))},
    'noise.process_accel_std': (0.0, 100.0, True, 'm/s^2'),
    'noise.initial_velocity_std': (0.0, 1000.0, True, 'm/s'),
    'offline.history_steps': (1, 100000, False, 'steps'),
    'online.max_roadside_age': (0.0, 60.0, False, 's'),
    'online.keep_gate_factor': (1.0, 100.0, False, ''),
    'online.max_coast': (0.0, 600.0, False, 's'),
    'online.partner_hold': (0.0, 600.0, False, 's'),
    'online.vehicle_silent_after': (0.0, 3600.0, True, 's'),
    'online.roadside_silent_after': (0.0, 3600.0, True, 's'),
    'online.backward_tolerance': (0.0, 3600.0, False, 's'),
    'online.min_speed_for_unflip': (0.0, 100.0, False, 'm/s'),
    **{f'plausibility.{c}.{k}': v for c in ('unknown', 'vehicle', 'bicycle', 'pedestrian',
                                            'unknown_unmovable') for k, v in _CLASS.items()},
    'plausibility.teleport_margin': (0.0, 1.0e4, False, 'm'),
    'plausibility.velocity_margin': (0.0, 1.0e4, False, 'm/s'),
    'plausibility.max_compare_dt': (0.0, 3600.0, False, 's'),
    'plausibility.map_margin': (0.0, 1.0e5, False, 'm'),
    'caps.max_tracks_per_frame': (1, 100000, False, 'tracks'),
    'caps.max_fused_tracks': (1, 100000, False, 'tracks'),
    'caps.max_coasting_tracks': (0, 100000, False, 'tracks'),
    'caps.max_abs_position': (1.0, 1.0e12, False, 'm'),
    'caps.max_abs_velocity': (1.0, 1.0e5, False, 'm/s'),
    'caps.max_variance': (1.0, 1.0e12, False, ''),
    'caps.max_message_tracks': (1, 10**7, False, 'tracks'),
    'caps.max_map_lanes': (1, 10**7, False, 'lanes'),
    'caps.max_lane_points': (2, 10**7, False, 'points'),
    'caps.max_map_points': (2, 10**8, False, 'points'),
    'caps.max_string_length': (1, 10**6, False, 'bytes'),
}
#: String parameters that must not be empty (with their maximum length).
NONEMPTY = {'offline.roadside_id_prefix': 32, 'cost.metric': 32, 'offline.anchor_mode': 32}


def range_text(name: str) -> str:
    lo, hi, lo_open, unit = RANGES[name]
    return f'{"(" if lo_open else "["}{lo:g}, {hi:g}]{" " + unit if unit else ""}'


def check_range(name: str, value, ranges: dict | None = None) -> None:
    """Raise :class:`ConfigError` unless ``value`` is a finite number inside ``ranges[name]``
    (default :data:`RANGES`), or a non-empty string for :data:`NONEMPTY` names. Booleans and
    names without a range pass."""
    ranges = RANGES if ranges is None else ranges
    if isinstance(value, bool):
        return
    if isinstance(value, str):
        if name in NONEMPTY and not (0 < len(value) <= NONEMPTY[name]):
            raise ConfigError(name, value, f'must be a non-empty string of at most '
                                           f'{NONEMPTY[name]} characters')
        return
    if name not in ranges:
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(name, value, 'must be finite')
        return
    lo, hi, lo_open, unit = ranges[name]
    text = f'{"(" if lo_open else "["}{lo:g}, {hi:g}]{" " + unit if unit else ""}'
    if not isinstance(value, (int, float)) or not math.isfinite(value) or \
            not ((lo < value) if lo_open else (lo <= value)) or value > hi:
        raise ConfigError(name, value, f'must be a finite number in {text}')


def _build(cls, data: dict, prefix: str):
    if not isinstance(data, dict):
        raise TypeError(f'{prefix or "config"}: expected a mapping, got {type(data).__name__}')
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(known)
    if unknown:
        raise KeyError(f'unknown parameter(s): {", ".join(prefix + k for k in sorted(unknown))}')
    obj = cls()
    for name, value in data.items():
        current = getattr(obj, name)
        if dataclasses.is_dataclass(current):
            setattr(obj, name, _build(type(current), value, prefix + name + '.'))
        else:
            setattr(obj, name, _coerce(current, value, prefix + name))
    return obj


def _coerce(default, value, name):
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise TypeError(f'{name}: expected a bool, got {value!r}')
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise TypeError(f'{name}: expected an int, got {value!r}')
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError(f'{name}: expected a number, got {value!r}')
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise TypeError(f'{name}: expected a string, got {value!r}')
        return value
    return value
