"""copad-fuse on a tiny dataset, --help, and the benchmark functions (quick)."""
import numpy as np
import pytest

from copad_fusion import bench
from copad_fusion.cli import fuse_main
from copad_fusion.synthetic import make_scene


def test_fuse_main_writes_the_cooperative_view(tmp_path):
    from copad_dataset.reader import read_scene
    from copad_dataset.writer import write_scene
    for i in range(3):
        write_scene(tmp_path / 'in', make_scene(i, n_agents=12, scene_id=str(200 + i)))
    assert fuse_main([str(tmp_path / 'in'), '-o', str(tmp_path / 'out'), '--split', 'val']) == 0
    sc = read_scene(tmp_path / 'out', 'val', '201')
    assert sc.cooperative is not None and len(sc.cooperative)
    assert set(np.unique(sc.cooperative.from_side)) <= {'fused', 'veh', 'inf'}
    assert 'fused' in set(sc.cooperative.from_side)
    assert sc.vehicle is not None and sc.infrastructure is not None and sc.hd_map is not None


def test_fuse_main_rejects_same_output(tmp_path):
    with pytest.raises(SystemExit):
        fuse_main([str(tmp_path), '-o', str(tmp_path)])


def test_fuse_main_help(capsys):
    with pytest.raises(SystemExit) as e:
        fuse_main(['--help'])
    assert e.value.code == 0
    assert 'copad-fuse' in capsys.readouterr().out


def test_bench_functions_return_ratios():
    on = bench.bench_online(sizes=(8, 32), frames=15, warmup=3)
    assert set(on) == {'8', '32'}
    for r in on.values():
        assert r['frame_ms_p50'] > 0 and r['lsa_ms_p50'] > 0
        assert r['ratio_frame_to_lsa_p50'] == pytest.approx(r['frame_ms_p50'] / r['lsa_ms_p50'], rel=0.3)
        # The reference with the cost-matrix build is reported beside the solver alone.
        assert r['lsa_with_cost_ms_p50'] >= r['lsa_ms_p50'] and r['cost_matrix_ms_p50'] > 0
        assert r['ratio_frame_to_lsa_with_cost_p50'] == pytest.approx(
            r['frame_ms_p50'] / r['lsa_with_cost_ms_p50'], rel=0.3)
        assert r['ratio_frame_to_lsa_with_cost_p50'] <= r['ratio_frame_to_lsa_p50']
        assert r['interleaved'] is True and r['frames'] == 15
    off = bench.bench_offline(n_scenes=2, repeats=1)
    assert off['synthetic']['scenes_per_s'] > 0
