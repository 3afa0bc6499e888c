"""Junctions of real city networks (``copad-sim --profile city``).

The networks and their demand are vendored under ``copad_sim/networks/`` (EPL-2.0, see
``networks/PROVENANCE.md``): Bologna's Andrea Costa and Pasubio districts, the Hamburg test field
(TAVF), Berlin's Dörpfeldstraße. A *city junction* is a node of such a network with >= 3
neighbouring nodes (sumolib's ``getNeighboringNodes``) whose type is a junction control
(:data:`KIND_OF_TYPE`; dead ends and rail crossings with three neighbours are left out). Its key
is ``<network>/<node id>``.

A run of a city junction simulates the WHOLE network with its own demand (routes unchanged, from
a start time inside the demand's day drawn per run), after a warm-up that fills the empty
network, and records only the vehicles within :data:`RECORD_RADIUS_M` of the junction. The map of
the junction's scenes is the network's lanes within :data:`MAP_RADIUS_M` of it. The network is
rebuilt once per process with netconvert (``--junctions.limit-turn-speed`` and smooth internal
lanes, as the hand-drawn junctions) and the original vehicle types are replaced by driver types of
this module (:func:`driver_types_xml`, under the same type ids), drawn per run.

Scenes carry ``city`` (the dataset's column: 'BLQ', 'HAM', 'BER') and ``intersect_id``
``city-<network>-<type>-<node id>#<map number>-1_po``; :func:`describe` reads city, network,
junction and type back from an ``intersect_id`` (hand-drawn junctions too), so splits can be made
by junction and city. Coordinates are the networks' real UTM coordinates (the ``netOffset`` is
undone).

A vendored file that is missing or malformed raises :class:`CityDataError` naming it, before
anything is simulated or written.
"""
from __future__ import annotations

import gzip
import math
import os
import re
import subprocess
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .junctions import JunctionSpec, sumo_bin

NETWORK_DIR = Path(__file__).resolve().parent / 'networks'
#: Vehicles within this distance of the junction centre are recorded [m] (the roadside unit sees
#: 100 m; agents appear and vanish outside both sensors' ranges, as on the hand-drawn arms).
RECORD_RADIUS_M = 150.0
#: The junction's map holds the lanes within this distance of its centre [m].
MAP_RADIUS_M = 150.0
#: Simulated seconds before the first scene of a city run (the network starts empty).
CITY_WARMUP_S = 180.0
#: Turn speed limit of the rebuilt networks, as a lateral acceleration [m/s^2] (as the
#: realistic hand-drawn junctions).
TURN_LAT_ACCEL = 2.0
#: Desired-speed drift of the city drivers (:func:`copad_sim.simulate._wander`): relative
#: standard deviation, time constant [s], clip (about 0.12 after the clip). Larger and faster than
#: the hand-drawn profiles' (0.08, 6 s, 0.2): with it and :data:`CITY_SIGMA_STEP_S`, issue 22's
#: |longitudinal acceleration| p50 (200 val scenes of seed 777) went from 0.16-0.25 to
#: 0.28-0.43 m/s2, real recorded traffic 0.52 (docs/sim_realism.md).
CITY_WANDER = (0.15, 3.0, 0.2)
#: Krauss dawdling (``sigma``) decided once a second (``sigmaStep``) rather than every 0.1 s
#: step, so that it changes the speed rather than averaging out within a second.
CITY_SIGMA_STEP_S = 1.0
#: Probability that a motor vehicle entering the recorded area on a straight trip through the
#: junction turns there instead (``simulate._boost_turn``; issue 22 item 3, see
#: docs/sim_realism.md "More turning trips at the recorded junction").
CITY_TURN_BOOST = 0.5
GROUND_Z = 30.0

#: SUMO node type -> junction type of the listing and the scene metadata.
KIND_OF_TYPE = {
    'traffic_light': 'signalised', 'traffic_light_right_on_red': 'signalised',
    'traffic_light_unregulated': 'signalised', 'priority': 'priority',
    'priority_stop': 'priority_stop', 'allway_stop': 'allway_stop',
    'right_before_left': 'right_before_left', 'left_before_right': 'left_before_right',
    'zipper': 'priority',
}


class CityDataError(Exception):
    """A vendored network or demand file is missing or malformed."""

    def __init__(self, path, reason: str):
        self.path = Path(path)
        self.reason = reason
        super().__init__(f'{path}: {reason}')


@dataclass(frozen=True)
class Network:
    name: str
    city: str                    # city name
    code: str                    # the dataset's ``city`` column
    folder: str                  # under NETWORK_DIR
    net: str
    routes: tuple[str, ...]
    additional: tuple[str, ...]
    #: route-file vType id -> driver kind of :func:`driver_types_xml` ('car', 'car_ignoring',
    #: 'truck', 'bus', 'bicycle'); these ids are (re)defined per run.
    types: tuple[tuple[str, str], ...]
    demand_s: tuple[float, float]   # the demand's time window [s]
    map_base: int                    # map numbers map_base + index of the junction
    #: Uniform range of the per-run demand factor (SUMO's ``--scale``): the vendored demands
    #: are peak-hour (Bologna) or heavier (Hamburg's generated trips jam the test field), so
    #: runs range from light to queued traffic.
    scale: tuple[float, float] = (0.5, 1.0)

    def path(self, name: str) -> Path:
        return NETWORK_DIR / self.folder / name


NETWORKS: dict[str, Network] = {n.name: n for n in (
    Network('acosta', 'bologna', 'BLQ', 'acosta', 'acosta_buslanes.net.xml.gz',
            ('acosta.rou.xml.gz', 'acosta_busses.rou.xml.gz'),
            ('acosta_bus_stops.add.xml', 'acosta_tls.add.xml'),
            (('private', 'car'), ('ignoring', 'car_ignoring'), ('bus', 'bus')),
            (0.0, 3600.0), 2000),
    Network('pasubio', 'bologna', 'BLQ', 'pasubio', 'pasubio_buslanes.net.xml.gz',
            ('pasubio.rou.xml.gz', 'pasubio_busses.rou.xml.gz'),
            ('pasubio_bus_stops.add.xml', 'pasubio_tls.add.xml'),
            (('private', 'car'), ('ignoring', 'car_ignoring'), ('bus', 'bus')),
            (0.0, 3600.0), 3000),
    # Its buses bring their own vTypes (BUS, MetroBUS) in the route file; they stay as they are.
    Network('hamburg', 'hamburg', 'HAM', 'hamburg', 'network.net.xml.gz',
            ('PKW_automatic.rou.xml.gz', 'LKW_automatic.rou.xml.gz', 'bus_route.rou.xml.gz'),
            ('busStops.add.xml',),
            (('PKW', 'car'), ('PKW_special', 'car'), ('LKW', 'truck'), ('LKW_special', 'truck')),
            (0.0, 3600.0), 4000, (0.25, 0.6)),
    # Its cars have no type attribute (SUMO's DEFAULT_VEHTYPE).
    Network('doerpfeld', 'berlin', 'BER', 'doerpfeld', 'net.net.xml.gz',
            ('samplertrips.rou.xml.gz', 'samplertrips_bike.rou.xml.gz'), (),
            (('DEFAULT_VEHTYPE', 'car'), ('bicycle', 'bicycle')),
            (50300.0, 54100.0), 5000, (0.7, 1.2)),
)}

#: Cities -> their networks.
CITIES: dict[str, tuple[str, ...]] = {}
for _n in NETWORKS.values():
    CITIES.setdefault(_n.city, ())
    CITIES[_n.city] += (_n.name,)


@dataclass(frozen=True)
class CityJunction:
    network: str
    node_id: str
    kind: str                  # signalised, priority, priority_stop, allway_stop, roundabout, ...
    sumo_type: str
    arms: int                  # neighbouring nodes
    xy: tuple[float, float]    # centre in the network's frame [m]
    map_number: int

    @property
    def key(self) -> str:
        return f'{self.network}/{self.node_id}'


def _open_xml(path: Path):
    if not path.is_file():
        raise CityDataError(path, 'missing (a vendored city file; reinstall copad_sim or restore '
                                  'it from networks/PROVENANCE.md)')
    return gzip.open(path, 'rb') if path.suffix == '.gz' else open(path, 'rb')


def check_file(path: Path) -> None:
    """Raise CityDataError if ``path`` is missing, not gzip (for .gz) or not well-formed XML."""
    try:
        with _open_xml(path) as f:
            for _ in ET.iterparse(f, events=('end',)):
                pass
    except CityDataError:
        raise
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        raise CityDataError(path, f'unreadable ({exc})') from None
    except ET.ParseError as exc:
        raise CityDataError(path, f'malformed XML at line {exc.position[0]}, column '
                                  f'{exc.position[1]}') from None


_CHECKED: set[str] = set()


def check_network(name: str) -> None:
    """Check every vendored file of a network once per process (CityDataError on the first
    bad one)."""
    if name in _CHECKED:
        return
    nw = NETWORKS[name]
    for f in (nw.net, *nw.routes, *nw.additional):
        check_file(nw.path(f))
    _CHECKED.add(name)


_NETS: dict[str, object] = {}


def read_net(name: str, rebuilt: Path | None = None, internal: bool = False):
    """The sumolib net of a network (the vendored file, or ``rebuilt``), cached per process."""
    import sumolib

    key = f'{name}|{rebuilt}|{internal}'
    if key not in _NETS:
        path = rebuilt if rebuilt is not None else NETWORK_DIR / NETWORKS[name].folder / \
            NETWORKS[name].net
        check_network(name)
        try:
            _NETS[key] = sumolib.net.readNet(str(path), withInternal=internal)
        except Exception as exc:  # sumolib raises SAX errors and KeyErrors on bad nets
            raise CityDataError(path, f'not a SUMO network ({type(exc).__name__}: {exc})') \
                from None
    return _NETS[key]


_LISTS: dict[str, list[CityJunction]] = {}


def list_junctions(name: str) -> list[CityJunction]:
    """The junctions of a network (>= 3 neighbouring nodes, a junction-control type), sorted by
    node id; their map numbers are ``map_base + index``."""
    if name not in _LISTS:
        if name not in NETWORKS:
            raise ValueError(f'unknown network {name!r}; known: {", ".join(NETWORKS)}')
        net = read_net(name)
        ring = set()
        for r in net.getRoundabouts():
            ring.update(r.getNodes())
        out = []
        nodes = sorted((n for n in net.getNodes() if len(n.getNeighboringNodes()) >= 3
                        and n.getType() in KIND_OF_TYPE), key=lambda n: n.getID())
        for k, n in enumerate(nodes):
            kind = 'roundabout' if n.getID() in ring else KIND_OF_TYPE[n.getType()]
            x, y = n.getCoord()[:2]
            out.append(CityJunction(name, n.getID(), kind, n.getType(),
                                    len(n.getNeighboringNodes()), (float(x), float(y)),
                                    NETWORKS[name].map_base + k))
        if len(out) >= 1000:
            raise ValueError(f'{name}: {len(out)} junctions, more than map numbers allow')
        _LISTS[name] = out
    return _LISTS[name]


def all_junction_keys(networks: tuple[str, ...] | None = None) -> tuple[str, ...]:
    return tuple(j.key for n in (networks or tuple(NETWORKS)) for j in list_junctions(n))


def resolve(names: tuple[str, ...]) -> tuple[str, ...]:
    """Junction keys of names that are cities ('bologna'), networks ('acosta'), or keys
    ('acosta/210'); ValueError on an unknown one."""
    out: list[str] = []
    for nm in names:
        if nm in CITIES:
            out += all_junction_keys(CITIES[nm])
        elif nm in NETWORKS:
            out += all_junction_keys((nm,))
        elif '/' in nm:
            get_city_junction(nm)
            out.append(nm)
        else:
            raise ValueError(f'unknown city, network or junction {nm!r}; cities: '
                             f'{", ".join(CITIES)}; networks: {", ".join(NETWORKS)}; '
                             'junctions: <network>/<node id> (see python -m copad_sim.city)')
    return tuple(out)


def sample_junctions(networks: tuple[str, ...], per_kind: int, seed: int = 0) -> tuple[str, ...]:
    """Up to ``per_kind`` junctions of each type of each network, in a seeded hash order (the
    choice of a junction does not depend on the others), for evaluation sets that cover every
    junction type without simulating hundreds of junctions."""
    import hashlib

    out = []
    for nw in networks:
        by_kind: dict[str, list[CityJunction]] = {}
        for j in list_junctions(nw):
            by_kind.setdefault(j.kind, []).append(j)
        for kind in sorted(by_kind):
            ranked = sorted(by_kind[kind], key=lambda j: hashlib.sha256(
                f'{seed}|{j.key}'.encode()).hexdigest())
            out += [j.key for j in ranked[:per_kind]]
    return tuple(out)


def no_car_lane_reason(key: str, radius_m: float) -> str:
    """Why no car can be the AV of a city junction's scenes, known from the network alone: ''
    when a lane open to passenger cars passes within ``radius_m`` of its centre (edge shapes
    with their stretch into the junctions), else the reason (e.g. doerpfeld/1618738459, where
    three service roads closed to cars meet). The AV of a scene passes within
    ``SceneConfig.av_cross_radius_m`` of the centre, so give a little more than that."""
    import warnings

    j = get_city_junction(key)
    net = read_net(j.network)
    with warnings.catch_warnings():      # sumolib without rtree: "brute-force fallback"
        warnings.simplefilter('ignore')
        near = net.getNeighboringEdges(j.xy[0], j.xy[1], float(radius_m), includeJunctions=True)
    if any(e.allows('passenger') for e, _ in near):
        return ''
    node = net.getNode(j.node_id)
    roads = sorted({e.getType() or 'untyped' for e in (*node.getIncoming(), *node.getOutgoing())})
    return (f'no AV route through it: no lane open to cars within {radius_m:g} m '
            f'(its roads: {", ".join(roads) or "none"})')


def is_city_key(name: str) -> bool:
    return '/' in name and name.split('/', 1)[0] in NETWORKS


def get_city_junction(key: str) -> CityJunction:
    net, _, node = key.partition('/')
    for j in list_junctions(net):
        if j.node_id == node:
            return j
    raise ValueError(f'unknown junction {node!r} of network {net!r} (see python -m copad_sim.city '
                     f'{net})')


def _safe(node_id: str) -> str:
    return re.sub(r'[^A-Za-z0-9_.]', '_', node_id)


def _node_of_safe(network: str, safe: str) -> str:
    """The node id whose :func:`_safe` form is ``safe`` (ids such as hamburg's ``2084-A`` are
    written ``2084_A`` into the scene's ``intersect_id``; the key, as ``--junctions`` and
    ``copad_sim.splits --unseen-junctions`` take it, has the real id). ``safe`` itself when no
    junction of the network has it (a scene from another version of the network)."""
    for j in list_junctions(network):
        if _safe(j.node_id) == safe:
            return j.node_id
    return safe


def city_spec(key: str) -> JunctionSpec:
    """The JunctionSpec of a city junction: network frame, centre at the node, real UTM offset."""
    j = get_city_junction(key)
    nw = NETWORKS[j.network]
    ox, oy = read_net(j.network).getLocationOffset()
    return JunctionSpec(name=f'{j.network}-{_safe(j.node_id)}', map_number=j.map_number, arms=(),
                        offset=(-float(ox), -float(oy)), ground_z=GROUND_Z,
                        control=j.sumo_type, centre_local=j.xy, city=nw.code,
                        junction_type=j.kind,
                        site=f'city-{j.network}-{j.kind}-{_safe(j.node_id)}')


def describe(intersect_id: str) -> dict:
    """{'city', 'network', 'junction', 'kind'} of a scene's ``intersect_id``: a city junction's
    (``city-<network>-<type>-<node>#...``), a hand-drawn one's (``sim-<name>#...``: city
    'handdrawn', network 'sim'), else the name with kind 'other'."""
    name = (intersect_id or '').split('#')[0]
    if name.startswith('city-'):
        parts = name.split('-', 3)
        if len(parts) == 4 and parts[1] in NETWORKS:
            return {'city': NETWORKS[parts[1]].city, 'network': parts[1],
                    'junction': f'{parts[1]}/{_node_of_safe(parts[1], parts[3])}',
                    'kind': parts[2]}
    if name.startswith('sim-'):
        from .junctions import JUNCTIONS
        spec = JUNCTIONS.get(name[4:])
        return {'city': 'handdrawn', 'network': 'sim', 'junction': name[4:],
                'kind': spec.kind if spec is not None else 'other'}
    return {'city': 'other', 'network': 'other', 'junction': name or 'unknown', 'kind': 'other'}


def junction_centre(intersect_id: str) -> np.ndarray | None:
    """The junction centre in the dataset frame of a copad-sim junction (None otherwise)."""
    name = (intersect_id or '').split('#')[0]
    if name.startswith('sim-'):
        from .junctions import JUNCTIONS
        spec = JUNCTIONS.get(name[4:])
        return None if spec is None else np.asarray(spec.centre_xy, dtype=np.float64)
    d = describe(intersect_id)
    if d['network'] in NETWORKS:
        net, _, node = d['junction'].partition('/')
        for j in list_junctions(net):
            if _safe(j.node_id) == node:
                ox, oy = read_net(net).getLocationOffset()
                return np.array([j.xy[0] - ox, j.xy[1] - oy])
    return None


def rebuild_network(name: str, folder: Path) -> Path:
    """The network rebuilt with netconvert: turn speeds limited to :data:`TURN_LAT_ACCEL`
    lateral acceleration, smooth internal lanes; coordinates kept."""
    check_network(name)
    src = NETWORKS[name].path(NETWORKS[name].net)
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / f'{name}.net.xml'
    cmd = [sumo_bin('netconvert'), '--sumo-net-file', str(src), '--output-file', str(out),
           '--offset.disable-normalization', 'true',
           '--junctions.limit-turn-speed', f'{TURN_LAT_ACCEL}',
           '--junctions.internal-link-detail', '20',
           '--no-warnings', 'true', '--xml-validation', 'never', '--seed', '1']
    env = dict(os.environ)
    env.setdefault('SUMO_HOME', str(Path(sumo_bin('netconvert')).parent.parent))
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if res.returncode != 0 or not out.is_file():
        raise CityDataError(src, f'netconvert could not read it: {res.stderr.strip()[-300:]}')
    return out


# --- drivers ----------------------------------------------------------------------------------

#: Driver variants per type id and run.
N_DRIVERS = 10

#: kind -> (vClass, length, width, height, accel, decel, max speed) of the city driver types.
_BODY = {
    'car': ('passenger', 4.6, 1.85, 1.5, 2.6, 4.5, 16.7),
    'car_ignoring': ('ignoring', 4.6, 1.85, 1.5, 2.6, 4.5, 16.7),
    'truck': ('truck', 9.5, 2.5, 3.4, 1.3, 4.0, 13.9),
    'bus': ('bus', 12.0, 2.55, 3.2, 1.2, 4.0, 13.9),
    'bicycle': ('bicycle', 1.8, 0.65, 1.7, 1.2, 3.0, 5.5),
}


def driver_attrs(kind: str, rng: np.random.Generator) -> dict[str, str]:
    """One driver's vType attributes (item 3 of issue 22: turning traffic that moves like
    traffic). Always 16 draws, so the variants stay independent of each other.

    - speed: a personal speed factor (mean 0.75-1.05 of the limit, small spread) - real urban
      traffic near junctions is well under the limit;
    - acceleration 0.5-1.2x the class's, comfortable deceleration 0.6-1.0x, IDM for 60 % of
      the drivers (smooth approach and start, no constant-rate ramps);
    - gap acceptance with hesitation: accepted time gap at a minor approach 1-3 s
      (``jmTimegapMinor``), a random reduction of the speed at minor links (``jmSigmaMinor``),
      the distance a driver stops short of a stop line (``jmStoplineGap``), a share that still
      drives 1-2 s into red/yellow (``jmDriveAfterRedTime``, ``jmDriveAfterYellowTime``);
    - queues that discharge with start-up delays: ``startupDelay`` 0.4-1.6 s, headway ``tau``
      1.0-2.0 s;
    - impatience 0-0.5 (waits a while, then accepts smaller gaps);
    - motor vehicles dawdle once a second (:data:`CITY_SIGMA_STEP_S`).
    """
    cls, length, width, height, accel, decel, vmax = _BODY[kind]
    u = rng.random(16)
    if kind == 'bicycle':
        return {'vClass': cls, 'length': f'{length}', 'width': f'{width}', 'height': f'{height}',
                'maxSpeed': f'{3.5 + 2.3 * u[0]:.2f}',
                'speedFactor': f'normc(1,{0.05 + 0.1 * u[1]:.2f},0.6,1.2)',
                'accel': f'{0.8 + 0.7 * u[2]:.2f}', 'decel': f'{2.0 + 1.5 * u[3]:.2f}',
                'sigma': f'{0.2 + 0.5 * u[4]:.2f}', 'tau': f'{0.8 + 0.8 * u[5]:.2f}',
                'minGap': f'{0.8 + 1.2 * u[6]:.2f}', 'impatience': f'{0.5 * u[7]:.2f}',
                'jmTimegapMinor': f'{1.0 + 1.5 * u[8]:.2f}',
                'startupDelay': f'{0.3 + 0.9 * u[9]:.2f}'}
    mean = 0.75 + 0.3 * u[0]
    row = {'vClass': cls, 'length': f'{length}', 'width': f'{width}', 'height': f'{height}',
           'maxSpeed': f'{vmax}', 'emergencyDecel': '9.0',
           'speedFactor': f'normc({mean:.3f},{0.03 + 0.07 * u[1]:.3f},0.5,1.25)',
           'accel': f'{accel * (0.5 + 0.7 * u[2]):.2f}',
           'decel': f'{decel * (0.6 + 0.4 * u[3]):.2f}',
           'sigma': f'{0.2 + 0.5 * u[4]:.2f}', 'tau': f'{1.0 + 1.0 * u[5]:.2f}',
           'minGap': f'{1.5 + 2.0 * u[6]:.2f}', 'impatience': f'{0.5 * u[7]:.2f}',
           'lcSpeedGain': f'{0.5 + 2.0 * u[8]:.2f}', 'lcCooperative': f'{0.3 + 0.7 * u[9]:.2f}',
           'jmTimegapMinor': f'{1.0 + 2.0 * u[10]:.2f}',
           'jmSigmaMinor': f'{0.3 + 0.5 * u[11]:.2f}',
           'jmStoplineGap': f'{0.5 + 2.0 * u[12]:.2f}',
           'startupDelay': f'{0.4 + 1.2 * u[13]:.2f}'}
    if u[14] < 0.15:
        row['jmDriveAfterRedTime'] = f'{1.0 + 1.0 * u[15]:.2f}'
        row['jmDriveAfterYellowTime'] = f'{1.0 + 2.0 * u[15]:.2f}'
    if u[15] < 0.6:
        row['carFollowModel'] = 'IDM'
    row['sigmaStep'] = f'{CITY_SIGMA_STEP_S:g}'
    return row


def driver_types_xml(network: str, seed: int) -> str:
    """An additional file that defines each of the network's route-file vType ids as a
    distribution of :data:`N_DRIVERS` drivers drawn for this run."""
    rng = np.random.default_rng([int(seed), 2002])
    lines = ['<additional>']
    for type_id, kind in NETWORKS[network].types:
        lines.append(f'  <vTypeDistribution id="{type_id}">')
        for j in range(N_DRIVERS):
            attrs = ' '.join(f'{k}="{v}"' for k, v in driver_attrs(kind, rng).items())
            lines.append(f'    <vType id="{type_id}__d{j}" probability="1" {attrs}/>')
        lines.append('  </vTypeDistribution>')
    lines.append('</additional>')
    return '\n'.join(lines) + '\n'


def run_scale(network: str, seed: int) -> float:
    """The demand factor of a run (seeded), 2 decimals."""
    rng = np.random.default_rng([int(seed), 2004])
    return round(float(rng.uniform(*NETWORKS[network].scale)), 2)


def run_begin(network: str, seed: int, total_s: float) -> float:
    """Start of a run inside the demand's window (seeded), on the 1 s grid."""
    d0, d1 = NETWORKS[network].demand_s
    span = max(0.0, d1 - d0 - total_s)
    rng = np.random.default_rng([int(seed), 2003])
    return float(d0 + math.floor(rng.uniform(0.0, span)))


def main(argv=None) -> int:
    """``python -m copad_sim.city [NETWORK ...] [--markdown]``: list the junctions."""
    import argparse
    import sys
    from collections import Counter

    ap = argparse.ArgumentParser(prog='python -m copad_sim.city',
                                 description='List the junctions (>= 3 neighbouring nodes) of '
                                             'the vendored city networks with their type.')
    ap.add_argument('networks', nargs='*', help=f'networks (default all: {", ".join(NETWORKS)})')
    ap.add_argument('--counts', action='store_true', help='only the counts per type')
    args = ap.parse_args(argv)
    bad = [n for n in args.networks if n not in NETWORKS]
    if bad:
        ap.error(f'unknown network(s) {", ".join(bad)}; known: {", ".join(NETWORKS)}')
    try:
        for name in args.networks or NETWORKS:
            js = list_junctions(name)
            c = Counter(j.kind for j in js)
            print(f'{name} ({NETWORKS[name].city}): {len(js)} junctions: ' +
                  ', '.join(f'{k} {v}' for k, v in sorted(c.items())))
            if not args.counts:
                for j in js:
                    print(f'  {j.key}\t{j.kind}\t{j.arms} arms\tmap {j.map_number}')
    except CityDataError as exc:
        print(f'copad-sim: {exc}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
