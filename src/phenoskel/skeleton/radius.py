"""Radius estimation (thesis Sec. 5.3.2, "Radius Estimation").

The radii r_i of all segments in a cluster are found jointly by linear least squares over
three kinds of rows:

- prior:      sqrt(gamma_p) * r_i            = sqrt(gamma_p) * r_prior   (one per segment)
- smoothing:  sqrt(gamma_s) * (r_i - r_j)    = 0          (segments sharing an endpoint)
- point fit:  r_i                            = delta_k    (distance of point k to its segment)

with gamma_p and gamma_s scaled by k = |P| / |R|, the cluster's average points per segment.
The thesis prints the system without saying whether gamma multiplies the rows or the squared
residuals; here it weights the squared residuals, so gamma_p = k gives the prior the weight of
an average segment's points. Solved through the sparse normal equations.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix, diags
from scipy.sparse.linalg import spsolve


def estimate_radii(
    segments: np.ndarray,
    segment_cluster: np.ndarray,
    segment_of_point: np.ndarray,
    point_distance: np.ndarray,
    *,
    radius_prior: float = 0.005,
    prior_weight: float = 1.0,
    smoothing_weight: float = 0.1,
) -> np.ndarray:
    """Radius (S,) of every segment in metres.

    Parameters
    ----------
    segments : (S, 2) int
        Endpoint indices; segments sharing an endpoint are smoothed toward each other.
    segment_cluster : (S,) int
    segment_of_point, point_distance : (N,)
        Each point's segment (``-1`` = unused) and its distance to that segment, metres.
    radius_prior : r_prior, metres. prior_weight, smoothing_weight : gamma_p / k, gamma_s / k.

    Examples
    --------
    One segment, points all 8 mm from it, prior weight one tenth of the points':

    >>> r = estimate_radii(np.array([[0, 1]]), np.array([0]), np.zeros(10, int),
    ...                    np.full(10, 0.008), prior_weight=0.1)
    >>> round(float(r[0]), 5)
    0.00773
    """
    n_segments = len(segments)
    used = segment_of_point >= 0
    seg, delta = segment_of_point[used], point_distance[used]
    count = np.bincount(seg, minlength=n_segments).astype(float)
    total = np.bincount(seg, delta, minlength=n_segments)

    # k = |P| / |R| per cluster.
    cluster_index = np.unique(segment_cluster, return_inverse=True)[1]
    k_cluster = np.bincount(cluster_index, count) / np.bincount(cluster_index)
    k = np.maximum(k_cluster[cluster_index], 1.0)
    gamma_p, gamma_s = prior_weight * k, smoothing_weight * k

    i, j = _segments_sharing_endpoints(segments)
    w = 0.5 * (gamma_s[i] + gamma_s[j])
    laplacian = coo_matrix((np.r_[-w, -w], (np.r_[i, j], np.r_[j, i])), shape=(n_segments,) * 2).tocsr()
    laplacian = laplacian - diags(np.asarray(laplacian.sum(axis=1)).ravel())
    normal = (diags(count + gamma_p) + laplacian).tocsc()
    rhs = total + gamma_p * radius_prior
    return np.atleast_1d(spsolve(normal, rhs))


def _segments_sharing_endpoints(segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All pairs (i < j) of segments with a common endpoint."""
    ends = segments.ravel()
    owner = np.repeat(np.arange(len(segments)), 2)
    order = np.argsort(ends, kind="stable")
    ends, owner = ends[order], owner[order]
    starts = np.flatnonzero(np.r_[True, ends[1:] != ends[:-1]])
    sizes = np.diff(np.r_[starts, len(ends)])
    pairs = []
    for size in np.unique(sizes[sizes > 1]):
        groups = owner[starts[sizes == size][:, None] + np.arange(size)]
        a, b = np.triu_indices(size, 1)
        pairs.append(np.column_stack([groups[:, a].ravel(), groups[:, b].ravel()]))
    if not pairs:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    pairs = np.concatenate(pairs)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    return pairs[:, 0], pairs[:, 1]
