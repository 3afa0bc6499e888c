"""Run SUMO (libsumo, 0.1 s steps) and record every vehicle, person and traffic light.

What is recorded is already in the dataset's conventions: box centre (not SUMO's front bumper) in
the network's local frame [m], heading [rad, CCW from +x], speed [m/s]. Rows are kept sparse (one
row per agent per step) because a run holds thousands of agents but only ~100 at a time.

libsumo is one simulation per process: :func:`run_simulation` must not be called concurrently in
one process (use processes for parallel runs).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .conventions import front_to_centre, sumo_angle_to_theta
from .junctions import sumo_bin
from .smoothing import (PERSON_JUMP_THRESHOLD_M, PERSON_RAMP_STEPS, repair_jumps, smooth_heading,
                        smooth_path, smooth_person)

STEP_S = 0.1
#: SUMO's pedestrian model. 'striping' lets persons wait at red crossings and avoid each other
#: ('nonInteracting' ignores the signals); its artefacts are repaired in :mod:`copad_sim.smoothing`.
PED_MODEL = 'striping'


@dataclass
class TlsProgram:
    """The static program of one traffic light and what each link index controls."""

    tls_id: str
    durations: np.ndarray                     # (P,) phase durations [s]
    states: list[str]                         # (P,) SUMO state strings, one char per link
    links: list[list[tuple[str, str, str]]]   # per link index: [(in_lane, out_lane, via_lane)]


@dataclass
class SimRecord:
    """Everything a run produced. Step k (0-based) is simulation time ``(k + 1) * STEP_S``."""

    n_steps: int
    agent_id: np.ndarray      # (A,) str, SUMO id ('v<k>' vehicles, 'p<k>' persons)
    vclass: np.ndarray        # (A,) str, SUMO vClass
    size: np.ndarray          # (A, 3) length, width, height [m]
    row_step: np.ndarray      # (R,) int32 step index
    row_agent: np.ndarray     # (R,) int32 index into agent_id
    row_xy: np.ndarray        # (R, 2) box centre, local network frame [m]
    row_heading: np.ndarray   # (R,) [rad, CCW from +x]
    row_speed: np.ndarray     # (R,) [m/s]
    tls: list[TlsProgram] = field(default_factory=list)
    tls_phase: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.int32))  # (T, L)
    tls_remain: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (T, L) [s] to switch
    #: (R, 2) velocity of the smoothed box centre [m/s] (realistic profile: ``pad_ends``); None:
    #: the dataset velocity is the speed along the heading. A long vehicle's centre does not move
    #: along its heading in a turn (the bus's rear axle cuts the corner).
    row_velocity: np.ndarray | None = None
    #: SUMO ids of the vehicles whose straight trip was turned at the junction (``turn_boost``).
    turned: tuple[str, ...] = ()

    @property
    def times(self) -> np.ndarray:
        """(T,) simulation time of each step [s]."""
        return STEP_S * (np.arange(self.n_steps) + 1)


#: Extra SUMO options of the realistic profile. Unsignalised junctions with no teleporting can
#: deadlock (two minor-road left turns and a main-road vehicle each waiting for another, for
#: minutes): drivers grow impatient after 30 s of waiting (accepting smaller gaps, which makes
#: foes brake), and a vehicle standing in a junction for 10 s is no longer waited for.
REALISTIC_SUMO_OPTIONS = ('--time-to-impatience', '30', '--ignore-junction-blocker', '10')


def sumo_command(net: str | os.PathLike, routes: str | os.PathLike, end_s: float,
                 seed: int, extra: tuple[str, ...] = (), begin_s: float = 0.0) -> list[str]:
    """The SUMO command line of a run (libsumo takes the same arguments as the binary).
    ``routes``: one path or several joined by commas; ``begin_s``: simulation start [s] (the run
    ends at ``begin_s + end_s``)."""
    begin = '0' if not begin_s else f'{begin_s:.1f}'
    return [sumo_bin('sumo'), '--net-file', str(net), '--route-files', str(routes),
            '--step-length', f'{STEP_S}', '--begin', begin, '--end', f'{begin_s + end_s:.1f}',
            '--seed', str(int(seed)),
            '--no-step-log', 'true', '--no-warnings', 'true', '--duration-log.disable', 'true',
            # Teleports and collision teleports would make agents jump: never teleport.
            '--time-to-teleport', '-1', '--collision.action', 'warn',
            # Continuous lane changes over 3 s, not SUMO's instantaneous jump to the next lane.
            '--lanechange.duration', '3',
            '--pedestrian.model', PED_MODEL, '--ignore-route-errors', 'true',
            '--xml-validation', 'never', *extra]


def run_simulation(net: str | os.PathLike, routes: str | os.PathLike, n_steps: int,
                   seed: int, pad_ends: bool = False, speed_wander: bool = False,
                   extra: tuple[str, ...] = (), begin_s: float = 0.0, record_from: int = 0,
                   region: tuple[str, float] | None = None,
                   tls_ids: tuple[str, ...] | None = None,
                   wander: tuple[float, float, float] | None = None,
                   turn_boost: float = 0.0) -> SimRecord:
    """Simulate ``n_steps`` steps of 0.1 s and record all agents and lights.

    Deterministic: the same files and seed give the same record. ``pad_ends``: smooth the first
    and last steps of each track as much as the rest (see :mod:`copad_sim.smoothing`; off in the
    legacy profile, which keeps its old output). ``speed_wander``: every vehicle's and cyclist's
    desired speed drifts (see :func:`_wander`). ``extra``: more SUMO options.

    City networks (:mod:`copad_sim.city`): ``begin_s`` starts the run inside the demand's day;
    steps before ``record_from`` are simulated but not recorded (warm-up of a whole city);
    ``region`` = (junction id, radius [m]) records only the vehicles within that radius of the
    junction (a context subscription; persons are not recorded then), and the speed drift is
    applied to those only; ``tls_ids`` records only these traffic lights; ``wander`` = (relative
    standard deviation, time constant [s], clip) of the vehicles' speed drift (default
    :data:`WANDER_STD`, :data:`WANDER_TAU_S`, :data:`WANDER_CLIP`); ``turn_boost`` (with
    ``region``): the probability that a motor vehicle planning to go straight through the
    junction turns there instead (:func:`_boost_turn`).
    """
    import libsumo as ls  # imported lazily: only the simulation needs it

    os.environ.setdefault('SUMO_HOME', str(Path(sumo_bin('sumo')).parent.parent))
    ls.start(sumo_command(net, routes, (n_steps + 1) * STEP_S, seed, extra, begin_s))
    try:
        return _record(ls, n_steps, pad_ends, seed if speed_wander else None,
                       record_from=record_from, region=region, tls_ids=tls_ids,
                       wander_params=wander, turn_boost=turn_boost)
    finally:
        ls.close()


#: Desired-speed drift (:func:`_wander`): update period [steps], time constant [s], relative
#: standard deviation and clip.
WANDER_EVERY = 10
WANDER_TAU_S = 6.0
WANDER_STD = 0.08
WANDER_CLIP = 0.2


def _wander(ls, state: dict[str, tuple[float, float]], vids: list[str],
            rng: np.random.Generator, params: tuple[float, float, float] | None = None) -> None:
    """Drift each vehicle's speed factor around the one SUMO drew at departure (an
    Ornstein-Uhlenbeck process, +-8 %, 6 s time constant): real drivers do not hold a constant
    speed, SUMO's do (so real free-flow acceleration is rarely zero, SUMO's almost always).
    ``params``: (std, time constant [s], clip) instead of the module's."""
    std, tau, clip = params or (WANDER_STD, WANDER_TAU_S, WANDER_CLIP)
    a = float(np.exp(-WANDER_EVERY * STEP_S / tau))
    noise = rng.standard_normal(len(vids)) * std * float(np.sqrt(1.0 - a * a))
    for vid, n in zip(vids, noise.tolist()):
        base, x = state.get(vid) or (ls.vehicle.getSpeedFactor(vid), 0.0)
        x = min(max(a * x + n, -clip), clip)
        state[vid] = (base, x)
        ls.vehicle.setSpeedFactor(vid, base * (1.0 + x))


def _wander_persons(ls, state: dict[str, tuple[float, float]], pids: list[str],
                    rng: np.random.Generator) -> None:
    """The same drift for walking speeds (+-10 %): people slow down, hurry and look around."""
    a = float(np.exp(-WANDER_EVERY * STEP_S / WANDER_TAU_S))
    noise = rng.standard_normal(len(pids)) * 1.25 * WANDER_STD * float(np.sqrt(1.0 - a * a))
    for pid, n in zip(pids, noise.tolist()):
        key = 'person:' + pid
        base, x = state.get(key) or (ls.person.getMaxSpeed(pid), 0.0)
        x = min(max(a * x + n, -WANDER_CLIP), WANDER_CLIP)
        state[key] = (base, x)
        ls.person.setSpeed(pid, base * (1.0 + x))


#: Vehicle classes whose straight trips :func:`_boost_turn` may turn (cyclists do not: their
#: direct left turns deadlock with left-turning cars, see copad_sim.demand).
TURN_BOOST_CLASSES = frozenset({'passenger', 'taxi', 'private', 'delivery', 'evehicle',
                                'motorcycle', 'moped', 'ignoring'})
#: A trip is only turned while the vehicle is at least this far [m] from the junction, so that
#: it can still change to a lane with the new link (never teleporting, a vehicle stuck in the
#: wrong lane would block its road for the rest of the run).
TURN_BOOST_MIN_DIST_M = 60.0


def _boost_turn(ls, vid: str, node: str, rng: np.random.Generator) -> bool:
    """Turn a vehicle's straight trip through ``node`` into a left or right turn there, then on
    to its old destination (SUMO's router), if the vehicle's class may, it is still
    :data:`TURN_BOOST_MIN_DIST_M` away, and a turning link of its incoming edge leads to an edge
    from which the destination is reachable. True when the route was changed.

    Why: the vendored cities' demand is count-based *through* traffic over whole districts;
    at the recorded junction most trips go straight, so the roadside unit sees few turns (13-15 %
    of city vehicles turn by > 30 deg in a 10 s window, 37 % at the real junction of issue 22),
    and turns are where the forecaster misses most."""
    v = ls.vehicle
    vclass = v.getVehicleClass(vid)
    if vclass not in TURN_BOOST_CLASSES:
        return False
    route = list(v.getRoute(vid))
    i = max(v.getRouteIndex(vid), 0)
    k = next((j for j in range(i, len(route) - 1)
              if ls.edge.getToJunction(route[j]) == node), None)
    if k is None:
        return False
    e_in, e_out = route[k], route[k + 1]
    try:
        if v.getDrivingDistance(vid, e_in, ls.lane.getLength(f'{e_in}_0')) < TURN_BOOST_MIN_DIST_M:
            return False
        # 'ignoring' (Bologna's cars that ignore access restrictions) may use any lane; it
        # turns onto lanes open to passenger cars only.
        if vclass == 'ignoring':
            vclass = 'passenger'
        links = edge_links(ls, e_in, vclass)
        now = {d for e, d in links if e == e_out}
        if 's' not in now:
            return False
        turns = sorted({e for e, d in links if d in 'lrLR' and e != e_out})
        if not turns:
            return False
        rng.shuffle(turns)
        # On to the old destination, else to the nearest edge of the old route after the
        # junction that the new exit still reaches (many city trips end on a dead end behind
        # the junction), never back through the junction by the same arm.
        goals = [route[-1]] + route[len(route) - 2:k + 1:-1]
        vtype = v.getTypeID(vid)
        for e_new in turns:
            for goal in goals:
                rest = ls.simulation.findRoute(e_new, goal, vtype).edges
                if rest and rest[0] == e_new and e_in not in rest:
                    v.setRoute(vid, route[i:k + 1] + list(rest))
                    return True
        # Trips of the district demand often end just behind the junction, where the new exit
        # cannot lead: then on by a random walk out of the recorded area.
        for e_new in turns:
            rest = _walk_on(ls, e_new, vclass, rng, avoid=e_in)
            if rest:
                v.setRoute(vid, route[i:k + 1] + rest)
                return True
    except ls.TraCIException:
        return False
    return False


def edge_links(ls, edge: str, vclass: str) -> list[tuple[str, str]]:
    """(next edge, SUMO link direction 's' / 'l' / 'r' / 't' / 'L' / 'R' ...) of every link from a
    lane of ``edge`` that ``vclass`` may use to a lane it may use."""
    out = []
    for lane in range(ls.edge.getLaneNumber(edge)):
        lid = f'{edge}_{lane}'
        allowed = ls.lane.getAllowed(lid)
        if allowed and vclass not in allowed:
            continue
        for link in ls.lane.getLinks(lid):
            to_allowed = ls.lane.getAllowed(link[0])
            if not to_allowed or vclass in to_allowed:
                out.append((ls.lane.getEdgeID(link[0]), link[6]))
    return out


#: A random walk of :func:`_walk_on` ends after this many metres (beyond the recorded radius of
#: the city profile, 150 m, so the vehicle leaves the scene by driving, not by vanishing).
WALK_MIN_M = 250.0


def _walk_on(ls, edge: str, vclass: str, rng: np.random.Generator, avoid: str = '',
             tries: int = 4, max_edges: int = 60) -> list[str]:
    """Edges from ``edge`` on, each a successor of the last by a link the class may take (no
    U-turns, never ``avoid``), until :data:`WALK_MIN_M` are covered or the road ends there;
    [] when every try met ``avoid`` or a loop first."""
    def successors(e):
        return sorted({to for to, d in edge_links(ls, e, vclass) if d != 't'} - {avoid})

    for _ in range(tries):
        path, length = [edge], ls.lane.getLength(f'{edge}_0')
        while length < WALK_MIN_M and len(path) < max_edges:
            nxt = [e for e in successors(path[-1]) if e not in path]
            if not nxt:
                break
            path.append(nxt[int(rng.integers(len(nxt)))])
            length += ls.lane.getLength(f'{path[-1]}_0')
        if length >= WALK_MIN_M or not successors(path[-1]):
            return path
    return []


def _active_logic(ls, tid: str):
    """The programme a traffic light runs now (an additional file can add programmes; the
    last one loaded is the active one)."""
    logics = ls.trafficlight.getAllProgramLogics(tid)
    prog = ls.trafficlight.getProgram(tid)
    return next((lg for lg in logics if lg.programID == prog), logics[0])


def _record(ls, n_steps: int, pad_ends: bool = False, wander_seed: int | None = None,
            record_from: int = 0, region: tuple[str, float] | None = None,
            tls_ids: tuple[str, ...] | None = None,
            wander_params: tuple[float, float, float] | None = None,
            turn_boost: float = 0.0) -> SimRecord:
    var = (ls.VAR_POSITION, ls.VAR_ANGLE, ls.VAR_SPEED)
    index: dict[str, int] = {}
    ids: list[str] = []
    vcls: list[str] = []
    sizes: list[tuple[float, float, float]] = []
    steps: list[np.ndarray] = []
    agents: list[np.ndarray] = []
    vals: list[np.ndarray] = []  # per step (n, 4): front x, front y, angle [deg], speed

    all_tls = ls.trafficlight.getIDList()
    tls_ids = sorted(all_tls if tls_ids is None else set(tls_ids) & set(all_tls))
    if region is not None:
        # Rail signals (trams in Berlin) have no phases: no signal rows for them.
        tls_ids = [t for t in tls_ids if _active_logic(ls, t).phases]
    programs = []
    for tid in tls_ids:
        logic = _active_logic(ls, tid) if region is not None else \
            ls.trafficlight.getAllProgramLogics(tid)[0]
        programs.append(TlsProgram(
            tls_id=tid,
            durations=np.array([p.duration for p in logic.phases], dtype=np.float64),
            states=[p.state for p in logic.phases],
            links=[[tuple(x) for x in link] for link in ls.trafficlight.getControlledLinks(tid)]))
    tls_phase = np.zeros((n_steps, len(tls_ids)), np.int32)
    tls_remain = np.zeros((n_steps, len(tls_ids)))

    wander_rng = np.random.default_rng([int(wander_seed), 17]) if wander_seed is not None else None
    wander: dict[str, tuple[float, float]] = {}
    turn_rng = (np.random.default_rng([int(wander_seed or 0), 23])
                if turn_boost > 0 and region is not None else None)
    boosted: list[str] = []

    def register(aid: str, vclass: str, dims) -> None:
        index[aid] = len(ids)
        ids.append(aid)
        vcls.append(vclass)
        sizes.append(dims)

    if region is not None:
        ls.junction.subscribeContext(region[0], ls.CMD_GET_VEHICLE_VARIABLE, float(region[1]),
                                     var)
    for k in range(n_steps):
        ls.simulationStep()
        if k < record_from:
            continue
        now = ls.simulation.getTime()
        if region is not None:
            res = ls.junction.getContextSubscriptionResults(region[0]) or {}
            for vid in res:
                if vid not in index:
                    v = ls.vehicle
                    register(vid, v.getVehicleClass(vid),
                             (v.getLength(vid), v.getWidth(vid), v.getHeight(vid)))
                    if turn_rng is not None and turn_rng.random() < turn_boost \
                            and _boost_turn(ls, vid, region[0], turn_rng):
                        boosted.append(vid)
            if res:
                keys = sorted(res)
                rows = np.array([(*res[a][var[0]][:2], res[a][var[1]], res[a][var[2]])
                                 for a in keys], dtype=np.float64)
                steps.append(np.full(len(keys), k, np.int32))
                agents.append(np.array([index[a] for a in keys], np.int32))
                vals.append(rows)
            if wander_rng is not None and k % WANDER_EVERY == 0:
                _wander(ls, wander, sorted(res), wander_rng, wander_params)
            for j, tid in enumerate(tls_ids):
                tls_phase[k, j] = ls.trafficlight.getPhase(tid)
                tls_remain[k, j] = ls.trafficlight.getNextSwitch(tid) - now
            continue
        # Subscribe newly inserted agents; their static attributes are read once.
        for vid in ls.simulation.getDepartedIDList():
            ls.vehicle.subscribe(vid, var)
            v = ls.vehicle
            register(vid, v.getVehicleClass(vid),
                     (v.getLength(vid), v.getWidth(vid), v.getHeight(vid)))
        for pid in ls.person.getIDList():
            if pid not in index:
                ls.person.subscribe(pid, var)
                p = ls.person
                register(pid, 'pedestrian', (p.getLength(pid), p.getWidth(pid), p.getHeight(pid)))
        for res in (ls.vehicle.getAllSubscriptionResults(), ls.person.getAllSubscriptionResults()):
            if not res:
                continue
            # Sorted so the row order (and everything derived from it) is deterministic.
            keys = sorted(res)
            rows = np.array([(*res[a][var[0]][:2], res[a][var[1]], res[a][var[2]]) for a in keys],
                            dtype=np.float64)
            steps.append(np.full(len(keys), k, np.int32))
            agents.append(np.array([index[a] for a in keys], np.int32))
            vals.append(rows)
        if wander_rng is not None and k % WANDER_EVERY == 0:
            # Sorted ids, so the draws (and the run) are deterministic.
            _wander(ls, wander, sorted(ls.vehicle.getIDList()), wander_rng, wander_params)
            _wander_persons(ls, wander, sorted(ls.person.getIDList()), wander_rng)
        for j, tid in enumerate(tls_ids):
            tls_phase[k, j] = ls.trafficlight.getPhase(tid)
            tls_remain[k, j] = ls.trafficlight.getNextSwitch(tid) - now

    size = np.array(sizes, dtype=np.float64).reshape(-1, 3)
    vclass = np.array(vcls, dtype='<U24')
    row_step = np.concatenate(steps) if steps else np.zeros(0, np.int32)
    row_agent = np.concatenate(agents) if agents else np.zeros(0, np.int32)
    v = np.concatenate(vals) if vals else np.zeros((0, 4))
    xy, theta, speed, velocity = _clean_tracks(row_step, row_agent, v, size, vclass, pad_ends)
    return SimRecord(
        n_steps=n_steps,
        agent_id=np.array(ids, dtype='<U32'),
        vclass=vclass,
        size=size,
        row_step=row_step,
        row_agent=row_agent,
        row_xy=xy,
        row_heading=theta,
        row_speed=speed,
        tls=programs,
        tls_phase=tls_phase,
        tls_remain=tls_remain,
        row_velocity=velocity,
        turned=tuple(boosted),
    )


def _clean_tracks(row_step: np.ndarray, row_agent: np.ndarray, raw: np.ndarray, size: np.ndarray,
                  vclass: np.ndarray, pad_ends: bool = False
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Dataset-convention rows (centre (R, 2), theta (R,), speed (R,)) from SUMO's raw rows
    (R, 4: front x, front y, angle [deg], speed), with SUMO's artefacts repaired per track
    (see :mod:`copad_sim.smoothing`)."""
    front_theta = sumo_angle_to_theta(raw[:, 2])
    xy = np.empty((len(raw), 2))
    theta = np.empty(len(raw))
    speed = raw[:, 3].copy()
    velocity = np.zeros((len(raw), 2)) if pad_ends else None
    order = np.lexsort((row_step, row_agent))
    a_sorted, s_sorted = row_agent[order], row_step[order]
    # A track is a run of consecutive steps of one agent (an agent leaves SUMO only once).
    brk = np.nonzero((np.diff(a_sorted) != 0) | (np.diff(s_sorted) != 1))[0] + 1
    for seg in np.split(order, brk):
        if not len(seg):
            continue
        agent = row_agent[seg[0]]
        length = size[agent, 0]
        if vclass[agent] == 'pedestrian':
            # A person's box is 0.5 m long: convert with SUMO's flickering angle first, then
            # repair and smooth the centre path itself.
            centre = front_to_centre(raw[seg, :2], front_theta[seg], length)
            centre = repair_jumps(centre, front_theta[seg], speed[seg], STEP_S,
                                  threshold=PERSON_JUMP_THRESHOLD_M, ramp=PERSON_RAMP_STEPS)
            centre, th, speed[seg] = smooth_person(centre, front_theta[seg], STEP_S,
                                                   pad_ends=pad_ends)
        else:
            th = smooth_heading(front_theta[seg])
            centre = smooth_path(repair_jumps(front_to_centre(raw[seg, :2], th, length), th,
                                              speed[seg], STEP_S), pad_ends=pad_ends)
        if pad_ends and len(seg) >= 2:
            # SUMO's speed is along the lane only: in a lane change at low speed (queues) the
            # sideways motion is missing from it, and a long vehicle's centre does not move along
            # its heading in a turn. The smoothed centre path's velocity keeps the velocity
            # column consistent with the positions.
            velocity[seg] = np.gradient(centre, STEP_S, axis=0)
            speed[seg] = np.hypot(*velocity[seg].T)
        xy[seg] = centre
        theta[seg] = th
    return xy, theta, speed, velocity
