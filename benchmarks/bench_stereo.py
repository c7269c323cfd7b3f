"""Stereo accuracy on a rendered textured scene at 0.5-1.5 m: SGBM depth vs the renderer's depth.

The scene: a textured wall slanting from 0.5 m to 1.5 m away, textured posts and boxes at
several depths and thin bark-textured canes in front, lit by the night flash. For each depth
band of the true depth it prints the median absolute and relative depth error of the valid
pixels, the share within 1 %, and the share of pixels with a valid disparity, for all surfaces
and for the canes alone. Two rigs: the default slider rig (612 x 512) and the same optics at
1440 x 1080.

    .venv/bin/python benchmarks/bench_stereo.py [--quick]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from phenoskel.geometry import PinholeCamera, StereoRig, look_at
from phenoskel.render.lighting import Lighting
from phenoskel.render.raycast import Renderer
from phenoskel.render.scene import Appearance, Scene
from phenoskel.render.shapes import box_mesh, rectangle_mesh, tube_mesh
from phenoskel.stereo import SGBMConfig, check_stereo_depth, compute_disparity

OVERRIDES = {}
BANDS = [(0.5, 0.75), (0.75, 1.0), (1.0, 1.25), (1.25, 1.5)]
CANE = 1


def textured_scene(seed: int = 0) -> Scene:
    """Camera at the origin looking along +y (world z up); surfaces 0.5-1.5 m in front."""
    rng = np.random.default_rng(seed)
    wood = Appearance(albedo=(0.45, 0.38, 0.30), texture="bark", texture_scale=0.01, texture_strength=0.6)
    metal = Appearance(albedo=(0.40, 0.41, 0.43), texture="metal", texture_scale=0.008, texture_strength=0.5)
    bark = Appearance(albedo=(0.42, 0.27, 0.16), texture="bark", texture_scale=0.004, texture_strength=0.4)
    # A wall slanting from y = 0.5 m (left) to y = 1.5 m (right), wide enough to fill the view.
    meshes = [rectangle_mesh([0.0, 1.0, 0.0], [1.6, 1.0, 0.0], [0.0, 0.0, 2.0], class_id=3, instance_id=1, appearance=wood)]
    for k, (x, y) in enumerate([(-0.25, 0.7), (0.05, 1.0), (0.3, 1.2)]):
        meshes.append(box_mesh([x, y, -0.1], [0.06, 0.06, 1.2], class_id=3, instance_id=10 + k, appearance=metal))
    for k in range(12):
        depth = rng.uniform(0.55, 1.15)
        x0, x1 = rng.uniform(-0.5, 0.5, 2) * depth
        s = np.linspace(0.0, 1.0, 40)[:, None]
        line = np.hstack([x0 + (x1 - x0) * s, depth + 0.05 * np.sin(3 * s), 0.6 * depth * (1 - 2 * s)])
        meshes.append(tube_mesh(line, 0.005, class_id=CANE, instance_id=100 + k, appearance=bark, sides=10))
    return Scene(meshes)


def rigs() -> dict[str, StereoRig]:
    from phenoskel.synth.rig import SliderRigConfig, slider_rig

    slider = slider_rig(SliderRigConfig())
    f = slider.camera.fx * 1440 / slider.camera.width
    K = np.array([[f, 0, 719.5], [0, f, 539.5], [0, 0, 1.0]])
    return {"slider 612x512": slider, "1440x1080": StereoRig(PinholeCamera(K, 1440, 1080), slider.baseline)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only the slider rig")
    args = parser.parse_args()
    renderer = Renderer(textured_scene())
    T_world_left = look_at([0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    for name, rig in rigs().items():
        if args.quick and name != "slider 612x512":
            continue
        pair = renderer.render_stereo(rig, T_world_left, lighting=Lighting.night(), rng=np.random.default_rng(1))
        config = SGBMConfig.for_depth_range(rig, near=0.45, far=2.0, **OVERRIDES)
        start = time.perf_counter()
        disparity, valid = compute_disparity(pair.left.rgb, pair.right.rgb, config)
        seconds = time.perf_counter() - start
        print(f"\n{name}: f = {rig.camera.fx:.0f} px, b = {rig.baseline} m, disparities "
              f"{config.min_disparity}..{config.min_disparity + config.num_disparities}, SGBM {seconds:.2f} s")
        print(f"{'surfaces':8} {'band m':11} {'pixels':>8} {'valid':>6} {'med |dz| mm':>11} {'med rel %':>9} "
              f"{'p90 rel %':>9} {'<=1 %':>6}")
        canes = pair.left.class_map == CANE
        for label, mask in (("all", None), ("canes", canes)):
            for band in BANDS + [(0.5, 1.5)]:
                r = check_stereo_depth(disparity, valid, pair.left.depth, rig, depth_range=band, mask=mask)
                print(f"{label:8} {band[0]:.2f}-{band[1]:.2f}  {r['pixels']:8d} {r['valid_fraction']:6.3f} "
                      f"{1000 * r['median_abs_error_m']:11.2f} {100 * r['median_rel_error']:9.3f} "
                      f"{100 * r['p90_rel_error']:9.2f} {r['within_1pct']:6.3f}")


if __name__ == "__main__":
    main()
