"""Extend tips to the last points (ours; not in the thesis).

Node contraction and the line fit's spring leave a tip short of where its part ends: on a
tapering leaf the few points beyond the tip pull less than the spring, and on a cane the
last voxel's node sits half a voxel in. :func:`extend_tips` moves each tip along its line to
the farthest point of the unbroken run of points ahead of it.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from phenoskel.skeleton.lines import Lines


def extend_tips(points: np.ndarray, lines: Lines, *, lateral: float, max_extension: float, max_step: float) -> Lines:
    """Move every tip (an endpoint of one segment) out to the last points ahead of it.

    Parameters
    ----------
    points : (N, 3) float, metres
    lines : Lines
    lateral : float
        Points ahead of a tip count when they lie within this distance of its line.
    max_extension : float
        Farthest a tip moves.
    max_step : float
        A gap along the line longer than this ends the run of points (another part, or a
        gap the bridging decides on).

    Returns
    -------
    Lines
        The same segments; tips moved. A tip whose segment is shorter than ``max_step`` stays.

    Examples
    --------
    A line ending 1 cm short of its points:

    >>> x = np.linspace(0, 0.1, 201)
    >>> pts = np.column_stack([x, 0 * x, 0 * x])
    >>> short = Lines(np.array([[0.0, 0, 0], [0.09, 0, 0]]), np.array([[0, 1]]), np.full(1, np.nan), np.zeros(1, int))
    >>> extend_tips(pts, short, lateral=0.002, max_extension=0.03, max_step=0.002).endpoints[1].round(3)
    array([0.1, 0. , 0. ])
    """
    if not lateral > 0 or not max_extension > 0 or not max_step > 0:
        raise ValueError("extend_tips: lateral, max_extension and max_step must be > 0")
    if not np.isfinite(lines.endpoints).all():
        raise ValueError("extend_tips: line endpoints must be finite")
    degree = np.bincount(lines.segments.ravel(), minlength=len(lines.endpoints))
    tips = np.flatnonzero(degree == 1)
    endpoints = lines.endpoints.copy()
    if len(tips) == 0 or len(points) == 0:
        return Lines(endpoints, lines.segments.copy(), lines.radius.copy(), lines.cluster.copy())
    segment = np.full(len(endpoints), -1)
    for side in (0, 1):
        segment[lines.segments[:, side]] = np.arange(len(lines.segments))
    tree = cKDTree(points)
    for tip, near in zip(tips, tree.query_ball_point(endpoints[tips], max_extension + lateral)):
        a, b = lines.segments[segment[tip]]
        inner = endpoints[b if a == tip else a]
        along = endpoints[tip] - inner
        length = np.linalg.norm(along)
        if length < max_step or not near:  # too short a segment to give the tip a direction
            continue
        reach = _reach(points[near] - endpoints[tip], along / length, lateral, max_step)
        endpoints[tip] += along / length * min(reach, max_extension)
    return Lines(endpoints, lines.segments.copy(), lines.radius.copy(), lines.cluster.copy())


def _reach(offsets: np.ndarray, direction: np.ndarray, lateral: float, max_step: float) -> float:
    """How far the unbroken run of points ahead of the tip goes along ``direction``."""
    ahead = offsets @ direction
    across = np.linalg.norm(offsets - ahead[:, None] * direction, axis=1)
    ahead = np.sort(ahead[(ahead > 0) & (across <= lateral)])
    if len(ahead) == 0 or ahead[0] > max_step:
        return 0.0
    breaks = np.flatnonzero(np.diff(ahead) > max_step)
    return float(ahead[breaks[0]] if len(breaks) else ahead[-1])
