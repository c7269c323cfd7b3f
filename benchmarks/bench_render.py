"""Renderer speed: seconds per 1440 x 1080 frame for scenes of 100k, 500k and 1M triangles.

The scene is a vine-like slab of many thin drooping tubes (canes, 8 facets) plus a few big
surfaces (a post, a cordon, a sign, the row behind, the ground plane), seen from 1.1 m by a
camera with the slider rig's 70 degree field of view under the night flash. For each size it
prints the time to prepare the scene (merge + BVH), the raw Open3D ``cast_rays`` time for the
same 1.56 M rays (the baseline: what a renderer built on Open3D's ray caster pays before any
shading), the renderer's own first hits by rasterisation (``raster``, what ``render`` uses for
a camera without distortion), the full ``Renderer.render`` time (hits, shading, textures,
noise) and the ratio of the render's CPU seconds to the cast's. Medians of ``--repeat``
runs. The first line times the first render in the process, which loads numba's cached
kernels (or compiles them, once per checkout).

    .venv/bin/python benchmarks/bench_render.py [--repeat 3] [--sizes 100000 500000 1000000]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import open3d as o3d

from phenoskel.geometry import PinholeCamera, look_at
from phenoskel.render.lighting import Lighting
from phenoskel.render.raycast import Renderer
from phenoskel.render.scene import Appearance, Scene
from phenoskel.render.shapes import box_mesh, rectangle_mesh, tube_mesh

WIDTH, HEIGHT, HFOV_DEG = 1440, 1080, 70.0
CANE_POINTS, CANE_SIDES = 40, 8
TRIANGLES_PER_CANE = 2 * CANE_SIDES * (CANE_POINTS - 1) + 2 * CANE_SIDES


def cane_scene(triangles: int, seed: int = 0) -> Scene:
    """About ``triangles`` triangles: canes in a 3.2 x 0.6 x 1.2 m slab, plus big surfaces."""
    rng = np.random.default_rng(seed)
    bark = Appearance(albedo=(0.42, 0.27, 0.16), texture="bark", texture_scale=0.004, texture_strength=0.25)
    old_wood = Appearance(albedo=(0.30, 0.25, 0.21), texture="bark", texture_scale=0.01, texture_strength=0.4)
    meshes = [
        box_mesh([0.0, 0.0, 1.0], [0.05, 0.05, 2.0], class_id=3, instance_id=1,
                 appearance=Appearance((0.35, 0.36, 0.38), "metal", 0.01, 0.3)),
        tube_mesh(np.array([[-1.6, 0.0, 1.8], [1.6, 0.0, 1.8]]), 0.03, class_id=2, instance_id=2, appearance=old_wood),
        rectangle_mesh([0.4, -0.1, 1.2], [0.3, 0, 0], [0, 0, 0.3], class_id=5, instance_id=3,
                       appearance=Appearance((0.9, 0.9, 0.9), "checker", 0.125, 1.0)),
        rectangle_mesh([0.0, 2.6, 1.2], [8.0, 0, 0], [0, 0, 2.4], class_id=0, appearance=old_wood),
    ]
    big = sum(len(m.triangles) for m in meshes)
    s = np.linspace(0.0, 1.0, CANE_POINTS)[:, None]
    for k in range(max(0, triangles - big) // TRIANGLES_PER_CANE):
        start = rng.uniform([-1.6, -0.3, 1.0], [1.6, 0.3, 2.2])
        reach = rng.normal(0.0, 0.5, 3) * [1.0, 0.3, 0.5]
        droop = np.array([0.0, 0.0, -rng.uniform(0.1, 0.6)])
        line = start + s * reach + s**2 * droop
        radius = rng.uniform(0.003, 0.006) * (1.0 - 0.5 * s[:, 0])
        meshes.append(tube_mesh(line, radius, class_id=1, instance_id=10 + k, appearance=bark, sides=CANE_SIDES))
    return Scene(meshes, ground_height=0.0)


def median_seconds(fn, repeat: int) -> tuple[float, float]:
    """Median wall-clock and CPU (all threads) seconds of ``repeat`` calls."""
    wall, cpu = [], []
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return float(np.median(wall)), float(np.median(cpu))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--sizes", type=int, nargs="+", default=[100_000, 500_000, 1_000_000])
    args = parser.parse_args()
    camera = PinholeCamera.from_fov(width=WIDTH, height=HEIGHT, hfov_deg=HFOV_DEG)
    T = look_at([0.0, -1.1, 1.6], [0.0, 0.0, 1.6])
    print(f"{WIDTH}x{HEIGHT}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}, Open3D {o3d.__version__}")
    print("wall-clock seconds (CPU seconds of all threads in brackets); other jobs share the cores")
    small = PinholeCamera.from_fov(width=64, height=48, hfov_deg=HFOV_DEG)
    first, first_cpu = median_seconds(lambda: Renderer(cane_scene(1000)).render(small, T), 1)
    print(f"first render in this process (loads the compiled kernels; compiles them in a new checkout): "
          f"{first:.2f} ({first_cpu:.2f})")
    print(f"{'triangles':>10} {'prepare s':>9} {'cast_rays s':>16} {'raster s':>16} {'render s':>16} {'render/cast CPU':>15} {'hit %':>6}")
    for size in args.sizes:
        scene = cane_scene(size)
        start = time.perf_counter()
        renderer = Renderer(scene)
        prepare = time.perf_counter() - start
        # The baseline: Open3D alone on the renderer's rays and BVH.
        rays_tensor = o3d.core.Tensor(renderer._rays(camera, T)[0])
        renderer._raycaster.cast_rays(rays_tensor)  # warm-up: Open3D builds the BVH lazily
        cast, cast_cpu = median_seconds(lambda: renderer._raycaster.cast_rays(rays_tensor), args.repeat)
        renderer.first_hits(camera, T, method="raster")
        rast, rast_cpu = median_seconds(lambda: renderer.first_hits(camera, T, method="raster"), args.repeat)
        view = renderer.render(camera, T, lighting=Lighting.night())
        render, render_cpu = median_seconds(lambda: renderer.render(camera, T, lighting=Lighting.night()), args.repeat)
        hit = 100.0 * float((view.depth > 0).mean())
        print(f"{renderer.triangle_count:10d} {prepare:9.2f} {cast:7.3f} ({cast_cpu:6.3f}) {rast:7.3f} ({rast_cpu:6.3f}) "
              f"{render:7.3f} ({render_cpu:6.3f}) "
              f"{render_cpu / cast_cpu:15.2f} {hit:6.1f}")
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
