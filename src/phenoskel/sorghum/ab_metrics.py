"""The unsupervised reconstruction metrics alpha-beta-MSE and alpha-beta-SSIM (Sec. 3.4).

No ground truth says how well a panicle's views were registered, so the thesis compares each
image with the fused cloud rendered back into it. For every image I_i the sampling function
lambda picks K seeds of the image's seed instances S_i along the vertical centre of the image,
"where the projections are cleanest" (the panicle's surface faces the camera there). Around a
sampled seed s_ik, alpha_ik is a small circle of the image's pixels centred on the seed and
beta_ik the render of the cloud points inside the cone from the camera through that circle,
drawn into the same view at its registered pose (:mod:`phenoskel.sorghum.cone_render`). Both
patches are turned grey and normalised (min/max 0/1 over the circle, Fig. 3.13), then

- Eq. 3.1: ``MSE_ik = 1/N sum_pixels |grad alpha_ik - grad beta_ik|^2`` (image gradients),
- Eq. 3.3: ``SSIM_ik = SSIM(L(alpha_ik), L(beta_ik))`` (image Laplacians),
- Eq. 3.2 / 3.4: both averaged over the sampled seeds of all images, then over panicles
  (:func:`panicle_average`).

Growing alpha-beta-MSE and falling alpha-beta-SSIM mean a worse reconstruction. The two
operators are the thesis's choice among RGB / grey x normalised / raw x intensity / gradient /
Laplacian (Fig. 3.11); :func:`patch_score` computes any of those variants, and
``benchmarks/bench_ab_operators.py`` reruns that comparison. See docs/sorghum_metrics.md.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from phenoskel.geometry import check_pose
from phenoskel.sorghum.cone_render import cloud_spacing, cone_points, render_cone, splat_radius_for

COLOURS = ("grey", "rgb")
OPERATORS = ("intensity", "gradient", "laplacian")
MEASURES = ("mse", "ssim")
_GREY = np.array([0.2125, 0.7154, 0.0721])  # ITU-R BT.709 luma, as skimage.color.rgb2gray


def _check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(choices)}; got {value!r}")


@dataclass(frozen=True)
class ABConfig:
    """Options of :func:`alpha_beta_scores`; the thesis's choices where it makes them (Sec. 3.4),
    ours where it gives no number."""

    seeds_per_image: int = 10  # K of Eq. 3.2 / 3.4 (Sec. 3.4 gives no number; ours)
    centre_band: float = 0.15  # lambda: seed centres at most this fraction of the image width from its vertical centre line (Sec. 3.4 "along the center of the vertical axis"; width ours)
    patch_radius: float = 1.0 / 60.0  # alpha's circle radius as a fraction of the image width: 24 px at 1440x1080, about two seed lengths across (Sec. 3.4 "a small circle of pixels"; size ours)
    min_seed_pixels: int = 40  # lambda ignores seed masks smaller than this at 1440x1080, scaled by image area (mostly hidden seeds; ours)
    colour: str = "grey"  # Sec. 3.4: "normalized grayscale image patches"
    normalise: bool = True  # Sec. 3.4 / Fig. 3.13: min/max of each channel to 0/1 over the circle
    mse_operator: str = "gradient"  # Eq. 3.1: MSE on image gradients
    ssim_operator: str = "laplacian"  # Eq. 3.3: SSIM on image Laplacians
    smoothing: float = 0.0  # Gaussian sigma (px) before the operator; 0 = none, as the thesis (ours)
    ssim_window: int = 7  # SSIM window side, px (scikit-image's default; Sec. 3.4 cites [48])
    splat_radius: float | None = 1.0  # px each cloud point covers; None = sized from the cloud's point spacing (ours)
    blend_depth: float = 1.0e-3  # metres: points this close behind a pixel's nearest one blend into its colour (ours)
    keep_patches: bool = False  # return every (alpha, beta) pair, for figures (Fig. 3.13)

    def __post_init__(self) -> None:
        if int(self.seeds_per_image) < 1:
            raise ValueError(f"ABConfig.seeds_per_image must be >= 1, got {self.seeds_per_image!r}")
        if not 0 < self.centre_band <= 0.5:
            raise ValueError(f"ABConfig.centre_band must be in (0, 0.5], got {self.centre_band!r}")
        if not 0 < self.patch_radius < 0.5:
            raise ValueError(f"ABConfig.patch_radius must be in (0, 0.5) of the image width, got {self.patch_radius!r}")
        if self.min_seed_pixels < 1:
            raise ValueError(f"ABConfig.min_seed_pixels must be >= 1, got {self.min_seed_pixels!r}")
        _check_choice("ABConfig.colour", self.colour, COLOURS)
        _check_choice("ABConfig.mse_operator", self.mse_operator, OPERATORS)
        _check_choice("ABConfig.ssim_operator", self.ssim_operator, OPERATORS)
        if self.smoothing < 0:
            raise ValueError(f"ABConfig.smoothing must be >= 0, got {self.smoothing!r}")
        if self.ssim_window < 3 or self.ssim_window % 2 == 0:
            raise ValueError(f"ABConfig.ssim_window must be an odd number >= 3, got {self.ssim_window!r}")
        if self.splat_radius is not None and not 0 <= self.splat_radius <= 8:
            raise ValueError(f"ABConfig.splat_radius must be in 0-8 px or None, got {self.splat_radius!r}")
        if not self.blend_depth >= 0:
            raise ValueError(f"ABConfig.blend_depth must be >= 0 metres, got {self.blend_depth!r}")


@dataclass(frozen=True)
class SeedSample:
    """Seeds picked by lambda in one image: instance ``ids`` (K,), ``centres`` (K, 2) float
    (u column, v row) of their masks and their ``pixels`` (K,)."""

    ids: np.ndarray
    centres: np.ndarray
    pixels: np.ndarray


@dataclass(frozen=True)
class PatchPair:
    """One sampled seed's image patch alpha and cloud render beta (Fig. 3.13).

    ``real`` and ``rendered`` are (2 r + 1, 2 r + 1, 3) uint8 squares centred on the seed,
    ``circle`` the (2 r + 1, 2 r + 1) bool circle the scores average over, ``covered`` the
    pixels the render reached.
    """

    view: int
    seed_id: int
    centre: tuple[int, int]
    real: np.ndarray
    rendered: np.ndarray
    circle: np.ndarray
    covered: np.ndarray
    mse: float
    ssim: float


@dataclass(frozen=True)
class ABScores:
    """Result of :func:`alpha_beta_scores` for one panicle.

    Attributes
    ----------
    ab_mse, ab_ssim : float
        Eq. 3.2 and 3.4 for this panicle (the mean over every sampled seed of every image);
        NaN when no seed was sampled, with ``reason`` saying why.
    image_mse, image_ssim : (V,) float arrays
        Mean over each image's sampled seeds; NaN for an image without one. They measure how
        well the whole cloud agrees with that image, not that view's own pose error (its own
        points, fused at its pose, always land on its own pixels; docs/sorghum_metrics.md).
    seeds_per_image : (V,) int array
        Seeds lambda sampled in each image.
    seeds_used : int
        Their total (the I K of Eq. 3.2).
    seed_view, seed_id : (S,) int arrays
        Image index and instance id of every sampled seed.
    seed_centre : (S, 2) float array
        Its mask's centre (u, v), pixels.
    seed_mse, seed_ssim : (S,) float arrays
        MSE_ik and SSIM_ik (Eq. 3.1, 3.3).
    seed_coverage : (S,) float array
        Fraction of the circle's pixels the render reached.
    patch_radius : int
        r, pixels.
    splat_radius : float
        Splat radius used, pixels.
    point_spacing : float
        The cloud's median nearest-neighbour distance (metres) when the splats were sized from
        it (``ABConfig.splat_radius=None``), else NaN.
    patches : list of PatchPair, or None
        Every (alpha, beta) pair when ``ABConfig.keep_patches``.
    reason : str
        Empty when the scores are defined, otherwise why they are NaN.
    seconds : float
        Wall time of the call.
    """

    ab_mse: float
    ab_ssim: float
    image_mse: np.ndarray
    image_ssim: np.ndarray
    seeds_per_image: np.ndarray
    seeds_used: int
    seed_view: np.ndarray
    seed_id: np.ndarray
    seed_centre: np.ndarray
    seed_mse: np.ndarray
    seed_ssim: np.ndarray
    seed_coverage: np.ndarray
    patch_radius: int
    splat_radius: float
    point_spacing: float
    patches: list[PatchPair] | None = None
    reason: str = ""
    seconds: float = 0.0
    config: ABConfig = field(default_factory=ABConfig)


def alpha_beta_scores(
    *,
    points: np.ndarray,
    colours: np.ndarray,
    images: list[np.ndarray],
    camera_matrix: np.ndarray,
    poses: np.ndarray,
    seed_instances: list[np.ndarray],
    config: ABConfig = ABConfig(),
) -> ABScores:
    """alpha-beta-MSE and alpha-beta-SSIM of one panicle's fused cloud (Sec. 3.4, Eq. 3.1-3.4).

    Parameters
    ----------
    points : (N, 3) float array
        The fused cloud C, world frame, metres.
    colours : (N, 3) array
        Its colours: uint8 0-255, or float 0-1.
    images : list of V (H, W, 3) uint8 arrays
        The images I_i the cloud was built from (left images, rectified).
    camera_matrix : (3, 3) array
        Their pinhole intrinsics (pixels, no distortion).
    poses : (V, 4, 4) array
        Registered world-from-left-camera pose T_i of each image, metres: the poses the cloud was
        fused with.
    seed_instances : list of V (H, W) integer arrays
        Seed instances S_i of each image (uint16 ids, 0 = not a seed): the segmentation's, or
        a scan's true masks.
    config : ABConfig

    Returns
    -------
    ABScores
        ``ab_mse`` (lower is better) and ``ab_ssim`` (higher is better), per image and per seed.
        NaN with a ``reason`` when the cloud is empty or lambda finds no seed in any image.

    Raises
    ------
    ValueError
        When the inputs disagree in length or shape, or hold NaN.

    Examples
    --------
    A flat, textured wall seen by one camera, its cloud built from the image itself:

    >>> K = np.array([[200.0, 0, 39.5], [0, 200.0, 29.5], [0, 0, 1]])
    >>> rng = np.random.default_rng(0)
    >>> image = rng.integers(0, 255, (60, 80, 3), dtype=np.uint8)
    >>> v, u = np.mgrid[0:60, 0:80]
    >>> points = np.stack([(u - 39.5) / 200, (v - 29.5) / 200, np.ones_like(u)], -1).reshape(-1, 3)
    >>> seeds = np.zeros((60, 80), np.uint16); seeds[26:34, 36:44] = 1
    >>> s = alpha_beta_scores(points=points, colours=image.reshape(-1, 3), images=[image],
    ...                       camera_matrix=K, poses=np.eye(4)[None], seed_instances=[seeds],
    ...                       config=ABConfig(min_seed_pixels=10, patch_radius=0.1))
    >>> round(s.ab_mse, 6), round(s.ab_ssim, 6), s.seeds_used
    (0.0, 1.0, 1)
    """
    start = time.perf_counter()
    points, colours, images, K, poses, seed_instances = _check_inputs(points, colours, images, camera_matrix, poses, seed_instances)
    V = len(images)
    H, W = images[0].shape[:2] if V else (0, 0)
    radius = max(2, int(round(config.patch_radius * W))) if V else 0
    min_pixels = max(1, int(round(config.min_seed_pixels * (H * W) / (1440 * 1080))))
    spacing = np.nan
    splat = float(config.splat_radius) if config.splat_radius is not None else 0.0
    if config.splat_radius is None and len(points) >= 2 and V:
        spacing = cloud_spacing(points)
        splat = splat_radius_for(spacing, float(K[0, 0]), _near_depth(points, poses))
    empty = _empty_scores(V, radius, splat, spacing, config)
    if V == 0:
        return _finish(empty, "no images", start)
    if len(points) == 0:
        return _finish(empty, "the cloud has no points", start)
    circle = _circle(radius)
    # the cone: the circle, widened by what the operators and SSIM window read round its edge,
    # a splat and the rounding of a projection to its pixel
    reach = radius + config.ssim_window // 2 + 1 + int(np.ceil(3 * config.smoothing)) + splat + 1.0
    colours01 = colours.astype(np.float32) / 255.0 if colours.dtype == np.uint8 else colours.astype(np.float32)
    per_image_mse, per_image_ssim = np.full(V, np.nan), np.full(V, np.nan)
    counts = np.zeros(V, dtype=np.int64)
    rows: list[tuple] = []
    patches: list[PatchPair] | None = [] if config.keep_patches else None
    for i in range(V):
        sample = sample_seeds(seed_instances[i], count=config.seeds_per_image, centre_band=config.centre_band,
                              min_pixels=min_pixels, margin=radius)
        if len(sample.ids) == 0:
            continue
        cones = cone_points(points, K, poses[i], sample.centres, reach)
        mses, ssims = [], []
        for seed_id, centre, cone in zip(sample.ids, sample.centres, cones):
            cu, cv = int(round(centre[0])), int(round(centre[1]))
            real = images[i][cv - radius: cv + radius + 1, cu - radius: cu + radius + 1]
            rendered, covered = render_cone(cone, colours01, centre=(cu, cv), half_size=radius,
                                            splat_radius=splat, blend_depth=config.blend_depth)
            options = dict(colour=config.colour, normalise=config.normalise, mask=circle, smoothing=config.smoothing,
                           ssim_window=config.ssim_window)
            mse = patch_score(rendered, real, operator=config.mse_operator, measure="mse", **options)
            ssim = patch_score(rendered, real, operator=config.ssim_operator, measure="ssim", **options)
            mses.append(mse)
            ssims.append(ssim)
            rows.append((i, int(seed_id), centre[0], centre[1], mse, ssim, float(covered[circle].mean())))
            if patches is not None:
                patches.append(PatchPair(i, int(seed_id), (cu, cv), np.ascontiguousarray(real),
                                         np.rint(rendered * 255).astype(np.uint8), circle, covered, mse, ssim))
        counts[i] = len(mses)
        per_image_mse[i], per_image_ssim[i] = np.mean(mses), np.mean(ssims)
    if not rows:
        return _finish(empty, f"no seed of at least {min_pixels} px within {config.centre_band:g} of the image width "
                              f"of the vertical centre line, {radius} px from the border, in any of the {V} images", start)
    table = np.array([r[2:] for r in rows], dtype=float)
    return ABScores(
        ab_mse=float(table[:, 2].mean()),
        ab_ssim=float(table[:, 3].mean()),
        image_mse=per_image_mse,
        image_ssim=per_image_ssim,
        seeds_per_image=counts,
        seeds_used=len(rows),
        seed_view=np.array([r[0] for r in rows], dtype=np.int64),
        seed_id=np.array([r[1] for r in rows], dtype=np.int64),
        seed_centre=table[:, :2],
        seed_mse=table[:, 2],
        seed_ssim=table[:, 3],
        seed_coverage=table[:, 4],
        patch_radius=radius,
        splat_radius=splat,
        point_spacing=float(spacing),
        patches=patches,
        reason="",
        seconds=time.perf_counter() - start,
        config=config,
    )


def panicle_average(scores: list[ABScores]) -> tuple[float, float, int]:
    """The outer 1/P sum_p of Eq. 3.2 and 3.4: mean alpha-beta-MSE and alpha-beta-SSIM over the
    panicles whose scores are defined, and how many those are (NaN, NaN, 0 when none is).

    Examples
    --------
    >>> a = alpha_beta_scores(points=np.zeros((0, 3)), colours=np.zeros((0, 3), np.uint8), images=[],
    ...                       camera_matrix=np.eye(3), poses=np.zeros((0, 4, 4)), seed_instances=[])
    >>> panicle_average([a])
    (nan, nan, 0)
    """
    defined = [s for s in scores if np.isfinite(s.ab_mse) and np.isfinite(s.ab_ssim)]
    if not defined:
        return float("nan"), float("nan"), 0
    return float(np.mean([s.ab_mse for s in defined])), float(np.mean([s.ab_ssim for s in defined])), len(defined)


def mean_confidence_interval(values, *, level: float = 0.95) -> tuple[float, float, float, int]:
    """Mean of per-panicle values and the Student-t confidence interval of that mean (Fig. 3.14:
    "95 % confidence intervals of the mean" over panicles).

    NaN values are left out. Returns ``(mean, low, high, n)``; with one value the interval is
    that value's (NaN, NaN), with none everything is NaN and ``n`` is 0.

    Examples
    --------
    >>> m, lo, hi, n = mean_confidence_interval([1.0, 2.0, 3.0])
    >>> round(m, 3), round(lo, 3), round(hi, 3), n
    (2.0, -0.484, 4.484, 3)
    """
    from scipy.stats import t

    if not 0 < level < 1:
        raise ValueError(f"mean_confidence_interval: level must lie in (0, 1), got {level}")
    values = np.asarray(values, dtype=float).ravel()
    values = values[np.isfinite(values)]
    n = len(values)
    if n == 0:
        return float("nan"), float("nan"), float("nan"), 0
    mean = float(values.mean())
    if n == 1:
        return mean, float("nan"), float("nan"), 1
    half = float(t.ppf(0.5 + level / 2, n - 1) * values.std(ddof=1) / np.sqrt(n))
    return mean, mean - half, mean + half, n


def sample_seeds(
    instances: np.ndarray,
    *,
    count: int,
    centre_band: float = 0.15,
    min_pixels: int = 1,
    margin: int = 0,
) -> SeedSample:
    """The sampling function lambda (Sec. 3.4): up to ``count`` seeds along the vertical centre
    of an image.

    Candidates are the seeds whose mask has at least ``min_pixels`` pixels, whose centre lies
    within ``centre_band`` x the image width of the vertical centre line and at least
    ``margin`` pixels inside the image. Sorted top to bottom they are cut into ``count`` runs of
    (nearly) equal length, and from each run the seed nearest the centre line is taken: the
    sample spans the panicle's height and keeps to where it faces the camera.

    Parameters
    ----------
    instances : (H, W) integer array
        Seed instance ids, 0 = not a seed.
    count : int
        K.
    centre_band : float
        Half-width of the band round the centre line, fraction of the image width.
    min_pixels : int
    margin : int

    Returns
    -------
    SeedSample
        Ordered top to bottom; empty when there is no candidate.

    Examples
    --------
    >>> m = np.zeros((40, 40), np.uint16)
    >>> m[5:9, 18:22] = 1; m[30:34, 18:22] = 2; m[20:24, 0:4] = 3
    >>> sample_seeds(m, count=5, min_pixels=4).ids.tolist()
    [1, 2]
    """
    instances = np.asarray(instances)
    if instances.ndim != 2 or not np.issubdtype(instances.dtype, np.integer):
        raise ValueError(f"sample_seeds: instances must be a (H, W) integer array, got {instances.dtype} {instances.shape}")
    if int(count) < 1:
        raise ValueError(f"sample_seeds: count must be >= 1, got {count!r}")
    H, W = instances.shape
    rows, cols = np.nonzero(instances)
    nothing = SeedSample(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0, np.int64))
    if len(rows) == 0:
        return nothing
    ids, inverse, pixels = np.unique(instances[rows, cols], return_inverse=True, return_counts=True)
    u = np.bincount(inverse, weights=cols) / pixels
    v = np.bincount(inverse, weights=rows) / pixels
    off_centre = np.abs(u - (W - 1) / 2.0)
    cu, cv = np.rint(u), np.rint(v)
    keep = ((pixels >= min_pixels) & (off_centre <= centre_band * W)
            & (cu >= margin) & (cu <= W - 1 - margin) & (cv >= margin) & (cv <= H - 1 - margin))
    candidates = np.flatnonzero(keep)
    if len(candidates) == 0:
        return nothing
    candidates = candidates[np.argsort(v[candidates], kind="stable")]
    chosen = [run[np.argmin(off_centre[run])] for run in np.array_split(candidates, min(int(count), len(candidates)))]
    chosen = np.array(chosen, dtype=np.int64)
    return SeedSample(ids[chosen].astype(np.int64), np.stack([u[chosen], v[chosen]], axis=1), pixels[chosen].astype(np.int64))


def patch_score(
    rendered: np.ndarray,
    real: np.ndarray,
    *,
    colour: str = "grey",
    normalise: bool = True,
    operator: str = "gradient",
    measure: str = "mse",
    mask: np.ndarray | None = None,
    smoothing: float = 0.0,
    ssim_window: int = 7,
) -> float:
    """Compare a rendered patch with the image patch (one of the variants of Fig. 3.11).

    Parameters
    ----------
    rendered, real : (h, w, 3) or (h, w) arrays
        beta and alpha: uint8 0-255 or float 0-1, same shape.
    colour : {"grey", "rgb"}
        Grey uses BT.709 luma; RGB scores each channel and averages.
    normalise : bool
        Stretch each channel of each patch to min 0 / max 1 over ``mask`` (a constant channel
        becomes 0); otherwise keep 0-1 intensities.
    operator : {"intensity", "gradient", "laplacian"}
        Compare the intensities, the image gradients (central differences, both axes) or the
        image Laplacians (5-point stencil), after an optional Gaussian of ``smoothing`` px.
    measure : {"mse", "ssim"}
        Mean squared difference over the mask's pixels (a gradient's two components summed, as
        the squared norm of Eq. 3.1), or the mean of scikit-image's SSIM map over the mask (data
        range: the span of both operator images).
    mask : (h, w) bool array, optional
        Pixels scored (the patch's circle); all by default.
    smoothing : float
    ssim_window : int
        Odd side of the SSIM window; shrunk to the patch when larger.

    Returns
    -------
    float
        0 (MSE) or 1 (SSIM) for identical patches.

    Examples
    --------
    >>> a = np.zeros((9, 9)); a[:, 4:] = 1.0
    >>> patch_score(a, a), patch_score(a, a, operator="laplacian", measure="ssim")
    (0.0, 1.0)
    >>> round(patch_score(np.roll(a, 1, axis=1), a, normalise=False), 4)
    0.1944
    """
    _check_choice("patch_score: colour", colour, COLOURS)
    _check_choice("patch_score: operator", operator, OPERATORS)
    _check_choice("patch_score: measure", measure, MEASURES)
    rendered, real = np.asarray(rendered), np.asarray(real)
    if rendered.shape != real.shape or rendered.ndim not in (2, 3) or (rendered.ndim == 3 and rendered.shape[2] not in (1, 3)):
        raise ValueError(f"patch_score: patches must be (h, w) or (h, w, 3) of one shape, got {rendered.shape} and {real.shape}")
    if min(real.shape[:2]) < 3:
        raise ValueError(f"patch_score: patches must be at least 3x3 pixels, got {real.shape[:2]}")
    if mask is None:
        mask = np.ones(real.shape[:2], dtype=bool)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != real.shape[:2] or not mask.any():
        raise ValueError(f"patch_score: mask must be a non-empty {real.shape[:2]} bool array, got {mask.shape}")
    a = patch_operator(rendered, colour=colour, normalise=normalise, operator=operator, mask=mask, smoothing=smoothing)
    b = patch_operator(real, colour=colour, normalise=normalise, operator=operator, mask=mask, smoothing=smoothing)
    if measure == "mse":
        # (h, w, channels, components): sum the components (|grad|^2), average pixels and channels
        return float(((a - b) ** 2).sum(axis=3)[mask].mean())
    return _masked_ssim(a, b, mask, ssim_window)


def patch_operator(
    patch: np.ndarray,
    *,
    colour: str = "grey",
    normalise: bool = True,
    operator: str = "gradient",
    mask: np.ndarray | None = None,
    smoothing: float = 0.0,
) -> np.ndarray:
    """The operator image :func:`patch_score` compares (Fig. 3.11 shows such images).

    Returns
    -------
    (h, w, C, D) float array
        C = 1 (grey) or 3 (RGB) channels; D = 2 components (d/du, d/dv) for the gradient,
        else 1.

    Examples
    --------
    >>> a = np.zeros((5, 5)); a[:, 2:] = 1.0
    >>> patch_operator(a)[2, :, 0, 0].tolist()
    [0.0, 0.5, 0.5, 0.0, 0.0]
    """
    patch = np.asarray(patch)
    if mask is None:
        mask = np.ones(patch.shape[:2], dtype=bool)
    return _operator(_prepare(patch, colour, normalise, np.asarray(mask, dtype=bool)), operator, smoothing)


def _prepare(patch: np.ndarray, colour: str, normalise: bool, mask: np.ndarray) -> np.ndarray:
    """(h, w, C) float64 in 0-1: grey (C = 1) or RGB, each channel stretched over the mask."""
    x = patch.astype(np.float64)
    if patch.dtype == np.uint8:
        x /= 255.0
    if x.ndim == 2:
        x = x[:, :, None]
    if colour == "grey" and x.shape[2] == 3:
        x = (x @ _GREY)[:, :, None]
    if normalise:
        low = x[mask].min(axis=0)
        span = x[mask].max(axis=0) - low
        x = np.where(span > 0, (x - low) / np.where(span > 0, span, 1.0), 0.0)
    return x


def _operator(x: np.ndarray, operator: str, smoothing: float) -> np.ndarray:
    """(h, w, C, components) operator image of an (h, w, C) patch."""
    if smoothing > 0:
        x = ndimage.gaussian_filter(x, sigma=(smoothing, smoothing, 0), mode="nearest")
    if operator == "intensity":
        return x[:, :, :, None]
    if operator == "gradient":
        gy, gx = np.gradient(x, axis=(0, 1))
        return np.stack([gx, gy], axis=3)
    return np.stack([ndimage.laplace(x[:, :, c], mode="nearest") for c in range(x.shape[2])], axis=2)[:, :, :, None]


def _masked_ssim(a: np.ndarray, b: np.ndarray, mask: np.ndarray, window: int) -> float:
    from skimage.metrics import structural_similarity

    side = min(a.shape[0], a.shape[1])
    window = min(window, side if side % 2 else side - 1)
    values = []
    for c in range(a.shape[2]):
        for k in range(a.shape[3]):
            x, y = a[:, :, c, k], b[:, :, c, k]
            span = max(x.max(), y.max()) - min(x.min(), y.min())
            if span == 0:  # both constant and equal
                values.append(1.0)
                continue
            _, full = structural_similarity(x, y, data_range=span, win_size=window, full=True)
            values.append(float(full[mask].mean()))
    return float(np.mean(values))


def _near_depth(points: np.ndarray, poses: np.ndarray, samples: int = 2000) -> float:
    """Typical camera z (metres) of the near side of the cloud: the median over views of the
    lower quartile of a fixed sample's depths in front of the camera."""
    probe = points[np.random.default_rng(0).choice(len(points), size=min(samples, len(points)), replace=False)]
    depths = []
    for T in poses:
        z = (probe - T[:3, 3]) @ T[:3, 2]
        z = z[z > 0]
        if len(z):
            depths.append(np.quantile(z, 0.25))
    return float(np.median(depths)) if depths else 0.0


def _circle(radius: int) -> np.ndarray:
    d = np.arange(-radius, radius + 1)
    return d[:, None] ** 2 + d[None, :] ** 2 <= radius * radius


def _check_inputs(points, colours, images, camera_matrix, poses, seed_instances):
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"alpha_beta_scores: points must be (N, 3), got shape {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError("alpha_beta_scores: points hold NaN or infinite values (drop them first)")
    colours = np.asarray(colours)
    if colours.shape != points.shape:
        raise ValueError(f"alpha_beta_scores: colours must be {points.shape} like the points, got {colours.shape}")
    if colours.dtype != np.uint8:
        if not np.issubdtype(colours.dtype, np.floating):
            raise ValueError(f"alpha_beta_scores: colours must be uint8 (0-255) or float (0-1), got {colours.dtype}")
        if colours.size and not (np.all(np.isfinite(colours)) and colours.min() >= 0 and colours.max() <= 1):
            raise ValueError("alpha_beta_scores: float colours must lie in 0-1 (pass uint8 for 0-255)")
    images = [np.asarray(image) for image in images]
    seed_instances = [np.asarray(s) for s in seed_instances]
    V = len(images)
    if len(seed_instances) != V:
        raise ValueError(f"alpha_beta_scores: {V} images but {len(seed_instances)} seed-instance images")
    poses = np.asarray(poses, dtype=np.float64)
    if poses.shape != (V, 4, 4):
        raise ValueError(f"alpha_beta_scores: poses must be ({V}, 4, 4) for {V} images, got shape {poses.shape}")
    if V:
        check_pose(poses, name="alpha_beta_scores: poses")
    K = np.asarray(camera_matrix, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"alpha_beta_scores: camera_matrix must be a finite (3, 3) matrix with positive focal lengths, got {K.tolist()}")
    for i, (image, seeds) in enumerate(zip(images, seed_instances)):
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"alpha_beta_scores: images[{i}] must be a (H, W, 3) uint8 array, got {image.dtype} {image.shape}")
        if image.shape != images[0].shape:
            raise ValueError(f"alpha_beta_scores: images[{i}] is {image.shape} but images[0] is {images[0].shape}")
        if seeds.shape != image.shape[:2] or not np.issubdtype(seeds.dtype, np.integer):
            raise ValueError(f"alpha_beta_scores: seed_instances[{i}] must be a {image.shape[:2]} integer array "
                             f"like images[{i}], got {seeds.dtype} {seeds.shape}")
    return points, colours, images, K, poses, seed_instances


def _empty_scores(V: int, radius: int, splat: float, spacing: float, config: ABConfig) -> ABScores:
    nan = np.full(V, np.nan)
    return ABScores(
        ab_mse=float("nan"), ab_ssim=float("nan"), image_mse=nan, image_ssim=nan.copy(),
        seeds_per_image=np.zeros(V, dtype=np.int64), seeds_used=0, seed_view=np.zeros(0, np.int64),
        seed_id=np.zeros(0, np.int64), seed_centre=np.zeros((0, 2)), seed_mse=np.zeros(0), seed_ssim=np.zeros(0),
        seed_coverage=np.zeros(0), patch_radius=radius, splat_radius=splat, point_spacing=float(spacing),
        patches=[] if config.keep_patches else None, config=config,
    )


def _finish(scores: ABScores, reason: str, start: float) -> ABScores:
    from dataclasses import replace

    return replace(scores, reason=reason, seconds=time.perf_counter() - start)
