"""The vine pipeline of thesis Fig. 5.2: stereo images -> fused cane cloud -> skeleton ->
reprojection IoU and pruning-weight features.

    per frame:  class masks (segmentation model, or the scan's own labels)
                SGBM disparity, cane pixels it leaves out matched along the mask ->
                points in the camera frame, class ids carried onto them,
                cane pixels thinned by dilation for precision (Sec. 4.4)
    registration: pose priors, then ICP horizontally then vertically (Sec. 5.3.1)
    fusion:     points in the world, far-view points discarded (Sec. 5.3.1), matched
                cane points no other frame confirms discarded,
                cane cloud and cordon cloud
    skeleton:   Sec. 5.3.2 on the cane cloud
    quality:    reprojection IoU in every image, cluster count (Sec. 5.4.1)
    features:   Sec. 5.5.1 (and a pruning weight when a fitted model is given)
    truth:      pose, cloud and skeleton errors when the scan has ground truth

:func:`run_vine` does the work in memory; :func:`write_results` writes a results folder
atomically; :func:`run_scan` does both for a scan on disk.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from phenoskel.classes import BACKGROUND, CANE, CORDON, POST
from phenoskel.geometry import transform_points
from phenoskel.pointcloud import PointCloud, concatenate, radius_outlier_mask, write_cloud
from phenoskel.progress import StageTimer
from phenoskel.registration import FarViewConfig, SliderRegistrationConfig, far_view_mask, register_slider
from phenoskel.mask_matching import MaskMatchConfig, confirmed_in_views, match_along_mask
from phenoskel.stereo import SGBMConfig, compute_disparity_upsampled, disparity_to_points
from phenoskel.vine.features import FeatureConfig, pruning_features
from phenoskel import atomic, outputs
from phenoskel.outputs import settings_hash  # noqa: F401  (the hash of pipeline_settings, stored with each result)
from phenoskel.datasets.io import write_png
from phenoskel.vine.reprojection import ReprojectionConfig, overlay_image, reprojection_iou, segments_of
from phenoskel.skeleton import SkeletonConfig, skeletonize, write_skeleton

CANE_EDGE = 255  # cane pixels removed by dilation for precision: not cane points, not other classes
MODEL_MASK_WIDTH_BIAS_PX = 1.0  # the shipped UNet's cane masks minus the true ones, px (see the config)
RESULT_FILE = "phenotypes.json"  # written last: its presence marks a finished scan
COMMAND = "vine run"  # the command recorded in a result folder's manifest

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class VinePipelineConfig:
    """Every option of the vine pipeline, one typed config per stage. Lengths in metres."""

    labels: Literal["model", "given"] = "model"  # class masks: segmentation model or scan labels
    checkpoint: str | None = None  # segmentation checkpoint; None = the shipped UNet
    segmentation_tile: int | None = 640  # tiled inference, Sec. 4.3
    dilation_px: int | None = 3  # dilation for precision, 3 px (Sec. 4.4); None = off
    stereo: SGBMConfig | None = None  # None: SGBM search sized to the rig for min..max depth
    use_scan_disparity: bool = False  # use a scan's precomputed disparity.npy instead of SGBM
    stereo_upsample: int = 2  # SGBM on images upsampled this many times: keeps 1-2 px canes (ours)
    mask_matching: bool = True  # cane pixels SGBM leaves unmatched are matched along their row (ours)
    mask_match: MaskMatchConfig = field(default_factory=MaskMatchConfig)  # ... with these settings
    # Cane points another frame must confirm (its cane mask and stereo depth within 6 cm, within
    # mask_bridge_tolerance_px of the projection) before fusion keeps them: "matched" = those of
    # the mask matching, "all" = every cane point, "none" (ours).
    confirm_points: Literal["matched", "all", "none"] = "matched"
    confirm_min_views: int = 1
    confirm_depth_tolerance: float = 0.06
    min_depth: float = 0.4  # nearest depth searched by SGBM when sized to the rig (ours)
    max_depth: float = 2.5  # points farther from their camera are the next row (ours)
    registration: SliderRegistrationConfig = field(default_factory=SliderRegistrationConfig)
    register_background: bool = False  # ICP on vine points only: far background is noisy (ours)
    far_view: FarViewConfig = field(default_factory=FarViewConfig)
    cane_outlier_radius: float = 0.01  # isolated cane points (stereo edge errors) removed (ours)
    cane_outlier_neighbors: int = 4  # ... when fewer neighbours than this within the radius
    # Stereo fragments shorter than 15 cm are dropped, and contraction stops at a 6 mm spread
    # (SkeletonConfig: 3 mm): the fused cloud's depth scatter keeps a thin cane's spread above
    # 3 mm, and contraction went on pulling canes 1-3 cm apart together (ours; both chosen on
    # tuning vines, docs/vine_pipeline.md).
    skeleton: SkeletonConfig = field(
        default_factory=lambda: SkeletonConfig(min_cluster_length=0.15, contraction_min_spread=0.006))
    mask_bridging: bool = True  # bridge skeleton gaps the cane masks show as cane (ours)
    mask_bridge_tolerance_px: int = 2  # cane masks widened by this for the bridging (pose error, ours)
    mask_radius: bool = True  # skeleton radii from the cane masks' widths, not stereo noise (ours)
    # How much wider the cane masks are than the canes, subtracted by the mask radii. None:
    # 1.0 px with --labels model (the shipped UNet's masks are 1.0 px wider than the true
    # labels: median of 39k width readings on two generated 612 x 512 vines, 0.9-1.1 px at
    # every cane width), 0 with --labels given or another checkpoint (set its own value; ours).
    mask_width_bias_px: float | None = None
    reprojection: ReprojectionConfig = field(default_factory=ReprojectionConfig)
    features: FeatureConfig = field(default_factory=FeatureConfig)
    overlays: bool = True  # write a Fig. 5.9 overlay PNG per image

    def __post_init__(self) -> None:
        if self.labels not in ("model", "given"):
            raise ValueError(f"VinePipelineConfig.labels must be 'model' or 'given', got {self.labels!r}")
        if self.dilation_px is not None and self.dilation_px < 0:
            raise ValueError(f"VinePipelineConfig.dilation_px must be >= 0 or None, got {self.dilation_px}")
        if self.mask_bridge_tolerance_px < 0:
            raise ValueError(f"VinePipelineConfig.mask_bridge_tolerance_px must be >= 0, got {self.mask_bridge_tolerance_px}")
        if self.confirm_points not in ("matched", "all", "none"):
            raise ValueError(f"VinePipelineConfig.confirm_points must be 'matched', 'all' or 'none', got {self.confirm_points!r}")
        if self.confirm_min_views < 1 or self.confirm_depth_tolerance <= 0:
            raise ValueError("VinePipelineConfig: confirm_min_views must be >= 1 and confirm_depth_tolerance > 0")
        if self.stereo_upsample < 1:
            raise ValueError(f"VinePipelineConfig.stereo_upsample must be >= 1, got {self.stereo_upsample}")
        if not 0 < self.min_depth < self.max_depth:
            raise ValueError(f"VinePipelineConfig: need 0 < min_depth < max_depth, got {self.min_depth}, {self.max_depth}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class FrameData:
    """What the per-frame stage produces for one stereo pair."""

    name: str
    class_map: np.ndarray  # (H, W) class ids used for the IoU (before dilation)
    cloud: PointCloud  # camera frame; attributes "class" (CANE_EDGE for thinned cane), "range"
    depth: np.ndarray  # (H, W) stereo depth, metres, NaN where unknown
    image: np.ndarray  # (H, W, 3) left image


@dataclass
class VineResult:
    """Everything :func:`run_vine` computed for one scan."""

    scan: str
    config: VinePipelineConfig
    frames: list[FrameData]
    poses_prior: np.ndarray
    poses: np.ndarray
    registration_steps: list
    cane: PointCloud
    cordon: PointCloud
    skeleton: object
    iou: dict[str, float]
    iou_models: dict[str, np.ndarray]
    features: dict[str, float]
    phenotypes: dict
    timings: dict[str, float]
    settings: dict = field(default_factory=dict)  # see pipeline_settings


def run_vine(scan, config: VinePipelineConfig | None = None, *, pruning_model=None) -> VineResult:
    """Run the whole pipeline of Fig. 5.2 on one ``Scan``.

    Parameters
    ----------
    scan : phenoskel.datasets.Scan
    config : VinePipelineConfig, optional
    pruning_model : phenoskel.vine.pruning.PruningModel, optional
        When given, the phenotypes include its predicted pruning weight (kg).

    Returns
    -------
    VineResult
    """
    config = config or VinePipelineConfig()
    if not scan.frames:
        raise ValueError(f"scan {scan.name!r} has no frames")
    timer = StageTimer("vine pipeline")
    with timer("segmentation"):
        class_maps = segment_frames(scan, config)
    with timer("stereo"):
        frames = [stereo_frame(f, labels, config) for f, labels in zip(scan.frames, class_maps)]
    with timer("registration"):
        priors, registration = register_frames(scan, frames, config)
    with timer("fusion"):
        fused = fuse_frames(frames, registration.poses, config)
        cane = fused.select(fused.attributes["class"] == CANE)
        if config.confirm_points != "none" and len(cane):
            if len(frames) > config.confirm_min_views:
                cane = cane.select(_confirmed(cane, scan, frames, registration.poses, config))
            else:  # no other frame could confirm a point: confirming would drop them all
                log.warning(f"scan {scan.name!r}: {len(frames)} frame(s), too few to confirm cane points in "
                            f"{config.confirm_min_views} other view(s); points kept unconfirmed")
        cane = _clean_cane(cane, config)
        cordon = fused.select(fused.attributes["class"] == CORDON)
    with timer("skeleton"):
        bridging = config.mask_bridging and config.skeleton.bridge_gaps  # skeletonize uses the views only to bridge
        views = mask_views(scan, frames, registration.poses, config) if bridging else None
        skeleton = skeletonize(cane.points, config.skeleton, mask_views=views) if len(cane) >= 2 else _empty_skeleton()
        if config.mask_radius and len(skeleton.edges):
            bias = config.mask_width_bias_px
            if bias is None:
                from phenoskel.segmentation import DEFAULT_CHECKPOINT

                shipped = config.checkpoint is None or Path(config.checkpoint).resolve() == DEFAULT_CHECKPOINT
                bias = MODEL_MASK_WIDTH_BIAS_PX if config.labels == "model" and shipped else 0.0  # another network: its own bias, unknown
            skeleton = radii_from_masks(skeleton, mask_views(scan, frames, registration.poses, config, widen_px=0),
                                        width_bias_px=bias, clip=(config.skeleton.min_radius, config.skeleton.max_radius))
    with timer("reprojection"):
        ious, models = reproject(skeleton, scan.frames, frames, registration.poses, config)
    with timer("features"):
        features = scan_features(scan, frames, cane, cordon, skeleton, config,
                                 post=fused.select(fused.attributes["class"] == POST), poses=registration.poses)
    timings = dict(timer.seconds)
    phenotypes = _phenotypes(scan, features, ious, skeleton, registration, pruning_model)
    if _has_truth(scan):
        with timer("truth_checks"):
            phenotypes["truth"] = truth_checks(scan, priors, registration.poses, cane, skeleton,
                                               frames=frames, fused=fused, config=config)
        timings["truth_checks"] = timer.seconds["truth_checks"]
    timings["total"] = float(sum(v for k, v in timings.items() if k != "truth_checks"))
    return VineResult(scan.name, config, frames, priors, registration.poses, registration.steps, cane, cordon,
                      skeleton, ious, models, features, phenotypes, timings, pipeline_settings(config, pruning_model))


def pipeline_settings(config: VinePipelineConfig, pruning_model=None) -> dict:
    """Everything that shapes a vine result, as plain JSON values.

    Every option of ``config`` but ``overlays`` (pictures only, no phenotype depends on it);
    the segmentation checkpoint by the SHA-256 of its content
    (``.pt`` and the ``.json`` beside it) when the labels come from the model, so a moved
    checkpoint is the same setting and a retrained one at the same path is not; and the
    pruning model's coefficients. :func:`settings_hash` of this is stored with each result.

    Examples
    --------
    >>> settings = pipeline_settings(VinePipelineConfig(labels="given"))
    >>> settings["labels"], settings["pruning_model"], "checkpoint" in settings
    ('given', None, False)
    """
    values = config.to_dict()
    values.pop("checkpoint")
    values.pop("overlays")
    if config.labels == "model":
        from phenoskel.segmentation import DEFAULT_CHECKPOINT

        values["checkpoint_sha256"] = _checkpoint_digest(Path(config.checkpoint or DEFAULT_CHECKPOINT))
    values["pruning_model"] = None if pruning_model is None else pruning_model.to_dict()
    return json.loads(json.dumps(values, default=_json_default))  # tuples -> lists, as read back


def _checkpoint_digest(path: Path) -> str:
    if not path.is_file():
        raise FileNotFoundError(f"segmentation checkpoint {path} does not exist")
    digest = hashlib.sha256(path.read_bytes())
    meta = path.with_suffix(".json")
    if meta.is_file():
        digest.update(meta.read_bytes())
    return digest.hexdigest()


def segment_frames(scan, config: VinePipelineConfig) -> list[np.ndarray]:
    """Class map of every left image: the scan's own labels or the segmentation model's."""
    if config.labels == "given":
        missing = [f.name for f in scan.frames if f.class_map is None]
        if missing:
            raise ValueError(f"scan {scan.name!r}: --labels given, but frames {missing} have no class map")
        return [np.asarray(f.class_map) for f in scan.frames]
    from phenoskel.segmentation import DEFAULT_CHECKPOINT
    from phenoskel.segmentation.infer import predict_image
    from phenoskel.segmentation.train import load_checkpoint

    model, _ = load_checkpoint(config.checkpoint or DEFAULT_CHECKPOINT)
    return [predict_image(model, f.left, tile=config.segmentation_tile).labels for f in scan.frames]


def stereo_frame(frame, class_map: np.ndarray, config: VinePipelineConfig) -> FrameData:
    """SGBM disparity (cane pixels it leaves out matched along the mask) -> points (camera
    frame) with class ids; cane edges thinned (Sec. 4.4)."""
    matched = None  # pixels whose disparity the mask matching found
    if config.use_scan_disparity and frame.disparity is not None:
        disparity = np.nan_to_num(np.asarray(frame.disparity, dtype=np.float32), nan=0.0)
        valid = disparity > 0
    else:
        stereo = config.stereo or SGBMConfig.for_depth_range(frame.rig, near=config.min_depth, far=config.max_depth)
        disparity, valid = compute_disparity_upsampled(frame.left, frame.right, stereo, factor=config.stereo_upsample)
        if config.mask_matching:
            sgbm_valid = valid
            disparity, valid = match_along_mask(frame.left, frame.right, disparity, valid, np.asarray(class_map) == CANE,
                                                min_disparity=stereo.min_disparity,
                                                max_disparity=stereo.min_disparity + stereo.num_disparities - 1,
                                                config=config.mask_match)
            matched = valid & ~sgbm_valid
    depth = np.where(valid, frame.rig.disparity_to_depth(disparity), np.nan)
    with np.errstate(invalid="ignore"):
        valid &= depth <= config.max_depth
    point_classes = _thin_cane(class_map, config.dilation_px)
    matched = np.zeros(valid.shape, bool) if matched is None else matched
    cloud = disparity_to_points(disparity, valid, frame.rig, image=frame.left,
                                labels={"class": point_classes, "matched": matched.astype(np.uint8)})
    cloud = cloud.with_attribute("range", np.linalg.norm(cloud.points, axis=1))
    return FrameData(frame.name, np.asarray(class_map), cloud, depth.astype(np.float32), frame.left)


def slider_layout(names: list[str]) -> tuple[list[str], list[float]]:
    """Camera pair and slider stop of each frame from names like ``side_03`` / ``cams23_4``.

    The pair is the part before the last underscore, the stop the number after it. Names
    without that form (``0007``, ``left``) put every frame in one pair, ordered by the number
    when every name is one, else as given.
    """
    parts = [name.rsplit("_", 1) for name in names]
    if all(len(p) == 2 and p[1].isdigit() for p in parts):
        return [p[0] for p in parts], [float(p[1]) for p in parts]
    if all(name.isdigit() for name in names):
        return ["all"] * len(names), [float(name) for name in names]
    return ["all"] * len(names), [float(i) for i in range(len(names))]


def register_frames(scan, frames: list[FrameData], config: VinePipelineConfig):
    """Sec. 5.3.1: the rig's pose priors, refined by slider ICP horizontally then vertically.
    Returns the (F, 4, 4) priors and the ``register_slider`` result."""
    priors = np.stack([f.T_world_left for f in scan.frames])
    pairs, stations = slider_layout([f.name for f in scan.frames])
    registration = register_slider([_registration_points(fd, config) for fd in frames], priors,
                                   pairs=pairs, stations=stations, config=config.registration)
    return priors, registration


def fuse_frames(frames: list[FrameData], poses: np.ndarray, config: VinePipelineConfig) -> PointCloud:
    """World-frame union of the frame clouds, far-view points removed (Sec. 5.3.1)."""
    clouds = [fd.cloud.transformed(T).with_attribute("view", np.full(len(fd.cloud), i, np.int32))
              for i, (fd, T) in enumerate(zip(frames, poses))]
    fused = concatenate(clouds)
    if fused.is_empty:
        return fused
    return fused.select(far_view_mask(fused.points, fused.attributes["range"], config=config.far_view))


def mask_views(scan, frames: list[FrameData], poses: np.ndarray, config: VinePipelineConfig, *,
               widen_px: int | None = None) -> list:
    """Every frame's cane mask (widened by ``widen_px``, default ``mask_bridge_tolerance_px``),
    registered pose and stereo depth, for the skeleton's mask-guided bridging and radii."""
    import cv2

    from phenoskel.skeleton.bridge import MaskView

    size = 2 * (config.mask_bridge_tolerance_px if widen_px is None else widen_px) + 1
    kernel = np.ones((size, size), np.uint8)
    return [MaskView(f.rig.camera, pose, cv2.dilate((fd.class_map == CANE).astype(np.uint8), kernel) > 0, fd.depth)
            for f, fd, pose in zip(scan.frames, frames, poses)]


def radii_from_masks(skeleton, views, *, width_bias_px: float = 0.0, clip: tuple[float, float] | None = None):
    """The skeleton with every edge radius the cane masks measure
    (:func:`phenoskel.vine.mask_radius.mask_radii`); edges no view measures keep theirs;
    ``clip`` (min, max) bounds the radii as the skeleton's own (``SkeletonConfig.min_radius``,
    ``max_radius``)."""
    from phenoskel.skeleton import skeleton_from_segments
    from phenoskel.vine.mask_radius import mask_radii

    measured = mask_radii(skeleton.nodes[skeleton.edges[:, 0]], skeleton.nodes[skeleton.edges[:, 1]], views,
                          width_bias_px=width_bias_px)
    radius = np.where(np.isfinite(measured), measured, skeleton.edge_radius)
    radius = np.clip(radius, clip[0], clip[1]) if clip is not None else radius
    return skeleton_from_segments(skeleton.nodes, skeleton.edges, radius, skeleton.stage_seconds)


def reproject(skeleton, scan_frames, frames: list[FrameData], poses: np.ndarray, config: VinePipelineConfig):
    """Reprojection IoU of the skeleton in every image (Sec. 5.4.1); returns IoUs and model masks."""
    start, end, radius = segments_of(skeleton)
    ious, models = {}, {}
    for frame, fd, pose in zip(scan_frames, frames, poses):
        result = reprojection_iou(start, end, radius, frame.rig.camera, pose, fd.class_map, config=config.reprojection)
        ious[fd.name] = result.iou
        models[fd.name] = result.model_mask
    return ious, models


def scan_features(scan, frames: list[FrameData], cane: PointCloud, cordon: PointCloud, skeleton,
                  config: VinePipelineConfig, *, post: PointCloud, poses: np.ndarray) -> dict[str, float]:
    """Sec. 5.5.1 features of the scan (see :mod:`phenoskel.vine.features`); ``post`` (fused
    post points) and ``poses`` (registered) place the vine's own space along the row."""
    camera = scan.frames[0].rig.camera
    start, end, _ = segments_of(skeleton)
    return pruning_features(
        post_points=post.points,
        camera_centres=np.asarray(poses)[:, :3, 3],
        skeleton_segments=(start, end),
        cane_points=cane.points,
        cordon_points=cordon.points,
        post_ranges=[fd.cloud.attributes["range"][fd.cloud.attributes["class"] == POST] for fd in frames],
        skeleton_length=float(skeleton.total_length) if len(skeleton.edges) else 0.0,
        class_maps=[fd.class_map for fd in frames],
        images=[fd.image for fd in frames],
        depths=[fd.depth for fd in frames],
        fx=camera.fx,
        fy=camera.fy,
        config=config.features,
    )


def truth_checks(scan, priors: np.ndarray, poses: np.ndarray, cane: PointCloud, skeleton, *,
                 frames: list[FrameData] | None = None, fused: PointCloud | None = None,
                 config: VinePipelineConfig | None = None) -> dict:
    """Pose, fused-cloud and skeleton errors against the scan's ground truth.

    Cloud and skeleton are first moved by the mean rigid correction from the registered poses
    to the true ones: a common error of all pose priors moves the whole scan, which no image
    can reveal, and would otherwise dominate every distance.

    With the pipeline's ``frames`` and ``fused`` cloud and true depth in every frame, also the
    visibility ceiling: ``cane_cloud.visible_centreline`` (share of the true centreline some
    view sees), ``visible_stages`` (share of that visible part still covered after each stage,
    see :func:`stage_losses`) and ``skeleton.f1@1cm_visible`` etc.
    """
    from phenoskel.vine.truth import cloud_to_truth, pose_errors, scan_alignment, skeleton_to_truth

    checks = {}
    scan_motion = np.eye(4)  # the rigid motion of the whole scan that no image can observe
    if all(f.T_world_left_true is not None for f in scan.frames):
        truth = np.stack([f.T_world_left_true for f in scan.frames])
        checks["pose_prior"] = pose_errors(priors, truth)
        checks["pose_registered"] = pose_errors(poses, truth)
        scan_motion = scan_alignment(poses, truth)
    gt = scan.ground_truth
    if gt is not None and gt.canes:
        centrelines, radii = gt.centrelines()
        checks["cane_cloud"] = cloud_to_truth(cane.transformed(scan_motion).points, centrelines, radii)
        moved = dataclasses.replace(skeleton, nodes=transform_points(scan_motion, skeleton.nodes))
        if len(skeleton.edges):
            checks["skeleton"] = skeleton_to_truth(moved, centrelines, radii)
        if frames is not None and fused is not None and all(
                f.T_world_left_true is not None and f.depth is not None for f in scan.frames):
            stages, skeleton_visible = stage_losses(scan, frames, poses, fused, cane, moved, scan_motion,
                                                    config or VinePipelineConfig())
            checks["cane_cloud"]["visible_centreline"] = stages.pop("visible_centreline")
            checks["cane_cloud"]["visible_coverage"] = stages["cane_cloud"]
            checks["visible_stages"] = stages
            checks.setdefault("skeleton", {}).update(skeleton_visible)
        checks["pruning_weight_kg"] = float(gt.pruning_weight)
        checks["pruning_weight_true_kg"] = float(gt.pruning_weight_true)
    return checks


def stage_losses(scan, frames: list[FrameData], poses: np.ndarray, fused: PointCloud, cane: PointCloud,
                 skeleton, scan_motion: np.ndarray, config: VinePipelineConfig) -> tuple[dict, dict]:
    """Where the visible true centreline is lost, stage by stage.

    Returns ``visible_centreline`` (share of the true centreline that at least one frame sees
    in its true depth buffer, within ``max_depth``) and, as shares of that visible part, what
    is still there after each stage, in pipeline order: ``labelled`` (it lands on a cane pixel
    of the class map used, in a frame that sees it), ``stereo`` (a point of a cane pixel near
    it, frames at their true poses), ``registered`` (the same points at the registered poses),
    ``dilation`` (only the points dilation for precision keeps), ``far_view`` (after the
    far-view filter), ``cane_cloud`` (after the confirmation of the matched points and the
    isolated-point filter: the skeleton's input) and ``skeleton`` (recall@1cm of the skeleton).
    The second dict holds the skeleton's ``*_visible`` scores
    (:func:`phenoskel.vine.truth.visible_scores`). ``skeleton`` and the registered clouds are
    already moved by ``scan_motion``.
    """
    from phenoskel.skeleton.metrics import sample_polylines
    from phenoskel.vine.truth import centreline_visibility, labelled_in_view, stage_coverage, visible_scores

    centrelines, radii = scan.ground_truth.centrelines()
    samples, sample_radius = sample_polylines(centrelines, radii)
    cameras = [f.rig.camera for f in scan.frames]
    true_poses = np.stack([f.T_world_left_true for f in scan.frames])
    seen = centreline_visibility(samples, sample_radius, cameras, true_poses, [f.depth for f in scan.frames],
                                 max_depth=config.max_depth)
    visible = seen.any(axis=0)
    labelled = labelled_in_view(samples, seen, cameras, true_poses, [fd.class_map == CANE for fd in frames])
    cane_like = [np.isin(fd.cloud.attributes["class"], (CANE, CANE_EDGE)) for fd in frames]
    kept = [fd.cloud.attributes["class"] == CANE for fd in frames]
    stereo = [transform_points(T, fd.cloud.points[m]) for fd, T, m in zip(frames, true_poses, cane_like)]
    registered = [transform_points(scan_motion @ T, fd.cloud.points[m]) for fd, T, m in zip(frames, poses, cane_like)]
    dilated = [transform_points(scan_motion @ T, fd.cloud.points[m]) for fd, T, m in zip(frames, poses, kept)]
    far_view = fused.points[fused.attributes["class"] == CANE]
    shares = {"labelled": float(labelled[visible].mean()) if visible.any() else float("nan")}
    shares.update(stage_coverage(samples, sample_radius, visible, {
        "stereo": np.concatenate(stereo), "registered": np.concatenate(registered),
        "dilation": np.concatenate(dilated), "far_view": transform_points(scan_motion, far_view),
        "cane_cloud": transform_points(scan_motion, cane.points)}))
    skeleton_visible = visible_scores(skeleton, samples, visible)
    shares["skeleton"] = skeleton_visible["recall@1cm_visible"]
    return {"visible_centreline": float(visible.mean()), **shares}, skeleton_visible


def write_results(result: VineResult, out: str | os.PathLike, *, inputs=(), force: bool = False) -> Path:
    """Write the results folder atomically: built as ``.<name>.partial``, swapped in at the end.

    ``out`` follows :func:`phenoskel.outputs.result_folder`: it may be new, empty or an
    earlier ``vine run`` result, and must not be or hold one of ``inputs`` (files the run
    read); ``force`` also replaces another command's result. The manifest records the
    settings and their hash (:func:`pipeline_settings`).

    Layout: config.json, phenotypes.json (written last), timings.json, registration.json,
    clouds/cane.ply, clouds/cordon.ply, skeleton/ (PLY, segments CSV, SWC, PNG),
    figures/overlay_<frame>.png, masks/<frame>.png (the class maps used, uint8 ids), with
    frame names made safe by :func:`phenoskel.outputs.safe_output_name`.
    """
    names = [outputs.safe_output_name(fd.name) for fd in result.frames]
    if len(set(names)) < len(names):
        raise ValueError(f"scan {result.scan!r}: frame names {[fd.name for fd in result.frames]} "
                         "give the same output file name twice")
    settings = result.settings or pipeline_settings(result.config)
    manifest = {"settings_hash": settings_hash(settings), "settings": settings}
    with outputs.result_folder(out, command=COMMAND, inputs=inputs, force=force, manifest=manifest) as folder:
        _write_folder(result, folder)
    return Path(out)


def run_scan(scan_path: str | os.PathLike, out: str | os.PathLike, config: VinePipelineConfig | None = None,
             *, pruning_model=None, force: bool = False) -> VineResult:
    """Load the scan at ``scan_path``, run :func:`run_vine` and write the results to ``out``.

    ``out`` is checked before any work (:func:`phenoskel.outputs.check_out`; the scan and
    the checkpoint are inputs) and replaced only when the run succeeds.
    """
    config = config or VinePipelineConfig()
    inputs = (scan_path, config.checkpoint)
    outputs.check_out(out, command=COMMAND, inputs=inputs, force=force)
    t0 = time.perf_counter()
    scan = load_scan(scan_path)
    load_seconds = time.perf_counter() - t0
    result = run_vine(scan, config, pruning_model=pruning_model)
    result.timings = {"load": load_seconds, **result.timings}
    result.timings["total"] += load_seconds
    write_results(result, out, inputs=inputs, force=force)
    return result


def load_scan(path: str | os.PathLike):
    """A phenoskel scan folder (scan.json) or a real-scan folder; errors name the bad file."""
    from phenoskel.datasets import read_folder, read_scan

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: scan folder not found")
    if (path / "scan.json").is_file():
        from phenoskel.datasets import scan_kind

        if scan_kind(path) != "vine":
            raise ValueError(f"{path / 'scan.json'}: a {scan_kind(path)} scan; the vine pipeline reads vine scans")
        return read_scan(path)
    return read_folder(path)


def _registration_points(fd: FrameData, config: VinePipelineConfig) -> np.ndarray:
    if config.register_background:
        return fd.cloud.points
    return fd.cloud.points[fd.cloud.attributes["class"] != BACKGROUND]


def _thin_cane(class_map: np.ndarray, dilation_px: int | None) -> np.ndarray:
    from phenoskel.segmentation.dilation import dilate_for_precision

    labels = np.asarray(class_map).astype(np.uint8, copy=True)
    if dilation_px is None:
        return labels
    cane = labels == CANE
    labels[cane & ~dilate_for_precision(cane, k=dilation_px)] = CANE_EDGE
    return labels


def _confirmed(cane: PointCloud, scan, frames: list[FrameData], poses: np.ndarray, config: VinePipelineConfig) -> np.ndarray:
    """Keep-mask of the cane points: those ``confirm_points`` names must be confirmed by another frame."""
    ask = cane.attributes["matched"] > 0 if config.confirm_points == "matched" else np.ones(len(cane), bool)
    keep = ~ask
    if ask.any():
        views = mask_views(scan, frames, poses, config, widen_px=0)
        keep[ask] = confirmed_in_views(cane.points[ask], cane.attributes["view"][ask], views,
                                       min_views=config.confirm_min_views, depth_tolerance=config.confirm_depth_tolerance,
                                       window=config.mask_bridge_tolerance_px)
    return keep


def _clean_cane(cane: PointCloud, config: VinePipelineConfig) -> PointCloud:
    if len(cane) == 0 or config.cane_outlier_neighbors <= 0:
        return cane
    keep = radius_outlier_mask(cane.points, radius=config.cane_outlier_radius,
                               min_neighbors=config.cane_outlier_neighbors)
    return cane.select(keep)


def _empty_skeleton():
    from phenoskel.skeleton import skeleton_from_segments

    return skeleton_from_segments(np.empty((0, 3)), np.empty((0, 2), int), np.empty(0))


def _has_truth(scan) -> bool:
    return scan.ground_truth is not None or any(f.T_world_left_true is not None for f in scan.frames)


def _phenotypes(scan, features, ious, skeleton, registration, pruning_model) -> dict:
    values = [v for v in ious.values() if np.isfinite(v)]
    phenotypes = {
        "scan": scan.name,
        **features,
        "iou_mean": float(np.mean(values)) if values else float("nan"),
        "iou_per_image": ious,
        "clusters": int(skeleton.n_clusters) if len(skeleton.edges) else 0,
        "skeleton": skeleton.summary() if len(skeleton.edges) else {"segments": 0},
        "registration_accepted": int(sum(s.accepted for s in registration.steps)),
        "registration_steps": len(registration.steps),
    }
    if pruning_model is not None:
        phenotypes["pruning_weight_predicted_kg"] = float(pruning_model.predict({k: [v] for k, v in features.items()})[0])
    return phenotypes


def _write_folder(result: VineResult, folder: Path) -> None:
    for sub in ("clouds", "skeleton", "figures", "masks"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    for fd in result.frames:  # the class maps the IoU was measured against (model or given)
        write_png(outputs.output_path(folder / "masks", fd.name, suffix=".png"), np.asarray(fd.class_map, dtype=np.uint8))
    _write_json(folder / "config.json", result.config.to_dict())
    write_cloud(folder / "clouds" / "cane.ply", result.cane)
    write_cloud(folder / "clouds" / "cordon.ply", result.cordon)
    if len(result.skeleton.edges):
        write_skeleton(result.skeleton, folder / "skeleton")
    if result.config.overlays:
        for fd in result.frames:
            write_png(outputs.output_path(folder / "figures", fd.name, prefix="overlay_", suffix=".png"),
                      overlay_image(result.iou_models[fd.name], fd.class_map, fd.image))
    _write_json(folder / "registration.json", {
        "poses_prior": result.poses_prior.tolist(),
        "poses_registered": result.poses.tolist(),
        "steps": [{"kind": s.kind, "source": s.source, "target": s.target, "fitness": s.result.fitness,
                   "inlier_rmse": s.result.inlier_rmse, "accepted": s.accepted} for s in result.registration_steps],
    })
    _write_json(folder / "timings.json", result.timings)
    _write_json(folder / RESULT_FILE, result.phenotypes)


def _write_json(path: Path, value) -> None:
    atomic.write_json(path, value, default=_json_default)


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} to JSON")

