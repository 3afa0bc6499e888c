"""Every tool under tools/ and both nodes answer --help (exit 0, a usage line; a node starts
nothing), and the coverage table runs on a tiny synthesized split."""
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TOOLS = sorted((ROOT / 'tools').glob('*.py'))


@pytest.mark.parametrize('tool', TOOLS, ids=[t.name for t in TOOLS])
def test_tool_answers_help(tool):
    r = subprocess.run([sys.executable, str(tool), '--help'], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert 'usage' in r.stdout.lower()


def test_view_coverage_table(tmp_path):
    from copad_sim.cli import main as sim
    assert sim(['-o', str(tmp_path), '--scenes-train', '0', '--scenes-val', '2', '--seed', '3',
                '--warmup', '40', '--windows-per-run', '2', '--quiet']) == 0
    r = subprocess.run([sys.executable, str(ROOT / 'tools' / 'view_coverage.py'), '--data',
                        str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rows = [l for l in r.stdout.splitlines() if l.startswith('| ') and not l.startswith('| junc')]
    assert rows and sum(int(l.split('|')[2]) for l in rows) == 2       # both scenes counted
    for l in rows:
        agents, target = float(l.split('|')[4]), float(l.split('|')[5])
        assert 0.0 <= agents <= 1.0 and 0.0 <= target <= 1.0
    bad = subprocess.run([sys.executable, str(ROOT / 'tools' / 'view_coverage.py'), '--data',
                          str(tmp_path / 'nothing')], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and 'no such folder' in bad.stderr


def test_splits_defaults_are_the_split_parsers():
    """tools/splits_defaults.py (what make_junction_eval.sh / make_training_mix.sh draw their parts
    with) prints copad_sim.splits' parser defaults as shell assignments."""
    import shlex

    from copad_sim import splits
    from copad_sim.city import CITIES
    r = subprocess.run([sys.executable, str(ROOT / 'tools' / 'splits_defaults.py')],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    got = dict(kv.split('=', 1) for kv in shlex.split(r.stdout))
    assert list(got) == ['SPLIT_FRAC', 'SPLIT_SEED', 'SPLIT_UNSEEN_CITIES', 'SPLIT_UNSEEN_NETWORKS']
    h = subprocess.run([sys.executable, '-m', 'copad_sim.splits', '--help'],
                       capture_output=True, text=True, timeout=60).stdout
    h = ' '.join(h.split())
    # the parser's defaults are these (its --help says them)
    assert f'(default {got["SPLIT_UNSEEN_CITIES"]})' in h
    assert f'(default {got["SPLIT_FRAC"]})' in h and f'(default {got["SPLIT_SEED"]})' in h
    assert float(got['SPLIT_FRAC']) == splits.DEFAULT_UNSEEN_JUNCTION_FRAC
    cities = got['SPLIT_UNSEEN_CITIES'].split(',')
    assert got['SPLIT_UNSEEN_NETWORKS'].split(',') == [n for c in cities for n in CITIES[c]]


