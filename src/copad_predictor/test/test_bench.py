"""The predictor benchmarks at tiny sizes: what they time and the keys they report (no timing
assertions)."""
import pytest

from copad_predictor import bench
from copad_predictor.config import tiny_config


def test_live_stream_is_consecutive_frames_inside_the_map():
    frames, hd_map, lights = bench.live_stream(5, 120)
    assert len(frames) == 120 and all(len(f) == 5 for f in frames)
    assert frames[1].stamp_ns - frames[0].stamp_ns == 100_000_000
    assert len(hd_map.lanes) == 20 and len(lights) == 4


def test_time_model_work_interleaves_forecasters_on_the_node_path(tmp_path):
    cfg = tiny_config()
    f1 = bench.make_forecaster(cfg, threads=1, workdir=str(tmp_path))
    f2 = bench.make_forecaster(cfg, threads=1, workdir=str(tmp_path))
    r = bench.time_model_work({'a': f1, 'b': f2}, agents=6, frames=4, warmup=1)
    assert set(r['arms']) == {'a', 'b'} and r['interleaved'] is True
    for arm in r['arms'].values():
        assert arm['n'] == 4 and arm['p50_ms'] > 0
        assert arm['cpu_p50_ms'] is not None            # 1 thread: CPU time means work
        assert arm['model'].startswith('copad:')
    assert r['preprocess']['n'] == 4 and 'build_inputs_from_histories' in r['preprocess']['what']
    assert r['lane_vectors'] > 0 and 'b' in r['ratio_p50_to_a']


def test_cpu_time_is_not_reported_for_spinning_threads(monkeypatch):
    monkeypatch.delenv('OMP_WAIT_POLICY', raising=False)
    monkeypatch.setattr(bench.torch, 'get_num_threads', lambda: 2)
    assert bench.cpu_time_means_work()[0] is False
    monkeypatch.setenv('OMP_WAIT_POLICY', 'passive')
    assert bench.cpu_time_means_work()[0] is True


def test_bench_streaming_works_with_and_without_the_streaming_option(tmp_path):
    r = bench.bench_streaming(tiny_config(), agents=(4,), threads=1, frames=2, warmup=1)
    assert r['streaming_supported'] == bench.streaming_supported()
    res = r['results'][0]
    if r['streaming_supported']:
        assert set(res['arms']) == {'full', 'streaming'} and res['ratio_full_to_streaming_p50'] > 0
    else:
        assert set(res['arms']) == {'full'}


def test_forward_interleaved_reports_ratios():
    cfg = tiny_config()
    r = bench.bench_forward_interleaved({'a': cfg, 'b': cfg}, agents=(4,), lanes=40, threads=1,
                                        repeats=2, warmup=1)
    res = r['results'][0]
    assert r['interleaved'] is True and r['repeats'] == 2
    assert res['arms']['a']['n'] == 2 and res['ratio_p50_to_a']['b'] > 0
    assert len(r['load_average_start']) == 3 and len(r['load_average_end']) == 3


def test_preprocess_times_the_node_path_and_the_offline_one():
    r = bench.bench_preprocess(tiny_config(), scenes=2, agents=5, live_agents=(6,), live_frames=2)
    assert r['live']['6']['n'] == 2 and r['live']['6']['lane_vectors'] > 0
    assert r['offline']['kf']['mean_ms'] > 0 and r['kf'] == r['offline']['kf']


@pytest.mark.slow
def test_bench_threads_tiny():
    # Two child processes (2 threads, default vs PASSIVE policy), the hog cells included.
    r = bench.bench_threads(tiny_config(), agents=4, block=1, rounds=1, warmup=1, threads=(2,),
                            policies=('', 'PASSIVE'), contention=(False, True))
    assert len(r['cells']) == 4
    for c in r['cells']:
        assert c['n'] == 1 and c['threads'] == 2
        assert (c['cpu_p50_ms'] is None) == (c['omp_wait_policy'] != 'PASSIVE')
    assert r['load_average_start'] and r['load_average_end']
    assert '| 1 busy-loop hog | 2 | PASSIVE |' in bench.threads_markdown(r)


def test_bench_rebuild_times_forced_rebuilds_against_streaming_frames():
    r = bench.bench_rebuild(tiny_config(), agents=(4,), threads=1, rounds=2, block=3)
    res = r['results'][0]
    assert (res['agents'], res['frames'], res['rebuilds']) == (4, 6, 2)
    assert res['streaming_p50_ms'] > 0 and res['rebuild_p50_ms'] > 0


def test_bench_stages_split_the_streaming_frame():
    r = bench.bench_stages(tiny_config(), agents=(4,), threads=1, frames=3, warmup=1)
    res = r['results'][0]
    st = res['stages_p50_ms']
    assert {'update', 'update.encode_steps', 'predict', 'predict.pooling', 'predict.interaction',
            'predict.decode', 'predict.decode.decoder'} <= set(st)
    assert res['frames'] == 3 and all(v >= 0 for v in st.values())
    # nested stages fit inside their parents, and the parents inside the whole call
    assert st['predict.decode.decoder'] <= st['predict.decode'] <= st['predict']
    assert st['update'] + st['predict'] <= res['live_predict']['p50_ms'] * 1.5
    assert 'decoder' in bench.stages_markdown(r)
