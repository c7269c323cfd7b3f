"""Refine the frame poses of a linear-slider scan (thesis Sec. 5.3.1).

"After turning stereo pairs into point clouds using SGBM and placing the cameras initially
using robot extrinsics, we fine-tune camera positions by running ICP between frames first
horizontally and then vertically to get a final combined cloud." (Sec. 5.3.1)

- Horizontal: within one camera pair (side or down), each frame is aligned to its neighbour
  along the slider, and the correction found for a frame is carried to the next one before
  it is aligned (the priors' errors are relative to each other, the slider moves smoothly).
- Vertical: each further camera pair, as a block, is aligned to the reference pair's fused
  cloud; the pairs are rigidly mounted on the slider, so one transform fits all its frames.
- The result is moved as a whole so the mean correction relative to the priors is zero:
  ICP only fixes poses relative to each other, the priors fix where the scan is in the world.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from phenoskel.geometry import (
    axis_angle_from_rotation,
    invert_pose,
    make_pose,
    rotation_from_axis_angle,
    transform_points,
)
from phenoskel.registration.icp import ICPConfig, ICPResult, align_icp


@dataclass(frozen=True)
class SliderRegistrationConfig:
    """Options of :func:`register_slider`.

    The thesis gives no thresholds; the acceptance tests below are ours and only stop a failed
    ICP (too few overlapping points, or a jump no kinematic error explains) from replacing the
    prior.
    """

    icp: ICPConfig = field(default_factory=ICPConfig)
    vertical: bool = True  # the second pass of Sec. 5.3.1
    min_fitness: float = 0.2  # an ICP with fewer inlier pairs keeps the prior (ours)
    max_translation: float = 0.08  # largest accepted correction, metres (ours)
    max_rotation_deg: float = 5.0  # largest accepted correction, degrees (ours)
    keep_prior_mean: bool = True  # move the refined scan so the mean correction is zero

    def __post_init__(self) -> None:
        if not 0 <= self.min_fitness <= 1:
            raise ValueError(f"SliderRegistrationConfig.min_fitness must be in [0, 1], got {self.min_fitness!r}")
        if not (self.max_translation > 0 and self.max_rotation_deg > 0):
            raise ValueError("SliderRegistrationConfig: max_translation and max_rotation_deg must be > 0")


@dataclass(frozen=True)
class RegistrationStep:
    """One ICP of the slider registration: ``source`` aligned onto ``target``.

    ``source`` and ``target`` are frame indices for a horizontal step and camera-pair names
    for a vertical one; ``accepted`` is False where the ICP failed the acceptance tests.
    """

    kind: Literal["horizontal", "vertical"]
    source: int | str
    target: int | str
    result: ICPResult
    accepted: bool


@dataclass(frozen=True)
class SliderRegistrationResult:
    """Refined world-from-camera poses (N, 4, 4) and the ICP steps that produced them."""

    poses: np.ndarray
    steps: list[RegistrationStep]


def register_slider(
    clouds: Sequence[np.ndarray],
    priors: np.ndarray,
    *,
    pairs: Sequence[str],
    stations: Sequence[float],
    reference_pair: str | None = None,
    config: SliderRegistrationConfig | None = None,
) -> SliderRegistrationResult:
    """Refine the poses of the frames of a slider scan with ICP, horizontally then vertically.

    Parameters
    ----------
    clouds : sequence of (N_i, 3) arrays
        Each frame's points in its own camera frame, metres.
    priors : (N, 4, 4) array
        World-from-camera pose priors (robot kinematics).
    pairs : sequence of str
        Camera pair of each frame (e.g. ``"side"``, ``"down"``).
    stations : sequence of float
        Position of each frame along the slider (index or metres); sets the horizontal order.
    reference_pair : str, optional
        Pair the others are aligned to vertically; default: the pair of the first frame.
    config : SliderRegistrationConfig, optional

    Returns
    -------
    SliderRegistrationResult

    Examples
    --------
    >>> plane = np.random.default_rng(0).uniform(-1, 1, (500, 3)) * [1, 1, 0] + [0, 0, 1]
    >>> out = register_slider([plane, plane], np.stack([np.eye(4)] * 2), pairs=["side"] * 2, stations=[0, 1])
    >>> out.poses.shape
    (2, 4, 4)
    """
    config = config or SliderRegistrationConfig()
    clouds, priors, pairs, stations = _validate(clouds, priors, pairs, stations)
    reference_pair = pairs[0] if reference_pair is None else reference_pair
    if reference_pair not in pairs:
        raise ValueError(f"register_slider: reference_pair {reference_pair!r} is not one of the pairs {sorted(set(pairs))}")
    poses = priors.copy()
    steps: list[RegistrationStep] = []
    for pair in _unique_in_order(pairs):
        order = sorted((i for i in range(len(pairs)) if pairs[i] == pair), key=lambda i: stations[i])
        steps += _register_horizontal(clouds, priors, poses, order, config)
    if config.vertical:
        steps += _register_vertical(clouds, poses, pairs, reference_pair, config)
    if config.keep_prior_mean:
        poses = _mean_transform(priors @ invert_pose(poses)) @ poses
    return SliderRegistrationResult(poses=poses, steps=steps)


def _register_horizontal(clouds, priors, poses, order, config) -> list[RegistrationStep]:
    steps = []
    for previous, current in zip(order[:-1], order[1:]):
        # Carry the previous frame's correction forward: neighbours share most of their error.
        start = poses[previous] @ invert_pose(priors[previous]) @ priors[current]
        target = transform_points(poses[previous], clouds[previous])
        source = transform_points(start, clouds[current])
        result = align_icp(source, target, config=config.icp)
        accepted = _acceptable(result, config)
        poses[current] = (result.transformation if accepted else np.eye(4)) @ start
        steps.append(RegistrationStep("horizontal", current, previous, result, accepted))
    return steps


def _register_vertical(clouds, poses, pairs, reference_pair, config) -> list[RegistrationStep]:
    target = _fused(clouds, poses, [i for i, p in enumerate(pairs) if p == reference_pair])
    steps = []
    for pair in _unique_in_order(pairs):
        if pair == reference_pair:
            continue
        members = [i for i, p in enumerate(pairs) if p == pair]
        result = align_icp(_fused(clouds, poses, members), target, config=config.icp)
        accepted = _acceptable(result, config)
        if accepted:
            poses[members] = result.transformation @ poses[members]
        steps.append(RegistrationStep("vertical", pair, reference_pair, result, accepted))
    return steps


def _fused(clouds, poses, members) -> np.ndarray:
    parts = [transform_points(poses[i], clouds[i]) for i in members if len(clouds[i])]
    return np.concatenate(parts) if parts else np.empty((0, 3))


def _acceptable(result: ICPResult, config: SliderRegistrationConfig) -> bool:
    T = result.transformation
    angle = np.degrees(np.linalg.norm(axis_angle_from_rotation(T[:3, :3])))
    return (
        result.fitness >= config.min_fitness
        and np.linalg.norm(T[:3, 3]) <= config.max_translation
        and angle <= config.max_rotation_deg
    )


def _mean_transform(transforms: np.ndarray) -> np.ndarray:
    """Mean of small rigid transforms (rotation vectors and translations averaged)."""
    rotvec = np.mean([axis_angle_from_rotation(T[:3, :3]) for T in transforms], axis=0)
    return make_pose(rotation_from_axis_angle(rotvec), transforms[:, :3, 3].mean(axis=0))


def _unique_in_order(values: Sequence[str]) -> list[str]:
    return list(dict.fromkeys(values))


def _validate(clouds, priors, pairs, stations):
    priors = np.asarray(priors, dtype=float)
    n = len(clouds)
    if priors.shape != (n, 4, 4):
        raise ValueError(f"register_slider: priors must be ({n}, 4, 4) for {n} clouds, got {priors.shape}")
    if not np.all(np.isfinite(priors)):
        raise ValueError("register_slider: priors contain NaN or infinite values")
    pairs = [str(p) for p in pairs]
    stations = [float(s) for s in stations]
    if len(pairs) != n or len(stations) != n:
        raise ValueError(f"register_slider: need one pair and one station per cloud ({n}), got {len(pairs)} and {len(stations)}")
    checked = []
    for i, cloud in enumerate(clouds):
        cloud = np.asarray(cloud, dtype=float)
        if cloud.size == 0:
            cloud = cloud.reshape(0, 3)
        if cloud.ndim != 2 or cloud.shape[1] != 3:
            raise ValueError(f"register_slider: cloud {i} must be (N, 3), got shape {cloud.shape}")
        checked.append(cloud)
    return checked, priors, pairs, stations
