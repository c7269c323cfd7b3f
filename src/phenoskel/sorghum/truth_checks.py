"""Truth checks of the panicle reconstruction on generated scans (beyond the thesis).

The thesis judged its reconstructions without 3D truth (the alpha-beta metrics of Sec. 3.4);
generated scans carry the true camera poses and every seed's identity in every view, so the
registration can be measured directly:

- **pose error** of every kept view, translation (mm, the camera centre's distance) and rotation
  (mrad), after moving the whole registered set onto the truth by one rigid transform
  (:func:`rigid_alignment`): registration fixes the views relative
  to each other, and nothing in the images fixes where the whole set sits in the world (the
  gauge freedom);
- **the common offset**: the mean of the views' translation errors, each in its own true camera
  frame (x right, y down, z along the optical axis), and the median translation error once it is
  taken off. A stereo depth bias shared by every view (a convex seed face matched by a window
  reads deeper than it is) moves every registered camera by the same amount along its own axis,
  which no rigid motion of the whole set removes and no ICP between views can see; the offset
  says how much of the pose error is that, and the rest is the registration's own scatter;
- **seed-centre scatter**: a true seed seen in several views gets one seed centre per view; with
  perfect poses (and stereo) they coincide. Detected seed instances are mapped to true seeds
  through the scan's true instance masks (:func:`true_seed_ids`: the true id covering most of
  the detected mask's pixels, when it covers at least ``min_share`` of them), and each true
  seed's scatter is the RMS distance of its per-view centres from their mean.

Examples
--------
>>> from phenoskel.geometry import look_at
>>> truth = np.array([look_at([0.3 * np.cos(a), 0.3 * np.sin(a), 0.1], [0, 0, 0.1]) for a in np.linspace(0, 6, 8)])
>>> shifted = truth.copy(); shifted[:, :3, 3] += [0.01, 0.0, 0.0]  # the whole set moved by 1 cm
>>> errors = pose_errors(shifted, truth)
>>> round(errors["translation_mm_median"], 6), round(errors["rotation_mrad_median"], 6)
(0.0, 0.0)
"""

from __future__ import annotations

import numpy as np

from phenoskel.geometry import axis_angle_from_rotation, make_pose, transform_points


def rigid_alignment(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """The rigid transform ``G`` (4, 4) that moves the estimated poses onto the true ones best:
    its rotation is the chordal mean of ``R_true R_est^T`` over the views (the rotation that
    minimises the views' rotation errors), its translation puts the centroid of the estimated
    camera centres on the true one.

    Aligning the camera centres alone (Kabsch) would let a few millimetres of centre error
    round a 0.34 m ring tilt the whole set by several mrad and charge that to every view's
    rotation.
    """
    estimate, truth = np.asarray(estimate, float), np.asarray(truth, float)
    if estimate.shape != truth.shape or estimate.ndim != 3 or estimate.shape[1:] != (4, 4) or not len(estimate):
        raise ValueError(f"rigid_alignment: need two (N, 4, 4) stacks of one size, got {estimate.shape} and {truth.shape}")
    u, _, vt = np.linalg.svd(np.einsum("nij,nkj->ik", truth[:, :3, :3], estimate[:, :3, :3]))
    rotation = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    centre_est, centre_true = estimate[:, :3, 3].mean(axis=0), truth[:, :3, 3].mean(axis=0)
    return make_pose(rotation, centre_true - rotation @ centre_est)


def pose_errors(estimate: np.ndarray, truth: np.ndarray, *, names: list[str] | None = None) -> dict:
    """Per-view pose errors after :func:`rigid_alignment`, and their median, mean and maximum.

    Returns
    -------
    dict
        ``translation_mm_median``, ``rotation_mrad_median``, ``*_mean``, ``*_max``,
        ``camera_offset_mm`` (the mean translation error in the views' own camera frames, x, y, z),
        ``translation_mm_median_less_offset`` (the median once that offset is taken off), and
        ``per_view``: ``{name: {"translation_mm": ..., "rotation_mrad": ...}}``.
    """
    estimate, truth = np.asarray(estimate, float), np.asarray(truth, float)
    aligned = rigid_alignment(estimate, truth) @ estimate
    translation = 1000.0 * np.linalg.norm(aligned[:, :3, 3] - truth[:, :3, 3], axis=1)
    in_camera = 1000.0 * np.einsum("nji,nj->ni", truth[:, :3, :3], aligned[:, :3, 3] - truth[:, :3, 3])
    offset = in_camera.mean(axis=0)
    relative = np.einsum("nji,njk->nik", truth[:, :3, :3], aligned[:, :3, :3])
    rotation = 1000.0 * np.array([np.linalg.norm(axis_angle_from_rotation(r)) for r in relative])
    names = names if names is not None else [str(i) for i in range(len(estimate))]
    return {
        "translation_mm_median": float(np.median(translation)),
        "rotation_mrad_median": float(np.median(rotation)),
        "translation_mm_mean": float(np.mean(translation)),
        "rotation_mrad_mean": float(np.mean(rotation)),
        "translation_mm_max": float(np.max(translation)),
        "rotation_mrad_max": float(np.max(rotation)),
        "camera_offset_mm": [round(float(v), 4) for v in offset],
        "translation_mm_median_less_offset": float(np.median(np.linalg.norm(in_camera - offset, axis=1))),
        "per_view": {n: {"translation_mm": round(float(t), 4), "rotation_mrad": round(float(r), 4)}
                     for n, t, r in zip(names, translation, rotation)},
    }


def true_seed_ids(labels: np.ndarray, truth_map: np.ndarray, ids: np.ndarray, *, min_share: float = 0.5) -> np.ndarray:
    """The true seed id of each detected seed ``ids`` of ``labels``, 0 where none covers
    ``min_share`` of its pixels.

    Parameters
    ----------
    labels : (H, W) int array
        Detected seed instances.
    truth_map : (H, W) int array
        The scan's true seed-instance mask of the same image.
    ids : (S,) int array
        Detected ids to map.
    """
    labels, truth_map = np.asarray(labels), np.asarray(truth_map)
    if labels.shape != truth_map.shape:
        raise ValueError(f"true_seed_ids: masks differ in shape: {labels.shape} vs {truth_map.shape}")
    ids = np.asarray(ids, dtype=np.int64)
    out = np.zeros(len(ids), np.int64)
    seeds = labels > 0
    if not seeds.any() or not len(ids):
        return out
    detected, true = labels[seeds].astype(np.int64), truth_map[seeds].astype(np.int64)
    base = int(true.max()) + 1
    keys, counts = np.unique(detected * base + true, return_counts=True)
    pair_detected, pair_true = keys // base, keys % base
    area = np.bincount(detected, minlength=int(max(ids.max(), detected.max())) + 1)
    hit = pair_true > 0
    pair_detected, pair_true, counts = pair_detected[hit], pair_true[hit], counts[hit]
    order = np.lexsort((-counts, pair_detected))  # per detected seed, its largest overlap first
    first = np.ones(len(order), bool)
    first[1:] = pair_detected[order][1:] != pair_detected[order][:-1]
    best_true = np.zeros(len(area), np.int64)
    best_count = np.zeros(len(area), np.int64)
    best_true[pair_detected[order][first]] = pair_true[order][first]
    best_count[pair_detected[order][first]] = counts[order][first]
    valid = (ids > 0) & (ids < len(area))
    chosen = ids[valid]
    out[valid] = np.where(best_count[chosen] >= min_share * np.maximum(area[chosen], 1), best_true[chosen], 0)
    return out


def seed_centre_scatter(centres: list[np.ndarray], true_ids: list[np.ndarray], *, min_views: int = 2) -> dict:
    """How far the per-view centres of each true seed lie from their mean.

    Parameters
    ----------
    centres : list of (S_i, 3) arrays
        World seed centres of each view.
    true_ids : list of (S_i,) int arrays
        True seed id of each (0 = unmatched, left out).
    min_views : int
        Seeds seen in fewer views are left out.

    Returns
    -------
    dict
        ``seeds`` (true seeds measured), ``rms_mm_median``, ``rms_mm_p90``, ``rms_mm_mean``,
        ``views_per_seed_median``, and ``per_seed`` (id -> RMS mm) for the figures.
    """
    points = np.concatenate([np.asarray(c, float).reshape(-1, 3) for c in centres]) if centres else np.zeros((0, 3))
    ids = np.concatenate([np.asarray(t, np.int64).ravel() for t in true_ids]) if true_ids else np.zeros(0, np.int64)
    if len(points) != len(ids):
        raise ValueError(f"seed_centre_scatter: {len(points)} centres but {len(ids)} ids")
    keep = ids > 0
    points, ids = points[keep], ids[keep]
    order = np.argsort(ids, kind="stable")
    points, ids = points[order], ids[order]
    unique, starts, counts = np.unique(ids, return_index=True, return_counts=True)
    rms = {}
    for seed, start, count in zip(unique, starts, counts):
        if count >= min_views:
            group = points[start:start + count]
            rms[int(seed)] = float(1000 * np.sqrt(np.mean(np.sum((group - group.mean(axis=0)) ** 2, axis=1))))
    values = np.array(list(rms.values()))
    nan = float("nan")
    return {
        "seeds": len(rms),
        "rms_mm_median": float(np.median(values)) if len(values) else nan,
        "rms_mm_p90": float(np.percentile(values, 90)) if len(values) else nan,
        "rms_mm_mean": float(np.mean(values)) if len(values) else nan,
        "views_per_seed_median": float(np.median(counts[counts >= min_views])) if len(values) else nan,
        "per_seed": rms,
    }


def world_centres(centres_camera: list[np.ndarray], poses: np.ndarray) -> list[np.ndarray]:
    """Per-view seed centres moved into the world by the views' poses."""
    return [transform_points(T, np.asarray(c, float).reshape(-1, 3)) for c, T in zip(centres_camera, poses)]
