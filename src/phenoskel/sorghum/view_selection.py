"""Spatial downsampling of the scan to a double ring of views about 5 cm apart (Sec. 3.3).

The arm stops about 150 times round the panicle on two rings; the reconstruction keeps "images
and poses in the shape of a double ring, spaced 5cm apart" (roughly 85 of them). Each ring is
found, ordered by its angle round the panicle axis, and thinned to the views nearest evenly
spaced stops ``spacing`` apart along the ring.

- **Rings**: frames named ``<ring>_<number>`` (``lower_000``, ``upper_017``) are grouped by the
  part before the number; other names are split by camera height along the panicle axis at the
  largest gap over ``ring_split`` (one ring when there is none).
- **Axis and order**: every camera looks at the panicle axis, so the axis direction is the
  direction all optical axes are perpendicular to, and each ring's centre is the point nearest
  all its optical axes; views are ordered by their angle round that axis.
- **Gaps**: a ring whose kept views leave an angular gap wider than ``max_gap`` times the
  spacing is an open arc: its loop is not closed across the gap (``ViewSelection.closed``), and
  the gap is reported.

Examples
--------
>>> from phenoskel.geometry import look_at
>>> angles = np.linspace(0, 2 * np.pi, 75, endpoint=False)  # 75 stops per ring, 2.85 cm apart
>>> poses = [look_at([0.34 * np.cos(a), 0.34 * np.sin(a), z], [0, 0, z]) for z in (0.05, 0.15) for a in angles]
>>> names = [f"{r}_{k:03d}" for r in ("lower", "upper") for k in range(75)]
>>> selection = select_views(names, np.array(poses))
>>> len(selection.indices), [len(r) for r in selection.rings], selection.closed
(86, [43, 43], [True, True])
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class ViewSelectionConfig:
    """How views are kept (metres)."""

    spacing: float = 0.05  # kept views about 5 cm apart along each ring (Sec. 3.3)
    max_gap: float = 2.5  # a gap wider than this many spacings opens the ring (ours)
    ring_split: float = 0.02  # names without rings: a height gap over this splits two rings (ours)
    min_views_per_ring: int = 3  # fewer views on a ring cannot be registered round it (ours)

    def __post_init__(self) -> None:
        if not self.spacing > 0 or not self.max_gap >= 1 or not self.ring_split > 0:
            raise ValueError(f"ViewSelectionConfig needs spacing > 0, max_gap >= 1 and ring_split > 0, got {self}")
        if self.min_views_per_ring < 2:
            raise ValueError(f"ViewSelectionConfig.min_views_per_ring must be >= 2, got {self.min_views_per_ring}")


@dataclass
class ViewSelection:
    """The kept views.

    Attributes
    ----------
    indices : (K,) int array
        Indices of the kept views into the scan's frames, ring by ring, each ring in angular order.
    rings : list of (n,) int arrays
        Positions into ``indices`` of each ring's views, in angular order.
    ring_names : list of str
    closed : list of bool
        Whether each ring goes all the way round (no gap wider than ``max_gap`` spacings); the
        last view of a closed ring neighbours its first.
    gaps : list of dict
        ``ring``, ``after`` and ``before`` (frame names) and ``metres`` of every gap found.
    axis : (3,) array
        Unit direction of the panicle axis.
    centre : (3,) array
        A point on the axis (the mean of the ring centres).
    radius : (n_rings,) array
        Each ring's median camera distance from the axis, metres.
    angles : (K,) array
        Angle of each kept view round the axis, radians.
    """

    indices: np.ndarray
    rings: list[np.ndarray]
    ring_names: list[str]
    closed: list[bool]
    gaps: list[dict] = field(default_factory=list)
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    centre: np.ndarray = field(default_factory=lambda: np.zeros(3))
    radius: np.ndarray = field(default_factory=lambda: np.zeros(0))
    angles: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ring_of: np.ndarray = field(default_factory=lambda: np.zeros(0, int))

    def to_dict(self, names: list[str]) -> dict:
        """JSON summary with frame names (``names``: all the scan's frame names)."""
        return {
            "views_in_scan": len(names),
            "views_kept": int(len(self.indices)),
            "rings": {ring: [names[self.indices[k]] for k in members] for ring, members in zip(self.ring_names, self.rings)},
            "closed": dict(zip(self.ring_names, self.closed)),
            "gaps": self.gaps,
            "ring_radius_m": [float(r) for r in self.radius],
        }


def select_views(names: list[str], poses: np.ndarray, *, config: ViewSelectionConfig | None = None,
                 keep_all: bool = False) -> ViewSelection:
    """Keep the views of a double-ring scan about ``config.spacing`` apart along each ring.

    Parameters
    ----------
    names : list of str
        Frame names.
    poses : (V, 4, 4) array
        Pose priors (world-from-camera) of the left cameras.
    config : ViewSelectionConfig, optional
    keep_all : bool
        Keep every view (only find the rings, their order and gaps).

    Returns
    -------
    ViewSelection

    Raises
    ------
    ValueError
        Fewer than ``min_views_per_ring`` views on a ring, or cameras that do not look at a
        common axis (all optical axes parallel).
    """
    config = config or ViewSelectionConfig()
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or len(poses) != len(names):
        raise ValueError(f"select_views: need one (4, 4) pose per name, got {poses.shape} for {len(names)} names")
    if len(names) < 2:
        raise ValueError(f"select_views: a panicle scan needs at least 2 views, got {len(names)}")
    centres, optical = poses[:, :3, 3], poses[:, :3, 2]
    axis = _panicle_axis(optical)
    groups, ring_names = _ring_groups(names, centres @ axis, config)
    ring_centres = [_nearest_point_to_lines(centres[g], optical[g]) for g in groups]
    centre = np.mean(ring_centres, axis=0)
    basis = _plane_basis(axis)
    indices, rings, closed, gaps, radii, angle_list, ring_of = [], [], [], [], [], [], []
    for r, (members, name, c) in enumerate(zip(groups, ring_names, ring_centres)):
        offsets = centres[members] - c
        offsets -= np.outer(offsets @ axis, axis)
        radius = float(np.median(np.linalg.norm(offsets, axis=1)))
        angles = np.arctan2(offsets @ basis[1], offsets @ basis[0])
        order = np.argsort(angles, kind="stable")
        members, angles = members[order], angles[order]
        if len(members) < config.min_views_per_ring:
            raise ValueError(f"ring {name!r} has {len(members)} views; at least {config.min_views_per_ring} are needed "
                             "to register round it")
        keep = np.arange(len(members)) if keep_all else _thin_ring(angles, radius, config.spacing)
        members, angles = members[keep], angles[keep]
        steps = np.diff(np.concatenate([angles, [angles[0] + 2 * np.pi]])) * radius
        nominal = 2 * np.pi * radius / max(len(members), 1)
        limit = config.max_gap * max(config.spacing, nominal)
        wide = np.flatnonzero(steps > limit)
        for k in wide:
            gaps.append({"ring": name, "after": names[members[k]], "before": names[members[(k + 1) % len(members)]],
                         "metres": round(float(steps[k]), 4)})
        if len(wide):  # the ring becomes an arc starting after its widest gap
            start = (int(wide[np.argmax(steps[wide])]) + 1) % len(members)
            members, angles = np.roll(members, -start), np.roll(angles, -start)
        rings.append(np.arange(len(indices), len(indices) + len(members)))
        indices.extend(members.tolist())
        angle_list.extend(angles.tolist())
        ring_of.extend([r] * len(members))
        closed.append(len(wide) == 0)
        radii.append(radius)
    return ViewSelection(np.array(indices, dtype=int), rings, ring_names, closed, gaps, axis, centre,
                         np.array(radii), np.array(angle_list), np.array(ring_of, dtype=int))


def _thin_ring(angles: np.ndarray, radius: float, spacing: float) -> np.ndarray:
    """Positions of the views nearest evenly spaced stops ``spacing`` apart round the ring."""
    count = max(1, int(round(2 * np.pi * radius / spacing)))
    if count >= len(angles):
        return np.arange(len(angles))
    step = 2 * np.pi / count
    targets = angles[0] + step * np.arange(count)
    distance = np.abs(np.angle(np.exp(1j * (angles[None, :] - targets[:, None]))))
    nearest = distance.argmin(axis=1)
    near_enough = distance[np.arange(count), nearest] <= step / 2  # a stop in a gap keeps nothing
    return np.unique(nearest[near_enough])


def _panicle_axis(optical: np.ndarray) -> np.ndarray:
    """The direction every optical axis is (nearly) perpendicular to; sign: mostly up (+z)."""
    _, s, vt = np.linalg.svd(optical, full_matrices=False)
    if len(s) < 3 or s[1] < 1e-3 * s[0]:
        raise ValueError("the cameras do not circle the panicle: their optical axes are all parallel")
    axis = vt[-1]
    return axis if axis[2] >= 0 else -axis


def _ring_groups(names: list[str], heights: np.ndarray, config: ViewSelectionConfig):
    parts = [name.rsplit("_", 1) for name in names]
    if all(len(p) == 2 and p[1].isdigit() for p in parts):
        ring_names = list(dict.fromkeys(p[0] for p in parts))
        groups = [np.array([i for i, p in enumerate(parts) if p[0] == ring]) for ring in ring_names]
    else:
        order = np.argsort(heights)
        jumps = np.diff(heights[order])
        if len(jumps) and jumps.max() > config.ring_split:
            cut = int(jumps.argmax()) + 1
            groups, ring_names = [np.sort(order[:cut]), np.sort(order[cut:])], ["lower", "upper"]
        else:
            groups, ring_names = [np.arange(len(names))], ["ring"]
    means = [heights[g].mean() for g in groups]
    order = np.argsort(means, kind="stable")  # lower ring first
    return [groups[k] for k in order], [ring_names[k] for k in order]


def _nearest_point_to_lines(points: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """The point nearest (least squares) to the lines ``points + t directions``."""
    d = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    projector = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
    a = projector.sum(axis=0)
    if np.linalg.cond(a) > 1e8:  # one view, or views that all look the same way: their mean
        return points.mean(axis=0)
    return np.linalg.solve(a, np.einsum("nij,nj->i", projector, points))


def _plane_basis(axis: np.ndarray) -> np.ndarray:
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    return np.stack([u, np.cross(axis, u)])
