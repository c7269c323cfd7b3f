"""Bridge gaps between cluster ends (an addition to the thesis, Sec. 5.3.2).

Any gap longer than r_s splits a cane into separate clusters. A gap is bridged only where a
cluster end points at another cluster across a short gap, so that forced connections (what
made AdTree score worst, Sec. 5.4.2) are not created:

- end to end: two ends of different clusters, the gap within ``max_angle`` of both outward
  directions;
- end to line: an end whose outward ray reaches a segment of another cluster within
  ``max_angle`` (a cane whose base was not seen, pointing at the cordon).

Each end is bridged at most once and a bridge never joins a cluster to itself.

Where the caller has 2D masks of the plant in posed views (the stereo pipeline's cane
masks), :func:`bridge_along_masks` also joins ends whose gap the masks show as plant: the
straight segment across the gap lands on mask pixels in the views that see it. The cloud
breaks a cane where stereo found no match; the image still shows it.
"""

from __future__ import annotations

import numpy as np
from dataclasses import dataclass

from scipy.spatial import cKDTree

from phenoskel.skeleton.lines import Lines


@dataclass(frozen=True)
class MaskView:
    """One view of the plant for :func:`bridge_along_masks`.

    Attributes
    ----------
    camera : PinholeCamera
    pose : (4, 4) float
        World-from-camera pose, in the frame of the skeleton's points.
    mask : (H, W) bool
        Plant pixels (e.g. the cane class, widened by the expected pose error in pixels).
    depth : (H, W) float, optional
        Measured depth z, metres, NaN where unknown: a gap sample with a surface more than
        ``occlusion_margin`` nearer in front of it is hidden in this view and not asked.
    """

    camera: object
    pose: np.ndarray
    mask: np.ndarray
    depth: np.ndarray | None = None


def bridge_along_masks(
    lines: Lines,
    views,
    *,
    max_gap: float,
    max_angle_deg: float,
    min_support: float,
    min_views: int,
    spacing: float = 0.004,
    occlusion_margin: float = 0.03,
) -> Lines:
    """Join cluster ends across gaps that the views' masks show as plant; returns new Lines.

    Candidates are end-to-end pairs of different clusters within ``max_gap``, the gap within
    ``max_angle_deg`` of both ends' outward directions, shortest first. The gap is sampled
    every ``spacing``; a view *sees* it when at least 80 % of the samples fall inside its
    image in front of the camera and at least half of those are not hidden (``depth``); it
    *agrees* when at least ``min_support`` of its unhidden samples land on mask pixels. A gap
    is bridged when at least ``min_views`` views agree and they are at least half of the views
    that see it. Each end once, never within one cluster (bridges keep the forest a forest).

    Examples
    --------
    Two collinear segments 10 cm apart, seen by a camera whose mask shows the gap as plant:

    >>> from phenoskel.geometry import PinholeCamera, look_at
    >>> camera = PinholeCamera.from_fov(width=200, height=100, hfov_deg=60)
    >>> pose = look_at([0.2, -1.0, 0.0], [0.2, 0.0, 0.0])
    >>> ends = np.array([[0.0, 0, 0], [0.15, 0, 0], [0.25, 0, 0], [0.4, 0, 0]])
    >>> lines = Lines(ends, np.array([[0, 1], [2, 3]]), np.full(2, 0.005), np.array([0, 1]))
    >>> mask = np.zeros((100, 200), bool); mask[47:53, :] = True
    >>> views = [MaskView(camera, pose, mask)] * 2
    >>> bridge_along_masks(lines, views, max_gap=0.15, max_angle_deg=60, min_support=0.8,
    ...                    min_views=2).segments.tolist()
    [[0, 1], [2, 3], [1, 2]]
    """
    if len(lines.segments) == 0 or not views:
        return lines
    ends, outward, end_segment = _cluster_ends(lines)
    candidates = _end_to_end_candidates(lines, ends, outward, max_gap, np.cos(np.radians(max_angle_deg)))
    if not candidates:
        return lines
    starts = lines.endpoints[ends[[e for e, _ in candidates]]]
    stops = lines.endpoints[ends[[f for _, f in candidates]]]
    agree = _mask_agreement(starts, stops, views, min_support=min_support, min_views=min_views,
                            spacing=spacing, occlusion_margin=occlusion_margin)
    groups = _UnionFind(lines.cluster)
    segments, radius, cluster = [tuple(s) for s in lines.segments], list(lines.radius), list(lines.cluster)
    used: set[int] = set()
    for (e, f), ok in zip(candidates, agree):
        if not ok or e in used or f in used or not groups.union(cluster[end_segment[e]], cluster[end_segment[f]]):
            continue
        used.update((e, f))
        segments.append((ends[e], ends[f]))
        radius.append(0.5 * (lines.radius[end_segment[e]] + lines.radius[end_segment[f]]))
        cluster.append(cluster[end_segment[e]])
    relabel = groups.labels(np.asarray(cluster))
    return Lines(lines.endpoints.copy(), np.asarray(segments, dtype=np.int64), np.asarray(radius), relabel)


def _mask_agreement(starts, stops, views, *, min_support, min_views, spacing, occlusion_margin) -> np.ndarray:
    """(G,) bool: enough views see each gap start-stop and agree it is on the mask."""
    from phenoskel.geometry import project_points

    length = np.linalg.norm(stops - starts, axis=1)
    per = np.maximum(np.ceil(length / spacing).astype(int), 1) + 1
    owner = np.repeat(np.arange(len(starts)), per)
    t = (np.arange(len(owner)) - np.repeat(np.cumsum(per) - per, per)) / np.repeat(per - 1, per)
    samples = starts[owner] + t[:, None] * (stops - starts)[owner]
    seeing = np.zeros(len(starts), dtype=np.int64)
    agreeing = np.zeros(len(starts), dtype=np.int64)
    for view in views:
        mask = np.asarray(view.mask, dtype=bool)
        uv, z = project_points(view.camera, view.pose, samples)
        with np.errstate(invalid="ignore"):
            inside = view.camera.in_image(uv) & (z > 0)
        cols = np.where(inside, np.rint(np.nan_to_num(uv[:, 0])), 0).astype(np.int64)
        rows = np.where(inside, np.rint(np.nan_to_num(uv[:, 1])), 0).astype(np.int64)
        unhidden = inside.copy()
        if view.depth is not None:
            measured = np.asarray(view.depth)[rows, cols]
            with np.errstate(invalid="ignore"):
                unhidden &= ~(measured < z - occlusion_margin)  # NaN depth: nothing known in front
        on_mask = unhidden & mask[rows, cols]
        n_inside = np.bincount(owner, inside, minlength=len(starts))
        n_unhidden = np.bincount(owner, unhidden, minlength=len(starts))
        n_on = np.bincount(owner, on_mask, minlength=len(starts))
        sees = (n_inside >= 0.8 * per) & (n_unhidden >= 0.5 * n_inside) & (n_unhidden > 0)
        seeing += sees
        agreeing += sees & (n_on >= min_support * np.maximum(n_unhidden, 1))
    return (agreeing >= min_views) & (2 * agreeing >= seeing)


def bridge_gaps(lines: Lines, *, max_gap: float, max_angle_deg: float) -> Lines:
    """Add bridging segments (radius = mean of the radii they join); returns new Lines.

    Examples
    --------
    Two collinear segments with a 5 cm gap are joined:

    >>> ends = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.15, 0, 0], [0.25, 0, 0]])
    >>> lines = Lines(ends, np.array([[0, 1], [2, 3]]), np.full(2, 0.005), np.array([0, 1]))
    >>> bridge_gaps(lines, max_gap=0.08, max_angle_deg=30).segments.tolist()
    [[0, 1], [2, 3], [1, 2]]
    """
    if len(lines.segments) == 0:
        return lines
    cos_max = np.cos(np.radians(max_angle_deg))
    ends, outward, end_segment = _cluster_ends(lines)
    groups = _UnionFind(lines.cluster)
    endpoints, segments = list(lines.endpoints), [tuple(s) for s in lines.segments]
    radius, cluster = list(lines.radius), list(lines.cluster)
    used: set[int] = set()

    for e, f in _end_to_end_candidates(lines, ends, outward, max_gap, cos_max):
        if e in used or f in used or not groups.union(cluster[end_segment[e]], cluster[end_segment[f]]):
            continue
        used.update((e, f))
        segments.append((ends[e], ends[f]))
        radius.append(0.5 * (lines.radius[end_segment[e]] + lines.radius[end_segment[f]]))
        cluster.append(cluster[end_segment[e]])

    split: set[int] = set()
    for e, s, t in _end_to_line_candidates(lines, ends, outward, end_segment, max_gap, cos_max):
        # One bridge per target segment keeps the split simple (t refers to the original).
        if e in used or s in split or not groups.union(cluster[end_segment[e]], lines.cluster[s]):
            continue
        used.add(e)
        split.add(s)
        a, b = lines.endpoints[lines.segments[s]]
        endpoints.append(a + t * (b - a))
        segments.append((ends[e], len(endpoints) - 1))
        radius.append(0.5 * (lines.radius[end_segment[e]] + lines.radius[s]))
        cluster.append(cluster[end_segment[e]])
        segments, radius, cluster = _split_segment(segments, radius, cluster, s, len(endpoints) - 1)

    relabel = groups.labels(np.asarray(cluster))
    return Lines(np.asarray(endpoints), np.asarray(segments, dtype=np.int64), np.asarray(radius), relabel)


def _cluster_ends(lines: Lines):
    """Endpoints used by exactly one segment, their outward unit direction and segment."""
    degree = np.bincount(lines.segments.ravel(), minlength=len(lines.endpoints))
    seg_of_slot = np.repeat(np.arange(len(lines.segments)), 2)
    slots = np.flatnonzero(degree[lines.segments.ravel()] == 1)
    ends = lines.segments.ravel()[slots]
    others = lines.segments[seg_of_slot[slots], 1 - slots % 2]
    direction = lines.endpoints[ends] - lines.endpoints[others]
    direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-12)
    return ends, direction, seg_of_slot[slots]


def _end_to_end_candidates(lines, ends, outward, max_gap, cos_max):
    """Pairs (e, f) of end indices, best (shortest, straightest) first."""
    position = lines.endpoints[ends]
    pairs = cKDTree(position).query_pairs(max_gap, output_type="ndarray")
    if len(pairs) == 0:
        return []
    gap = position[pairs[:, 1]] - position[pairs[:, 0]]
    length = np.linalg.norm(gap, axis=1)
    unit = gap / np.maximum(length, 1e-12)[:, None]
    cos_e = np.einsum("ij,ij->i", outward[pairs[:, 0]], unit)
    cos_f = -np.einsum("ij,ij->i", outward[pairs[:, 1]], unit)
    ok = (cos_e >= cos_max) & (cos_f >= cos_max) & (length > 0)
    score = length[ok] * (2.0 - cos_e[ok] - cos_f[ok] + 1.0)
    return [tuple(p) for p in pairs[ok][np.argsort(score)].tolist()]


def _end_to_line_candidates(lines, ends, outward, end_segment, max_gap, cos_max):
    """Triples (end, segment, t): the nearest point of another cluster's segment in the cone."""
    a = lines.endpoints[lines.segments[:, 0]]
    b = lines.endpoints[lines.segments[:, 1]]
    spacing = max_gap / 16
    per = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / spacing).astype(int), 1) + 1
    owner = np.repeat(np.arange(len(a)), per)
    t = (np.arange(len(owner)) - np.repeat(np.cumsum(per) - per, per)) / np.repeat(per - 1, per)
    samples = a[owner] + t[:, None] * (b - a)[owner]
    end_cluster = lines.cluster[end_segment]
    found = []
    for e, hits in enumerate(cKDTree(samples).query_ball_point(lines.endpoints[ends], max_gap)):
        hits = np.asarray(hits, dtype=np.int64)
        hits = hits[lines.cluster[owner[hits]] != end_cluster[e]]
        if len(hits) == 0:
            continue
        gap = samples[hits] - lines.endpoints[ends[e]]
        length = np.linalg.norm(gap, axis=1)
        cone = gap @ outward[e] >= cos_max * length
        if cone.any():
            best = hits[cone][np.argmin(length[cone])]
            found.append((float(length[cone].min()), e, int(owner[best]), float(t[best])))
    found.sort()
    return [(e, s, t) for _, e, s, t in found]


def _split_segment(segments, radius, cluster, s, new_endpoint):
    """Replace segment ``s`` (a, b) by (a, new) and append (new, b)."""
    a, b = segments[s]
    segments[s] = (a, new_endpoint)
    segments.append((new_endpoint, b))
    radius.append(radius[s])
    cluster.append(cluster[s])
    return segments, radius, cluster


class _UnionFind:
    def __init__(self, labels: np.ndarray):
        self.parent = {int(c): int(c) for c in np.unique(labels)}

    def find(self, c: int) -> int:
        c = int(c)
        while self.parent[c] != c:
            self.parent[c] = self.parent[self.parent[c]]
            c = self.parent[c]
        return c

    def union(self, a: int, b: int) -> bool:
        """Merge; ``False`` when already one group (a bridge would close a loop)."""
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return False
        self.parent[rb] = ra
        return True

    def labels(self, clusters: np.ndarray) -> np.ndarray:
        return np.array([self.find(c) for c in clusters], dtype=np.int64)
