"""copad-fuse as a batch tool: output byte-identical for any worker count, files copied as they
are, timestamps written as the dataset writes them, one-line errors."""
import re
import shutil
from pathlib import Path

import pytest

from copad_dataset import layout
from copad_dataset.writer import write_scene
from copad_fusion.cli import fuse_main, run
from copad_fusion.synthetic import make_scene

FIXTURE = Path(__file__).resolve().parents[2] / 'copad_dataset' / 'test' / 'fixtures' / 'V2X-Seq-TFD'


@pytest.fixture(scope='module')
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp('in') / 'V2X-Seq-TFD'
    shutil.copytree(FIXTURE, root)                      # 2 scenes in the exact real format
    for i in range(5):                                  # + synthetic ones (drifting timestamps)
        write_scene(root, make_scene(i, n_agents=10, scene_id=str(300 + i)))
    return root


def _tree(root: Path) -> dict:
    return {p.relative_to(root).as_posix(): p.read_bytes()
            for p in sorted(root.rglob('*')) if p.is_file()}


def test_output_identical_for_any_worker_count(dataset, tmp_path):
    outs = {}
    for w in (1, 2, 3):
        res = run(dataset, tmp_path / f'w{w}', split='val', workers=w, progress=False)
        assert res['scenes'] == 7 and res['workers'] == w and res['rows'] > 0
        outs[w] = _tree(tmp_path / f'w{w}')
    assert outs[1] and outs[1] == outs[2] == outs[3]
    coop = [k for k in outs[1] if 'cooperative-trajectories' in k]
    assert len(coop) == 7


def test_other_files_copied_byte_for_byte(dataset, tmp_path):
    run(dataset, tmp_path / 'o', split='val', workers=1, progress=False)
    out = _tree(tmp_path / 'o')
    src = _tree(dataset)
    copied = [k for k in src if 'cooperative-trajectories' not in k]
    assert copied and all(out[k] == src[k] for k in copied)


def test_fused_timestamps_written_like_the_dataset(dataset, tmp_path):
    run(dataset, tmp_path / 'o', split='val', workers=1, progress=False)
    n = 0
    for sid in layout.list_scenes(tmp_path / 'o', 'val'):
        lines = layout.view_csv(tmp_path / 'o', 'cooperative', 'val', sid).read_text().splitlines()
        k = lines[0].split(',').index('timestamp')
        stamps = [line.split(',')[k] for line in lines[1:]]
        assert all(re.fullmatch(r'\d{10}\.\d', s) for s in stamps), sid
        n += len(stamps)
    assert n > 1000


@pytest.mark.parametrize('workers', ['1', '2'])
def test_bad_scene_is_a_one_line_error(dataset, tmp_path, capsys, workers):
    root = tmp_path / 'bad'
    shutil.copytree(dataset, root)
    p = layout.view_csv(root, 'infrastructure', 'val', '10001')
    lines = p.read_text().splitlines()
    cells = lines[3].split(',')
    cells[6] = 'abc'
    lines[3] = ','.join(cells)
    p.write_text('\n'.join(lines) + '\n')
    assert fuse_main([str(root), '-o', str(tmp_path / 'o'), '--workers', workers,
                      '--no-progress']) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"copad-fuse: error: {p}:4: column 'x':")


def test_workers_must_be_positive(dataset, tmp_path):
    with pytest.raises(SystemExit):
        fuse_main([str(dataset), '-o', str(tmp_path / 'o'), '--workers', '0'])
