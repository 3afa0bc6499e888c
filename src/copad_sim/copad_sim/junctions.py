"""Junction networks for the synthesizer, built with SUMO's netconvert from plain node/edge XML.

Three signalised junctions, each with a sidewalk and a bike lane on every road and guessed
pedestrian crossings, so pedestrians and cyclists take part in the traffic:

- ``4way``: a cross of two straight roads. Each approach has 3 driving lanes (netconvert gives the
  rightmost right+straight, the middle straight, the leftmost a dedicated left-turn lane), each exit
  2 lanes.
- ``tee``: a T-junction; the main road (west-east) has 2 lanes each way, the minor road (south)
  2 approach lanes and 1 exit lane.
- ``skewed``: a multi-lane junction whose minor road crosses the main road at 65 degrees; the main
  road has 4 approach lanes and 3 exit lanes, the minor road 2 and 1.

Traffic-light programs are netconvert's static defaults (90 s cycle for the cross). Coordinates are
local (junction centre at (0, 0); ``--offset.disable-normalization`` keeps them so); the spec's
``offset`` moves them to large projected values like the real data's when exported.
"""
from __future__ import annotations

import math
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

#: Length of every arm, from the junction centre to its outer end [m]. Longer than the roadside
#: range (100 m) so agents appear and vanish outside both sensors' ranges.
ARM_LENGTH_M = 200.0
#: Speed limit of the roads [m/s] (50 km/h).
ROAD_SPEED = 13.89
SIDEWALK_WIDTH_M = 2.5
BIKE_LANE_WIDTH_M = 1.5
LANE_WIDTH_M = 3.5


@dataclass(frozen=True)
class Arm:
    """One road of a junction: its approach (incoming) and exit (outgoing) edges."""

    name: str          # compass-like name, also the outer node's id
    angle_deg: float   # direction from the centre to the outer end [deg, CCW from +x]
    lanes_in: int      # driving lanes towards the centre
    lanes_out: int     # driving lanes away from the centre
    weight: float      # relative traffic volume of this road (demand)

    @property
    def in_edge(self) -> str:
        return f'{self.name}2C'

    @property
    def out_edge(self) -> str:
        return f'C2{self.name}'


@dataclass(frozen=True)
class JunctionSpec:
    """A junction to simulate and how it is placed in the dataset's frame."""

    name: str
    map_number: int                 # selects maps/hdmap<N>.json
    arms: tuple[Arm, ...]
    offset: tuple[float, float]     # added to SUMO's local x, y [m]
    ground_z: float                 # ground height of the junction [m]

    @property
    def intersect_id(self) -> str:
        """The dataset's ``intersect_id`` (the number after '#' names the map file)."""
        return f'sim-{self.name}#{self.map_number}-1_po'

    @property
    def centre_node(self) -> str:
        return 'C'


JUNCTIONS: dict[str, JunctionSpec] = {
    '4way': JunctionSpec(
        name='4way', map_number=101, offset=(419850.0, 4730990.0), ground_z=18.5,
        arms=(Arm('E', 0.0, 3, 2, 1.0), Arm('N', 90.0, 3, 2, 0.8),
              Arm('W', 180.0, 3, 2, 1.0), Arm('S', 270.0, 3, 2, 0.8))),
    'tee': JunctionSpec(
        name='tee', map_number=102, offset=(420630.0, 4731520.0), ground_z=19.2,
        arms=(Arm('E', 0.0, 2, 2, 1.3), Arm('W', 180.0, 2, 2, 1.3),
              Arm('S', 270.0, 2, 1, 0.6))),
    'skewed': JunctionSpec(
        name='skewed', map_number=103, offset=(418910.0, 4729740.0), ground_z=17.8,
        arms=(Arm('E', 0.0, 4, 3, 1.2), Arm('N', 65.0, 2, 1, 0.5),
              Arm('W', 180.0, 4, 3, 1.2), Arm('S', 245.0, 2, 1, 0.5))),
}


def get_junction(name: str) -> JunctionSpec:
    try:
        return JUNCTIONS[name]
    except KeyError:
        raise ValueError(f'unknown junction {name!r}; known: {", ".join(JUNCTIONS)}') from None


def sumo_bin(tool: str) -> str:
    """Path of a SUMO binary (netconvert, sumo, ...) of the installed eclipse-sumo package."""
    import sumo  # the eclipse-sumo wheel; imported lazily so the module loads without it
    return os.path.join(sumo.SUMO_HOME, 'bin', tool)


def nodes_xml(spec: JunctionSpec) -> str:
    """Plain node XML: the signalised centre and one outer node per arm."""
    lines = ['<nodes>', '  <node id="C" x="0.00" y="0.00" type="traffic_light"/>']
    for arm in spec.arms:
        a = math.radians(arm.angle_deg)
        x, y = ARM_LENGTH_M * math.cos(a), ARM_LENGTH_M * math.sin(a)
        lines.append(f'  <node id={quoteattr(arm.name)} x="{x:.2f}" y="{y:.2f}" type="priority"/>')
    lines.append('</nodes>')
    return '\n'.join(lines) + '\n'


def edges_xml(spec: JunctionSpec) -> str:
    """Plain edge XML: per arm an approach and an exit edge, each with a sidewalk and a bike lane
    (netconvert adds them as lanes 0 and 1, the driving lanes follow)."""
    common = (f'speed="{ROAD_SPEED}" sidewalkWidth="{SIDEWALK_WIDTH_M}" '
              f'bikeLaneWidth="{BIKE_LANE_WIDTH_M}" width="{LANE_WIDTH_M}"')
    lines = ['<edges>']
    for arm in spec.arms:
        prio = int(round(10 * arm.weight))
        lines.append(f'  <edge id={quoteattr(arm.in_edge)} from={quoteattr(arm.name)} to="C" '
                     f'numLanes="{arm.lanes_in}" priority="{prio}" {common}/>')
        lines.append(f'  <edge id={quoteattr(arm.out_edge)} from="C" to={quoteattr(arm.name)} '
                     f'numLanes="{arm.lanes_out}" priority="{prio}" {common}/>')
    lines.append('</edges>')
    return '\n'.join(lines) + '\n'


def build_network(spec: JunctionSpec, folder: str | os.PathLike) -> Path:
    """Write the plain XML of ``spec`` into ``folder`` and run netconvert; returns the .net.xml.

    netconvert is deterministic for identical inputs, so the same spec gives the same network.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    nod, edg = folder / f'{spec.name}.nod.xml', folder / f'{spec.name}.edg.xml'
    net = folder / f'{spec.name}.net.xml'
    nod.write_text(nodes_xml(spec))
    edg.write_text(edges_xml(spec))
    cmd = [sumo_bin('netconvert'), '--node-files', str(nod), '--edge-files', str(edg),
           '--output-file', str(net),
           '--offset.disable-normalization', 'true',  # keep the centre at (0, 0)
           '--crossings.guess', 'true', '--walkingareas', 'true',
           '--tls.default-type', 'static',
           # U-turns only at the junction, not at the arms' dead ends (no routes use those).
           '--no-turnarounds.except-deadend', 'false', '--no-turnarounds.geometry', 'true',
           # Smooth turn shapes: SUMO moves vehicles along these polylines and the heading
           # jumps at every vertex, so more vertices mean realistic yaw rates.
           '--junctions.internal-link-detail', '20',
           '--no-warnings', 'true', '--xml-validation', 'never',
           '--seed', '1']
    env = dict(os.environ)
    env.setdefault('SUMO_HOME', str(Path(sumo_bin('netconvert')).parent.parent))
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if res.returncode != 0 or not net.is_file():
        raise RuntimeError(f'netconvert failed for junction {spec.name!r}:\n'
                           f'{res.stdout}\n{res.stderr}')
    return net
