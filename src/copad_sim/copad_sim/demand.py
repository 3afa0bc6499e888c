"""Seeded traffic demand: a SUMO route file with a class mix of vehicles, cyclists and pedestrians.

Every arm of a junction emits three independent Poisson streams (motor vehicles, bicycles,
pedestrians) at rates scaled by the arm's ``weight``. Each stream draws from its own generator
seeded by (seed, arm, stream), one departure after another, so the demand of a shorter horizon is
exactly a prefix of the demand of a longer one: a run can be cut short without changing what
happened in it. SUMO routes the trips itself (``<trip from= to=>``), persons walk over sidewalks
and crossings.

Motor vehicles pick their class from :data:`VEHICLE_MIX`; the destination of every vehicle or
bicycle trip is another arm, drawn in proportion to the arm's weight times a turning weight
(:data:`TURN_WEIGHTS`: straight 3, left 1, right 1, as at real urban junctions). Pedestrians start
and end within 80 m of the junction (so that they take part in the scenes instead of walking along
the far ends of the arms).

The realistic profile (:data:`REALISTIC_DEMAND`) adds, each from its own draws so that the prefix
property holds:

- platoons: every stream's rate swings by +-``platoon_amplitude`` with a period of 50-130 s
  (thinning of a Poisson stream at the peak rate), as behind an upstream signal, and the whole run
  gets one demand factor drawn from ``run_factor`` (light to queued traffic);
- heterogeneous drivers: per run, :data:`N_VARIANTS` vTypes per class with their own speed factor
  (mean and spread), sigma, tau, accel, decel, minGap, impatience and lane-change eagerness, some
  with the IDM car-following model (smooth approach and start) instead of Krauss; one variant per
  motor class is a slow vehicle (speed factor about 0.5);
- kerb stops: a share of cars, vans and buses stop for a while on the rightmost driving lane
  before or after the junction (drop-offs, deliveries, bus stops): they brake, stand, start
  again, and traffic behind them queues or changes lanes;
- more pedestrians, with a spread of walking speeds.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from .junctions import ARM_LENGTH_M, JunctionSpec


@dataclass(frozen=True)
class AgentType:
    """A SUMO vType: class, box size [m] and driving parameters."""

    type_id: str
    vclass: str
    length: float
    width: float
    height: float
    accel: float         # [m/s^2]
    decel: float         # comfortable deceleration [m/s^2]
    max_speed: float     # [m/s]
    speed_dev: float     # spread of the per-agent speed factor (fraction of the limit)


#: Agent types. 'van' uses SUMO's 'delivery' vClass; sizes are typical of Chinese city traffic.
AGENT_TYPES: dict[str, AgentType] = {
    'car': AgentType('car', 'passenger', 4.6, 1.85, 1.5, 2.6, 4.5, 16.7, 0.1),
    'van': AgentType('van', 'delivery', 5.4, 2.0, 2.3, 2.0, 4.0, 15.3, 0.1),
    'truck': AgentType('truck', 'truck', 9.5, 2.5, 3.4, 1.3, 4.0, 13.9, 0.05),
    'bus': AgentType('bus', 'bus', 12.0, 2.55, 3.2, 1.2, 4.0, 13.9, 0.05),
    'bicycle': AgentType('bicycle', 'bicycle', 1.8, 0.65, 1.7, 1.2, 3.0, 5.5, 0.15),
    'pedestrian': AgentType('pedestrian', 'pedestrian', 0.5, 0.6, 1.75, 1.5, 2.0, 1.4, 0.15),
}

#: Class mix of the motor-vehicle stream (probabilities).
VEHICLE_MIX: dict[str, float] = {'car': 0.76, 'van': 0.10, 'truck': 0.07, 'bus': 0.07}


@dataclass(frozen=True)
class DemandConfig:
    """Hourly rates per arm of weight 1 [1/h]."""

    vehicles_per_h: float = 420.0
    bicycles_per_h: float = 70.0
    pedestrians_per_h: float = 90.0

    #: The realistic options (all off: the legacy demand, draw for draw).
    heterogeneous: bool = False          # driver variants per class
    run_factor: tuple[float, float] = (1.0, 1.0)   # uniform range of the per-run demand factor
    platoon_amplitude: float = 0.0       # relative swing of the rates (0..1)
    kerb_stop_p: float = 0.0             # share of cars/vans/buses that stop at the kerb
    slow_p: float = 0.0                  # share of motor vehicles that are slow variants
    #: Relative weights of the movements straight, left, right (see :data:`TURN_WEIGHTS`).
    turn_weights: tuple[float, float, float] = (3.0, 1.0, 1.0)

    def scaled(self, factor_vehicles: float, factor_vru: float) -> 'DemandConfig':
        return replace(self, vehicles_per_h=self.vehicles_per_h * factor_vehicles,
                       bicycles_per_h=self.bicycles_per_h * factor_vru,
                       pedestrians_per_h=self.pedestrians_per_h * factor_vru)


#: Normal demand: about 20-80 agents in the network during a 10 s scene.
NORMAL_DEMAND = DemandConfig()
#: Dense demand for benchmark scenes (64-128 agents).
DENSE_DEMAND = NORMAL_DEMAND.scaled(1.8, 2.0)
#: The realistic profile's demand (rates before each junction's ``demand_scale``).
REALISTIC_DEMAND = DemandConfig(vehicles_per_h=480.0, bicycles_per_h=90.0,
                                pedestrians_per_h=150.0, heterogeneous=True,
                                run_factor=(0.6, 1.5), platoon_amplitude=0.6,
                                kerb_stop_p=0.08, slow_p=0.06, turn_weights=(2.0, 1.2, 1.2))
REALISTIC_DENSE_DEMAND = REALISTIC_DEMAND.scaled(1.5, 1.8)

#: Driver variants per class and run (heterogeneous demand).
N_VARIANTS = 8


@dataclass(frozen=True)
class Departure:
    depart: float        # [s], on the 0.1 s grid
    kind: str            # key of AGENT_TYPES
    from_arm: int
    to_arm: int
    depart_pos: float    # pedestrians only [m along the edge]
    arrival_pos: float   # pedestrians only [m along the edge]
    variant: int = -1    # driver variant (heterogeneous demand); -1: the class's single vType
    #: Kerb stop (heterogeneous demand): (on the exit edge?, position [m from the edge start],
    #: duration [s]); None: no stop.
    stop: tuple[bool, float, float] | None = None


def _stream(rng: np.random.Generator, rate_per_h: float, horizon_s: float, from_arm: int,
            dest_p: np.ndarray, stream: str, config: DemandConfig = NORMAL_DEMAND,
            phase: tuple[float, float] = (100.0, 0.0), arm_len: float = ARM_LENGTH_M
            ) -> list[Departure]:
    """Departures of one Poisson stream of one arm up to ``horizon_s``.

    The draws per departure are made in a fixed order, so the result for a shorter horizon is a
    prefix of the result for a longer one. ``phase``: (period [s], phase [rad]) of the platoon
    swing; ``arm_len``: length of the arm's edges (pedestrian and stop positions).
    """
    out: list[Departure] = []
    if rate_per_h <= 0:
        return out
    amp = float(config.platoon_amplitude)
    # Thinning: candidates at the peak rate, each kept with probability rate(t) / peak.
    mean_gap = 3600.0 / (rate_per_h * (1.0 + amp))
    kinds = list(VEHICLE_MIX)
    kind_p = np.array([VEHICLE_MIX[k] for k in kinds])
    t = 0.0
    while True:
        t += rng.exponential(mean_gap)
        to_arm = int(rng.choice(len(dest_p), p=dest_p))
        kind_u = rng.random()
        pos_a, pos_b = rng.uniform(0.0, 1.0, size=2)
        variant, stop = -1, None
        if config.heterogeneous:
            keep_u, var_u, stop_u, where_u, spos_u, dur_u = rng.random(6)
        if t > horizon_s:
            return out
        if config.heterogeneous:
            period, ph = phase
            if keep_u * (1.0 + amp) > 1.0 + amp * math.sin(2.0 * math.pi * t / period + ph):
                continue
        if stream == 'vehicle':
            kind = kinds[int(np.searchsorted(np.cumsum(kind_p), kind_u * kind_p.sum()))]
        else:
            kind = stream
        if config.heterogeneous:
            # Variant 0 of a motor class is its slow vehicle; the others are equally likely.
            if stream == 'vehicle' and var_u < config.slow_p:
                variant = 0
            else:
                u = (var_u - config.slow_p) / (1.0 - config.slow_p) if stream == 'vehicle' \
                    else var_u
                variant = 1 + min(int(u * (N_VARIANTS - 1)), N_VARIANTS - 2)
            if kind in ('car', 'van', 'bus') and stop_u < config.kerb_stop_p:
                exit_edge = kind == 'bus' or where_u < 0.5
                # 15-90 m from the junction, so the stop is in the scenes.
                pos = 15.0 + 65.0 * spos_u if exit_edge else \
                    max(10.0, arm_len - 35.0 - 55.0 * spos_u)
                dur = (12.0 + 25.0 * dur_u) if kind == 'bus' else (4.0 + 40.0 * dur_u ** 2)
                stop = (bool(exit_edge), round(pos, 1), round(dur, 1))
        # Pedestrians: start 30-100 m from the outer end of the approach's sidewalk (which is
        # shortened by the junction) and stop 5-80 m after the junction, so they cross while the
        # scenes look at the junction.
        depart_pos = max(3.0, arm_len - 30.0 - 70.0 * pos_a)
        arrival_pos = 5.0 + 75.0 * pos_b
        out.append(Departure(round(t, 1), kind, from_arm, to_arm, depart_pos, arrival_pos,
                             variant, stop))


#: Relative weights of the movements of a trip (urban turning ratios, about 60/20/20).
TURN_WEIGHTS = {'straight': 3.0, 'left': 1.0, 'right': 1.0}


def movement(spec: JunctionSpec, from_arm: int, to_arm: int) -> str:
    """'straight', 'left', 'right' or 'uturn' of a trip entering by one arm, leaving by another."""
    if from_arm == to_arm:
        return 'uturn'
    heading_in = spec.arms[from_arm].angle_deg + 180.0   # driving towards the centre
    turn = (spec.arms[to_arm].angle_deg - heading_in + 180.0) % 360.0 - 180.0  # CCW positive
    if abs(turn) < 45.0:
        return 'straight'
    return 'left' if turn > 0 else 'right'


def destination_weights(spec: JunctionSpec, from_arm: int, stream: str,
                        turn_weights: tuple[float, float, float] | None = None) -> np.ndarray:
    """Probabilities of the exit arm of a trip from ``from_arm``.

    Vehicles and cyclists: arm weight x turning weight, no U-turns, no left turns for cyclists
    (which leaves them one exit at a tee's minor road). Pedestrians: arm weights only,
    their own arm included (they may cross the road they came along).
    """
    p = np.array([a.weight for a in spec.arms], dtype=np.float64)
    if stream != 'pedestrian':
        for j in range(len(p)):
            m = movement(spec, from_arm, j)
            # Cyclists do not turn left across the junction: SUMO's direct bicycle left turns
            # deadlock with left-turning cars in the junction centre (both wait for each other
            # forever, as teleporting is off). Real cyclists mostly turn left in two stages.
            banned = m == 'uturn' or (stream == 'bicycle' and m == 'left')
            w = TURN_WEIGHTS if turn_weights is None else dict(zip(('straight', 'left', 'right'),
                                                                    turn_weights))
            p[j] *= 0.0 if banned else w[m]
    elif spec.arms[from_arm].midblock_m > 0:
        # More people cross their own road where it has a mid-block crossing (they take it).
        p[from_arm] *= 3.0
    return p / p.sum()


def make_departures(spec: JunctionSpec, horizon_s: float, seed: int,
                    config: DemandConfig = NORMAL_DEMAND) -> list[Departure]:
    """All departures of a run, sorted by (time, stream order). Deterministic by ``seed``."""
    deps: list[tuple[float, int, int, Departure]] = []
    scale = 1.0
    if config.heterogeneous:
        # Run-level draws come from a generator of their own, so the streams stay as they are.
        run_rng = np.random.default_rng([int(seed), 1000])
        scale = spec.demand_scale * run_rng.uniform(*config.run_factor)
    for i, arm in enumerate(spec.arms):
        # A roundabout's arms end at its ring; a mid-block crossing splits the arm's edges.
        arm_len = spec.arm_length - spec.roundabout_radius - arm.midblock_m
        for s, (stream, rate) in enumerate((('vehicle', config.vehicles_per_h),
                                            ('bicycle', config.bicycles_per_h),
                                            ('pedestrian', config.pedestrians_per_h))):
            rng = np.random.default_rng([int(seed), i, s])
            p = destination_weights(spec, i, stream, config.turn_weights)
            phase = (100.0, 0.0)
            if config.heterogeneous:
                prng = np.random.default_rng([int(seed), 1001, i, s])
                phase = (float(prng.uniform(50.0, 130.0)), float(prng.uniform(0.0, 2 * math.pi)))
            stream_deps = _stream(rng, rate * spec.arms[i].weight * scale, horizon_s, i, p,
                                  stream, config, phase, arm_len)
            for k, d in enumerate(stream_deps):
                deps.append((d.depart, i, s * 1_000_000 + k, d))
    deps.sort(key=lambda x: x[:3])
    return [d for *_, d in deps]


def _vtype_xml(t: AgentType) -> str:
    if t.vclass == 'pedestrian':
        return (f'  <vType id="{t.type_id}" vClass="pedestrian" length="{t.length}"'
                f' width="{t.width}" height="{t.height}" maxSpeed="{t.max_speed}"'
                f' speedDev="{t.speed_dev}"/>')
    return (f'  <vType id="{t.type_id}" vClass="{t.vclass}" length="{t.length}" width="{t.width}"'
            f' height="{t.height}" accel="{t.accel}" decel="{t.decel}" emergencyDecel="9.0"'
            f' maxSpeed="{t.max_speed}" speedDev="{t.speed_dev}" sigma="0.5" minGap="2.0"/>')


def driver_variants(seed: int) -> dict[str, list[dict[str, str]]]:
    """Per class, :data:`N_VARIANTS` vType attribute sets drawn for one run (heterogeneous
    demand). Variant 0 of a motor class is a slow vehicle. Deterministic by ``seed``."""
    rng = np.random.default_rng([int(seed), 1002])
    out: dict[str, list[dict[str, str]]] = {}
    for kind, t in AGENT_TYPES.items():
        rows = []
        for j in range(N_VARIANTS):
            u = rng.random(13)  # always 13 draws, so classes and variants stay independent
            if t.vclass == 'pedestrian':
                rows.append({'maxSpeed': f'{1.0 + 0.5 * u[0]:.2f}',
                             'speedFactor': f'normc(1,{0.05 + 0.1 * u[1]:.2f},0.7,1.25)'})
                continue
            if t.vclass == 'bicycle':
                rows.append({'maxSpeed': f'{3.5 + 2.3 * u[0]:.2f}',
                             'speedFactor': f'normc(1,{0.05 + 0.1 * u[1]:.2f},0.6,1.2)',
                             'accel': f'{0.8 + 0.7 * u[2]:.2f}', 'decel': f'{2.0 + 1.5 * u[3]:.2f}',
                             'sigma': f'{0.2 + 0.5 * u[4]:.2f}', 'tau': f'{0.8 + 0.8 * u[5]:.2f}',
                             'minGap': f'{0.8 + 1.2 * u[6]:.2f}',
                             'impatience': f'{0.8 * u[7]:.2f}'})
                continue
            slow = j == 0
            mean = 0.4 + 0.2 * u[0] if slow else 0.85 + 0.3 * u[0]
            row = {'speedFactor': f'normc({mean:.3f},{0.04 + 0.1 * u[1]:.3f},0.3,1.25)',
                   'accel': f'{t.accel * (0.6 + 0.7 * u[2]):.2f}',
                   'decel': f'{t.decel * (0.75 + 0.4 * u[3]):.2f}',
                   'sigma': f'{0.1 + 0.6 * u[4]:.2f}', 'tau': f'{0.9 + 0.9 * u[5]:.2f}',
                   'minGap': f'{1.2 + 2.3 * u[6]:.2f}', 'impatience': f'{0.7 * u[7]:.2f}',
                   'lcSpeedGain': f'{0.5 + 2.5 * u[8]:.2f}',
                   'lcCooperative': f'{0.3 + 0.7 * u[9]:.2f}',
                   'lcAssertive': f'{1.0 + 1.5 * u[10]:.2f}',
                   # Accepted time gap when entering from a minor road (SUMO default 1 s).
                   'jmTimegapMinor': f'{0.5 + 1.0 * u[12]:.2f}'}
            # Half of the drivers follow the IDM: smooth braking towards a queue or stop line and
            # smooth starts, where Krauss brakes and accelerates at constant rates.
            if u[11] < 0.5:
                row['carFollowModel'] = 'IDM'
            rows.append(row)
        out[kind] = rows
    return out


def _variant_xml(t: AgentType, j: int, attrs: dict[str, str]) -> str:
    extra = ' '.join(f'{k}="{v}"' for k, v in attrs.items())
    if t.vclass == 'pedestrian':
        return (f'  <vType id="{t.type_id}_{j}" vClass="pedestrian" length="{t.length}"'
                f' width="{t.width}" height="{t.height}" {extra}/>')
    max_speed = '' if 'maxSpeed' in attrs else f' maxSpeed="{t.max_speed}"'
    return (f'  <vType id="{t.type_id}_{j}" vClass="{t.vclass}" length="{t.length}"'
            f' width="{t.width}" height="{t.height}" emergencyDecel="9.0"{max_speed} {extra}/>')


def routes_xml(spec: JunctionSpec, departures: list[Departure],
               variants: dict[str, list[dict[str, str]]] | None = None) -> str:
    """Route-file text: vTypes, then trips and persons in departure order.

    Vehicle ids are ``v<k>``, person ids ``p<k>`` (SUMO keeps separate namespaces; the prefixes keep
    the true ids unique across both). ``variants`` (heterogeneous demand): the driver variants of
    :func:`driver_variants`, used by departures with ``variant >= 0``.
    """
    lines = ['<routes>'] + [_vtype_xml(t) for t in AGENT_TYPES.values()]
    if variants:
        for kind, rows in variants.items():
            lines += [_variant_xml(AGENT_TYPES[kind], j, a) for j, a in enumerate(rows)]
    nv = npp = 0
    for d in departures:
        src, dst = spec.arms[d.from_arm], spec.arms[d.to_arm]
        vtype = d.kind if d.variant < 0 or not variants else f'{d.kind}_{d.variant}'
        if d.kind == 'pedestrian':
            lines.append(f'  <person id="p{npp}" type="{vtype}" depart="{d.depart:.1f}" '
                         f'departPos="{d.depart_pos:.2f}">')
            # An exit edge cut by a mid-block crossing is shorter than the arm.
            arrival = min(d.arrival_pos,
                          spec.arm_length - spec.roundabout_radius - dst.midblock_m - 15.0)
            lines.append(f'    <walk from={quoteattr(src.in_edge)} to={quoteattr(dst.out_edge)} '
                         f'arrivalPos="{arrival:.2f}"/>')
            lines.append('  </person>')
            npp += 1
        else:
            head = (f'  <trip id="v{nv}" type="{vtype}" depart="{d.depart:.1f}" '
                    f'from={quoteattr(src.in_edge)} to={quoteattr(dst.out_edge)} '
                    'departLane="best" departSpeed="max"')
            if d.stop is None:
                lines.append(head + '/>')
            else:
                on_exit, pos, dur = d.stop
                edge = dst.out_edge if on_exit else src.in_edge
                lines.append(head + '>')
                lines.append(f'    <stop lane="{edge}_{spec.first_driving_lane}" '
                             f'endPos="{pos:.1f}" duration="{dur:.1f}"/>')
                lines.append('  </trip>')
            nv += 1
    lines.append('</routes>')
    return '\n'.join(lines) + '\n'


def write_routes(spec: JunctionSpec, path: str | os.PathLike, horizon_s: float, seed: int,
                 config: DemandConfig = NORMAL_DEMAND) -> Path:
    """Write the route file of one run; returns its path."""
    path = Path(path)
    variants = driver_variants(seed) if config.heterogeneous else None
    path.write_text(routes_xml(spec, make_departures(spec, horizon_s, seed, config), variants))
    return path
