"""The sorghum panicle reconstruction of thesis Sec. 3.3 (Fig. 3.1): stereo views round the
panicle -> registered views -> a colour panicle cloud, a seed cloud and seed centres.

    selection:     the double ring thinned to views about 5 cm apart (Sec. 3.3)
    per view:      seed instances (the seed model, the classical baseline or the scan's truth),
                   SGBM disparity of the panicle region -> points, seed masks projected onto
                   them, the invalid-disparity and radius filters, seed centres, landmarks (Sec. 3.3.1)
    shift prior:   neighbouring views' seed masks overlapped at their average pose (Fig. 3.6)
    registration:  pairwise ICP on the landmark points, pose graph by Levenberg-Marquardt
                   (Sec. 3.3.2)
    fusion:        colour panicle cloud, seed cloud, seed centres of every view in the world
    counting:      DBSCAN on the seed centres, 3D Gaussian density on the centres (or the seed
                   cloud, as the thesis), local maxima: the seed sites and the count (Sec. 3.3.3)
    seed size:     an upper quantile of the kept seeds' mask diameters, and the total seed
                   volume it gives with the count, the predictor of seed weight (ours)
    metric:        alpha-beta-MSE and alpha-beta-SSIM of the cloud against the images (Sec. 3.4)
    truth:         pose error of every view, seed-centre scatter, seed sites matched to the
                   true seeds (precision, recall, misses by cause), on generated scans

Ablations (Fig. 3.14), each one change: ``none`` (ours), ``no-shift`` (no mask-shift
refinement), ``no-final-opt`` (pairwise ICP chained, no pose-graph optimisation),
``full-cloud-icp`` (ICP on the views' full clouds instead of the seed points), ``kinematics``
(the arm's pose priors only).

:func:`run_panicle` does the work in memory; :func:`write_results` writes a results folder
atomically; :func:`run_panicle_scan` does both for a scan on disk.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from phenoskel import atomic, outputs
from phenoskel.datasets.scan import PanicleGroundTruth
from phenoskel.geometry import invert_pose, transform_points
from phenoskel.pointcloud import PointCloud, concatenate, voxel_downsample, write_cloud
from phenoskel.sorghum.ab_metrics import ABConfig, ABScores, alpha_beta_scores
from phenoskel.sorghum.counting import CountConfig, SeedCount, count_seeds
from phenoskel.sorghum.seed_points import (SeedPointConfig, SeedPoints, disparity_in_region, panicle_region, refine_in_region,
                                           seed_disparity_shift, seed_points)
from phenoskel.sorghum.seed_size import SeedSize, SeedSizeConfig, seed_packing, seed_size, seed_volume_cm3
from phenoskel.sorghum.seed_registration import (SeedRegistration, SeedRegistrationConfig, pose_graph_edges,
                                                 register_views)
from phenoskel.sorghum.shift_prior import ShiftConfig, ShiftPrior, shift_prior
from phenoskel.sorghum.truth_checks import rigid_alignment
from phenoskel.sorghum.view_selection import ViewSelection, ViewSelectionConfig, select_views
from phenoskel.stereo import SGBMConfig
from phenoskel.progress import StageTimer
from phenoskel.vine.pipeline import _checkpoint_digest, _json_default, settings_hash

log = logging.getLogger(__name__)

COMMAND = "sorghum run"  # the command recorded in a result folder's manifest
RESULT_FILE = "result.json"  # written last: its presence marks a finished scan
ABLATIONS = ("none", "no-shift", "no-final-opt", "full-cloud-icp", "kinematics")
SEED_SOURCES = ("auto", "model", "baseline", "truth")


@dataclass(frozen=True)
class StereoConfig:
    """SGBM on the panicle region of each view (metres).

    A seed is 10-20 px across at 1440 x 1080 and its smooth face carries little texture, so the
    matcher's checks are looser than :class:`phenoskel.stereo.SGBMConfig`'s defaults for canes:
    a seed at a depth step is an island of disparity smaller than the canes' 100 px speckle
    window, and the uniqueness test rejects much of its face. On 20 views of ten generated
    panicles, against the true seed masks, these two settings raise the share of seeds with at
    most 15 % of their pixels without disparity from 52 % to 58 %, while those whose median
    depth is over 2 mm off go from 1.3 % to 2.0 % of the seeds
    (``benchmarks/bench_sorghum_stereo.py``, ``docs/sorghum_counting.md``).

    The 3 px window (5 for canes) reads a convex seed face less deep than a wider one does: a
    window matched on a curved face averages its sloping sides. The depth bias every view
    shares moves every registered camera back along its axis, which no registration between
    views can see. With the default seed filters the median pose error of ten generated
    tuning panicles is 0.53 mm at block 3 against 0.71 mm at block 5
    (``docs/sorghum_counting.md``, ``docs/sorghum_reconstruction.md``).

    What bias is left, about 0.3 mm, goes with one disparity shift per view: two Lucas-Kanade
    steps on the seeds' inner pixels (``seed_refine_iterations``, ``seed_refine_window``;
    :func:`phenoskel.sorghum.seed_points.seed_disparity_shift`). On four tuning panicles the
    median pose error falls from 0.48 to 0.26 mm, the rotation error and the count stay as
    they were (``benchmarks/bench_sorghum_stereo.py pipeline``).
    """

    min_depth: float = 0.2  # nearest surface searched: the ring's 0.34 m less the widest heads (ours)
    max_depth: float = 0.5  # farther points are the cloth or the far side of the head (ours)
    speckle_window_size: int = 20  # px; smaller disparity islands are removed (SGBMConfig: 100 for canes; ours)
    uniqueness_ratio: int = 5  # % the best match must beat the second (SGBMConfig: 10; ours)
    block_size: int = 3  # px, odd: SGBM's matching window (SGBMConfig: 5 for canes; ours)
    seed_refine_iterations: int = 2  # Lucas-Kanade steps behind each view's disparity shift; 0: SGBM's own depth (ours)
    seed_refine_window: int = 5  # px, their window, and the neighbourhood a seed's inner pixels fill (ours)
    sgbm: SGBMConfig | None = None  # None: SGBM's search sized to the rig for min..max depth, with the settings above
    region_margin: int = 16  # px round the lit pixels that stereo and segmentation look at (ours)

    def __post_init__(self) -> None:
        if not 0 < self.min_depth < self.max_depth:
            raise ValueError(f"StereoConfig: need 0 < min_depth < max_depth, got {self.min_depth}, {self.max_depth}")
        if self.speckle_window_size < 0 or not 0 <= self.uniqueness_ratio <= 100 or self.block_size < 1 or self.block_size % 2 == 0:
            raise ValueError(f"StereoConfig: need speckle_window_size >= 0, uniqueness_ratio in [0, 100] and an odd "
                             f"block_size >= 1, got {self.speckle_window_size}, {self.uniqueness_ratio}, {self.block_size}")
        if self.seed_refine_iterations < 0 or self.seed_refine_window < 1:
            raise ValueError(f"StereoConfig: need seed_refine_iterations >= 0 and seed_refine_window >= 1, "
                             f"got {self.seed_refine_iterations}, {self.seed_refine_window}")


@dataclass(frozen=True)
class FusionConfig:
    """The fused clouds (metres)."""

    voxel_size: float = 0.0005  # colour panicle cloud: one point per voxel of all views' points (ours)
    seed_voxel_size: float = 0.0003  # seed cloud, the same (ours)
    view_voxel_size: float = 0.0005  # each view's full cloud before fusion and full-cloud ICP (ours)

    def __post_init__(self) -> None:
        if min(self.voxel_size, self.seed_voxel_size, self.view_voxel_size) <= 0:
            raise ValueError(f"FusionConfig: voxel sizes must be > 0, got {self}")


@dataclass(frozen=True)
class SorghumConfig:
    """Every option of the panicle reconstruction, one typed config per stage."""

    seeds: str = "auto"  # seed instances: "model", "baseline", "truth"; auto = model when shipped, else baseline
    checkpoint: str | None = None  # seed model weights; None = the shipped one
    seed_scale: float | None = None  # enlarge views by this before the seed network; None = its training width / the views' (ours)
    # mirror images the seed network's maps are averaged over, for any checkpoint (1, 2 or 4;
    # None = as the checkpoint records, 4 for the shipped model). 2 halves the forward passes over
    # a panicle's ~86 views for 0.004-0.005 less seed F1 per view (ours; docs/sorghum_seeds.md)
    seed_mirrors: int | None = 2
    ablation: str = "none"  # one of ABLATIONS (Fig. 3.14)
    views: ViewSelectionConfig = field(default_factory=ViewSelectionConfig)
    stereo: StereoConfig = field(default_factory=StereoConfig)
    seed_points: SeedPointConfig = field(default_factory=SeedPointConfig)
    shift: ShiftConfig = field(default_factory=ShiftConfig)
    registration: SeedRegistrationConfig = field(default_factory=SeedRegistrationConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    counting: CountConfig = field(default_factory=CountConfig)
    size: SeedSizeConfig = field(default_factory=SeedSizeConfig)
    metric: ABConfig = field(default_factory=ABConfig)
    figures: bool = True  # write the figures (no result depends on them)

    def __post_init__(self) -> None:
        if self.seeds not in SEED_SOURCES:
            raise ValueError(f"SorghumConfig.seeds must be one of {SEED_SOURCES}, got {self.seeds!r}")
        if self.ablation not in ABLATIONS:
            raise ValueError(f"SorghumConfig.ablation must be one of {ABLATIONS}, got {self.ablation!r}")
        if self.seed_scale is not None and not (np.isfinite(self.seed_scale) and 0.25 <= self.seed_scale <= 8):
            raise ValueError(f"SorghumConfig.seed_scale must be between 0.25 and 8 (or None), got {self.seed_scale}")
        from phenoskel.sorghum.seed_model import is_mirror_count

        if self.seed_mirrors is not None and not is_mirror_count(self.seed_mirrors):
            raise ValueError(f"SorghumConfig.seed_mirrors must be 1, 2, 4 or None, got {self.seed_mirrors!r}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class PanicleView:
    """One kept view: its seed instances and what stereo made of them (left camera frame)."""

    name: str
    labels: np.ndarray  # (H, W) uint16 seed instance ids used, 0 = none
    confidence: np.ndarray  # (n,) confidence of instance i at [i - 1]
    seeds: SeedPoints  # kept seeds: points, centres, landmarks
    cloud: PointCloud  # the view's full cloud (voxelised, colours), for fusion and full-cloud ICP
    true_ids: np.ndarray | None = None  # (S,) true seed id of each kept seed, generated scans only
    disparity_shift: float = 0.0  # px added to SGBM's disparity (StereoConfig.seed_refine_iterations)


@dataclass
class PanicleResult:
    """Everything :func:`run_panicle` computed for one panicle scan.

    ``seed_centres[k]`` (world, registered poses), ``seed_ids[k]`` (instance ids in
    ``views[k].labels``) and ``seed_confidence[k]`` are view ``k``'s kept seeds.
    """

    scan: str
    config: SorghumConfig
    ablation: str
    seeds_source: str
    view_names: list[str]
    selection: ViewSelection
    poses_prior: np.ndarray
    poses: np.ndarray
    poses_true: np.ndarray | None
    views: list[PanicleView]
    seed_centres: list[np.ndarray]
    seed_ids: list[np.ndarray]
    seed_confidence: list[np.ndarray]
    cloud: PointCloud
    seed_cloud: PointCloud
    registration: SeedRegistration | None
    shifts: dict[tuple[int, int], ShiftPrior]
    result: dict
    timings: dict[str, float]
    settings: dict = field(default_factory=dict)
    count: SeedCount | None = None
    scores: ABScores | None = None
    sites_truth: object | None = None  # SiteTruth, generated scans only
    cpu_timings: dict[str, float] = field(default_factory=dict)  # CPU seconds per stage, as ``timings``


@dataclass
class PreparedPanicle:
    """A scan's kept views after segmentation, stereo and seed points (:func:`prepare_panicle`):
    what every ablation of one scan shares. ``seconds`` / ``cpu_seconds``: wall and CPU
    seconds of the stages done (selection, segmentation, stereo, seed_points)."""

    scan: object
    config: SorghumConfig
    source: str
    names_all: list[str]
    selection: ViewSelection
    frames: list
    priors: np.ndarray
    views: list[PanicleView]
    seconds: dict[str, float]
    cpu_seconds: dict[str, float]
    seed_scale: float | None = None  # the factor the views were enlarged by for the seed network (model seeds only)

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.frames]


# options of SorghumConfig that shape the shared per-view work of :func:`prepare_panicle`
_PREPARED_FIELDS = ("seeds", "checkpoint", "seed_scale", "seed_mirrors", "views", "stereo", "seed_points")
# timings left out of "total": the truth checks (no real scan has them) and the two steps the
# "registration" stage is split into (already in it)
_NOT_IN_TOTAL = ("truth_checks", "pairwise_icp", "pose_graph")


def run_panicle(scan, config: SorghumConfig | None = None, *, segmenter=None, ablation: str | None = None) -> PanicleResult:
    """Reconstruct one panicle scan (Sec. 3.3): :func:`prepare_panicle`, then
    :func:`reconstruct_panicle`.

    Parameters
    ----------
    scan : phenoskel.datasets.Scan
        A panicle scan (``scan.kind == "panicle"``) on a double ring.
    config : SorghumConfig, optional
    segmenter : callable, optional
        ``image -> SeedInstances``; overrides ``config.seeds`` (recorded as ``"custom"``).
    ablation : str, optional
        One of :data:`ABLATIONS`; default ``config.ablation`` (``"none"``).

    Returns
    -------
    PanicleResult
    """
    config = config or SorghumConfig()
    if ablation is not None:
        config = dataclasses.replace(config, ablation=ablation)
    return reconstruct_panicle(prepare_panicle(scan, config, segmenter=segmenter), config)


def prepare_panicle(scan, config: SorghumConfig | None = None, *, segmenter=None) -> PreparedPanicle:
    """View selection, seed instances, stereo and seed points of every kept view (Sec. 3.3, 3.3.1).

    No ablation changes this part, so one :class:`PreparedPanicle` serves all of them
    (:func:`reconstruct_panicle`).

    Examples
    --------
    >>> prepared = prepare_panicle(scan, SorghumConfig(seeds="truth"))   # doctest: +SKIP
    >>> ours = reconstruct_panicle(prepared)                               # doctest: +SKIP
    >>> arm = reconstruct_panicle(prepared, ablation="kinematics")         # doctest: +SKIP
    """
    config = config or SorghumConfig()
    if scan.kind != "panicle":
        raise ValueError(f"scan {scan.name!r} is a {scan.kind} scan; the sorghum reconstruction reads panicle scans")
    if not scan.frames:
        raise ValueError(f"scan {scan.name!r} has no frames")
    timer = StageTimer("panicle pipeline")
    with timer("selection"):
        names_all = [f.name for f in scan.frames]
        selection = select_views(names_all, np.stack([f.T_world_left for f in scan.frames]), config=config.views)
        frames = [scan.frames[i] for i in selection.indices]
        priors = np.stack([f.T_world_left for f in frames])
    with timer("segmentation"):
        segment, source, seed_scale = _segmenter(scan, config, segmenter)
        # the lit part of each left image: segmentation and stereo look only at it
        regions = [panicle_region(f.left, margin=config.stereo.region_margin) for f in frames]
        instances = [_segment_view(f, segment, region) for f, region in zip(frames, regions)]
    views = []
    for frame, region, (labels, confidence) in zip(frames, regions, instances):
        with timer("stereo"):
            disparity, valid = disparity_in_region(frame.left, frame.right, region, _sgbm(frame.rig, config.stereo))
            disparity, shift = _shifted_disparity(frame, region, labels, disparity, valid, config.stereo)
        with timer("seed_points"):
            seeds = seed_points(labels, confidence, disparity, valid, frame.rig, config=config.seed_points)
            cloud = _view_cloud(frame, disparity, valid, config)
        views.append(PanicleView(frame.name, labels.astype(np.uint16), confidence, seeds, cloud, disparity_shift=shift))
    if not any(v.seeds.landmark.sum() > 0 for v in views):
        kept = sum(len(v.seeds.ids) for v in views)
        why = (f"{kept} seeds kept, none with confidence >= {config.seed_points.min_confidence} within the landmark "
               "filter shares" if kept else "no seeds found")
        raise ValueError(f"scan {scan.name!r}: no landmark seeds in any of the {len(views)} kept views "
                         f"(seeds: {source}): {why}")
    return PreparedPanicle(scan, config, source, names_all, selection, frames, priors, views,
                           dict(timer.seconds), dict(timer.cpu_seconds), seed_scale)


def reconstruct_panicle(prepared: PreparedPanicle, config: SorghumConfig | None = None, *, ablation: str | None = None,
                        reuse: PanicleResult | None = None) -> PanicleResult:
    """Shift prior, registration, fusion, counting, metric and truth checks of a prepared scan.

    Parameters
    ----------
    prepared : PreparedPanicle
        From :func:`prepare_panicle`.
    config : SorghumConfig, optional
        Default ``prepared.config``; its seed, view, stereo and seed-point options must be the
        ones ``prepared`` was made with.
    ablation : str, optional
        One of :data:`ABLATIONS`; default ``config.ablation``.
    reuse : PanicleResult, optional
        An earlier result of the same ``prepared``: its mask shifts are taken over when this
        run needs them with the same shift options, and its pairwise ICP edges when this run
        registers the same points from the same starts with the same ICP options (only the
        pose-graph step then runs). The stages taken over keep their earlier seconds and are
        listed in ``result["timings_reused"]``.

    Returns
    -------
    PanicleResult
    """
    config = config or prepared.config
    if ablation is not None:
        config = dataclasses.replace(config, ablation=ablation)
    changed = [k for k in _PREPARED_FIELDS if getattr(config, k) != getattr(prepared.config, k)]
    if config.fusion.view_voxel_size != prepared.config.fusion.view_voxel_size:  # the views' clouds are prepared
        changed.append("fusion.view_voxel_size")
    if changed:
        raise ValueError(f"reconstruct_panicle: config differs from the prepared scan's in {', '.join(changed)}; "
                         "prepare the scan again")
    scan, frames, views, priors, selection = prepared.scan, prepared.frames, prepared.views, prepared.priors, prepared.selection
    names = prepared.names
    timer = StageTimer("panicle pipeline")
    reused: dict[str, tuple[float, float]] = {}
    warnings = _selection_warnings(selection, prepared.names_all)
    lonely = [v.name for v in views if len(v.seeds.landmark_points) < config.registration.min_points]
    if lonely and config.ablation != "kinematics":
        warnings.append(f"{len(lonely)} views have too few landmark seeds to register and keep their corrected prior: "
                        + ", ".join(lonely[:5]) + (" ..." if len(lonely) > 5 else ""))
    registration, shifts = None, {}
    if config.ablation == "kinematics":
        poses = priors.copy()
    else:
        edges = pose_graph_edges(selection.rings, selection.closed, selection.angles,
                                 ring_neighbours=config.registration.ring_neighbours,
                                 between_neighbours=config.registration.between_neighbours)
        landmark_points = [v.seeds.landmark_points for v in views]
        init = None
        if config.ablation != "no-shift":
            if (reuse is not None and reuse.config.shift == config.shift and reuse.view_names == prepared.names
                    and set(reuse.shifts) == {(e.source, e.target) for e in edges}):
                shifts = reuse.shifts
                reused["shift_prior"] = _stage_seconds(reuse, "shift_prior")
            else:
                with timer("shift_prior"):
                    camera = frames[0].rig.camera
                    shifts = {(e.source, e.target): shift_prior(landmark_points[e.target], landmark_points[e.source],
                                                                priors[e.target], priors[e.source], camera,
                                                                config=config.shift)
                              for e in edges}
            # shift_prior moves its second view (the edge's source) onto the first (its target)
            init = {key: invert_pose(priors[key[1]]) @ s.correction @ priors[key[0]] for key, s in shifts.items()}
        full_cloud = config.ablation == "full-cloud-icp"
        icp_points = [v.cloud.points for v in views] if full_cloud else landmark_points
        pairwise = _reusable_pairwise(reuse, config, edges, prepared.names)
        with timer("registration"):
            registration = register_views(icp_points, priors, edges, init=init, config=config.registration,
                                          optimise=config.ablation != "no-final-opt", pairwise=pairwise)
        if pairwise is not None:
            reused["pairwise_icp"] = _stage_seconds(reuse, "pairwise_icp")
        poses = registration.poses
        if registration.registered.sum() < len(views):
            missing = [names[k] for k in np.flatnonzero(~registration.registered)]
            warnings.append(f"{len(missing)} views are not joined to the first view by any registered edge and keep "
                            "their corrected prior: " + ", ".join(missing[:5]) + (" ..." if len(missing) > 5 else ""))
    with timer("fusion"):
        centres = [transform_points(T, v.seeds.centres) for v, T in zip(views, poses)]
        cloud = voxel_downsample(concatenate([v.cloud.transformed(T).with_attribute("view", np.full(len(v.cloud), k, np.int16))
                                              for k, (v, T) in enumerate(zip(views, poses))]), config.fusion.voxel_size)
        seed_cloud = _seed_cloud(views, poses, config)
    with timer("counting"):
        all_centres = np.concatenate([c.reshape(-1, 3) for c in centres])
        centre_views = np.repeat(np.arange(len(centres)), [len(c.reshape(-1, 3)) for c in centres])
        count = count_seeds(all_centres, cloud=seed_cloud.points, views=centre_views, config=config.counting)
        size = seed_size([v.seeds.diameters for v in views], config=config.size)
    with timer("metric"):
        scores = alpha_beta_scores(points=cloud.points, colours=cloud.colors, images=[f.left for f in frames],
                                   camera_matrix=frames[0].rig.camera.K, poses=poses,
                                   seed_instances=[v.labels for v in views], config=config.metric)
    wall = {**prepared.seconds, **timer.seconds}
    cpu = {**prepared.cpu_seconds, **timer.cpu_seconds}
    if registration is not None:
        # the registration stage split into its two steps (pairwise ICP, pose graph or chain)
        for step, (w, c) in registration.seconds.items():
            wall[step], cpu[step] = w, c
    for stage, (w, c) in reused.items():
        wall[stage], cpu[stage] = w, c
    if "pairwise_icp" in reused:
        wall["registration"] = wall["pairwise_icp"] + wall.get("pose_graph", 0.0)
        cpu["registration"] = cpu["pairwise_icp"] + cpu.get("pose_graph", 0.0)
    truth = _true_poses(scan, frames)
    result = _result_dict(scan, config, prepared.source, selection, prepared.names_all, views, registration, shifts,
                          warnings)
    if prepared.seed_scale is not None:
        result["seed_scale"] = prepared.seed_scale
    result.update(_count_summary(count, size, scores))
    result.update(_counts_2d(views, names))
    sites_truth = None
    if truth is not None or scan.ground_truth is not None:
        with timer("truth_checks"):
            result["truth"] = truth_summary(views, frames, priors, poses, truth, names)
            if isinstance(scan.ground_truth, PanicleGroundTruth) and scan.ground_truth.visible is not None:
                sites_truth = _sites_truth(count, all_centres, views, names, scan.ground_truth,
                                           gauge=None if truth is None else rigid_alignment(poses, truth))
                result["truth"].update(_sites_summary(sites_truth, scan.ground_truth, count))
        wall["truth_checks"], cpu["truth_checks"] = timer.seconds["truth_checks"], timer.cpu_seconds["truth_checks"]
    wall["total"] = float(sum(v for k, v in wall.items() if k not in _NOT_IN_TOTAL))
    cpu["total"] = float(sum(v for k, v in cpu.items() if k not in _NOT_IN_TOTAL))
    result["timings"] = {k: round(v, 3) for k, v in wall.items()}
    result["timings_cpu"] = {k: round(v, 3) for k, v in cpu.items()}
    if reused:
        result["timings_reused"] = sorted(reused)
    return PanicleResult(scan.name, config, config.ablation, prepared.source, names, selection, priors, poses, truth,
                         views, centres, [v.seeds.ids for v in views], [v.seeds.confidence for v in views], cloud,
                         seed_cloud, registration, shifts, result, wall, pipeline_settings(config, seeds=prepared.source),
                         count=count, scores=scores, sites_truth=sites_truth, cpu_timings=cpu)


def _stage_seconds(result: PanicleResult, stage: str) -> tuple[float, float]:
    return float(result.timings.get(stage, 0.0)), float(result.cpu_timings.get(stage, 0.0))


def _reusable_pairwise(reuse: PanicleResult | None, config: SorghumConfig, edges, names: list[str]) -> list | None:
    """``reuse``'s pairwise ICP edges when they are what this run's ICP would compute: the same
    points (seed landmarks, or full clouds), the same starts (with or without the mask shift),
    the same ICP and edge options."""
    if reuse is None or reuse.registration is None:
        return None
    def points(c): return "full" if c.ablation == "full-cloud-icp" else "seeds"
    def starts(c): return (c.ablation != "no-shift", c.shift)
    def icp(c): return (c.registration.icp, c.registration.ring_neighbours, c.registration.between_neighbours,
                        c.registration.min_fitness, c.registration.min_points)
    same = (points(reuse.config) == points(config) and starts(reuse.config) == starts(config)
            and icp(reuse.config) == icp(config) and reuse.config.fusion.view_voxel_size == config.fusion.view_voxel_size)
    if not same or reuse.view_names != names or [r.edge for r in reuse.registration.edges] != list(edges):
        return None
    return reuse.registration.edges


def _finite_or_none(value: float, digits: int) -> float | None:
    return round(float(value), digits) if np.isfinite(value) else None


def _count_summary(count: SeedCount, size: SeedSize, scores: ABScores) -> dict:
    """The count, the seed size and the unsupervised metric as result.json reports them (NaN
    metric: its reason)."""
    summary = {
        "seed_count": int(count.count),
        "counting": {**count.summary(), "settings": count.config},
        "seed_size": size.summary(),
        "seed_volume_cm3": round(seed_volume_cm3(count.count, size.diameter), 4) if size.seeds else None,
        "seed_packing": _finite_or_none(seed_packing(count.sites, diameter=size.diameter, count=count.count), 5),
        "ab_mse": float(scores.ab_mse),
        "ab_ssim": float(scores.ab_ssim),
        "metric": {"seeds_used": int(scores.seeds_used), "images": int(len(scores.image_mse))},
    }
    if scores.reason:
        summary["metric"]["reason"] = scores.reason
    return summary


def _counts_2d(views: list[PanicleView], names: list[str]) -> dict:
    """Seed instances in four kept views of one ring 90 degrees apart (Sec. 3.6.1), for 2D vs
    3D: the first ring in which the panicle is whole in all four; nothing when no ring has four
    kept views."""
    from phenoskel.sorghum.count_2d import ring_result_entry

    return ring_result_entry({n: v.labels for n, v in zip(names, views)})


def _sites_truth(count: SeedCount, centres: np.ndarray, views: list[PanicleView], names: list[str], truth,
                 *, gauge: np.ndarray | None = None):
    """Seed sites matched to the true seeds (in the truth's frame, ``gauge``); each centre's
    true seed from the truth masks."""
    from phenoskel.sorghum.site_truth import site_truth

    rows = {n: i for i, n in enumerate(truth.view_names)}
    kept = [rows[n] for n in names if n in rows]
    detection = None
    if all(v.true_ids is not None for v in views):
        detection = np.concatenate([np.asarray(v.true_ids, np.int64) - 1 for v in views])  # true id 0: none
    return site_truth(count, truth, centres, detection_seed=detection, views=kept if len(kept) == len(names) else None,
                      gauge=gauge)


def _sites_summary(sites, truth, count: SeedCount) -> dict:
    return {
        "total_seeds": int(truth.seed_count),
        "visible_seeds": int(sites.visible_seeds),
        "site_precision": float(sites.precision),
        "site_recall": float(sites.recall),
        "site_visible_recall": float(sites.visible_recall),
        "count_error_visible": int(count.count) - int(sites.visible_seeds),
        "misses": sites.misses,
        "false_sites": sites.false_sites,
    }


def truth_summary(views: list[PanicleView], frames, priors: np.ndarray, poses: np.ndarray,
                  truth: np.ndarray | None, names: list[str]) -> dict:
    """Pose errors (priors and registered) and the seed-centre scatter before and after registration."""
    from phenoskel.sorghum.truth_checks import pose_errors, seed_centre_scatter, true_seed_ids

    checks: dict = {}
    if truth is not None:
        registered = pose_errors(poses, truth, names=names)
        prior = pose_errors(priors, truth, names=names)
        checks.update({
            "pose_error_mm_median": registered["translation_mm_median"],
            "rotation_mrad_median": registered["rotation_mrad_median"],
            "pose_error_mm_mean": registered["translation_mm_mean"],
            "rotation_mrad_mean": registered["rotation_mrad_mean"],
            "pose_error_mm_max": registered["translation_mm_max"],
            "rotation_mrad_max": registered["rotation_mrad_max"],
            "pose_offset_camera_mm": dict(zip("xyz", registered["camera_offset_mm"])),
            "pose_error_mm_median_less_offset": registered["translation_mm_median_less_offset"],
            "prior_pose_error_mm_median": prior["translation_mm_median"],
            "prior_rotation_mrad_median": prior["rotation_mrad_median"],
            "per_view": {n: {"translation_mm": registered["per_view"][n]["translation_mm"],
                             "rotation_mrad": registered["per_view"][n]["rotation_mrad"],
                             "prior_translation_mm": prior["per_view"][n]["translation_mm"],
                             "prior_rotation_mrad": prior["per_view"][n]["rotation_mrad"]} for n in names},
        })
    if all(f.instance_map is not None for f in frames):
        for view, frame in zip(views, frames):
            view.true_ids = true_seed_ids(view.labels, frame.instance_map, view.seeds.ids)
        ids = [v.true_ids for v in views]
        before = seed_centre_scatter([transform_points(T, v.seeds.centres) for v, T in zip(views, priors)], ids)
        after = seed_centre_scatter([transform_points(T, v.seeds.centres) for v, T in zip(views, poses)], ids)
        checks["seed_scatter_mm_median"] = after["rms_mm_median"]
        checks["seed_scatter_prior_mm_median"] = before["rms_mm_median"]
        checks["seed_scatter"] = {k: v for k, v in after.items() if k != "per_seed"}
        checks["seed_scatter_prior"] = {k: v for k, v in before.items() if k != "per_seed"}
        matched = int(sum((v.true_ids > 0).sum() for v in views))
        checks["seeds_matched_to_truth"] = matched
        checks["seeds_kept"] = int(sum(len(v.seeds.ids) for v in views))
    return checks


def _per_seed_scatter(views: list[PanicleView], priors: np.ndarray, poses: np.ndarray) -> dict | None:
    from phenoskel.sorghum.truth_checks import seed_centre_scatter

    if any(v.true_ids is None for v in views):
        return None
    ids = [v.true_ids for v in views]
    return {label: seed_centre_scatter([transform_points(T, v.seeds.centres) for v, T in zip(views, P)], ids)["per_seed"]
            for label, P in (("prior", priors), ("registered", poses))}


def pipeline_settings(config: SorghumConfig, *, seeds: str | None = None) -> dict:
    """Everything that shapes a panicle result, as plain JSON values.

    Every option of ``config`` but ``figures``, with ``seeds`` resolved (``auto`` becomes the
    source it picks) and, for the seed model, the SHA-256 of the checkpoint's content instead
    of its path. :func:`phenoskel.vine.pipeline.settings_hash` of this is stored with each result.

    Examples
    --------
    >>> settings = pipeline_settings(SorghumConfig(seeds="truth", ablation="kinematics"))
    >>> settings["seeds"], settings["ablation"], "checkpoint" in settings
    ('truth', 'kinematics', False)
    """
    values = config.to_dict()
    values.pop("figures")
    values.pop("checkpoint")
    values["seeds"] = seeds or resolve_seeds(config)
    if values["seeds"] == "model":
        values["checkpoint_sha256"] = _checkpoint_digest(_checkpoint_path(config))
    return json.loads(json.dumps(values, default=_json_default))


def resolve_seeds(config: SorghumConfig) -> str:
    """The seed source ``config.seeds`` stands for: ``auto`` is the model when its checkpoint exists, else the baseline."""
    if config.seeds != "auto":
        return config.seeds
    return "model" if _checkpoint_path(config).is_file() else "baseline"


def write_results(result: PanicleResult, out: str | os.PathLike, *, inputs=(), force: bool = False) -> Path:
    """Write the results folder atomically: built as ``.<name>.partial``, swapped in at the end.

    ``out`` follows :func:`phenoskel.outputs.result_folder`: new, empty or an earlier
    ``sorghum run`` result, never one of ``inputs``. The manifest records the settings and
    their hash (:func:`pipeline_settings`).

    Layout: ``result.json`` (written last; its ``timings`` are also in ``timings.json``),
    ``config.json``, ``registration.json`` (poses
    prior / registered / true, edges, shifts), ``clouds/panicle.ply`` (colour cloud),
    ``clouds/seeds.ply`` (seed points with ``view`` and ``seed`` attributes),
    ``seed_centres.csv`` (view, seed id, confidence, world x y z, true id), ``masks/<view>.png``
    (the seed instance masks used, uint16) and ``figures/`` (pose error per view,
    seed-centre scatter before and after registration).
    """
    names = [outputs.safe_output_name(n) for n in result.view_names]
    if len(set(names)) < len(names):
        raise ValueError(f"scan {result.scan!r}: view names {result.view_names} give the same output file name twice")
    settings = result.settings or pipeline_settings(result.config)
    manifest = {"settings_hash": settings_hash(settings), "settings": settings}
    with outputs.result_folder(out, command=COMMAND, inputs=inputs, force=force, manifest=manifest) as folder:
        _write_folder(result, folder)
    return Path(out)


def run_panicle_scan(scan_path: str | os.PathLike, out: str | os.PathLike, config: SorghumConfig | None = None, *,
                     segmenter=None, ablation: str | None = None, force: bool = False) -> PanicleResult:
    """Load the panicle scan at ``scan_path`` (only its kept views), run :func:`run_panicle`
    and write the results to ``out``.

    ``out`` is checked before any work (:func:`phenoskel.outputs.check_out`; the scan and the
    checkpoint are inputs) and replaced only when the run succeeds.
    """
    config = config or SorghumConfig()
    if ablation is not None:
        config = dataclasses.replace(config, ablation=ablation)
    inputs = (scan_path, config.checkpoint)
    outputs.check_out(out, command=COMMAND, inputs=inputs, force=force)
    if segmenter is None:
        _check_seed_source(config)
    t0, cpu0 = time.perf_counter(), time.process_time()
    scan = load_panicle_scan(scan_path, config.views)
    load_seconds, load_cpu = time.perf_counter() - t0, time.process_time() - cpu0
    result = run_panicle(scan, config, segmenter=segmenter)
    result.timings = {"load": load_seconds, **result.timings}
    result.timings["total"] += load_seconds
    result.cpu_timings = {"load": load_cpu, **result.cpu_timings}
    result.cpu_timings["total"] += load_cpu
    result.result["timings"] = {k: round(v, 3) for k, v in result.timings.items()}
    result.result["timings_cpu"] = {k: round(v, 3) for k, v in result.cpu_timings.items()}
    write_results(result, out, inputs=inputs, force=force)
    return result


def load_panicle_scan(path: str | os.PathLike, views: ViewSelectionConfig | None = None):
    """A panicle scan folder: a phenoskel scan (only the frames :func:`select_views` keeps are
    read) or a real panicle folder (:func:`phenoskel.datasets.read_panicle_folder`)."""
    from phenoskel.datasets import read_panicle_folder, read_scan
    from phenoskel.datasets.io import read_pose
    from phenoskel.datasets.schema import confine
    from phenoskel.datasets.synthetic import read_scan_index, scan_frame_folders

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: scan folder not found")
    if not path.is_dir():
        raise ValueError(f"{path}: not a folder; give a panicle scan folder")
    if not (path / "scan.json").is_file():
        return read_panicle_folder(path)
    index = read_scan_index(path)
    if index.kind != "panicle":
        raise ValueError(f"{path / 'scan.json'}: a {index.kind} scan; 'sorghum run' reads panicle scans")
    listed = scan_frame_folders(path, index)
    if not listed:
        raise ValueError(f"{path / 'scan.json'}: lists no frames")
    priors = np.stack([read_pose(confine(folder, "pose_prior.json")) for _, folder in listed])
    selection = select_views([name for name, _ in listed], priors, config=views)
    # the seed instance maps are the only maps the reconstruction reads (truth seeds, truth checks)
    scan = read_scan(path, frames=[listed[i][0] for i in selection.indices], maps=("instance_map",))
    scan.metadata = {**scan.metadata, "views_in_scan": len(listed)}
    return scan


# --- per-view work ---------------------------------------------------------------------


def _segmenter(scan, config: SorghumConfig, segmenter):
    """The seed segmenter of ``config``, its name and the view enlargement it runs at (None
    unless it is the network)."""
    if segmenter is not None:
        return segmenter, "custom", None
    source = resolve_seeds(config)
    if source == "truth":
        missing = [f.name for f in scan.frames if f.instance_map is None]
        if missing:
            raise ValueError(f"scan {scan.name!r}: --seeds truth needs the scan's seed-instance masks "
                             f"(instance.png), frame {missing[0]!r} has none")
        return None, source, None
    from phenoskel.sorghum.seed_eval import make_segmenter

    if source == "baseline":
        return make_segmenter("baseline"), source, None
    from phenoskel.sorghum.seed_model import load_seed_checkpoint, seed_scale_for

    path = _checkpoint_path(config)
    _check_seed_source(config)
    model, meta = load_seed_checkpoint(path)
    width = scan.frames[0].left.shape[1]
    scale = seed_scale_for(meta, width) if config.seed_scale is None else config.seed_scale
    if config.seed_scale is None and "image_width" not in meta:
        log.warning(f"seed model {path} records no training image width: the {width} px views go to it as they are "
                    "(set seed_scale if its seeds were another size in pixels)")
    if scale != 1:
        log.info(f"scan {scan.name!r}: views of {width} px wide are enlarged {scale:g}x for the seed network "
                 f"(trained on {meta.get('image_width')} px views)")
    return make_segmenter("network", model=model, meta=meta, scale=scale, mirrors=config.seed_mirrors), source, float(scale)


def _check_seed_source(config: SorghumConfig) -> None:
    if resolve_seeds(config) == "model" and not _checkpoint_path(config).is_file():
        if config.checkpoint is None:
            raise FileNotFoundError(f"--seeds model: no seed model is shipped yet ({_checkpoint_path(config)} is missing); "
                                    "train one with 'phenoskel sorghum seeds train', or use --seeds baseline")
        raise FileNotFoundError(f"seed model checkpoint {config.checkpoint} does not exist")


def _checkpoint_path(config: SorghumConfig) -> Path:
    from phenoskel.sorghum.seed_model import DEFAULT_CHECKPOINT

    return Path(config.checkpoint) if config.checkpoint else DEFAULT_CHECKPOINT


def _segment_view(frame, segment, region: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Seed instances of the left image: the truth masks, or the segmenter on the panicle region
    (:func:`panicle_region`)."""
    if segment is None:
        labels = np.asarray(frame.instance_map)
        ids, compact = np.unique(labels, return_inverse=True)
        compact = compact.reshape(labels.shape)
        if ids[0] != 0:
            compact += 1
        return compact.astype(np.int32), np.ones(int(compact.max()))
    r0, r1, c0, c1 = region
    labels = np.zeros(frame.left.shape[:2], np.int32)
    if r1 <= r0 or c1 <= c0:
        return labels, np.zeros(0)
    found = segment(np.ascontiguousarray(frame.left[r0:r1, c0:c1]))
    labels[r0:r1, c0:c1] = found.labels
    return labels, np.asarray(found.confidence, float)


def _sgbm(rig, stereo: StereoConfig) -> SGBMConfig:
    return stereo.sgbm or SGBMConfig.for_depth_range(rig, near=stereo.min_depth, far=stereo.max_depth,
                                                     speckle_window_size=stereo.speckle_window_size,
                                                     uniqueness_ratio=stereo.uniqueness_ratio,
                                                     block_size=stereo.block_size)


def _shifted_disparity(frame, region, labels: np.ndarray, disparity: np.ndarray, valid: np.ndarray,
                       stereo: StereoConfig) -> tuple[np.ndarray, float]:
    """SGBM's disparity moved by the view's shift from its seeds' Lucas-Kanade refinement
    (:func:`phenoskel.sorghum.seed_points.seed_disparity_shift`), and the shift; as it is,
    with 0, when switched off."""
    if stereo.seed_refine_iterations == 0:
        return disparity, 0.0
    refined = refine_in_region(frame.left, frame.right, region, disparity, valid,
                               iterations=stereo.seed_refine_iterations, window=stereo.seed_refine_window)
    shift = seed_disparity_shift(labels, disparity, valid, refined, window=stereo.seed_refine_window)
    return np.where(valid, disparity + np.float32(shift), disparity), shift


def _view_cloud(frame, disparity: np.ndarray, valid: np.ndarray, config: SorghumConfig) -> PointCloud:
    from phenoskel.stereo import disparity_to_points

    depth = np.where(valid, frame.rig.disparity_to_depth(np.maximum(disparity, 1e-6)), np.inf)
    keep = valid & (depth <= config.stereo.max_depth)
    cloud = disparity_to_points(disparity, keep, frame.rig, image=frame.left)
    return voxel_downsample(cloud, config.fusion.view_voxel_size) if len(cloud) else cloud


def _seed_cloud(views: list[PanicleView], poses: np.ndarray, config: SorghumConfig) -> PointCloud:
    """The points of every counted seed of every view in the world (the count evaluates its
    density on them with ``density_on="cloud"``), voxel-thinned."""
    clouds = [PointCloud(transform_points(T, v.seeds.points), attributes={
        "view": np.full(len(v.seeds.points), k, np.int16), "seed": v.seeds.point_seed.astype(np.int32)})
        for k, (v, T) in enumerate(zip(views, poses))]
    fused = concatenate(clouds)
    return voxel_downsample(fused, config.fusion.seed_voxel_size) if len(fused) else fused


def _true_poses(scan, frames) -> np.ndarray | None:
    if all(f.T_world_left_true is not None for f in frames):
        return np.stack([f.T_world_left_true for f in frames])
    return None


def _selection_warnings(selection: ViewSelection, names: list[str]) -> list[str]:
    return [f"ring {g['ring']!r} has a gap of {1000 * g['metres']:.0f} mm between {g['after']} and {g['before']}: "
            "it is registered as an open arc (no loop closure across the gap)" for g in selection.gaps]


def _result_dict(scan, config, source, selection, names_all, views, registration, shifts, warnings) -> dict:
    per_view = {v.name: v.seeds.summary() for v in views}
    totals = {k: int(sum(s[k] for s in per_view.values())) for k in next(iter(per_view.values()))}
    result = {
        "scan": scan.name,
        "ablation": config.ablation,
        "seeds": source,
        "views": {**selection.to_dict(names_all), "views_in_scan": int(scan.metadata.get("views_in_scan", len(names_all)))},
        "seed_points": {"total": totals, "per_view": per_view},
        "stereo": {"disparity_shift_px_median": float(np.median([v.disparity_shift for v in views])),
                   "per_view": {v.name: {"disparity_shift_px": round(float(v.disparity_shift), 4)} for v in views}},
        "warnings": warnings,
    }
    if shifts:
        used = [s for s in shifts.values() if s.used]
        result["shift_prior"] = {
            "pairs": len(shifts), "used": len(used),
            "shift_px_median": float(np.median([np.linalg.norm(s.shift_px) for s in used])) if used else 0.0,
            "iou_before_median": float(np.median([s.iou_before for s in used])) if used else float("nan"),
            "iou_after_median": float(np.median([s.iou_after for s in used])) if used else float("nan"),
        }
    if registration is not None:
        full = config.ablation == "full-cloud-icp"
        counts = [len(v.cloud) if full else len(v.seeds.landmark_points) for v in views]
        result["registration"] = {**registration.summary(), "points": "full_cloud" if full else "seed_landmarks",
                                  "points_per_view_median": float(np.median(counts))}
    return result


# --- writing ---------------------------------------------------------------------------


def _write_folder(result: PanicleResult, folder: Path) -> None:
    from phenoskel.datasets.io import write_png

    for sub in ("clouds", "figures", "masks"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    for view in result.views:
        write_png(outputs.output_path(folder / "masks", view.name, suffix=".png"), view.labels.astype(np.uint16))
    _write_json(folder / "config.json", result.config.to_dict())
    _write_json(folder / "timings.json", result.timings)  # as a vine result: the batch gathers them into timings.csv
    write_cloud(folder / "clouds" / "panicle.ply", result.cloud)
    write_cloud(folder / "clouds" / "seeds.ply", result.seed_cloud)
    if result.count is not None:
        write_cloud(folder / "seed_sites.ply", PointCloud(result.count.sites.reshape(-1, 3)))
    _write_centres(folder / "seed_centres.csv", result)
    registration = {
        "views": result.view_names,
        "poses_prior": result.poses_prior.tolist(),
        "poses_registered": result.poses.tolist(),
        "edges": [] if result.registration is None else [e.to_dict(result.view_names) for e in result.registration.edges],
        "shifts": [{"source": result.view_names[s], "target": result.view_names[t], **p.to_dict()}
                   for (s, t), p in result.shifts.items()],
    }
    if result.poses_true is not None:
        registration["poses_true"] = result.poses_true.tolist()
    _write_json(folder / "registration.json", registration)
    if result.config.figures:
        _figures(result, folder / "figures", _per_seed_scatter(result.views, result.poses_prior, result.poses))
    _write_json(folder / RESULT_FILE, result.result)


def _write_centres(path: Path, result: PanicleResult) -> None:
    lines = ["view,seed,confidence,x,y,z,true_seed"]
    for view, centres, ids, conf in zip(result.views, result.seed_centres, result.seed_ids, result.seed_confidence):
        true = view.true_ids if view.true_ids is not None else np.zeros(len(ids), int)
        for c, i, p, t in zip(centres, ids, conf, true):
            lines.append(f"{view.name},{int(i)},{float(p):.4f},{c[0]:.6f},{c[1]:.6f},{c[2]:.6f},{int(t)}")
    atomic.write_text(path, "\n".join(lines) + "\n")


def _figures(result: PanicleResult, folder: Path, per_seed: dict | None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    truth = result.result.get("truth", {})
    if "per_view" in truth:
        per_view = truth["per_view"]
        names = list(per_view)
        fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
        for ax, key, unit in ((axes[0], "translation_mm", "mm"), (axes[1], "rotation_mrad", "mrad")):
            ax.plot([per_view[n][f"prior_{key}"] for n in names], ".-", color="tab:red", label="kinematic prior")
            ax.plot([per_view[n][key] for n in names], ".-", color="tab:blue", label=f"registered ({result.ablation})")
            ax.set_ylabel(f"{key.split('_')[0]} error, {unit}")
            ax.grid(alpha=0.3)
        axes[0].legend()
        axes[1].set_xlabel("view (lower ring, then upper ring)")
        axes[0].set_title(f"{result.scan}: pose error of each view after one rigid alignment to the truth")
        fig.tight_layout()
        atomic.save_figure(fig, folder / "pose_error.png", dpi=110, format="png")
    if per_seed and all(len(per_seed[k]) for k in ("prior", "registered")):  # no seed matched in two views: no histogram
        fig, ax = plt.subplots(figsize=(6, 4))
        values = [np.array(list(per_seed[k].values())) for k in ("prior", "registered")]
        top = max(float(np.percentile(np.concatenate(values), 99)), 1e-3)
        bins = np.linspace(0, top, 50)
        ax.hist(values[0], bins=bins, alpha=0.6, color="tab:red", label=f"kinematic prior (median {np.median(values[0]):.2f} mm)")
        ax.hist(values[1], bins=bins, alpha=0.6, color="tab:blue", label=f"registered (median {np.median(values[1]):.2f} mm)")
        ax.set_xlabel("RMS scatter of one true seed's centres across views, mm")
        ax.set_ylabel("seeds")
        ax.legend()
        ax.set_title(f"{result.scan}: seed-centre scatter ({result.ablation})")
        fig.tight_layout()
        atomic.save_figure(fig, folder / "seed_scatter.png", dpi=110, format="png")


def _write_json(path: Path, value) -> None:
    atomic.write_json(path, value, default=_json_default)
