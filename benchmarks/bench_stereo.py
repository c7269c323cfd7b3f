"""Stereo accuracy on a rendered textured scene at 0.5-1.5 m: SGBM depth vs the renderer's depth.

The scene: a textured wall slanting from 0.5 m to 1.5 m away, textured posts and boxes at
several depths and thin bark-textured canes in front, lit by the flash. For each depth
band of the true depth it prints the median absolute and relative depth error of the valid
pixels, the share within 1 %, and the share of pixels with a valid disparity, for all surfaces
and for the canes alone. Two rigs, the default slider rig (612 x 512) and the same optics at
1440 x 1080, each under the night flash and in daylight (Fig. 4.3).

    .venv/bin/python benchmarks/bench_stereo.py [--quick]
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

from phenoskel.classes import CANE
from phenoskel.geometry import PinholeCamera, StereoRig, look_at
from phenoskel.render.lighting import Lighting
from phenoskel.render.raycast import Renderer
from phenoskel.render.scene import Appearance, Scene
from phenoskel.render.shapes import box_mesh, rectangle_mesh, tube_mesh
from phenoskel.stereo import SGBMConfig, check_stereo_depth, compute_disparity

OVERRIDES = {}
BANDS = [(0.5, 0.75), (0.75, 1.0), (1.0, 1.25), (1.25, 1.5)]


def textured_scene(seed: int = 0) -> Scene:
    """Camera at the origin looking along +y (world z up); surfaces 0.5-1.5 m in front.

    Five textured panels, one per view sector, at 0.55 to 1.5 m (farthest on the left, so the
    nearest, with the widest disparities, is far from the left border the right camera does
    not see), each turned 10-20 degrees; bark-textured canes and two metal posts in front.
    """
    rng = np.random.default_rng(seed)
    wood = Appearance(albedo=(0.45, 0.38, 0.30), texture="bark", texture_scale=0.01, texture_strength=0.6)
    metal = Appearance(albedo=(0.40, 0.41, 0.43), texture="metal", texture_scale=0.008, texture_strength=0.5)
    bark = Appearance(albedo=(0.42, 0.27, 0.16), texture="bark", texture_scale=0.004, texture_strength=0.4)
    meshes = []
    sectors = np.radians(np.linspace(-18.0, 30.0, 6))
    depths = [1.5, 1.25, 1.0, 0.78, 0.55]
    for k, depth in enumerate(depths):
        a0, a1 = sectors[k], sectors[k + 1]
        mid = 0.5 * (a0 + a1)
        width = 1.3 * depth * (np.tan(a1) - np.tan(a0))
        turn = np.radians(rng.uniform(10.0, 20.0) * rng.choice([-1, 1]))
        centre = [depth * np.tan(mid), depth, 0.0]
        edge = width * np.array([np.cos(turn), np.sin(turn), 0.0])
        meshes.append(rectangle_mesh(centre, edge, [0.0, 0.0, 1.6 * depth], class_id=3, instance_id=1 + k, appearance=wood))
        for j in range(3):
            cane_depth = rng.uniform(0.5, depth - 0.08) if depth > 0.6 else 0.5
            x0 = cane_depth * np.tan(rng.uniform(a0, a1))
            x1 = x0 + rng.uniform(-0.1, 0.1) * cane_depth
            s = np.linspace(0.0, 1.0, 40)[:, None]
            line = np.hstack([x0 + (x1 - x0) * s, cane_depth + 0.02 * np.sin(3 * s), 0.6 * cane_depth * (1 - 2 * s)])
            meshes.append(tube_mesh(line, 0.005, class_id=CANE, instance_id=100 + 3 * k + j, appearance=bark, sides=10))
    for k, (x, y) in enumerate([(-0.2, 1.1), (0.2, 0.7)]):
        meshes.append(box_mesh([x, y, -0.1], [0.05, 0.05, 1.2], class_id=3, instance_id=10 + k, appearance=metal))
    return Scene(meshes)


def rigs() -> dict[str, StereoRig]:
    from phenoskel.synth.rig import SliderRigConfig, slider_rig

    slider = slider_rig(SliderRigConfig())
    f = slider.camera.fx * 1440 / slider.camera.width
    K = np.array([[f, 0, 719.5], [0, f, 539.5], [0, 0, 1.0]])
    return {"slider 612x512": slider, "1440x1080": StereoRig(PinholeCamera(K, 1440, 1080), slider.baseline)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only the slider rig at night")
    args = parser.parse_args()
    renderer = Renderer(textured_scene())
    T_world_left = look_at([0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    for (name, rig), light in itertools.product(rigs().items(), ("night", "day")):
        if args.quick and (name != "slider 612x512" or light != "night"):
            continue
        lighting = Lighting.night() if light == "night" else Lighting.day()
        pair = renderer.render_stereo(rig, T_world_left, lighting=lighting, rng=np.random.default_rng(1))
        config = SGBMConfig.for_depth_range(rig, near=0.45, far=2.0, **OVERRIDES)
        start = time.perf_counter()
        disparity, valid = compute_disparity(pair.left.rgb, pair.right.rgb, config)
        seconds = time.perf_counter() - start
        print(f"\n{name}, {light}: f = {rig.camera.fx:.0f} px, b = {rig.baseline} m, disparities "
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
