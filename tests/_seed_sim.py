"""Simulated per-view world seed centres from a panicle's ground truth, standing in for the
reconstruction pipeline in the counting tests and benchmark.

Each view detects the seeds its truth ``visible`` row marks, except a random ``miss_rate`` of
them. A detection's centre is the median of the seed's stereo points: for a seed seen from the
camera at ``o`` that is about the point ``c + 0.71 t d`` (``d`` the unit direction from the seed
centre ``c`` to ``o``, ``t`` the ellipsoid's radius along ``d``): the median depth of a sphere's
visible cap, its points spread evenly over the image disc, lies ``sqrt(1/2)`` of the radius in
front of the centre. ``surface=False`` puts it on the centre itself. Then:

- a fraction ``merge_rate`` of the detections are under-segmented: merged with the nearest other
  seed the view detects within 1.3 seed lengths, one centre at their midpoint instead of two;
- per-detection noise ``N(0, detection_sigma)`` per axis (stereo noise, occlusion shifting the
  median);
- registration error: each view's centres move by a small rigid transform (rotation
  ``N(0, rotation_sigma)`` per axis about the head's base, translation ``N(0, registration_sigma)``
  per axis), the residual of the pose graph;
- false detections: ``Poisson(false_rate x detections)`` per view, each beside a detected seed,
  1-2 seed lengths away in a random direction (a husk or branch taken for a seed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CentreNoise:
    registration_sigma: float = 0.0004  # m per axis per view (Fig. 3.12 scale 1: 0.4 mm)
    rotation_sigma: float = 0.0005  # rad per axis per view (Fig. 3.12 scale 1: 0.5 mrad)
    detection_sigma: float = 0.0003  # m per axis per detection
    miss_rate: float = 0.05  # visible seeds the segmenter misses, per view
    merge_rate: float = 0.02  # detections merged with a neighbour, per view
    false_rate: float = 0.02  # false detections per detection, per view
    surface: bool = True  # centre on the visible side (True) or at the seed centre

    def scaled(self, scale: float) -> CentreNoise:
        """Registration and detection noise times ``scale`` (the Fig. 3.12 noise scale)."""
        from dataclasses import replace

        return replace(self, registration_sigma=self.registration_sigma * scale, rotation_sigma=self.rotation_sigma * scale,
                       detection_sigma=self.detection_sigma * scale)


@dataclass
class SimulatedCentres:
    centres: np.ndarray  # (M, 3) world frame
    view: np.ndarray  # (M,) view index of each detection
    seed: np.ndarray  # (M,) true seed index of each detection; -1 false; merged: the nearer seed


def simulate_centres(truth, *, views=None, noise: CentreNoise = CentreNoise(), rng=0) -> SimulatedCentres:
    """World seed centres of every view of ``truth`` (a PanicleGroundTruth with ``visible``)."""
    from phenoskel.geometry import perturb_pose

    rng = np.random.default_rng(rng)
    visible = np.asarray(truth.visible, bool)
    views = range(len(visible)) if views is None else views
    c, R, a = truth.seed_centres, truth.seed_rotations, truth.seed_semi_axes
    length = 2 * float(np.mean(a[:, 0])) if len(a) else 0.004
    out_c, out_v, out_s = [], [], []
    for v in views:
        seen = np.flatnonzero(visible[v] & (rng.random(visible.shape[1]) >= noise.miss_rate))
        if len(seen) == 0:
            continue
        eye = truth.view_poses[v][:3, 3]
        points = c[seen].copy()
        if noise.surface:
            d = eye - points
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            local = np.einsum("nji,nj->ni", R[seen], d)
            t = 1.0 / np.sqrt(np.sum((local / a[seen]) ** 2, axis=1))
            points += 0.71 * t[:, None] * d
        labels = seen.copy()
        if noise.merge_rate > 0 and len(seen) > 1:
            points, labels = _merge(points, labels, c, noise.merge_rate, 1.3 * length, rng)
        points += rng.normal(0.0, noise.detection_sigma, points.shape)
        n_false = int(rng.poisson(noise.false_rate * len(points)))
        if n_false:
            anchor = points[rng.integers(0, len(points), n_false)]
            direction = rng.normal(size=(n_false, 3))
            direction /= np.linalg.norm(direction, axis=1, keepdims=True)
            points = np.vstack([points, anchor + direction * rng.uniform(1.0, 2.0, (n_false, 1)) * length])
            labels = np.concatenate([labels, np.full(n_false, -1)])
        T = perturb_pose(np.eye(4), rotation_sigma=noise.rotation_sigma, translation_sigma=noise.registration_sigma, rng=rng)
        points = points @ T[:3, :3].T + T[:3, 3]
        out_c.append(points)
        out_v.append(np.full(len(points), v))
        out_s.append(labels)
    if not out_c:
        return SimulatedCentres(np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, np.int64))
    return SimulatedCentres(np.vstack(out_c), np.concatenate(out_v).astype(np.int64), np.concatenate(out_s).astype(np.int64))


def _merge(points, labels, centres, rate, reach, rng):
    from scipy.spatial import cKDTree

    distance, nearest = cKDTree(centres[labels]).query(centres[labels], k=2)
    chosen = np.flatnonzero((rng.random(len(labels)) < rate) & (distance[:, 1] <= reach))
    gone = np.zeros(len(labels), bool)
    merged_points, merged_labels = [], []
    for i in chosen:
        j = nearest[i, 1]
        if gone[i] or gone[j]:
            continue
        gone[i] = gone[j] = True
        merged_points.append(0.5 * (points[i] + points[j]))
        merged_labels.append(labels[i])
    if not merged_points:
        return points, labels
    return np.vstack([points[~gone], merged_points]), np.concatenate([labels[~gone], merged_labels])
