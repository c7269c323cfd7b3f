"""The UR5 double ring of Sec. 3.2: a flash stereo camera on the arm's wrist circling the panicle.

The camera field of view cannot take the whole head, so the arm circles it twice, on a lower
and an upper ring (Fig. 3.1, 3.2), looking at the panicle axis: 75 stereo pairs per ring,
150 per panicle, about 2.8 cm apart along a ring of 0.34 m radius; the reconstruction later
keeps about 85 of them at 5 cm spacing (Sec. 3.3). The ring heights follow the head: the lower
ring's images reach 6 cm below the head (the stem label), the upper ring's 2 cm above its tip.

Camera (our choice; the thesis names only the 1440 x 1080 labelled images): 1440 x 1080
pixels of 3.45 um, a 4.5 mm lens (about 58 x 45 degrees), baseline 5 cm. At the working
distance (the head's surface, 0.25-0.31 m from the camera) a 3.3 mm seed is 13-19 px across
at 1440 x 1080. The default images are half that size, 720 x 540.

Pose priors "from arm kinematics": the nominal ring geometry. The true camera poses differ by
a hand-eye calibration error, fixed for the panicle (a few mm and a few mrad), and by a small
per-view error (0.4 mm, 0.5 mrad: the noise scale of the thesis's metric validation,
Fig. 3.12), so kinematic priors are too coarse at seed scale, as the thesis found. Images are
rendered at the true poses: ``Frame.T_world_left`` holds the prior, ``T_world_left_true`` the
truth.

Lighting: the lab's black cloth behind the panicle and the camera's flash (``Lighting.night``);
the field background (Sec. 3.7) adds daylight (``Lighting.day``).

Examples
--------
>>> config = RingRigConfig(width=64, height=48, views_per_ring=4)
>>> views = ring_views(config, head_length=0.2, head_radius=0.04, rng=np.random.default_rng(0))
>>> [v.name for v in views][:2], len(views)
(['lower_000', 'lower_001'], 8)
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from phenoskel.datasets.scan import Frame, PanicleGroundTruth, Scan
from phenoskel.geometry import PinholeCamera, StereoRig, look_at, perturb_pose

if TYPE_CHECKING:
    from phenoskel.synth.panicles import PanicleScene

FULL_WIDTH, FULL_HEIGHT = 1440, 1080  # the thesis's labelled image size (Sec. 3.3.1)
RINGS = ("lower", "upper")


@dataclass(frozen=True)
class RingRigConfig:
    """Geometry, optics and kinematic errors of the double ring (metres, pixels, radians)."""

    width: int = FULL_WIDTH // 2
    height: int = FULL_HEIGHT // 2
    focal_length_mm: float = 4.5
    pixel_size_um: float = 3.45  # at 1440 x 1080
    baseline: float = 0.05
    ring_radius: float = 0.34  # 85 views at 5 cm spacing on two rings of this radius (Sec. 3.3)
    views_per_ring: int = 75  # about 150 stereo pairs per panicle (Sec. 3.2)
    below_head: float = 0.06  # the lower ring's images reach this far below the head (the label)
    above_head: float = 0.02  # the upper ring's images reach this far above the tip
    min_ring_gap: float = 0.05  # rings at least this far apart on short heads
    hand_eye_translation_sigma: float = 0.002  # per axis; fixed for a panicle
    hand_eye_rotation_sigma: float = 0.003  # rad per axis; fixed for a panicle
    view_translation_sigma: float = 0.0004  # per view (Fig. 3.12, scale 1)
    view_rotation_sigma: float = 0.0005  # rad per view

    def __post_init__(self) -> None:
        if self.width < 8 or self.height < 8:
            raise ValueError(f"RingRigConfig: image size must be at least 8x8, got {self.width}x{self.height}")
        if self.views_per_ring < 1:
            raise ValueError(f"RingRigConfig: views_per_ring must be >= 1, got {self.views_per_ring}")
        if self.baseline <= 0 or self.focal_length_mm <= 0 or self.pixel_size_um <= 0 or self.ring_radius <= 0:
            raise ValueError("RingRigConfig: baseline, focal length, pixel size and ring radius must be positive")

    @classmethod
    def full_resolution(cls, **overrides) -> RingRigConfig:
        """The thesis's 1440 x 1080 images."""
        return cls(**({"width": FULL_WIDTH, "height": FULL_HEIGHT} | overrides))


@dataclass(frozen=True)
class RingView:
    """One stop on a ring: its name, the kinematic pose prior and the true pose (left camera)."""

    name: str
    ring: str
    T_prior: np.ndarray
    T_true: np.ndarray


def ring_rig(config: RingRigConfig = RingRigConfig()) -> StereoRig:
    """The rectified stereo rig at ``config``'s image size."""
    f_full = config.focal_length_mm * 1000.0 / config.pixel_size_um
    K = np.array(
        [
            [f_full * config.width / FULL_WIDTH, 0.0, (config.width - 1) / 2.0],
            [0.0, f_full * config.height / FULL_HEIGHT, (config.height - 1) / 2.0],
            [0.0, 0.0, 1.0],
        ]
    )
    return StereoRig(PinholeCamera(K, config.width, config.height), config.baseline)


def ring_heights(config: RingRigConfig, head_length: float, head_radius: float) -> tuple[float, float]:
    """Heights (z) of the lower and upper rings for a head from z = 0 to ``head_length``."""
    camera = ring_rig(config).camera
    # Half the image height at the head's near surface.
    half = (config.height / 2.0) / camera.fy * max(config.ring_radius - head_radius, 0.05)
    lower = -config.below_head + half
    upper = head_length + config.above_head - half
    if upper - lower < config.min_ring_gap:
        middle = (lower + upper) / 2.0
        lower, upper = middle - config.min_ring_gap / 2.0, middle + config.min_ring_gap / 2.0
    return lower, upper


def ring_views(
    config: RingRigConfig = RingRigConfig(), *, head_length: float, head_radius: float, rng: np.random.Generator
) -> list[RingView]:
    """The 2 x ``views_per_ring`` views of one panicle: the lower ring first, then the upper.

    The camera sits on a circle of ``ring_radius`` round the panicle axis (z) and looks at the
    axis level. ``rng`` draws the hand-eye error (once) and the per-view errors.
    """
    hand_eye = perturb_pose(np.eye(4), rotation_sigma=config.hand_eye_rotation_sigma,
                            translation_sigma=config.hand_eye_translation_sigma, rng=rng)
    start = rng.uniform(0.0, 2 * np.pi)
    views = []
    for ring, z in zip(RINGS, ring_heights(config, head_length, head_radius)):
        for k in range(config.views_per_ring):
            angle = start + 2 * np.pi * k / config.views_per_ring
            eye = np.array([config.ring_radius * np.cos(angle), config.ring_radius * np.sin(angle), z])
            prior = look_at(eye, np.array([0.0, 0.0, z]))
            true = perturb_pose(prior @ hand_eye, rotation_sigma=config.view_rotation_sigma,
                                translation_sigma=config.view_translation_sigma, rng=rng)
            views.append(RingView(f"{ring}_{k:03d}", ring, prior, true))
    return views


# The flash's linear value on a white surface facing it at 1 m. The panicle is 0.25-0.35 m from
# the camera: a white seed (albedo 0.78) there lands near grey 190-220, not saturated.
FLASH_POWER = 0.05


def lighting_for(background: str):
    """The renderer's Lighting: flash only in the lab, flash and daylight in the field."""
    from phenoskel.render.lighting import Lighting

    if background not in ("lab", "field"):
        raise ValueError(f"background must be 'lab' or 'field', got {background!r}")
    if background == "lab":
        return Lighting.night(flash_power=FLASH_POWER)
    return Lighting.day(flash_power=FLASH_POWER, sun_intensity=0.3, sky_ambient=0.1)


def render_panicle_frames(
    panicle: PanicleScene, config: RingRigConfig = RingRigConfig(), *, seed: int
) -> Iterator[Frame]:
    """Render the views of one panicle one at a time (a scan at 1440 x 1080 does not fit in
    memory at once). Each Frame carries the left seed-instance mask as ``instance_map``
    (seed ``i`` is id ``i + 1``, 0 elsewhere), the class map and the true depth.

    The views are those of :func:`ring_views` drawn from ``seed``; ``seed`` also drives the
    sensor noise.
    """
    from phenoskel.render.raycast import Renderer
    from phenoskel.classes import SEED

    light = lighting_for(panicle.background)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 3]))
    rig = ring_rig(config)
    renderer = Renderer(panicle.scene)
    for view in ring_views(config, head_length=panicle.head_length, head_radius=panicle.head_radius, rng=rng):
        pair = renderer.render_stereo(rig, view.T_true, lighting=light, rng=rng)
        left = pair.left
        depth = left.depth.astype(np.float32)
        depth[depth <= 0] = np.nan
        seeds = np.where(left.class_map == SEED, left.instance_map, 0).astype(np.uint16)
        yield Frame(
            name=view.name,
            left=left.rgb,
            right=pair.right.rgb,
            rig=rig,
            T_world_left=view.T_prior,
            T_world_left_true=view.T_true,
            class_map=left.class_map,
            instance_map=seeds,
            depth=depth,
        )


class _TruthCollector:
    """Gathers, frame by frame, what the ground truth needs of the views."""

    def __init__(self, truth: PanicleGroundTruth, rig: StereoRig) -> None:
        self.truth = truth
        self.rig = rig
        self.names: list[str] = []
        self.poses: list[np.ndarray] = []
        self.pixels: list[np.ndarray] = []

    def add(self, frame: Frame) -> None:
        self.add_mask(frame.name, frame.T_world_left_true, frame.instance_map)

    def add_mask(self, name: str, T_world_left: np.ndarray, mask: np.ndarray) -> None:
        from phenoskel.synth.seed_visibility import seed_pixel_counts

        self.names.append(name)
        self.poses.append(T_world_left)
        self.pixels.append(seed_pixel_counts(mask, self.truth.seed_count).astype(np.uint32))

    def finish(self) -> PanicleGroundTruth:
        from dataclasses import replace

        from phenoskel.synth.seed_visibility import seed_visibility

        camera = self.rig.camera
        n = self.truth.seed_count
        truth = replace(
            self.truth,
            view_names=list(self.names),
            view_poses=np.array(self.poses).reshape(-1, 4, 4),
            camera_matrix=camera.K,
            image_size=(camera.width, camera.height),
            seed_pixels=np.array(self.pixels).reshape(-1, n),
            visible=None,
            metadata=dict(self.truth.metadata),
        )
        truth.visible = seed_visibility(truth).visible
        truth.metadata["visible_seeds"] = truth.visible_seeds
        return truth


def scan_panicle(
    panicle: PanicleScene, config: RingRigConfig = RingRigConfig(), *, seed: int, name: str = "panicle"
) -> Scan:
    """Render all views of one panicle into an in-memory Scan with its completed ground truth.

    For full-size scans use :func:`write_panicle_scan`, which streams the frames to disk.
    """
    rig = ring_rig(config)
    collector = _TruthCollector(panicle.ground_truth, rig)
    frames = []
    for frame in render_panicle_frames(panicle, config, seed=seed):
        collector.add(frame)
        frames.append(frame)
    return Scan(name, frames, collector.finish(), _metadata(panicle, config, seed), kind="panicle")


def write_panicle_scan(
    panicle: PanicleScene,
    folder: str | Path,
    config: RingRigConfig = RingRigConfig(),
    *,
    seed: int,
    name: str | None = None,
    metadata: dict | None = None,
) -> Scan:
    """Render one panicle and write its scan folder, frame by frame (``<folder>.partial``,
    renamed when complete). Returns the Scan without its frames (``frames`` is empty) but
    with the completed ground truth and metadata; ``metadata["row"]`` (also in scan.json) is
    its dataset-table row."""
    from phenoskel.datasets.synthetic import ScanWriter, panicle_dataset_row

    folder = Path(folder)
    rig = ring_rig(config)
    collector = _TruthCollector(panicle.ground_truth, rig)
    sheet = PanicleContactSheet()
    meta = _metadata(panicle, config, seed) | (metadata or {})
    with ScanWriter(folder) as writer:
        for frame in render_panicle_frames(panicle, config, seed=seed):
            collector.add(frame)
            sheet.add(frame)
            writer.add_frame(frame)
        scan = Scan(name or folder.name, [], collector.finish(), meta, kind="panicle")
        scan.metadata["row"] = panicle_dataset_row(scan)
        writer.finish(scan, contact_sheet=sheet.image())
    return scan


class PanicleContactSheet:
    """A contact sheet of one panicle: one row per ring, views 45 degrees apart, each seed's
    pixels tinted with a colour of its own (the seed-instance mask), for people to look at."""

    def __init__(self, *, per_ring: int = 8, tile_width: int = 180, alpha: float = 0.45) -> None:
        self.per_ring, self.tile_width, self.alpha = per_ring, tile_width, alpha
        self.frames: dict[str, list[tuple[int, Frame]]] = {}

    def add(self, frame: Frame) -> None:
        ring, _, index = frame.name.rpartition("_")
        # The ring's length is known only at the end: keep a small tile of every frame.
        self.frames.setdefault(ring, []).append((int(index) if index.isdigit() else 0, self._tile(frame)))

    def image(self) -> np.ndarray:
        rows = []
        for ring in sorted(self.frames, key=lambda r: RINGS.index(r) if r in RINGS else 9):
            tiles = [t for _, t in sorted(self.frames[ring], key=lambda item: item[0])]
            count = min(self.per_ring, len(tiles))
            keep = [tiles[int(k * len(tiles) / count)] for k in range(count)]  # evenly round the ring
            keep += [np.zeros_like(keep[0])] * (self.per_ring - len(keep))
            rows.append(np.hstack(keep))
        if not rows:
            raise ValueError("PanicleContactSheet: no frames added")
        return np.vstack(rows)

    def _tile(self, frame: Frame) -> np.ndarray:
        import cv2

        h, w = frame.left.shape[:2]
        size = (self.tile_width, max(1, round(h * self.tile_width / w)))
        # Shrink first, then tint: a tile costs a fraction of tinting the whole image.
        tile = cv2.resize(frame.left, size, interpolation=cv2.INTER_AREA).astype(np.float32)
        if frame.instance_map is not None:
            ids = cv2.resize(frame.instance_map, size, interpolation=cv2.INTER_NEAREST).astype(np.int64)
            hit = ids > 0
            tile[hit] = (1 - self.alpha) * tile[hit] + self.alpha * seed_colours(ids[hit])
        tile = tile.astype(np.uint8)
        cv2.putText(tile, frame.name, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        return tile


def seed_colours(ids: np.ndarray) -> np.ndarray:
    """A bright pseudo-random RGB colour per seed id (float32, 0-255), the same in every view."""
    ids = np.asarray(ids, dtype=np.uint64)
    h = (ids * np.uint64(2654435761)) & np.uint64(0xFFFFFF)
    rgb = np.stack([(h >> np.uint64(s)) & np.uint64(255) for s in (0, 8, 16)], -1).astype(np.float32)
    return 80.0 + rgb * (175.0 / 255.0)


def _metadata(panicle: PanicleScene, config: RingRigConfig, seed: int) -> dict:
    from dataclasses import asdict

    return {
        "crop": "sorghum",
        "species": panicle.ground_truth.species,
        "background": panicle.background,
        "lighting": "night" if panicle.background == "lab" else "day",
        "render_seed": int(seed),
        "rig": asdict(config),
        "generator": "phenoskel.synth",
    }
