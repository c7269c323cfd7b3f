"""Mesh builders for the shapes of synthetic scenes: tubes (canes, cordon, trunk), boxes (posts)
and rectangles (signs, backdrops, test planes). Coordinates are metres, world frame.

Tubes share vertices around and along them, so the renderer shades them smoothly; boxes give
every face its own vertices, so their edges stay sharp.

Examples
--------
>>> cane = tube_mesh(np.array([[0.0, 0, 0], [0.5, 0, 0.1], [1.0, 0, 0]]), 0.004, class_id=1, sides=6)
>>> cane.vertices.shape, cane.triangles.shape
((20, 3), (36, 3))
"""

from __future__ import annotations

import numpy as np

from phenoskel.render.scene import Appearance, Mesh


def tube_mesh(
    centerline: np.ndarray,
    radius: float | np.ndarray,
    *,
    class_id: int,
    instance_id: int = 0,
    appearance: Appearance = Appearance(),
    sides: int = 8,
    caps: bool = True,
) -> Mesh:
    """A tube of ``sides`` facets around a (P, 3) polyline, with radius per point (metres).

    The cross-section frames are carried along the polyline by parallel transport, so the tube
    does not twist. ``caps`` closes both ends with a fan of triangles.
    """
    line = np.asarray(centerline, dtype=np.float64)
    if line.ndim != 2 or line.shape[1] != 3 or len(line) < 2:
        raise ValueError(f"tube_mesh: centerline must be (P, 3) with P >= 2, got shape {line.shape}")
    radii = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(line),))
    if not (np.isfinite(line).all() and np.isfinite(radii).all() and (radii > 0).all()):
        raise ValueError("tube_mesh: centerline and radius must be finite, radius positive")
    if sides < 3:
        raise ValueError(f"tube_mesh: sides must be at least 3, got {sides}")
    normals, binormals = _transport_frames(line)
    angle = np.linspace(0.0, 2.0 * np.pi, sides, endpoint=False)
    offsets = np.cos(angle)[None, :, None] * normals[:, None] + np.sin(angle)[None, :, None] * binormals[:, None]
    rings = line[:, None, :] + radii[:, None, None] * offsets
    vertices = rings.reshape(-1, 3)
    i, j = np.meshgrid(np.arange(len(line) - 1), np.arange(sides), indexing="ij")
    a, b = i * sides + j, i * sides + (j + 1) % sides
    # Wound so that normals point outwards.
    triangles = np.concatenate([np.stack([a, b, a + sides], -1), np.stack([b, b + sides, a + sides], -1)]).reshape(-1, 3)
    if caps:
        start, end = len(vertices), len(vertices) + 1
        vertices = np.vstack([vertices, line[0], line[-1]])
        ring = np.arange(sides)
        last = (len(line) - 1) * sides
        first_fan = np.stack([np.full(sides, start), (ring + 1) % sides, ring], -1)
        last_fan = np.stack([np.full(sides, end), last + ring, last + (ring + 1) % sides], -1)
        triangles = np.vstack([triangles, first_fan, last_fan])
    return Mesh(vertices, triangles, class_id=class_id, instance_id=instance_id, appearance=appearance)


def box_mesh(
    center: np.ndarray,
    size: np.ndarray,
    *,
    class_id: int,
    instance_id: int = 0,
    appearance: Appearance = Appearance(),
    rotation: np.ndarray | None = None,
) -> Mesh:
    """An axis-aligned box of ``size`` (3,) metres around ``center``, optionally rotated (3, 3)."""
    center = np.asarray(center, dtype=np.float64)
    half = np.asarray(size, dtype=np.float64) / 2.0
    if center.shape != (3,) or half.shape != (3,) or not (half > 0).all():
        raise ValueError(f"box_mesh: center and size must be 3-vectors with positive size, got {center}, {size}")
    R = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
    vertices, triangles = [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            normal = np.zeros(3)
            normal[axis] = sign
            u, v = _face_axes(axis)
            corners = [normal + su * u + sv * v for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            base = len(vertices)
            vertices.extend(corners)
            quad = [[base, base + 1, base + 2], [base, base + 2, base + 3]]
            triangles.extend(quad if sign > 0 else [t[::-1] for t in quad])
    vertices = (np.array(vertices) * half) @ R.T + center
    return Mesh(vertices, np.array(triangles), class_id=class_id, instance_id=instance_id, appearance=appearance)


def rectangle_mesh(
    center: np.ndarray,
    u_edge: np.ndarray,
    v_edge: np.ndarray,
    *,
    class_id: int,
    instance_id: int = 0,
    appearance: Appearance = Appearance(),
) -> Mesh:
    """A flat rectangle with edge vectors ``u_edge`` and ``v_edge`` (metres) and uv in [0, 1]."""
    center, u, v = (np.asarray(x, dtype=np.float64) for x in (center, u_edge, v_edge))
    if center.shape != (3,) or u.shape != (3,) or v.shape != (3,) or np.linalg.norm(np.cross(u, v)) == 0:
        raise ValueError("rectangle_mesh: center, u_edge and v_edge must be 3-vectors, the edges not parallel")
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    vertices = center + (uv[:, :1] - 0.5) * u + (uv[:, 1:] - 0.5) * v
    triangles = np.array([[0, 1, 2], [0, 2, 3]])
    return Mesh(vertices, triangles, class_id=class_id, instance_id=instance_id, appearance=appearance, uv=uv)


def _face_axes(axis: int) -> tuple[np.ndarray, np.ndarray]:
    # Two in-face directions whose cross product is +axis, so +sign faces wind outwards.
    eye = np.eye(3)
    return eye[(axis + 1) % 3], eye[(axis + 2) % 3]


def _transport_frames(line: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tangents = np.gradient(line, axis=0)
    lengths = np.linalg.norm(tangents, axis=1, keepdims=True)
    if (lengths == 0).any():
        raise ValueError("tube_mesh: centerline has repeated points")
    tangents /= lengths
    seed = np.eye(3)[np.argmin(np.abs(tangents[0]))]
    normals = np.empty_like(line)
    normal = np.cross(tangents[0], seed)
    for k, t in enumerate(tangents):
        normal = normal - (normal @ t) * t
        normal /= np.linalg.norm(normal)
        normals[k] = normal
    return normals, np.cross(tangents, normals)
