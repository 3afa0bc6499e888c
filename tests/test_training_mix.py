"""tools/make_training_mix.sh writes the mix in parts: a finished part is never redone, an
interrupted one (killed copad-sim) is deleted and redone by the next run, and the parts alternate
sources with distinct seeds and scene-id ranges. copad-sim is replaced by a fake that records its
arguments (the real one takes minutes per part)."""
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FAKE = """#!/usr/bin/env bash
# fake copad-sim: -o OUT ... ; fails when FAIL_PART names the part being written
out=""; args="$*"
while [ $# -gt 0 ]; do [ "$1" = -o ] && out=$2; shift; done
mkdir -p "$out"; echo "$args" > "$out/args.txt"
echo "$args" >> "$CALLS"
case "$out" in *".$FAIL_PART.partial") exit 9;; esac
"""


def _run(tmp_path, fail=''):
    fake = tmp_path / 'copad-sim'
    fake.write_text(FAKE)
    fake.chmod(0o755)
    env = dict(os.environ, OUT=str(tmp_path / 'mix'), SIM=str(fake), PY=sys.executable,
               HANDDRAWN='3', CITY='2', PART='2', VAL='1', SPLITS='0',
               CALLS=str(tmp_path / 'calls.txt'), FAIL_PART=fail)
    (tmp_path / 'calls.txt').write_text('')
    r = subprocess.run(['bash', str(ROOT / 'tools/make_training_mix.sh')], env=env,
                       capture_output=True, text=True, timeout=120)
    calls = (tmp_path / 'calls.txt').read_text().splitlines()
    return r, calls


def test_parts_alternate_and_resume_after_an_interruption(tmp_path):
    r, calls = _run(tmp_path, fail='city-00')
    assert r.returncode != 0                      # the failed part stops the run (set -e)
    parts = tmp_path / 'mix' / 'parts'
    assert sorted(p.name for p in parts.iterdir()) == ['.city-00.partial', 'city-val',
                                                       'hd-00', 'hd-val']
    assert len(calls) == 4
    r, calls = _run(tmp_path)
    assert r.returncode == 0, r.stderr
    # only the unfinished parts run again, in the alternating order; no partial left
    names = [c.split(' -o ')[0] for c in calls]
    outs = [Path(c.split()[c.split().index('-o') + 1]).name for c in calls]
    assert outs == ['.city-00.partial', '.hd-01.partial'], names
    assert sorted(p.name for p in parts.iterdir()) == ['city-00', 'city-val', 'hd-00', 'hd-01',
                                                       'hd-val']
    args = {p.name: (p / 'args.txt').read_text().split() for p in parts.iterdir()}

    def opt(name, key):
        a = args[name]
        return a[a.index(key) + 1]

    seeds = {n: opt(n, '--seed') for n in args}
    firsts = {n: int(opt(n, '--first-scene-id')) for n in args}
    assert len(set(seeds.values())) == len(seeds)            # every part its own seed
    assert len(set(firsts.values())) == len(firsts)
    assert opt('hd-01', '--profile') == 'realistic' and opt('city-00', '--profile') == 'city'
    assert opt('hd-00', '--scenes-train') == '2' and opt('hd-val', '--scenes-val') == '1'
    # the city parts only get Bologna junctions that copad_sim.splits does not hold out
    from copad_sim import splits
    for j in opt('city-00', '--junctions').split(','):
        assert j.split('/')[0] in ('acosta', 'pasubio') and not splits.held_out(j, 0.2, 0)
