"""One-sided view correction of thin canes (ours; the thesis fits point-to-line only).

A stereo camera sees the half of a cane facing it. Point-to-line fitting puts the line at
the centroid of that half-tube, which lies 2r/pi (0.64 r) from the axis toward the camera.
The cylinder objective corrects this on thick segments, where the radius is observable;
on thin canes (radius near the depth noise) it is not, so this step moves their lines by
2r/pi along the viewing direction instead, with r from the radius estimation.
"""

from __future__ import annotations

import numpy as np

from phenoskel.skeleton.lines import Lines


def offset_one_sided_view(lines: Lines, point_to_line: np.ndarray, *, view_direction) -> Lines:
    """Move the endpoints of point-to-line segments 2r/pi along ``view_direction``.

    Parameters
    ----------
    lines : Lines
        Fitted segments with estimated radii (metres).
    point_to_line : (S,) bool
        Segments whose line was fitted point-to-line (the thin ones).
    view_direction : (3,) float
        Direction the camera looks along, in the cloud's frame (any length).

    Returns
    -------
    Lines
        New endpoints; an endpoint moves only when every segment at it is point-to-line (a
        junction with a cylinder-fitted cordon stays on the cordon's axis), by 2/pi times
        the mean radius of those segments.

    Examples
    --------
    >>> ends = np.array([[0.0, 0, 0], [0.1, 0, 0]])
    >>> thin = Lines(ends, np.array([[0, 1]]), np.array([0.00314]), np.array([0]))
    >>> offset_one_sided_view(thin, np.array([True]), view_direction=[0, 2, 0]).endpoints[:, 1].round(4)
    array([0.002, 0.002])
    """
    view = np.asarray(view_direction, dtype=float).reshape(3)
    view = view / np.linalg.norm(view)
    point_to_line = np.asarray(point_to_line, dtype=bool)
    n = len(lines.endpoints)
    ends = lines.segments.ravel()
    incident = np.bincount(ends, minlength=n)
    thin_incident = np.bincount(ends, np.repeat(point_to_line, 2).astype(float), n)
    radius_sum = np.bincount(ends, np.repeat(np.where(point_to_line, lines.radius, 0.0), 2), n)
    moves = (incident > 0) & (thin_incident == incident)
    shift = np.where(moves, 2.0 / np.pi * radius_sum / np.maximum(thin_incident, 1), 0.0)
    endpoints = lines.endpoints + shift[:, None] * view
    return Lines(endpoints, lines.segments.copy(), lines.radius.copy(), lines.cluster.copy())
