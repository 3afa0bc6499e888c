"""Bird's-eye-view rotated boxes: corners, areas and IoU of convex quadrilaterals (numpy only).

The intersection of two convex polygons is the convex polygon whose vertices are (a) the corners
of each box inside the other and (b) the crossing points of their edges (O'Rourke 1998,
"Computational Geometry in C", ch. 7). For each pair of boxes the (up to 4 + 4 + 16) candidate
points are computed at once, invalid ones masked, the valid ones ordered by angle around their
mean and the area taken with the shoelace formula -- vectorised over all pairs, no loop.
"""
from __future__ import annotations

import numpy as np


def box_corners(center, length, width, heading) -> np.ndarray:
    """Corners (N, 4, 2) counter-clockwise; center (N, 2) [m], length/width (N,) [m], heading (N,)."""
    center = np.asarray(center, dtype=np.float64)[..., :2]
    c, s = np.cos(heading), np.sin(heading)
    hl, hw = 0.5 * np.asarray(length), 0.5 * np.asarray(width)
    local = np.array([[1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0]])    # (4, 2) CCW
    lx = local[None, :, 0] * hl[:, None]                                      # (N, 4)
    ly = local[None, :, 1] * hw[:, None]
    x = center[:, None, 0] + c[:, None] * lx - s[:, None] * ly
    y = center[:, None, 1] + s[:, None] * lx + c[:, None] * ly
    return np.stack([x, y], axis=-1)


def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


def _inside(points, poly, eps=1e-9):
    """points (P, K, 2) inside convex CCW poly (P, 4, 2) -> (P, K) bool (boundary counts)."""
    v = poly[:, None, :, :]                                   # (P, 1, 4, 2)
    e = np.roll(poly, -1, axis=1)[:, None] - v                # edges (P, 1, 4, 2)
    d = points[:, :, None, :] - v                             # (P, K, 4, 2)
    return (_cross(e[..., 0], e[..., 1], d[..., 0], d[..., 1]) >= -eps).all(axis=2)


def polygon_area(corners) -> np.ndarray:
    """Shoelace area (N,) of polygons (N, K, 2) with vertices in order."""
    x, y = corners[..., 0], corners[..., 1]
    return 0.5 * np.abs((x * np.roll(y, -1, axis=-1) - np.roll(x, -1, axis=-1) * y).sum(axis=-1))


def intersection_area(ca, cb) -> np.ndarray:
    """Intersection area (P,) of paired convex CCW quadrilaterals ca, cb (P, 4, 2)."""
    p = ca.shape[0]
    if p == 0:
        return np.zeros(0)
    # Work relative to the first box's first corner (large map coordinates lose precision).
    ref = ca[:, :1, :]
    ca, cb = ca - ref, cb - ref
    a_in_b = _inside(ca, cb)                                  # (P, 4)
    b_in_a = _inside(cb, ca)
    # Edge/edge crossings: a_i + t r_i = b_j + u s_j.
    r = (np.roll(ca, -1, axis=1) - ca)[:, :, None, :]          # (P, 4, 1, 2)
    sv = (np.roll(cb, -1, axis=1) - cb)[:, None, :, :]         # (P, 1, 4, 2)
    qp = cb[:, None, :, :] - ca[:, :, None, :]                 # (P, 4, 4, 2)
    den = _cross(r[..., 0], r[..., 1], sv[..., 0], sv[..., 1])   # (P, 4, 4)
    ok = np.abs(den) > 1e-12
    den = np.where(ok, den, 1.0)
    t = _cross(qp[..., 0], qp[..., 1], sv[..., 0], sv[..., 1]) / den
    u = _cross(qp[..., 0], qp[..., 1], r[..., 0], r[..., 1]) / den
    ok &= (t >= 0.0) & (t <= 1.0) & (u >= 0.0) & (u <= 1.0)
    xpts = ca[:, :, None, :] + t[..., None] * r                # (P, 4, 4, 2)
    pts = np.concatenate([ca, cb, xpts.reshape(p, 16, 2)], axis=1)   # (P, 24, 2)
    valid = np.concatenate([a_in_b, b_in_a, ok.reshape(p, 16)], axis=1)
    n = valid.sum(axis=1)
    w = valid.astype(np.float64)
    mean = (pts * w[..., None]).sum(axis=1) / np.maximum(n, 1)[:, None]
    ang = np.arctan2(pts[..., 1] - mean[:, None, 1], pts[..., 0] - mean[:, None, 0])
    ang = np.where(valid, ang, np.inf)                          # invalid points sort last
    order = np.argsort(ang, axis=1)
    sp = np.take_along_axis(pts, order[..., None], axis=1)
    sval = np.take_along_axis(valid, order, axis=1)
    sp = np.where(sval[..., None], sp, sp[:, :1, :])           # pad with the first point: zero area
    area = polygon_area(sp)
    return np.where(n >= 3, area, 0.0)


def iou_pairs(center_a, size_a, heading_a, center_b, size_b, heading_b) -> np.ndarray:
    """BEV IoU (P,) of P box pairs; size (P, 2|3) = length, width(, height)."""
    ca = box_corners(center_a, size_a[:, 0], size_a[:, 1], heading_a)
    cb = box_corners(center_b, size_b[:, 0], size_b[:, 1], heading_b)
    inter = intersection_area(ca, cb)
    union = size_a[:, 0] * size_a[:, 1] + size_b[:, 0] * size_b[:, 1] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def iou_matrix(center_a, size_a, heading_a, center_b, size_b, heading_b) -> np.ndarray:
    """BEV IoU (N, M) between two sets of boxes; only pairs whose circumcircles overlap are
    intersected (the rest are 0)."""
    center_a = np.asarray(center_a, dtype=np.float64)[:, :2]
    center_b = np.asarray(center_b, dtype=np.float64)[:, :2]
    n, m = len(center_a), len(center_b)
    out = np.zeros((n, m))
    if n == 0 or m == 0:
        return out
    ra = 0.5 * np.hypot(size_a[:, 0], size_a[:, 1])
    rb = 0.5 * np.hypot(size_b[:, 0], size_b[:, 1])
    d = np.hypot(center_a[:, None, 0] - center_b[None, :, 0], center_a[:, None, 1] - center_b[None, :, 1])
    i, j = np.nonzero(d < ra[:, None] + rb[None, :])
    if len(i):
        out[i, j] = iou_pairs(center_a[i], size_a[i], heading_a[i], center_b[j], size_b[j],
                              heading_b[j])
    return out
