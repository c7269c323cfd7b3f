"""Get lines along topology (thesis Sec. 5.3.2, Figs. 5.7c-5.8).

Each topological edge is cut into line segments of about ``segment_length``; points are
associated to their nearest segment; the endpoints (shared between neighbouring segments and
at junctions, so connectivity is kept) are moved jointly by L-BFGS-B with analytic gradients.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from scipy.sparse import csr_matrix
from scipy.spatial import cKDTree
from threadpoolctl import threadpool_limits

# The optimizer works in millimetres so that variables and gradients are of order one.
_SCALE = 1000.0
_EPS = 1e-12


@dataclass
class Lines:
    """Line segments along the topology.

    Attributes
    ----------
    endpoints : (K, 3) float, metres
    segments : (S, 2) int, endpoint indices
    radius : (S,) float, metres (``nan`` until estimated)
    cluster : (S,) int, cluster label of each segment
    """

    endpoints: np.ndarray
    segments: np.ndarray
    radius: np.ndarray
    cluster: np.ndarray


def initial_lines(
    nodes: np.ndarray, paths: list[np.ndarray], node_cluster: np.ndarray, *, segment_length: float
) -> Lines:
    """Cut every topological path into about ``segment_length``-long segments along its arc.

    Path ends (junctions and leaves) become endpoints shared by all paths that meet there.
    """
    path_ends = np.unique(np.concatenate([[p[0], p[-1]] for p in paths])) if paths else np.zeros(0, int)
    end_id = np.full(len(nodes), -1, dtype=np.int64)
    end_id[path_ends] = np.arange(len(path_ends))
    endpoints = [nodes[path_ends]]
    segments, clusters = [], []
    count = len(path_ends)
    for path in paths:
        inner = _resample(nodes[path], segment_length, closed=path[0] == path[-1])
        ids = np.r_[end_id[path[0]], np.arange(count, count + len(inner)), end_id[path[-1]]]
        count += len(inner)
        endpoints.append(inner)
        segments.append(np.column_stack([ids[:-1], ids[1:]]))
        clusters.append(np.full(len(ids) - 1, node_cluster[path[0]]))
    if not segments:
        return Lines(np.zeros((0, 3)), np.zeros((0, 2), np.int64), np.zeros(0), np.zeros(0, np.int64))
    segments = np.concatenate(segments)
    return Lines(np.concatenate(endpoints), segments, np.full(len(segments), np.nan), np.concatenate(clusters))


def associate_points(
    points: np.ndarray, lines: Lines, *, max_distance: float, spacing: float
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest segment of each point, ``-1`` beyond ``max_distance``; and the distance to it.

    Segments are sampled every ``spacing`` metres and the samples searched with a k-d tree.
    """
    a, b = lines.endpoints[lines.segments[:, 0]], lines.endpoints[lines.segments[:, 1]]
    per_segment = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / spacing).astype(int), 1) + 1
    owner = np.repeat(np.arange(len(a)), per_segment)
    t = (np.arange(len(owner)) - np.repeat(np.cumsum(per_segment) - per_segment, per_segment)) / np.repeat(
        per_segment - 1, per_segment
    )
    samples = a[owner] + t[:, None] * (b - a)[owner]
    _, nearest = cKDTree(samples).query(points, distance_upper_bound=max_distance + spacing)
    found = nearest < len(samples)
    segment = np.where(found, owner[np.minimum(nearest, len(owner) - 1)], -1)
    distance = np.full(len(points), np.inf)
    distance[found] = _point_segment_distance(points[found], a[segment[found]], b[segment[found]])
    segment[distance > max_distance] = -1
    return segment, distance


def get_lines_along_topology(
    points: np.ndarray,
    segment_of_point: np.ndarray,
    lines: Lines,
    *,
    objective: str = "point_to_line",
    max_batch_endpoints: int = 3000,
    max_iterations: int = 200,
    radius_bounds: tuple[float, float] = (0.001, 0.05),
    tension: float = 1e-4,
    max_shift: float = 0.025,
    cylinder_min_radius: float = 0.0,
    robust_scale: float = 0.0,
    robust_per_spread: float = 0.0,
    bending: float = 0.0,
) -> Lines:
    """Fit the segment endpoints to their associated points by L-BFGS-B, batch by batch.

    Parameters
    ----------
    points : (N, 3) float, metres
    segment_of_point : (N,) int
        From :func:`associate_points`; ``-1`` points are ignored.
    lines : Lines
        The initial segments; ``lines.radius`` seeds the cylinder radii (``nan`` -> median
        distance of the segment's points).
    objective : {"point_to_line", "cylinder"}
        ``"point_to_line"`` minimises the squared point-to-segment distance (the thesis).
        ``"cylinder"`` minimises ``(distance - r_s)**2`` with one radius per segment in the
        state, so the axis of a cane seen from one side is fitted, not its visible surface.
    tension : float
        Weight of a spring term ``tension * k * sum |b - a|**2`` (k = points per segment).
        The point terms alone leave endpoints free to slide along a cane and a segment free to
        turn about its points; the spring keeps the chain taut and evenly spaced. Its pull on a
        cane tip is below a millimetre at the default. ``0`` gives the bare thesis objective.
    cylinder_min_radius : float
        With ``"cylinder"``, segments whose seed radius is below this keep the point-to-line
        residual: on canes not much thicker than the depth noise the radius is not observable
        and fitting it only adds noise to the axis.
    robust_scale : float
        With ``"cylinder"`` and > 0, residuals pass through a Cauchy loss of this scale
        (metres), so points of another cane near a crossing barely pull the line.
    bending : float
        Weight of a bending term ``bending * k * sum |p - 2 x + q|**2`` over every endpoint
        ``x`` joining exactly two segments (to ``p`` and ``q``). Where segments are not much
        longer than the part is wide (a leaf blade), the point terms alone are lower for a
        chain zigzagging from margin to margin than for the midrib; the spring stops that
        only by pulling the tips in, the bending term does not shorten a chain. 0 = off.
    robust_per_spread : float
        With ``robust_scale`` > 0: the Cauchy scale of a point-to-line segment is at least this
        times the mean distance of its points to it (its seed radius). A full tube or a flat
        blade wider than the scale puts all its points beyond it; the loss is then nearly
        ``log d``, whose minimum lies on the surface, not on the axis (the line zigzags from
        one side of a stem to the other). 0 keeps one scale for all.
    max_shift : float
        L-BFGS-B box: an endpoint moves at most this far per axis from its start (twice this
        at cane tips, which node contraction pulled in).
    max_batch_endpoints : int
        Endpoints optimized jointly; segments are taken in topology order and endpoints already
        fitted in an earlier batch stay fixed, which keeps the lines connected.

    Returns
    -------
    Lines
        New endpoints; ``radius`` holds the fitted radii for ``"cylinder"``, else the input.
    """
    if objective not in ("point_to_line", "cylinder"):
        raise ValueError(f"objective must be 'point_to_line' or 'cylinder', got {objective!r}")
    endpoints = lines.endpoints.copy()
    radius = _seed_radii(points, segment_of_point, lines, radius_bounds)
    as_cylinder = radius >= cylinder_min_radius
    fitted = np.zeros(len(endpoints), dtype=bool)
    is_tip = np.bincount(lines.segments.ravel(), minlength=len(endpoints)) == 1
    used = segment_of_point >= 0
    by_segment = np.argsort(segment_of_point[used], kind="stable")
    point_ids = np.flatnonzero(used)[by_segment]
    point_segment = segment_of_point[point_ids]
    for batch in _batches(lines.segments, max_batch_endpoints):
        lo, hi = np.searchsorted(point_segment, [batch[0], batch[-1] + 1])
        if hi == lo:
            continue
        problem = _Batch(
            lines.segments, batch, fitted, is_tip, as_cylinder, endpoints, points[point_ids[lo:hi]], point_segment[lo:hi]
        )
        endpoints, radius = problem.solve(
            endpoints, radius, objective, max_iterations, radius_bounds, tension, max_shift, is_tip,
            robust_scale if objective == "cylinder" else 0.0, robust_per_spread, bending,
        )
        fitted[problem.free] = True
    out_radius = np.where(as_cylinder, radius, lines.radius) if objective == "cylinder" else lines.radius.copy()
    return Lines(endpoints, lines.segments.copy(), out_radius, lines.cluster.copy())


class _Batch:
    """One L-BFGS-B problem: consecutive segments, their free endpoints and their points."""

    def __init__(self, segments, batch, fitted, is_tip, as_cylinder, endpoints, points, point_segment):
        ends = np.unique(segments[batch])
        self.free = ends[~fitted[ends]]
        self.fixed = ends[fitted[ends]]
        local = np.full(len(endpoints), -1, dtype=np.int64)
        local[np.r_[self.free, self.fixed]] = np.arange(len(ends))
        self.batch = batch
        self.origin = points.mean(axis=0)
        self.points = (points - self.origin) * _SCALE
        self.seg_local = point_segment - batch[0]  # batches are consecutive segment runs
        a, b = local[segments[point_segment, 0]], local[segments[point_segment, 1]]
        self.a_tip = is_tip[segments[point_segment, 0]]
        self.b_tip = is_tip[segments[point_segment, 1]]
        self.as_cylinder = as_cylinder[point_segment]
        self.n_local = len(ends)
        self.seg_a, self.seg_b = local[segments[batch, 0]], local[segments[batch, 1]]
        # Sums per-point terms onto the endpoints a (first N columns) and b (last N) in one
        # sparse product; six bincounts over strided columns cost twice as much.
        n = len(points)
        self.scatter = csr_matrix(
            (np.ones(2 * n), (np.r_[a, b], np.arange(2 * n))), shape=(self.n_local, 2 * n)
        )
        self.spring_scatter = csr_matrix(
            (np.r_[-np.ones(len(batch)), np.ones(len(batch))],
             (np.r_[self.seg_a, self.seg_b], np.r_[np.arange(len(batch)), np.arange(len(batch))])),
            shape=(self.n_local, len(batch)),
        )
        self.bending = self._bending_matrix(segments, local)

    def _bending_matrix(self, segments, local):
        """(T, n_local) second differences p - 2 x + q at free endpoints joining two segments."""
        ends = segments[self.batch]
        flat = ends.ravel()
        other = ends[:, ::-1].ravel()
        degree = np.bincount(segments.ravel(), minlength=len(local))
        order = np.argsort(flat, kind="stable")
        flat, other = flat[order], other[order]
        first = np.r_[True, flat[1:] != flat[:-1]]
        count = np.bincount(flat, minlength=len(local))
        middle = flat[first]
        middle = middle[(count[middle] == 2) & (degree[middle] == 2)]
        middle = middle[np.isin(middle, self.free)]
        start = np.searchsorted(flat, middle)
        p, q = other[start], other[start + 1]
        rows = np.repeat(np.arange(len(middle)), 3)
        cols = np.column_stack([local[p], local[middle], local[q]]).ravel()
        values = np.tile([1.0, -2.0, 1.0], len(middle))
        return csr_matrix((values, (rows, cols)), shape=(len(middle), self.n_local))

    def solve(self, endpoints, radius, objective, max_iterations, radius_bounds, tension, max_shift, is_tip, robust_scale,
              robust_per_spread=0.0, bending=0.0):
        fixed = (endpoints[self.fixed] - self.origin) * _SCALE
        x0 = ((endpoints[self.free] - self.origin) * _SCALE).ravel()
        shift = np.repeat(np.where(is_tip[self.free], 2.0, 1.0) * max_shift * _SCALE, 3)
        bounds = list(zip(x0 - shift, x0 + shift))
        if objective == "cylinder":
            x0 = np.r_[x0, radius[self.batch] * _SCALE]
            bounds += [tuple(v * _SCALE for v in radius_bounds)] * len(self.batch)
        self.spring = tension * len(self.points) / max(len(self.batch), 1)
        self.bend = bending * len(self.points) / max(len(self.batch), 1)
        self.robust = robust_scale * _SCALE
        if robust_scale > 0 and robust_per_spread > 0:
            # Per point: the scale of its segment; cylinder segments fit distance - r and keep one scale.
            spread = np.where(self.as_cylinder, 0.0, robust_per_spread * radius[self.batch][self.seg_local])
            self.robust = np.maximum(self.robust, spread * _SCALE)
        fun = self._point_to_line if objective == "point_to_line" else self._cylinder
        # L-BFGS-B's small BLAS calls get much slower with threads (measured 5x on 2 cores).
        with threadpool_limits(1, user_api="blas"):
            result = minimize(
                fun, x0, args=(fixed,), jac=True, method="L-BFGS-B", bounds=bounds,
                options={"maxiter": max_iterations, "ftol": 1e-7, "gtol": 1e-6},
            )
        endpoints = endpoints.copy()
        n_free = 3 * len(self.free)
        endpoints[self.free] = result.x[:n_free].reshape(-1, 3) / _SCALE + self.origin
        if objective == "cylinder":
            radius = radius.copy()
            radius[self.batch] = result.x[n_free:] / _SCALE
        return endpoints, radius

    def _geometry(self, x, fixed):
        positions = np.concatenate([x[: 3 * len(self.free)].reshape(-1, 3), fixed])
        # Segment quantities once per segment, then gathered per point.
        start = positions[self.seg_a]
        span = positions[self.seg_b] - start
        inverse_square = 1.0 / np.maximum(np.einsum("ij,ij->i", span, span), _EPS)
        from_a = self.points - start[self.seg_local]
        ab = span[self.seg_local]
        t = np.clip(np.einsum("ij,ij->i", from_a, ab) * inverse_square[self.seg_local], 0, 1)
        return t, from_a - t[:, None] * ab, span, positions

    def _endpoint_gradient(self, t, weighted_offset):
        # Envelope theorem: t is optimal for each point, so d(dist^2)/da = -2(1-t)(p-q).
        terms = np.concatenate([(1 - t)[:, None] * weighted_offset, t[:, None] * weighted_offset])
        return -(self.scatter @ terms)[: len(self.free)].ravel()

    def _springs(self, span, positions):
        grad = 2.0 * self.spring * (self.spring_scatter @ span)
        value = self.spring * np.einsum("ij,ij->", span, span)
        if self.bend > 0 and self.bending.shape[0]:
            second = self.bending @ positions
            value += self.bend * np.einsum("ij,ij->", second, second)
            grad = grad + 2.0 * self.bend * (self.bending.T @ second)
        return value, grad[: len(self.free)].ravel()

    def _point_to_line(self, x, fixed):
        t, offset, span, positions = self._geometry(x, fixed)
        spring, spring_grad = self._springs(span, positions)
        value = np.einsum("ij,ij->", offset, offset) + spring
        return value, self._endpoint_gradient(t, 2.0 * offset) + spring_grad

    def _cylinder(self, x, fixed):
        t, offset, span, positions = self._geometry(x, fixed)
        # Points past a cane tip are fitted like point-to-line: the cane ends at its points,
        # otherwise sliding the tip outward would cost nothing and overshoot.
        beyond_tip = ((t <= 0) & self.a_tip) | ((t >= 1) & self.b_tip) | ~self.as_cylinder
        radius = np.where(beyond_tip, 0.0, x[3 * len(self.free):][self.seg_local])
        distance = np.sqrt(np.einsum("ij,ij->i", offset, offset))
        residual = distance - radius
        spring, spring_grad = self._springs(span, positions)
        if np.any(self.robust > 0):
            # Cauchy loss c^2 log(1 + e^2 / c^2): points of a neighbouring cane stop pulling.
            c2 = self.robust**2
            loss = np.log1p(residual**2 / c2)
            value = (c2 * loss.sum() if np.isscalar(c2) else np.sum(c2 * loss)) + spring
            residual = residual / (1.0 + residual**2 / c2)
        else:
            value = residual @ residual + spring
        weight = 2.0 * residual / np.maximum(distance, 1e-9)
        grad_ends = self._endpoint_gradient(t, weight[:, None] * offset) + spring_grad
        grad_radius = -2.0 * np.bincount(self.seg_local, np.where(beyond_tip, 0.0, residual), len(self.batch))
        return value, np.r_[grad_ends, grad_radius]


def _batches(segments: np.ndarray, max_endpoints: int) -> list[np.ndarray]:
    """Consecutive runs of segments introducing at most ``max_endpoints`` new endpoints."""
    flat = segments.ravel()
    first_seen = np.zeros(len(flat), dtype=bool)
    first_seen[np.unique(flat, return_index=True)[1]] = True
    new_per_segment = first_seen.reshape(-1, 2).sum(axis=1)
    batch_of = (np.cumsum(new_per_segment) - 1) // max_endpoints
    return np.split(np.arange(len(segments)), np.flatnonzero(np.diff(batch_of)) + 1)


def _seed_radii(points, segment_of_point, lines, radius_bounds) -> np.ndarray:
    radius = lines.radius.copy()
    missing = ~np.isfinite(radius)
    if missing.any():
        used = segment_of_point >= 0
        a = lines.endpoints[lines.segments[segment_of_point[used], 0]]
        b = lines.endpoints[lines.segments[segment_of_point[used], 1]]
        distance = _point_segment_distance(points[used], a, b)
        count = np.bincount(segment_of_point[used], minlength=len(radius))
        mean = np.bincount(segment_of_point[used], distance, len(radius)) / np.maximum(count, 1)
        fallback = np.median(mean[count > 0]) if (count > 0).any() else radius_bounds[0]
        radius[missing] = np.where(count > 0, mean, fallback)[missing]
    return np.clip(radius, *radius_bounds)


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), _EPS), 0, 1)
    return np.linalg.norm(p - a - t[:, None] * ab, axis=1)


def _resample(polyline: np.ndarray, segment_length: float, *, closed: bool) -> np.ndarray:
    """Interior cut points every ~``segment_length`` along a polyline (excluding its ends)."""
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(polyline, axis=0), axis=1))]
    pieces = max(int(round(arc[-1] / segment_length)), 3 if closed else 1)
    at = arc[-1] * np.arange(1, pieces) / pieces
    return np.column_stack([np.interp(at, arc, polyline[:, axis]) for axis in range(3)])
