"""Traffic-light rows of a scene from the recorded signal phases.

One row per 0.1 s step per signal-controlled map lane (the lanes entering the junction):

- ``x, y``: the end of the lane (its stop line), in the dataset frame [m];
- ``direction``: the lane's heading at its end [rad, CCW from +x] (the direction of travel the
  signal faces);
- ``lane_id``: the map lane id;
- ``color_1``: the lane's colour now; ``remain_1``: seconds until it changes; ``color_2`` /
  ``remain_2`` and ``color_3`` / ``remain_3``: the next two colours and how long each lasts.

Colour strings (our choice; the dataset documentation does not fix them): 'GREEN' for SUMO's
'G', 'g' and 's'; 'YELLOW' for 'y', 'Y' and 'u' (red-yellow); 'RED' for 'r' and 'R'; 'UNKNOWN' for
anything else (e.g. 'o', off). A lane that never changes colour has remain -1 and 'UNKNOWN' next
colours.

A lane with several movements (e.g. straight + right) shows the signal of its main movement:
straight if it has one, else left, else right, else U-turn. The programs are static (fixed-time),
so the future colours are exactly known from the current phase and the time to its end.
"""
from __future__ import annotations

import numpy as np

from copad_dataset.scene import TrafficLights

from .map_export import MapExport
from .simulate import STEP_S, SimRecord, TlsProgram

_COLOUR = {'G': 'GREEN', 'g': 'GREEN', 's': 'GREEN', 'y': 'YELLOW', 'Y': 'YELLOW', 'u': 'YELLOW',
           'r': 'RED', 'R': 'RED'}
_DIR_PRIORITY = {'s': 0, 'l': 1, 'L': 1, 'r': 2, 'R': 2, 't': 3}


def colour_of(state_char: str) -> str:
    """Dataset colour string of a SUMO signal state character."""
    return _COLOUR.get(state_char, 'UNKNOWN')


def _schedule(program: TlsProgram, link: int) -> tuple[list[str], np.ndarray, np.ndarray,
                                                       list[tuple[str, float, str, float]]]:
    """Per phase p of a program, for one link: colour, time the colour lasts after phase p ends
    (same-colour phases that follow), and the next two (colour, duration) segments.

    Returns (colour per phase, extra [s] per phase, constant flag per phase, next segments).
    """
    colours = [colour_of(s[link]) for s in program.states]
    n = len(colours)
    extra = np.zeros(n)
    constant = np.zeros(n, bool)
    nxt = []
    for p in range(n):
        if all(c == colours[p] for c in colours):
            constant[p] = True
            nxt.append(('UNKNOWN', -1.0, 'UNKNOWN', -1.0))
            continue
        q = (p + 1) % n
        while colours[q] == colours[p]:
            extra[p] += program.durations[q]
            q = (q + 1) % n
        segs = []
        for _ in range(2):
            c, d = colours[q], 0.0
            while colours[q] == c:
                d += program.durations[q]
                q = (q + 1) % n
            segs.append((c, d))
        nxt.append((segs[0][0], segs[0][1], segs[1][0], segs[1][1]))
    return colours, extra, constant, nxt


def scene_lights(record: SimRecord, mexp: MapExport, steps: np.ndarray,
                 timestamps: np.ndarray) -> TrafficLights:
    """Traffic-light rows of the recorded ``steps`` (S,), stamped with ``timestamps`` (S,) [s].

    Rows are sorted by (timestamp, lane id).
    """
    tls_index = {p.tls_id: j for j, p in enumerate(record.tls)}
    lanes = sorted(mexp.controlled, key=lambda sid: mexp.lane_id[sid])
    steps = np.asarray(steps)
    s = len(steps)
    ts, pos, dirs, lane_ids, colours, remains = [], [], [], [], [], []
    for sid in lanes:
        links = [x for x in mexp.controlled[sid] if x[0] in tls_index]
        if not links:
            continue
        tls_id, link, _ = min(links, key=lambda x: (_DIR_PRIORITY.get(x[2], 9), x[1]))
        j = tls_index[tls_id]
        prog = record.tls[j]
        col, extra, constant, nxt = _schedule(prog, link)
        phase = record.tls_phase[steps, j]
        remain_now = record.tls_remain[steps, j]
        c = np.empty((s, 3), dtype='<U12')
        r = np.empty((s, 3))
        for k in range(s):
            p = int(phase[k])
            c2, d2, c3, d3 = nxt[p]
            c[k] = (col[p], c2, c3)
            # remain_now is 0 at the last step of a phase (SUMO switches after it): +0.1 s makes
            # remain_1 the time until the first step that shows the next colour.
            r[k] = (-1.0 if constant[p] else round(float(remain_now[k] + STEP_S + extra[p]), 1),
                    d2, d3)
        end, heading = mexp.lane_end[sid]
        ts.append(np.asarray(timestamps, dtype=np.float64))
        pos.append(np.repeat(end[None, :], s, axis=0))
        dirs.append(np.full(s, round(heading, 6)))
        lane_ids.append(np.full(s, mexp.lane_id[sid], dtype='<U32'))
        colours.append(c)
        remains.append(r)
    if not ts:
        return TrafficLights()
    out = TrafficLights(timestamp=np.concatenate(ts), position=np.concatenate(pos),
                        direction=np.concatenate(dirs), lane_id=np.concatenate(lane_ids),
                        color=np.concatenate(colours), remain=np.concatenate(remains))
    order = np.lexsort((out.lane_id, out.timestamp))
    return TrafficLights(timestamp=out.timestamp[order], position=out.position[order],
                         direction=out.direction[order], lane_id=out.lane_id[order],
                         color=out.color[order], remain=out.remain[order])
