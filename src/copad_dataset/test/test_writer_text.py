"""The writer's direct join gives the same bytes as formatting every value and csv.writer."""
import csv
import io

import numpy as np

from copad_dataset.columns import COOP_COLUMNS
from copad_dataset.scene import ViewTracks
from copad_dataset.writer import format_float, format_timestamp, view_csv_text


def _reference(view, city, intersect_id):
    """The straightforward writer: one format call per value, csv.writer for the text."""
    r = len(view)
    cols = [[city] * r, [format_timestamp(t) for t in view.timestamp.tolist()],
            view.track_id.tolist(), view.obj_type.tolist(), view.sub_type.tolist(),
            view.tag.tolist()]
    for arr in (view.position[:, 0], view.position[:, 1], view.position[:, 2], view.size[:, 0],
                view.size[:, 1], view.size[:, 2], view.heading, view.velocity[:, 0],
                view.velocity[:, 1]):
        cols.append([format_float(v) for v in arr.tolist()])
    cols.append([intersect_id] * r)
    for name in ('vic_tag', 'from_side', 'car_side_id', 'road_side_id'):
        cols.append(view.column(name).tolist())
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator='\n')
    w.writerow(COOP_COLUMNS)
    w.writerows(zip(*cols))
    return buf.getvalue()


def _view(rng, r, ids):
    pos = rng.normal([4.2e5, 4.73e6, -0.5], [50.0, 50.0, 1.0], (r, 3))
    pos[::7, 2] = -0.0                     # -0.0 and 0.0 are distinct values
    pos[1::7, 2] = 0.0
    size = np.repeat(rng.uniform(0.5, 12.0, (r // 10 + 1, 3)), 10, axis=0)[:r]   # repeated
    vel = rng.normal(0, 3, (r, 2))
    vel[::5] = np.nan                      # written as ''
    t = 1626000000.0 + 0.1 * np.arange(r)  # drifting grid values
    t[3:4] = 1626000000.123456             # off the grid
    return ViewTracks(timestamp=t, track_id=np.asarray(ids[:r]), obj_type=np.full(r, 'VEHICLE'),
                      sub_type=np.full(r, 'CAR'), tag=np.full(r, 'OTHERS'), position=pos,
                      size=size, heading=rng.uniform(-3.2, 3.2, r), velocity=vel,
                      vic_tag=np.full(r, 'OTHERS'), from_side=np.full(r, 'fused'),
                      car_side_id=np.asarray(ids[:r]), road_side_id=np.full(r, ''))


def test_same_bytes_as_the_reference_writer():
    rng = np.random.default_rng(1)
    for r in (1, 5, 63, 64, 300, 2000):
        v = _view(rng, r, [str(i % 37) for i in range(r)])
        assert view_csv_text(v, city='PEK', intersect_id='yizhuang#4-1_po',
                             cooperative=True) == _reference(v, 'PEK', 'yizhuang#4-1_po')


def test_fields_that_need_quoting_are_quoted_like_csv():
    rng = np.random.default_rng(2)
    ids = ['a,b', 'say "hi"', 'line\nbreak', 'cr\rx', 'plain'] * 40
    v = _view(rng, 200, ids)
    text = view_csv_text(v, city='PEK', intersect_id='x', cooperative=True)
    assert text == _reference(v, 'PEK', 'x')
    assert '"a,b"' in text and '"say ""hi"""' in text
