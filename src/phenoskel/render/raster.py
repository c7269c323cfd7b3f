"""First hits of a pinhole camera's pixel rays by rasterisation, a faster stand-in for ray casting.

For a camera without lens distortion, the ray of pixel (u, v) has the camera-frame direction
d = ((u - cx) / fx, (v - cy) / fy, 1), which is linear in the pixel coordinates. So instead of
tracing every ray through a BVH (Open3D's ``cast_rays``), each triangle visits, row by row, the
span of pixels its three edge functions allow and computes their rays' hits exactly
(Moller-Trumbore, with the numerators written as dot products with d). A z-buffer keeps the
nearest hit. The result is what ray casting returns: for each pixel the distance t
along d (= z-depth), the triangle index and its barycentrics (u, v) weighting the 2nd and 3rd
vertex, inf/0/0 where nothing is hit. Where two surfaces meet within float rounding the
triangle picked can differ from the ray caster's, and a pixel centre exactly on a silhouette
edge counts as a hit.

Work is split into horizontal bands of pixel rows, one band per parallel task, each band
holding the triangles whose bounding box meets it, so threads never write the same pixel.
Triangles reaching behind the camera are clipped against a near plane (0.1 um) for their
bounding box; their rays are still tested against the whole triangle, and any hit at t > 0
counts, as in a ray cast.

Examples
--------
>>> tri_vertices = np.array([[-1.0, -1.0, 2.0], [1.0, -1.0, 2.0], [0.0, 1.0, 2.0]], np.float32)
>>> t, tri, bary = first_hits(tri_vertices, np.array([[0, 1, 2]]), np.eye(4), fx=10.0, fy=10.0,
...                           cx=4.0, cy=4.0, width=9, height=9)
>>> float(t[4 * 9 + 4]), int(tri[4 * 9 + 4]), bool(np.isinf(t[8 * 9]))
(2.0, 0, True)
"""

from __future__ import annotations

import numba as nb
import numpy as np

from phenoskel.geometry import invert_pose
from phenoskel.render.shading import _jit, _parallel

NEAR = 1e-7  # metres; bounding boxes of triangles crossing the camera plane are cut here
BAND_ROWS = 8  # pixel rows per parallel task, handed out one at a time (dense and empty rows balance)
# Edge tolerance, in pixels of distance from the edge: a pixel centre on an edge shared by two
# triangles is never missed by both (an edge along a pixel row included). It also counts a
# centre exactly on a silhouette edge as a hit, where a ray caster may report a miss.
_SLACK = 1e-4


def first_hits(
    vertices: np.ndarray,
    triangles: np.ndarray,
    T_world_cam: np.ndarray,
    *,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    width: int,
    height: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest triangle hit by each pixel's ray, pixels in row-major order.

    Parameters
    ----------
    vertices : (V, 3) float array
        World frame, metres.
    triangles : (T, 3) int array
        Vertex indices.
    T_world_cam : (4, 4) array
        World-from-camera pose.
    fx, fy, cx, cy : float
        Pinhole intrinsics, pixels (no skew, no distortion).
    width, height : int
        Image size, pixels.

    Returns
    -------
    t : (H * W,) float32
        Distance along the ray with unit z (the z-depth), metres; inf where nothing is hit.
    triangle : (H * W,) uint32
        Index of the triangle hit (0 where none).
    barycentric : (H * W, 2) float32
        Weights of the triangle's 2nd and 3rd vertices at the hit.
    """
    T_cam_world = invert_pose(T_world_cam)
    # Every vertex moves into every view's camera: a compiled parallel loop, several times
    # faster than numpy's einsum or a BLAS product on (V, 3) points.
    cam = _to_camera(np.ascontiguousarray(vertices), np.ascontiguousarray(T_cam_world[:3, :3], dtype=np.float64),
                     np.ascontiguousarray(T_cam_world[:3, 3], dtype=np.float64))
    tris = np.ascontiguousarray(triangles, dtype=np.int64)
    boxes = _pixel_boxes(cam, tris, float(fx), float(fy), float(cx), float(cy), int(width), int(height))
    start, order = _band_lists(boxes, int(height), BAND_ROWS)
    n = int(width) * int(height)
    t = np.full(n, np.inf, np.float32)
    hit = np.zeros(n, np.uint32)
    bary = np.zeros((n, 2), np.float32)
    with nb.parallel_chunksize(1):  # numba's default gives each thread one contiguous block of bands
        _rasterise(cam, tris, boxes, start, order, float(fx), float(fy), float(cx), float(cy), int(width), BAND_ROWS, t, hit, bary)
    return t, hit, bary


@_parallel
def _to_camera(vertices, R, t):
    """(V, 3) float64 ``R @ v + t`` of every vertex."""
    cam = np.empty((len(vertices), 3), np.float64)
    for i in nb.prange(len(vertices)):
        x, y, z = np.float64(vertices[i, 0]), np.float64(vertices[i, 1]), np.float64(vertices[i, 2])
        for k in range(3):
            cam[i, k] = R[k, 0] * x + R[k, 1] * y + R[k, 2] * z + t[k]
    return cam


@_parallel
def _pixel_boxes(cam, triangles, fx, fy, cx, cy, width, height):
    """(T, 4) int32 [row0, row1, col0, col1] of the pixel centres a triangle may cover; row0 > row1 if none."""
    boxes = np.empty((len(triangles), 4), np.int32)
    for j in nb.prange(len(triangles)):
        umin, umax, vmin, vmax = np.inf, -np.inf, np.inf, -np.inf
        for e in range(3):
            a, b = triangles[j, e], triangles[j, (e + 1) % 3]
            za, zb = cam[a, 2], cam[b, 2]
            if za >= NEAR:  # the corner itself
                u, v = fx * cam[a, 0] / za + cx, fy * cam[a, 1] / za + cy
                umin, umax, vmin, vmax = min(umin, u), max(umax, u), min(vmin, v), max(vmax, v)
            if (za - NEAR) * (zb - NEAR) < 0:  # the edge crosses the near plane: its crossing point
                s = (NEAR - za) / (zb - za)
                x, y = cam[a, 0] + s * (cam[b, 0] - cam[a, 0]), cam[a, 1] + s * (cam[b, 1] - cam[a, 1])
                u, v = fx * x / NEAR + cx, fy * y / NEAR + cy
                umin, umax, vmin, vmax = min(umin, u), max(umax, u), min(vmin, v), max(vmax, v)
        boxes[j, 0], boxes[j, 1], boxes[j, 2], boxes[j, 3] = 1, 0, 1, 0
        if umin <= umax and umax >= -1 and vmax >= -1 and umin <= width and vmin <= height:
            # the pixel centres enclosing the projection (the per-row spans decide), clipped as
            # floats: a corner near the camera plane projects far beyond int32
            boxes[j, 0] = int(max(0.0, np.floor(vmin)))
            boxes[j, 1] = int(min(height - 1.0, np.ceil(vmax)))
            boxes[j, 2] = int(max(0.0, np.floor(umin)))
            boxes[j, 3] = int(min(width - 1.0, np.ceil(umax)))
    return boxes


BAND_CHUNKS = 64  # triangle chunks filled in parallel; any count gives the same lists


@_parallel
def _band_lists(boxes, height, band_rows):
    """Triangles of each band of ``band_rows`` rows: ``order[start[b]:start[b + 1]]``.

    A bucket fill in parallel over chunks of triangles: each chunk counts its triangles per
    band, so it knows where its part of every band starts and fills it without touching
    another chunk's slots. Within a band the triangles keep their index order (what the
    z-buffer's tie-breaking sees), whatever the number of threads.
    """
    bands = (height + band_rows - 1) // band_rows
    n = len(boxes)
    chunk = (n + BAND_CHUNKS - 1) // BAND_CHUNKS
    counts = np.zeros((BAND_CHUNKS, bands), np.int64)
    for c in nb.prange(BAND_CHUNKS):
        for j in range(c * chunk, min(n, (c + 1) * chunk)):
            if boxes[j, 0] <= boxes[j, 1] and boxes[j, 2] <= boxes[j, 3]:
                for b in range(boxes[j, 0] // band_rows, boxes[j, 1] // band_rows + 1):
                    counts[c, b] += 1
    start = np.zeros(bands + 1, np.int64)
    fill = np.empty((BAND_CHUNKS, bands), np.int64)
    total = 0
    for b in range(bands):
        start[b] = total
        for c in range(BAND_CHUNKS):
            fill[c, b] = total
            total += counts[c, b]
    start[bands] = total
    order = np.empty(total, np.int64)
    for c in nb.prange(BAND_CHUNKS):
        for j in range(c * chunk, min(n, (c + 1) * chunk)):
            if boxes[j, 0] <= boxes[j, 1] and boxes[j, 2] <= boxes[j, 3]:
                for b in range(boxes[j, 0] // band_rows, boxes[j, 1] // band_rows + 1):
                    order[fill[c, b]] = j
                    fill[c, b] += 1
    return start, order


@_jit
def _span(a, inv_a, c, tolerance, left, right):
    """[left, right] cut to where a * col + c >= -tolerance; inv_a = 1 / a (unused when a = 0)."""
    if a > 0:
        return max(left, (-c - tolerance) * inv_a), right
    if a < 0:
        return left, min(right, (-c - tolerance) * inv_a)
    return (left, right) if c >= -tolerance else (left, left - 1.0)


@_jit
def _inverse(a):
    return 1.0 / a if a != 0 else 0.0


@_parallel
def _rasterise(cam, triangles, boxes, start, order, fx, fy, cx, cy, width, band_rows, t_out, hit_out, bary_out):
    for b in nb.prange(len(start) - 1):
        for k in range(start[b], start[b + 1]):
            j = order[k]
            a0, a1, a2 = triangles[j, 0], triangles[j, 1], triangles[j, 2]
            # Moller-Trumbore with origin 0 and direction d: det = d.(e2 x e1), u = d.(e2 x s) / det,
            # v = d.(s x e1) / det, t = e2.(s x e1) / det, with e1, e2 the edges from corner 0, s = -corner 0.
            sx, sy, sz = -cam[a0, 0], -cam[a0, 1], -cam[a0, 2]
            e1x, e1y, e1z = cam[a1, 0] + sx, cam[a1, 1] + sy, cam[a1, 2] + sz
            e2x, e2y, e2z = cam[a2, 0] + sx, cam[a2, 1] + sy, cam[a2, 2] + sz
            nx, ny, nz = e2y * e1z - e2z * e1y, e2z * e1x - e2x * e1z, e2x * e1y - e2y * e1x
            ax, ay, az = e2y * sz - e2z * sy, e2z * sx - e2x * sz, e2x * sy - e2y * sx
            qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
            t_num = e2x * qx + e2y * qy + e2z * qz  # = corner0.n (the plane's offset), so t = t_num / det
            # det has the sign of corner0.n on every ray that meets the plane in front (t > 0)
            side = -(sx * nx + sy * ny + sz * nz)
            if side == 0:  # the plane passes through the camera: the triangle is seen edge-on
                continue
            sign = 1.0 if side > 0 else -1.0
            # u, v and 1 - u - v times det are linear in d = ((col - cx) / fx, (row - cy) / fy, 1):
            # the triangle's three edge functions in pixel coordinates (scalars: no per-triangle
            # allocation in the parallel loop), each >= 0 inside
            wx, wy, wz = nx - ax - qx, ny - ay - qy, nz - az - qz
            au, bu, cu = sign * ax / fx, sign * ay / fy, sign * (az - ax * cx / fx - ay * cy / fy)
            av, bv, cv = sign * qx / fx, sign * qy / fy, sign * (qz - qx * cx / fx - qy * cy / fy)
            aw, bw, cw = sign * wx / fx, sign * wy / fy, sign * (wz - wx * cx / fx - wy * cy / fy)
            iu, iv, iw = _inverse(au), _inverse(av), _inverse(aw)
            # an edge function's slack is _SLACK pixels of distance whatever the edge's slope
            su, sv, sw = _SLACK * (abs(au) + abs(bu)), _SLACK * (abs(av) + abs(bv)), _SLACK * (abs(aw) + abs(bw))
            row0, row1 = max(boxes[j, 0], b * band_rows), min(boxes[j, 1], (b + 1) * band_rows - 1)
            for row in range(row0, row1 + 1):
                left, right = _span(au, iu, bu * row + cu, su, float(boxes[j, 2]), float(boxes[j, 3]))
                left, right = _span(av, iv, bv * row + cv, sv, left, right)
                left, right = _span(aw, iw, bw * row + cw, sw, left, right)
                y = (row - cy) / fy
                det_row, u_row, v_row = ny * y + nz, ay * y + az, qy * y + qz
                for col in range(int(np.ceil(left)), int(np.floor(right)) + 1):
                    x = (col - cx) / fx
                    det = nx * x + det_row
                    if det * sign <= 0:
                        continue
                    inv = 1.0 / det
                    t = t_num * inv
                    p = row * width + col
                    if t > 0 and t < t_out[p]:
                        t_out[p] = t
                        hit_out[p] = j
                        bary_out[p, 0], bary_out[p, 1] = (ax * x + u_row) * inv, (qx * x + v_row) * inv
