"""Ray-cast renderer of synthetic scenes seen through the flash stereo camera.

One ray per pixel centre is traced against all meshes of the scene merged into one triangle
soup (plus an analytic ground plane): for a camera without lens distortion by rasterising the
triangles and testing each pixel's ray exactly (:mod:`phenoskel.render.raster`, 3-4 times
faster), otherwise with Open3D's ``RaycastingScene``; both give the same first hits up to
float rounding where surfaces meet. Each hit is shaded with a solid texture, the flash (1/d^2 fall-off, Lambertian) and optional daylight, then exposed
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
from phenoskel.render import raster, shading
from phenoskel.render.lighting import Lighting, SensorNoise
from phenoskel.render.scene import TEXTURES, Scene

GROUND_RANGE = 200.0  # metres; the ground plane ends here (towards the horizon it is sky)
TILE = 16  # pixels; rays are cast in TILE x TILE blocks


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
        self._tables = _surface_tables(scene)
        self._raycaster = o3d.t.geometry.RaycastingScene()
        if self.triangle_count:
            self._raycaster.add_triangles(
                o3d.core.Tensor(self._tables.vertices), o3d.core.Tensor(self._tables.triangles.astype(np.uint32))
            )
        self._rays_cache: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}

    @property
    def triangle_count(self) -> int:
        return len(self._tables.triangles)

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
        t_hit, primitive, barycentric, rays, pixel = self.first_hits(camera, T)
        n = len(rays)
        rgb = np.empty((n, 3), dtype=np.uint8)
        depth = np.empty(n, dtype=np.float32)
        class_map = np.empty(n, dtype=np.uint8)
        instance_map = np.empty(n, dtype=np.int32)
        normals = np.empty((n, 3), dtype=np.float32)
        f32 = np.float32
        view = shading.Exposure(
            focal=f32(min(camera.fx, camera.fy)),
            R_world_cam=T[:3, :3].astype(np.float32),
            flash_position=flash_position.astype(np.float32),
            flash_power=f32(lighting.flash_power),
            sun=lighting.sun_unit,
            sun_intensity=f32(lighting.sun_intensity),
            sky_ambient=f32(lighting.sky_ambient),
            day_backdrop=lighting.background == "day",
            sky_brightness=f32(lighting.sky_brightness),
            grass_brightness=f32(lighting.grass_brightness),
            **noise.kernel_parameters(rng),
        )
        shading.shade_frame(rays, pixel, t_hit, primitive, barycentric, self._tables, view,
                            rgb, depth, class_map, instance_map, normals)
        h, w = camera.height, camera.width
        return RenderResult(
            rgb=rgb.reshape(h, w, 3),
            depth=depth.reshape(h, w),
            class_map=class_map.reshape(h, w),
            instance_map=instance_map.reshape(h, w),
            normals=normals.reshape(h, w, 3),
        )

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

    def first_hits(
        self, camera: PinholeCamera, T_world_cam: np.ndarray, *, method: str = "auto"
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """First hit of every pixel's ray: t (z-depth, inf for none), triangle index,
        barycentrics (N, 2), the (N, 6) world rays and the flat pixel index of each ray.

        ``method``: "raster" (pinhole cameras only), "raycast" (Open3D) or "auto" (raster
        unless the camera has lens distortion).
        """
        if method not in ("auto", "raster", "raycast"):
            raise ValueError(f"first_hits: method must be 'auto', 'raster' or 'raycast', got {method!r}")
        if method == "raster" and camera.has_distortion:
            raise ValueError("first_hits: rasterising needs a camera without lens distortion")
        T_world_cam = _single_pose(T_world_cam, "T_world_cam")
        use_raster = method == "raster" or (method == "auto" and not camera.has_distortion)
        rays, pixel = self._rays(camera, T_world_cam, tiled=not use_raster)
        if use_raster:  # an empty scene gives no hits here as well
            hits = raster.first_hits(self._tables.vertices, self._tables.triangles, T_world_cam, fx=camera.fx,
                                     fy=camera.fy, cx=camera.cx, cy=camera.cy, width=camera.width, height=camera.height)
        elif self.triangle_count:
            cast = self._raycaster.cast_rays(o3d.core.Tensor.from_numpy(rays))
            hits = cast["t_hit"].numpy(), cast["primitive_ids"].numpy(), cast["primitive_uvs"].numpy()
        else:
            hits = np.full(len(rays), np.inf, np.float32), np.zeros(len(rays), np.uint32), np.zeros((len(rays), 2), np.float32)
        return (*hits, rays, pixel)

    def _camera_rays(self, camera: PinholeCamera, *, tiled: bool) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame ray directions with z = 1 (so the hit distance t is the z-depth),
        undistorted through the camera model, and the flat pixel index of each ray.

        ``tiled``: the rays go tile by tile (TILE x TILE pixels, row-major within a tile), so
        neighbouring rays meet the same BVH nodes, which cuts Open3D's cast by about 15 %;
        otherwise row-major, as the rasteriser writes them. Cached per set of intrinsics.
        """
        key = (camera.K.tobytes(), camera.width, camera.height, camera.distortion.tobytes(), tiled)
        if key not in self._rays_cache:
            v, u = np.divmod(np.arange(camera.width * camera.height), camera.width)
            pixel = np.lexsort((u % TILE, v % TILE, u // TILE, v // TILE)) if tiled else np.arange(len(u))
            uv = np.stack([u[pixel], v[pixel]], axis=1).astype(float)
            rays = camera.backproject(uv, np.ones(len(uv))).astype(np.float32)
            self._rays_cache[key] = rays, pixel
        return self._rays_cache[key]

    def _rays(self, camera: PinholeCamera, T: np.ndarray, *, tiled: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(H * W, 6) float32 rays [origin, direction] in the world frame and their pixels."""
        rays_cam, pixel = self._camera_rays(camera, tiled=tiled)
        return shading.world_rays(rays_cam, T[:3, :3].astype(np.float32), T[:3, 3].astype(np.float32)), pixel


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


def _surface_tables(scene: Scene) -> shading.SurfaceTables:
    """What the shading kernel reads about the scene: all meshes merged into one triangle
    soup, and per surface (the meshes, then the ground plane: class 0, no instance, a checker
    on it laid out in 3D) the look and the labels."""
    meshes = scene.meshes
    counts = np.array([len(m.triangles) for m in meshes], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum([len(m.vertices) for m in meshes])]).astype(np.int64)
    vertices = _concat([m.vertices for m in meshes], (0, 3), np.float32)
    triangles = _concat([m.triangles + o for m, o in zip(meshes, offsets)], (0, 3), np.int64)
    looks = [m.appearance for m in meshes] + [scene.ground_appearance]
    return shading.SurfaceTables(
        vertices=vertices,
        triangles=triangles,
        # Each triangle's three vertex normals side by side: one gather per hit, not four.
        corner_normals=np.ascontiguousarray(_vertex_normals(vertices, triangles)[triangles]),
        uv=_concat([_uv_or_zeros(m) for m in meshes], (0, 2), np.float32),
        triangle_surface=np.repeat(np.arange(len(meshes), dtype=np.int32), counts),
        albedo=np.array([a.albedo for a in looks], dtype=np.float32).reshape(-1, 3),
        texture=np.array([TEXTURES.index(a.texture) for a in looks], dtype=np.int32),
        scale=np.array([a.texture_scale for a in looks], dtype=np.float32),
        strength=np.array([a.texture_strength for a in looks], dtype=np.float32),
        has_uv=np.array([m.uv is not None and m.appearance.texture == "checker" for m in meshes] + [False]),
        class_id=np.array([m.class_id for m in meshes] + [0], dtype=np.uint8),
        instance_id=np.array([m.instance_id for m in meshes] + [0], dtype=np.int32),
        has_ground=scene.ground_height is not None,
        ground_height=np.float32(0.0 if scene.ground_height is None else scene.ground_height),
        ground_range=np.float32(GROUND_RANGE),
        grid=shading.lattice(),
        rotation=shading.rotation(),
    )
