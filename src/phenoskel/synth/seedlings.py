"""Procedural seedlings with exact true graphs: small plants for the skeletonizer's scale tests.

Two kinds, both 3-30 cm tall with stems of 1-3 mm radius:

- ``"tomato"``: an upright, gently bent stem (hypocotyl), two opposite cotyledons on short
  petioles at its top and one to three true leaves up the stem (137.5 deg apart), each a
  petiole and rachis ending in a terminal leaflet with up to two pairs of lateral leaflets;
- ``"maize"``: a short thick stem with two to five long flat leaves in two opposite ranks
  (distichous), each arching up and out, then drooping toward its tip.

The true graph holds every stem, petiole and rachis centreline and every leaf's midrib (a leaf
is part of the skeleton as its midrib). Stems and petioles are sampled as tubes all around
(:func:`phenoskel.synth.cane_sampling.sample_cane_surfaces`); a leaf blade is a ribbon on both
sides of its midrib, cupped slightly, sampled on one face. Lengths in metres.

Examples
--------
>>> plant = generate_seedling(0, kind="tomato")
>>> plant.points.shape[1], len(plant.centrelines) >= 3
(3, True)
>>> nodes, edges = plant.truth_graph()
>>> bool(edges.max() < len(nodes))
True
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from phenoskel.synth.cane_sampling import sample_cane_surfaces

SeedlingKind = Literal["tomato", "maize"]
GOLDEN_ANGLE = np.deg2rad(137.5)  # alternate phyllotaxis of tomato's true leaves


@dataclass
class Seedling:
    """A seedling's surface cloud and its true graph (metres).

    ``centrelines[i]`` is a (P_i, 3) polyline (stem, petiole + midrib, leaflet midrib) and
    ``radii[i]`` the tube radius at its vertices (0 along a leaf blade's midrib, where there
    is no tube). A branch's first vertex is also a vertex of the polyline it grows from.
    """

    points: np.ndarray
    centrelines: list[np.ndarray]
    radii: list[np.ndarray]
    kind: str
    height: float
    stem_radius: float
    spacing: float  # the sampling's mean point spacing (metres)

    def truth_graph(self) -> tuple[np.ndarray, np.ndarray]:
        """Unique vertices (M, 3) of all polylines and their edges (E, 2); branches share nodes."""
        stacked = np.concatenate(self.centrelines)
        nodes, inverse = np.unique(np.round(stacked, 12), axis=0, return_inverse=True)
        inverse = inverse.ravel()
        edges, start = [], 0
        for line in self.centrelines:
            ids = inverse[start:start + len(line)]
            edges.append(np.column_stack([ids[:-1], ids[1:]]))
            start += len(line)
        return nodes, np.concatenate(edges).astype(np.int64)

    def total_length(self) -> float:
        """Length of the true graph (metres)."""
        return float(sum(np.linalg.norm(np.diff(line, axis=0), axis=1).sum() for line in self.centrelines))


def generate_seedling(
    seed: int,
    *,
    kind: SeedlingKind = "tomato",
    height: float | None = None,
    spacing: float | None = None,
    noise: float | None = None,
) -> Seedling:
    """A procedural seedling of ``kind`` drawn from ``seed``.

    Parameters
    ----------
    seed : int
        Same seed, same plant and points.
    kind : {"tomato", "maize"}
    height : float, optional
        Plant height in metres; drawn in 3-12 cm (tomato) or 8-30 cm (maize) when omitted.
    spacing : float, optional
        Mean distance between neighbouring points on the surface; drawn in 0.25-0.6 mm.
    noise : float, optional
        Standard deviation of the Gaussian surface noise; default a quarter of ``spacing``.

    Returns
    -------
    Seedling
    """
    if kind not in ("tomato", "maize"):
        raise ValueError(f"kind must be 'tomato' or 'maize', got {kind!r}")
    rng = np.random.default_rng(seed)
    if height is None:
        height = rng.uniform(0.03, 0.12) if kind == "tomato" else rng.uniform(0.08, 0.30)
    if not height > 0:
        raise ValueError(f"height must be > 0, got {height!r}")
    spacing = float(rng.uniform(0.00025, 0.0006) if spacing is None else spacing)
    noise = spacing / 4 if noise is None else float(noise)
    build = _tomato if kind == "tomato" else _maize
    tubes, blades = build(float(height), rng)
    points = _sample(tubes, blades, spacing, noise, rng)
    centrelines = [t[0] for t in tubes] + [b[0] for b in blades]
    radii = [t[1] for t in tubes] + [np.zeros(len(b[0])) for b in blades]
    return Seedling(points, centrelines, radii, kind, float(height), float(tubes[0][1][0]), spacing)


# A tube is (polyline, radii); a blade is (midrib polyline, half widths, side direction per vertex).


def _tomato(height: float, rng: np.random.Generator):
    stem_radius = np.clip(rng.uniform(0.01, 0.02) * height + 0.0005, 0.001, 0.003)
    lean = rng.normal(0, 0.08, 2)
    t = np.linspace(0, 1, 25)
    stem = np.column_stack([height * (lean[0] * t ** 2), height * (lean[1] * t ** 2), height * t])
    stem_r = stem_radius * (1 - 0.35 * t)
    tubes, blades = [], []
    n_true = int(rng.integers(1, 4))
    # Cotyledons sit at the top of the hypocotyl; true leaves above them, nearer the apex.
    cot_at = int(len(t) * rng.uniform(0.45, 0.6))
    leaf_at = np.linspace(cot_at + 3, len(t) - 1, n_true).astype(int)
    azimuth0 = rng.uniform(0, 2 * np.pi)
    for k in range(2):
        azimuth = azimuth0 + np.pi * k + rng.normal(0, 0.15)
        length = height * rng.uniform(0.25, 0.35)
        petiole, blade = _leaf(stem[cot_at], azimuth, length, 0.2, rng.uniform(0.15, 0.4), 0.25, stem_r[cot_at] * 0.5, rng)
        tubes.append(petiole)
        blades.append(blade)
    for j, at in enumerate(leaf_at):
        azimuth = azimuth0 + np.pi / 2 + GOLDEN_ANGLE * j
        length = height * rng.uniform(0.35, 0.5) * (1 - 0.25 * j / max(n_true, 1))
        petiole, blade = _leaf(stem[at], azimuth, length, 0.45, rng.uniform(0.3, 0.7), 0.22, stem_r[at] * 0.45, rng)
        tubes.append(petiole)
        blades.append(blade)
        # Lateral leaflets on the rachis (the petiole tube beyond its first third).
        rachis = petiole[0]
        for side_at in rng.choice(np.arange(len(rachis) // 3, len(rachis) - 1), size=int(rng.integers(0, 3)), replace=False):
            for sign in (-1, 1):
                direction = np.arctan2(*(rachis[-1, 1::-1] - rachis[0, 1::-1])) + sign * rng.uniform(0.9, 1.3)
                _, leaflet = _leaf(rachis[side_at], direction, 0.5 * length, 0.0, rng.uniform(0.0, 0.3), 0.22, 0.0, rng)
                blades.append(leaflet)
    tubes.insert(0, (stem, stem_r))
    _drop_empty(tubes)
    return tubes, blades


def _maize(height: float, rng: np.random.Generator):
    stem_radius = np.clip(rng.uniform(0.008, 0.012) * height + 0.0005, 0.0012, 0.003)
    stem_height = height * rng.uniform(0.25, 0.4)
    t = np.linspace(0, 1, 15)
    stem = np.column_stack([np.zeros_like(t), np.zeros_like(t), stem_height * t])
    stem_r = stem_radius * (1 - 0.2 * t)
    n_leaves = int(rng.integers(2, 6))
    at = np.linspace(3, len(t) - 1, n_leaves).astype(int)
    azimuth0 = rng.uniform(0, 2 * np.pi)
    blades = []
    for j, node in enumerate(at):
        azimuth = azimuth0 + np.pi * j + rng.normal(0, 0.2)
        length = height * rng.uniform(0.6, 1.0) * (0.6 + 0.4 * (j + 1) / n_leaves)
        width = height * rng.uniform(0.035, 0.06)
        elevation = rng.uniform(0.9, 1.25)  # rad above the horizontal at the base
        s = np.linspace(0, 1, 40)
        # The leaf rises at ``elevation`` and bends down along its length (gravity).
        angle = elevation - rng.uniform(1.2, 1.9) * s ** 1.5
        horizontal = np.cumsum(np.cos(angle)) * length / len(s)
        vertical = np.cumsum(np.sin(angle)) * length / len(s)
        direction = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
        midrib = stem[node] + horizontal[:, None] * direction + vertical[:, None] * [0, 0, 1.0]
        midrib = np.vstack([stem[node], midrib])
        # The blade leaves its sheath about as wide as the stem and reaches full width at a
        # fifth of its length; it tapers to the tip.
        profile = np.minimum(1, 0.2 + 4 * s) * (1 - s) ** 0.6
        half = np.r_[stem_radius, np.maximum(0.5 * width * profile, 0)]
        side = np.tile(np.cross([0, 0, 1.0], direction), (len(midrib), 1))
        blades.append((midrib, half, side))
    tubes = [(stem, stem_r)]
    _drop_empty(tubes)
    return tubes, blades


def _leaf(base, azimuth, length, petiole_share, droop, width_ratio, petiole_radius, rng):
    """A petiole tube (may be empty) from ``base`` and the blade that continues it."""
    direction = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
    s = np.linspace(0, 1, 30)
    elevation = rng.uniform(0.3, 0.8)
    angle = elevation - droop * 2 * s
    step = length / (len(s) - 1)
    horizontal = np.r_[0, np.cumsum(np.cos(angle[1:]))] * step
    vertical = np.r_[0, np.cumsum(np.sin(angle[1:]))] * step
    path = base + horizontal[:, None] * direction + vertical[:, None] * [0, 0, 1.0]
    split = max(int(round(petiole_share * (len(s) - 1))), 0)
    petiole = (path[: split + 1], np.full(split + 1, max(petiole_radius, 1e-4))) if split > 0 else None
    midrib = path[split:]
    u = np.linspace(0, 1, len(midrib))
    half = 0.5 * width_ratio * length * (1 - petiole_share) * 2 * np.sqrt(np.clip(u * (1 - u), 0, None))
    side = np.tile(np.cross([0, 0, 1.0], direction), (len(midrib), 1))
    return petiole, (midrib, half, side)


def _drop_empty(tubes) -> None:
    """Leaflets have no petiole: ``_leaf`` gives ``None`` for them."""
    tubes[:] = [t for t in tubes if t is not None and len(t[0]) > 1]


def _sample(tubes, blades, spacing, noise, rng) -> np.ndarray:
    tube_area = sum(2 * np.pi * np.mean(r) * _length(line) for line, r in tubes)
    tube_points = max(int(tube_area / spacing ** 2), 16)
    parts = [sample_cane_surfaces([t[0] for t in tubes], [t[1] for t in tubes], n_points=tube_points,
                                  noise=noise, gap_fraction=0.0, rng=rng)[0]]
    for midrib, half, side in blades:
        seg = np.linalg.norm(np.diff(midrib, axis=0), axis=1)
        area = seg * (half[:-1] + half[1:])
        count = int(area.sum() / spacing ** 2)
        if count < 1:
            continue
        which = rng.choice(len(seg), size=count, p=area / area.sum())
        a = rng.uniform(0, 1, count)
        along = midrib[which] + a[:, None] * (midrib[which + 1] - midrib[which])
        width = half[which] + a * (half[which + 1] - half[which])
        v = rng.uniform(-1, 1, count) * width
        tangent = midrib[which + 1] - midrib[which]
        normal = np.cross(tangent, side[which])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
        cup = 0.15 * np.abs(v)  # the blade rises a little toward its margins
        parts.append(along + v[:, None] * side[which] + cup[:, None] * normal + rng.normal(0, noise, (count, 3)))
    return np.concatenate(parts)


def _length(line: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(line, axis=0), axis=1).sum())
