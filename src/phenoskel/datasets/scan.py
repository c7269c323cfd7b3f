"""The scan data model every loader returns: a Scan is a list of stereo Frames.

A Frame holds one rectified stereo pair, the rig that took it, the pose prior of its left
camera (world-from-camera, metres; "from robot kinematics", Sec. 5.3.1) and, when known, the
true pose, labels and depth. Synthetic vine scans also carry a VineGroundTruth: every cane's
centreline with radii, the cordon, and the pruning weight (Sec. 5.5); synthetic sorghum panicle
scans a PanicleGroundTruth: every seed's centre, axes and mass, and which seeds each view sees
(Sec. 3.2).

Class ids of the vine label maps (Sec. 4.1): 0 background, 1 cane, 2 cordon, 3 post, 4 leaf,
5 sign. Panicle label maps: 0 background, 1 seed, 2 glume (glumes and sterile spikelets),
3 branch (rachis, branches, pedicels), 4 stem (peduncle), 5 label tag, 6 field (neighbouring
stalks and leaves).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from phenoskel.classes import CLASS_NAMES, PANICLE_CLASS_NAMES  # noqa: F401  (the scan format names them)
from phenoskel.geometry import StereoRig, check_pose

SCAN_KINDS = ("vine", "panicle")


class FrameSizeError(ValueError):
    """An image or label map of a frame does not have the image size of the frame's rig.

    ``field`` is the Frame field at fault, ``expected`` the rig's (H, W), ``got`` its shape.
    """

    def __init__(self, message: str, *, field: str = "", expected: tuple = (), got: tuple = ()) -> None:
        super().__init__(message)
        self.field, self.expected, self.got = field, tuple(expected), tuple(got)


@dataclass
class Frame:
    """One rectified stereo pair and what is known about it.

    Parameters
    ----------
    name : str
        Frame name, unique within its scan (e.g. ``"side_03"``).
    left, right : (H, W, 3) uint8 arrays
        Rectified RGB images.
    rig : StereoRig
        Shared rectified intrinsics and baseline (metres).
    T_world_left : (4, 4) array
        Pose prior of the left camera (world-from-camera, metres).
    T_world_left_true : (4, 4) array, optional
        True pose of the left camera, when known (synthetic scans).
    class_map : (H, W) uint8, optional
        Class ids of the left image (0 bg, 1 cane, 2 cordon, 3 post, 4 leaf, 5 sign).
    instance_map : (H, W) uint16, optional
        Instance ids of the left image, 0 = none.
    depth : (H, W) float32, optional
        True depth z of the left image, metres; NaN where no surface was hit.
    disparity : (H, W) float32, optional
        Precomputed left disparity, pixels; NaN or <= 0 where unknown.
    """

    name: str
    left: np.ndarray
    right: np.ndarray
    rig: StereoRig
    T_world_left: np.ndarray
    T_world_left_true: np.ndarray | None = None
    class_map: np.ndarray | None = None
    instance_map: np.ndarray | None = None
    depth: np.ndarray | None = None
    disparity: np.ndarray | None = None

    def __post_init__(self) -> None:
        shape = (self.rig.camera.height, self.rig.camera.width)
        for label in ("left", "right"):
            image = getattr(self, label)
            if image.ndim != 3 or image.shape[:2] != shape or image.shape[2] != 3:
                raise FrameSizeError(
                    f"Frame {self.name!r}: {label} image must be {shape + (3,)} to match the rig, got {image.shape}",
                    field=label, expected=shape, got=image.shape,
                )
        for label in ("class_map", "instance_map", "depth", "disparity"):
            array = getattr(self, label)
            if array is not None and array.shape != shape:
                raise FrameSizeError(f"Frame {self.name!r}: {label} must be {shape}, got {array.shape}",
                                     field=label, expected=shape, got=array.shape)
        self.T_world_left = check_pose(self.T_world_left, name=f"Frame {self.name!r} pose prior")
        if self.T_world_left_true is not None:
            self.T_world_left_true = check_pose(self.T_world_left_true, name=f"Frame {self.name!r} true pose")

    @property
    def T_world_right(self) -> np.ndarray:
        """Pose prior of the right camera."""
        return self.rig.right_pose(self.T_world_left)


def frame_from_files(calibration: str | Path, *, files: dict | None = None, **fields) -> Frame:
    """Build a :class:`Frame` read from files; a size mismatch names the file at fault.

    ``files`` maps Frame fields (``"left"``, ``"class_map"``, ...) to the files they were
    read from. A left or right image that disagrees with the calibration names both files and
    both sizes; a label map, depth or disparity of another size than the images names its
    own file and both sizes.
    """
    try:
        return Frame(**fields)
    except FrameSizeError as exc:
        files = files or {}
        camera = fields["rig"].camera
        got = f"{exc.got[1]}x{exc.got[0]}" if len(exc.got) >= 2 else str(exc.got)
        source = files.get(exc.field)
        if exc.field in ("left", "right") or source is None:
            image = f" {source}" if source is not None else ""
            raise ValueError(
                f"{calibration}: calibration image size {camera.width}x{camera.height} does not match "
                f"frame {fields.get('name')!r}: its {exc.field} image{image} is {got}"
            ) from None
        what = _FIELD_WORDS.get(exc.field, exc.field)
        raise ValueError(
            f"{source}: {what} is {got} but the images of frame {fields.get('name')!r} are "
            f"{camera.width}x{camera.height}"
        ) from None


_FIELD_WORDS = {"class_map": "class map", "instance_map": "instance map", "depth": "depth map", "disparity": "disparity map"}


@dataclass
class Branch:
    """One woody branch of a vine as a tube: a centreline polyline with radii.

    Parameters
    ----------
    centreline : (P, 3) float array
        Points along the branch centre, base first, metres (world frame).
    radii : (P,) float array
        Tube radius at each point, metres.
    parent : int
        Index of the parent cane in ``VineGroundTruth.canes``; -1 for a cane growing from a
        cordon spur (and for cordon pieces).
    source_vine : int
        Which vine grew it: 0 the scanned vine, -1 / +1 the neighbour before / after it along
        the row (their canes grow into the scene, Sec. 5.5.2).
    """

    centreline: np.ndarray
    radii: np.ndarray
    parent: int = -1
    source_vine: int = 0

    def __post_init__(self) -> None:
        self.centreline = np.asarray(self.centreline, dtype=np.float64)
        self.radii = np.asarray(self.radii, dtype=np.float64)
        if self.centreline.ndim != 2 or self.centreline.shape[1] != 3 or len(self.centreline) < 2:
            raise ValueError(f"Branch: centreline must be (P, 3) with P >= 2, got {self.centreline.shape}")
        if self.radii.shape != (len(self.centreline),):
            raise ValueError(f"Branch: radii must be ({len(self.centreline)},), got {self.radii.shape}")

    @property
    def length(self) -> float:
        """Arc length of the centreline, metres."""
        return float(np.linalg.norm(np.diff(self.centreline, axis=0), axis=1).sum())

    @property
    def volume(self) -> float:
        """Volume of the tube as a chain of conical frustums, cubic metres."""
        h = np.linalg.norm(np.diff(self.centreline, axis=0), axis=1)
        r1, r2 = self.radii[:-1], self.radii[1:]
        return float(np.sum(np.pi * h * (r1 * r1 + r1 * r2 + r2 * r2) / 3.0))


@dataclass
class VineGroundTruth:
    """Exact geometry and phenotype of one synthetic vine scene.

    Parameters
    ----------
    canes : list of Branch
        Every one-year cane in the scene, the neighbours' included (see ``source_vine``).
    cordon : list of Branch
        Old wood: this vine's trunk and two cordon arms, and the neighbours' arms in view.
    pruning_weight : float
        "Measured" pruning weight of the scanned vine, kg (true weight plus scale noise).
    pruning_weight_true : float
        Mass of the scanned vine's one-year canes (``source_vine == 0``), kg.
    metadata : dict
        Seed, vigour, wood density and other generation facts.
    """

    canes: list[Branch] = field(default_factory=list)
    cordon: list[Branch] = field(default_factory=list)
    pruning_weight: float = 0.0
    pruning_weight_true: float = 0.0
    metadata: dict = field(default_factory=dict)

    def centrelines(self, *, source_vine: int | None = None) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Cane centrelines (P, 3) and radii (P,) as two lists, optionally of one source vine."""
        canes = [c for c in self.canes if source_vine is None or c.source_vine == source_vine]
        return [c.centreline for c in canes], [c.radii for c in canes]


@dataclass
class PanicleGroundTruth:
    """Exact seeds and phenotypes of one synthetic sorghum panicle (Sec. 3.2).

    Seed ``i`` (0-based) has instance id ``i + 1`` in the seed-instance masks. Each seed is an
    ellipsoid: ``seed_centres[i] + seed_rotations[i] @ (seed_semi_axes[i] * u)`` for unit
    vectors ``u``; axis 0 is the seed's length (pointing away from its pedicel), 1 its width,
    2 its thickness.

    Parameters
    ----------
    species : str
        Name of the species preset (``phenoskel.synth.panicles.SPECIES``).
    seed_centres : (N, 3) float, metres, world frame.
    seed_rotations : (N, 3, 3) float, world-from-seed rotations (columns: the seed's axes).
    seed_semi_axes : (N, 3) float, metres (half length, half width, half thickness).
    seed_mass_g : (N,) float, grams (volume x the seed's density).
    glume_cover : (N,) float
        Fraction of the seed's length its glumes cover from the pedicel end; 0 = no glumes.
    lost : (N,) bool
        Seeds that fell off between imaging and the hand count (still on the panicle in the images).
    husks_counted : int
        Unremoved husks the counting machine counted as seeds.
    panicle_weight_g : float
        Seeds, glumes, branches and the stem piece above the cut, grams.
    view_names : list of str
        Views the visibility below refers to, in order (empty before rendering).
    view_poses : (V, 4, 4) float
        True world-from-left-camera pose of each view.
    camera_matrix : (3, 3) float, image_size : (width, height)
        Intrinsics of the left images the masks belong to.
    seed_pixels : (V, N) int
        Unoccluded pixels of each seed in each view's seed-instance mask.
    visible : (V, N) bool
        Seed visible in the view: at least 20 % of its projected area is unoccluded there
        (``phenoskel.synth.seed_visibility.seed_visibility``).
    metadata : dict
        Seed, preset values and generation facts.
    """

    species: str
    seed_centres: np.ndarray
    seed_rotations: np.ndarray
    seed_semi_axes: np.ndarray
    seed_mass_g: np.ndarray
    glume_cover: np.ndarray
    lost: np.ndarray
    husks_counted: int = 0
    panicle_weight_g: float = 0.0
    view_names: list[str] = field(default_factory=list)
    view_poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    camera_matrix: np.ndarray = field(default_factory=lambda: np.eye(3))
    image_size: tuple[int, int] = (0, 0)
    seed_pixels: np.ndarray | None = None
    visible: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.seed_centres = np.asarray(self.seed_centres, dtype=np.float64).reshape(-1, 3)
        n = len(self.seed_centres)
        self.seed_rotations = np.asarray(self.seed_rotations, dtype=np.float64).reshape(n, 3, 3)
        self.seed_semi_axes = np.asarray(self.seed_semi_axes, dtype=np.float64).reshape(n, 3)
        self.seed_mass_g = np.asarray(self.seed_mass_g, dtype=np.float64).reshape(n)
        self.glume_cover = np.asarray(self.glume_cover, dtype=np.float64).reshape(n)
        self.lost = np.asarray(self.lost, dtype=bool).reshape(n)
        self.view_poses = np.asarray(self.view_poses, dtype=np.float64).reshape(-1, 4, 4)
        self.camera_matrix = np.asarray(self.camera_matrix, dtype=np.float64).reshape(3, 3)
        self.image_size = (int(self.image_size[0]), int(self.image_size[1]))
        if len(self.view_names) != len(self.view_poses):
            raise ValueError(f"PanicleGroundTruth: {len(self.view_names)} view names but {len(self.view_poses)} poses")
        for label in ("seed_pixels", "visible"):
            array = getattr(self, label)
            if array is not None and np.shape(array) != (len(self.view_names), n):
                raise ValueError(f"PanicleGroundTruth: {label} must be ({len(self.view_names)}, {n}), got {np.shape(array)}")

    @property
    def seed_count(self) -> int:
        """True number of seeds on the panicle."""
        return len(self.seed_centres)

    @property
    def seed_ids(self) -> np.ndarray:
        """Instance id of each seed in the masks: 1 ... N."""
        return np.arange(1, self.seed_count + 1)

    @property
    def counted_seeds(self) -> int:
        """The hand count: true seeds less the lost ones, plus husks counted as seeds."""
        return int(self.seed_count - self.lost.sum() + self.husks_counted)

    @property
    def seed_weight_g(self) -> float:
        """Mass of all seeds on the panicle, grams."""
        return float(self.seed_mass_g.sum())

    @property
    def visible_seeds(self) -> int:
        """Seeds visible in at least one view (0 before rendering)."""
        return 0 if self.visible is None else int(self.visible.any(axis=0).sum())

    @property
    def hidden_seeds(self) -> int:
        """Seeds visible in no view."""
        return self.seed_count - self.visible_seeds


@dataclass
class Scan:
    """All frames of one plant, plus its ground truth when known.

    Parameters
    ----------
    name : str
    frames : list of Frame
    ground_truth : VineGroundTruth or PanicleGroundTruth, optional
    metadata : dict
        Free-form facts about the scan (lighting, seed, source folder).
    kind : {"vine", "panicle"}
        What was scanned; written to and read from the index of a scan folder.
    """

    name: str
    frames: list[Frame]
    ground_truth: VineGroundTruth | PanicleGroundTruth | None = None
    metadata: dict = field(default_factory=dict)
    kind: str = "vine"

    def __post_init__(self) -> None:
        if self.kind not in SCAN_KINDS:
            raise ValueError(f"Scan {self.name!r}: kind must be one of {SCAN_KINDS}, got {self.kind!r}")

    def __len__(self) -> int:
        return len(self.frames)

    def frame(self, name: str) -> Frame:
        """The frame called ``name``."""
        for frame in self.frames:
            if frame.name == name:
                return frame
        raise KeyError(f"scan {self.name!r} has no frame {name!r}; frames are {[f.name for f in self.frames]}")
