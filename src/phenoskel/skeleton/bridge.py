"""Bridge gaps between cluster ends (an addition to the thesis, Sec. 5.3.2).

Any gap longer than r_s splits a cane into separate clusters. A gap is bridged only where a
cluster end points at another cluster across a short gap, so that forced connections (what
made AdTree score worst, Sec. 5.4.2) are not created:

- end to end: two ends of different clusters, the gap within ``max_angle`` of both outward
  directions;
- end to line: an end whose outward ray reaches a segment of another cluster within
  ``max_angle`` (a cane whose base was not seen, pointing at the cordon).

Each end is bridged at most once and a bridge never joins a cluster to itself.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from phenoskel.skeleton.lines import Lines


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
