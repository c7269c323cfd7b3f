"""Procedural dormant Concord grapevines in a vineyard row, with exact ground truth.

One scene is one scanned vine (Sec. 4.2): an own-rooted vine single-wire trained to a
bilateral cordon at six feet, 8 ft from its neighbours in rows 8.5 ft apart, with a metal
post (stake) beside the trunk. One-year canes grow from spurs along the cordon with the
sprawling habit of Fig. 5.1(c): up, over and down under their own weight, draping over and
crossing each other closely (the loops of Sec. 5.3.2), some with laterals. Canes of the two
neighbouring vines grow into the scene (Sec. 5.5.2); a few dried leaves hang on; some scenes
carry a black-and-white fiducial sign on the post (Sec. 4.1).

World frame: origin at the foot of the scanned vine's trunk, x along the row (the robot's
direction of travel), y across the row pointing away from the robot, z up; ground at z = 0.
Metres throughout.

Examples
--------
>>> vine = generate_vine(seed=3)
>>> centrelines, radii = vine_centrelines(vine)
>>> len(centrelines) == len(vine.ground_truth.canes)
True
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial import cKDTree

from phenoskel.classes import CANE, CORDON, LEAF, POST, SIGN
from phenoskel.datasets.scan import Branch, VineGroundTruth
from phenoskel.render.scene import Appearance, Mesh, Scene
from phenoskel.render.shapes import rectangle_mesh, tube_mesh

FOOT = 0.3048

# Instance ids: cane i is CANE_ID0 + i; other parts get their own ranges (16-bit instance PNG).
CANE_ID0, CORDON_ID0, POST_ID, LEAF_ID0, SIGN_ID = 1, 20000, 30000, 40000, 50000

UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class VineConfig:
    """How synthetic vines grow. Pairs ``(a, b)`` are the values at vigour 0 and vigour 1.

    Lengths in metres, radii in metres, angles in radians.
    """

    vigour: float | None = None  # in [0, 1]; None draws it per seed from Beta(2, 2)
    # Row geometry, Sec. 4.2.
    vine_spacing: float = 8 * FOOT  # 8 ft between vines along the row
    row_spacing: float = 8.5 * FOOT  # 8.5 ft between rows
    cordon_height: float = 6 * FOOT  # single wire, six-foot bilateral cordon
    cordon_arm_length: float = 1.1  # each arm reaches almost half-way to the neighbour
    cordon_radius: tuple[float, float] = (0.022, 0.013)  # at the trunk head, at the arm tip
    trunk_radius: float = 0.035
    post_radius: float = 0.012  # metal stake
    post_height: float = 2.0
    post_offset: tuple[float, float] = (0.12, 0.03)  # (x, y) of the post from the trunk
    # Canes (vigour drives count and length).
    spur_spacing: float = 0.15  # spurs along each cordon arm
    cane_count: tuple[int, int] = (24, 72)  # one-year canes of the scanned vine
    # Vines of one vigour still differ: the buds left at last winter's pruning set the cane
    # count, and crop load, age and soil the cane girth. Sigmas of per-vine log-normal factors.
    cane_count_spread: float = 0.25
    cane_radius_spread: float = 0.12
    cane_length: tuple[float, float] = (0.55, 1.5)  # median cane length
    cane_length_spread: float = 0.35  # sigma of the log-normal length spread
    cane_base_radius: tuple[float, float] = (0.0028, 0.0042)  # "a few mm"
    cane_tip_radius_fraction: float = 0.4  # linear taper from base to tip
    cane_step: float = 0.02  # centreline sample spacing (also the mesh ring spacing)
    cane_droop: float = 2.0  # gravity bend rate, rad per metre of cane
    cane_wiggle: float = 1.0  # random bending, rad per sqrt(metre)
    cane_min_height: float = 0.35  # a hanging cane stops above the ground
    lateral_probability: tuple[float, float] = (0.15, 0.45)  # chance a cane has a lateral
    lateral_length_fraction: tuple[float, float] = (0.15, 0.45)  # of the parent's length
    drape_probability: float = 0.4  # chance a cane is laid onto a cane it passes near
    drape_reach: float = 0.08  # how far a cane may be pulled onto another, metres
    contact_gap: float = 0.0005  # clearance between touching canes
    # Neighbours and clutter.
    neighbours: bool = True
    neighbour_crop_x: float = 2.2  # neighbour canes wholly beyond |x| > this are not modelled
    leaf_count: tuple[int, int] = (2, 8)  # dried leaves still hanging
    leaf_size: float = 0.06  # half-width of a shrivelled dried leaf
    sign_probability: float = 0.3
    sign_size: tuple[float, float] = (0.3, 0.3)  # width, height
    sign_height: float = 1.2  # centre height of the sign on the post
    sign_margin: float = 0.03  # white board around the printed checker
    # Pruning weight (Sec. 5.5): mass of this vine's one-year canes.
    wood_density: float = 900.0  # kg/m^3, fresh dormant cane wood (green, about half water)
    weight_noise_relative: float = 0.03  # pruners' bundle and scale error, relative
    weight_noise_absolute: float = 0.02  # kg, debris and tare error
    # Meshing (render speed).
    cane_sides: int = 6
    cordon_sides: int = 10
    ground: bool = True

    def __post_init__(self) -> None:
        if self.vigour is not None and not 0.0 <= self.vigour <= 1.0:
            raise ValueError(f"VineConfig: vigour must be in [0, 1] or None, got {self.vigour}")
        if self.cane_step <= 0 or self.cane_sides < 3 or self.cordon_sides < 3:
            raise ValueError("VineConfig: cane_step must be > 0 and tube sides >= 3")


@dataclass
class VineScene:
    """A generated vine: the renderer's Scene and the exact ground truth.

    Attributes
    ----------
    scene : Scene
        Meshes of canes, cordon, trunk, post, leaves and sign (class and instance ids set).
    ground_truth : VineGroundTruth
        Canes and cordon as centrelines with radii, parents and source vines; pruning weight.
    post : (2, 3) array
        Bottom and top of the post's axis.
    leaves : (L, 3) array
        Leaf centres.
    sign : (4, 3) array or None
        Corners of the fiducial sign.
    """

    scene: Scene
    ground_truth: VineGroundTruth
    post: np.ndarray
    leaves: np.ndarray
    sign: np.ndarray | None
    config: VineConfig = field(default_factory=VineConfig)

    @property
    def seed(self) -> int:
        return int(self.ground_truth.metadata["seed"])

    @property
    def vigour(self) -> float:
        return float(self.ground_truth.metadata["vigour"])


def generate_vine(config: VineConfig | None = None, *, seed: int) -> VineScene:
    """Grow one vine scene; the same ``seed`` and ``config`` always give the same scene.

    Parameters
    ----------
    config : VineConfig, optional
    seed : int
        Non-negative seed.

    Returns
    -------
    VineScene
    """
    config = config or VineConfig()
    if int(seed) < 0:
        raise ValueError(f"generate_vine: seed must be non-negative, got {seed}")
    streams = np.random.SeedSequence(int(seed)).spawn(4)
    rng = np.random.default_rng(streams[0])
    vigour = float(config.vigour if config.vigour is not None else rng.beta(2.0, 2.0))

    world = _Obstacles()
    post = _post_axis(config)
    world.add(post, np.full(2, config.post_radius))
    cordon = _cordon(config, rng, x0=0.0, source=0, arms=(-1, 1))
    canes: list[Branch] = []
    _grow_vine_canes(config, rng, vigour, cordon, canes, world)
    if config.neighbours:
        for side, stream in ((-1, streams[1]), (1, streams[2])):
            n_rng = np.random.default_rng(stream)
            n_vigour = float(n_rng.beta(2.0, 2.0))
            # Only the neighbour's arm pointing at us reaches into the scene.
            arms = _cordon(config, n_rng, x0=side * config.vine_spacing, source=side, arms=(-side,), trunk=False)
            cordon.extend(arms)
            _grow_vine_canes(config, n_rng, n_vigour, arms, canes, world, crop_x=config.neighbour_crop_x)

    clutter_rng = np.random.default_rng(streams[3])
    leaves = _leaf_centres(config, clutter_rng, canes)
    sign = _sign_corners(config, post) if clutter_rng.random() < config.sign_probability else None

    true_weight, weight = _pruning_weight(config, clutter_rng, canes)
    metadata = {
        "seed": int(seed),
        "vigour": vigour,
        "wood_density_kg_m3": config.wood_density,
        "cane_count": sum(c.source_vine == 0 for c in canes),
        "neighbour_cane_count": sum(c.source_vine != 0 for c in canes),
        "cane_length_m": float(sum(c.length for c in canes if c.source_vine == 0)),
        "has_sign": sign is not None,
        "leaf_count": len(leaves),
        "config": asdict(config),
    }
    truth = VineGroundTruth(canes, cordon, weight, true_weight, metadata)
    scene = _build_scene(config, clutter_rng, truth, post, leaves, sign)
    return VineScene(scene, truth, post, leaves, sign, config)


def vine_centrelines(
    vine: VineScene | VineGroundTruth, *, source_vine: int | None = None, include_cordon: bool = False
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Centrelines (P, 3) and radii (P,) of a vine's canes as two lists, metres.

    Parameters
    ----------
    vine : VineScene or VineGroundTruth
    source_vine : int, optional
        Keep only canes of this vine (0 scanned vine, -1 / +1 neighbours); None keeps all.
    include_cordon : bool
        Append the trunk and cordon arms (of the same source filter).

    Examples
    --------
    >>> lines, radii = vine_centrelines(generate_vine(seed=0), source_vine=0)
    >>> lines[0].shape[1], radii[0].ndim
    (3, 1)
    """
    truth = vine.ground_truth if isinstance(vine, VineScene) else vine
    branches = list(truth.canes) + (list(truth.cordon) if include_cordon else [])
    keep = [b for b in branches if source_vine is None or b.source_vine == source_vine]
    return [b.centreline for b in keep], [b.radii for b in keep]


# --- growth ------------------------------------------------------------------------------


class _Obstacles:
    """Tubes already placed, densely sampled, so new canes can rest on them instead of
    passing through (draping)."""

    def __init__(self) -> None:
        self.points: list[np.ndarray] = []
        self.radii: list[np.ndarray] = []
        self.boxes: list[np.ndarray] = []

    def add(self, centreline: np.ndarray, radii: np.ndarray) -> None:
        points, r = _densify(centreline, radii, spacing=0.005)
        self.points.append(points)
        self.radii.append(r)
        self.boxes.append(np.stack([points.min(0) - r.max(), points.max(0) + r.max()]))

    def near(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Dense points and radii of every tube whose box overlaps [lo, hi]."""
        if not self.boxes:
            return np.zeros((0, 3)), np.zeros(0)
        boxes = np.stack(self.boxes)
        hit = np.all((boxes[:, 0] <= hi) & (boxes[:, 1] >= lo), axis=1)
        idx = np.flatnonzero(hit)
        if idx.size == 0:
            return np.zeros((0, 3)), np.zeros(0)
        return np.concatenate([self.points[i] for i in idx]), np.concatenate([self.radii[i] for i in idx])


def _densify(centreline: np.ndarray, radii: np.ndarray, *, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    seg = np.linalg.norm(np.diff(centreline, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], max(2, int(np.ceil(s[-1] / spacing)) + 1))
    points = np.stack([np.interp(t, s, centreline[:, k]) for k in range(3)], axis=1)
    return points, np.interp(t, s, radii)


def _post_axis(config: VineConfig) -> np.ndarray:
    x, y = config.post_offset
    return np.array([[x, y, 0.0], [x, y, config.post_height]])


def _cordon(
    config: VineConfig, rng: np.random.Generator, *, x0: float, source: int, arms: tuple[int, ...], trunk: bool = True
) -> list[Branch]:
    """Trunk (optional) and cordon arms of the vine whose trunk stands at x = x0."""
    h = config.cordon_height
    pieces = []
    if trunk:
        z = np.linspace(0.0, h - 0.04, 24)
        wobble = gaussian_filter1d(rng.normal(0.0, 0.03, (24, 2)), 3.0, axis=0)
        # Pin the foot and the head (where the arms start) on the vine's axis.
        ramp = np.linspace(0.0, 1.0, 24)[:, None]
        wobble -= (1 - ramp) * wobble[0] + ramp * wobble[-1]
        line = np.column_stack([x0 + wobble[:, 0], wobble[:, 1], z])
        pieces.append(Branch(line, np.full(24, config.trunk_radius), -1, source))
    head = np.array([x0, 0.0, h - 0.04])
    r0, r1 = config.cordon_radius
    for direction in arms:
        n = int(config.cordon_arm_length / 0.04) + 1
        s = np.linspace(0.0, 1.0, n)
        wobble = gaussian_filter1d(rng.normal(0.0, 0.012, (n, 2)), 2.0, axis=0) * s[:, None]
        # The arm bends out of the trunk head within the first 15 cm, then follows the wire.
        rise = 0.04 * np.minimum(1.0, s * config.cordon_arm_length / 0.15)
        line = head + np.column_stack(
            [direction * s * config.cordon_arm_length, wobble[:, 0], rise + wobble[:, 1]]
        )
        pieces.append(Branch(line, r0 + (r1 - r0) * s, -1, source))
    return pieces


def _grow_vine_canes(
    config: VineConfig,
    rng: np.random.Generator,
    vigour: float,
    cordon: list[Branch],
    canes: list[Branch],
    world: _Obstacles,
    crop_x: float | None = None,
) -> None:
    """Append one vine's canes (and their laterals) to ``canes``, draping each over the rest."""
    arms = [b for b in cordon if abs(b.centreline[-1, 0] - b.centreline[0, 0]) > 0.5]
    for branch in cordon:
        world.add(branch.centreline, branch.radii)
    spurs = _spurs(config, rng, arms)
    count_factor, radius_factor = np.exp(rng.normal(0.0, [config.cane_count_spread, config.cane_radius_spread]))
    count = int(round(_lerp(config.cane_count, vigour) * count_factor * (len(arms) / 2)))
    median_length = _lerp(config.cane_length, vigour)
    base_radius = _lerp(config.cane_base_radius, vigour) * float(radius_factor)
    lateral_p = _lerp(config.lateral_probability, vigour)
    source = cordon[0].source_vine
    for _ in range(count):
        spur_point, spur_radius = spurs[rng.integers(len(spurs))]
        elevation = rng.uniform(np.radians(15), np.radians(70))
        # Across the row canes sprawl less far than along it (the scene is 1.2 m deep, Fig. 5.1c).
        alpha = rng.uniform(0, 2 * np.pi)
        azimuth = np.arctan2(0.55 * np.sin(alpha), np.cos(alpha))
        direction = _heading(elevation, azimuth)
        start = spur_point + spur_radius * 0.8 * _unit(direction + UP)
        length = median_length * float(np.exp(rng.normal(0.0, config.cane_length_spread)))
        # Longer canes are thicker at the base.
        radius = base_radius * float(rng.uniform(0.85, 1.15)) * float(np.clip(length / median_length, 0.5, 2.0)) ** 0.25
        cane = _grow_cane(config, rng, start, direction, length, radius, parent=-1, source=source)
        if cane is None or (crop_x is not None and np.all(np.abs(cane.centreline[:, 0]) > crop_x)):
            continue
        _settle(config, rng, cane, world)
        canes.append(cane)
        world.add(cane.centreline, cane.radii)
        if rng.random() < lateral_p:
            _grow_lateral(config, rng, cane, len(canes) - 1, canes, world)


def _grow_lateral(
    config: VineConfig, rng: np.random.Generator, parent: Branch, parent_index: int, canes: list[Branch], world
) -> None:
    p = parent.centreline
    k = int(rng.uniform(0.2, 0.6) * (len(p) - 1))
    along = _unit(p[min(k + 1, len(p) - 1)] - p[k])
    side = _unit(np.cross(along, rng.normal(size=3)))
    angle = rng.uniform(np.radians(30), np.radians(60))
    direction = _unit(np.cos(angle) * along + np.sin(angle) * side + 0.3 * UP)
    length = parent.length * rng.uniform(*config.lateral_length_fraction)
    radius = max(parent.radii[k] * rng.uniform(0.5, 0.7), 0.0015)  # laterals are pencil-lead thin at least
    start = p[k] + parent.radii[k] * 0.8 * side
    lateral = _grow_cane(config, rng, start, direction, length, radius, parent=parent_index, source=parent.source_vine)
    if lateral is None:
        return
    _settle(config, rng, lateral, world)
    canes.append(lateral)
    world.add(lateral.centreline, lateral.radii)


def _spurs(config: VineConfig, rng: np.random.Generator, arms: list[Branch]) -> list[tuple[np.ndarray, float]]:
    spurs = []
    for arm in arms:
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(arm.centreline, axis=0), axis=1))])
        at = np.arange(0.12, s[-1] - 0.02, config.spur_spacing)
        at = at + rng.uniform(-0.3, 0.3, at.size) * config.spur_spacing
        for t in at:
            point = np.array([np.interp(t, s, arm.centreline[:, k]) for k in range(3)])
            spurs.append((point, float(np.interp(t, s, arm.radii))))
    return spurs


def _grow_cane(
    config: VineConfig,
    rng: np.random.Generator,
    start: np.ndarray,
    direction: np.ndarray,
    length: float,
    base_radius: float,
    *,
    parent: int,
    source: int,
) -> Branch | None:
    """A cane as a random walk of its heading (elevation, azimuth), bent down by gravity."""
    step = config.cane_step
    n = max(2, int(np.ceil(length / step)))
    turns = rng.normal(0.0, config.cane_wiggle * np.sqrt(step), (n, 2))
    points = [np.asarray(start, dtype=float)]
    elevation = float(np.arcsin(np.clip(direction[2] / np.linalg.norm(direction), -1, 1)))
    azimuth = float(np.arctan2(direction[1], direction[0]))
    for k in range(n):
        # Gravity bends hardest where the cane is horizontal; an upright cane still topples.
        elevation -= config.cane_droop * step * (0.3 + np.cos(elevation))
        elevation = float(np.clip(elevation + turns[k, 0], -np.pi / 2 + 0.05, np.pi / 2 - 0.05))
        azimuth += turns[k, 1] / max(np.cos(elevation), 0.3)
        heading = _heading(elevation, azimuth)
        nxt = points[-1] + step * heading
        if nxt[2] < config.cane_min_height:
            break
        points.append(nxt)
    if len(points) < 3:
        return None
    line = np.array(points)
    s = np.linspace(0.0, 1.0, len(line))
    radii = base_radius * (1.0 - (1.0 - config.cane_tip_radius_fraction) * s)
    return Branch(line, radii, parent, source)


def _settle(config: VineConfig, rng: np.random.Generator, cane: Branch, world: _Obstacles) -> None:
    """Lay the cane onto what it passes near (sometimes), then push it out of any tube it
    passes through, bending it smoothly so it drapes over instead of intersecting."""
    lo = cane.centreline.min(0) - 0.1
    hi = cane.centreline.max(0) + 0.1
    others, other_r = world.near(lo, hi)
    if len(others) == 0:
        return
    tree = cKDTree(others)
    free = _free_mask(cane)
    if rng.random() < config.drape_probability:
        _pull_onto(config, cane, tree, others, other_r, free)
    for _ in range(6):
        push = _penetration(config, cane, tree, others, other_r, free)
        if push is None:
            break
        cane.centreline = cane.centreline + push


def _free_mask(cane: Branch) -> np.ndarray:
    """Points allowed to move and to collide: all but the first 4 cm (the spur or fork)."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(cane.centreline, axis=0), axis=1))])
    return s > 0.04


def _penetration(config, cane, tree, others, other_r, free) -> np.ndarray | None:
    # Check every 5 mm, not only at the 2 cm samples, so thin canes cannot slip through.
    sub = 4
    k = np.arange(len(cane.centreline))
    t = np.linspace(0.0, k[-1], k[-1] * sub + 1)
    points = np.stack([np.interp(t, k, cane.centreline[:, a]) for a in range(3)], axis=1)
    radii = np.interp(t, k, cane.radii)
    sample = np.rint(t).astype(int)  # the centreline sample each check point moves with
    d, idx = tree.query(points, distance_upper_bound=radii.max() + other_r.max() + 0.01)
    ok = np.isfinite(d) & free[sample]
    need = np.zeros(len(d))
    need[ok] = radii[ok] + other_r[idx[ok]] + config.contact_gap - d[ok]
    hits = np.flatnonzero(need > 0)
    if hits.size == 0:
        return None
    hits = hits[np.argsort(need[hits])]  # the deepest contact of a sample is assigned last
    away = points[hits] - others[idx[hits]]
    # Canes laid later rest on top: bias the push upward.
    away = away / (np.linalg.norm(away, axis=1, keepdims=True) + 1e-9) + 0.7 * UP
    push = np.zeros_like(cane.centreline)
    push[sample[hits]] = away / np.linalg.norm(away, axis=1, keepdims=True) * (need[hits, None] + 0.001)
    return _smooth_push(push, free)


def _pull_onto(config, cane, tree, others, other_r, free) -> None:
    d, idx = tree.query(cane.centreline, distance_upper_bound=config.drape_reach)
    d = np.where(free, d, np.inf)
    k = int(np.argmin(d))
    if not np.isfinite(d[k]):
        return
    q = others[idx[k]]
    away = _unit(cane.centreline[k] - q + 1e-6 * UP)
    target = q + away * (cane.radii[k] + other_r[idx[k]] + config.contact_gap)
    push = np.zeros_like(cane.centreline)
    push[k] = target - cane.centreline[k]
    cane.centreline = cane.centreline + _smooth_push(push, free, sigma=4.0)


def _smooth_push(push: np.ndarray, free: np.ndarray, sigma: float = 1.5) -> np.ndarray:
    """Spread point pushes along the cane (a bend, not a kink), keeping their peak size."""
    # A cane threading a dense bundle is not lifted far: beyond a few cm it may touch through.
    peak = min(float(np.linalg.norm(push, axis=1).max()), 0.02)
    smooth = gaussian_filter1d(push, sigma, axis=0, mode="nearest")
    smooth *= peak / (np.linalg.norm(smooth, axis=1).max() + 1e-12)
    ramp = np.clip(np.cumsum(free) / 3.0, 0.0, 1.0)
    return smooth * ramp[:, None]


# --- clutter, weight, meshes -------------------------------------------------------------


def _leaf_centres(config: VineConfig, rng: np.random.Generator, canes: list[Branch]) -> np.ndarray:
    if not canes:
        return np.zeros((0, 3))
    n = int(rng.integers(config.leaf_count[0], config.leaf_count[1] + 1))
    centres = []
    for _ in range(n):
        cane = canes[int(rng.integers(len(canes)))]
        k = int(rng.integers(len(cane.centreline)))
        # Dried leaves hang from the node on their petiole.
        centres.append(cane.centreline[k] + np.array([0.0, 0.0, -(config.leaf_size + 0.03)]))
    return np.array(centres)


def _sign_corners(config: VineConfig, post: np.ndarray) -> np.ndarray:
    w, h = config.sign_size
    # Hung on the robot's side (y < 0) of the post and trunk, facing the robot.
    y = min(post[0, 1] - config.post_radius, -config.trunk_radius) - 0.02
    centre = np.array([post[0, 0], y, config.sign_height])
    dx, dz = np.array([w / 2, 0, 0]), np.array([0, 0, h / 2])
    return np.array([centre - dx - dz, centre + dx - dz, centre + dx + dz, centre - dx + dz])


def _pruning_weight(config: VineConfig, rng: np.random.Generator, canes: list[Branch]) -> tuple[float, float]:
    """True mass of the scanned vine's one-year canes (kg), and a "measured" one with scale noise."""
    volume = sum(c.volume for c in canes if c.source_vine == 0)
    true = volume * config.wood_density
    measured = true * (1.0 + rng.normal(0.0, config.weight_noise_relative)) + rng.normal(
        0.0, config.weight_noise_absolute
    )
    return float(true), float(max(0.0, measured))


def _build_scene(
    config: VineConfig,
    rng: np.random.Generator,
    truth: VineGroundTruth,
    post: np.ndarray,
    leaves: np.ndarray,
    sign: np.ndarray | None,
) -> Scene:
    meshes = []
    for i, cane in enumerate(truth.canes):
        tint = rng.uniform(0.85, 1.15)
        look = Appearance(
            albedo=tuple(np.clip(np.array([0.42, 0.27, 0.16]) * tint, 0, 1)),
            texture="bark",
            texture_scale=0.004,
            texture_strength=0.25,
        )
        meshes.append(_tube(cane, config.cane_sides, CANE, CANE_ID0 + i, look))
    old_wood = Appearance(albedo=(0.30, 0.25, 0.21), texture="bark", texture_scale=0.01, texture_strength=0.4)
    for i, piece in enumerate(truth.cordon):
        meshes.append(_tube(piece, config.cordon_sides, CORDON, CORDON_ID0 + i, old_wood))
    metal = Appearance(albedo=(0.35, 0.36, 0.38), texture="metal")
    meshes.append(tube_mesh(post, config.post_radius, class_id=POST, instance_id=POST_ID, appearance=metal, sides=config.cordon_sides))
    for i, centre in enumerate(leaves):
        v, t = _leaf_mesh(centre, config.leaf_size, rng)
        look = Appearance(albedo=(0.40, 0.30, 0.14), texture="leaf", texture_scale=0.01, texture_strength=0.3)
        meshes.append(Mesh(v, t, LEAF, LEAF_ID0 + i, look))
    if sign is not None:
        # A 4 x 4 checker printed on a white board with a margin. One checker square is 0.25 uv
        # units; printed black reflects about 6 % (not 0), so under the flash the black squares
        # stay brighter than the night behind them.
        look = Appearance(albedo=(0.9, 0.9, 0.9), texture="checker", texture_scale=0.25, texture_strength=0.93)
        board = Appearance(albedo=(0.85, 0.85, 0.85), texture="plain")
        centre = sign.mean(axis=0)
        across, up = sign[1] - sign[0], sign[3] - sign[0]
        behind = _unit(np.cross(across, up)) * 0.003
        behind *= np.sign(behind[1]) if behind[1] else 1.0  # the board sits on the far side (+y)
        margin = 1.0 + 2 * config.sign_margin / np.linalg.norm(across)
        meshes.append(rectangle_mesh(centre, across, up, class_id=SIGN, instance_id=SIGN_ID, appearance=look))
        meshes.append(rectangle_mesh(centre + behind, across * margin, up * margin, class_id=SIGN, instance_id=SIGN_ID,
                                     appearance=board))
    return Scene(meshes, ground_height=0.0 if config.ground else None)


def _tube(branch: Branch, sides: int, class_id: int, instance_id: int, look: Appearance) -> Mesh:
    return tube_mesh(
        branch.centreline, branch.radii, class_id=class_id, instance_id=instance_id, appearance=look, sides=sides
    )


def _leaf_mesh(centre: np.ndarray, size: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A shrivelled, curled leaf: a lobed disc bent about its midrib, hanging at a random yaw."""
    rings, spokes = 3, 12
    angle = 2 * np.pi * np.arange(spokes) / spokes
    outline = size * (0.75 + 0.25 * np.cos(3 * angle)) * rng.uniform(0.7, 1.1)  # three-lobed
    r = np.linspace(0.0, 1.0, rings + 1)[1:, None] * outline[None, :]
    x, z = r * np.cos(angle), r * np.sin(angle)
    curl = rng.uniform(4.0, 12.0)  # 1/m; dried leaves cup about the midrib
    y = curl * x**2 + rng.normal(0.0, 0.003, x.shape)
    local = np.vstack([[0.0, 0.0, 0.0], np.stack([x, y, z], -1).reshape(-1, 3)])
    yaw, tilt = rng.uniform(0, 2 * np.pi), rng.uniform(-0.5, 0.5)
    Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    vertices = centre + local @ (Rz @ Rx).T
    tris = [[0, 1 + j, 1 + (j + 1) % spokes] for j in range(spokes)]
    for i in range(rings - 1):
        for j in range(spokes):
            a, b = 1 + i * spokes + j, 1 + i * spokes + (j + 1) % spokes
            tris += [[a, a + spokes, b + spokes], [a, b + spokes, b]]
    return vertices, np.array(tris)


def _lerp(pair, t: float) -> float:
    return float(pair[0] + (pair[1] - pair[0]) * t)


def _heading(elevation: float, azimuth: float) -> np.ndarray:
    return np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / (np.linalg.norm(v) + 1e-12)
