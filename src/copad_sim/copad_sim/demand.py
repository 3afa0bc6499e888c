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
"""
from __future__ import annotations

import os
from dataclasses import dataclass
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

    def scaled(self, factor_vehicles: float, factor_vru: float) -> 'DemandConfig':
        return DemandConfig(self.vehicles_per_h * factor_vehicles,
                            self.bicycles_per_h * factor_vru,
                            self.pedestrians_per_h * factor_vru)


#: Normal demand: about 20-80 agents in the network during a 10 s scene.
NORMAL_DEMAND = DemandConfig()
#: Dense demand for benchmark scenes (64-128 agents).
DENSE_DEMAND = NORMAL_DEMAND.scaled(1.8, 2.0)


@dataclass(frozen=True)
class Departure:
    depart: float        # [s], on the 0.1 s grid
    kind: str            # key of AGENT_TYPES
    from_arm: int
    to_arm: int
    depart_pos: float    # pedestrians only [m along the edge]
    arrival_pos: float   # pedestrians only [m along the edge]


def _stream(rng: np.random.Generator, rate_per_h: float, horizon_s: float, from_arm: int,
            dest_p: np.ndarray, stream: str) -> list[Departure]:
    """Departures of one Poisson stream of one arm up to ``horizon_s``.

    The draws per departure are made in a fixed order, so the result for a shorter horizon is a
    prefix of the result for a longer one.
    """
    out: list[Departure] = []
    if rate_per_h <= 0:
        return out
    mean_gap = 3600.0 / rate_per_h
    kinds = list(VEHICLE_MIX)
    kind_p = np.array([VEHICLE_MIX[k] for k in kinds])
    t = 0.0
    while True:
        t += rng.exponential(mean_gap)
        to_arm = int(rng.choice(len(dest_p), p=dest_p))
        kind_u = rng.random()
        pos_a, pos_b = rng.uniform(0.0, 1.0, size=2)
        if t > horizon_s:
            return out
        if stream == 'vehicle':
            kind = kinds[int(np.searchsorted(np.cumsum(kind_p), kind_u * kind_p.sum()))]
        else:
            kind = stream
        # Pedestrians: start 30-100 m from the outer end of the approach's sidewalk (which is
        # shortened by the junction) and stop 5-80 m after the junction, so they cross while the
        # scenes look at the junction.
        depart_pos = ARM_LENGTH_M - 30.0 - 70.0 * pos_a
        arrival_pos = 5.0 + 75.0 * pos_b
        out.append(Departure(round(t, 1), kind, from_arm, to_arm, depart_pos, arrival_pos))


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


def destination_weights(spec: JunctionSpec, from_arm: int, stream: str) -> np.ndarray:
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
            p[j] *= 0.0 if banned else TURN_WEIGHTS[m]
    return p / p.sum()


def make_departures(spec: JunctionSpec, horizon_s: float, seed: int,
                    config: DemandConfig = NORMAL_DEMAND) -> list[Departure]:
    """All departures of a run, sorted by (time, stream order). Deterministic by ``seed``."""
    deps: list[tuple[float, int, int, Departure]] = []
    for i, _arm in enumerate(spec.arms):
        for s, (stream, rate) in enumerate((('vehicle', config.vehicles_per_h),
                                            ('bicycle', config.bicycles_per_h),
                                            ('pedestrian', config.pedestrians_per_h))):
            rng = np.random.default_rng([int(seed), i, s])
            p = destination_weights(spec, i, stream)
            stream_deps = _stream(rng, rate * spec.arms[i].weight, horizon_s, i, p, stream)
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


def routes_xml(spec: JunctionSpec, departures: list[Departure]) -> str:
    """Route-file text: vTypes, then trips and persons in departure order.

    Vehicle ids are ``v<k>``, person ids ``p<k>`` (SUMO keeps separate namespaces; the prefixes keep
    the true ids unique across both).
    """
    lines = ['<routes>'] + [_vtype_xml(t) for t in AGENT_TYPES.values()]
    nv = npp = 0
    for d in departures:
        src, dst = spec.arms[d.from_arm], spec.arms[d.to_arm]
        if d.kind == 'pedestrian':
            lines.append(f'  <person id="p{npp}" type="pedestrian" depart="{d.depart:.1f}" '
                         f'departPos="{d.depart_pos:.2f}">')
            lines.append(f'    <walk from={quoteattr(src.in_edge)} to={quoteattr(dst.out_edge)} '
                         f'arrivalPos="{d.arrival_pos:.2f}"/>')
            lines.append('  </person>')
            npp += 1
        else:
            lines.append(f'  <trip id="v{nv}" type="{d.kind}" depart="{d.depart:.1f}" '
                         f'from={quoteattr(src.in_edge)} to={quoteattr(dst.out_edge)} '
                         'departLane="best" departSpeed="max"/>')
            nv += 1
    lines.append('</routes>')
    return '\n'.join(lines) + '\n'


def write_routes(spec: JunctionSpec, path: str | os.PathLike, horizon_s: float, seed: int,
                 config: DemandConfig = NORMAL_DEMAND) -> Path:
    """Write the route file of one run; returns its path."""
    path = Path(path)
    path.write_text(routes_xml(spec, make_departures(spec, horizon_s, seed, config)))
    return path
