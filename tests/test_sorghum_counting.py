"""Tests of the 3D seed count (Sec. 3.3.3), site truth, the count regression (Sec. 3.6) and 2D vs 3D."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from phenoskel.sorghum.count_2d import (
    compare_2d_3d,
    panicle_counts_2d,
    quarter_views,
    result_entry,
    view_count_2d,
    whole_ring_counts_2d,
)
from phenoskel.sorghum.counting import CountConfig, count_seeds, dbscan_labels, local_maxima, plot_counting, seed_density
from phenoskel.sorghum.regression import (RegressionConfig, count_regression, cross_validate, fit_line, fit_linear, predict,
                                          r2_score, write_report)
from phenoskel.sorghum.site_truth import match_sites, site_truth
from phenoskel.sorghum.seed_size import SeedSizeConfig, seed_packing, seed_size, seed_volume_cm3

D = 0.0033  # seed diameter


def _views_of(seed: np.ndarray, n_views: int, rng, *, spread: float = 0.0003) -> np.ndarray:
    """Centres of one seed seen from ``n_views`` ring views: on its visible side (0.71 of the
    radius towards each camera, cameras over +-70 degrees round it) plus noise."""
    angles = np.linspace(-1.2, 1.2, n_views)
    towards = np.stack([np.cos(angles), np.sin(angles), np.zeros(n_views)], axis=1)
    return seed + 0.71 * (D / 2) * towards + rng.normal(0.0, spread, (n_views, 3))


def test_one_seed_seen_from_many_views_is_one_site():
    rng = np.random.default_rng(0)
    centres = _views_of(np.zeros(3), 40, rng)
    result = count_seeds(centres)
    assert result.count == 1 and result.clusters == 1 and result.noise == 0
    assert np.linalg.norm(result.sites[0]) < D  # on the seed
    assert (result.centre_site == 0).all()


def test_touching_seeds_are_counted_apart():
    rng = np.random.default_rng(1)
    seeds = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, D], [0.0, 0.0, 2 * D], [0.0, 0.0, 3 * D]])  # a touching row
    centres = np.vstack([_views_of(s, 25, rng) for s in seeds])
    for eps in (None, 2 * D):  # with the wider eps DBSCAN puts them in one cluster (Fig. 3.8a)
        result = count_seeds(centres, config=CountConfig(eps=eps))
        assert result.count == 4
        distance = np.linalg.norm(result.sites[:, None] - seeds[None], axis=2)
        assert sorted(distance.argmin(axis=1).tolist()) == [0, 1, 2, 3]
    assert result.clusters == 1 and result.sites_per_cluster().tolist() == [4]


def test_a_site_with_two_centres_in_its_views_is_split_in_two():
    rng = np.random.default_rng(5)
    seeds = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.4 * D]])  # nearer than the NMS radius: one site
    n = 16
    centres = np.vstack([_views_of(s, n, rng, spread=0.0001) for s in seeds])
    views = np.tile(np.arange(n), 2)  # every view sees both: two centres of one view at one site
    assert count_seeds(centres).count == 1  # without the views, the NMS merges them
    split = count_seeds(centres, views=views)
    assert split.count == 2 and split.split == 1 and split.summary()["split_sites"] == 1
    distance = np.linalg.norm(split.sites[:, None] - seeds[None], axis=2)
    assert sorted(distance.argmin(axis=1).tolist()) == [0, 1] and distance.min(axis=1).max() < 0.4 * D
    assert set(split.centre_site[:n]) != set(split.centre_site[n:])  # each seed's centres on its own site
    assert np.all(split.site_density > 0)
    assert count_seeds(centres, views=views, config=CountConfig(split_share=None)).count == 1
    # the same centres from disjoint views (each view sees one of the two): one seed seen from two sides
    assert count_seeds(centres, views=np.arange(2 * n)).count == 1
    # one seed segmented twice by every view: two centres of one view, but at one place
    twice = np.repeat(_views_of(np.zeros(3), n, rng, spread=0.00001), 2, axis=0)
    assert count_seeds(twice, views=np.repeat(np.arange(n), 2)).count == 1
    with pytest.raises(ValueError, match="32 centres but 3 view labels"):
        count_seeds(centres, views=np.arange(3))
    with pytest.raises(ValueError, match="split_share"):
        CountConfig(split_share=0.0)
    with pytest.raises(ValueError, match="split_min_views"):
        CountConfig(split_min_views=1)
    with pytest.raises(ValueError, match="split_min_gap"):
        CountConfig(split_min_gap=0.0)


def test_density_on_the_cloud_gives_the_same_count():
    rng = np.random.default_rng(2)
    seeds = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, D], [0.02, 0.0, 0.0]])
    centres = np.vstack([_views_of(s, 20, rng) for s in seeds])
    # the seed points: each seed's visible side, densely sampled
    u = rng.normal(size=(6000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[:, 0] = np.abs(u[:, 0])
    cloud = np.vstack([s + (D / 2) * u[k::3] for k, s in enumerate(seeds)])
    with_cloud = count_seeds(centres, cloud=cloud, config=CountConfig(density_on="cloud"))
    assert with_cloud.count == count_seeds(centres).count == 3
    on_centres = count_seeds(centres, cloud=cloud)  # the default evaluates on the centres, cloud or not
    assert np.array_equal(on_centres.points, count_seeds(centres).points)
    with pytest.raises(ValueError, match="needs the cloud"):
        count_seeds(centres, config=CountConfig(density_on="cloud"))
    for far in (np.zeros((0, 3)), cloud + 1.0):  # an empty cloud, or one in another frame
        with pytest.raises(ValueError, match="no cloud point"):
            count_seeds(centres, cloud=far, config=CountConfig(density_on="cloud"))
    assert len(with_cloud.points) < len(cloud)  # voxel-thinned
    nearest_cloud = np.min(np.linalg.norm(with_cloud.sites[:, None] - cloud[None], axis=2), axis=1)
    assert np.allclose(nearest_cloud, 0.0)  # sites are cloud points


@pytest.mark.parametrize("centres", [np.zeros((0, 3)), np.zeros(0), np.array([[0.0, 0.0, 0.0]])])
def test_empty_and_single_centre_count_nothing(centres):
    result = count_seeds(centres)
    assert result.count == 0 and result.sites.shape == (0, 3) and result.clusters == 0
    assert len(result.labels) == len(np.atleast_2d(centres)) if centres.size else len(result.labels) == 0


def test_all_noise_counts_nothing():
    centres = np.arange(30, dtype=float)[:, None] * np.array([[0.01, 0.0, 0.0]])  # 1 cm apart
    result = count_seeds(centres)
    assert result.count == 0 and result.noise == 30 and (result.centre_site == -1).all()
    assert dbscan_labels(centres, eps=0.02, min_samples=2).max() == 0  # one cluster when eps reaches


def test_single_centre_is_a_site_with_min_samples_1():
    result = count_seeds(np.zeros((1, 3)), config=CountConfig(min_samples=1, min_density=0.5))
    assert result.count == 1 and result.labels.tolist() == [0]


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        count_seeds(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="NaN"):
        count_seeds(np.array([[0.0, np.nan, 0.0]]))
    with pytest.raises(ValueError, match="eps"):
        CountConfig(eps=-1.0)
    with pytest.raises(ValueError, match="min_samples"):
        CountConfig(min_samples=0)
    with pytest.raises(ValueError, match="density_on"):
        CountConfig(density_on="sites")


def test_defaults_follow_the_seed_size():
    small, large = CountConfig(seed_diameter=0.002), CountConfig(seed_diameter=0.004)
    assert large.eps_m == 2 * small.eps_m and large.sigma_m == 2 * small.sigma_m
    assert large.nms_radius_m == 2 * small.nms_radius_m
    assert CountConfig(sigma=0.001).sigma_m == 0.001
    assert CountConfig.from_dict(CountConfig(min_samples=4).to_dict()) == CountConfig(min_samples=4)


def test_density_and_maxima_by_hand():
    centres = np.array([[0.0, 0, 0], [0.001, 0, 0]])
    density = seed_density(np.array([[0.0005, 0, 0]]), centres, sigma=0.001)
    assert density[0] == pytest.approx(2 * np.exp(-0.125))
    labelled = seed_density(np.zeros((1, 3)), centres, sigma=0.001, point_labels=np.array([1]), centre_labels=np.array([0, 1]))
    assert labelled[0] == pytest.approx(np.exp(-0.5))  # only its own cluster's centre
    plateau = np.array([[0.0, 0, 0], [0.0005, 0, 0], [0.001, 0, 0]])
    assert local_maxima(plateau, np.ones(3), radius=0.002).tolist() == [0]  # ties: the lower index
    assert local_maxima(plateau, np.ones(3), radius=0.002, labels=np.array([0, 1, 1])).tolist() == [0, 1]


def test_plot_counting_writes_a_figure(tmp_path):
    rng = np.random.default_rng(3)
    seeds = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, D]])
    centres = np.vstack([_views_of(s, 10, rng) for s in seeds])
    path = plot_counting(count_seeds(centres), centres, tmp_path / "count.png", truth=seeds, title="two seeds")
    assert path.is_file() and path.stat().st_size > 10_000
    assert plot_counting(count_seeds(np.zeros((0, 3))), np.zeros((0, 3)), tmp_path / "empty.png").is_file()


# --- site truth ---------------------------------------------------------------------------

def test_site_matching_and_miss_causes():
    rng = np.random.default_rng(4)
    seeds = np.array([
        [0.0, 0.0, 0.0],  # 0: counted
        [0.05, 0.0, 0.0],  # 1: hidden
        [0.10, 0.0, 0.0],  # 2: visible, never segmented
        [0.0, 0.0, 0.0008],  # 3: merged into seed 0's site
        [0.15, 0.0, 0.0],  # 4: its detections landed 4 mm off (registration)
        [0.20, 0.0, 0.0],  # 5: seen once (filtered as noise)
    ])
    visible = np.ones((3, len(seeds)), bool)
    visible[:, 1] = False
    truth = SimpleNamespace(seed_centres=seeds, visible=visible)
    parts = [_views_of(seeds[0], 20, rng, spread=0.0001), _views_of(seeds[3], 6, rng, spread=0.0001),
             _views_of(seeds[4] + [0.0, 0.0, 0.004], 20, rng, spread=0.0001), seeds[5][None]]
    centres = np.vstack(parts)
    owner = np.concatenate([np.full(20, 0), np.full(6, 3), np.full(20, 4), [5]])
    result = count_seeds(centres)
    assert result.count == 2
    scores = site_truth(result, truth, centres, detection_seed=owner)
    assert scores.matched == 1 and scores.sites == 2 and scores.precision == 0.5
    assert scores.seed_cause.tolist() == ["", "hidden", "never_segmented", "merged", "registration", "filtered"]
    assert scores.misses == {"hidden": 1, "never_segmented": 1, "merged": 1, "filtered": 1, "registration": 1}
    assert scores.false_sites == {"duplicate": 0, "spurious": 1}
    assert scores.visible_seeds == 5 and scores.visible_recall == pytest.approx(1 / 5)
    # a reconstruction one rigid motion away from the truth (its anchor's prior was off): the gauge undoes it
    from phenoskel.geometry import invert_pose, make_pose, rotation_from_axis_angle, transform_points

    motion = make_pose(rotation_from_axis_angle([0.0, 0.0, 0.01]), [0.004, -0.003, 0.002])
    moved = transform_points(motion, centres)
    moved_result = count_seeds(moved)
    assert site_truth(moved_result, truth, moved, detection_seed=owner).matched == 0
    aligned = site_truth(moved_result, truth, moved, detection_seed=owner, gauge=invert_pose(motion))
    assert aligned.seed_cause.tolist() == scores.seed_cause.tolist() and aligned.precision == scores.precision
    with pytest.raises(ValueError, match="gauge"):
        site_truth(result, truth, centres, detection_seed=owner, gauge=np.eye(3))
    assert scores.recall == pytest.approx(1 / 6) and set(scores.to_dict()) >= {"precision", "misses"}


def test_match_sites_is_one_to_one_nearest_first():
    sites = np.array([[0.0, 0, 0], [0.0004, 0, 0], [0.01, 0, 0]])
    seeds = np.array([[0.0003, 0, 0], [0.0, 0, 0]])
    site_seed, seed_site = match_sites(sites, seeds, radius=0.001)
    assert site_seed.tolist() == [1, 0, -1] and seed_site.tolist() == [1, 0]
    assert match_sites(np.zeros((0, 3)), seeds, radius=0.001)[1].tolist() == [-1, -1]


def test_duplicate_sites_are_named():
    truth = SimpleNamespace(seed_centres=np.zeros((1, 3)), visible=np.ones((1, 1), bool))
    rng = np.random.default_rng(5)
    centres = np.vstack([rng.normal(0, 0.0001, (10, 3)), rng.normal(0, 0.0001, (10, 3)) + [0.0012, 0, 0]])
    result = count_seeds(centres, config=CountConfig(nms_radius=0.0005))
    assert result.count == 2
    scores = site_truth(result, truth, centres, radius=0.002)
    assert scores.false_sites == {"duplicate": 1, "spurious": 0} and scores.matched == 1


# --- regression (Sec. 3.6) ---------------------------------------------------------------

def test_fit_line_and_r2_by_hand():
    x, y = np.array([1.0, 2.0, 3.0, 4.0]), np.array([2.0, 4.0, 5.0, 4.0])
    slope, intercept, r2 = fit_line(x, y)
    # by hand: mean x 2.5, mean y 3.75, Sxy = 3.5, Sxx = 5 -> slope 0.7, intercept 2.0;
    # residuals -0.7, 0.6, 0.9, -0.8: SS_res 2.3, SS_tot 4.75
    assert (slope, intercept) == (pytest.approx(0.7), pytest.approx(2.0))
    assert r2 == pytest.approx(1 - 2.3 / 4.75)
    assert r2_score(np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.0, 4.0])) == pytest.approx(0.5)


def test_cross_validation_on_an_exact_line():
    x = np.arange(20, dtype=float)
    scores = cross_validate(x, 3 * x + 5, config=RegressionConfig(repeats=10))
    assert scores.r2_fit == pytest.approx(1.0) and np.allclose(scores.r2, 1.0) and np.allclose(scores.rmse, 0.0, atol=1e-9)
    assert scores.summary()["splits"] == 10 and scores.slope == pytest.approx(3.0)
    noisy = cross_validate(x, 3 * x + 5 + np.tile([1.0, -1.0], 10), config=RegressionConfig(repeats=3, seed=1))
    assert 0.9 < noisy.r2_fit < 1 and np.all(noisy.rmse > 0.5)


def _table(n: int, rng=None) -> pd.DataFrame:
    rng = np.random.default_rng(0) if rng is None else rng
    truth = rng.integers(1000, 4000, n).astype(float)
    return pd.DataFrame({"scan": [f"panicle_{i:04d}" for i in range(n)], "status": "ok",
                         "seed_count": np.round(0.85 * truth + rng.normal(0, 30, n)),
                         "truth.seed_count": truth, "truth.seed_weight_g": truth * 0.027 + rng.normal(0, 2, n)})


def test_regression_refuses_too_few_rows_missing_columns_and_zero_counts():
    with pytest.raises(ValueError, match=r"3 panicles are too few for a 75/25 split \(at least 13"):
        count_regression(_table(3))
    assert RegressionConfig().min_rows() == 13
    count_regression(_table(13))  # the smallest table that splits
    with pytest.raises(ValueError, match="no column.*truth.seed_count"):
        count_regression(_table(20).drop(columns=["truth.seed_count"]))
    zero = _table(20)
    zero.loc[4, "seed_count"] = 0
    with pytest.raises(ValueError, match="1 panicle.*no seed found.*panicle_0004"):
        count_regression(zero)


def test_regression_leaves_out_failed_rows_and_scores_both_targets():
    table = _table(30)
    table.loc[2, "status"] = "failed"
    table.loc[5, "truth.seed_weight_g"] = np.nan
    report = count_regression(table)
    assert report.rows_dropped == ["panicle_0002"] and len(report.rows_used) == 29
    assert report.count.r2_fit > 0.95 and len(report.weight.x) == 28
    assert report.to_dict()["count"]["splits"] == 10


def test_seed_volume_explains_the_weight_of_lines_with_other_seed_sizes(tmp_path):
    rng = np.random.default_rng(3)
    table = _table(30, rng)
    diameter = rng.choice([0.0028, 0.0034], 30)  # two lines: seed mass ~ diameter^3
    table["truth.seed_weight_g"] = table["truth.seed_count"] * 1.3 * np.pi / 6 * (100 * diameter) ** 3
    table["seed_volume_cm3"] = [seed_volume_cm3(c, d) for c, d in zip(table["seed_count"], diameter)]
    table.loc[7, "seed_volume_cm3"] = np.nan  # no seed size: left out of that fit only
    report = count_regression(table)
    assert len(report.weight.x) == 30 and len(report.weight_volume.x) == 29
    assert report.weight_volume.r2_fit > 0.98 > report.weight.r2_fit
    summary = write_report(table, tmp_path)
    assert summary["weight_volume"]["name"] == "seed volume vs seed weight"
    assert (tmp_path / "weight_volume_fit.png").is_file() and len(pd.read_csv(tmp_path / "regression.csv")) == 3
    assert count_regression(table.drop(columns=["seed_volume_cm3"])).weight_volume is None
    table["seed_volume_cm3"] = np.nan  # a table of runs that predate the seed size: the other fits stand
    report = count_regression(table)
    assert report.weight_volume is None and report.weight is not None


def test_fit_linear_by_hand_and_refuses_what_does_not_determine_it():
    x = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [2.0, 1.0], [1.0, 2.0]])
    coefficients, intercept, r2 = fit_linear(x, x @ [3.0, -2.0] + 1.0)
    assert np.allclose(coefficients, [3.0, -2.0]) and intercept == pytest.approx(1.0) and r2 == pytest.approx(1.0)
    with pytest.raises(ValueError, match="do not determine 2 coefficient"):
        fit_linear(np.column_stack([x[:, 0], 2 * x[:, 0]]), x[:, 1])  # one predictor twice
    with pytest.raises(ValueError, match="do not determine"):
        fit_linear(x[:2], [1.0, 2.0])  # 2 rows, 3 unknowns
    with pytest.raises(ValueError, match="5 predictor rows but 4 targets"):
        fit_linear(x, [1.0, 2.0, 3.0, 4.0])


def test_packing_corrects_the_count_for_hidden_seeds(tmp_path):
    rng = np.random.default_rng(4)
    table = _table(30, rng)
    packing = rng.uniform(0.01, 0.2, 30)  # denser heads hide more of their seeds
    table["seed_packing"] = packing
    table["seed_count"] = np.round(table["truth.seed_count"] / (1.0 + 2.0 * packing))
    report = count_regression(table)
    assert report.count_packing.x.shape == (30, 2) and len(report.count_packing.coefficients) == 2
    assert report.count_packing.r2_fit > 0.99 > report.count.r2_fit
    assert report.count_packing.r2.mean() > report.count.r2.mean()
    assert np.allclose(report.count_packing.predict(report.count_packing.x), table["truth.seed_count"], rtol=0.02)
    assert report.weight_volume_packing is None  # no seed volume in the table
    summary = write_report(table, tmp_path)
    assert summary["count_packing"]["name"] == "count and packing vs true count"
    assert (tmp_path / "count_packing_fit.png").is_file()
    table.loc[:20, "seed_packing"] = np.nan  # 9 rows with a packing: too few for that fit, the others stand
    assert count_regression(table).count_packing is None


def test_predict_takes_the_corrected_fit_where_a_row_has_its_columns():
    rng = np.random.default_rng(6)
    table = _table(30, rng)
    table["seed_packing"] = rng.uniform(0.01, 0.2, 30)
    table["seed_count"] = np.round(table["truth.seed_count"] / (1.0 + 2.0 * table["seed_packing"]))
    report = count_regression(table)
    other = _table(6, np.random.default_rng(7)).drop(columns=["truth.seed_count", "truth.seed_weight_g"])
    other["seed_packing"] = [0.05, 0.1, np.nan, 0.15, 0.1, 0.1]  # row 2: no packing (sites in a plane)
    other.loc[4, "status"] = "failed"
    other.loc[5, "seed_count"] = np.nan
    other.loc[3, "seed_count"] = np.inf  # not a count: no prediction
    predicted = predict(report, other)
    assert predicted["scan"].tolist() == other["scan"].tolist()
    expected = other["seed_count"] * (1.0 + 2.0 * other["seed_packing"])
    np.testing.assert_allclose(predicted["predicted_seed_count"][[0, 1]], expected[[0, 1]], rtol=0.02)
    assert predicted["count_fit"].tolist()[:3] == ["count and packing vs true count"] * 2 + ["count vs true count"]
    assert predicted["predicted_seed_count"][[3, 4, 5]].isna().all() and predicted["count_fit"][4] == ""
    assert predicted["weight_fit"][0] == "count vs seed weight"  # no seed volume in the tables
    with pytest.raises(ValueError, match="other.csv: no column seed_count"):
        predict(report, other.drop(columns=["seed_count"]), where="other.csv")


def test_seed_packing_of_sites():
    cube = np.array([[x, y, z] for x in (0, 0.01) for y in (0, 0.01) for z in (0, 0.01)])
    assert seed_packing(cube, diameter=0.002, count=8) == pytest.approx(8 * np.pi / 6 * 0.002 ** 3 / 1e-6)
    assert np.isnan(seed_packing(cube[:3], diameter=0.002, count=3))  # no volume from 3 sites
    assert np.isnan(seed_packing(cube[cube[:, 2] == 0], diameter=0.002, count=4))  # all in one plane
    assert np.isnan(seed_packing(np.zeros((0, 3)), diameter=0.002, count=0))
    flat = cube * [1.0, 1.0, 0.002]  # 20 micrometres thick: a volume to Qhull, none to seeds
    assert np.isnan(seed_packing(flat, diameter=0.002, count=8))
    assert np.isnan(seed_packing(cube, diameter=float("nan"), count=8))


def test_seed_size_takes_an_upper_quantile_and_refuses_a_bad_one():
    size = seed_size([np.array([0.003, np.nan, 0.0]), np.zeros(0), np.array([0.002, 0.004])])
    assert size.seeds == 3 and size.diameter == pytest.approx(0.0035)  # quantile 0.75 of 2, 3, 4 mm
    assert seed_size([np.zeros(0)]).summary() == {"diameter_mm": None, "seeds": 0, "quantile": 0.75}
    assert seed_size([np.array([0.002, 0.004])], config=SeedSizeConfig(quantile=1.0)).diameter == pytest.approx(0.004)
    assert seed_volume_cm3(6 / np.pi, 0.01) == pytest.approx(1.0)  # 6/pi spheres of 1 cm
    with pytest.raises(ValueError, match="quantile"):
        SeedSizeConfig(quantile=0)


# --- 2D vs 3D (Sec. 3.6.1) ---------------------------------------------------------------

def test_view_count_and_quarter_views():
    labels = np.zeros((20, 30), np.uint16)
    labels[5:8, 5:8], labels[10:12, 20:22], labels[15, 3] = 1, 2, 3
    assert view_count_2d(labels) == (3, True) and view_count_2d(labels, min_pixels=2) == (2, True)
    labels[0, 10] = 4  # one seed on the top edge: a stray detection, the head is whole
    assert view_count_2d(labels) == (4, True) and view_count_2d(labels, max_edge_seeds=0) == (4, False)
    labels[19, 25] = 5  # two seeds on the edges: the head is cut by the image
    assert view_count_2d(labels) == (5, False)
    names = [f"lower_{k:03d}" for k in range(44)] + [f"upper_{k:03d}" for k in range(44)]
    assert quarter_views(names) == ["lower_000", "lower_011", "lower_022", "lower_033"]
    with pytest.raises(ValueError, match="at least 4"):
        quarter_views(["lower_000", "upper_000"])
    counts = panicle_counts_2d([labels] * 4, quarter_views(names))
    entry = result_entry(counts)
    assert entry["count_2d_0"] == 5 and entry["count_2d_whole"] is False and entry["count_2d_views"].startswith("lower_000,")


def test_whole_ring_counts_take_the_ring_that_frames_the_head():
    whole = np.zeros((20, 30), np.uint16)
    whole[5:8, 5:8], whole[10:12, 20:22] = 1, 2
    cut = whole.copy()
    cut[0, 10], cut[0, 20] = 3, 4  # the lower ring's view cuts the top of the head
    lower = {f"lower_{k:03d}": cut for k in range(8)}
    upper = {f"upper_{k:03d}": whole for k in range(8)}
    counts = whole_ring_counts_2d({**lower, **upper})
    assert counts.views == ["upper_000", "upper_002", "upper_004", "upper_006"] and counts.whole_in_four
    assert counts.counts.tolist() == [2, 2, 2, 2]
    both_whole = whole_ring_counts_2d({**{n: whole for n in lower}, **upper})
    assert both_whole.views[0] == "lower_000"  # the first ring of RINGS wins a tie
    neither = whole_ring_counts_2d({**lower, **{n: cut for n in upper}})
    assert neither.views[0] == "lower_000" and not neither.whole_in_four and neither.counts.tolist() == [4] * 4
    assert whole_ring_counts_2d({"lower_000": whole, "upper_000": whole}) is None  # no ring has four views
    assert whole_ring_counts_2d({}) is None


def test_2d_vs_3d_comparison_and_report(tmp_path):
    rng = np.random.default_rng(6)
    table = _table(40, rng)
    share = rng.uniform(0.15, 0.35, (40, 4))  # what one side shows varies from view to view
    for k in range(4):
        table[f"count_2d_{k}"] = np.round(share[:, k] * table["truth.seed_count"])
    table["count_2d_whole"] = [i % 3 != 0 for i in range(40)]
    comparison = compare_2d_3d(table)
    assert len(comparison.panicles) == 26 and len(comparison.left_out) == 14
    assert comparison.r2_gain > 0.25 and comparison.spread.shape == (26,) and (comparison.spread > 0).all()
    summary = write_report(table, tmp_path)
    assert summary["count_2d"]["panicles"] == 26
    assert {p.name for p in tmp_path.iterdir()} == {"regression.json", "regression.csv", "count_fit.png", "weight_fit.png",
                                                   "count_2d_vs_3d.png", "count_2d_spread.png"}
    assert len(pd.read_csv(tmp_path / "regression.csv")) == 5


def test_cli_regress(tmp_path):
    from typer.testing import CliRunner

    from phenoskel.cli import app

    path = tmp_path / "counts.csv"
    _table(20).to_csv(path, index=False)
    result = CliRunner().invoke(app, ["sorghum", "regress", str(path), "--out", str(tmp_path / "report")])
    assert result.exit_code == 0, result.output
    assert "count vs true count: 20 panicles" in result.output and "2D vs 3D: skipped" in result.output
    assert (tmp_path / "report" / "regression.json").is_file()
    other = tmp_path / "other.csv"
    _table(5).drop(columns=["truth.seed_count"]).to_csv(other, index=False)
    predicted = CliRunner().invoke(app, ["sorghum", "regress", str(path), "--out", str(tmp_path / "report2"), "--predict", str(other)])
    assert predicted.exit_code == 0, predicted.output
    assert "predictions for 5 panicles" in predicted.output
    assert len(pd.read_csv(tmp_path / "report2" / "predictions.csv")) == 5
    _table(3).to_csv(path, index=False)
    refused = CliRunner().invoke(app, ["sorghum", "regress", str(path), "--out", str(tmp_path / "report")])
    assert refused.exit_code == 2 and "too few" in refused.output and "Traceback" not in refused.output
