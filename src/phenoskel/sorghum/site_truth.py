"""Seed sites against the true seeds: detection precision and recall, and why seeds were missed.

Beyond the thesis, which could only compare totals (Sec. 3.6): with the generated panicles'
exact seeds (:class:`phenoskel.datasets.scan.PanicleGroundTruth`) every site of
:func:`phenoskel.sorghum.counting.count_seeds` is matched one-to-one to a true seed centre
within ``radius`` (greedy by distance, nearest pairs first), and every true seed left without a
site gets one cause, the first that applies:

- ``hidden``: no view sees it (its column of the truth's ``visible`` matrix, over the views
  used, is all False);
- ``never_segmented``: some view sees it but no detection (seed centre) comes from it;
- ``merged``: some of its detections were attributed to a site matched to another seed (two
  seeds counted as one);
- ``filtered``: all its detections were DBSCAN noise or fell below the density floor (seen
  from too few views);
- ``registration``: detected and clustered, but no site within ``radius`` (its detections
  scattered, or their site drifted off the seed).

Sites left without a seed are ``duplicate`` (a true seed within ``radius``, already matched: one
seed counted twice) or ``spurious`` (no true seed near).

Which true seed a detection comes from is ``detection_seed`` when the caller knows it (the
truth instance under the detected mask); otherwise the nearest true seed centre within
``radius`` of the detection's centre (-1 beyond).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from phenoskel.geometry import transform_points
from phenoskel.sorghum.counting import SEED_DIAMETER, SeedCount, _as_points

MISS_CAUSES = ("hidden", "never_segmented", "merged", "filtered", "registration")
FALSE_SITES = ("duplicate", "spurious")


@dataclass
class SiteTruth:
    """Detection scores of one panicle's seed sites.

    Attributes
    ----------
    seeds, visible_seeds, sites, matched : int
    precision : float, matched / sites (1 with no sites).
    recall : float, matched / seeds.
    visible_recall : float, matched visible seeds / visible seeds.
    misses : dict, true seeds without a site per cause (:data:`MISS_CAUSES`).
    false_sites : dict, sites without a seed per kind (:data:`FALSE_SITES`).
    site_seed : (K,) int, true seed matched to each site (-1 none).
    seed_site : (N,) int, site matched to each true seed (-1 none).
    seed_cause : (N,) object, the cause of each missed seed ("" when matched).
    radius : float, the matching radius, metres.
    """

    seeds: int
    visible_seeds: int
    sites: int
    matched: int
    precision: float
    recall: float
    visible_recall: float
    misses: dict
    false_sites: dict
    site_seed: np.ndarray = field(repr=False)
    seed_site: np.ndarray = field(repr=False)
    seed_cause: np.ndarray = field(repr=False)
    radius: float = 0.0

    def to_dict(self) -> dict:
        """Plain JSON numbers (no per-seed arrays)."""
        return {"seeds": self.seeds, "visible_seeds": self.visible_seeds, "sites": self.sites, "matched": self.matched,
                "precision": self.precision, "recall": self.recall, "visible_recall": self.visible_recall,
                "misses": dict(self.misses), "false_sites": dict(self.false_sites), "radius": self.radius}


def match_sites(sites: np.ndarray, seeds: np.ndarray, *, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one matching of sites to seed centres within ``radius``, nearest pairs first.

    Returns ``site_seed`` (K,) and ``seed_site`` (N,), -1 where unmatched.

    Examples
    --------
    >>> site_seed, seed_site = match_sites(np.array([[0.0, 0, 0], [0.0005, 0, 0]]), np.zeros((1, 3)), radius=0.001)
    >>> site_seed.tolist(), seed_site.tolist()
    ([0, -1], [0])
    """
    from scipy.spatial import cKDTree

    sites, seeds = _as_points(sites, "sites"), _as_points(seeds, "seeds")
    site_seed = np.full(len(sites), -1, np.int64)
    seed_site = np.full(len(seeds), -1, np.int64)
    if len(sites) == 0 or len(seeds) == 0:
        return site_seed, seed_site
    pairs = cKDTree(sites).sparse_distance_matrix(cKDTree(seeds), radius, output_type="ndarray")
    order = np.lexsort((pairs["j"], pairs["i"], pairs["v"]))  # by distance; ties by index: deterministic
    for i, j in zip(pairs["i"][order], pairs["j"][order]):
        if site_seed[i] < 0 and seed_site[j] < 0:
            site_seed[i], seed_site[j] = j, i
    return site_seed, seed_site


def site_truth(
    result: SeedCount,
    truth,
    centres: np.ndarray,
    *,
    detection_seed: np.ndarray | None = None,
    views=None,
    radius: float | None = None,
    gauge: np.ndarray | None = None,
) -> SiteTruth:
    """Match the sites of ``result`` to the true seeds and explain every miss.

    Parameters
    ----------
    result : SeedCount
        The count of ``centres``.
    truth : PanicleGroundTruth
        True seed centres and the ``visible`` (V, N) matrix.
    centres : (M, 3) float array
        The seed centres ``result`` counted.
    detection_seed : (M,) int array, optional
        True seed index of each centre (-1: a false detection); default: the nearest true
        seed within ``radius``.
    views : sequence of int, optional
        Rows of ``truth.visible`` the centres came from (the kept views); default all.
    radius : float, optional
        Matching radius, metres; default 0.6 x the count's seed diameter.
    gauge : (4, 4) float array, optional
        Rigid transform from the frame of the sites and centres to the truth's (for a
        reconstruction, :func:`phenoskel.sorghum.truth_checks.rigid_alignment` of the registered
        poses onto the true ones: registration fixes the views relative to each other, while the
        kinematic prior of the view that anchors them is itself millimetres off, more than the
        matching radius). Default: the frames are one.

    Returns
    -------
    SiteTruth
    """
    from scipy.spatial import cKDTree

    seeds = _as_points(truth.seed_centres, "truth.seed_centres")
    centres = _as_points(centres, "centres")
    sites = result.sites
    if gauge is not None:
        gauge = np.asarray(gauge, float)
        if gauge.shape != (4, 4):
            raise ValueError(f"site_truth: gauge must be a (4, 4) rigid transform, got shape {gauge.shape}")
        centres, sites = (transform_points(gauge, p) for p in (centres, sites.reshape(-1, 3)))
    if len(centres) != len(result.labels):
        raise ValueError(f"site_truth: {len(centres)} centres but the count has {len(result.labels)} labels")
    radius = 0.6 * float(result.config.get("seed_diameter", SEED_DIAMETER)) if radius is None else float(radius)
    if truth.visible is None:
        raise ValueError("site_truth: the ground truth has no visibility (render its views first)")
    visible = np.asarray(truth.visible, bool)
    visible = (visible if views is None else visible[list(views)]).any(axis=0)
    if detection_seed is None:
        detection_seed = np.full(len(centres), -1, np.int64)
        if len(centres) and len(seeds):
            distance, nearest = cKDTree(seeds).query(centres, k=1, distance_upper_bound=radius)
            detection_seed[np.isfinite(distance)] = nearest[np.isfinite(distance)]
    detection_seed = np.asarray(detection_seed, dtype=np.int64).reshape(-1)
    if len(detection_seed) != len(centres):
        raise ValueError(f"site_truth: {len(detection_seed)} detection seeds for {len(centres)} centres")
    site_seed, seed_site = match_sites(sites, seeds, radius=radius)
    n = len(seeds)
    real = detection_seed >= 0
    detected = np.bincount(detection_seed[real], minlength=n) > 0
    site = result.centre_site
    to_other = real & (site >= 0)
    to_other[to_other] &= (site_seed[site[to_other]] >= 0) & (site_seed[site[to_other]] != detection_seed[to_other])
    merged = np.bincount(detection_seed[to_other], minlength=n) > 0
    kept = real & (site >= 0)
    survived = np.bincount(detection_seed[kept], minlength=n) > 0
    cause = np.full(n, "", dtype=object)
    missed = seed_site < 0
    for name, where in (("hidden", ~visible), ("never_segmented", ~detected), ("merged", merged),
                        ("filtered", ~survived), ("registration", np.ones(n, bool))):
        pick = missed & (cause == "") & where
        cause[pick] = name
    unmatched = np.flatnonzero(site_seed < 0)
    duplicate = 0
    if len(unmatched) and n:
        distance, _ = cKDTree(seeds).query(sites[unmatched], k=1, distance_upper_bound=radius)
        duplicate = int(np.isfinite(distance).sum())
    matched = int((site_seed >= 0).sum())
    n_sites = int(len(sites))
    return SiteTruth(
        seeds=n, visible_seeds=int(visible.sum()), sites=n_sites, matched=matched,
        precision=matched / n_sites if n_sites else 1.0, recall=matched / n if n else 1.0,
        visible_recall=int((visible & ~missed).sum()) / int(visible.sum()) if visible.any() else 1.0,
        misses={name: int((cause == name).sum()) for name in MISS_CAUSES},
        false_sites={"duplicate": duplicate, "spurious": int(len(unmatched) - duplicate)},
        site_seed=site_seed, seed_site=seed_site, seed_cause=cause, radius=radius,
    )

