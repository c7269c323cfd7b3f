"""3D seed counting (thesis Sec. 3.3.3, Fig. 3.7-3.9): one count per true seed, however many
views segmented it.

Every kept view contributes the world-frame seed centres of the seed instances it segmented
(the median of the instance's stereo points, Sec. 3.3.1, moved behind the seen face); a seed
seen from twenty views gives twenty centres scattered round its middle. The count merges them:

1. **DBSCAN** (Ester et al. [12]) clusters the centres; centres without ``min_samples``
   neighbours within ``eps`` are noise (spurious detections seen from one view) and dropped.
2. **3D Gaussian smoothing**: each clustered centre is a unit impulse smoothed by an isotropic
   3D Gaussian of ``sigma``; the density at a point is the sum over the centres of its cluster,
   ``sum_j exp(-|x - c_j|^2 / (2 sigma^2))`` (so one centre right at ``x`` adds 1).
3. The density is evaluated **on the centres** by default (``density_on="centres"``), each
   centre first moved behind the face its view saw (:class:`~phenoskel.sorghum.seed_points.SeedPointConfig`
   ``centre_depth``). The thesis evaluates it "for the cloud points" (Fig. 3.8c), the points of
   the fused seed cloud, which ``density_on="cloud"`` does: the density is evaluated on the
   cloud's points near a clustered centre, voxel-thinned to ``cloud_voxel`` first (a fused
   cloud holds millions of points; the density changes little over a voxel), each point taking
   the cluster of its nearest centre. A seed's surface holds several maxima of that density, so
   the cloud counts one seed more than once: on two generated 1440 x 1080 panicles its sites
   matched true seeds at precision 0.70 against 0.94 / 0.89 on the centres (docs/sorghum_counting.md).
4. **Non-maximum suppression** within ``nms_radius``: an evaluation point whose density is the
   largest of all points of its cluster within that radius (ties go to the lower index) is a
   seed site, kept when its density reaches ``min_density``. The count is the number of sites.
5. **Merged sites split by their views** (ours, when the view of each centre is given): a view
   sees a seed once, so two centres of one view at one site are two seeds. A site seen by at
   least ``split_min_views`` views, in at least ``split_share`` of which it holds two or more
   centres, is two seeds, unless the two halves lie closer than ``split_min_gap`` (a view that
   segments one seed twice). The two centres of such a view lie one on each seed, so their
   differences give the axis from one seed to the other, and 2-means of the site's centres
   along it splits them (the two sites are means of centres, also with ``density_on="cloud"``).
   Compact heads, whose seeds lie 2.5-3 mm apart, are where the NMS radius merges neighbours.

Every length is in metres, derived from the mean seed diameter (3.3 mm, Sec. 3.1 / the
sorghum facts) unless set; the thesis gives no values of its own for them.

Examples
--------
>>> rng = np.random.default_rng(0)
>>> seeds = np.array([[0.0, 0, 0], [0.0033, 0, 0], [0.02, 0, 0]])  # two touching seeds, one apart
>>> centres = np.repeat(seeds, 12, axis=0) + rng.normal(0, 0.0003, (36, 3))  # 12 views each
>>> count_seeds(centres).count
3
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field

import numpy as np

DENSITY_ON = ("centres", "cloud")
SEED_DIAMETER = 0.0033  # m, mean seed diameter (Sec. 3.1; shared/spec/sorghum_facts.md)


@dataclass(frozen=True)
class CountConfig:
    """Settings of the 3D count (Sec. 3.3.3). Lengths in metres; ``None`` derives a length
    from ``seed_diameter`` (the factor is in each comment). The thesis names the steps
    (DBSCAN, a 3D Gaussian per seed centre, local maxima within a radius) but no values."""

    seed_diameter: float = SEED_DIAMETER  # mean seed diameter, Sec. 3.1
    eps: float | None = None  # DBSCAN neighbourhood, Sec. 3.3.3; default 0.5 x seed diameter
    min_samples: int = 2  # DBSCAN core size (the centre itself included): seen from 2 views, Sec. 3.3.3 (ours)
    sigma: float | None = None  # 3D Gaussian of each impulse, Sec. 3.3.3; default 0.2 x seed diameter
    nms_radius: float | None = None  # local-maximum radius (NMS), Sec. 3.3.3; default 0.5 x seed diameter
    min_density: float = 1.2  # a site gathers more than one impulse's worth of density (ours)
    cloud_voxel: float | None = None  # thinning of the cloud before evaluation; default 0.2 x seed diameter
    cloud_reach: float | None = None  # cloud points farther from every clustered centre are left out; default eps
    density_on: str = "centres"  # where the density is evaluated: "centres" (ours) or "cloud", the fused seed cloud (Sec. 3.3.3)
    split_share: float | None = 0.3  # a site with two centres in this share of its views is two seeds (ours); None: no split
    split_min_views: int = 3  # views a site needs before its views can split it (ours)
    split_min_gap: float | None = None  # the two halves of a split lie this far apart at least; default 0.25 x seed diameter

    def __post_init__(self) -> None:
        if not self.seed_diameter > 0:
            raise ValueError(f"CountConfig: seed_diameter must be positive, got {self.seed_diameter}")
        for name in ("eps", "sigma", "nms_radius", "cloud_voxel", "cloud_reach"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"CountConfig: {name} must be positive (metres) or None, got {value}")
        if self.min_samples < 1:
            raise ValueError(f"CountConfig: min_samples must be >= 1, got {self.min_samples}")
        if self.density_on not in DENSITY_ON:
            raise ValueError(f"CountConfig: density_on must be one of {DENSITY_ON}, got {self.density_on!r}")
        if self.min_density < 0:
            raise ValueError(f"CountConfig: min_density must be >= 0, got {self.min_density}")
        if self.split_share is not None and not 0 < self.split_share <= 1:
            raise ValueError(f"CountConfig: split_share must lie in (0, 1] or be None, got {self.split_share}")
        if self.split_min_views < 2:
            raise ValueError(f"CountConfig: split_min_views must be >= 2, got {self.split_min_views}")
        if self.split_min_gap is not None and not self.split_min_gap > 0:
            raise ValueError(f"CountConfig: split_min_gap must be positive (metres) or None, got {self.split_min_gap}")

    @property
    def eps_m(self) -> float:
        return self.eps if self.eps is not None else 0.5 * self.seed_diameter

    @property
    def sigma_m(self) -> float:
        return self.sigma if self.sigma is not None else 0.2 * self.seed_diameter

    @property
    def nms_radius_m(self) -> float:
        return self.nms_radius if self.nms_radius is not None else 0.5 * self.seed_diameter

    @property
    def split_min_gap_m(self) -> float:
        return self.split_min_gap if self.split_min_gap is not None else 0.25 * self.seed_diameter

    @property
    def cloud_voxel_m(self) -> float:
        return self.cloud_voxel if self.cloud_voxel is not None else 0.2 * self.seed_diameter

    @property
    def cloud_reach_m(self) -> float:
        return self.cloud_reach if self.cloud_reach is not None else self.eps_m

    def resolved(self) -> dict:
        """Every setting with the derived lengths filled in (what a result records)."""
        return {**asdict(self), "eps": self.eps_m, "sigma": self.sigma_m, "nms_radius": self.nms_radius_m,
                "cloud_voxel": self.cloud_voxel_m, "cloud_reach": self.cloud_reach_m, "split_min_gap": self.split_min_gap_m}

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> CountConfig:
        unknown = sorted(set(data) - set(cls.__dataclass_fields__))
        if unknown:
            raise ValueError(f"CountConfig: unknown settings {unknown}")
        return cls(**data)


@dataclass
class SeedCount:
    """Result of :func:`count_seeds`.

    Attributes
    ----------
    sites : (K, 3) float, the seed sites (world frame, metres): the local density maxima.
    count : int, ``K``, the seed count.
    site_density : (K,) float, density at each site (in impulses).
    site_cluster : (K,) int, DBSCAN cluster of each site.
    labels : (M,) int, DBSCAN cluster of each seed centre; -1 for noise.
    centre_site : (M,) int, site each centre is attributed to (the nearest site of its cluster
        within one seed diameter); -1 for none (noise, or no site near it).
    points : (P, 3) float, where the density was evaluated (thinned cloud points, or the
        clustered centres without a cloud).
    density : (P,) float, the density there.
    point_cluster : (P,) int, cluster of each evaluation point.
    clusters : int, number of DBSCAN clusters.
    config : dict, the settings with derived lengths (:meth:`CountConfig.resolved`).
    split : int, sites split in two by their views (step 5).
    """

    sites: np.ndarray
    count: int
    site_density: np.ndarray
    site_cluster: np.ndarray
    labels: np.ndarray
    centre_site: np.ndarray
    points: np.ndarray
    density: np.ndarray
    point_cluster: np.ndarray
    clusters: int
    config: dict = field(default_factory=dict)
    split: int = 0

    @property
    def noise(self) -> int:
        """Centres DBSCAN left out as noise."""
        return int((self.labels < 0).sum())

    def sites_per_cluster(self) -> np.ndarray:
        """(clusters,) int: seeds counted in each cluster."""
        return np.bincount(self.site_cluster, minlength=self.clusters).astype(np.int64)

    def summary(self) -> dict:
        """Plain JSON numbers for a result file."""
        return {"seed_count": int(self.count), "centres": int(len(self.labels)), "noise_centres": self.noise,
                "clusters": int(self.clusters), "evaluation_points": int(len(self.points)), "split_sites": int(self.split)}


def count_seeds(centres: np.ndarray, *, cloud: np.ndarray | None = None, views: np.ndarray | None = None,
                config: CountConfig = CountConfig()) -> SeedCount:
    """Count seeds from the world-frame seed centres of all views (Sec. 3.3.3).

    Parameters
    ----------
    centres : (M, 3) float array
        Seed centres of every kept view in the world frame, metres (each the median of one
        segmented seed instance's stereo points).
    cloud : (P, 3) float array, optional
        The fused cloud's seed points (or the whole panicle cloud) on which the density is
        evaluated with ``config.density_on="cloud"``, as in the thesis; needed then, not used
        with ``"centres"``.
    views : (M,) array, optional
        The view of each centre (any labels). With it, sites that hold two centres of one view
        in ``config.split_share`` of their views are split in two (step 5); without, no split.
    config : CountConfig

    Returns
    -------
    SeedCount

    Examples
    --------
    >>> count_seeds(np.zeros((0, 3))).count
    0
    """
    centres = _as_points(centres, "centres")
    cloud = None if cloud is None else _as_points(cloud, "cloud")
    if not isinstance(config, CountConfig):
        raise ValueError(f"count_seeds: config must be a CountConfig, got {type(config).__name__}")
    if config.density_on == "cloud" and cloud is None:
        raise ValueError('count_seeds: density_on="cloud" needs the cloud (cloud=...)')
    if config.density_on == "centres":
        cloud = None
    if views is not None and len(np.asarray(views).reshape(-1)) != len(centres):
        raise ValueError(f"count_seeds: {len(centres)} centres but {len(np.asarray(views).reshape(-1))} view labels")
    labels = dbscan_labels(centres, eps=config.eps_m, min_samples=config.min_samples)
    clustered = labels >= 0
    kept, kept_labels = centres[clustered], labels[clustered]
    if cloud is None:
        points, point_cluster = kept, kept_labels
    else:
        points, point_cluster = _cloud_points(cloud, kept, kept_labels, config)
        if len(kept) and not len(points):  # a count of 0 from seeds that were found would be silently wrong
            raise ValueError(f"count_seeds: no cloud point lies within cloud_reach ({config.cloud_reach_m:g} m) of the "
                             f"{len(kept)} clustered seed centres; pass the seed cloud in the centres' frame, "
                             'or use density_on="centres"')
    density = seed_density(points, kept, point_labels=point_cluster, centre_labels=kept_labels, sigma=config.sigma_m)
    maxima = local_maxima(points, density, radius=config.nms_radius_m, labels=point_cluster)
    maxima = maxima[density[maxima] >= config.min_density]
    sites, site_cluster, site_density = points[maxima], point_cluster[maxima], density[maxima]
    kept_site = _nearest_site(kept, kept_labels, sites, site_cluster, config.seed_diameter)
    split = 0
    if views is not None and config.split_share is not None:
        sites, site_cluster, site_density, kept_site, split = _split_by_views(
            kept, kept_labels, np.asarray(views).reshape(-1)[clustered], sites, site_cluster, site_density, kept_site, config)
    centre_site = np.full(len(centres), -1, np.int64)
    centre_site[clustered] = kept_site
    return SeedCount(
        sites=sites, count=int(len(sites)), site_density=site_density, site_cluster=site_cluster.astype(np.int64),
        labels=labels, centre_site=centre_site, points=points, density=density,
        point_cluster=point_cluster.astype(np.int64), clusters=int(labels.max() + 1) if len(labels) else 0,
        config=config.resolved(), split=split,
    )


def _split_by_views(centres, labels, views, sites, site_cluster, site_density, centre_site, config: CountConfig):
    """Step 5: split each site that holds two centres of one view in ``split_share`` of its
    views into the 2-means of its centres (halves nearer than ``split_min_gap`` stay one site);
    the sites, clusters, densities, each centre's site and the number split."""
    assigned = np.flatnonzero(centre_site >= 0)
    if not len(assigned):
        return sites, site_cluster, site_density, centre_site, 0
    _, view_id = np.unique(views[assigned], return_inverse=True)
    pair, per_view = np.unique(np.stack([centre_site[assigned], view_id], axis=1), axis=0, return_counts=True)
    views_seen = np.bincount(pair[:, 0], minlength=len(sites))
    views_twice = np.bincount(pair[:, 0], weights=per_view >= 2, minlength=len(sites))
    to_split = np.flatnonzero((views_seen >= config.split_min_views) & (views_twice >= config.split_share * views_seen))
    new_sites, split_sites, centre_site = [], [], centre_site.copy()
    for site in to_split:
        members = np.flatnonzero(centre_site == site)
        first, second, in_second = _two_means(centres[members], _seed_to_seed_axis(centres[members], views[members]))
        if np.linalg.norm(second - first) < config.split_min_gap_m:
            continue
        sites[site] = first
        centre_site[members[in_second]] = len(sites) + len(new_sites)
        new_sites.append(second)
        split_sites.append(site)
    if not new_sites:
        return sites, site_cluster, site_density, centre_site, 0
    added, split_sites = np.asarray(new_sites), np.asarray(split_sites)
    sites = np.concatenate([sites, added])
    site_cluster = np.concatenate([site_cluster, site_cluster[split_sites]])
    changed = np.concatenate([split_sites, np.arange(len(sites) - len(added), len(sites))])
    site_density = np.concatenate([site_density, np.zeros(len(added))])
    site_density[changed] = seed_density(sites[changed], centres, sigma=config.sigma_m, point_labels=site_cluster[changed],
                                         centre_labels=labels)
    return sites, site_cluster, site_density, centre_site, int(len(added))


def _seed_to_seed_axis(points: np.ndarray, views: np.ndarray) -> np.ndarray:
    """Unit axis between two merged seeds: the main direction of the differences between the
    centres that one view gives (each such pair lies one on each seed)."""
    scatter = np.zeros((3, 3))
    for view in np.unique(views):
        own = points[views == view]
        for k in range(1, len(own)):
            difference = own[k] - own[0]
            scatter += np.outer(difference, difference)
    return np.linalg.eigh(scatter)[1][:, -1]


def _two_means(points: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two groups of ``points`` split along ``axis`` (Lloyd's 2-means in 1D, started at the
    middle of their range: deterministic); their means and which points form the second."""
    t = (points - points.mean(axis=0)) @ axis
    second = t > 0.5 * (t.min() + t.max())
    for _ in range(20):
        if second.all() or not second.any():
            break
        low, high = t[~second].mean(), t[second].mean()
        update = t > 0.5 * (low + high)
        if np.array_equal(update, second):
            break
        second = update
    if second.all() or not second.any():  # every point at one place: halves in input order
        second = np.arange(len(points)) >= len(points) // 2
    return points[~second].mean(axis=0), points[second].mean(axis=0), second


def dbscan_labels(points: np.ndarray, *, eps: float, min_samples: int) -> np.ndarray:
    """DBSCAN cluster of each point (-1: noise), by scikit-learn; empty input gives no labels.

    Examples
    --------
    >>> dbscan_labels(np.array([[0.0, 0, 0], [0.001, 0, 0], [1.0, 0, 0]]), eps=0.002, min_samples=2).tolist()
    [0, 0, -1]
    """
    points = _as_points(points, "points")
    if len(points) == 0:
        return np.zeros(0, np.int64)
    from sklearn.cluster import DBSCAN

    return DBSCAN(eps=float(eps), min_samples=int(min_samples)).fit_predict(points).astype(np.int64)


def seed_density(points: np.ndarray, centres: np.ndarray, *, sigma: float, point_labels: np.ndarray | None = None,
                 centre_labels: np.ndarray | None = None, chunk: int = 200_000) -> np.ndarray:
    """Sum of unit impulses at ``centres`` smoothed by a 3D Gaussian of ``sigma``, at ``points``.

    With labels, a point only sums the centres of its own cluster. Centres beyond 3 sigma add
    less than 0.011 each and are left out.

    Examples
    --------
    >>> float(seed_density(np.zeros((1, 3)), np.zeros((2, 3)), sigma=0.001)[0])
    2.0
    """
    from scipy.spatial import cKDTree

    points, centres = _as_points(points, "points"), _as_points(centres, "centres")
    density = np.zeros(len(points))
    if len(points) == 0 or len(centres) == 0:
        return density
    reach = 3.0 * sigma
    tree = cKDTree(centres)
    for start in range(0, len(points), chunk):
        block = points[start:start + chunk]
        pairs = cKDTree(block).sparse_distance_matrix(tree, reach, output_type="ndarray")  # keeps zero distances
        row, col, dist = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64), pairs["v"]
        if point_labels is not None and centre_labels is not None:
            keep = np.asarray(point_labels)[start + row] == np.asarray(centre_labels)[col]
            row, dist = row[keep], dist[keep]
        density[start:start + len(block)] = np.bincount(row, weights=np.exp(-0.5 * (dist / sigma) ** 2), minlength=len(block))
    return density


def local_maxima(points: np.ndarray, values: np.ndarray, *, radius: float, labels: np.ndarray | None = None) -> np.ndarray:
    """Indices of the points whose value is the largest of all points (of their label) within
    ``radius``: 3D non-maximum suppression. Equal values go to the lower index, so a plateau
    yields one maximum per ``radius``.

    Examples
    --------
    >>> pts = np.array([[0.0, 0, 0], [0.001, 0, 0], [0.01, 0, 0]])
    >>> local_maxima(pts, np.array([1.0, 2.0, 1.0]), radius=0.002).tolist()
    [1, 2]
    """
    from scipy.spatial import cKDTree

    points = _as_points(points, "points")
    values = np.asarray(values, dtype=float).reshape(-1)
    if len(values) != len(points):
        raise ValueError(f"local_maxima: {len(points)} points but {len(values)} values")
    if len(points) == 0:
        return np.zeros(0, np.int64)
    tree = cKDTree(points)
    pairs = tree.query_pairs(radius, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]  # i < j
    if labels is not None:
        labels = np.asarray(labels)
        same = labels[i] == labels[j]
        i, j = i[same], j[same]
    beaten = np.zeros(len(points), bool)
    # j loses to i when its value is not larger (ties go to the lower index i); i loses when j's is larger.
    beaten[j[values[i] >= values[j]]] = True
    beaten[i[values[j] > values[i]]] = True
    return np.flatnonzero(~beaten)


def _cloud_points(cloud: np.ndarray, centres: np.ndarray, labels: np.ndarray, config: CountConfig):
    """Cloud points near a clustered centre, voxel-thinned, each with its nearest centre's cluster."""
    from scipy.spatial import cKDTree

    from phenoskel.pointcloud.filters import voxel_indices

    if len(cloud) == 0 or len(centres) == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    distance, nearest = cKDTree(centres).query(cloud, k=1, distance_upper_bound=config.cloud_reach_m)
    near = np.isfinite(distance)
    cloud, cluster = cloud[near], labels[nearest[near]]
    if len(cloud) == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    # One point per voxel and cluster: the first in input order, so the thinning is deterministic.
    inverse, _ = voxel_indices(cloud, config.cloud_voxel_m)
    key = np.stack([inverse, cluster], axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    first.sort()
    return cloud[first], cluster[first]


def _nearest_site(centres: np.ndarray, labels: np.ndarray, sites: np.ndarray, site_cluster: np.ndarray, radius: float) -> np.ndarray:
    from scipy.spatial import cKDTree

    out = np.full(len(centres), -1, np.int64)
    if len(centres) == 0 or len(sites) == 0:
        return out
    distances, index = cKDTree(sites).query(centres, k=min(4, len(sites)), distance_upper_bound=radius)
    distances, index = distances.reshape(len(centres), -1), index.reshape(len(centres), -1)
    for column in range(index.shape[1]):  # nearest first: the first site of the centre's own cluster wins
        candidate = index[:, column]
        valid = np.isfinite(distances[:, column]) & (out < 0)
        valid[valid] &= site_cluster[candidate[valid]] == labels[valid]
        out[valid] = candidate[valid]
    return out


def _as_points(points, name: str) -> np.ndarray:
    array = np.asarray(points, dtype=np.float64)
    if array.size == 0:
        return np.zeros((0, 3))
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name} must be an (N, 3) array of points, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"{name} holds NaN or infinite coordinates")
    return array


def plot_counting(result: SeedCount, centres: np.ndarray, path: str | os.PathLike, *, cloud: np.ndarray | None = None,
                  truth: np.ndarray | None = None, zoom: float | None = None, title: str = "") -> os.PathLike:
    """Figures of the count like Fig. 3.7-3.9, as one PNG.

    Top row (Fig. 3.9, the whole panicle seen from the side, x-z): the cloud (or the centres
    without one), the seed centres from all views coloured by DBSCAN cluster (noise grey), and
    the seed sites (with the true seed centres as rings when ``truth`` is given). Bottom row
    (Fig. 3.8, a cube of side ``zoom``, default 8 seed diameters, round the densest site): the
    cloud points, the centres from the single views, the evaluation points coloured by density,
    and the chosen maxima in pink.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from phenoskel import atomic

    centres = _as_points(centres, "centres")
    cloud = None if cloud is None else _as_points(cloud, "cloud")
    diameter = float(result.config.get("seed_diameter", SEED_DIAMETER))
    zoom = 8 * diameter if zoom is None else zoom
    fig, axes = plt.subplots(2, 4, figsize=(16, 9.5))
    background = cloud if cloud is not None and len(cloud) else centres
    thin = background[:: max(1, len(background) // 60_000)]
    cluster_colours = plt.get_cmap("tab20")

    def side(ax, points, **kwargs):
        if len(points):
            ax.scatter(points[:, 0], points[:, 2], **kwargs)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")

    side(axes[0, 0], thin, s=0.2, c="0.4")
    axes[0, 0].set_title("cloud" if cloud is not None else "seed centres")
    noise = result.labels < 0
    side(axes[0, 1], centres[noise], s=0.3, c="0.75")
    side(axes[0, 1], centres[~noise], s=0.3, c=cluster_colours(result.labels[~noise] % 20))
    axes[0, 1].set_title(f"{len(centres)} seed centres, {result.clusters} DBSCAN clusters ({result.noise} noise)")
    side(axes[0, 2], result.sites, s=0.8, c="tab:red")
    axes[0, 2].set_title(f"{result.count} seed sites")
    if truth is not None:
        truth = _as_points(truth, "truth")
        side(axes[0, 3], truth, s=0.8, c="tab:blue", label=f"{len(truth)} true seeds")
        side(axes[0, 3], result.sites, s=0.4, c="tab:red", label=f"{result.count} sites")
        axes[0, 3].legend(loc="upper right", markerscale=8)
        axes[0, 3].set_title("sites over the true seed centres")
    else:
        axes[0, 3].axis("off")
    if result.count:
        centre = result.sites[int(np.argmax(result.site_density))]
        inside = lambda p: np.all(np.abs(p - centre) <= zoom / 2, axis=1) if len(p) else np.zeros(0, bool)  # noqa: E731
        local_cloud = (cloud if cloud is not None else centres)
        side(axes[1, 0], local_cloud[inside(local_cloud)], s=3, c="0.4")
        axes[1, 0].set_title("(a) seed points of the cluster" if cloud is not None else "(a) seed centres")
        side(axes[1, 1], centres[inside(centres)], s=6, c=cluster_colours(result.labels[inside(centres)] % 20))
        axes[1, 1].set_title("(b) seed centres of single views")
        local = inside(result.points)
        side(axes[1, 2], result.points[local], s=5, c=result.density[local], cmap="viridis")
        axes[1, 2].set_title("(c) points weighted by centre density")
        side(axes[1, 3], result.points[local], s=3, c="0.7")
        side(axes[1, 3], result.sites[inside(result.sites)], s=30, c="deeppink")
        axes[1, 3].set_title("(d) local maxima: the seeds")
    else:
        for ax in axes[1]:
            ax.axis("off")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return atomic.save_figure(fig, path, dpi=110)
