"""Sample points on cane surfaces (tubes around centrelines), for tests and benchmarks.

A cane is a tube of varying radius around a centreline polyline. Sampling follows a stereo
scan's faults: 1-2 mm depth noise, gaps where the cane was not seen, and (optionally) only the
side facing the camera. Lengths in metres.
"""

from __future__ import annotations

import numpy as np


def sample_cane_surfaces(
    centrelines: list[np.ndarray],
    radii: list[np.ndarray],
    *,
    n_points: int,
    noise: float = 0.0015,
    gap_fraction: float = 0.07,
    mean_gap: float = 0.03,
    view_direction: np.ndarray | None = None,
    rng: np.random.Generator | int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Points on the surfaces of tubes around ``centrelines``.

    Parameters
    ----------
    centrelines : list of (P_i, 3) float
    radii : list of (P_i,) float
        Tube radius at each centreline vertex.
    n_points : int
        Points returned (after gaps and visibility).
    noise : float
        Standard deviation of isotropic Gaussian noise (metres).
    gap_fraction : float
        Fraction of every cane's length left unseen, in gaps of about ``mean_gap`` metres.
    view_direction : (3,) float, optional
        Direction the camera looks along; only surface facing the camera is kept (a stereo
        camera sees one side of a cane). ``None`` samples all around.

    Returns
    -------
    points : (n_points, 3) float
    cane : (n_points,) int, index of the cane each point was sampled from

    Examples
    --------
    >>> line = [np.array([[0.0, 0, 0], [1.0, 0, 0]])]
    >>> pts, cane = sample_cane_surfaces(line, [np.full(2, 0.005)], n_points=100, rng=0)
    >>> pts.shape, bool(np.all(cane == 0))
    ((100, 3), True)
    """
    rng = np.random.default_rng(rng)
    if len(centrelines) != len(radii):
        raise ValueError(f"got {len(centrelines)} centrelines but {len(radii)} radius arrays")
    if n_points < 1:
        raise ValueError(f"n_points must be >= 1, got {n_points}")
    start, end, r0, r1, cane, keep_arc = _segments(centrelines, radii, gap_fraction, mean_gap, rng)
    area = np.linalg.norm(end - start, axis=1) * (r0 + r1) * np.pi
    visible_share = 0.5 if view_direction is not None else 1.0
    gathered, owners, have = [], [], 0
    while have < n_points:
        want = int(1.3 * (n_points - have) / visible_share / max(keep_arc, 1e-6)) + 16
        points, owner, keep = _draw(start, end, r0, r1, cane, area, want, view_direction, rng)
        gathered.append(points[keep])
        owners.append(owner[keep])
        have += int(keep.sum())
    points = np.concatenate(gathered)[:n_points]
    owner = np.concatenate(owners)[:n_points]
    return points + rng.normal(0.0, noise, points.shape), owner


def _segments(centrelines, radii, gap_fraction, mean_gap, rng):
    starts, ends, r0s, r1s, canes = [], [], [], [], []
    seen = total = 0.0
    for index, (line, radius) in enumerate(zip(centrelines, radii)):
        line, radius = np.asarray(line, float), np.asarray(radius, float)
        if line.ndim != 2 or line.shape[1] != 3 or len(line) < 2 or radius.shape != (len(line),):
            raise ValueError(f"cane {index}: need a (P, 3) centreline with P >= 2 and (P,) radii")
        length = np.linalg.norm(np.diff(line, axis=0), axis=1)
        arc = np.r_[0.0, np.cumsum(length)]
        visible = _outside_gaps(0.5 * (arc[:-1] + arc[1:]), arc[-1], gap_fraction, mean_gap, rng)
        seen += length[visible].sum()
        total += length.sum()
        starts.append(line[:-1][visible])
        ends.append(line[1:][visible])
        r0s.append(radius[:-1][visible])
        r1s.append(radius[1:][visible])
        canes.append(np.full(int(visible.sum()), index))
    cat = np.concatenate
    return cat(starts), cat(ends), cat(r0s), cat(r1s), cat(canes), seen / max(total, 1e-12)


def _outside_gaps(at, length, fraction, mean_gap, rng) -> np.ndarray:
    n_gaps = int(round(length * fraction / mean_gap))
    visible = np.ones(len(at), dtype=bool)
    for _ in range(n_gaps):
        size = rng.uniform(0.5, 1.5) * mean_gap
        begin = rng.uniform(0, max(length - size, 0))
        visible &= ~((at >= begin) & (at <= begin + size))
    return visible


def _draw(start, end, r0, r1, cane, area, count, view_direction, rng):
    segment = rng.choice(len(start), size=count, p=area / area.sum())
    u = rng.uniform(0, 1, count)
    axis = end[segment] - start[segment]
    tangent = axis / np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-12)
    helper = np.where(np.abs(tangent[:, [2]]) < 0.9, [[0.0, 0, 1]], [[1.0, 0, 0]])
    n1 = np.cross(tangent, helper)
    n1 /= np.linalg.norm(n1, axis=1, keepdims=True)
    n2 = np.cross(tangent, n1)
    angle = rng.uniform(0, 2 * np.pi, count)
    normal = np.cos(angle)[:, None] * n1 + np.sin(angle)[:, None] * n2
    radius = r0[segment] + u * (r1[segment] - r0[segment])
    points = start[segment] + u[:, None] * axis + radius[:, None] * normal
    keep = np.ones(count, dtype=bool)
    if view_direction is not None:
        keep = normal @ np.asarray(view_direction, float) < 0
    return points, cane[segment], keep
