"""Ray-cast renderer of synthetic scenes seen through the flash stereo camera.

One ray per pixel centre is cast with Open3D's ``RaycastingScene`` against all meshes of the
scene merged into one triangle soup (plus an analytic ground plane). Each hit is shaded with a
solid texture, the flash (1/d^2 fall-off, Lambertian) and optional daylight, then exposed
through the sensor model. No shadows and no inter-reflections are modelled: with the flash
next to the lens the visible shadows are thin, and they do not matter to stereo or labels.

Build a :class:`Renderer` once per scene and call it for every view; a vine scan renders many
views of one scene. :func:`render_view` and :func:`render_stereo` are one-shot shortcuts that
also accept a prepared ``Renderer`` in place of the scene.

Examples
--------
>>> from phenoskel.geometry import PinholeCamera, look_at
>>> from phenoskel.render.scene import Scene
>>> from phenoskel.render.shapes import rectangle_mesh
>>> wall = rectangle_mesh([0.0, 0.0, 1.0], [2.0, 0, 0], [0, 2.0, 0], class_id=3, instance_id=7)
>>> cam = PinholeCamera.from_fov(width=64, height=48, hfov_deg=60)
>>> view = render_view(Scene([wall]), cam, np.eye(4))
>>> round(float(view.depth[24, 32]), 5), int(view.class_map[24, 32]), int(view.instance_map[24, 32])
(1.0, 3, 7)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from phenoskel.geometry import PinholeCamera, StereoRig, check_pose
from phenoskel.render.lighting import Lighting, SensorNoise
from phenoskel.render.scene import Appearance, Scene
from phenoskel.render.textures import surface_albedo, texture_pattern, value_noise

GROUND_RANGE = 200.0  # metres; the ground plane ends here (towards the horizon it is sky)
_GROUND = -1  # mesh index of the analytic ground plane in per-hit arrays
_SKY_TINT = np.array([0.80, 0.90, 1.00], dtype=np.float32)
_GRASS_TINT = np.array([0.55, 0.80, 0.35], dtype=np.float32)


@dataclass
class RenderResult:
    """What one camera sees.

    Attributes
    ----------
    rgb : (H, W, 3) uint8
        Gamma-encoded 8-bit colour image.
    depth : (H, W) float32
        z-depth along the optical axis, metres; 0 where the ray hits nothing.
    class_map : (H, W) uint8
        Class id of the surface hit (0 background, also for the ground plane and misses).
    instance_map : (H, W) int32
        Instance id of the surface hit (0 for none).
    normals : (H, W, 3) float32
        Unit shading normals in the CAMERA frame (x right, y down, z forward), turned to face
        the camera; zeros where nothing is hit.
    """

    rgb: np.ndarray
    depth: np.ndarray
    class_map: np.ndarray
    instance_map: np.ndarray
    normals: np.ndarray


@dataclass
class StereoPair:
    """Renderings of the left and right cameras of a rectified rig under one flash."""

    left: RenderResult
    right: RenderResult


@dataclass
class _Hits:
    """Per-hit arrays of one view (only pixels whose ray hit something)."""

    pixel: np.ndarray  # (N,) flat pixel index
    depth: np.ndarray  # (N,) z-depth, metres
    points: np.ndarray  # (N, 3) world frame, metres
    normals: np.ndarray  # (N, 3) world frame, unit, facing the camera
    footprint: np.ndarray  # (N,) size of the pixel on the surface, metres
    mesh: np.ndarray  # (N,) index into the scene's meshes, _GROUND for the ground plane
    primitive: np.ndarray  # (N,) merged triangle index (undefined for the ground)
    barycentric: np.ndarray  # (N, 2) Open3D primitive_uvs


class Renderer:
    """A scene prepared for ray casting: build once, render many views.

    Parameters
    ----------
    scene : Scene
        Meshes in the world frame (metres). Later changes to ``scene`` are not seen.
    """

    def __init__(self, scene: Scene) -> None:
        if not isinstance(scene, Scene):
            raise ValueError(f"Renderer: expected a Scene, got {type(scene).__name__}")
        meshes = scene.meshes
        for k, mesh in enumerate(meshes):
            if not 0 <= int(mesh.class_id) <= 255:
                raise ValueError(f"Renderer: mesh {k} has class_id {mesh.class_id}; class ids must be 0..255")
            if not np.isfinite(mesh.vertices).all():
                raise ValueError(f"Renderer: mesh {k} has NaN or infinite vertices")
        self.ground_height = scene.ground_height
        self.ground_appearance = scene.ground_appearance
        counts = np.array([len(m.triangles) for m in meshes], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum([len(m.vertices) for m in meshes])]).astype(np.int64)
        self.vertices = _concat([m.vertices for m in meshes], (0, 3), np.float32)
        self.triangles = _concat([m.triangles + o for m, o in zip(meshes, offsets)], (0, 3), np.int64)
        self.triangle_mesh = np.repeat(np.arange(len(meshes), dtype=np.int32), counts)
        # Each triangle's three vertex normals side by side: one gather per hit, not four.
        self.corner_normals = _vertex_normals(self.vertices, self.triangles)[self.triangles]
        self.uv = _concat([_uv_or_zeros(m) for m in meshes], (0, 2), np.float32)
        self.mesh_class = np.array([m.class_id for m in meshes], dtype=np.uint8)
        self.mesh_instance = np.array([m.instance_id for m in meshes], dtype=np.int32)
        self.mesh_albedo = _concat([np.asarray(m.appearance.albedo, dtype=np.float32)[None] for m in meshes], (0, 3), np.float32)
        # Meshes whose texture pattern is the same (same texture, scale, strength, uv or not)
        # are shaded together; the albedo multiplies in per mesh.
        keys = [_pattern_key(m.appearance, m.uv is not None) for m in meshes]
        self._patterns = sorted(set(keys))
        self.mesh_pattern = np.array([self._patterns.index(k) for k in keys], dtype=np.int32)
        self._raycaster = o3d.t.geometry.RaycastingScene()
        if len(self.triangles):
            self._raycaster.add_triangles(
                o3d.core.Tensor(self.vertices), o3d.core.Tensor(self.triangles.astype(np.uint32))
            )
        self._rays_cache: dict[tuple, np.ndarray] = {}

    @property
    def triangle_count(self) -> int:
        return len(self.triangles)

    def render(
        self,
        camera: PinholeCamera,
        T_world_cam: np.ndarray,
        *,
        lighting: Lighting = Lighting(),
        noise: SensorNoise = SensorNoise(),
        rng: np.random.Generator | None = None,
        T_world_flash: np.ndarray | None = None,
    ) -> RenderResult:
        """Render one camera at pose ``T_world_cam`` (4x4 world-from-camera, metres).

        ``T_world_flash`` is the pose of the camera whose flash fires (default: this camera);
        the flash sits at ``lighting.flash_offset`` in that camera's frame. ``rng`` drives the
        sensor noise; without it the noise is seeded by ``noise.seed``.
        """
        if not isinstance(camera, PinholeCamera):
            raise ValueError(f"render: camera must be a PinholeCamera, got {type(camera).__name__}")
        T = _single_pose(T_world_cam, "T_world_cam")
        T_flash = T if T_world_flash is None else _single_pose(T_world_flash, "T_world_flash")
        flash_position = T_flash[:3, :3] @ np.asarray(lighting.flash_offset, dtype=float) + T_flash[:3, 3]
        rays_cam = self._camera_rays(camera)
        # einsum, not @: BLAS threads stall when the cores are shared (10x slower here).
        directions = np.einsum("ij,kj->ik", rays_cam, T[:3, :3].astype(np.float32))
        hits = self._intersect(T[:3, 3], directions, focal=min(camera.fx, camera.fy))
        radiance = np.zeros((len(directions), 3), dtype=np.float32)
        radiance[hits.pixel] = self._shade(hits, lighting, flash_position)
        if lighting.background == "day":
            missed = np.ones(len(directions), dtype=bool)
            missed[hits.pixel] = False
            radiance[missed] = _day_backdrop(directions[missed], lighting)
        return self._result(camera, T, hits, noise.expose(radiance, rng))

    def render_stereo(
        self,
        rig: StereoRig,
        T_world_left: np.ndarray,
        *,
        lighting: Lighting = Lighting(),
        noise: SensorNoise = SensorNoise(),
        rng: np.random.Generator | None = None,
    ) -> StereoPair:
        """Render both cameras of ``rig``; one flash on the left camera lights both images.

        The two images get independent noise drawn from one generator.
        """
        if not isinstance(rig, StereoRig):
            raise ValueError(f"render_stereo: rig must be a StereoRig, got {type(rig).__name__}")
        T_left = _single_pose(T_world_left, "T_world_left")
        rng = np.random.default_rng(noise.seed) if rng is None else rng
        options = dict(lighting=lighting, noise=noise, rng=rng, T_world_flash=T_left)
        left = self.render(rig.camera, T_left, **options)
        right = self.render(rig.camera, rig.right_pose(T_left), **options)
        return StereoPair(left, right)

    def _camera_rays(self, camera: PinholeCamera) -> np.ndarray:
        # Camera-frame ray directions with z = 1 (so the hit distance t is the z-depth),
        # undistorted through the camera model; cached per set of intrinsics.
        key = (camera.K.tobytes(), camera.width, camera.height, camera.distortion.tobytes())
        if key not in self._rays_cache:
            u, v = np.meshgrid(np.arange(camera.width, dtype=float), np.arange(camera.height, dtype=float))
            uv = np.stack([u.ravel(), v.ravel()], axis=1)
            self._rays_cache[key] = camera.backproject(uv, np.ones(len(uv))).astype(np.float32)
        return self._rays_cache[key]

    def _intersect(self, origin: np.ndarray, directions: np.ndarray, *, focal: float) -> _Hits:
        rays = np.empty((len(directions), 6), dtype=np.float32)
        rays[:, :3] = origin
        rays[:, 3:] = directions
        if self.triangle_count:
            cast = self._raycaster.cast_rays(o3d.core.Tensor(rays))
            t = cast["t_hit"].numpy()
            primitive = cast["primitive_ids"].numpy()
            barycentric = cast["primitive_uvs"].numpy()
        else:
            t = np.full(len(rays), np.inf, dtype=np.float32)
            primitive = np.zeros(len(rays), dtype=np.uint32)
            barycentric = np.zeros((len(rays), 2), dtype=np.float32)
        on_ground = np.zeros(len(rays), dtype=bool)
        if self.ground_height is not None:
            with np.errstate(divide="ignore", invalid="ignore"):
                t_ground = (np.float32(self.ground_height) - np.float32(origin[2])) / directions[:, 2]
            # Past GROUND_RANGE the flash adds nothing and texture lattice indices overflow.
            on_ground = (t_ground > 0) & (t_ground < t) & (t_ground < GROUND_RANGE)
            t = np.where(on_ground, t_ground, t)
        pixel = np.flatnonzero(np.isfinite(t))
        t_hit, ground = t[pixel], on_ground[pixel]
        d = directions[pixel]
        primitive = primitive[pixel].astype(np.int64)
        primitive[ground] = 0
        mesh = np.where(ground, _GROUND, self.triangle_mesh[primitive] if self.triangle_count else _GROUND)
        barycentric = barycentric[pixel]
        points = origin.astype(np.float32) + t_hit[:, None] * d
        normals = self._hit_normals(primitive, barycentric, ground)
        cos_view = np.einsum("ij,ij->i", normals, d) / np.linalg.norm(d, axis=1)
        normals[cos_view > 0] *= -1.0
        # A pixel covers depth / f metres across the ray, stretched on surfaces seen edge-on.
        footprint = t_hit / np.float32(focal) / np.maximum(np.abs(cos_view), np.float32(0.25))
        return _Hits(pixel, t_hit, points, normals, footprint, mesh.astype(np.int32), primitive, barycentric)

    def _hit_normals(self, primitive: np.ndarray, barycentric: np.ndarray, ground: np.ndarray) -> np.ndarray:
        normals = np.zeros((len(primitive), 3), dtype=np.float32)
        normals[ground] = (0.0, 0.0, 1.0)
        on_mesh = ~ground
        if on_mesh.any():
            corners = self.corner_normals[primitive[on_mesh]]
            u, v = barycentric[on_mesh, :1], barycentric[on_mesh, 1:]
            normals[on_mesh] = corners[:, 0] * (1.0 - u - v) + corners[:, 1] * u + corners[:, 2] * v
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        degenerate = length[:, 0] < 1e-6
        if degenerate.any():  # vertex normals cancelled out: use the flat face normal
            tri = self.vertices[self.triangles[primitive[degenerate]]]
            normals[degenerate] = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            length[degenerate] = np.maximum(np.linalg.norm(normals[degenerate], axis=1, keepdims=True), 1e-12)
        return normals / length

    def _shade(self, hits: _Hits, lighting: Lighting, flash_position: np.ndarray) -> np.ndarray:
        to_flash = flash_position.astype(np.float32) - hits.points
        distance = np.linalg.norm(to_flash, axis=1)
        cos_flash = np.einsum("ij,ij->i", hits.normals, to_flash) / np.maximum(distance, 1e-9)
        irradiance = lighting.flash_irradiance(distance, cos_flash) + lighting.daylight_irradiance(hits.normals)
        return self._albedo(hits) * irradiance[:, None]

    def _albedo(self, hits: _Hits) -> np.ndarray:
        albedo = np.empty((len(hits.pixel), 3), dtype=np.float32)
        ground = hits.mesh == _GROUND
        if ground.any():
            albedo[ground] = surface_albedo(self.ground_appearance, hits.points[ground], footprint=hits.footprint[ground])
        on_mesh = np.flatnonzero(~ground)
        pattern = self.mesh_pattern[hits.mesh[on_mesh]]
        for key_index in np.unique(pattern):
            sel = on_mesh[pattern == key_index]
            appearance, has_uv = _appearance_from_key(self._patterns[key_index])
            uv = None
            if has_uv:
                uv = _interpolate(self.uv, self.triangles[hits.primitive[sel]], hits.barycentric[sel])
            pattern_sel = texture_pattern(appearance, hits.points[sel], uv, footprint=hits.footprint[sel])
            albedo[sel] = pattern_sel * self.mesh_albedo[hits.mesh[sel]]
        return np.clip(albedo, 0.0, 1.0)

    def _result(self, camera: PinholeCamera, T: np.ndarray, hits: _Hits, rgb_flat: np.ndarray) -> RenderResult:
        h, w = camera.height, camera.width
        depth = np.zeros(h * w, dtype=np.float32)
        depth[hits.pixel] = hits.depth
        on_mesh = hits.mesh != _GROUND
        class_map = np.zeros(h * w, dtype=np.uint8)
        class_map[hits.pixel[on_mesh]] = self.mesh_class[hits.mesh[on_mesh]]
        instance_map = np.zeros(h * w, dtype=np.int32)
        instance_map[hits.pixel[on_mesh]] = self.mesh_instance[hits.mesh[on_mesh]]
        normals = np.zeros((h * w, 3), dtype=np.float32)
        normals[hits.pixel] = np.einsum("ij,jk->ik", hits.normals, T[:3, :3].astype(np.float32))  # R^T n
        return RenderResult(
            rgb=rgb_flat.reshape(h, w, 3),
            depth=depth.reshape(h, w),
            class_map=class_map.reshape(h, w),
            instance_map=instance_map.reshape(h, w),
            normals=normals.reshape(h, w, 3),
        )


def render_view(
    scene: Scene | Renderer,
    camera: PinholeCamera,
    T_world_cam: np.ndarray,
    *,
    lighting: Lighting = Lighting(),
    noise: SensorNoise = SensorNoise(),
    rng: np.random.Generator | None = None,
) -> RenderResult:
    """Render one view of ``scene``; see :meth:`Renderer.render`.

    Passing a prepared :class:`Renderer` instead of a Scene skips rebuilding the ray caster.
    """
    renderer = scene if isinstance(scene, Renderer) else Renderer(scene)
    return renderer.render(camera, T_world_cam, lighting=lighting, noise=noise, rng=rng)


def render_stereo(
    scene: Scene | Renderer,
    rig: StereoRig,
    T_world_left: np.ndarray,
    *,
    lighting: Lighting = Lighting(),
    noise: SensorNoise = SensorNoise(),
    rng: np.random.Generator | None = None,
) -> StereoPair:
    """Render the left and right views of ``rig``; see :meth:`Renderer.render_stereo`."""
    renderer = scene if isinstance(scene, Renderer) else Renderer(scene)
    return renderer.render_stereo(rig, T_world_left, lighting=lighting, noise=noise, rng=rng)


def _single_pose(T: np.ndarray, name: str) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"{name}: expected one (4, 4) world-from-camera pose, got shape {T.shape}")
    return check_pose(T, name=name)


def _concat(arrays: list[np.ndarray], empty_shape: tuple[int, ...], dtype) -> np.ndarray:
    return np.concatenate(arrays).astype(dtype) if arrays else np.zeros(empty_shape, dtype=dtype)


def _uv_or_zeros(mesh) -> np.ndarray:
    return mesh.uv if mesh.uv is not None else np.zeros((len(mesh.vertices), 2))


def _vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (unnormalised sums are fine: hits renormalise)."""
    normals = np.zeros_like(vertices)
    if len(triangles) == 0:
        return normals
    tri = vertices[triangles]
    face = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 * area
    for axis in range(3):
        weights = np.repeat(face[:, axis], 3)
        normals[:, axis] = np.bincount(triangles.ravel(), weights=weights, minlength=len(vertices))
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return (normals / np.maximum(length, 1e-20)).astype(np.float32)


def _interpolate(values: np.ndarray, triangles: np.ndarray, barycentric: np.ndarray) -> np.ndarray:
    # Open3D's primitive_uvs (u, v) weight the triangle's 2nd and 3rd vertices.
    u, v = barycentric[:, :1], barycentric[:, 1:]
    return values[triangles[:, 0]] * (1.0 - u - v) + values[triangles[:, 1]] * u + values[triangles[:, 2]] * v


def _pattern_key(appearance: Appearance, has_uv: bool) -> tuple:
    return (appearance.texture, float(appearance.texture_scale), float(appearance.texture_strength), has_uv)


def _appearance_from_key(key: tuple) -> tuple[Appearance, bool]:
    texture, scale, strength, has_uv = key
    return Appearance(albedo=(1.0, 1.0, 1.0), texture=texture, texture_scale=scale, texture_strength=strength), has_uv


def _day_backdrop(directions: np.ndarray, lighting: Lighting) -> np.ndarray:
    """Far-field backdrop for rays that hit nothing: sky above the horizon, grass below."""
    unit = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    elevation = unit[:, 2:3]
    sky = np.float32(lighting.sky_brightness) * (0.75 + 0.25 * elevation) * _SKY_TINT
    grass_texture = 1.0 + 0.4 * value_noise(unit * 300.0, octaves=2, seed=9)[:, None]
    grass = np.float32(lighting.grass_brightness) * grass_texture * _GRASS_TINT
    return np.where(elevation > 0, sky, grass).astype(np.float32)
