"""copad-bag: V2X-Seq-TFD scenes -> rosbag2, replay with /clock, record. See bags/README.md.

    copad-bag convert DATASET_DIR -o OUT [--split val] [--scenes ID ...] [--infra-latency S]
                      [--storage mcap|sqlite3] [--scene-gap S] [--force] [--workers N]
    copad-bag play BAG... [--rate R] [--loop] [--start S] [--topics T ...] [--clock [HZ]]
    copad-bag record TOPIC... -o OUT [--duration S] [--type TOPIC=pkg/msg/Type ...]
    copad-bag info BAG
    copad-bag repair BAG [-o OUT]      (alias: reindex)

ROS arguments go after ``--ros-args`` (e.g. ``--ros-args -p use_sim_time:=true`` for record).
"""
from __future__ import annotations

import argparse
import logging
import sys

EPILOG = 'Topics, QoS, stamps vs bag time, scene boundaries and loops: see bags/README.md.'


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f'must be > 0: {text!r}')
    return v


def _non_negative(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None
    if not v >= 0:
        raise argparse.ArgumentTypeError(f'must be >= 0: {text!r}')
    return v


def _workers(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not an integer: {text!r}') from None
    if v < 1:
        raise argparse.ArgumentTypeError(f'must be >= 1: {text!r}')
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='copad-bag', description=__doc__.split('\n\n')[0],
                                epilog=EPILOG)
    sub = p.add_subparsers(dest='command', required=True, metavar='COMMAND')

    c = sub.add_parser('convert', help='dataset scenes -> one rosbag2', epilog=EPILOG,
                       description='Convert V2X-Seq-TFD scenes (real or synthesized) into ONE '
                                   'rosbag2 with /v2x/* topics and /clock. The bag is written '
                                   'under a temporary name and renamed to OUT when complete. '
                                   "As rosbag2 names bags: OUT without a .mcap/.db3 extension is "
                                   'the folder, holding <name>_0.mcap (-o run.mcap and -o run '
                                   'both give run/run_0.mcap).')
    c.add_argument('dataset', metavar='DATASET_DIR', help='the V2X-Seq-TFD folder')
    c.add_argument('-o', '--out', required=True, metavar='OUT',
                   help='bag folder to create (a .mcap/.db3 extension is dropped)')
    c.add_argument('--split', default='val', help='dataset split (default: val)')
    c.add_argument('--scenes', nargs='+', metavar='ID',
                   help='scene ids, in this order (default: all scenes of the split, sorted)')
    c.add_argument('--infra-latency', type=_non_negative, default=0.0, metavar='S',
                   help='V2X latency [s]: roadside frames are written this much later in bag time '
                        'than their header stamp (default: 0)')
    c.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                   help='rosbag2 storage (default: mcap)')
    c.add_argument('--compress', action='store_true',
                   help='zstd-compressed mcap chunks (smaller; any mcap reader reads them)')
    c.add_argument('--scene-gap', type=_non_negative, default=0.5, metavar='S',
                   help='bag time between the last message of a scene and the first of the next '
                        '(default: 0.5)')
    c.add_argument('--frame-id', default='map', help="header.frame_id (default: 'map')")
    c.add_argument('--strict', action='store_true',
                   help='conflicting duplicate rows are an error instead of a repair')
    c.add_argument('--force', action='store_true', help='replace OUT if it is an existing bag')
    c.add_argument('--map', metavar='MAP', default=None,
                   help="one map for every scene instead of the scenes' maps/hdmap<N>.json: a "
                        'Lanelet2 .osm, an hdmap .json or a LaneMap bag (copad-map)')
    c.add_argument('--map-projector', default=None, metavar='KIND',
                   help='Lanelet2 --map: MGRS, LocalCartesianUTM, TransverseMercator or Local '
                        '(default: map_projector_info.yaml beside the map, else Local)')
    c.add_argument('--map-origin', nargs='+', type=float, metavar='DEG',
                   help='Lanelet2 --map: projector origin LATITUDE LONGITUDE [ALTITUDE]')
    c.add_argument('--no-progress', action='store_true', help='no progress bar')
    c.add_argument('-v', '--verbose', action='store_true', help='log every dataset repair')
    c.add_argument('--workers', type=_workers, default=None, metavar='N',
                   help='processes reading and serializing scenes (default: every core); the '
                        'bag is byte-identical for any number')

    pl = sub.add_parser('play', help='publish the messages of bags on schedule', epilog=EPILOG,
                        description='Publish the recorded serialized messages with rclpy at '
                                    'their bag times (absolute deadlines from a monotonic start), '
                                    'with the recorded QoS. Ctrl-C / SIGTERM stop cleanly.')
    pl.add_argument('bags', nargs='+', metavar='BAG', help='bag folders (or .mcap/.db3 files); '
                                                           'several are merged by bag time')
    pl.add_argument('--rate', type=_positive, default=1.0, metavar='R',
                    help='playback speed factor (default: 1)')
    pl.add_argument('--loop', action='store_true',
                    help='restart at the end (stamps repeat: subscribers see a backwards jump)')
    pl.add_argument('--loops', type=int, default=None, metavar='N',
                    help='with --loop: stop after N passes')
    pl.add_argument('--start', type=_non_negative, default=0.0, metavar='S',
                    help='skip the first S seconds of bag time (latched topics still get their '
                         'last message before S)')
    pl.add_argument('--duration', type=_positive, default=None, metavar='S',
                    help='play at most S seconds of bag time per pass')
    pl.add_argument('--topics', nargs='+', metavar='TOPIC', help='play only these topics')
    pl.add_argument('--clock', nargs='?', const=10.0, default=None, type=_positive, metavar='HZ',
                    help='generate /clock from the bag time at HZ per wall second (default 10) '
                         'instead of playing the bag\'s /clock topic')
    pl.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                    help='before playing, wait until every publisher has N subscribers')
    pl.add_argument('--wait-timeout', type=_non_negative, default=10.0, metavar='S',
                    help='give up waiting for subscribers after S seconds (default: 10)')
    pl.add_argument('--delay', type=_non_negative, default=0.0, metavar='S',
                    help='sleep S seconds after creating the publishers')
    pl.add_argument('--linger', type=_non_negative, default=0.5, metavar='S',
                    help='at the end, wait up to S seconds until reliable subscribers '
                         'acknowledged the last messages (default: 0.5)')
    pl.add_argument('--summary-json', metavar='FILE', help='also write the summary as JSON')
    pl.add_argument('--progress', action='store_true', help='show a progress bar')

    r = sub.add_parser('record', help='record topics into a bag', epilog=EPILOG,
                       description='Record topics with raw subscriptions into a rosbag2 (bag '
                                   'time = receive time). Stops on Ctrl-C / SIGTERM / --duration; '
                                   'the bag appears at OUT only when complete.')
    r.add_argument('topics', nargs='+', metavar='TOPIC', help='topics to record')
    r.add_argument('-o', '--out', required=True, metavar='OUT', help='bag folder to create')
    r.add_argument('--duration', type=_positive, default=None, metavar='S',
                   help='stop after S seconds')
    r.add_argument('--type', dest='types', action='append', default=[],
                   metavar='TOPIC=pkg/msg/Type',
                   help='type of a topic (otherwise discovered from the ROS graph); repeatable')
    r.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                   help='rosbag2 storage (default: mcap)')
    r.add_argument('--force', action='store_true', help='replace OUT if it is an existing bag')
    r.add_argument('--chunk-s', type=_positive, default=None, metavar='S',
                   help='the recording reaches the disk (chunk closed + fsync, sqlite3: commit) '
                        'at least every S seconds; a crash loses at most that (default: 0.5)')

    i = sub.add_parser('info', help='topics, counts, times and scenes of a bag; whether it is '
                                    'complete', epilog=EPILOG)
    i.add_argument('bag', metavar='BAG')
    i.add_argument('--check', action='store_true',
                   help='also read (decompress) every chunk: exit 1 naming the first damaged one')
    i.add_argument('-v', '--verbose', action='store_true',
                   help='also name .mcap / .db3 files in the folder that metadata.yaml does not '
                        'list (not part of the bag, not read)')

    rp = sub.add_parser('repair', aliases=['reindex'], epilog=EPILOG,
                        help='rebuild a crashed / cut / damaged bag from its intact chunks',
                        description='Read the storage file of BAG record by record, keep every '
                                    'intact chunk and write a NEW complete bag (index, '
                                    'metadata.yaml) beside it; BAG itself is only read. Says how '
                                    'many messages it recovered and what it dropped (offsets). '
                                    "BAG may be a recorder's temporary .NAME.partial-* folder: "
                                    'the repaired bag is then NAME beside it.')
    rp.add_argument('bag', metavar='BAG', help='bag folder, storage file (.mcap / .db3) or a '
                                               "recorder's .NAME.partial-* folder")
    rp.add_argument('-o', '--out', metavar='OUT', default=None,
                    help='repaired bag folder (default: NAME for a .NAME.partial-* folder, '
                         'else BAG-repaired)')
    rp.add_argument('--force', action='store_true', help='replace OUT if it is an existing bag')
    rp.add_argument('-v', '--verbose', action='store_true',
                    help='list every dropped stretch and the messages per topic')
    return p


def _split_ros_args(argv):
    if '--ros-args' in argv:
        k = argv.index('--ros-args')
        return argv[:k], argv[k:]
    return argv, []


def _convert(a) -> int:
    from copad_dataset import cliutil
    from copad_dataset.errors import RepairReport
    from .convert import convert_dataset, default_workers
    have = set(cliutil.list_split(a.dataset, a.split))   # missing input: exit 2 before any work
    missing = [sid for sid in a.scenes or () if sid not in have]
    if missing:
        raise cliutil.UsageError(f'scene(s) {", ".join(missing)} not found in split '
                                 f'{a.split!r} of {a.dataset}')
    if not a.verbose:
        logging.getLogger('copad_dataset').setLevel(logging.ERROR)
    report = RepairReport()
    projector = None
    if a.map is not None:
        from types import SimpleNamespace

        from copad_map.cli import projector_from_args
        from copad_map.osm import MapError
        if not __import__("pathlib").Path(a.map).exists():
            raise cliutil.UsageError(f'--map {a.map}: no such file')
        try:
            projector = projector_from_args(SimpleNamespace(
                projector=a.map_projector, origin=a.map_origin, max_origin_distance_km=100.0),
                a.map)
        except (ValueError, MapError) as e:
            raise cliutil.UsageError(f'--map: {e}') from None
    res = convert_dataset(a.dataset, a.out, split=a.split, scene_ids=a.scenes,
                          map_file=a.map, map_projector=projector,
                          infra_latency_s=a.infra_latency, storage=a.storage, force=a.force,
                          scene_gap_s=a.scene_gap, frame_id=a.frame_id,
                          progress=cliutil.progress_wanted(a.no_progress), strict=a.strict,
                          report=report,
                          compress=a.compress, workers=a.workers or default_workers())
    print(f'wrote {res.out}: {len(res.scenes)} scene(s), {res.messages} messages '
          f'in {res.elapsed_s:.2f} s ({len(res.scenes) / max(res.elapsed_s, 1e-9):.1f} scenes/s)')
    for topic, n in res.counts.items():
        print(f'  {topic}: {n}')
    summary = cliutil.RunSummary(a.dataset)
    summary.add_report(report)
    print(f'dataset repairs: {summary.line(a.verbose)}')
    return 0


def _play(a, ros_args) -> int:
    from .player import PlayOptions, play
    opt = PlayOptions(rate=a.rate, loop=a.loop, start_s=a.start, duration_s=a.duration,
                      topics=a.topics, clock_hz=a.clock,
                      wait_for_subscribers=a.wait_for_subscribers,
                      wait_timeout_s=a.wait_timeout, delay_s=a.delay, linger_s=a.linger,
                      max_loops=a.loops,
                      progress=a.progress, ros_args=ros_args)
    play(a.bags, opt, summary_json=a.summary_json)
    return 0


def _record(a, ros_args) -> int:
    from .recorder import RecordOptions, parse_types, record
    try:
        types = parse_types(a.types)
    except ValueError as e:
        raise SystemExit(f'copad-bag record: error: {e}') from None
    from .bagio import CHUNK_S
    summary = record(a.topics, a.out, RecordOptions(
        storage=a.storage, force=a.force, duration_s=a.duration, types=types,
        ros_args=ros_args, chunk_s=a.chunk_s or CHUNK_S))
    if summary.error:
        print(f'copad-bag record: error: {summary.error}', file=sys.stderr)
        return 1
    return 0


def _repair(a) -> int:
    from .repair import repair
    res = repair(a.bag, a.out, force=a.force)
    print(res.text(verbose=a.verbose))
    return 0


def _info(a) -> int:
    from copad_msgs_py.dataset import ns_to_seconds
    from .mcapio import IncompleteBag
    from .reader import Bag
    try:
        bag = Bag(a.bag)
    except IncompleteBag as e:
        print(f'{a.bag}: INCOMPLETE ({e.reason}); repair it: copad-bag repair {a.bag}')
        return 1
    with bag:
        print(f'{bag.path}: {bag.message_count} messages, bag time '
              f'{ns_to_seconds(bag.start_ns):.3f} .. {ns_to_seconds(bag.end_ns):.3f} s; '
              'complete (indexed, metadata.yaml)')
        for name, meta in sorted(bag.topics.items()):
            qos = ', '.join(f'{q.reliability.name.lower()}/{q.durability.name.lower()}/'
                            f'depth {q.depth}' for q in meta.qos) or 'no QoS recorded'
            print(f'  {name} [{meta.msgtype}] {meta.count} msgs ({qos})')
        if a.verbose:
            for f in bag.ignored_files:
                print(f'  ignored {f.name}: not listed in metadata.yaml (not part of the bag)')
        for s in bag.scenes():
            print(f'  scene {s["scene_id"]} ({s["split"]}, {s["map_id"]}): bag '
                  f'{ns_to_seconds(s["bag_start_ns"]):.3f} .. {ns_to_seconds(s["bag_end_ns"]):.3f}'
                  f', stamps {ns_to_seconds(s["stamp_start_ns"]):.3f} .. '
                  f'{ns_to_seconds(s["stamp_end_ns"]):.3f}')
        if a.check:
            n = sum(1 for _ in bag.raw())
            print(f'  check: all {n} messages read back' + (
                '' if n == bag.message_count else f' (the index says {bag.message_count})'))
            if n != bag.message_count:
                return 1
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    own, ros_args = _split_ros_args(argv)
    a = build_parser().parse_args(own)
    from copad_dataset import cliutil
    from copad_dataset.errors import DatasetError

    from .bagio import BagError
    try:                 # exit codes: copad_dataset.cliutil (0 done, 1 data error, 2 usage/input)
        for bag in (a.bags if a.command == 'play' else
                    [a.bag] if a.command in ('info', 'repair', 'reindex') else []):
            cliutil.require_path(bag, 'bag')
        if a.command == 'convert':
            return _convert(a)
        if a.command == 'play':
            return _play(a, ros_args)
        if a.command == 'record':
            return _record(a, ros_args)
        if a.command in ('repair', 'reindex'):
            return _repair(a)
        return _info(a)
    except cliutil.UsageError as e:
        print(f'copad-bag {a.command}: error: {e}', file=sys.stderr)
        return cliutil.EXIT_USAGE
    except (BagError, DatasetError) as e:
        print(f'copad-bag {a.command}: error: {cliutil.one_line(e)}', file=sys.stderr)
        return cliutil.EXIT_DATA
    except KeyboardInterrupt:
        print(f'copad-bag {a.command}: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
