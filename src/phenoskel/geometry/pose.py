"""Rigid poses as 4x4 homogeneous matrices.

A pose ``T_world_cam`` maps points from the camera frame into the world frame:
``p_world = T_world_cam @ [p_cam, 1]``. Translations are in metres, rotations in radians.
Every function accepts a single (4, 4) pose or a stack (..., 4, 4).
"""

from __future__ import annotations

import numpy as np


def make_pose(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Build a 4x4 pose from a (3, 3) rotation and a (3,) translation in metres.

    Examples
    --------
    >>> T = make_pose(np.eye(3), [0.0, 0.0, 1.0])
    >>> T[:3, 3].tolist()
    [0.0, 0.0, 1.0]
    """
    rotation = np.asarray(rotation, dtype=float)
    translation = np.asarray(translation, dtype=float)
    if rotation.shape[-2:] != (3, 3) or translation.shape[-1:] != (3,):
        raise ValueError(
            f"make_pose: expected rotation (...,3,3) and translation (...,3), "
            f"got {rotation.shape} and {translation.shape}"
        )
    shape = np.broadcast_shapes(rotation.shape[:-2], translation.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = rotation
    T[..., :3, 3] = translation
    T[..., 3, 3] = 1.0
    return T


def check_pose(T: np.ndarray, *, name: str = "pose") -> np.ndarray:
    """Return ``T`` as a float array after checking it is a rigid (..., 4, 4) transform."""
    T = np.asarray(T, dtype=float)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"{name}: expected a (4, 4) matrix, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    R = T[..., :3, :3]
    RtR = np.einsum("...ji,...jk->...ik", R, R)
    if not np.allclose(RtR, np.eye(3), atol=1e-5) or not np.allclose(T[..., 3, :], [0, 0, 0, 1]):
        raise ValueError(f"{name}: not a rigid transform (rotation not orthonormal or last row != 0 0 0 1)")
    return T


def invert_pose(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid pose, using the transpose of the rotation (exact and cheap)."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    return make_pose(Rt, -np.einsum("...ij,...j->...i", Rt, t))


def compose(*poses: np.ndarray) -> np.ndarray:
    """Compose poses left to right: ``compose(A, B, C) == A @ B @ C``."""
    if not poses:
        return np.eye(4)
    out = np.asarray(poses[0], dtype=float)
    for T in poses[1:]:
        out = out @ np.asarray(T, dtype=float)
    return out


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) pose to (N, 3) points and return (N, 3) points."""
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"transform_points: expected (N, 3) points, got shape {points.shape}")
    T = np.asarray(T, dtype=float)
    # einsum, not ``points @ R.T``: a (N, 3) x (3, 3) product through a multi-threaded BLAS
    # costs 2-4 times more on busy cores (renderers transform every vertex once per view).
    return np.einsum("ij,nj->ni", T[:3, :3], points) + T[:3, 3]


def rotation_from_axis_angle(rotvec: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: a (3,) rotation vector in radians -> (3, 3) rotation matrix."""
    rotvec = np.asarray(rotvec, dtype=float)
    theta = np.linalg.norm(rotvec)
    if theta < 1e-12:
        return np.eye(3)
    k = rotvec / theta
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * (K @ K)


def axis_angle_from_rotation(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotation_from_axis_angle` for angles below pi."""
    R = np.asarray(R, dtype=float)
    cos = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    if theta < 1e-9:
        return np.zeros(3)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return w * theta / (2.0 * np.sin(theta))


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Pose of a camera at ``eye`` looking at ``target`` (OpenCV frame: x right, y down, z forward)."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: viewing direction is parallel to 'up'")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_pose(np.stack([x, y, z], axis=1), eye)


def perturb_pose(
    T: np.ndarray,
    *,
    rotation_sigma: float,
    translation_sigma: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Right-multiply ``T`` by a small random motion (calibration / kinematics error).

    Parameters
    ----------
    rotation_sigma : float
        Standard deviation of each rotation-vector component, radians.
    translation_sigma : float
        Standard deviation of each translation component, metres.
    """
    dR = rotation_from_axis_angle(rng.normal(0.0, rotation_sigma, 3))
    dt = rng.normal(0.0, translation_sigma, 3)
    return np.asarray(T, dtype=float) @ make_pose(dR, dt)


def pose_error(T_estimate: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """Rotation error (degrees) and translation error (metres) between two poses."""
    D = invert_pose(T_true) @ np.asarray(T_estimate, dtype=float)
    angle = np.linalg.norm(axis_angle_from_rotation(D[:3, :3]))
    return float(np.degrees(angle)), float(np.linalg.norm(D[:3, 3]))
