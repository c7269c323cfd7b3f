"""The slider stereo rig of Fig. 4.2: a side-facing and a down-facing pair on a linear slider.

The robot drives down the alley between two rows (Sec. 4.2); at each vine the slider carries
both stereo pairs to 7 positions along the row and every pair is triggered, with the flash of
[42], at each of them: 14 stereo pairs per vine. The world frame is the vine's (see
``phenoskel.synth.vines``): x along the row, y across it away from the robot, z up.

Poses "from robot kinematics" (Sec. 5.3.1) are the nominal slider-and-mount geometry; the true
camera poses differ from them by a calibration error of each pair's mount (the same at every
position) and by the slider's repeatability at each stop (``perturb_pose``), so registration
has real work to do. Images are rendered at the true poses; ``Frame.T_world_left`` holds the
prior and ``Frame.T_world_left_true`` the truth.

Examples
--------
>>> config = SliderRigConfig(width=64, height=54)
>>> views = rig_views(config, rng=np.random.default_rng(0))
>>> len(views), views[0].name
(14, 'side_00')
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from phenoskel.datasets.scan import Frame, Scan
from phenoskel.geometry import PinholeCamera, StereoRig, look_at, perturb_pose

if TYPE_CHECKING:
    from phenoskel.render.lighting import Lighting
    from phenoskel.synth.vines import VineScene

FULL_WIDTH, FULL_HEIGHT = 2448, 2048  # 5 MP sensor of the flash camera [42]
LIGHTING = ("night", "day")
PAIRS = ("side", "down")


@dataclass(frozen=True)
class SliderRigConfig:
    """Geometry, optics and kinematic errors of the slider rig (metres, degrees, pixels).

    The default image size is a quarter of the sensor on each side (612 x 512), so a
    14-pair scan renders in seconds on 2 cores; ``SliderRigConfig.full_resolution()`` gives
    2448 x 2048. Camera positions are our reading of Fig. 4.2 (the thesis gives no numbers).
    """

    width: int = FULL_WIDTH // 4
    height: int = FULL_HEIGHT // 4
    focal_length_mm: float = 6.0  # about 70 x 60 degree field of view on the sensor below
    pixel_size_um: float = 3.45  # at full resolution
    baseline: float = 0.11  # left-right distance of each pair
    positions: int = 7  # slider stops per vine, Sec. 4.2
    slider_range: tuple[float, float] = (-1.05, 1.05)  # x of the first and last stop
    side_eye: tuple[float, float] = (-1.1, 1.6)  # (y, z) of the side pair's left camera
    side_target: tuple[float, float] = (0.0, 1.65)  # (y, z) it looks at, level across the row
    down_eye: tuple[float, float] = (-0.7, 2.75)  # (y, z) of the down pair, above the canopy
    down_target: tuple[float, float] = (0.1, 1.7)  # looks down onto the cordon
    mount_rotation_sigma: float = 0.5  # deg, calibration error of each pair's mount
    mount_translation_sigma: float = 0.01  # m
    slider_rotation_sigma: float = 0.1  # deg, repeatability at each stop
    slider_translation_sigma: float = 0.003  # m
    # The base does not stop at the same place for every vine: its path wanders towards and
    # away from the row (so a vine looks bigger or smaller, the reason for the thesis's pole
    # distance variable, Sec. 5.5.1) and along it. Per scan; the robot's odometry knows it.
    standoff_sigma: float = 0.06  # m, across the row
    along_row_sigma: float = 0.05  # m

    def __post_init__(self) -> None:
        if self.width < 8 or self.height < 8:
            raise ValueError(f"SliderRigConfig: image size must be at least 8x8, got {self.width}x{self.height}")
        if self.positions < 1:
            raise ValueError(f"SliderRigConfig: positions must be >= 1, got {self.positions}")
        if self.baseline <= 0 or self.focal_length_mm <= 0 or self.pixel_size_um <= 0:
            raise ValueError("SliderRigConfig: baseline, focal length and pixel size must be positive")

    @classmethod
    def full_resolution(cls, **overrides) -> SliderRigConfig:
        """The sensor's full 2448 x 2048 images."""
        return cls(**({"width": FULL_WIDTH, "height": FULL_HEIGHT} | overrides))


@dataclass(frozen=True)
class RigView:
    """One stop of one pair: its name, the kinematic pose prior and the true pose (left camera)."""

    name: str
    pair: str
    T_prior: np.ndarray
    T_true: np.ndarray


def slider_rig(config: SliderRigConfig = SliderRigConfig()) -> StereoRig:
    """The rectified stereo rig shared by both pairs at ``config``'s image size."""
    f_full = config.focal_length_mm * 1000.0 / config.pixel_size_um
    scale_x, scale_y = config.width / FULL_WIDTH, config.height / FULL_HEIGHT
    K = np.array(
        [
            [f_full * scale_x, 0.0, (config.width - 1) / 2.0],
            [0.0, f_full * scale_y, (config.height - 1) / 2.0],
            [0.0, 0.0, 1.0],
        ]
    )
    return StereoRig(PinholeCamera(K, config.width, config.height), config.baseline)


def rig_views(config: SliderRigConfig = SliderRigConfig(), *, rng: np.random.Generator) -> list[RigView]:
    """The 2 x ``positions`` views of one vine: side pair first, then the down pair.

    Parameters
    ----------
    config : SliderRigConfig
    rng : numpy Generator
        Draws the mount calibration errors and the slider repeatability.
    """
    views = []
    along, standoff = rng.normal(0.0, [config.along_row_sigma, config.standoff_sigma])
    stops = np.linspace(*config.slider_range, config.positions) + along
    base = np.array([0.0, standoff, 0.0])
    for pair, eye, target in (
        ("side", config.side_eye, config.side_target),
        ("down", config.down_eye, config.down_target),
    ):
        mount_error = perturb_pose(
            np.eye(4),
            rotation_sigma=np.radians(config.mount_rotation_sigma),
            translation_sigma=config.mount_translation_sigma,
            rng=rng,
        )
        for k, x in enumerate(stops):
            prior = look_at(np.array([x, *eye]) + base, np.array([x, *target]) + base)
            true = perturb_pose(
                prior @ mount_error,
                rotation_sigma=np.radians(config.slider_rotation_sigma),
                translation_sigma=config.slider_translation_sigma,
                rng=rng,
            )
            views.append(RigView(f"{pair}_{k:02d}", pair, prior, true))
    return views


def lighting_variant(name: str) -> Lighting:
    """The renderer's ``Lighting`` for ``"night"`` or ``"day"`` (Fig. 4.3)."""
    from phenoskel.render.lighting import Lighting

    if name not in LIGHTING:
        raise ValueError(f"lighting must be one of {LIGHTING}, got {name!r}")
    return Lighting.night() if name == "night" else Lighting.day()


def scan_vine(
    vine: VineScene,
    config: SliderRigConfig = SliderRigConfig(),
    *,
    seed: int,
    lighting: str = "night",
    name: str = "vine",
) -> Scan:
    """Render the 14 stereo pairs of one vine scene into a Scan with labels and true depth.

    Parameters
    ----------
    vine : VineScene
        From :func:`phenoskel.synth.vines.generate_vine`.
    config : SliderRigConfig
    seed : int
        Seeds the pose errors and the sensor noise.
    lighting : {"night", "day"}
    name : str
        The scan's name.

    Returns
    -------
    Scan
        Frames with images, pose prior and true pose, class and instance maps, true depth
        (metres, NaN where no surface); ``ground_truth`` is the vine's.
    """
    from phenoskel.render.raycast import Renderer

    light = lighting_variant(lighting)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 1]))
    rig = slider_rig(config)
    renderer = Renderer(vine.scene)
    frames = []
    for view in rig_views(config, rng=rng):
        pair = renderer.render_stereo(rig, view.T_true, lighting=light, rng=rng)
        depth = pair.left.depth.astype(np.float32)
        depth[depth <= 0] = np.nan
        frames.append(
            Frame(
                name=view.name,
                left=pair.left.rgb,
                right=pair.right.rgb,
                rig=rig,
                T_world_left=view.T_prior,
                T_world_left_true=view.T_true,
                class_map=pair.left.class_map,
                instance_map=pair.left.instance_map.astype(np.uint16),
                depth=depth,
            )
        )
    metadata = {"lighting": lighting, "render_seed": int(seed), "generator": "phenoskel.synth"}
    return Scan(name, frames, vine.ground_truth, metadata)
