"""Procedural sorghum panicles with exact seed truth (thesis Ch. 3.2).

One scene is one harvested panicle held upright, as in the lab set-up of Fig. 3.3(b): the
peduncle (the top of the stalk) with a printed label tag, the rachis (the head's central axis),
primary branches in whorls along it carrying secondary branches, and the seeds: ellipsoids on
short pedicels along the branches (the racemes), some held in their glumes. Open heads bear
grain on the outer parts of long branches; compact heads' short branches bear it almost from
the rachis, so the grain fills the head and the seeds deep inside are hidden from every view;
which seeds a view sees is decided by :mod:`phenoskel.synth.seed_visibility` after rendering.

Ten species presets (:data:`SPECIES`) span what breeders grow: compact to open heads, conical,
cylindrical and oval shapes, heads of 15-36 cm with 1,000-4,000 seeds, white, red, bronze and
brown grain, straw, red, purple or black glumes. Each seed's mass is its volume times a density
of 1.24-1.39 g/cm^3 (thousand-kernel weight about 20-35 g). The hand count of Sec. 3.2 is
modelled apart from the truth: a few seeds are lost before counting and a few husks are
counted as seeds.

World frame: z up along the panicle; origin on the axis at the base of the head (the lowest
whorl); the peduncle runs down from there. Metres throughout, masses in grams.

Examples
--------
>>> panicle = generate_panicle(PanicleConfig(species="dwarf_white", seed_count=120), seed=3)
>>> panicle.ground_truth.seed_count, panicle.ground_truth.species
(120, 'dwarf_white')
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial import cKDTree

from phenoskel.classes import BRANCH, FIELD, GLUME, LABEL, SEED, STEM
from phenoskel.datasets.scan import PanicleGroundTruth
from phenoskel.render.scene import Appearance, Mesh, Scene
from phenoskel.render.shapes import rectangle_mesh, tube_mesh

SHAPES = ("conical", "cylindrical", "oval")
BACKGROUNDS = ("lab", "field")
# Linear-RGB albedos of grain and glume colours (sorghum_facts.md).
SEED_COLOURS = {
    "white": (0.78, 0.73, 0.58),
    "red": (0.55, 0.20, 0.11),
    "bronze": (0.60, 0.40, 0.20),
    "brown": (0.38, 0.23, 0.13),
}
GLUME_COLOURS = {
    "straw": (0.70, 0.60, 0.38),
    "red": (0.50, 0.17, 0.11),
    "purple": (0.30, 0.12, 0.21),
    "black": (0.10, 0.08, 0.07),
}
DENSITY_RANGE = (1.24, 1.39)  # g/cm^3, true kernel density
Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class SpeciesPreset:
    """One species' panicle: head shape and size, seed count, size and colour.

    ``compactness`` runs from 0 (open head: long branches spread wide, drooping) to 1 (compact:
    branches held close to the rachis). ``seed_size_mm`` is the mean kernel length, width and
    thickness; ``glume_share`` the fraction of seeds still held in glumes, which cover
    ``glume_cover`` of the seed's length on average.
    """

    name: str
    description: str
    shape: str
    head_length: float  # m
    head_radius: float  # m, widest radius of the head
    compactness: float
    seed_count: int
    seed_size_mm: tuple[float, float, float]
    density: float  # g/cm^3, mean of the species
    seed_colour: str
    glume_colour: str
    glume_share: float
    glume_cover: float

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"SpeciesPreset {self.name!r}: shape must be one of {SHAPES}, got {self.shape!r}")
        if self.seed_colour not in SEED_COLOURS or self.glume_colour not in GLUME_COLOURS:
            raise ValueError(f"SpeciesPreset {self.name!r}: unknown seed or glume colour")
        if not DENSITY_RANGE[0] <= self.density <= DENSITY_RANGE[1]:
            raise ValueError(f"SpeciesPreset {self.name!r}: density must be in {DENSITY_RANGE} g/cm^3")

    @property
    def thousand_kernel_weight_g(self) -> float:
        """Mass of 1,000 mean seeds (ellipsoids of ``seed_size_mm`` at ``density``), grams."""
        length, width, thickness = self.seed_size_mm
        return float(np.pi / 6.0 * length * width * thickness * self.density)  # mg per seed = g per 1,000


_PRESETS = (
    SpeciesPreset("kafir_compact", "kafir grain type: compact cylindrical head, white grain", "cylindrical",
                  0.26, 0.025, 0.85, 2800, (4.2, 3.4, 2.6), 1.32, "white", "straw", 0.45, 0.35),
    SpeciesPreset("caudatum_red", "caudatum: semi-compact oval head, red grain in red glumes", "oval",
                  0.24, 0.030, 0.65, 2200, (4.4, 3.5, 2.7), 1.30, "red", "red", 0.6, 0.4),
    SpeciesPreset("durra_dense", "durra: very compact short oval head, large white grain", "oval",
                  0.18, 0.034, 1.0, 2800, (4.4, 3.6, 2.8), 1.36, "white", "straw", 0.75, 0.45),
    SpeciesPreset("guinea_open", "guinea: open conical head on long drooping branches, white grain", "conical",
                  0.32, 0.085, 0.12, 1300, (4.0, 3.2, 2.4), 1.27, "white", "straw", 0.7, 0.55),
    SpeciesPreset("bicolor_loose", "bicolor: loose conical head, brown grain in black glumes", "conical",
                  0.22, 0.070, 0.25, 1100, (4.1, 3.1, 2.5), 1.28, "brown", "black", 0.8, 0.6),
    SpeciesPreset("milo_bronze", "milo grain type: compact cylindrical head, bronze grain", "cylindrical",
                  0.25, 0.026, 0.9, 3000, (4.3, 3.5, 2.6), 1.33, "bronze", "straw", 0.35, 0.3),
    SpeciesPreset("grain_hybrid_red", "grain hybrid: long semi-compact cylindrical head, red grain", "cylindrical",
                  0.30, 0.029, 0.65, 3500, (4.3, 3.4, 2.6), 1.31, "red", "red", 0.4, 0.3),
    SpeciesPreset("sweet_brown", "sweet sorghum: semi-open oval head, brown grain in purple glumes", "oval",
                  0.20, 0.050, 0.4, 1500, (4.0, 3.2, 2.5), 1.29, "brown", "purple", 0.7, 0.5),
    SpeciesPreset("forage_tall", "forage type: tall semi-open cylindrical head, many red seeds", "cylindrical",
                  0.36, 0.052, 0.5, 4000, (4.0, 3.2, 2.5), 1.30, "red", "purple", 0.55, 0.4),
    SpeciesPreset("dwarf_white", "dwarf grain type: short compact conical head, large white grain", "conical",
                  0.15, 0.027, 0.8, 1000, (4.5, 3.6, 2.8), 1.35, "white", "straw", 0.3, 0.3),
)
SPECIES: dict[str, SpeciesPreset] = {p.name: p for p in _PRESETS}


@dataclass(frozen=True)
class PanicleConfig:
    """How a synthetic panicle is built. Lengths in metres, masses in grams.

    ``species`` picks a preset of :data:`SPECIES`; ``seed_count`` fixes the number of seeds
    (tests use a few hundred), otherwise it is drawn around the preset's. ``background``
    "field" adds neighbouring stalks and leaves behind the panicle (Sec. 3.7); the rig then
    lights it by day.
    """

    species: str = "kafir_compact"
    seed_count: int | None = None
    background: str = "lab"
    # Per-panicle spread of one species (log-normal sigmas).
    seed_count_spread: float = 0.12
    head_size_spread: float = 0.07  # head length and radius
    # Per-seed spread.
    seed_size_spread: float = 0.06  # overall kernel size
    seed_axis_spread: float = 0.04  # each axis on its own
    density_spread: float = 0.025  # g/cm^3, sigma around the species mean, clipped to DENSITY_RANGE
    # Architecture (sorghum_facts.md: whorls of primary branches, secondaries on the longer ones).
    whorl_spacing: float = 0.02
    branches_per_whorl: tuple[int, int] = (4, 7)
    secondary_spacing: float = 0.016  # along a primary branch
    pedicel_length: float = 0.0012
    rachis_radius: float = 0.0022
    branch_radius: float = 0.0008
    pedicel_radius: float = 0.00025
    seed_gap: float = 0.9  # closest seed centres, as a fraction of the sum of mean seed radii
    peduncle_length: float = 0.16
    peduncle_radius: float = 0.0045
    label: str | None = None  # digits printed on the stem tag; None: drawn from the seed
    glume_scale: float = 1.15  # glumes wrap the seed this much larger than the kernel
    sterile_spikelet_size: tuple[float, float, float] = (0.85, 0.35, 0.35)  # of the seed's semi-axes
    # Hand count (Sec. 3.2): fraction of seeds lost before counting, husks counted per seed.
    lost_rate: tuple[float, float] = (0.003, 0.02)
    husk_rate: tuple[float, float] = (0.002, 0.012)
    # Panicle weight: chaff and stem densities (dry), mass of one seed's glumes.
    chaff_density: float = 0.45  # g/cm^3
    glume_mass_mg: float = 1.2
    # Field background (Sec. 3.7).
    field_stalks: tuple[int, int] = (5, 9)
    field_height: float = 1.2  # the panicle's height above the ground

    def __post_init__(self) -> None:
        if self.species not in SPECIES:
            raise ValueError(f"unknown species {self.species!r}; choose one of {', '.join(SPECIES)}")
        if self.seed_count is not None and self.seed_count < 1:
            raise ValueError(f"PanicleConfig: seed_count must be at least 1, got {self.seed_count}")
        if self.background not in BACKGROUNDS:
            raise ValueError(f"background must be one of {', '.join(BACKGROUNDS)}, got {self.background!r}")
        if self.label is not None and not (self.label.isdigit() and 1 <= len(self.label) <= 3):
            raise ValueError(f"PanicleConfig: label must be 1-3 digits, got {self.label!r}")

    @property
    def preset(self) -> SpeciesPreset:
        return SPECIES[self.species]


@dataclass
class PanicleScene:
    """A generated panicle: the renderer's Scene and the exact seed truth.

    Attributes
    ----------
    scene : Scene
        Meshes of the seeds (one per seed, instance id = seed index + 1), glumes, branches,
        stem, label tag and, for the field background, the neighbouring plants.
    ground_truth : PanicleGroundTruth
        Seeds, masses, counts (no views yet: the rig adds them).
    head_length, head_radius : float
        Extent of this head, metres (z from 0 to ``head_length``).
    label : str
        Digits printed on the tag.
    label_centre : (3,) array
        Centre of the label tag.
    """

    scene: Scene
    ground_truth: PanicleGroundTruth
    head_length: float
    head_radius: float
    label: str
    label_centre: np.ndarray
    config: PanicleConfig = field(default_factory=PanicleConfig)

    @property
    def seed(self) -> int:
        return int(self.ground_truth.metadata["seed"])

    @property
    def background(self) -> str:
        return self.config.background


def generate_panicle(config: PanicleConfig | None = None, *, seed: int) -> PanicleScene:
    """Grow one panicle scene; the same ``seed`` and ``config`` always give the same scene.

    Parameters
    ----------
    config : PanicleConfig, optional
    seed : int
        Non-negative seed.

    Returns
    -------
    PanicleScene
    """
    config = config or PanicleConfig()
    if int(seed) < 0:
        raise ValueError(f"generate_panicle: seed must be non-negative, got {seed}")
    preset = config.preset
    streams = np.random.SeedSequence(int(seed)).spawn(4)
    rng = np.random.default_rng(streams[0])
    length, radius = preset.head_length, preset.head_radius
    length *= float(np.exp(rng.normal(0.0, config.head_size_spread)))
    radius *= float(np.exp(rng.normal(0.0, config.head_size_spread)))
    if config.seed_count is not None:
        n_seeds = int(config.seed_count)
    else:
        drawn = preset.seed_count * np.exp(rng.normal(0.0, config.seed_count_spread))
        n_seeds = int(np.clip(round(drawn), 1000, 4000))

    rachis = _rachis(config, rng, length, preset.compactness)
    branches = _branches(config, rng, rachis, length, radius, preset)
    seeds = _place_seeds(config, rng, branches, n_seeds, preset)

    count_rng = np.random.default_rng(streams[1])
    lost = np.zeros(n_seeds, bool)
    lost_rate = count_rng.uniform(*config.lost_rate)
    lost[count_rng.choice(n_seeds, size=int(count_rng.binomial(n_seeds, lost_rate)), replace=False)] = True
    husks = int(count_rng.poisson(count_rng.uniform(*config.husk_rate) * n_seeds))

    look_rng = np.random.default_rng(streams[2])
    label = config.label or str(int(look_rng.integers(0, 10)))
    meshes, chaff_volume, label_centre = _build_meshes(config, look_rng, preset, rachis, branches, seeds, length, label)
    if config.background == "field":
        meshes += _field_meshes(config, np.random.default_rng(streams[3]), length)

    seed_mass = seeds.volume_cm3 * seeds.density
    glume_mass = config.glume_mass_mg * 1e-3 * float((seeds.glume_cover > 0).sum())
    panicle_weight = float(seed_mass.sum() + glume_mass + chaff_volume * config.chaff_density)
    metadata = {
        "seed": int(seed),
        "species": preset.name,
        "head_length_m": length,
        "head_radius_m": radius,
        "shape": preset.shape,
        "compactness": preset.compactness,
        "label": label,
        "lost_seeds": int(lost.sum()),
        "husks_counted": husks,
        "thousand_kernel_weight_g": float(seed_mass.mean() * 1000.0),
        "background": config.background,
        "config": asdict(config),
        "preset": asdict(preset),
    }
    truth = PanicleGroundTruth(
        species=preset.name,
        seed_centres=seeds.centres,
        seed_rotations=seeds.rotations,
        seed_semi_axes=seeds.semi_axes,
        seed_mass_g=seed_mass,
        glume_cover=seeds.glume_cover,
        lost=lost,
        husks_counted=husks,
        panicle_weight_g=panicle_weight,
        metadata=metadata,
    )
    ground = -config.field_height if config.background == "field" else None
    scene = Scene(meshes, ground_height=ground,
                  ground_appearance=Appearance(albedo=(0.28, 0.22, 0.15), texture="bark", texture_scale=0.04,
                                               texture_strength=0.5))
    return PanicleScene(scene, truth, length, radius, label, label_centre, config)


def seed_template() -> tuple[np.ndarray, np.ndarray]:
    """The unit seed mesh: an icosahedron subdivided once (42 vertices, 80 triangles).

    Its vertices lie slightly outside the unit sphere, scaled so the polyhedron's surface area
    is the sphere's: by Cauchy's formula its mean projected area is then exactly the sphere's,
    so the rendered seed's area matches the ellipsoid's on average (what
    :func:`phenoskel.synth.seed_visibility.projected_seed_areas` computes).
    """
    t = (1.0 + 5**0.5) / 2.0
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
         (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
             (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11),
             (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    vertices = [np.array(p, float) / np.linalg.norm(p) for p in v]
    midpoint: dict[tuple[int, int], int] = {}

    def middle(a: int, b: int) -> int:
        key = (min(a, b), max(a, b))
        if key not in midpoint:
            m = vertices[a] + vertices[b]
            vertices.append(m / np.linalg.norm(m))
            midpoint[key] = len(vertices) - 1
        return midpoint[key]

    triangles = []
    for a, b, c in faces:
        ab, bc, ca = middle(a, b), middle(b, c), middle(c, a)
        triangles += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
    vertices, triangles = np.array(vertices), np.array(triangles)
    tri = vertices[triangles]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    return vertices * np.sqrt(4.0 * np.pi / area), triangles


# --- architecture -------------------------------------------------------------------------


@dataclass
class _Rachis:
    z: np.ndarray  # (P,) heights
    points: np.ndarray  # (P, 3)

    def at(self, z: float) -> np.ndarray:
        return np.array([np.interp(z, self.z, self.points[:, k]) for k in range(3)])


@dataclass
class _Branch:
    points: np.ndarray  # (P, 3) polyline, base first
    radius: float
    seed_from: float  # arc fraction where its raceme (its seeds) begins
    primary: int  # index of the primary branch it belongs to


@dataclass
class _Seeds:
    centres: np.ndarray
    rotations: np.ndarray
    semi_axes: np.ndarray
    attach: np.ndarray  # (N, 3) pedicel foot on the branch
    density: np.ndarray
    glume_cover: np.ndarray
    height: np.ndarray  # (N,) relative height in the head, 0 base .. 1 tip

    @property
    def volume_cm3(self) -> np.ndarray:
        return 4.0 / 3.0 * np.pi * np.prod(self.semi_axes, axis=1) * 1e6

    @property
    def bases(self) -> np.ndarray:
        return self.centres - self.rotations[:, :, 0] * self.semi_axes[:, :1]


def _envelope(shape: str, s: np.ndarray | float) -> np.ndarray:
    """Radius of the head at relative height ``s`` (0 base, 1 tip), as a fraction of its widest."""
    s = np.clip(np.asarray(s, float), 0.0, 1.0)
    if shape == "conical":
        return np.clip((1.0 - s) ** 0.85 * np.minimum(1.0, (s + 0.08) / 0.2) ** 0.5, 0.05, 1.0)
    if shape == "cylindrical":
        return np.clip((1.0 - np.abs(2.0 * s - 1.0) ** 5) ** 0.25, 0.12, 1.0)
    u = np.where(s < 0.42, (0.42 - s) / 0.42, (s - 0.42) / 0.58)  # oval, widest below the middle
    return np.clip(np.sqrt(np.maximum(1.0 - u**2, 0.0)), 0.12, 1.0)


def _rachis(config: PanicleConfig, rng: np.random.Generator, length: float, compactness: float) -> _Rachis:
    z = np.linspace(-0.01, length, 24)
    sway = gaussian_filter1d(rng.normal(0.0, 0.004 + 0.006 * (1 - compactness), (24, 2)), 4.0, axis=0)
    sway -= sway[1]  # the head sits straight on the peduncle
    return _Rachis(z, np.column_stack([sway, z]))


def _branches(config, rng, rachis: _Rachis, length: float, radius: float, preset: SpeciesPreset) -> list[_Branch]:
    """Primary branches in whorls up the rachis, each with secondary branches."""
    loose = 1.0 - preset.compactness
    n_whorls = max(3, int(round(length / config.whorl_spacing)))
    heights = np.linspace(0.0, 0.94 * length, n_whorls) + rng.uniform(-0.2, 0.2, n_whorls) * config.whorl_spacing
    heights = np.clip(heights, 0.0, 0.96 * length)
    branches: list[_Branch] = []
    offset = rng.uniform(0, 2 * np.pi)
    n_primary = 0
    # The head's radius is that of its grain: the branch tips stay a pedicel and most of a
    # kernel inside it.
    grain = config.pedicel_length + 0.7e-3 * preset.seed_size_mm[0]
    for k, z0 in enumerate(heights):
        count = int(rng.integers(config.branches_per_whorl[0], config.branches_per_whorl[1] + 1))
        offset += 2.39996  # golden angle: whorls interleave
        for j in range(count):
            azimuth = offset + 2 * np.pi * j / count + rng.normal(0.0, 0.15)
            # Compact heads hold their branches close to the rachis, open ones spread them.
            angle = np.radians(22 + 36 * loose + rng.normal(0.0, 6.0))
            # The tip stays inside the head's outline: reach where the tip ends up, not at the base.
            spread = rng.uniform(0.8, 1.05)
            branch_length = radius / np.sin(angle)
            for _ in range(3):
                z_tip = min(z0 + branch_length * np.cos(angle), length)
                reach = radius * float(_envelope(preset.shape, z_tip / length)) * spread - grain
                branch_length = min(max(reach - config.rachis_radius, 0.004) / np.sin(angle),
                                    max(length - z0, 0.004) / np.cos(angle))
            base = rachis.at(z0)
            out = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
            droop = loose * rng.uniform(0.3, 0.8)  # open heads' branches bend down under the grain
            primary = _curve(base, out, angle, droop, branch_length, 6)
            # Open heads carry their grain on the outer parts of long bare branches; compact
            # heads' short branches bear it almost from the rachis, so grain fills the head and
            # the inner seeds lie under the outer ones.
            branches.append(_Branch(primary, config.branch_radius * 1.2, 0.05 + 0.3 * loose, n_primary))
            _secondaries(config, rng, primary, branch_length, n_primary, loose, branches)
            n_primary += 1
    return branches


def _curve(base, out, angle, droop, length, n) -> np.ndarray:
    """A branch leaving ``base`` at ``angle`` from the vertical towards ``out``, bending down by ``droop`` rad."""
    t = np.linspace(0.0, 1.0, n)
    tilt = angle + droop * t
    steps = np.cos(tilt)[:, None] * Z + np.sin(tilt)[:, None] * out
    points = np.cumsum(steps, axis=0) * (length / max(n - 1, 1))
    return base + points - points[0]


def _secondaries(config, rng, primary: np.ndarray, primary_length: float, owner: int, loose: float, out: list) -> None:
    n = max(1, int(round(primary_length / config.secondary_spacing)))
    # Compact heads have short secondaries close to the rachis as well.
    for f in np.sort(rng.uniform(0.05 + 0.15 * loose, 0.9, n)):
        k = f * (len(primary) - 1)
        i = min(int(k), len(primary) - 2)
        point = primary[i] + (k - i) * (primary[i + 1] - primary[i])
        along = _unit(primary[i + 1] - primary[i])
        side = _unit(np.cross(along, rng.normal(size=3)))
        turn = np.radians(rng.uniform(25, 50))
        direction = _unit(np.cos(turn) * along + np.sin(turn) * side)
        length = primary_length * (1.0 - f) * rng.uniform(0.3, 0.6) * (0.8 + 0.4 * loose) + 0.004
        t = np.linspace(0.0, 1.0, 4)[:, None]
        sag = -0.25 * loose * length * t**2 * Z
        out.append(_Branch(point + t * length * direction + sag, config.branch_radius, 0.15, owner))


def _place_seeds(config, rng, branches: list[_Branch], n: int, preset: SpeciesPreset) -> _Seeds:
    """``n`` seeds spread evenly along the racemes (the outer parts of all branches), each on a
    pedicel pointing away from its branch, then pushed apart where they would overlap."""
    segments = []  # (start, end, branch radius) of every raceme segment
    for b in branches:
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(b.points, axis=0), axis=1))])
        keep = arc[1:] > b.seed_from * arc[-1]
        starts = b.points[:-1][keep]
        ends = b.points[1:][keep]
        lo = np.maximum(arc[:-1][keep], b.seed_from * arc[-1])
        frac0 = (lo - arc[:-1][keep]) / np.maximum(arc[1:][keep] - arc[:-1][keep], 1e-12)
        starts = starts + frac0[:, None] * (ends - starts)
        segments += [(s, e, b.radius) for s, e in zip(starts, ends)]
    start = np.array([s for s, _, _ in segments])
    end = np.array([e for _, e, _ in segments])
    seg_radius = np.array([r for _, _, r in segments])
    seg_length = np.linalg.norm(end - start, axis=1)
    # Stratified positions along the concatenated racemes: even spacing, jittered.
    total = seg_length.sum()
    at = (np.arange(n) + rng.uniform(0.0, 1.0, n)) * total / n
    cum = np.concatenate([[0.0], np.cumsum(seg_length)])
    seg = np.clip(np.searchsorted(cum, at, side="right") - 1, 0, len(seg_length) - 1)
    u = (at - cum[seg]) / np.maximum(seg_length[seg], 1e-12)
    tangent = (end - start)[seg] / np.maximum(seg_length[seg], 1e-12)[:, None]
    attach = start[seg] + u[:, None] * (end - start)[seg]
    # Spikelets spiral round the raceme.
    helper = np.where(np.abs(tangent[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    n1 = _units(np.cross(tangent, helper))
    n2 = np.cross(tangent, n1)
    psi = 2.39996 * np.arange(n) + rng.normal(0.0, 0.4, n)
    radial = np.cos(psi)[:, None] * n1 + np.sin(psi)[:, None] * n2
    # Kernel size: one size factor per seed, a little more per axis.
    size = np.array(preset.seed_size_mm) * 1e-3 / 2.0
    scale = np.exp(rng.normal(0.0, config.seed_size_spread, (n, 1)) + rng.normal(0.0, config.seed_axis_spread, (n, 3)))
    semi = size * scale
    beta = np.radians(rng.uniform(35.0, 75.0, n))  # the seed points out and towards the branch tip
    e1 = _units(np.cos(beta)[:, None] * tangent + np.sin(beta)[:, None] * radial)
    e2 = _units(np.cross(tangent, radial))
    e2 = _units(e2 - np.sum(e2 * e1, axis=1, keepdims=True) * e1)
    twist = rng.normal(0.0, 0.5, n)[:, None]
    e3 = np.cross(e1, e2)
    e2, e3 = np.cos(twist) * e2 + np.sin(twist) * e3, np.cos(twist) * e3 - np.sin(twist) * e2
    rotations = np.stack([e1, e2, e3], axis=2)
    attach = attach + radial * seg_radius[seg, None]
    centres = attach + radial * config.pedicel_length + e1 * semi[:, :1]
    centres = _push_apart(centres, semi.mean(axis=1) * config.seed_gap, rng)
    density = np.clip(rng.normal(preset.density, config.density_spread, n), *DENSITY_RANGE)
    has_glumes = rng.random(n) < preset.glume_share
    cover = np.clip(preset.glume_cover * rng.uniform(0.6, 1.4, n), 0.15, 0.85) * has_glumes
    head_top = max(float(np.max([b.points[:, 2].max() for b in branches])), 1e-6)
    return _Seeds(centres, rotations, semi, attach, density, cover, np.clip(centres[:, 2] / head_top, 0, 1))


def _push_apart(centres: np.ndarray, radii: np.ndarray, rng, iterations: int = 16, max_shift: float = 0.0035) -> np.ndarray:
    """Move seeds that sit closer than the sum of their ``radii`` apart (half the overlap each
    per pass), at most ``max_shift`` from where they grew, so they stay on their pedicels."""
    origin = centres.copy()
    reach = 2.0 * float(radii.max())
    for _ in range(iterations):
        pairs = cKDTree(centres).query_pairs(reach, output_type="ndarray")
        if len(pairs) == 0:
            break
        d = centres[pairs[:, 1]] - centres[pairs[:, 0]]
        dist = np.linalg.norm(d, axis=1)
        need = radii[pairs].sum(axis=1) - dist
        hit = need > 0
        if not hit.any():
            break
        pairs, d, dist, need = pairs[hit], d[hit], dist[hit], need[hit]
        direction = np.where(dist[:, None] > 1e-9, d / np.maximum(dist, 1e-9)[:, None], rng.normal(size=d.shape))
        move = direction * (0.5 * need)[:, None]
        shift = np.zeros_like(centres)
        np.add.at(shift, pairs[:, 1], move)
        np.add.at(shift, pairs[:, 0], -move)
        centres = centres + shift
        offset = centres - origin
        norm = np.linalg.norm(offset, axis=1, keepdims=True)
        centres = origin + offset * np.minimum(1.0, max_shift / np.maximum(norm, 1e-12))
    return centres


# --- meshes -------------------------------------------------------------------------------


def _build_meshes(config, rng, preset, rachis, branches, seeds: _Seeds, length, label):
    meshes: list[Mesh] = []
    template, template_tris = seed_template()
    colour = np.array(SEED_COLOURS[preset.seed_colour])
    # Grain matures from the top of the head down: upper seeds a little darker (sorghum_facts.md).
    tint = rng.uniform(0.9, 1.1, len(seeds.centres)) * (1.04 - 0.1 * seeds.height)
    vertices = seeds.centres[:, None, :] + np.einsum("nij,nvj->nvi", seeds.rotations, template[None] * seeds.semi_axes[:, None, :])
    for i in range(len(seeds.centres)):
        look = Appearance(albedo=tuple(np.clip(colour * tint[i], 0, 1)), texture="seed_coat", texture_scale=0.0012,
                          texture_strength=0.18)
        meshes.append(Mesh(vertices[i], template_tris, SEED, i + 1, look))
    glume_vertices, glume_triangles, sterile_volume = _glume_mesh(config, seeds)
    glume_look = Appearance(albedo=GLUME_COLOURS[preset.glume_colour], texture="bark", texture_scale=0.0015,
                            texture_strength=0.3)
    meshes.append(Mesh(glume_vertices, glume_triangles, GLUME, 0, glume_look))
    chaff = Appearance(albedo=(0.52, 0.48, 0.30), texture="bark", texture_scale=0.003, texture_strength=0.25)
    tubes = [tube_mesh(rachis.points, np.linspace(config.rachis_radius, 0.5 * config.rachis_radius, len(rachis.points)),
                       class_id=BRANCH, sides=6)]
    chaff_volume = _tube_volume(rachis.points, config.rachis_radius * 0.75) + sterile_volume * 0.5  # husks are light
    for b in branches:
        tubes.append(tube_mesh(b.points, np.linspace(b.radius, 0.6 * b.radius, len(b.points)), class_id=BRANCH, sides=4))
        chaff_volume += _tube_volume(b.points, 0.8 * b.radius)
    pedicels = _pedicel_mesh(seeds.attach, seeds.bases, config.pedicel_radius)
    chaff_volume += float(np.sum(np.pi * config.pedicel_radius**2 * np.linalg.norm(seeds.bases - seeds.attach, axis=1))) * 1e6
    meshes.append(_merge(tubes + [pedicels], BRANCH, chaff))
    stem, stem_radius = _peduncle(config, rng, rachis)
    chaff_volume += _tube_volume(stem, stem_radius) * 0.6  # the pith is light
    meshes.append(tube_mesh(stem, stem_radius, class_id=STEM,
                            appearance=Appearance(albedo=(0.42, 0.46, 0.26), texture="bark", texture_scale=0.004,
                                                  texture_strength=0.2), sides=10))
    tag, centre = _label_meshes(config, rng, stem, stem_radius, label)
    meshes += tag
    return meshes, chaff_volume, centre


def _glume_mesh(config, seeds: _Seeds) -> tuple[np.ndarray, np.ndarray, float]:
    """Husks round the seeds: a cup per glumed seed (the part of a slightly larger ellipsoid
    round the seed that covers ``glume_cover`` of its length from the pedicel end: the two
    glumes together), and beside every seed its stalked sterile spikelet, a narrow closed
    husk (sorghum_facts.md: spikelets come in pairs). Returns vertices, triangles and the
    sterile spikelets' volume in cm^3."""
    which = np.flatnonzero(seeds.glume_cover > 0)
    cup = _ellipsoid_part(seeds.centres[which], seeds.rotations[which],
                          seeds.semi_axes[which] * config.glume_scale, seeds.glume_cover[which], spokes=8, rings=2)
    # The sterile spikelet: as long as the seed, a third as wide, beside it along its width
    # axis and leaning away from it.
    semi = seeds.semi_axes * np.array(config.sterile_spikelet_size)
    lean = np.radians(15.0)
    e1, e2, e3 = (seeds.rotations[:, :, k] for k in range(3))
    f1 = np.cos(lean) * e1 + np.sin(lean) * e2
    f2 = np.cos(lean) * e2 - np.sin(lean) * e1
    rotations = np.stack([f1, f2, e3], axis=2)
    centres = seeds.centres + e2 * (seeds.semi_axes[:, 1:2] + semi[:, 1:2] + 0.0002) - e1 * (0.25 * seeds.semi_axes[:, :1])
    sterile = _ellipsoid_part(centres, rotations, semi, np.ones(len(centres)), spokes=6, rings=3)
    volume = float(4.0 / 3.0 * np.pi * np.prod(semi, axis=1).sum() * 1e6)
    return np.concatenate([cup[0], sterile[0]]), np.concatenate([cup[1], sterile[1] + len(cup[0])]), volume


def _ellipsoid_part(centres, rotations, semi_axes, cover, *, spokes: int, rings: int) -> tuple[np.ndarray, np.ndarray]:
    """Meshes of the part of each ellipsoid from its -x pole to ``cover`` of its length (1: all
    of it), ``rings`` rings of ``spokes`` vertices after the pole, merged."""
    n = len(centres)
    omega = 2 * np.pi * np.arange(spokes) / spokes
    k = np.arange(1, rings + 1) / rings
    x = -1.0 + 2.0 * np.asarray(cover)[:, None] * k[None, :]  # (n, rings), along the length
    rho = np.sqrt(np.maximum(1.0 - x**2, 0.0))
    ring = np.stack([np.repeat(x[:, :, None], spokes, 2), rho[:, :, None] * np.cos(omega), rho[:, :, None] * np.sin(omega)], -1)
    local = np.concatenate([np.tile([[-1.0, 0.0, 0.0]], (n, 1, 1)), ring.reshape(n, -1, 3)], axis=1)
    verts = centres[:, None, :] + np.einsum("nij,nvj->nvi", rotations, local * semi_axes[:, None, :])
    tris = [[0, 1 + j, 1 + (j + 1) % spokes] for j in range(spokes)]
    for r in range(rings - 1):
        for j in range(spokes):
            a, b = 1 + r * spokes + j, 1 + r * spokes + (j + 1) % spokes
            tris += [[a, a + spokes, b + spokes], [a, b + spokes, b]]
    tris = np.array(tris)
    per = verts.shape[1]
    all_tris = (tris[None] + per * np.arange(n)[:, None, None]).reshape(-1, 3)
    return verts.reshape(-1, 3), all_tris


def _pedicel_mesh(foot: np.ndarray, top: np.ndarray, radius: float) -> Mesh:
    """Triangular prisms from each pedicel's foot on the branch to its seed's base."""
    axis = top - foot
    length = np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-9)
    t = axis / length
    helper = np.where(np.abs(t[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    n1 = _units(np.cross(t, helper))
    n2 = np.cross(t, n1)
    angles = 2 * np.pi * np.arange(3) / 3
    ring = radius * (np.cos(angles)[None, :, None] * n1[:, None] + np.sin(angles)[None, :, None] * n2[:, None])
    verts = np.concatenate([foot[:, None] + ring, top[:, None] + ring], axis=1)  # (N, 6, 3)
    tris = []
    for j in range(3):
        a, b = j, (j + 1) % 3
        tris += [[a, b, a + 3], [b, b + 3, a + 3]]
    tris = np.array(tris)
    all_tris = (tris[None] + 6 * np.arange(len(foot))[:, None, None]).reshape(-1, 3)
    return Mesh(verts.reshape(-1, 3), all_tris, BRANCH)


def _peduncle(config, rng, rachis: _Rachis) -> tuple[np.ndarray, np.ndarray]:
    z = np.linspace(-config.peduncle_length, 0.012, 14)
    bend = gaussian_filter1d(rng.normal(0.0, 0.003, (14, 2)), 3.0, axis=0)
    bend -= bend[-1]
    line = np.column_stack([bend + rachis.points[0, :2], z])
    radius = config.peduncle_radius * np.linspace(1.1, 0.85, 14)
    return line, radius


# Seven-segment glyphs: segments a (top), b (top right), c (bottom right), d (bottom),
# e (bottom left), f (top left), g (middle).
_SEGMENTS = {"0": "abcdef", "1": "bc", "2": "abged", "3": "abgcd", "4": "fgbc", "5": "afgcd", "6": "afgedc",
             "7": "abc", "8": "abcdefg", "9": "abcdfg"}


def _label_meshes(config, rng, stem: np.ndarray, stem_radius: np.ndarray, text: str) -> tuple[list[Mesh], np.ndarray]:
    """A white paper tag on the stem, 3 cm below the head, with the digits printed on it."""
    z = -0.035
    k = int(np.argmin(np.abs(stem[:, 2] - z)))
    azimuth = rng.uniform(0, 2 * np.pi)
    out = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
    across = np.cross(Z, out)
    centre = stem[k] + out * (stem_radius[k] + 0.0008)
    width, height = 0.01 + 0.008 * len(text), 0.02
    paper = Appearance(albedo=(0.85, 0.85, 0.82), texture="plain")
    ink = Appearance(albedo=(0.04, 0.04, 0.05), texture="plain")
    meshes = [rectangle_mesh(centre, across * width, Z * height, class_id=LABEL, appearance=paper)]
    cell_w, cell_h, stroke = 0.0055, 0.012, 0.0013
    front = centre + out * 0.0003
    corners = {"a": (0, 1, 1), "g": (0, 0, 1), "d": (0, -1, 1), "f": (-1, 0.5, 0), "b": (1, 0.5, 0),
               "e": (-1, -0.5, 0), "c": (1, -0.5, 0)}
    for i, digit in enumerate(text):
        x0 = (i - (len(text) - 1) / 2) * (cell_w + 0.0025)
        for seg in _SEGMENTS[digit]:
            sx, sy, horizontal = corners[seg]
            middle = front + across * (x0 + sx * cell_w / 2) + Z * (sy * cell_h / 2)
            u = across * (cell_w if horizontal else stroke)
            v = Z * (stroke if horizontal else cell_h / 2)
            meshes.append(rectangle_mesh(middle, u, v, class_id=LABEL, appearance=ink))
    return meshes, centre


def _field_meshes(config, rng, length: float) -> list[Mesh]:
    """Neighbouring stalks with strap leaves round the panicle, beyond the camera ring (Sec. 3.7)."""
    meshes = []
    green = Appearance(albedo=(0.30, 0.42, 0.16), texture="leaf", texture_scale=0.02, texture_strength=0.35)
    stalk_look = Appearance(albedo=(0.40, 0.45, 0.22), texture="bark", texture_scale=0.01, texture_strength=0.25)
    head_look = Appearance(albedo=(0.50, 0.33, 0.18), texture="seed_coat", texture_scale=0.004, texture_strength=0.4)
    ground = -config.field_height
    n = int(rng.integers(config.field_stalks[0], config.field_stalks[1] + 1))
    for k in range(n):
        azimuth = 2 * np.pi * (k + rng.uniform(0.2, 0.8)) / n
        distance = rng.uniform(0.6, 1.2)
        out = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
        foot = out * distance + np.array([0.0, 0.0, ground])
        top_z = rng.uniform(0.0, 0.5) + length
        lean = rng.normal(0.0, 0.05, 2)
        z = np.linspace(ground, top_z, 12)
        frac = ((z - ground) / (top_z - ground))[:, None]
        line = foot + frac * np.array([lean[0], lean[1], top_z - ground])
        meshes.append(tube_mesh(line, np.linspace(0.013, 0.007, 12), class_id=FIELD, appearance=stalk_look, sides=8))
        # A neighbour's head: a dark blob of grain on its stalk top.
        meshes.append(tube_mesh(np.array([line[-1], line[-1] + [0, 0, rng.uniform(0.15, 0.3)]]), 0.035,
                                class_id=FIELD, appearance=head_look, sides=10))
        for _ in range(int(rng.integers(3, 6))):
            start = line[int(rng.integers(2, 10))]
            side = azimuth + rng.uniform(-1.2, 1.2)  # leaves point away from the ring
            meshes.append(_leaf(start, side, rng, green))
    return meshes


def _leaf(start: np.ndarray, azimuth: float, rng, look: Appearance) -> Mesh:
    """A strap leaf: a ribbon rising from the stalk, arching over and hanging."""
    n = 12
    length = rng.uniform(0.4, 0.7)
    out = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
    t = np.linspace(0.0, 1.0, n)[:, None]
    elevation = np.radians(rng.uniform(30, 60)) - 2.2 * t  # arches over, the tip hangs
    step = length / (n - 1)
    points = start + np.cumsum(step * (np.cos(elevation) * out + np.sin(elevation) * Z), axis=0)
    width = 0.035 * np.sin(np.pi * np.clip(t[:, 0] * 0.9 + 0.08, 0, 1))
    across = np.cross(Z, out)
    vertices = np.concatenate([points - across * width[:, None], points + across * width[:, None]])
    tris = [[i, i + 1, n + i] for i in range(n - 1)] + [[i + 1, n + i + 1, n + i] for i in range(n - 1)]
    return Mesh(vertices, np.array(tris), FIELD, 0, look)


def _merge(meshes: list[Mesh], class_id: int, look: Appearance) -> Mesh:
    offsets = np.concatenate([[0], np.cumsum([len(m.vertices) for m in meshes])])
    vertices = np.concatenate([m.vertices for m in meshes])
    triangles = np.concatenate([m.triangles + o for m, o in zip(meshes, offsets)])
    return Mesh(vertices, triangles, class_id, 0, look)


def _tube_volume(points: np.ndarray, radius) -> float:
    """Volume of a tube round a polyline, cm^3."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    r = np.broadcast_to(np.asarray(radius, float), (len(points),))
    r_mid = 0.5 * (r[:-1] + r[1:])
    return float(np.sum(np.pi * r_mid**2 * seg)) * 1e6


def _unit(v: np.ndarray) -> np.ndarray:
    return v / (np.linalg.norm(v) + 1e-12)


def _units(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
