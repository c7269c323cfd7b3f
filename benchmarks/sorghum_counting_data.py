"""Cheap panicle truth for the counting benchmark: seed truth and visibility of the kept views,
without rendering stereo pairs.

    python benchmarks/sorghum_counting_data.py --out /work/data/counting --count 100

Panicle ``i`` is the one ``phenoskel synth panicles --seed 0`` makes (seeded from ``(0, i)``,
species ``i mod 10``), scanned on the double ring with ``--views-per-ring`` stops per ring (44:
4.9 cm apart on the 0.34 m ring, the ~85 views at 5 cm spacing that the reconstruction keeps,
Sec. 3.3). For every view only the seed-instance mask is rendered (first hits of the left
camera, no shading), which is all the 20 % visibility rule needs; that costs a few percent of a
full stereo render. The four lower-ring views 90 degrees apart (stops 0, n/4, n/2, 3n/4) are
also rendered in full (the left RGB image) and segmented by the classical baseline, for the
2D counts of Sec. 3.6.1.

Writes ``OUT/panicle_XXXX/panicle_truth.npz`` (the scan format's truth file), ``OUT/panicle_XXXX/
views_2d.npz`` (``names``, ``truth`` (4, H, W) uint16 instance masks, ``baseline`` (4, H, W) uint16
labels of the classical segmenter) and ``OUT/dataset.csv`` (the dataset-table columns).
Finished panicles are skipped on a rerun.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def make_panicle(index: int, folder: Path, *, seed: int, views_per_ring: int, width: int, height: int) -> dict:
    from phenoskel.atomic import atomic_path
    from phenoskel.datasets.scan import Scan
    from phenoskel.datasets.synthetic import _write_panicle_truth, panicle_dataset_row
    from phenoskel.render.raycast import Renderer
    from phenoskel.sorghum.seed_baseline import segment_seeds_classical
    from phenoskel.synth.panicles import SEED, SPECIES, PanicleConfig, generate_panicle
    from phenoskel.synth.ring_rig import RingRigConfig, _TruthCollector, lighting_for, ring_rig, ring_views

    panicle_seed = int(np.random.SeedSequence([seed, index]).generate_state(1)[0])
    species = list(SPECIES)[index % len(SPECIES)]
    panicle = generate_panicle(PanicleConfig(species=species, label=str((index + 1) % 1000)), seed=panicle_seed)
    config = RingRigConfig(width=width, height=height, views_per_ring=views_per_ring)
    rig = ring_rig(config)
    rng = np.random.default_rng(np.random.SeedSequence([panicle_seed, 3]))
    views = ring_views(config, head_length=panicle.head_length, head_radius=panicle.head_radius, rng=rng)
    renderer = Renderer(panicle.scene)
    tables = renderer._tables
    surface_instance = np.where(tables.class_id == SEED, tables.instance_id, 0).astype(np.uint16)
    collector = _TruthCollector(panicle.ground_truth, rig)
    quarter = [k * views_per_ring // 4 for k in range(4)]
    names_2d, truth_2d, baseline_2d = [], [], []
    for k, view in enumerate(views):
        t, tri, _, _, pixel = renderer.first_hits(rig.camera, view.T_true)
        mask = np.zeros(width * height, np.uint16)
        hit = np.isfinite(t)
        mask[pixel[hit]] = surface_instance[tables.triangle_surface[tri[hit]]]
        mask = mask.reshape(height, width)
        collector.add_mask(view.name, view.T_true, mask)
        if view.ring == "lower" and k in quarter:
            image = renderer.render(rig.camera, view.T_true, lighting=lighting_for("lab"), rng=rng).rgb
            names_2d.append(view.name)
            truth_2d.append(mask)
            baseline_2d.append(segment_seeds_classical(image).labels.astype(np.uint16))
    truth = collector.finish()
    folder.mkdir(parents=True, exist_ok=True)
    with atomic_path(folder / "views_2d.npz") as tmp:
        np.savez_compressed(tmp, names=np.array(names_2d), truth=np.stack(truth_2d), baseline=np.stack(baseline_2d))
    _write_panicle_truth(truth, folder / "panicle_truth.npz")  # written last: marks the panicle done
    return panicle_dataset_row(Scan(name=folder.name, frames=[], ground_truth=truth, kind="panicle"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--count", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--views-per-ring", type=int, default=44)
    parser.add_argument("--resolution", default="720x540")
    args = parser.parse_args()
    from phenoskel.datasets.synthetic import PANICLE_DATASET_COLUMNS, read_panicle_truth, write_dataset_table
    from phenoskel.datasets.scan import Scan
    from phenoskel.datasets.synthetic import panicle_dataset_row

    width, height = (int(v) for v in args.resolution.split("x"))
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for index in range(args.count):
        folder = args.out / f"panicle_{index:04d}"
        if (folder / "panicle_truth.npz").is_file():
            truth = read_panicle_truth(folder / "panicle_truth.npz")
            rows.append(panicle_dataset_row(Scan(name=folder.name, frames=[], ground_truth=truth, kind="panicle")))
            continue
        start, cpu = time.perf_counter(), time.process_time()
        rows.append(make_panicle(index, folder, seed=args.seed, views_per_ring=args.views_per_ring, width=width, height=height))
        print(f"{folder.name} {rows[-1]['species']:<18} seeds {rows[-1]['seed_count']:>5} visible {rows[-1]['visible_seeds']:>5} "
              f"{time.perf_counter() - start:6.1f} s wall {time.process_time() - cpu:6.1f} s CPU", flush=True)
        write_dataset_table(rows, args.out / "dataset.csv", columns=PANICLE_DATASET_COLUMNS)
    write_dataset_table(rows, args.out / "dataset.csv", columns=PANICLE_DATASET_COLUMNS)


if __name__ == "__main__":
    main()
