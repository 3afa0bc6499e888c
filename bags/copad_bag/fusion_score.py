"""Fusion quality of a *recorded* fused stream (e.g. copad-fusion-node fed by ``copad-bag play``)
against the ground truth inside the bag that was played (ROS-free).

Each scene of the bag (its ``copad_bag.scenes`` metadata) is scored with the same function the
offline evaluation uses (:func:`copad_fusion.evaluation.score_tracks`, over the history window
of the scene), and the counts are summed (:func:`copad_fusion.evaluation.summarize`).
"""
from __future__ import annotations

from copad_bag import topics as T
from copad_bag.reader import Bag, read_track_arrays
from copad_dataset.scene import Scene
from copad_msgs_py.dataset import track_arrays_to_view


def score_recorded_fusion(played_bag, fused_frames) -> dict:
    """``fused_frames``: TrackArrays of the recorded /v2x/fused/tracks (any order)."""
    from copad_fusion.evaluation import score_tracks, summarize
    with Bag(played_bag) as bag:
        scenes = bag.scenes()
    gt = [a for _, a in read_track_arrays(played_bag, T.GROUND_TRUTH_TRACKS, strict=False)]
    total = None
    for sc in scenes:
        lo, hi = sc['stamp_start_ns'], sc['stamp_end_ns']
        g = [f for f in gt if lo <= f.stamp_ns <= hi]
        k = [f for f in fused_frames if lo <= f.stamp_ns <= hi]
        if not g:
            continue
        scene = Scene(scene_id=str(sc['scene_id']), split=str(sc.get('split', '')),
                      ground_truth=track_arrays_to_view(g))
        c = score_tracks(scene, track_arrays_to_view(k))
        total = c if total is None else {key: total[key] + c[key] for key in total}
    if total is None:
        raise ValueError(f'{played_bag}: no scene with ground truth')
    return summarize(total)
