"""Fusion node memory under large hostile messages (issue 25, item 3): tools/soak_fusion.py for
about a minute (``COPAD_SOAK_MINUTES``), the node's RSS slope over the second half under a
generous bound. The 30-minute run of the issue's target (<= 0.1 MB/min) is the same command:
``python tools/soak_fusion.py --minutes 30 --out soak.json``."""
import json
import os
import sys
from pathlib import Path

import pytest

from copad_testing import load_module

pytestmark = [pytest.mark.integration, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[1]
MINUTES = float(os.environ.get('COPAD_SOAK_MINUTES', '1'))


def _soak():
    return load_module(ROOT / 'tools' / 'soak_fusion.py')


def test_slope_helper():
    s = _soak()
    assert s.slope_mb_per_min([0, 60, 120, 180], [100, 101, 102, 103]) == pytest.approx(1.0)
    assert s.slope_mb_per_min([0, 60], [1, 2]) != s.slope_mb_per_min([0, 60], [1, 2])   # nan


def test_stall_options_checked(tmp_path, capsys):
    s = _soak()
    for bad in (['--stall-s', '0'], ['--stall-every', '-1']):
        assert s.main(bad + ['--out', str(tmp_path / 'x.json')]) == 2
        assert '--stall-s must be > 0' in capsys.readouterr().err
    assert not (tmp_path / 'x.json').exists()


def test_fusion_rss_flat_under_large_hostile_messages(tmp_path):
    # (the tool leases its own isolated domain: copad_testing.isolation, as ros_isolation does)
    s = _soak()
    out = tmp_path / 'soak.json'
    rc = s.main(['--minutes', str(MINUTES), '--sample-s', '2', '--rate', '20', '--quiet',
                 '--out', str(out)])
    res = json.loads(out.read_text())
    assert rc == 0 and res['node_alive'], res.get('node_output_tail')
    assert sum(res['sent'].values()) >= 200 and res['sent'].get('many', 0) > 0
    assert len(res['samples_s_mb']) >= 10
    assert res['rss_max_mb'] < 1024
    # Generous: one minute is mostly warm-up and a large message in flight moves RSS by ~10 MB.
    # Before issue 25 the second half of the long soak still grew by ~2 MB/min.
    assert res['slope_second_half_mb_per_min'] < 20.0, res['samples_s_mb']
