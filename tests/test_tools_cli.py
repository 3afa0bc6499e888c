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
    """tools/splits_defaults.py (what make_junction_eval.sh draws its parts with) prints
    copad_sim.splits' parser defaults as shell assignments, and leaves argparse as it was."""
    import argparse
    import shlex

    from copad_sim.city import CITIES
    from copad_testing import load_module
    parse_args = argparse.ArgumentParser.parse_args
    r = subprocess.run([sys.executable, str(ROOT / 'tools' / 'splits_defaults.py')],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    got = dict(kv.split('=', 1) for kv in shlex.split(r.stdout))
    assert list(got) == ['SPLIT_FRAC', 'SPLIT_SEED', 'SPLIT_UNSEEN_CITIES', 'SPLIT_UNSEEN_NETWORKS']
    p = load_module(ROOT / 'tools' / 'splits_defaults.py').split_parser()
    assert argparse.ArgumentParser.parse_args is parse_args          # unpatched again
    assert p.prog == 'python -m copad_sim.splits'
    assert float(got['SPLIT_FRAC']) == p.get_default('unseen_junction_frac')
    assert int(got['SPLIT_SEED']) == p.get_default('seed')
    assert got['SPLIT_UNSEEN_CITIES'] == p.get_default('unseen_cities')
    cities = got['SPLIT_UNSEEN_CITIES'].split(',')
    assert got['SPLIT_UNSEEN_NETWORKS'].split(',') == [n for c in cities for n in CITIES[c]]

@pytest.mark.parametrize('node', ['copad-fusion-node', 'copad-predictor-node'])
def test_node_answers_help_with_its_parameters_and_starts_nothing(node):
    exe = Path(sys.executable).parent / node          # the venv's entry point (PATH may lack it)
    r = subprocess.run([str(exe), '--help'], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f'usage: {node}') and '\nparameters:\n' in r.stdout
    assert 'frame_id' in r.stdout and 'diagnostics_period_s' in r.stdout
    assert 'qos_overrides.<resolved topic>.<subscription|publisher>.' in r.stdout
    assert '[INFO]' not in r.stdout + r.stderr          # no node was built
