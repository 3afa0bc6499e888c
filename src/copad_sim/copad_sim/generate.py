"""Plan simulation runs, cut them into scenes and write the dataset.

A *run* simulates one junction for ``warmup_s + n_windows * stride_s`` seconds (after the warm-up
the network is full) and yields one candidate scene per window (windows start every ``stride_s``).
Runs are numbered per split; run r of split s uses junction ``junctions[r % len(junctions)]`` and
seeds derived from (seed, split, r) only, and window w of it draws its sensor noise from
(seed, split, r, w). The demand of a shorter run is a prefix of that of a longer one
(:mod:`copad_sim.demand`), so the result depends on the seed and the requested counts only, never
on the number of worker processes: same seed -> byte-identical files.

Candidate windows without an AV or a target are skipped; runs are added in rounds until each split
has its count. Scene ids are numeric strings, unique over the dataset: train 10000, 10001, ...,
then val continuing the count.

A city junction that cannot give a scene is skipped (profile 'city'): one without a lane open to
cars near its centre before anything runs (:func:`copad_sim.city.no_car_lane_reason`), one whose
first :data:`CITY_DEAD_RUNS` runs (at least :data:`CITY_MIN_WINDOWS` windows) gave no valid
scene after them. Its runs are left out (their run numbers stay unused, so the other junctions'
runs are the same as without it) and the rotation goes on over the others; the generation stops
with :class:`GenerationError` only when no junction is left. The summary of :func:`generate`
names the skipped junctions with the reason (``skipped_junctions``).
"""
from __future__ import annotations

import atexit
import math
import multiprocessing as mp
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from copad_dataset.scene import Scene

from .demand import (DENSE_DEMAND, NORMAL_DEMAND, REALISTIC_DEMAND, REALISTIC_DENSE_DEMAND,
                     DemandConfig, write_routes)
from .junctions import JUNCTIONS as JUNCTIONS_BY_NAME
from .junctions import PROFILES, build_network, get_junction
from . import city as city_mod
from .map_export import MapExport, export_map, write_scene
from .scenes import SceneConfig, build_scene, why_no_scene
from .simulate import REALISTIC_SUMO_OPTIONS, STEP_S, run_simulation

SPLITS = ('train', 'val')
_SPLIT_CODE = {'train': 1, 'val': 2}
#: Fewest windows of a city run (unless fewer are asked for).
CITY_MIN_WINDOWS = 6
#: A city junction whose first runs, this many and at least CITY_MIN_WINDOWS windows, gave no
#: valid scene is skipped for the rest of the generation.
CITY_DEAD_RUNS = 2
#: A city junction is skipped before anything runs when no lane open to cars passes this much
#: farther than ``SceneConfig.av_cross_radius_m`` from its centre [m].
CITY_LANE_MARGIN_M = 5.0
#: First scene id (ids are numeric strings counting up from here over all splits).
FIRST_SCENE_ID = 10000
#: Unix-like start time of the timestamps [s]; each run gets its own hour.
BASE_TIME_S = 1626000000


#: Every profile: the hand-drawn ones and 'city'.
ALL_PROFILES = (*PROFILES, 'city')


@dataclass(frozen=True)
class GenerateConfig:
    seed: int = 0
    #: 'realistic' (varied junctions, heterogeneous drivers, kerb stops, platoons), 'legacy'
    #: (the first version's junctions and demand, byte for byte) or 'city' (junctions of the
    #: vendored real city networks, :mod:`copad_sim.city`; its ``junctions`` may also name
    #: hand-drawn junctions, which then get the realistic demand).
    profile: str = 'realistic'
    #: Junction names; empty: the profile's junctions.
    junctions: tuple[str, ...] = ()
    dense: bool = False
    scene: SceneConfig = field(default_factory=SceneConfig)
    warmup_s: float = 60.0
    stride_s: float = 10.0
    windows_per_run: int = 12
    #: Warm-up of a city run [s]: the whole network starts empty.
    city_warmup_s: float = city_mod.CITY_WARMUP_S

    def __post_init__(self):
        if self.profile not in ALL_PROFILES:
            raise ValueError(f'unknown profile {self.profile!r}; known: {", ".join(ALL_PROFILES)}')
        if self.profile == 'city':
            # Cities, networks and profile names expand to their junctions (city files are
            # checked here, before anything runs: CityDataError names a bad file).
            names = self.junctions or tuple(city_mod.NETWORKS)
            out = []
            for n in names:
                if n in PROFILES:
                    out += PROFILES[n]
                elif n in JUNCTIONS_BY_NAME:
                    out.append(n)
                else:
                    out += city_mod.resolve((n,))
            object.__setattr__(self, 'junctions', tuple(out))
        if not self.junctions:
            object.__setattr__(self, 'junctions', PROFILES[self.profile])

    @property
    def demand(self) -> DemandConfig:
        if self.profile == 'legacy':
            return DENSE_DEMAND if self.dense else NORMAL_DEMAND
        return REALISTIC_DENSE_DEMAND if self.dense else REALISTIC_DEMAND


class GenerationError(RuntimeError):
    """The runs give no valid scene: no junction of the list can give one (city profile), or
    three rounds in a row gave none (hand-drawn profiles). One line, for the CLI (exit 1)."""


@dataclass(frozen=True)
class RunTask:
    split: str
    run_index: int
    n_windows: int


@dataclass
class RunReport:
    """What one run's windows gave: valid scenes, and why the others were skipped
    (:func:`copad_sim.scenes.why_no_scene`)."""
    junction: str
    windows: int = 0
    scenes: int = 0
    no_traffic: int = 0
    no_av: int = 0
    no_target: int = 0


def run_seeds(seed: int, split: str, run_index: int) -> tuple[int, int]:
    """(demand seed, SUMO seed) of a run, both in [0, 2^31)."""
    seq = np.random.SeedSequence([int(seed), _SPLIT_CODE[split], int(run_index)])
    state = seq.generate_state(2)
    return int(state[0] & 0x7FFFFFFF), int(state[1] & 0x7FFFFFFF)


# Per-process cache of built networks and maps (netconvert output is identical for a spec).
_CACHE: dict[str, tuple[Path, MapExport]] = {}
_CACHE_DIR: list[str] = []


def _network(name: str) -> tuple[Path, MapExport]:
    if name not in _CACHE:
        if not _CACHE_DIR:
            d = tempfile.mkdtemp(prefix='copad_sim_')
            _CACHE_DIR.append(d)
            atexit.register(shutil.rmtree, d, True)
        spec = get_junction(name)
        net = build_network(spec, Path(_CACHE_DIR[0]) / name)
        _CACHE[name] = (net, export_map(net, spec))
    return _CACHE[name]


def _city_network(key: str):
    """(spec, rebuilt net path, MapExport) of a city junction, cached per process."""
    if key not in _CACHE:
        if not _CACHE_DIR:
            d = tempfile.mkdtemp(prefix='copad_sim_')
            _CACHE_DIR.append(d)
            atexit.register(shutil.rmtree, d, True)
        network = key.split('/', 1)[0]
        net = Path(_CACHE_DIR[0]) / f'city-{network}' / f'{network}.net.xml'
        if not net.is_file():
            net = city_mod.rebuild_network(network, net.parent)
        spec = city_mod.city_spec(key)
        snet = city_mod.read_net(network, net, internal=True)
        _CACHE[key] = (net, export_map(net, spec, radius_m=city_mod.MAP_RADIUS_M, net=snet))
    return city_mod.city_spec(key), *_CACHE[key]


def _simulate_city_run(task: RunTask, cfg: GenerateConfig, key: str,
                       report: RunReport | None = None) -> list[Scene]:
    """One run of a city junction: the whole network with its own demand from a seeded start
    time, a warm-up of ``cfg.city_warmup_s`` (default 180 s), the vehicles within
    :data:`copad_sim.city.RECORD_RADIUS_M` of the junction recorded."""
    spec, net, mexp = _city_network(key)
    network, _, node = key.partition('/')
    nw = city_mod.NETWORKS[network]
    demand_seed, sumo_seed = run_seeds(cfg.seed, task.split, task.run_index)
    stride = int(round(cfg.stride_s / STEP_S))
    warm = int(round(cfg.city_warmup_s / STEP_S))
    n_steps = warm + (task.n_windows - 1) * stride + cfg.scene.n_steps
    tls = tuple(sorted({t for links in mexp.controlled.values() for t, _, _ in links}))
    with tempfile.TemporaryDirectory(prefix='copad_run_') as tmp:
        types = Path(tmp) / 'drivers.add.xml'
        types.write_text(city_mod.driver_types_xml(network, demand_seed))
        extra = REALISTIC_SUMO_OPTIONS + (
            '--scale', f'{city_mod.run_scale(network, demand_seed):g}',
            '--additional-files', ','.join([str(types)] + [str(nw.path(a)) for a in nw.additional]))
        record = run_simulation(net, ','.join(str(nw.path(r)) for r in nw.routes), n_steps,
                                sumo_seed, pad_ends=True, speed_wander=True, extra=extra,
                                begin_s=city_mod.run_begin(network, demand_seed, n_steps * STEP_S),
                                record_from=max(0, warm - 100),
                                region=(node, city_mod.RECORD_RADIUS_M), tls_ids=tls,
                                wander=city_mod.CITY_WANDER,
                                turn_boost=city_mod.CITY_TURN_BOOST)
    return _cut_windows(task, cfg, record, mexp, spec, warm, stride, report)


def _cut_windows(task: RunTask, cfg: GenerateConfig, record, mexp, spec, warm: int,
                 stride: int, report: RunReport | None = None) -> list[Scene]:
    run_tenth = (BASE_TIME_S + _SPLIT_CODE[task.split] * 10_000_000 + task.run_index * 3600) * 10
    scenes = []
    for w in range(task.n_windows):
        start = warm + w * stride
        rng = np.random.default_rng([int(cfg.seed), _SPLIT_CODE[task.split], task.run_index, w])
        # Step k of the run is simulation time (k + 1) * 0.1 s.
        scene = build_scene(record, mexp, spec, start, run_tenth + start + 1, rng, cfg.scene,
                            split=task.split)
        if scene is not None:
            scenes.append(scene)
        elif report is not None:
            why = why_no_scene(record, spec, start, cfg.scene)
            setattr(report, why, getattr(report, why) + 1)
    if report is not None:
        report.windows += task.n_windows
        report.scenes += len(scenes)
    return scenes


def run_junction(cfg: GenerateConfig, run_index: int) -> str:
    """The junction of run ``run_index`` (of any split)."""
    return cfg.junctions[run_index % len(cfg.junctions)]


def simulate_run(task: RunTask, cfg: GenerateConfig, report: RunReport | None = None
                 ) -> list[Scene]:
    """The valid scenes of one run, in window order (scene ids still empty). ``report``, when
    given, counts the windows and why the skipped ones gave no scene."""
    name = run_junction(cfg, task.run_index)
    if city_mod.is_city_key(name):
        return _simulate_city_run(task, cfg, name, report)
    spec = get_junction(name)
    net, mexp = _network(name)
    demand_seed, sumo_seed = run_seeds(cfg.seed, task.split, task.run_index)
    stride = int(round(cfg.stride_s / STEP_S))
    warm = int(round(cfg.warmup_s / STEP_S))
    n_steps = warm + (task.n_windows - 1) * stride + cfg.scene.n_steps
    with tempfile.TemporaryDirectory(prefix='copad_run_') as tmp:
        routes = write_routes(spec, Path(tmp) / 'run.rou.xml', n_steps * STEP_S, demand_seed,
                              cfg.demand)
        record = run_simulation(net, routes, n_steps, sumo_seed,
                                pad_ends=cfg.profile != 'legacy',
                                speed_wander=cfg.profile != 'legacy',
                                extra=REALISTIC_SUMO_OPTIONS if cfg.profile != 'legacy' else ())
    return _cut_windows(task, cfg, record, mexp, spec, warm, stride, report)


def plan_round(windows: int, windows_per_run: int, n_junctions: int) -> list[int]:
    """Windows per run for one round: at most ``windows_per_run`` each, and spread over at least
    as many runs as there are junctions (when there are that many windows), so that even small
    datasets cover every junction. Sizes differ by at most one."""
    n_runs = max(math.ceil(windows / windows_per_run), min(n_junctions, windows))
    base, extra = divmod(windows, n_runs)
    return [base + (1 if k < extra else 0) for k in range(n_runs)]


def _worker(args):
    task, cfg = args
    report = RunReport(run_junction(cfg, task.run_index))
    return task, simulate_run(task, cfg, report), report


def _stage_dir(stage_root: str | os.PathLike, task: RunTask) -> Path:
    return Path(stage_root) / f'{task.split}-{task.run_index}'


def _staging_worker(args):
    """Simulate a run and write its scenes under a staging root of their own, with provisional
    ids '0', '1', ... (file contents do not depend on the scene id, only file names do)."""
    task, cfg, stage_root = args
    report = RunReport(run_junction(cfg, task.run_index))
    scenes = simulate_run(task, cfg, report)
    for k, s in enumerate(scenes):
        s.scene_id = str(k)
        write_scene(_stage_dir(stage_root, task), s)
    return task, [(str(k), s.intersect_id, _n_agents(s)) for k, s in enumerate(scenes)], report


def _n_agents(scene: Scene) -> int:
    return int(len(np.unique(scene.ground_truth.track_id))) if scene.ground_truth is not None else 0


_TALLY = ('runs', 'windows', 'valid', 'scenes', 'no_traffic', 'no_av', 'no_target')


def _dead_reason(st: dict, cfg: GenerateConfig) -> str:
    """Why a junction whose runs gave no valid scene gave none, from its tallies."""
    w = st['windows']
    of = f'{w} windows of {st["runs"]} runs'
    if st['no_traffic'] == w:
        return f'no traffic near it in {of}'
    if st['no_traffic'] + st['no_av'] == w:
        return (f'no car passed within {cfg.scene.av_cross_radius_m:g} m of its centre (no AV) '
                f'in {of}')
    parts = [f'{st[k]} {label}' for k, label in (
        ('no_traffic', 'without traffic'), ('no_av', 'without an AV'),
        ('no_target', 'with an AV but no target in its range and sight')) if st[k]]
    return f'all {of} filtered: ' + ', '.join(parts)


def _no_junction_left(split: str, cfg: GenerateConfig, skipped: dict[str, str]) -> str:
    names = list(dict.fromkeys(cfg.junctions))
    shown = '; '.join(f'{k} ({skipped[k]})' for k in names[:6])
    more = f'; and {len(names) - 6} more' if len(names) > 6 else ''
    return (f'{split}: no junction gives a valid scene, nothing written: {shown}{more}')


def _drive(cfg: GenerateConfig, counts: dict[str, int], results_of,
           first_scene_id: int = FIRST_SCENE_ID, report: dict | None = None):
    """The round logic shared by the in-memory and the staged paths.

    ``results_of(tasks)`` yields (task, items, RunReport) in task order, one item per valid
    scene of the run. Yields (split, scene id, task, item) until each split has
    ``counts[split]`` items. ``report`` (a dict) gets ``junctions`` (per junction: runs,
    windows, valid scenes, scenes used, windows without traffic / AV / target) and ``skipped``
    (city profile: junction -> why it gives no scene; their runs are left out). Raises
    GenerationError when no junction is left (city) or three rounds gave nothing (hand-drawn).
    """
    report = {} if report is None else report
    stats = report.setdefault('junctions', {})
    skipped = report.setdefault('skipped', {})
    for name in cfg.junctions:
        stats.setdefault(name, dict.fromkeys(_TALLY, 0))
    city = cfg.profile == 'city'
    if city:
        radius = cfg.scene.av_cross_radius_m + CITY_LANE_MARGIN_M
        for name in dict.fromkeys(cfg.junctions):
            if city_mod.is_city_key(name) and name not in skipped:
                why = city_mod.no_car_lane_reason(name, radius)
                if why:
                    skipped[name] = why
    next_id = int(first_scene_id)
    for split in SPLITS:
        need = int(counts.get(split, 0))
        run_index = 0
        got = 0
        empty_rounds = 0
        while got < need:
            n_live = sum(n not in skipped for n in cfg.junctions)
            if not n_live:
                raise GenerationError(_no_junction_left(split, cfg, skipped))
            # Plan this round from what is missing only (not from the worker count), asking for
            # ~25 % spare windows because some are skipped.
            want = need - got + max(1, math.ceil(0.25 * (need - got)))
            tasks = []
            n_junctions = len(cfg.junctions)
            if city:
                # A city run simulates a whole network after a long warm-up: at least
                # CITY_MIN_WINDOWS windows per run (the rotation over the junctions goes on
                # over the rounds).
                n_junctions = min(n_junctions, max(1, want // CITY_MIN_WINDOWS))
            for n in plan_round(want, cfg.windows_per_run, n_junctions):
                tasks.append(RunTask(split, run_index, n))
                run_index += 1
            # The runs of skipped junctions are left out; the others keep their run numbers
            # (seeds), so their scenes are those they would be without the skipped junctions.
            tasks = [t for t in tasks if run_junction(cfg, t.run_index) not in skipped]
            if not tasks:
                continue
            got_before = got
            for task, items, rep in results_of(tasks):
                st = stats[rep.junction]
                st['runs'] += 1
                st['valid'] += len(items)
                for k in ('windows', 'no_traffic', 'no_av', 'no_target'):
                    st[k] += getattr(rep, k)
                for item in items[:max(0, need - got)]:
                    yield split, str(next_id), task, item
                    next_id += 1
                    got += 1
                    st['scenes'] += 1
                if (city and not st['valid'] and st['runs'] >= CITY_DEAD_RUNS
                        and st['windows'] >= CITY_MIN_WINDOWS and rep.junction not in skipped):
                    skipped[rep.junction] = _dead_reason(st, cfg)
            empty_rounds = empty_rounds + 1 if got == got_before else 0
            if not city and empty_rounds >= 3:
                raise GenerationError(f'{split}: three rounds of runs gave no valid scene '
                                      '(no AV crossing the junction or no target agent)')
            left = [n for n in dict.fromkeys(cfg.junctions) if n not in skipped]
            if (city and left and all(stats[n]['valid'] for n in left)
                    and empty_rounds >= 3 * len(left)):
                # Every junction left gave scenes before (so none is skipped), but none in this
                # many rounds. (The others are skipped after their runs; with none left, the
                # next round says so.)
                raise GenerationError(f'{split}: {empty_rounds} rounds of runs in a row gave no '
                                      f'valid scene, nothing written (junctions: '
                                      f'{", ".join(left)})')


def _pool(workers: int):
    # libsumo holds one simulation per process, so workers are fresh processes.
    return mp.get_context('spawn').Pool(workers)


def iter_scenes(cfg: GenerateConfig, counts: dict[str, int], workers: int = 1,
                first_scene_id: int = FIRST_SCENE_ID, report: dict | None = None):
    """Yield (split, scene) in memory until each split has ``counts[split]`` scenes, ids
    assigned. The scenes do not depend on ``workers``. ``report``: see :func:`_drive`."""
    pool = _pool(workers) if workers > 1 else None
    try:
        def results_of(tasks):
            args = [(t, cfg) for t in tasks]
            return pool.imap(_worker, args) if pool is not None else map(_worker, args)

        for split, sid, _task, scene in _drive(cfg, counts, results_of, first_scene_id,
                                               report):
            scene.scene_id = sid
            yield split, scene
    finally:
        if pool is not None:
            pool.terminate()
            pool.join()


def _move_staged(stage: Path, out: Path, split: str, tmp_id: str, sid: str,
                 intersect_id: str) -> None:
    """Move one staged scene's files to their final names (and its map if not there yet)."""
    from copad_dataset.layout import VIEW_DIRS, ground_truth_csv, map_json, traffic_light_csv, \
        view_csv

    pairs = [(view_csv(stage, v, split, tmp_id), view_csv(out, v, split, sid)) for v in VIEW_DIRS]
    pairs += [(ground_truth_csv(stage, split, tmp_id), ground_truth_csv(out, split, sid)),
              (traffic_light_csv(stage, split, tmp_id), traffic_light_csv(out, split, sid))]
    for src, dst in pairs:
        if src.is_file():
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(src, dst)
    src_map, dst_map = map_json(stage, intersect_id), map_json(out, intersect_id)
    if src_map.is_file() and not dst_map.is_file():
        dst_map.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src_map, dst_map)


def generate(out: str | os.PathLike, cfg: GenerateConfig, n_train: int, n_val: int,
             workers: int = 1, progress: bool = True,
             first_scene_id: int = FIRST_SCENE_ID) -> dict:
    """Write ``n_train`` + ``n_val`` scenes under ``out`` (the V2X-Seq-TFD root).

    With one worker the scenes are written as they come. With several, each worker process also
    writes its scenes (writing costs about as much as simulating) into a staging folder under
    ``out``, and this process moves them to their final ids; the files are the same either way.
    ``first_scene_id`` lets a second seed add scenes to an existing root (ids first_scene_id,
    first_scene_id + 1, ...); an id whose files exist already is refused before anything runs.
    Returns a summary: scenes per split, seconds, scenes/s, agents per scene (ground truth),
    scenes per junction (``junction_scenes``) and the junctions skipped because they give no
    scene, with the reason (``skipped_junctions``, city profile; GenerationError when none is
    left, and then nothing is written).
    """
    out = Path(out)
    counts = {'train': n_train, 'val': n_val}
    total = n_train + n_val
    _refuse_existing_ids(out, int(first_scene_id), total)
    if cfg.profile == 'city' or any(city_mod.is_city_key(n) for n in cfg.junctions):
        # City runs read files from outside (a bad one can fail mid-run) and can run out of
        # junctions that give scenes: everything is written under a staging folder first and
        # moved into ``out`` only when all scenes are done.
        created = not out.exists()
        out.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix='.copad-sim-city-', dir=out))
        try:
            summary = _generate(staging, cfg, counts, workers, progress, first_scene_id)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            if created:
                shutil.rmtree(out, ignore_errors=True)
            raise
        _merge_tree(staging, out)
        shutil.rmtree(staging, ignore_errors=True)
        return summary
    return _generate(out, cfg, counts, workers, progress, first_scene_id)


def _merge_tree(src: Path, dst: Path) -> None:
    """Move every file under ``src`` to the same relative path under ``dst`` (a map that exists
    there already is kept: maps are the same for the same junction)."""
    for p in sorted(src.rglob('*')):
        if p.is_file():
            q = dst / p.relative_to(src)
            if q.name.endswith('.json') and q.is_file():
                continue
            q.parent.mkdir(parents=True, exist_ok=True)
            os.replace(p, q)


def _generate(out: Path, cfg: GenerateConfig, counts: dict, workers: int, progress: bool,
              first_scene_id: int) -> dict:
    from tqdm import tqdm

    total = sum(counts.values())
    t0 = time.perf_counter()
    agents = []
    done = {s: 0 for s in SPLITS}
    report: dict = {}
    with tqdm(total=total, unit='scene', disable=not progress, desc='copad-sim') as bar:
        if workers <= 1:
            for split, scene in iter_scenes(cfg, counts, first_scene_id=first_scene_id,
                                            report=report):
                write_scene(out, scene)
                done[split] += 1
                agents.append(_n_agents(scene))
                bar.update(1)
        else:
            out.mkdir(parents=True, exist_ok=True)
            stage_root = Path(tempfile.mkdtemp(prefix='.copad-sim-staging-', dir=out))
            pool = _pool(workers)
            try:
                def results_of(tasks):
                    return pool.imap(_staging_worker, [(t, cfg, stage_root) for t in tasks])

                for split, sid, task, (tmp_id, intersect_id, n) in _drive(
                        cfg, counts, results_of, first_scene_id, report):
                    _move_staged(_stage_dir(stage_root, task), out, split, tmp_id, sid,
                                 intersect_id)
                    done[split] += 1
                    agents.append(n)
                    bar.update(1)
            finally:
                pool.terminate()
                pool.join()
                shutil.rmtree(stage_root, ignore_errors=True)
    if total:        # marks the ground truth as copad-sim's (copad-eval's label)
        from copad_dataset.layout import write_sim_marker
        write_sim_marker(out)
    dt = time.perf_counter() - t0
    return {'scenes': done, 'seconds': dt, 'scenes_per_s': total / dt if dt > 0 else float('inf'),
            'mean_agents': float(np.mean(agents)) if agents else 0.0,
            'min_agents': int(min(agents)) if agents else 0,
            'max_agents': int(max(agents)) if agents else 0,
            'junction_scenes': {k: v['scenes'] for k, v in report.get('junctions', {}).items()},
            'junctions': report.get('junctions', {}),
            'skipped_junctions': dict(report.get('skipped', {}))}


def _refuse_existing_ids(out: Path, first: int, count: int) -> None:
    """Raise FileExistsError if a scene id in [first, first + count) has files under ``out``
    (in either split), so adding a seed never overwrites scenes of another."""
    from copad_dataset.layout import list_scenes, view_csv, view_dir

    for split in SPLITS:
        if not view_dir(out, 'vehicle', split).is_dir():
            continue
        ids = [int(i) for i in list_scenes(out, split) if i.isdigit()]
        clash = [i for i in ids if first <= i < first + count]
        if clash:
            raise FileExistsError(
                f'{view_csv(out, "vehicle", split, str(clash[0]))}: scene id {clash[0]} exists '
                f'already; choose --first-scene-id past the ids of {split} (e.g. {max(ids) + 1})')


def with_ranges(cfg: GenerateConfig, av_range: float, rsu_range: float) -> GenerateConfig:
    """``cfg`` with other sensor ranges [m]."""
    sc = cfg.scene
    return replace(cfg, scene=replace(sc, av=replace(sc.av, range_m=float(av_range)),
                                      rsu=replace(sc.rsu, range_m=float(rsu_range))))
