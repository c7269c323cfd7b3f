"""Speed, size and truth figures of the synthetic sorghum panicles on the UR5 double ring.

Goals (2 CPU cores): one panicle, all ~150 stereo pairs, <= 60 s at the default 720 x 540 and
<= 3 min at 1440 x 1080; peak memory <= 4 GB; seeds 10-25 px across at 1440 x 1080.

Part 1 (``--species``, default all ten): per species, one panicle generated and seen from all
its views at ``--resolution`` (the seed masks only): seeds, visible, hidden-seed fraction
(seeds visible in no view / all), hand count, seed weight, triangles, generation seconds,
render seconds of one whole frame (one camera), seed size in pixels at 1440 x 1080 (equivalent
diameter of seeds seen whole, scaled from the resolution).
Part 2 (``--cli [SPECIES ...]``): ``phenoskel synth panicles --count 1`` at the default and at
full resolution, each in its own process: wall and CPU time, peak memory, disk.
``--pictures DIR``: one small picture of a panicle per species (for docs/synth_panicles/).

    .venv/bin/python benchmarks/bench_panicles.py [--species all|NAME ...] [--resolution 720x540|full]
                                                   [--views-per-ring 75] [--cli [SPECIES ...]] [--no-species]
                                                   [--pictures DIR]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from phenoskel.synth.panicles import SPECIES, PanicleConfig, generate_panicle
from phenoskel.synth.ring_rig import FULL_WIDTH, RingRigConfig, lighting_for, ring_rig
from phenoskel.synth.seed_visibility import seed_visibility


def peak_mb(who=resource.RUSAGE_SELF) -> float:
    return resource.getrusage(who).ru_maxrss / 1024.0


def bench_species(names: list[str], config: RingRigConfig, seed: int) -> None:
    """Seed truth per species from all views' seed masks (first hits of the left cameras only:
    the masks a full scan writes, without shading or the right images), and the render time
    of one whole frame."""
    from phenoskel.render.raycast import Renderer
    from phenoskel.synth.panicles import SEED
    from phenoskel.synth.ring_rig import _TruthCollector, ring_views

    print(f"# one panicle per species (seed {seed}), {2 * config.views_per_ring} views at "
          f"{config.width}x{config.height}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} "
          "(other jobs share the cores: times are upper bounds)")
    print(f"{'species':>17} {'seeds':>5} {'visible':>7} {'hidden %':>8} {'counted':>7} {'seed g':>6} "
          f"{'triangles':>9} {'gen s':>6} {'frame s':>7} {'seed px @1440 (5-95 %)':>22}")
    rig = ring_rig(config)
    camera = rig.camera
    for name in names:
        t0 = time.perf_counter()
        panicle = generate_panicle(PanicleConfig(species=name), seed=seed)
        t1 = time.perf_counter()
        renderer = Renderer(panicle.scene)
        tables = renderer._tables
        views = ring_views(config, head_length=panicle.head_length, head_radius=panicle.head_radius,
                           rng=np.random.default_rng(np.random.SeedSequence([seed, 3])))
        collector = _TruthCollector(panicle.ground_truth, rig)
        for view in views:
            t_hit, triangle = renderer.first_hits(camera, view.T_true)[:2]
            surface = tables.triangle_surface[triangle]
            hit = np.isfinite(t_hit) & (tables.class_id[surface] == SEED)
            mask = np.where(hit, tables.instance_id[surface], 0).astype(np.uint16)
            collector.add_mask(view.name, view.T_true, mask.reshape(camera.height, camera.width))
        truth = collector.finish()
        light = lighting_for(panicle.background)
        renderer.render(camera, views[0].T_true, lighting=light)
        t2 = time.perf_counter()
        for view in views[:: max(1, len(views) // 6)][:6]:
            renderer.render(camera, view.T_true, lighting=light)
        frame_s = (time.perf_counter() - t2) / 6
        vis = seed_visibility(truth)
        clear = vis.fraction > 0.9  # seeds seen whole: their area is their size
        diameter = 2 * np.sqrt(vis.area[clear] / np.pi) * FULL_WIDTH / config.width
        size = f"{np.percentile(diameter, 5):.1f}-{np.percentile(diameter, 95):.1f}" if diameter.size else "-"
        print(f"{name:>17} {truth.seed_count:>5} {truth.visible_seeds:>7} "
              f"{100 * truth.hidden_seeds / truth.seed_count:>8.1f} {truth.counted_seeds:>7} {truth.seed_weight_g:>6.1f} "
              f"{panicle.scene.triangle_count:>9} {t1 - t0:>6.2f} {frame_s:>7.3f} {size:>22}", flush=True)
    print(f"load average after: {os.getloadavg()[0]:.1f}; peak memory {peak_mb():.0f} MB")


def bench_cli(resolutions: list[str], species: list[str]) -> None:
    """``phenoskel synth panicles --count 1`` in a child process per run: wall and CPU seconds,
    the child's peak memory, size on disk."""
    phenoskel = str(Path(sys.executable).with_name("phenoskel"))
    for resolution in resolutions:
        for name in species:
            out = Path(tempfile.mkdtemp(prefix="phenoskel_panicles_"))
            command = [phenoskel, "synth", "panicles", "--count", "1", "--out", str(out / "ds"), "--seed", "0",
                       "--resolution", resolution, "--species", name]
            load = os.getloadavg()[0]
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
            wall = time.perf_counter() - t0
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
            size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file()) / 1e6
            print(f"# phenoskel {' '.join(command[1:])}")
            print(f"  {wall:.1f} s wall, {cpu:.1f} s CPU, peak memory {after.ru_maxrss / 1024:.0f} MB (largest child "
                  f"so far), {size:.0f} MB on disk, load average {load:.1f} -> {os.getloadavg()[0]:.1f}", flush=True)
            shutil.rmtree(out)


def pictures(folder: Path, seed: int) -> None:
    """One 200 x 300 picture per species: the whole panicle from 0.9 m, flash-lit, lab background."""
    from phenoskel.datasets.io import write_png
    from phenoskel.geometry import PinholeCamera, look_at
    from phenoskel.render.lighting import Lighting, SensorNoise
    from phenoskel.render.raycast import Renderer

    camera = PinholeCamera.from_fov(width=200, height=300, hfov_deg=22.0)
    light = Lighting.night(flash_power=0.4)  # the rig's flash, scaled to 0.9 m
    for name, preset in SPECIES.items():
        panicle = generate_panicle(PanicleConfig(species=name, label="8"), seed=seed)
        middle = 0.15  # the same framing for every species, so their sizes compare
        eye = [0.9, 0.0, middle]
        image = Renderer(panicle.scene).render(camera, look_at(eye, [0.0, 0.0, middle]), lighting=light,
                                               noise=SensorNoise.noiseless()).rgb  # noise-free PNGs stay small
        write_png(folder / f"{name}.png", image)
        print(f"{folder / name}.png: {preset.description}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--species", nargs="+", default=["all"])
    parser.add_argument("--resolution", default="720x540", help="WxH or full")
    parser.add_argument("--views-per-ring", type=int, default=75)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cli", nargs="*", metavar="SPECIES",
                        help="also time the CLI at 720x540 and full resolution for these species (default: forage_tall)")
    parser.add_argument("--no-species", action="store_true", help="skip part 1")
    parser.add_argument("--pictures", type=Path, help="write one picture per species here and stop")
    args = parser.parse_args()
    if args.pictures:
        pictures(args.pictures, args.seed)
        return
    if args.resolution == "full":
        config = RingRigConfig.full_resolution(views_per_ring=args.views_per_ring)
    else:
        width, height = (int(v) for v in args.resolution.split("x"))
        config = RingRigConfig(width=width, height=height, views_per_ring=args.views_per_ring)
    names = list(SPECIES) if args.species == ["all"] else args.species
    if not args.no_species:
        bench_species(names, config, args.seed)
    if args.cli is not None:
        bench_cli(["720x540", "full"], args.cli or ["forage_tall"])


if __name__ == "__main__":
    main()
