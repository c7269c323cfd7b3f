"""Slide junctions to the crotch (ours; not in the thesis).

Where a branch leaves its parent at a narrow angle (a maize leaf rising beside its stem, a
cane leaving a cordon at a slant), the downsampled graph cannot resolve the V between them
until the two are a voxel apart, so the junction sits that far out along the parent and the
branch's first line cuts the corner. The branch's first points then lie beside the parent
line and are taken for it. :func:`slide_junctions` searches, for every three-way junction,
the point along its parent from which a straight line to the branch's next endpoint explains
the nearby points best, and moves the junction there when that is clearly better.
"""

from __future__ import annotations

import numpy as np

from phenoskel.skeleton.lines import Lines, _point_segment_distance


def slide_junctions(
    points: np.ndarray,
    lines: Lines,
    segment_of_point: np.ndarray,
    *,
    max_slide: float,
    step: float,
    scale: float,
    min_gain: float = 0.02,
    min_angle_deg: float = 15.0,
    segment_length: float | None = None,
) -> Lines:
    """Move each three-way junction along its parent to where its branch leaves it.

    Parameters
    ----------
    points : (N, 3) float, metres
    lines : Lines
        Fitted segments.
    segment_of_point : (N,) int
        Nearest segment of each point (:func:`phenoskel.skeleton.lines.associate_points`),
        ``-1`` for none.
    max_slide : float
        Farthest a junction moves along its parent, metres.
    step : float
        Spacing of the candidate positions along the parent, metres.
    scale : float
        Residuals are capped at this distance (a truncated square), so points of another
        part nearby do not decide the move.
    min_gain : float
        Share by which the capped residual of the junction's points must fall for a move.
    min_angle_deg : float
        Narrowest angle between the branch's new first line and its parent.
    segment_length : float, optional
        The branch's new first line is cut into pieces of at most this length, so a later
        fit can bend it.

    Returns
    -------
    Lines
        The same lines with moved junctions; a moved junction splits the parent segment it
        lands on and the branch's first segment starts there. The old junction stays as an
        endpoint of two parent segments. Junctions of more than three segments, and those with
        a segment of zero length, are left as they are.

    Examples
    --------
    A branch leaving a straight stem at 20 degrees from ``z = 0.02``, its junction found
    1.5 cm too high:

    >>> z = np.linspace(0, 0.1, 200)
    >>> stem = np.column_stack([0 * z, 0 * z, z])
    >>> s = np.linspace(0, 0.06, 120)
    >>> leaf = np.column_stack([np.sin(0.35) * s, 0 * s, 0.02 + np.cos(0.35) * s])
    >>> pts = np.vstack([stem, leaf])
    >>> lines = Lines(np.array([[0, 0, 0], [0, 0, 0.035], [0, 0, 0.1], leaf[-1]]),
    ...               np.array([[0, 1], [1, 2], [1, 3]]), np.full(3, np.nan), np.zeros(3, int))
    >>> from phenoskel.skeleton.lines import associate_points
    >>> seg, _ = associate_points(pts, lines, max_distance=0.02, spacing=0.001)
    >>> moved = slide_junctions(pts, lines, seg, max_slide=0.03, step=0.001, scale=0.003)
    >>> round(float(moved.endpoints[moved.segments[2, 0], 2]), 3)  # where the branch starts
    0.02
    """
    if not max_slide > 0 or not step > 0 or not scale > 0:
        raise ValueError("slide_junctions: max_slide, step and scale must be > 0")
    if not np.isfinite(lines.endpoints).all():
        raise ValueError("slide_junctions: line endpoints must be finite")
    graph = _Graph(lines, points, np.asarray(segment_of_point))
    degree = np.bincount(lines.segments.ravel(), minlength=len(lines.endpoints))
    for junction in np.flatnonzero(degree == 3):
        move = _best_slide(graph, int(junction), max_slide, step, scale, min_gain, min_angle_deg)
        if move is not None:
            graph.move(*move, segment_length)
    return graph.lines()


class _Graph:
    """Segments that can be split, with each endpoint's segments and each segment's points."""

    def __init__(self, lines: Lines, points: np.ndarray, owner: np.ndarray):
        self.endpoints = list(lines.endpoints)
        self.segments = [list(map(int, s)) for s in lines.segments]
        self.radius, self.cluster = list(lines.radius), list(lines.cluster)
        self.incident = [[] for _ in self.endpoints]
        for i, (a, b) in enumerate(self.segments):
            self.incident[a].append(i)
            self.incident[b].append(i)
        # A segment split later keeps the points of the one it came from.
        self.source = list(range(len(self.segments)))
        used = np.flatnonzero(owner >= 0)
        order = used[np.argsort(owner[used], kind="stable")]
        self.points = points[order]
        self.bounds = np.searchsorted(owner[order], np.arange(len(self.segments) + 1))

    def other(self, segment: int, endpoint: int) -> int:
        a, b = self.segments[segment]
        return b if a == endpoint else a

    def points_of(self, segments) -> np.ndarray:
        sources = sorted({self.source[i] for i in segments})
        return np.concatenate([self.points[self.bounds[i]:self.bounds[i + 1]] for i in sources])

    def add_endpoint(self, position) -> int:
        self.endpoints.append(np.asarray(position, float))
        self.incident.append([])
        return len(self.endpoints) - 1

    def add_segment(self, a: int, b: int, like: int) -> None:
        self.segments.append([a, b])
        self.radius.append(self.radius[like])
        self.cluster.append(self.cluster[like])
        self.source.append(self.source[like])
        self.incident[a].append(len(self.segments) - 1)
        self.incident[b].append(len(self.segments) - 1)

    def reattach(self, segment: int, old: int, new: int) -> None:
        a, b = self.segments[segment]
        self.segments[segment] = [new, b] if a == old else [a, new]
        self.incident[old].remove(segment)
        self.incident[new].append(segment)

    def move(self, junction, branch, position, host, segment_length) -> None:
        """Split ``host`` at ``position`` and start ``branch`` there instead of at ``junction``."""
        crotch = self.add_endpoint(position)
        far_host = self.segments[host][1]
        self.reattach(host, far_host, crotch)
        self.add_segment(crotch, far_host, like=host)
        far = self.other(branch, junction)
        self.reattach(branch, junction, crotch)
        pieces = 1
        if segment_length:
            pieces = max(int(np.ceil(np.linalg.norm(self.endpoints[far] - self.endpoints[crotch]) / segment_length)), 1)
        if pieces > 1:
            chain = [crotch] + [self.add_endpoint(self.endpoints[crotch] + (self.endpoints[far] - self.endpoints[crotch]) * (k / pieces))
                                for k in range(1, pieces)] + [far]
            self.reattach(branch, far, chain[1])
            for p, q in zip(chain[1:-1], chain[2:]):
                self.add_segment(p, q, like=branch)

    def lines(self) -> Lines:
        return Lines(np.asarray(self.endpoints, float), np.asarray(self.segments, np.int64).reshape(-1, 2),
                     np.asarray(self.radius, float), np.asarray(self.cluster, np.int64))


def _best_slide(graph: _Graph, junction, max_slide, step, scale, min_gain, min_angle_deg):
    incident = list(graph.incident[junction])
    if len(incident) != 3:
        return None
    ends = [graph.other(i, junction) for i in incident]
    here = graph.endpoints[junction]
    direction = np.array([graph.endpoints[e] - here for e in ends])
    length = np.linalg.norm(direction, axis=1, keepdims=True)
    if not (length > 1e-12).all():  # no direction to tell the parent from the branch
        return None
    direction /= length
    # The parent goes straight through the junction: the most opposite pair.
    through = min([(0, 1), (0, 2), (1, 2)], key=lambda p: direction[p[0]] @ direction[p[1]])
    branch = ({0, 1, 2} - set(through)).pop()
    candidates = []
    for side in through:
        candidates += _walk(graph, junction, incident[side], max_slide, step)
    if not candidates:
        return None
    chain = sorted({c[1] for c in candidates} | {incident[side] for side in through})
    near = graph.points_of(chain + [incident[branch]])
    near = near[np.linalg.norm(near - here, axis=1) <= max_slide + scale]
    if len(near) == 0:
        return None
    fixed = np.full(len(near), np.inf)
    for i in chain:
        a, b = graph.segments[i]
        fixed = np.minimum(fixed, _distance(near, graph.endpoints[a], graph.endpoints[b]))
    target = graph.endpoints[ends[branch]]
    positions = np.array([c[0] for c in candidates])
    hosts = np.array([c[1] for c in candidates])
    # A line nearly along its parent runs over the parent's own surface points and seems to
    # explain them: no crotch is that narrow.
    axis = np.array([graph.endpoints[graph.segments[h][1]] - graph.endpoints[graph.segments[h][0]] for h in hosts])
    line = target - positions
    cos = np.abs(np.einsum("ij,ij->i", axis, line)) / np.maximum(
        np.linalg.norm(axis, axis=1) * np.linalg.norm(line, axis=1), 1e-12)
    apart = cos < np.cos(np.radians(min_angle_deg))
    if not apart.any():
        return None
    positions, hosts = positions[apart], hosts[apart]
    cost = np.square(np.minimum(np.minimum(fixed, _distances(near, np.vstack([here, positions]), target)), scale)).sum(axis=1)
    best = int(np.argmin(cost[1:]))
    if not cost[1 + best] < (1 - min_gain) * cost[0]:
        return None
    return junction, incident[branch], positions[best], int(hosts[best])


def _distances(points, starts, end):
    """(K, N) distances of ``points`` to the segments from each of ``starts`` to ``end``."""
    ab = end - starts
    t = np.einsum("knj,kj->kn", points[None] - starts[:, None], ab) / np.maximum(np.einsum("kj,kj->k", ab, ab), 1e-24)[:, None]
    closest = starts[:, None] + np.clip(t, 0, 1)[..., None] * ab[:, None]
    return np.linalg.norm(points[None] - closest, axis=2)


def _distance(points, a, b):
    return _point_segment_distance(points, np.broadcast_to(a, points.shape), np.broadcast_to(b, points.shape))


def _walk(graph: _Graph, junction, first, max_slide, step):
    """Positions every ``step`` along the chain from ``junction`` through ``first``,
    up to ``max_slide``, stopping at the next junction or tip; each with its segment."""
    out, travelled, at, segment = [], 0.0, junction, first
    for _ in range(len(graph.segments)):  # a closed chain of zero-length segments ends too
        nxt = graph.other(segment, at)
        a, b = graph.endpoints[at], graph.endpoints[nxt]
        length = float(np.linalg.norm(b - a))
        # Candidates every ``step`` of arc from the junction; none within a quarter step of a
        # node, where a split would leave a segment of (almost) no length.
        k = np.arange(np.floor(travelled / step) + 1, np.floor((travelled + length) / step) + 1)
        for s in k * step - travelled:
            if travelled + s > max_slide + 1e-12:
                return out
            if step / 4 < s < length - step / 4:
                out.append((a + (b - a) * (s / length), segment))
        travelled += length
        onward = [i for i in graph.incident[nxt] if i != segment]
        if travelled >= max_slide or len(onward) != 1:
            return out
        at, segment = nxt, onward[0]
    return out
