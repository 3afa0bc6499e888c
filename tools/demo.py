#!/usr/bin/env python3
"""``make demo``: the main job end to end.

1. Plays the committed sample bag through ``copad-fusion-node`` and ``copad-predictor-node``
   (separate processes started by ``copad-launch``, in an isolated ROS domain), records
   ``/v2x/predictions`` with the fused and vehicle streams - once cooperative (vehicle +
   roadside), once vehicle-only (the roadside topic remapped away).
2. Scores the recorded predictions against the bag's ground truth (minADE / minFDE / MR at K=6):
   CoPAD vs constant velocity (replayed offline over the same recorded fused stream),
   cooperative vs vehicle-only; and the recorded fused streams themselves (completeness, RMSE).
3. Prints the table and the end-to-end latency (vehicle stamp received -> prediction received,
   p50/p99), and writes build/demo/{results.json,results.md,demo.png}.
Exits non-zero when a step did not produce what it should; it never reports work it did not do.
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def run_pipeline(bag: Path, out: Path, env: dict, *, vehicle_only: bool, rate: float,
                 checkpoint: str | None, timeout: float) -> Path:
    """copad-launch: fusion + predictor + player + recorder; returns the recorded bag."""
    record = out / ('record_vehicle_only' if vehicle_only else 'record_cooperative')
    if record.exists():
        import shutil
        shutil.rmtree(record)
    argv = [str(Path(sys.executable).parent / 'copad-launch'), '--play', str(bag), '--rate',
            str(rate), '--play-delay', '4', '--record', str(record), '--color', 'never']
    for topic in ('/v2x/predictions', '/v2x/fused/tracks', '/v2x/vehicle/tracks'):
        argv += ['--record-topic', topic]
    if vehicle_only:
        argv += ['--remap', 'v2x/infrastructure/tracks:=/v2x/unused/infrastructure_tracks']
    if checkpoint:
        argv += ['-p', f'checkpoint:={checkpoint}']
    log = out / (record.name + '.log')
    t0 = time.monotonic()
    with open(log, 'w') as f:
        proc = subprocess.run(argv, env=env, stdout=f, stderr=subprocess.STDOUT, timeout=timeout)
    print(f'  {"vehicle-only" if vehicle_only else "cooperative"} run: {time.monotonic() - t0:.0f} s '
          f'(log {log.relative_to(ROOT)})')
    if proc.returncode != 0:
        raise SystemExit(f'demo: copad-launch failed with exit code {proc.returncode}; see {log}')
    if not (record / 'metadata.yaml').exists():
        raise SystemExit(f'demo: the recorder wrote no bag at {record}; see {log}')
    return record


def load_run(record: Path):
    from copad_bag.reader import Bag
    from copad_msgs_py import convert
    preds, fused, vehicle = [], [], {}
    with Bag(record) as bag:
        for topic, t_ns, msg in bag.messages():
            if topic == '/v2x/predictions':
                preds.append((t_ns, convert.prediction_array_to_arrays(msg)))
            elif topic == '/v2x/fused/tracks':
                fused.append(convert.track_array_to_arrays(msg, strict=False))
            elif topic == '/v2x/vehicle/tracks':
                s = convert.stamp_ns(msg.header)
                vehicle.setdefault(s, t_ns)
    return preds, fused, vehicle


def load_truth(bag: Path):
    from copad_bag.reader import Bag
    from copad_msgs_py import convert
    gt, maps = [], []          # one map per scene, in scene order
    with Bag(bag) as b:
        for topic, _, msg in b.messages(['/v2x/ground_truth/tracks', '/v2x/map']):
            if topic == '/v2x/map':
                maps.append(convert.lane_map_to_lanes(msg))
            else:
                gt.append(convert.track_array_to_arrays(msg, strict=False))
    return gt, maps


def latency_ms(preds, vehicle_recv) -> dict:
    lat = [(t - vehicle_recv[p.stamp_ns]) / 1e6 for t, p in preds if p.stamp_ns in vehicle_recv]
    if not lat:
        return {'p50_ms': math.nan, 'p99_ms': math.nan, 'count': 0}
    a = np.asarray(lat)
    return {'p50_ms': float(np.percentile(a, 50)), 'p99_ms': float(np.percentile(a, 99)),
            'count': int(a.size)}


def plot(path: Path, preds, fused, gt_frames, maps, n: int = 3) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from copad_predictor.stream_eval import GroundTruth
    gt = GroundTruth(gt_frames)
    by_stamp = {p.stamp_ns: p for _, p in preds}
    stamps = [s for s in gt.official_stamps() if s in by_stamp][:n]
    if not stamps:
        raise SystemExit('demo: no prediction at an evaluation stamp to plot')
    fused_by = {f.stamp_ns: f for f in fused}
    fig, axes = plt.subplots(1, len(stamps), figsize=(6 * len(stamps), 6), squeeze=False)
    for ax, s in zip(axes[0], stamps):
        p, f = by_stamp[s], fused_by[s]
        centre = f.position[:, :2].mean(axis=0)
        scene = next(k for k, seg in enumerate(gt.segments) if s in seg)
        for lane in maps[scene] if scene < len(maps) else []:
            c = np.asarray(lane.centerline)
            ax.plot(c[:, 0] - centre[0], c[:, 1] - centre[1], color='0.8', lw=0.8, zorder=0)
        hist = [g for g in fused if s - 5 * 10**9 < g.stamp_ns <= s]
        for i, fid in enumerate(p.track_id.tolist()):
            xy = np.array([g.position[g.id == fid][0, :2] for g in hist if (g.id == fid).any()])
            ax.plot(xy[:, 0] - centre[0], xy[:, 1] - centre[1], color='green', lw=1.5)
            for k in range(p.positions.shape[1]):
                ax.plot(p.positions[i, k, :, 0] - centre[0], p.positions[i, k, :, 1] - centre[1],
                        color='tab:blue', lw=1.0, alpha=0.25 + 0.75 * float(p.probability[i, k]))
            j = np.flatnonzero(f.id == fid)
            if j.size:
                agent = gt.resolve(s, int(f.vehicle_track_id[j[0]]), int(f.roadside_track_id[j[0]]))
                if agent is not None:
                    fut, valid = gt.future(s, agent)
                    ax.plot(fut[valid, 0] - centre[0], fut[valid, 1] - centre[1], color='red', lw=1.2)
        ax.set_title(f'stamp {s / 1e9:.1f} s: {len(p)} agents')
        ax.set_aspect('equal')
        ax.set_xlim(-80, 80)
        ax.set_ylim(-80, 80)
    fig.suptitle('CoPAD on the sample bag: history (green), ground truth (red), 6 modes (blue)')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def fmt(m: dict) -> str:
    return f'{m["minADE"]:.2f} | {m["minFDE"]:.2f} | {m["MR"]:.2f} | {m["count"]}'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--bag', type=Path, help='bag to play (default: the committed sample)')
    ap.add_argument('--out', type=Path, default=ROOT / 'build' / 'demo')
    ap.add_argument('--rate', type=float, default=1.0, help='replay rate of the cooperative run')
    ap.add_argument('--vehicle-only-rate', type=float, default=1.0)
    ap.add_argument('--checkpoint', help='predictor checkpoint (default: the shipped one)')
    args = ap.parse_args(argv)

    from copad_bag.fusion_score import score_recorded_fusion
    from copad_predictor.inference import Forecaster
    from copad_predictor.live import replay
    from copad_predictor.stream_eval import evaluate
    from copad_testing.isolation import DomainLease, isolated_env

    from copad_testing.nodes import sample_bag
    try:
        bag = args.bag or sample_bag()
    except FileNotFoundError as exc:
        raise SystemExit(f'demo: {exc} (run `make sample-bag`)') from exc
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    print(f'demo: playing {bag.relative_to(ROOT) if bag.is_relative_to(ROOT) else bag}')
    with DomainLease() as lease:
        env = isolated_env(lease.domain_id, out / 'ros_log')
        print(f'  isolated ROS domain {lease.domain_id}, localhost discovery')
        from copad_bag.reader import Bag
        with Bag(bag) as b:
            duration = (b.end_ns - b.start_ns) / 1e9
        timeout = 60 + 2 * duration / min(args.rate, args.vehicle_only_rate)
        coop = run_pipeline(bag, out, env, vehicle_only=False, rate=args.rate,
                            checkpoint=args.checkpoint, timeout=timeout)
        vonly = run_pipeline(bag, out, env, vehicle_only=True, rate=args.vehicle_only_rate,
                             checkpoint=args.checkpoint, timeout=timeout)

    gt, maps = load_truth(bag)
    results = {'bag': str(bag), 'runs': {}}
    rows = []
    for name, record in (('cooperative', coop), ('vehicle-only', vonly)):
        preds, fused, vehicle = load_run(record)
        if not preds:
            raise SystemExit(f'demo: the {name} run recorded no predictions ({record})')
        model = preds[0][1].model
        pa = [p for _, p in preds]
        res_model = evaluate(pa, fused, gt)
        res_cv = evaluate(replay(fused, Forecaster('none')), fused, gt)
        lat = latency_ms(preds, vehicle)
        fusion_quality = score_recorded_fusion(bag, fused)
        results['runs'][name] = {'model': model, 'predictions': len(pa), 'fused_frames': len(fused),
                                 'model_metrics': res_model, 'cv_metrics': res_cv,
                                 'latency': lat, 'fusion_quality': fusion_quality}
        rows.append((name, model, res_model, res_cv, fusion_quality))
        if name == 'cooperative':
            plot(out / 'demo.png', preds, fused, gt, maps)

    md = ['| fusion | predictor | target minADE | minFDE | MR | n | all-agents minADE | minFDE '
          '| MR | n |', '|---|---|---|---|---|---|---|---|---|---|']
    for name, model, rm, rc, _ in rows:
        md.append(f'| {name} | {model} (node, recorded) | {fmt(rm["target"])} | {fmt(rm["all"])} |')
        md.append(f'| {name} | constant velocity (replayed offline) | {fmt(rc["target"])} | '
                  f'{fmt(rc["all"])} |')
    md += ['', '| fused stream (node output) | completeness | position RMSE [m] | ID switches | '
           'false tracks | wrong merges |', '|---|---|---|---|---|---|']
    for name, *_, q in rows:
        md.append(f'| {name} | {q["completeness"]:.3f} | {q["rmse"]:.3f} | {q["id_switches"]} | '
                  f'{q["false_tracks"]} | {q["wrong_merges"]} |')
    lat = results['runs']['cooperative']['latency']
    md.append('')
    md.append(f'End-to-end latency (vehicle frame received -> prediction received, cooperative '
              f'run, {lat["count"]} frames): p50 {lat["p50_ms"]:.1f} ms, p99 {lat["p99_ms"]:.1f} ms')
    md.append('Ground truth: the synthesizer\'s noise-free futures; evaluated at the last history '
              'step of every scene of the bag.')
    text = '\n'.join(md)
    (out / 'results.md').write_text(text + '\n')
    (out / 'results.json').write_text(json.dumps(results, indent=2, default=float))
    print()
    print(text)
    print(f'\nwrote {(out / "results.md").relative_to(ROOT)}, results.json, demo.png')
    return 0


if __name__ == '__main__':
    sys.exit(main())
