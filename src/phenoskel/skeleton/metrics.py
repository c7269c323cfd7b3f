"""Ground-truth metrics of a skeleton against true cane centrelines (beyond the thesis).

The thesis had no 3D truth and scored skeletons by reprojection IoU (Sec. 5.4.1). With the
synthetic vines' centrelines we measure geometry and topology directly: both the skeleton and
the truth are sampled every few millimetres along their segments and matched by nearest
distance.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

TOLERANCES = (0.005, 0.01, 0.02)  # metres: F1@5mm, F1@1cm, F1@2cm


@dataclass
class SkeletonScores:
    """Scores of one skeleton. Distances in metres; ``f1[tau]`` etc. keyed by tolerance."""

    precision: dict[float, float]
    recall: dict[float, float]
    f1: dict[float, float]
    median_distance: float  # skeleton samples to the truth
    median_truth_distance: float  # truth samples to the skeleton
    radius_error: float  # median |r - r_true| on skeleton samples within 1 cm of truth with r_true > 0
    radius_relative_error: float  # median |r - r_true| / r_true on the same samples
    components: int
    junction_precision: float
    junction_recall: float
    junction_f1: float
    length_ratio: float  # skeleton length / true length

    def as_row(self) -> dict[str, float]:
        """Flat dict for a table: ``f1@5mm``, ``precision@1cm``, ..."""
        row: dict[str, float] = {}
        for name in ("precision", "recall", "f1"):
            for tau, value in getattr(self, name).items():
                row[f"{name}@{_label(tau)}"] = value
        row.update({k: v for k, v in asdict(self).items() if not isinstance(v, dict)})
        return row


def score_skeleton(
    skeleton,
    centrelines: list[np.ndarray],
    radii: list[np.ndarray],
    *,
    spacing: float = 0.002,
    tolerances: tuple[float, ...] = TOLERANCES,
    junction_tolerance: float = 0.03,
    attach_tolerance: float = 0.03,
) -> SkeletonScores:
    """Score ``skeleton`` (nodes, edges, edge_radius) against true centrelines.

    Parameters
    ----------
    skeleton : Skeleton
        Any object with ``nodes`` (M, 3), ``edges`` (E, 2) and ``edge_radius`` (E,).
    centrelines : list of (P_i, 3) float
    radii : list of (P_i,) float
    spacing : float
        Sampling step along skeleton edges and true polylines.
    junction_tolerance : float
        A skeleton junction (node of degree >= 3; junction nodes closer than 2 cm count once)
        matches a true junction within this distance, one to one.
    attach_tolerance : float
        A true junction is a polyline end lying within this distance of another polyline
        (a cane starting on the cordon).

    Examples
    --------
    A skeleton lying 3 mm beside a 1 m true line:

    >>> from phenoskel.skeleton import skeleton_from_segments
    >>> sk = skeleton_from_segments(np.array([[0, 0.003, 0], [1, 0.003, 0]]), [[0, 1]], [0.005])
    >>> s = score_skeleton(sk, [np.array([[0.0, 0, 0], [1, 0, 0]])], [np.full(2, 0.005)])
    >>> s.f1[0.005], round(s.median_distance, 4)
    (1.0, 0.003)
    """
    if len(centrelines) != len(radii) or len(centrelines) == 0:
        raise ValueError("need one radius array per centreline and at least one centreline")
    edges = np.asarray(skeleton.edges, dtype=np.int64).reshape(-1, 2)
    nodes = np.asarray(skeleton.nodes, dtype=float)
    true_pts, true_r = _sample_polylines(centrelines, radii, spacing)
    if len(edges) == 0:
        return _empty_scores(tolerances, true_pts, centrelines, attach_tolerance)
    sk_pts, sk_r = _sample_segments(nodes[edges[:, 0]], nodes[edges[:, 1]], np.asarray(skeleton.edge_radius, float), spacing)

    d_sk, nearest_truth = cKDTree(true_pts).query(sk_pts)
    d_true, _ = cKDTree(sk_pts).query(true_pts)
    precision = {t: float(np.mean(d_sk <= t)) for t in tolerances}
    recall = {t: float(np.mean(d_true <= t)) for t in tolerances}
    f1 = {t: _f1(precision[t], recall[t]) for t in tolerances}

    # Truth with radius 0 (a leaf blade's midrib: no tube) has no radius to compare.
    matched = (d_sk <= 0.01) & (true_r[nearest_truth] > 0)
    r_true = true_r[nearest_truth[matched]]
    r_err = np.abs(sk_r[matched] - r_true)
    jp, jr, jf = _junction_scores(nodes, edges, centrelines, spacing, junction_tolerance, attach_tolerance)
    true_length = sum(_length(c) for c in centrelines)
    sk_length = float(np.linalg.norm(nodes[edges[:, 1]] - nodes[edges[:, 0]], axis=1).sum())
    return SkeletonScores(
        precision=precision, recall=recall, f1=f1,
        median_distance=float(np.median(d_sk)), median_truth_distance=float(np.median(d_true)),
        radius_error=float(np.median(r_err)) if matched.any() else float("nan"),
        radius_relative_error=float(np.median(r_err / r_true)) if matched.any() else float("nan"),
        components=_components(edges, len(nodes)),
        junction_precision=jp, junction_recall=jr, junction_f1=jf,
        length_ratio=sk_length / true_length,
    )


def true_junctions(centrelines: list[np.ndarray], *, attach_tolerance: float = 0.03, spacing: float = 0.002) -> np.ndarray:
    """Polyline ends that lie within ``attach_tolerance`` of another polyline, (J, 3)."""
    if len(centrelines) < 2:
        return np.empty((0, 3))
    samples = [_sample_polylines([c], [np.zeros(len(c))], spacing)[0] for c in centrelines]
    owner = np.repeat(np.arange(len(samples)), [len(s) for s in samples])
    tree = cKDTree(np.concatenate(samples))  # one tree; a sample's owner tells the polylines apart
    found = []
    for i, line in enumerate(centrelines):
        for end in (line[0], line[-1]):
            near = tree.query_ball_point(end, attach_tolerance)
            if np.any(owner[near] != i):
                found.append(end)
    return np.array(found).reshape(-1, 3)


def _junction_scores(nodes, edges, centrelines, spacing, tolerance, attach_tolerance):
    degree = np.bincount(edges.ravel(), minlength=len(nodes))
    found = _merge_close(nodes[degree >= 3], 0.02)
    truth = true_junctions(centrelines, attach_tolerance=attach_tolerance, spacing=spacing)
    if len(found) == 0 or len(truth) == 0:
        hit = 0
    else:
        hit = _greedy_matches(found, truth, tolerance)
    precision = hit / len(found) if len(found) else float(len(truth) == 0)
    recall = hit / len(truth) if len(truth) else 1.0
    return precision, recall, _f1(precision, recall)


def _greedy_matches(a, b, tolerance) -> int:
    pairs = cKDTree(a).sparse_distance_matrix(cKDTree(b), tolerance, output_type="ndarray")
    if len(pairs) == 0:
        return 0
    pairs = pairs[np.argsort(pairs["v"])]
    used_a, used_b, hits = set(), set(), 0
    for i, j, _ in pairs.tolist():
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            hits += 1
    return hits


def _merge_close(points, distance) -> np.ndarray:
    if len(points) == 0:
        return points.reshape(0, 3)
    pairs = cKDTree(points).query_pairs(distance, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points),) * 2)
    labels = connected_components(graph, directed=False)[1]
    counts = np.bincount(labels)
    return np.column_stack([np.bincount(labels, points[:, k]) / counts for k in range(3)])


def _components(edges, n_nodes) -> int:
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_nodes, n_nodes))
    labels = connected_components(graph, directed=False)[1]
    return int(len(np.unique(labels[edges.ravel()])))


def sample_polylines(centrelines: list[np.ndarray], radii: list[np.ndarray], spacing: float = 0.002):
    """Points every ``spacing`` along true polylines (segment ends included) with their radius.

    The samples every metric of this module is measured on; returns (N, 3) points and (N,) radii.

    Examples
    --------
    >>> pts, r = sample_polylines([np.array([[0.0, 0, 0], [0.01, 0, 0]])], [np.full(2, 0.003)])
    >>> len(pts), float(r[0])
    (6, 0.003)
    """
    return _sample_polylines(centrelines, radii, spacing)


def sample_skeleton(skeleton, spacing: float = 0.002):
    """Points every ``spacing`` along a skeleton's edges with the edge radius; (N, 3), (N,)."""
    edges = np.asarray(skeleton.edges, dtype=np.int64).reshape(-1, 2)
    nodes = np.asarray(skeleton.nodes, dtype=float)
    if len(edges) == 0:
        return np.empty((0, 3)), np.empty(0)
    return _sample_segments(nodes[edges[:, 0]], nodes[edges[:, 1]], np.asarray(skeleton.edge_radius, float), spacing)


def _sample_polylines(centrelines, radii, spacing):
    starts, ends, r0, r1 = [], [], [], []
    for line, radius in zip(centrelines, radii):
        line, radius = np.asarray(line, float), np.asarray(radius, float)
        if line.ndim != 2 or line.shape[1] != 3 or radius.shape != (len(line),):
            raise ValueError("each centreline must be (P, 3) with a (P,) radius array")
        starts.append(line[:-1]), ends.append(line[1:]), r0.append(radius[:-1]), r1.append(radius[1:])
    return _sample_segments(np.concatenate(starts), np.concatenate(ends), None, spacing, np.concatenate(r0), np.concatenate(r1))


def _sample_segments(a, b, radius, spacing, r0=None, r1=None):
    """Points every ``spacing`` along segments (both ends included) with their radius."""
    if r0 is None:
        r0 = r1 = radius
    per = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / spacing).astype(int), 1) + 1
    owner = np.repeat(np.arange(len(a)), per)
    t = (np.arange(len(owner)) - np.repeat(np.cumsum(per) - per, per)) / np.repeat(per - 1, per)
    points = a[owner] + t[:, None] * (b - a)[owner]
    return points, r0[owner] + t * (r1[owner] - r0[owner])


def _empty_scores(tolerances, true_pts, centrelines, attach_tolerance) -> SkeletonScores:
    zeros = {t: 0.0 for t in tolerances}
    truth = true_junctions(centrelines, attach_tolerance=attach_tolerance)
    return SkeletonScores(
        precision=dict(zeros), recall=dict(zeros), f1=dict(zeros), median_distance=float("inf"),
        median_truth_distance=float("inf"), radius_error=float("nan"), radius_relative_error=float("nan"),
        components=0, junction_precision=0.0, junction_recall=0.0 if len(truth) else 1.0,
        junction_f1=0.0, length_ratio=0.0,
    )


def _length(line) -> float:
    return float(np.linalg.norm(np.diff(np.asarray(line, float), axis=0), axis=1).sum())


def _f1(p: float, r: float) -> float:
    return 2 * p * r / (p + r) if p + r > 0 else 0.0


def _label(tau: float) -> str:
    return f"{tau * 1000:g}mm" if tau < 0.01 else f"{tau * 100:g}cm"
