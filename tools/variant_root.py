#!/usr/bin/env python3
"""A twin of a V2X-Seq-TFD root (the same scenes, symlinks) for the issue-22 baselines:

    tools/variant_root.py SRC DST --vehicle-only [--split val]
    tools/variant_root.py SRC DST --lanelet2 [--centerline midline] [--attributes geometry]
    tools/variant_root.py SRC DST [--lanelet2] --strip-attributes [--keep-control]

- ``--vehicle-only``: the vehicle view alone (traffic lights, ground truth and maps as SRC's):
  what ``copad-eval`` scores as vehicle-only, offline or ``--histories online`` (the same as
  ``tools/eval_by_junction.py``'s vehicle-only roots).
- ``--lanelet2`` (issue 22 item 2c, another map source): every view of SRC, but each map
  ``maps/hdmap<N>.json`` written as Lanelet2 OSM (``copad-map convert``, projector Local, the
  default lane width) and read back through copad_map's Lanelet2 reader with the centerlines
  the midlines of the lane bounds and the turn / intersection attributes recomputed from the
  geometry (``--centerline midline --attributes geometry``); lane ids survive, so traffic
  lights still bind. DST/maps_osm keeps the OSM files.
- ``--strip-attributes`` (item 2c, the attributes a real map may lack left out): every view of
  SRC, each map read (copad_dataset's ``read_hdmap``) and written back (``write_hdmap``, the
  exporter's own writer) with every lane's ``turn_direction`` NONE, ``is_intersection`` false and
  ``has_traffic_control`` false, all else as it was (centerlines, lane types, topology,
  neighbours, stop lines, crosswalks). Alone: the exporter's geometry without its attributes;
  with ``--lanelet2``: the Lanelet2 read-back maps, then stripped. ``--keep-control``: leave
  ``has_traffic_control`` as it was (a Lanelet2 map that has its traffic-light / stop / yield
  regulatory elements but no turn or intersection tags). Light states are kept: they
  are the scene's traffic-light rows (the V2X signal-phase stream, bound by lane id, which
  survives), not an attribute of the map, so leaving them out would test a lost signal stream,
  not a sparser map.

Exit 0 done, 1 a map failed to convert, 2 usage / missing input / DST exists.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / 'tools'))
from eval_by_junction import C, VIEWS, link_root  # noqa: E402


def strip_attributes(src: Path, dst: Path, keep_control: bool = False) -> int:
    """Write the map ``src`` to ``dst`` (may be the same file) with every lane's turn direction
    NONE and is_intersection / has_traffic_control (unless ``keep_control``) false; returns the
    number of lanes that carried any of them."""
    from copad_dataset.reader import read_hdmap
    from copad_dataset.writer import write_hdmap
    hd = read_hdmap(src)
    n = 0
    for lane in hd.lanes.values():
        n += bool(lane.is_intersection or lane.has_traffic_control
                  or str(lane.turn_direction).upper() != 'NONE')
        lane.turn_direction, lane.is_intersection = 'NONE', False
        if not keep_control:
            lane.has_traffic_control = False
    write_hdmap(dst, hd)
    return n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('src', type=Path)
    ap.add_argument('dst', type=Path)
    ap.add_argument('--split', default='val')
    g = ap.add_mutually_exclusive_group()
    g.add_argument('--vehicle-only', action='store_true')
    g.add_argument('--lanelet2', action='store_true')
    ap.add_argument('--strip-attributes', action='store_true',
                    help='maps without turn direction / intersection / traffic control (alone or '
                         'with --lanelet2)')
    ap.add_argument('--keep-control', action='store_true',
                    help='--strip-attributes: keep has_traffic_control')
    ap.add_argument('--centerline', default='midline', choices=('auto', 'midline'))
    ap.add_argument('--attributes', default='geometry', choices=('auto', 'map', 'geometry'))
    args = ap.parse_args(argv)
    if not (args.vehicle_only or args.lanelet2 or args.strip_attributes):
        ap.error('one of --vehicle-only, --lanelet2, --strip-attributes is required')
    if args.keep_control and not args.strip_attributes:
        ap.error('--keep-control goes with --strip-attributes')
    if args.vehicle_only and args.strip_attributes:
        ap.error('--strip-attributes goes with --lanelet2 or alone, not with --vehicle-only')
    src = args.src.resolve()
    veh = src / C / VIEWS[0] / args.split / 'data'
    if not veh.is_dir():
        print(f'variant_root: {veh}: no such folder', file=sys.stderr)
        return 2
    if args.dst.exists():
        print(f'variant_root: {args.dst}: exists', file=sys.stderr)
        return 2
    ids = sorted(p.stem for p in veh.glob('*.csv'))
    if args.vehicle_only:
        link_root(src, args.dst, args.split, ids, VIEWS[:1])
        print(f'{args.dst}: {len(ids)} scenes, vehicle view only')
        return 0
    views = tuple(v for v in VIEWS if (src / C / v / args.split / 'data').is_dir())
    link_root(src, args.dst, args.split, ids, views)
    (args.dst / 'maps').unlink()
    maps, osm = args.dst / 'maps', args.dst / 'maps_osm'
    maps.mkdir()
    if not args.lanelet2:
        n = 0
        for m in sorted((src / 'maps').glob('hdmap*.json')):
            try:
                strip_attributes(m, maps / m.name, args.keep_control)
            except Exception as e:  # noqa: BLE001 - a bad map: one line naming it
                print(f'variant_root: {m}: {type(e).__name__}: {e}', file=sys.stderr)
                return 1
            n += 1
        print(f'{args.dst}: {len(ids)} scenes, {n} maps with the lane attributes left out'
              + (' (traffic control kept)' if args.keep_control else ''))
        return 0
    osm.mkdir()
    cm = str(ROOT / '.venv/bin/copad-map')
    n = 0
    for m in sorted((src / 'maps').glob('hdmap*.json')):
        o = osm / f'{m.stem}.osm'
        for cmd in ([cm, 'convert', str(m), str(o)],
                    [cm, 'convert', str(o), str(maps / m.name), '--centerline', args.centerline,
                     '--attributes', args.attributes]):
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode:
                print(f'variant_root: {m}: {" ".join(cmd[1:2])} failed: {r.stderr.strip()}',
                      file=sys.stderr)
                return 1
        if args.strip_attributes:
            try:
                strip_attributes(maps / m.name, maps / m.name, args.keep_control)
            except Exception as e:  # noqa: BLE001
                print(f'variant_root: {maps / m.name}: {type(e).__name__}: {e}', file=sys.stderr)
                return 1
        n += 1
    print(f'{args.dst}: {len(ids)} scenes, {n} maps round-tripped through Lanelet2 '
          f'(centerline {args.centerline}, attributes '
          f'{"left out" if args.strip_attributes else args.attributes})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
