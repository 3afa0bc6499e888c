"""Write scenes in the exact V2X-Seq-TFD layout and formats.

Floats are written with ``repr`` (the shortest string that parses back to the same float64), so
``read(write(x)) == x`` bit for bit; timestamps on the 0.1 s grid (within 1 us) are written as the
dataset writes them, with one decimal (``1626247370.1``), so they read back as the grid value. NaN velocities are written as empty fields, as in the
dataset's fused files. Every file is written to a temporary file in the target folder and moved
into place with ``os.replace``, so a reader never sees half a file.
"""
from __future__ import annotations

import csv
import io
import json
import logging
import os
import tempfile
from os import PathLike
from pathlib import Path

import numpy as np

from .columns import COOP_EXTRA_COLUMNS, LIGHT_COLUMNS, VIEW_COLUMNS
from .layout import ground_truth_csv, map_json, traffic_light_csv, view_csv
from .scene import HDMap, Scene, TrafficLights, ViewTracks

LOGGER = logging.getLogger('copad_dataset')


def format_float(x: float) -> str:
    """Shortest round-trip text of a float64; NaN -> '' (an empty CSV field)."""
    x = float(x)
    if x != x:
        return ''
    return repr(x)


def _by_value(values: np.ndarray, fmt) -> list[str]:
    """``[fmt(v) for v in values]``, calling ``fmt`` once per distinct bit pattern (sizes, z,
    timestamps, labels repeat a lot; -0.0 and 0.0 stay distinct)."""
    v = np.ascontiguousarray(values, dtype=np.float64)
    if len(v) < 64:
        return [fmt(x) for x in v.tolist()]
    uniq, inverse = np.unique(v.view(np.int64), return_inverse=True)
    if len(uniq) > 0.7 * len(v):    # mostly distinct: the lookup would not pay
        return [fmt(x) for x in v.tolist()]
    texts = np.array([fmt(x) for x in uniq.view(np.float64).tolist()], dtype=object)
    return texts[inverse].tolist()


def _reprs(values: list[float]) -> list[str]:
    # Python floats' repr is the shortest exact form (np.float64's repr is not); map() keeps the
    # loop in C. NaN -> '' (an empty CSV field).
    texts = list(map(repr, values))
    if 'nan' in texts:
        texts = ['' if t == 'nan' else t for t in texts]
    return texts


def _float_column(values: np.ndarray, repeats: bool = True) -> list[str]:
    """Texts of a float column; ``repeats=False`` for columns whose values are mostly distinct
    (x, y, heading, velocity): no lookup attempted."""
    v = np.ascontiguousarray(values, dtype=np.float64)
    if repeats and len(v) >= 64:
        uniq, inverse = np.unique(v.view(np.int64), return_inverse=True)
        if len(uniq) <= 0.7 * len(v):    # repeated values (sizes, z): format each once
            return np.array(_reprs(uniq.view(np.float64).tolist()), dtype=object)[inverse].tolist()
    return _reprs(v.tolist())


#: A timestamp this close to the 0.1 s grid [s] is written as the grid value (the reader's
#: tolerance for text noise, ``reader._ON_GRID_S``).
ON_GRID_S = 1e-6


def format_timestamp(t: float) -> str:
    """A timestamp as the dataset writes it: on the 0.1 s grid (within 1 us), one decimal
    (``'1626000015.2'``, never ``'1626000015.1999998'``); otherwise the shortest exact text."""
    t = float(t)
    if t != t:
        return ''
    k = round(t * 10.0)
    on = k / 10.0
    if abs(t - on) <= ON_GRID_S:
        return '%.1f' % on
    return repr(t)


def _time_column(values: np.ndarray) -> list[str]:
    return _by_value(values, format_timestamp)


def _str_column(values: np.ndarray) -> list[str]:
    values = np.asarray(values)
    if values.dtype.kind == 'U':
        return values.tolist()          # already Python str
    return [str(v) for v in values.tolist()]


def _check_lengths(view: ViewTracks) -> None:
    """Core columns must all have one entry per row (zip() would silently truncate)."""
    r = len(view)
    for name in ('track_id', 'obj_type', 'sub_type', 'tag', 'position', 'size', 'heading',
                 'velocity'):
        n = len(getattr(view, name))
        if n != r:
            raise ValueError(f'ViewTracks.{name} has {n} rows but timestamp has {r}')


def _optional_str_column(values: np.ndarray, r: int, name: str) -> list[str]:
    """A cooperative-only column: empty arrays (single views) are written as '' fields."""
    if len(values) == 0:
        return [''] * r
    if len(values) != r:
        raise ValueError(f'ViewTracks.{name} has {len(values)} rows, expected {r} or 0')
    return _str_column(values)


def atomic_write_text(path: str | PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically, creating parent folders."""
    atomic_write_bytes(path, text.encode('utf-8'))


def atomic_copy(src: str | PathLike, dst: str | PathLike) -> None:
    """Copy the file ``src`` to ``dst`` byte for byte, atomically (creating parent folders;
    the kernel copies, ``shutil.copyfile``)."""
    import shutil
    _replace_atomically(dst, lambda tmp: shutil.copyfile(src, tmp))


def atomic_write_bytes(path: str | PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file + ``os.replace``)."""
    _replace_atomically(path, lambda tmp: Path(tmp).write_bytes(data))


def _replace_atomically(dst: str | PathLike, fill) -> None:
    """``fill(tmp)`` writes a temporary file beside ``dst``, which then replaces ``dst`` in one
    step (readers see the old file or the new one, never a part); the temporary file is removed
    if anything fails."""
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{dst.name}.', suffix='.tmp', dir=dst.parent)
    os.close(fd)
    try:
        fill(tmp)
        os.replace(tmp, dst)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _csv_text(header: tuple[str, ...], columns: list[list[str]]) -> str:
    """The CSV text, as ``csv.writer(lineterminator='\\n')`` writes it. Fields are joined
    directly when none needs quoting (checked by counting separators over the whole text);
    otherwise the csv module quotes them."""
    rows = len(columns[0]) if columns else 0
    if rows:
        body = '\n'.join(map(','.join, zip(*columns)))
        if (body.count(',') == (len(columns) - 1) * rows and body.count('\n') == rows - 1
                and '"' not in body and '\r' not in body and len(columns) > 1):
            return ','.join(header) + '\n' + body + '\n'
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator='\n')
    w.writerow(header)
    w.writerows(zip(*columns))
    return buf.getvalue()


def view_csv_text(view: ViewTracks, *, city: str, intersect_id: str,
                  cooperative: bool = False) -> str:
    """CSV text of one view (rows in the view's order; use ``view.sorted()`` for dataset order)."""
    _check_lengths(view)
    r = len(view)
    cols = [
        [city] * r,
        _time_column(view.timestamp),
        _str_column(view.track_id),
        _str_column(view.obj_type),
        _str_column(view.sub_type),
        _str_column(view.tag),
        _float_column(view.position[:, 0], repeats=False),
        _float_column(view.position[:, 1], repeats=False),
        _float_column(view.position[:, 2]),
        _float_column(view.size[:, 0]),
        _float_column(view.size[:, 1]),
        _float_column(view.size[:, 2]),
        _float_column(view.heading),
        _float_column(view.velocity[:, 0], repeats=False),
        _float_column(view.velocity[:, 1], repeats=False),
        [intersect_id] * r,
    ]
    header = VIEW_COLUMNS
    if cooperative:
        header = VIEW_COLUMNS + COOP_EXTRA_COLUMNS
        cols += [_optional_str_column(getattr(view, name), r, name)
                 for name in ('vic_tag', 'from_side', 'car_side_id', 'road_side_id')]
    return _csv_text(header, cols)


def write_view(path: str | PathLike, view: ViewTracks, *, city: str, intersect_id: str,
               cooperative: bool = False) -> None:
    """Write one trajectory CSV (the cooperative columns too when ``cooperative``)."""
    atomic_write_text(path, view_csv_text(view, city=city, intersect_id=intersect_id,
                                          cooperative=cooperative))


def write_traffic_lights(path: str | PathLike, lights: TrafficLights, *, city: str,
                         intersect_id: str) -> None:
    """Write one traffic-light CSV."""
    r = len(lights)
    cols = [[city] * r, _time_column(lights.timestamp), _float_column(lights.position[:, 0]),
            _float_column(lights.position[:, 1]), _float_column(lights.direction),
            _str_column(lights.lane_id)]
    for k in range(3):
        cols += [_str_column(lights.color[:, k]), _float_column(lights.remain[:, k])]
    cols.append([intersect_id] * r)
    atomic_write_text(path, _csv_text(LIGHT_COLUMNS, cols))


def hdmap_to_json(hdmap: HDMap) -> dict:
    """The map as the dataset's JSON object (LANE / STOPLINE / CROSSWALK)."""
    lanes = {}
    for lane_id, lane in hdmap.lanes.items():
        pts = np.asarray(lane.centerline, dtype=np.float64).reshape(-1, 2).tolist()
        lanes[str(lane_id)] = {
            'has_traffic_control': bool(lane.has_traffic_control),
            'lane_type': lane.lane_type,
            'turn_direction': lane.turn_direction,
            'is_intersection': bool(lane.is_intersection),
            'l_neighbor_id': lane.l_neighbor_id,
            'r_neighbor_id': lane.r_neighbor_id,
            'predecessors': [str(p) for p in lane.predecessors],
            'successors': [str(s) for s in lane.successors],
            # The dataset stores points as strings "(x, y)", not number pairs.
            'centerline': [f'({x!r}, {y!r})' for x, y in pts],
        }
    return {'LANE': lanes, 'STOPLINE': hdmap.stoplines, 'CROSSWALK': hdmap.crosswalks}


def hdmap_json_text(hdmap: HDMap) -> str:
    return json.dumps(hdmap_to_json(hdmap), indent=2, ensure_ascii=False) + '\n'


def write_hdmap(path: str | PathLike, hdmap: HDMap) -> None:
    """Write ``hdmap<N>.json`` in the dataset's format."""
    atomic_write_text(path, hdmap_json_text(hdmap))


def write_scene(root: str | PathLike, scene: Scene) -> list[Path]:
    """Write every non-None part of ``scene`` to its layout path under ``root``.

    The map is written only when the file is absent or differs (many scenes share one map; a
    differing file is overwritten with a warning). Returns the paths written.
    """
    written: list[Path] = []
    sid, split = scene.scene_id, scene.split
    meta = dict(city=scene.city, intersect_id=scene.intersect_id)
    for name, view, coop in (('vehicle', scene.vehicle, False),
                             ('infrastructure', scene.infrastructure, False),
                             ('cooperative', scene.cooperative, True)):
        if view is not None:
            p = view_csv(root, name, split, sid)
            write_view(p, view, cooperative=coop, **meta)
            written.append(p)
    if scene.ground_truth is not None:
        p = ground_truth_csv(root, split, sid)
        write_view(p, scene.ground_truth, cooperative=True, **meta)
        written.append(p)
    if scene.traffic_lights is not None:
        p = traffic_light_csv(root, split, sid)
        write_traffic_lights(p, scene.traffic_lights, **meta)
        written.append(p)
    if scene.hd_map is not None:
        p = map_json(root, scene.intersect_id)
        text = hdmap_json_text(scene.hd_map)
        old = p.read_text(encoding='utf-8') if p.is_file() else None
        if old != text:
            if old is not None:
                LOGGER.warning('%s: overwriting a map file with different content', p)
            atomic_write_text(p, text)
            written.append(p)
    return written
