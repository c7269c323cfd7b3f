"""The demo: the main job of phenoskel on generated data, in four parts.

1. ``stereo/``: a small synthetic vine seen by the flash stereo camera (Fig. 4.3b), SGBM
   disparity (Sec. 5.3.1), points carrying the pixel labels, and a check against true depth.
2. ``vine/``: one procedural Concord vine scanned by the slider rig (Fig. 4.2, 14 stereo
   pairs), run through the whole vine pipeline of Fig. 5.2: segmentation with the shipped
   UNet (Ch. 4), stereo, registration, fusion, skeleton (Sec. 5.3.2), reprojection IoU
   (Sec. 5.4.1) and the pruning-weight features (Sec. 5.5.1), checked against the truth.
3. ``sorghum/``: one procedural sorghum panicle scanned on the UR5 double ring (Sec. 3.2, a
   reduced ring of views at the thesis's 1440x1080 to keep the demo short) with its exact seed
   truth, seed instance segmentation (Sec. 3.3.1) of its images by the shipped seed network
   and by the classical baseline, both scored against that truth, then the reconstruction on
   seed landmarks (Sec. 3.3.2), the 3D seed count (Sec. 3.3.3) and the alpha-beta metric
   (Sec. 3.4), checked against the truth.
4. ``seedling/``: a generated maize seedling, its cloud in millimetres, skeletonized with the
   scale-aware defaults (units and every length from the cloud itself, as
   ``phenoskel skeletonize`` does) and checked against its true graph: the skeletonizer is
   not tied to vines.

    phenoskel demo --out results/demo
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from phenoskel.classes import CANE, CORDON, POST

log = logging.getLogger(__name__)

DEMO_SEED = 0
COMMAND = "demo"


DEMO_PANICLE_SPECIES = "dwarf_white"  # the smallest preset: the demo stays within its few minutes
DEMO_VIEWS_PER_RING = 16  # of the rig's 75: neighbours close enough to register, within the demo's minutes
DEMO_SEEDLING_SEED = 10  # a 29 cm maize with five leaves rising close to its stem
DEMO_SCORED_VIEWS = 8  # images whose seeds both segmenters score (every k-th view of both rings)


def run_demo(out: Path, *, vine_rig=None, panicle_rig=None, force: bool = False) -> Path:
    """Run the four parts of the demo into ``out/stereo``, ``out/vine``, ``out/sorghum`` and
    ``out/seedling``;
    returns the results folder. What each part found, and where, is logged (INFO, logger
    ``phenoskel.demo``).

    ``out`` is new, empty or an earlier demo result (replaced when the demo completes; see
    :func:`phenoskel.outputs.result_folder`); ``force`` also replaces another command's
    result. ``vine_rig`` (a ``SliderRigConfig``) and ``panicle_rig`` (a ``RingRigConfig``)
    override the rigs, e.g. tiny ones in tests.
    """
    from phenoskel.outputs import check_out, result_folder

    final = check_out(out, command=COMMAND, force=force)
    with result_folder(out, command=COMMAND, force=force) as folder:
        stereo_demo(folder / "stereo", shown=final / "stereo")
        vine_demo(folder / "vine", rig=vine_rig, shown=final / "vine")
        report_demo(folder / "vine" / "result", folder / "vine" / "report.html", shown=final / "vine" / "report.html")
        sorghum_demo(folder / "sorghum", rig=panicle_rig, shown=final / "sorghum")
        report_demo(folder / "sorghum" / "reconstruction", folder / "sorghum" / "report.html",
                    shown=final / "sorghum" / "report.html")
        seedling_demo(folder / "seedling", shown=final / "seedling")
    return final


def seedling_demo(out: Path, *, shown: Path | None = None) -> None:
    """A generated maize seedling in millimetres through the scale-aware skeletonizer; log its
    scores against the true graph and where the files are."""
    from phenoskel.pointcloud import PointCloud, write_cloud
    from phenoskel.skeleton import write_skeleton
    from phenoskel.skeleton.metrics import score_skeleton
    from phenoskel.skeleton.plant import skeletonize_plant
    from phenoskel.skeleton.scale import UNIT_TO_METRES
    from phenoskel.synth.seedlings import generate_seedling

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plant = generate_seedling(DEMO_SEEDLING_SEED, kind="maize")
    millimetres = plant.points * 1000
    write_cloud(out / "seedling.ply", PointCloud(millimetres))
    result = skeletonize_plant(millimetres, warn=log.warning)
    write_skeleton(result.skeleton, out / "skeleton", units=result.units)
    skeleton, scale, tolerance = result.skeleton.scaled(UNIT_TO_METRES[result.units]), result.scale, 0.002  # in metres
    scores = score_skeleton(skeleton, plant.centrelines, plant.radii, spacing=0.0005, tolerances=(tolerance,),
                            junction_tolerance=0.005, attach_tolerance=0.001)
    log.info(f"seedling: a {plant.height * 100:.0f} cm maize plant, {len(millimetres)} points read as {result.units}; "
             f"branch thickness {scale.thickness * 1000:.1f} mm, voxel {scale.voxel_size * 1000:.1f} mm "
             f"(vine lengths x {scale.factor:.2f})")
    log.info(f"seedling skeleton against its true stem and leaf midribs: recall {scores.recall[tolerance]:.3f}, "
             f"precision {scores.precision[tolerance]:.3f} within 2 mm, length {scores.length_ratio:.2f} x the truth, "
             f"{sum(skeleton.stage_seconds.values()):.2f} s")
    shown = Path(shown or out).resolve()
    log.info(f"seedling cloud (mm) and skeleton (PLY, CSV, SWC, PNG; mm): {shown / 'seedling.ply'}, {shown / 'skeleton'}")


def report_demo(results: Path, out: Path, *, shown: Path | None = None) -> None:
    """The HTML report of one part's results (:func:`phenoskel.report.write_report`), as
    ``phenoskel report RESULTS --out FILE`` writes it."""
    from phenoskel.report import write_report

    write_report(results, out)
    log.info(f"HTML report (tables, figures, 3D view; opens offline in a browser): {shown or out}")


def stereo_demo(out: Path, *, shown: Path | None = None) -> None:
    """Render, match and lift one stereo pair; write pictures and a PLY to ``out``.

    ``shown`` is the folder named in the messages (where ``out`` ends up), ``out`` by default.
    """
    import cv2

    from phenoskel.datasets.io import write_png
    from phenoskel.datasets.synthetic import CLASS_COLOURS
    from phenoskel.geometry import PinholeCamera, StereoRig, look_at
    from phenoskel.pointcloud import write_cloud
    from phenoskel.render.lighting import Lighting
    from phenoskel.render.raycast import render_stereo
    from phenoskel.stereo import SGBMConfig, check_stereo_depth, compute_disparity, disparity_to_points

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(DEMO_SEED)

    # 1. A few canes on a cordon, a post, the ground; the camera 1.1 m away, level with the cordon.
    scene = demo_scene(rng)
    rig = StereoRig(PinholeCamera.from_fov(width=720, height=540, hfov_deg=70.0), baseline=0.11)
    T_world_left = look_at([0.0, -1.1, 1.6], [0.0, 0.0, 1.6])

    # 2. Render the stereo pair under the night flash.
    pair = render_stereo(scene, rig, T_world_left, lighting=Lighting.night(), rng=rng)

    # 3. Disparity, searched over the 0.7-3 m the scene spans.
    disparity, valid = compute_disparity(pair.left.rgb, pair.right.rgb, SGBMConfig.for_depth_range(rig, near=0.7, far=3.0))

    # 4. Points in the left camera frame, with colour, class and instance of their pixel.
    labels = {"class": pair.left.class_map, "instance": pair.left.instance_map}
    cloud = disparity_to_points(disparity, valid, rig, image=pair.left.rgb, labels=labels)

    # 5. How far stereo is from the renderer's true depth, on the canes and overall.
    canes = check_stereo_depth(disparity, valid, pair.left.depth, rig, mask=pair.left.class_map == CANE)
    everything = check_stereo_depth(disparity, valid, pair.left.depth, rig)

    # 6. Pictures and the cloud.
    write_png(out / "left.png", pair.left.rgb)
    write_png(out / "right.png", pair.right.rgb)
    write_png(out / "disparity.png", _colour_disparity(disparity, valid, cv2))
    write_png(out / "labels.png", _label_overlay(pair.left.rgb, pair.left.class_map, CLASS_COLOURS))
    write_cloud(out / "cloud.ply", cloud)

    log.info(f"rendered {rig.camera.width}x{rig.camera.height} stereo pair of {scene.triangle_count} triangles")
    for name, r in (("canes", canes), ("all surfaces", everything)):
        log.info(
            f"stereo vs true depth, {name}: median error {1000 * r['median_abs_error_m']:.1f} mm "
            f"({100 * r['median_rel_error']:.2f} % of depth), valid pixels {100 * r['valid_fraction']:.0f} %"
        )
    log.info(f"cloud: {len(cloud)} points with colour, class and instance")
    log.info(f"wrote left.png right.png disparity.png labels.png cloud.ply to {Path(shown or out).resolve()}")


def vine_demo(out: Path, *, rig=None, shown: Path | None = None) -> None:
    """Generate one vine scan and run the vine pipeline on it; log where the results are
    (under ``shown``, the folder ``out`` ends up as; ``out`` by default)."""
    from phenoskel.datasets import write_scan
    from phenoskel.synth.rig import SliderRigConfig, scan_vine
    from phenoskel.synth.vines import generate_vine
    from phenoskel.vine.pipeline import VinePipelineConfig, run_scan

    out = Path(out)
    log.info("generating one vine and scanning it with the slider rig (14 stereo pairs) ...")
    scan = scan_vine(generate_vine(seed=DEMO_SEED), rig or SliderRigConfig(), seed=DEMO_SEED, name="demo_vine")
    scan_folder = write_scan(scan, out / "scan")
    log.info("running the vine pipeline (segmentation, stereo, registration, fusion, skeleton, IoU) ...")
    result = run_scan(scan_folder, out / "result", VinePipelineConfig(labels="model"))

    phenotypes = result.phenotypes
    truth = phenotypes.get("truth", {})
    skeleton = truth.get("skeleton", {})
    log.info(f"skeleton: {phenotypes['skeleton']['segments']} segments in {phenotypes['clusters']} clusters, "
          f"{phenotypes['skeleton_length']:.1f} m of cane")
    log.info(f"reprojection IoU (Sec. 5.4.1): mean {phenotypes['iou_mean']:.3f} over {len(phenotypes['iou_per_image'])} images")
    if skeleton:
        log.info("against the true centrelines: "
              + ", ".join(f"F1@{tau} {skeleton[f'f1@{tau}']:.3f}" for tau in ("5mm", "1cm", "2cm")))
    if "pruning_weight_kg" in truth:
        log.info(f"true pruning weight {truth['pruning_weight_kg']:.2f} kg; features: cane voxels "
              f"{phenotypes['cane_voxels']}, cordon voxels {phenotypes['cordon_voxels']}, "
              f"cane pixels {phenotypes['cane_pixels']}")
    log.info(f"pipeline time {result.timings['total']:.1f} s: "
          + ", ".join(f"{k} {v:.1f}" for k, v in result.timings.items() if k != "total"))
    shown = Path(shown or out).resolve()
    result_dir = shown / "result"
    log.info(f"scan (images, labels, calibration, poses, truth): {shown / scan_folder.name}")
    log.info(f"overlays (Fig. 5.9): {result_dir / 'figures'}")
    log.info(f"skeleton (PLY, CSV, SWC, PNG): {result_dir / 'skeleton'}")
    log.info(f"phenotypes: {result_dir / 'phenotypes.json'}")


def sorghum_demo(out: Path, *, rig=None, shown: Path | None = None) -> None:
    """Generate and scan one panicle, segment its seeds and score them against the truth;
    log where the results are (under ``shown``, where ``out`` ends up; ``out`` by default)."""
    from phenoskel.sorghum.seed_data import find_seed_images
    from phenoskel.sorghum.seed_eval import evaluate_seeds, make_segmenter
    from phenoskel.sorghum.seed_metrics import write_seed_report
    from phenoskel.synth.panicles import PanicleConfig, generate_panicle
    from phenoskel.synth.ring_rig import RingRigConfig, write_panicle_scan

    out = Path(out)
    rig = rig or RingRigConfig.full_resolution(views_per_ring=DEMO_VIEWS_PER_RING)  # the seed model's scale
    log.info(f"generating one {DEMO_PANICLE_SPECIES} panicle and scanning it on the double ring "
          f"({2 * rig.views_per_ring} stereo pairs, {rig.width}x{rig.height}) ...")
    panicle = generate_panicle(PanicleConfig(species=DEMO_PANICLE_SPECIES, label="1"), seed=DEMO_SEED)
    scan = write_panicle_scan(panicle, out / "scan", rig, seed=DEMO_SEED, name="demo_panicle")
    row = scan.metadata["row"]
    log.info(f"panicle truth: {row['seed_count']} seeds ({row['visible_seeds']} visible in some view, "
          f"{row['hidden_seeds']} hidden), {row['seed_weight_g']:.1f} g of seed, hand count {row['counted_seeds']}")

    images = find_seed_images(out / "scan")
    images = images[:: max(1, len(images) // DEMO_SCORED_VIEWS)][:DEMO_SCORED_VIEWS]
    log.info("segmenting the seeds of every image (seed network and classical baseline, Sec. 3.3.1) ...")
    baseline = evaluate_seeds(images, make_segmenter("baseline"))
    try:
        network = evaluate_seeds(images, make_segmenter("network"))
    except FileNotFoundError as exc:  # a source checkout without the shipped seed model
        log.warning(f"{exc}; scoring the baseline only")
        network = None
    shown_eval, method = (network, "network") if network is not None else (baseline, "baseline")
    extra = {"method": method, "scan": "demo_panicle",
             "baseline": {k: v for k, v in baseline.scores.to_dict().items() if k != "per_image"}}
    write_seed_report(shown_eval.scores, out / "seeds", extra=extra, title=method)
    for label, evaluation in (("seed network", network), ("baseline", baseline)):
        if evaluation is None:
            continue
        scores = evaluation.scores
        log.info(f"{label} against the truth masks: F1@IoU0.5 {scores.instance_f1:.3f} (precision {scores.precision:.3f}, "
              f"recall {scores.recall:.3f}), touching seeds F1 {scores.touching_f1:.3f}, count error "
              f"{scores.count_mae:.1f} seeds per image, {evaluation.seconds_per_image:.2f} s per image")
    shown = Path(shown or out).resolve()
    reconstruct_demo(out / "scan", out / "reconstruction", seeds=method)
    log.info(f"panicle scan (images, seed masks, poses, truth, contact sheet): {shown / 'scan'}")
    log.info(f"seed scores and figures: {shown / 'seeds'}")
    log.info(f"reconstruction, count and metric (result.json, clouds, seed_sites.ply, figures): {shown / 'reconstruction'}")


def reconstruct_demo(scan: Path, out: Path, *, seeds: str) -> None:
    """The rest of Ch. 3 on the demo panicle: registration on seed landmarks (Sec. 3.3.2), the
    3D count (Sec. 3.3.3) and the alpha-beta metric (Sec. 3.4), checked against the truth."""
    from phenoskel.sorghum.pipeline import SorghumConfig, run_panicle_scan

    log.info("reconstructing the panicle: seed landmarks, mask-shift priors, ICP + pose graph, 3D count, "
          "alpha-beta metric (Sec. 3.3-3.4) ...")
    result = run_panicle_scan(scan, out, SorghumConfig(seeds="model" if seeds == "network" else "baseline"))
    r, truth = result.result, result.result.get("truth", {})
    log.info(f"  {len(result.view_names)} views registered in {result.timings['total']:.0f} s; pose error vs truth: "
          f"median {truth['pose_error_mm_median']:.2f} mm, {truth['rotation_mrad_median']:.2f} mrad "
          f"(arm priors {truth['prior_pose_error_mm_median']:.2f} mm, {truth['prior_rotation_mrad_median']:.2f} mrad)")
    log.info(f"  seed count {r['seed_count']} (truth: {truth['visible_seeds']} visible in the kept views, "
          f"{truth['total_seeds']} on the panicle); seed sites precision {truth['site_precision']:.2f}, "
          f"recall of visible seeds {truth['site_visible_recall']:.2f}")
    if r.get("seed_volume_cm3") is not None:
        log.info(f"  seed diameter {r['seed_size']['diameter_mm']:.2f} mm from {r['seed_size']['seeds']} seed masks, "
                 f"total seed volume {r['seed_volume_cm3']:.1f} cm^3 (the predictor of seed weight)")
    if r.get("seed_packing") is not None:
        log.info(f"  seed packing {r['seed_packing']:.3f}: the share of the sites' hull the counted seeds fill; the "
                 f"regression corrects the count for the seeds hidden inside dense heads by it "
                 f"({r['counting']['split_sites']} sites split in two by their views)")
    log.info(f"  alpha-beta-MSE {r['ab_mse']:.4f}, alpha-beta-SSIM {r['ab_ssim']:.4f} (no truth needed)")


def demo_scene(rng: np.random.Generator):
    """A cordon at 1.8 m with drooping bark-textured canes, a metal post, the ground (metres)."""
    from phenoskel.render.scene import Appearance, Scene
    from phenoskel.render.shapes import box_mesh, tube_mesh

    bark = Appearance(albedo=(0.42, 0.27, 0.16), texture="bark", texture_scale=0.004, texture_strength=0.4)
    old_wood = Appearance(albedo=(0.30, 0.25, 0.21), texture="bark", texture_scale=0.01, texture_strength=0.5)
    metal = Appearance(albedo=(0.35, 0.36, 0.38), texture="metal", texture_scale=0.01, texture_strength=0.4)
    cordon = np.stack([np.linspace(-1.5, 1.5, 30), np.zeros(30), 1.8 + 0.02 * np.sin(np.linspace(0, 6, 30))], 1)
    meshes = [
        tube_mesh(cordon, 0.02, class_id=CORDON, instance_id=1, appearance=old_wood, sides=12),
        box_mesh([-0.25, 0.05, 0.95], [0.05, 0.05, 1.9], class_id=POST, instance_id=2, appearance=metal),
    ]
    s = np.linspace(0.0, 1.0, 40)[:, None]
    for k, x in enumerate(np.linspace(-1.2, 1.2, 14)):
        start = np.array([x, 0.0, 1.82])
        reach = np.array([rng.uniform(-0.4, 0.4), rng.uniform(-0.35, 0.25), rng.uniform(0.1, 0.4)])
        droop = np.array([0.0, 0.0, -rng.uniform(0.5, 1.0)])
        line = start + s * reach + s**2 * droop
        radius = rng.uniform(0.004, 0.006) * (1.0 - 0.5 * s[:, 0])
        meshes.append(tube_mesh(line, radius, class_id=CANE, instance_id=10 + k, appearance=bark, sides=8))
    return Scene(meshes, ground_height=0.0)


def _colour_disparity(disparity: np.ndarray, valid: np.ndarray, cv2) -> np.ndarray:
    """Turbo colour map over the valid range; invalid pixels black."""
    if not valid.any():
        return np.zeros(disparity.shape + (3,), dtype=np.uint8)
    low, high = np.percentile(disparity[valid], [1, 99])
    scaled = np.clip((disparity - low) / max(high - low, 1e-6), 0.0, 1.0)
    bgr = cv2.applyColorMap((255 * scaled).astype(np.uint8), cv2.COLORMAP_TURBO)
    rgb = bgr[:, :, ::-1].copy()
    rgb[~valid] = 0
    return rgb


def _label_overlay(image: np.ndarray, class_map: np.ndarray, colours: np.ndarray, alpha: float = 0.5) -> np.ndarray:
    out = image.astype(np.float32)
    labelled = class_map > 0
    colour = colours[np.clip(class_map, 0, len(colours) - 1)].astype(np.float32)
    out[labelled] = (1 - alpha) * out[labelled] + alpha * colour[labelled]
    return out.astype(np.uint8)
