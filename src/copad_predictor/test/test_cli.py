"""CLIs on a tiny synthetic dataset written in the real layout: train / resume / time budget,
eval (JSON, markdown, plots), ablate, a 2-process torchrun (gloo) run, and the benchmarks."""
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from copad_dataset.writer import write_scene

TINY_YAML = """hidden_dim: 16
step_dim: 16
edge_dim: 8
num_heads: 2
ffn_ratio: 2
num_graph_layers: 1
num_pta_layers: 1
pta_kp: 4
num_global_layers: 1
num_mode_layers: 1
num_mixer_layers: 1
max_lane_vectors: 64
batch_size: 2
"""


@pytest.fixture(scope='module')
def dataset(tmp_path_factory):
    from copad_predictor.synthetic import make_scene
    root = tmp_path_factory.mktemp('v2x')
    for i in range(6):
        write_scene(root, make_scene(3 + i % 3, seed=i, scene_id=f'{i:04d}',
                                     split='val' if i >= 4 else 'train'))
    cfg = root / 'tiny.yaml'
    cfg.write_text(TINY_YAML)
    return root, cfg


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_train_resume_and_time_budget(dataset, tmp_path):
    from copad_predictor.train import main
    root, cfg = dataset
    run = tmp_path / 'run'
    common = ['--data', str(root), '--out', str(run), '--config', str(cfg),
              '--cache-dir', str(tmp_path / 'cache')]
    assert main(common + ['--epochs', '1']) == 0
    rows = _rows(run / 'metrics.csv')
    assert len(rows) == 1 and rows[0]['complete'] == 'True' and rows[0]['val_minFDE']
    assert (run / 'last.pt').is_file() and (run / 'best.pt').is_file()
    # Resume to 2 epochs: the first is not redone.
    assert main(['--data', str(root), '--out', str(run), '--epochs', '2', '--resume',
                 '--cache-dir', str(tmp_path / 'cache')]) == 0
    rows = _rows(run / 'metrics.csv')
    assert [r['epoch'] for r in rows] == ['1', '2']
    assert float(rows[1]['lr']) == pytest.approx(1.5e-4)     # cosine over the new length
    ck = torch.load(run / 'last.pt', weights_only=False)
    assert ck['epoch'] == 2 and ck['config']['hidden_dim'] == 16
    # A zero time budget stops after one step with a resumable checkpoint.
    run2 = tmp_path / 'run2'
    c2 = ['--data', str(root), '--out', str(run2), '--config', str(cfg), '--no-cache']
    assert main(c2 + ['--epochs', '1', '--time-budget-min', '0']) == 0
    ck = torch.load(run2 / 'last.pt', weights_only=False)
    assert ck['epoch'] == 0 and ck['step_in_epoch'] == 1
    assert _rows(run2 / 'metrics.csv')[-1]['complete'] == 'False'
    assert main(c2 + ['--epochs', '1', '--resume']) == 0
    ck = torch.load(run2 / 'last.pt', weights_only=False)
    assert ck['epoch'] == 1 and ck['step_in_epoch'] == 0
    # Resuming with a different config names the field.
    from copad_predictor.config import ConfigMismatchError
    with pytest.raises(ConfigMismatchError, match='num_anchors'):
        main(c2 + ['--resume', '--set', 'num_anchors=3'])


def test_init_from_starts_a_new_schedule_from_the_weights(dataset, tmp_path):
    from copad_predictor.checkpoint import load_checkpoint
    from copad_predictor.config import ConfigMismatchError
    from copad_predictor.train import main
    root, cfg = dataset
    first, second = tmp_path / 'first', tmp_path / 'second'
    common = ['--data', str(root), '--config', str(cfg), '--no-cache']
    assert main(common + ['--out', str(first), '--epochs', '2']) == 0
    src, _ = load_checkpoint(first / 'last.pt')
    # the cache prepared by 2 processes serves the epoch (every read a hit)
    from copad_predictor.config import CoPADConfig
    from copad_predictor.data.dataset import SceneDataset
    from copad_predictor.train import prepare_cache
    ds = SceneDataset(root, 'train', CoPADConfig.load_yaml(cfg), cache_dir=tmp_path / 'prep')
    assert prepare_cache([ds], 2) == len(ds) > 0
    assert prepare_cache([ds], 2) == 0                  # all cached now
    ds[0]
    assert ds.stats == {'hits': 1, 'misses': 0}
    # --stop-after-epoch: epoch 1 of a 2-epoch cosine, then resume finishes it
    part = tmp_path / 'part'
    assert main(common + ['--out', str(part), '--epochs', '2', '--stop-after-epoch', '1',
                          '--set', 'lr=2e-4', '--init-from', str(first / 'last.pt')]) == 0
    assert [r['epoch'] for r in _rows(part / 'metrics.csv')] == ['1']
    assert main(common + ['--out', str(part), '--epochs', '2', '--set', 'lr=2e-4',
                          '--resume']) == 0
    rows = _rows(part / 'metrics.csv')
    assert [r['epoch'] for r in rows] == ['1', '2']
    assert float(rows[1]['lr']) == pytest.approx(1e-4)  # 2e-4 * (1 + cos(pi / 2)) / 2
    # lr 0: nothing moves, so the new run holds the source's weights exactly
    assert main(common + ['--out', str(tmp_path / 'frozen'), '--epochs', '1', '--set', 'lr=0',
                          '--init-from', str(first / 'last.pt')]) == 0
    frozen, _ = load_checkpoint(tmp_path / 'frozen' / 'last.pt')
    assert all(torch.equal(src['state_dict'][k].float(), frozen['state_dict'][k].float())
               for k in src['state_dict'])
    assert main(common + ['--out', str(second), '--epochs', '1', '--set', 'lr=1e-4',
                          '--init-from', str(first / 'last.pt')]) == 0
    rows = _rows(second / 'metrics.csv')
    assert [r['epoch'] for r in rows] == ['1']          # epoch 1 of a new run, not epoch 3
    assert float(rows[0]['lr']) == pytest.approx(1e-4)  # the new schedule's first lr
    ck, _ = load_checkpoint(second / 'last.pt')
    moved = [k for k in src['state_dict'] if not torch.equal(src['state_dict'][k].float(),
                                                            ck['state_dict'][k].float())]
    assert moved                                        # trained on from those weights
    with pytest.raises(ConfigMismatchError, match='hidden_dim'):
        main(common + ['--out', str(tmp_path / 'third'), '--epochs', '1', '--set',
                       'hidden_dim=24', 'step_dim=24', '--init-from', str(first / 'last.pt')])
    # --init-matching: a smaller head from the same weights (what fits is copied), lr 0
    # keeps the copied weights exactly; the run's config is the new head's
    head = tmp_path / 'head'
    assert main(common + ['--out', str(head), '--epochs', '1', '--set', 'lr=0',
                          'decoder_patch=10', '--init-from', str(first / 'last.pt'),
                          '--init-matching']) == 0
    ck, hcfg = load_checkpoint(head / 'last.pt')
    assert hcfg.decoder_patch == 10
    same = [k for k, v in ck['state_dict'].items()
            if k in src['state_dict'] and v.shape == src['state_dict'][k].shape]
    assert any(k.startswith('encoders.0.') for k in same)          # the encoder is copied
    assert all(torch.equal(src['state_dict'][k].float(), ck['state_dict'][k].float())
               for k in same)
    assert ck['state_dict']['decoder.head.weight'].shape != src['state_dict'][
        'decoder.head.weight'].shape
    with pytest.raises(SystemExit, match='needs --init-from'):
        main(common + ['--out', str(tmp_path / 'fourth'), '--epochs', '1', '--init-matching'])
    # --freeze: the frozen parts keep the source's weights exactly at lr > 0, the head moves;
    # --resume must ask for the same parts, and a part that does not exist is refused
    head_only = tmp_path / 'head_only'
    assert main(common + ['--out', str(head_only), '--epochs', '2', '--stop-after-epoch', '1',
                          '--set', 'lr=1e-3', '--init-from', str(first / 'last.pt'),
                          '--freeze', 'encoders', 'global_interaction']) == 0
    ck, _ = load_checkpoint(head_only / 'last.pt')
    assert ck['frozen'] == ['encoders', 'global_interaction']
    sd, sd0 = ck['state_dict'], src['state_dict']
    kept = [k for k in sd if k.startswith(('encoders.', 'global_interaction.'))]
    assert kept and all(torch.equal(sd[k].float(), sd0[k].float()) for k in kept)
    assert any(not torch.equal(sd[k].float(), sd0[k].float()) for k in sd
               if k.startswith('decoder.'))
    with pytest.raises(SystemExit, match='was trained with --freeze encoders global_interaction'):
        main(common + ['--out', str(head_only), '--epochs', '2', '--set', 'lr=1e-3', '--resume'])
    assert main(common + ['--out', str(head_only), '--epochs', '2', '--set', 'lr=1e-3',
                          '--resume', '--freeze',
                          'global_interaction', 'encoders']) == 0
    assert [r['epoch'] for r in _rows(head_only / 'metrics.csv')] == ['1', '2']
    with pytest.raises(SystemExit, match='no part named decoders'):
        main(common + ['--out', str(tmp_path / 'fifth'), '--epochs', '1', '--freeze', 'decoders'])


def test_eval_outputs(dataset, tmp_path):
    from copad_predictor.evaluate import main as eval_main
    from copad_predictor.train import main
    root, cfg = dataset
    run = tmp_path / 'run'
    main(['--data', str(root), '--out', str(run), '--config', str(cfg), '--epochs', '1',
          '--no-cache'])
    out = tmp_path / 'eval'
    assert eval_main(['--data', str(root), '--checkpoint', str(run / 'best.pt'), '--json',
                      str(out / 'm.json'), '--markdown', str(out / 'm.md'), '--plot', '1',
                      '--plot-dir', str(out / 'plots'), '--no-cache']) == 0
    res = json.loads((out / 'm.json').read_text())
    for method in ('model', 'constant_velocity'):
        for group in ('target', 'all'):
            assert set(res[method][group]) == {'minADE', 'minFDE', 'MR', 'count'}
    assert res['model']['target']['count'] == 2 and res['ground_truth'] == 'vehicle-side future'
    # the two rows come from different predictors (an untrained model starts near CV through its
    # kinematic prior, but not on it)
    assert res['constant_velocity']['target']['minFDE'] != res['model']['target']['minFDE']
    assert 'TARGET_AGENT' in (out / 'm.md').read_text()
    pngs = list((out / 'plots').glob('*.png'))
    assert len(pngs) == 1 and pngs[0].stat().st_size > 10_000


def test_ablate_subset(dataset, tmp_path):
    from copad_predictor.ablate import main
    root, cfg = dataset
    out = tmp_path / 'abl'
    assert main(['--data', str(root), '--out', str(out), '--config', str(cfg), '--epochs', '1',
                 '--rows', 'none', 'kf-no-pta', '--cache-dir', str(tmp_path / 'cache')]) == 0
    res = json.loads((out / 'ablation.json').read_text())
    assert [r['row'] for r in res] == ['none', 'kf-no-pta']
    assert res[0]['config']['fusion'] == 'none' and res[1]['config']['pta'] is False
    assert 'kf-no-pta' in (out / 'ablation.md').read_text()


def test_torchrun_two_processes(dataset, tmp_path):
    root, cfg = dataset
    run = tmp_path / 'ddp'
    env = dict(os.environ, OMP_NUM_THREADS='1',
               PYTHONPATH=os.pathsep.join(sys.path))
    cmd = [sys.executable, '-m', 'torch.distributed.run', '--standalone', '--nproc_per_node', '2',
           '-m', 'copad_predictor.train', '--data', str(root), '--out', str(run), '--config',
           str(cfg), '--epochs', '1', '--threads', '1', '--no-cache']
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-3000:]
    assert '2 process(es)' in p.stderr
    rows = _rows(run / 'metrics.csv')
    assert len(rows) == 1 and int(rows[0]['val_count']) == 2   # val sums over both ranks
    assert (run / 'last.pt').is_file()


def test_bench_functions_tiny():
    from copad_predictor import bench
    from copad_predictor.config import tiny_config
    cfg = tiny_config()
    fwd = bench.bench_forward(cfg, agents=(4, 8), lanes=40, threads=1, repeats=3,
                              subprocess_memory=False)
    assert set(fwd['results'][0]) >= {'agents', 'p50_ms', 'p99_ms', 'peak_rss_delta_mb'}
    pre = bench.bench_preprocess(cfg, scenes=2, agents=5)
    assert pre['kf']['mean_ms'] > 0
    thr = bench.bench_train_throughput(cfg, scenes=4, batch_size=2, steps=2, threads=1)
    assert thr['scenes_per_s'] > 0


def test_repairs_are_one_summary_line_and_a_bad_cell_one_error_line(dataset, tmp_path, capsys,
                                                                    caplog):
    """copad-eval / copad-train: the repairs of all input files are one line at the end (each
    file's own warning only with --verbose); an unreadable cell or a missing split is one line
    naming the file (and line, column), no traceback: exit 1 for the bad cell (a data error),
    2 for the missing split (missing input), as every copad-* command (copad_dataset.cliutil)."""
    import logging
    import shutil
    from copad_predictor.evaluate import main as eval_main
    from copad_predictor.train import main
    root, cfg = dataset
    run = tmp_path / 'run'
    assert main(['--data', str(root), '--out', str(run), '--config', str(cfg), '--epochs', '1',
                 '--no-cache']) == 0
    data = tmp_path / 'data'
    shutil.copytree(root, data)
    csv_path = sorted((data / 'cooperative-vehicle-infrastructure' / 'vehicle-trajectories' /
                       'val' / 'data').glob('*.csv'))[0]
    lines = csv_path.read_text().splitlines(keepends=True)
    csv_path.write_text(''.join(lines[:2] + lines[1:2] + lines[2:]))   # one identical duplicate
    ckpt = str(run / 'best.pt')
    caplog.set_level(logging.WARNING, logger='copad_dataset')
    capsys.readouterr()
    assert eval_main(['--data', str(data), '--checkpoint', ckpt, '--no-cache']) == 0
    err = capsys.readouterr().err
    summary = [x for x in err.splitlines() if x.startswith('input files repaired while')]
    assert len(summary) == 1 and '(duplicate_row=1' in summary[0] and '(--verbose' in summary[0]
    assert 'repairs in 3 files' in summary[0] and '; most: ' in summary[0]
    assert not [r for r in caplog.records if 'repaired' in r.getMessage()]
    assert eval_main(['--data', str(data), '--checkpoint', ckpt, '--no-cache', '--verbose']) == 0
    logged = [r.getMessage() for r in caplog.records if 'duplicate_row' in r.getMessage()]
    assert len(logged) == 1 and logged[0].startswith(f'{csv_path}: repaired 1 x duplicate_row')

    lines[3] = lines[3].replace(lines[3].split(',')[1], 'notanumber', 1)
    csv_path.write_text(''.join(lines))
    capsys.readouterr()
    assert eval_main(['--data', str(data), '--checkpoint', ckpt, '--no-cache']) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == (f"copad-eval: error: {csv_path}:4: column 'timestamp': not a number: "
                       "'notanumber'") and 'Traceback' not in ''.join(err)
    shutil.rmtree(data / 'cooperative-vehicle-infrastructure' / 'vehicle-trajectories' / 'train')
    assert main(['--data', str(data), '--out', str(tmp_path / 'run2'), '--no-cache']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith('copad-train: error: ') and "split 'train'" in err[-1]


def test_train_with_map_attr_dropout_and_turn_weight(dataset, tmp_path, monkeypatch):
    # the training-only augmentation runs in the loop, reproducibly (the same weights twice), and
    # changes what the model is trained on (other weights than without it)
    import copad_predictor.train as train_mod
    from copad_predictor.checkpoint import load_checkpoint
    root, cfg = dataset
    calls = []
    orig = train_mod.drop_map_attributes

    def counting(batch, p, gen):
        calls.append(p)
        return orig(batch, p, gen)

    monkeypatch.setattr(train_mod, 'drop_map_attributes', counting)
    # one intra-op thread: with several, some CPU reductions are not bitwise reproducible (the
    # whole suite ran it with another test's thread count and two identical runs differed)
    common = ['--data', str(root), '--config', str(cfg), '--no-cache', '--epochs', '1',
              '--threads', '1']
    threads = torch.get_num_threads()
    runs = {}
    try:
        for name, sets in (('a', ['map_attr_dropout=1.0', 'turn_loss_weight=2.0']),
                           ('b', ['map_attr_dropout=1.0', 'turn_loss_weight=2.0']),
                           ('off', [])):
            assert train_mod.main(common + ['--out', str(tmp_path / name), '--set', *sets]) == 0
            runs[name], _ = load_checkpoint(tmp_path / name / 'last.pt')
    finally:
        torch.set_num_threads(threads)
    assert calls and set(calls) == {1.0}
    sd = {k: v['state_dict'] for k, v in runs.items()}

    def gap(x, y):
        return max(float((sd[x][k].double() - sd[y][k].double()).abs().max()) for k in sd[x])
    # the same run twice: the same weights (to float noise); without the options: others
    same, other = gap('a', 'b'), gap('a', 'off')
    print(f'max weight difference: same options {same:.3g}, without them {other:.3g}')
    assert same <= 1e-6 and other > 1e-4
