"""Sorghum seed instances: decoding, tile merge, metrics, baseline (hand-made ellipses)."""

import numpy as np
import pytest
from skimage.draw import ellipse

from phenoskel.sorghum.seed_baseline import BaselineConfig, segment_seeds_classical
from phenoskel.sorghum.seed_data import SeedImage, check_instances, held_out_split, spread_over_species
from phenoskel.sorghum.seed_decode import BOUNDARY, SEED, DecodeConfig, SeedInstances, decode_seeds, seed_targets
from phenoskel.sorghum.seed_metrics import match_instances, reliability_table, seed_scores, touching_seeds
from phenoskel.sorghum.seed_tiles import TileConfig, merge_tile_instances, tile_origins


def draw(shape, ellipses):
    """Instance map of ellipses (row, col, semi-axis r, semi-axis c), drawn in order, ids 1..n."""
    out = np.zeros(shape, np.int32)
    for i, (r, c, a, b) in enumerate(ellipses, start=1):
        out[ellipse(r, c, a, b, shape=shape)] = i
    return out


def perfect_maps(instances):
    classes, distance = seed_targets(instances)
    return np.stack([classes == k for k in range(3)]).astype(np.float32), distance


def same_partition(a, b):
    """True when two instance maps have the same masks (ids may differ)."""
    if not np.array_equal(a > 0, b > 0):
        return False
    pairs = np.unique(np.stack([a[a > 0], b[b > 0]]), axis=1)
    return len(np.unique(pairs[0])) == len(np.unique(pairs[1])) == pairs.shape[1]


# --- targets and decoding -------------------------------------------------------------------


def test_targets_mark_contact_lines_and_normalise_distance_per_seed():
    inst = draw((30, 60), [(15, 14, 6, 9), (15, 31, 6, 9), (15, 50, 3, 4)])
    classes, distance = seed_targets(inst)
    # the contact between seeds 1 and 2 is boundary on both sides
    contact = (inst[:, :-1] == 1) & (inst[:, 1:] == 2)
    assert contact.any() and (classes[:, :-1][contact] == BOUNDARY).all() and (classes[:, 1:][contact] == BOUNDARY).all()
    assert (classes[inst == 0] == 0).all() and (classes[15, 14] == SEED)
    for i in (1, 2, 3):  # every seed, small or large, peaks at exactly 1
        assert distance[inst == i].max() == pytest.approx(1.0)
    assert (distance[inst == 0] == 0).all() and distance.min() >= 0


@pytest.mark.parametrize(
    "ellipses",
    [
        [(15, 14, 6, 9), (15, 31, 6, 9)],  # two touching side by side
        [(20, 14, 6, 9), (20, 31, 7, 8), (9, 23, 5, 8)],  # three touching in a triangle
        [(15, 15, 7, 10), (15, 28, 7, 10)],  # overlapping: the second hides part of the first
    ],
)
def test_decode_separates_touching_ellipses(ellipses):
    inst = draw((32, 48), ellipses)
    probabilities, distance = perfect_maps(inst)
    decoded = decode_seeds(probabilities, distance)
    assert decoded.count == len(ellipses)
    assert same_partition(inst, decoded.labels)
    assert np.allclose(decoded.confidence, 1.0)


def test_decode_needs_the_markers_not_just_the_mask():
    # the same two seeds as one foreground blob: connected components would give one seed
    inst = draw((30, 48), [(15, 14, 6, 9), (15, 31, 6, 9)])
    probabilities, distance = perfect_maps(inst)
    from scipy import ndimage

    assert ndimage.label(inst > 0)[1] == 1
    assert decode_seeds(probabilities, distance).count == 2


def test_small_pieces_join_the_seed_they_touch_and_isolated_ones_stay():
    from phenoskel.sorghum.seed_decode import _absorb_small

    labels = np.zeros((20, 40), np.int32)
    labels[5:15, 5:15] = 1  # a seed, 100 px
    labels[5:15, 15:18] = 2  # a 30 px rim piece beside it
    labels[5:10, 30:36] = 3  # a 30 px mask on its own
    out = _absorb_small(labels, 40)
    assert (out[5:15, 5:18] == 1).all() and (out == 2).sum() == 0 and (out == 3).sum() == 30
    assert np.array_equal(_absorb_small(labels, 10), labels)


def test_decode_empty_and_single_pixel():
    empty = np.zeros((3, 20, 25), np.float32)
    empty[0] = 1
    out = decode_seeds(empty, np.zeros((20, 25)))
    assert out.count == 0 and out.labels.shape == (20, 25) and out.records() == []
    inst = np.zeros((20, 25), np.int32)
    inst[7, 9] = 1
    probabilities, distance = perfect_maps(inst)
    assert decode_seeds(probabilities, distance).count == 0  # below min_area: noise
    one = decode_seeds(probabilities, distance, config=DecodeConfig(min_area=1))
    assert one.count == 1 and one.labels[7, 9] == 1 and one.records()[0]["area"] == 1


def test_decode_gives_low_confidence_to_uncertain_seeds_and_checks_shapes():
    inst = draw((30, 48), [(15, 14, 6, 9), (15, 31, 6, 9)])
    probabilities, distance = perfect_maps(inst)
    probabilities[:, :, 24:] *= 0.6  # the right seed is less certain...
    probabilities[0, :, 24:] += 0.4
    distance[:, 24:] *= 0.6  # ...and its centre weaker
    out = decode_seeds(probabilities, distance)
    right = out.labels[15, 31]
    left = out.labels[15, 14]
    assert out.confidence[right - 1] < out.confidence[left - 1] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="probabilities"):
        decode_seeds(probabilities[:2], distance)
    with pytest.raises(ValueError, match="distance shape"):
        decode_seeds(probabilities, distance[:5])


def test_calibration_maps_confidence_monotonically_and_is_fitted_from_outcomes():
    from phenoskel.sorghum.seed_decode import calibrate
    from phenoskel.sorghum.seed_metrics import fit_calibration

    c = np.linspace(0.05, 0.95, 7)
    assert np.allclose(calibrate(c, (1.0, 0.0)), c)
    assert np.all(np.diff(calibrate(c, (3.0, -1.0))) > 0)
    rng = np.random.default_rng(1)
    raw = rng.uniform(0.5, 1.0, 2000)  # over-confident: true rate is 2 * raw - 1
    outcome = rng.random(2000) < 2 * raw - 1
    fitted = calibrate(raw, fit_calibration(raw, outcome))
    _, ece_raw = reliability_table(raw, outcome)
    _, ece_fit = reliability_table(fitted, outcome)
    assert ece_fit < ece_raw / 3
    assert fit_calibration(raw, np.ones(2000, bool)) is None
    inst = draw((30, 48), [(15, 14, 6, 9), (15, 31, 6, 9)])
    probabilities, distance = perfect_maps(inst)
    assert np.allclose(decode_seeds(probabilities, distance, config=DecodeConfig(calibration=[2.0, -3.0])).confidence, calibrate(np.ones(2), (2, -3)))
    with pytest.raises(ValueError, match="calibration"):
        DecodeConfig(calibration=(1.0, float("nan")))


# --- tiles ----------------------------------------------------------------------------------


def test_tile_origins_cover_the_image_with_the_thesis_tiles():
    rows, cols = tile_origins(1080, 90, 30), tile_origins(1440, 120, 30)
    assert rows[0] == 0 and rows[-1] == 1080 - 90 and cols[-1] == 1440 - 120
    assert max(np.diff(cols)) == 90 and max(np.diff(rows)) == 60


def _tile_view(inst, y0, x0, h, w, conf):
    """The seeds of ``inst`` as a tile at (y0, x0) sees them, renumbered, with confidences."""
    from skimage.segmentation import relabel_sequential

    crop = relabel_sequential(inst[y0 : y0 + h, x0 : x0 + w])[0].astype(np.int32)
    return (y0, x0, SeedInstances(crop, np.full(int(crop.max()), conf)))


def test_merge_joins_the_same_seed_seen_by_two_tiles():
    inst = draw((40, 70), [(20, 20, 6, 9), (20, 37, 6, 8), (20, 55, 6, 8)])
    tiles = [_tile_view(inst, 0, 0, 40, 46, 0.9), _tile_view(inst, 0, 26, 40, 44, 0.8)]
    merged = merge_tile_instances(inst.shape, tiles)
    assert merged.count == 3 and same_partition(inst, merged.labels)


def test_merge_keeps_the_higher_confidence_of_conflicting_masks():
    a = np.zeros((20, 20), np.int32)
    a[5:15, 2:10] = 1  # 80 px
    b = np.zeros((20, 20), np.int32)
    b[5:15, 6:18] = 1  # 120 px, overlaps a in 40 px: IoU 0.25 < 0.5, 50 % of a -> conflict
    for conf_a, conf_b, winner in ((0.9, 0.5, 80), (0.4, 0.7, 120)):
        merged = merge_tile_instances((20, 20), [(0, 0, SeedInstances(a, np.array([conf_a]))), (0, 0, SeedInstances(b, np.array([conf_b])))])
        assert merged.count == 1 and (merged.labels > 0).sum() == winner
        assert merged.confidence[0] == max(conf_a, conf_b)


def test_merge_of_masks_with_high_iou_is_their_union_and_small_overlaps_are_split():
    a = np.zeros((20, 20), np.int32)
    a[5:15, 2:12] = 1
    b = np.zeros((20, 20), np.int32)
    b[5:15, 3:13] = 1  # IoU 90/110 > 0.5
    merged = merge_tile_instances((20, 20), [(0, 0, SeedInstances(a, np.array([0.9]))), (0, 0, SeedInstances(b, np.array([0.8])))])
    assert merged.count == 1 and (merged.labels > 0).sum() == 110
    c = np.zeros((20, 20), np.int32)
    c[5:15, 11:19] = 1  # touches a along one column: 10 px of 80 = 12.5 % < conflict_overlap
    merged = merge_tile_instances((20, 20), [(0, 0, SeedInstances(a, np.array([0.9]))), (0, 0, SeedInstances(c, np.array([0.8])))])
    assert merged.count == 2 and (merged.labels == 1).sum() == 100 and (merged.labels == 2).sum() == 70


def test_merge_prefers_the_whole_seed_over_its_cut_part_and_checks_tiles():
    inst = draw((30, 60), [(15, 28, 6, 9)])
    cut = _tile_view(inst, 0, 0, 30, 25, 0.95)  # sees the seed's left part only, at its inner edge
    whole = _tile_view(inst, 0, 10, 30, 50, 0.7)
    merged = merge_tile_instances(inst.shape, [cut, whole], config=TileConfig(edge_penalty=0.5))
    assert merged.count == 1 and np.array_equal(merged.labels > 0, inst > 0)
    assert merged.confidence[0] == pytest.approx(0.7)
    assert merge_tile_instances((5, 5), []).count == 0
    with pytest.raises(ValueError, match="does not fit"):
        merge_tile_instances((10, 10), [(5, 5, SeedInstances(np.zeros((8, 8), np.int32), np.zeros(0)))])


def test_tiled_and_whole_image_prediction_agree_on_shape():
    import torch

    from phenoskel.segmentation.models import build_model
    from phenoskel.sorghum.seed_tiles import predict_seeds

    torch.manual_seed(0)
    model = build_model("seed_unet", 4, width=2, depth=2).eval()
    image = np.zeros((100, 130, 3), np.uint8)
    for mode in ("tiles", "whole"):
        out = predict_seeds(model, image, mode=mode)
        assert out.labels.shape == (100, 130) and len(out.confidence) == out.count
    with pytest.raises(ValueError, match="mode"):
        predict_seeds(model, image, mode="halves")
    with pytest.raises(ValueError, match="RGB"):
        predict_seeds(model, image[..., 0])


# --- metrics --------------------------------------------------------------------------------


def test_matching_and_scores_against_hand_counts():
    truth = np.zeros((10, 30), np.int32)
    truth[2:8, 0:6] = 1  # 36 px
    truth[2:8, 6:12] = 2  # touches 1
    truth[2:8, 20:26] = 3  # alone
    pred = np.zeros((10, 30), np.int32)
    pred[2:8, 0:5] = 1  # IoU 30/36 with seed 1
    pred[2:8, 6:12] = 2  # exact
    pred[0:2, 27:30] = 3  # false positive touching nothing
    prediction = SeedInstances(pred, np.array([0.9, 0.8, 0.3]))
    m = match_instances(truth, pred)
    assert sorted(zip(m.truth_ids.tolist(), m.prediction_ids.tolist())) == [(1, 1), (2, 2)]
    s = seed_scores([truth], [prediction])
    assert (s.tp, s.fp, s.fn) == (2, 1, 1)
    assert s.precision == pytest.approx(2 / 3) and s.recall == pytest.approx(2 / 3) and s.instance_f1 == pytest.approx(2 / 3)
    assert s.mean_iou == pytest.approx((30 / 36 + 1) / 2)
    assert s.count_mae == 0 and s.per_image[0]["count_error"] == 0
    assert s.touching_f1 == pytest.approx(1.0)  # both touching seeds found, the FP touches none
    # ECE over 10 bins: 0.9 -> TP, 0.8 -> TP, 0.3 -> FP
    assert s.ece == pytest.approx((0.1 + 0.2 + 0.3) / 3)


def test_a_merged_pair_of_touching_seeds_costs_touching_f1():
    truth = np.zeros((10, 20), np.int32)
    truth[2:8, 2:8], truth[2:8, 8:14] = 1, 2
    pred = np.where(truth > 0, 1, 0).astype(np.int32)  # one mask over both: IoU 0.5 with neither... exactly 0.5
    s = seed_scores([truth], [SeedInstances(pred, np.array([0.9]))], iou_threshold=0.51)
    assert (s.tp, s.fp, s.fn) == (0, 1, 2) and s.touching_f1 == 0 and s.count_mae == 1


def test_metric_edge_cases_no_predictions_no_truth():
    truth = draw((20, 20), [(10, 10, 4, 5)])
    none = SeedInstances(np.zeros((20, 20), np.int32), np.zeros(0))
    s = seed_scores([truth], [none])
    assert s.instance_f1 == 0 and s.recall == 0 and np.isnan(s.precision) and s.count_mae == 1 and np.isnan(s.ece)
    s = seed_scores([np.zeros((20, 20), np.int32)], [SeedInstances(truth, np.array([0.5]))])
    assert s.instance_f1 == 0 and s.precision == 0 and np.isnan(s.recall) and s.fp == 1
    s = seed_scores([np.zeros((20, 20), np.int32)], [none])
    assert np.isnan(s.instance_f1) and s.count_mae == 0
    with pytest.raises(ValueError, match="one shape"):
        match_instances(truth, truth[:5])
    with pytest.raises(ValueError, match="no images"):
        seed_scores([], [])


def test_touching_and_reliability_helpers():
    inst = np.zeros((5, 12), np.int32)
    inst[1, 1], inst[2, 2] = 1, 2  # diagonal neighbours touch
    inst[1, 8] = 3
    assert touching_seeds(inst).tolist() == [1, 2]
    rows, ece = reliability_table(np.array([0.05, 0.95]), np.array([False, True]), bins=10)
    assert ece == pytest.approx(0.05) and sum(r["count"] for r in rows) == 2


# --- baseline -------------------------------------------------------------------------------


def seed_picture(inst, colour=(200, 160, 100), seed=0):
    """Seeds drawn as flash-lit domes (brighter in the middle) on black, with noise."""
    from scipy import ndimage

    rng = np.random.default_rng(seed)
    _, distance = seed_targets(inst)
    image = np.zeros(inst.shape + (3,), np.float32)
    image[inst > 0] = np.array(colour, np.float32) * (0.7 + 0.3 * distance[inst > 0, None])
    image = ndimage.gaussian_filter(image, (0.6, 0.6, 0)) + rng.normal(0, 4, image.shape)
    return np.clip(image, 0, 255).astype(np.uint8)


def test_baseline_finds_touching_ellipses_on_black():
    inst = draw((48, 90), [(24, 20, 7, 10), (24, 39, 7, 9), (24, 70, 6, 8)])
    out = segment_seeds_classical(seed_picture(inst))
    s = seed_scores([inst], [out])
    assert out.count == 3 and s.instance_f1 == 1.0 and s.mean_iou > 0.7
    assert ((out.confidence > 0.8) & (out.confidence <= 1)).all()


def test_baseline_empty_black_image_and_bad_input():
    black = np.random.default_rng(0).integers(0, 12, size=(40, 50, 3)).astype(np.uint8)
    assert segment_seeds_classical(black).count == 0
    assert segment_seeds_classical(np.zeros((40, 50, 3), np.uint8)).count == 0
    with pytest.raises(ValueError, match="RGB"):
        segment_seeds_classical(np.zeros((40, 50), np.uint8))
    with pytest.raises(ValueError, match="BaselineConfig"):
        BaselineConfig(h=0)


# --- data -----------------------------------------------------------------------------------


def test_instance_checks_name_the_source():
    ok = draw((40, 40), [(10, 10, 4, 5), (25, 25, 4, 5)])
    assert check_instances(ok.astype(np.uint16)).max() == 2
    with pytest.raises(ValueError, match="x.png: id 1 covers"):
        check_instances(np.ones((40, 40), np.uint8), source="x.png")  # a class map
    mask = np.zeros((40, 40), np.uint8)
    for c in range(4, 40, 8):
        mask[18:22, c : c + 3] = 255  # a binary mask of many seeds
    with pytest.raises(ValueError, match="mask.png: 1 of 1 ids are split"):
        check_instances(mask, source="mask.png")
    occluded = ok.astype(np.uint16)
    occluded[:, 10] = 0  # a pedicel in front of seed 1 cuts it in two: still an instance map
    occluded[:, 8] = 0
    occluded[:, 12] = 0
    assert check_instances(occluded).max() == 2
    with pytest.raises(ValueError, match="integer"):
        check_instances(ok.astype(float))
    with pytest.raises(ValueError, match="single-channel"):
        check_instances(np.zeros((4, 4, 3), np.uint8))


def _samples(species=4, panicles=3, views=5):
    from pathlib import Path

    return [
        SeedImage(f"sp{s}_p{p}_{v}", Path("."), Path("."), f"sp{s}", f"sp{s}_p{p}")
        for s in range(species) for p in range(panicles) for v in range(views)
    ]  # fmt: skip


def test_training_images_are_spread_over_species_and_panicles():
    chosen = spread_over_species(_samples(), 10, seed=3)
    assert len(chosen) == len({c.name for c in chosen}) == 10
    per_species = np.bincount([int(c.species[2:]) for c in chosen])
    assert per_species.max() - per_species.min() <= 1
    assert len({c.panicle for c in chosen}) == 10  # 12 panicles: no panicle twice
    assert len(spread_over_species(_samples(1, 1, 3), 10)) == 3


@pytest.mark.parametrize("by", ["species", "panicle"])
def test_held_out_split_keeps_groups_apart(by):
    split = held_out_split(_samples(), by=by, fraction=0.25, seed=1)
    assert {getattr(s, by) for s in split.test} == set(split.held_out)
    assert not {getattr(s, by) for s in split.pool} & set(split.held_out)
    assert len(split.pool) + len(split.test) == len(_samples())
    with pytest.raises(ValueError, match="at least 2"):
        held_out_split(_samples(1, 1, 3), by="species")


# --- lit region and unlabelled slivers ------------------------------------------------------


def test_lit_box_finds_the_panicle_and_nothing_on_black():
    from phenoskel.sorghum.seed_roi import LitRegionConfig, lit_box, lit_mask

    rng = np.random.default_rng(0)
    image = rng.integers(0, 26, size=(120, 200, 3)).astype(np.uint8)  # the cloth's sensor noise
    assert lit_box(image) is None
    image[40:80, 90:110] = 180
    rows, cols = lit_box(image, config=LitRegionConfig(margin=8))
    assert rows.start <= 40 and rows.stop >= 80 and cols.start <= 90 and cols.stop >= 110
    assert cols.stop - cols.start < 60  # the dark sides are left out
    assert lit_mask(np.full((30, 40, 3), 200, np.uint8)).all()  # lit everywhere: the whole image
    with pytest.raises(ValueError, match="RGB"):
        lit_mask(np.zeros((30, 40), np.uint8))
    with pytest.raises(ValueError, match="LitRegionConfig"):
        LitRegionConfig(block=0)


def test_lit_region_does_not_change_the_baseline_or_lose_seeds():
    inst = draw((90, 160), [(45, 70, 6, 9), (45, 87, 6, 9), (30, 78, 5, 8)])
    image = np.zeros((90, 160, 3), np.uint8)
    image[inst > 0] = (200, 170, 120)
    with_box = segment_seeds_classical(image)
    every_pixel = segment_seeds_classical(image, lit=None)
    assert with_box.count == every_pixel.count == 3 and with_box.labels.shape == inst.shape
    assert segment_seeds_classical(np.zeros((90, 160, 3), np.uint8)).count == 0


def test_slivers_are_unlabelled_and_predictions_on_them_ignored():
    truth = np.zeros((20, 40), np.int32)
    truth[2:10, 2:10] = 1  # 64 px: a labelled seed
    truth[12:15, 30:34] = 2  # 12 px: a sliver behind its neighbours
    prediction = np.zeros_like(truth)
    prediction[2:10, 2:10] = 1
    prediction[12:15, 29:34] = 2  # on the sliver
    prediction[15:19, 12:20] = 3  # on nothing: a false positive
    found = SeedInstances(prediction, np.array([0.9, 0.6, 0.4]))
    s = seed_scores([truth], [found])
    assert (s.tp, s.fp, s.fn) == (1, 1, 0)
    every = seed_scores([truth], [found], min_true_area=1)
    assert (every.tp, every.fp, every.fn) == (2, 1, 0)
    with pytest.raises(ValueError, match="min_true_area"):
        seed_scores([truth], [found], min_true_area=0)


def test_scaled_segmenter_maps_seed_ids_back_and_rejects_a_bad_scale():
    from phenoskel.sorghum.seed_decode import SeedInstances
    from phenoskel.sorghum.seed_eval import _predict_scaled, make_segmenter

    seen = []

    def fake(big):  # two seeds on the enlarged image and a one-pixel one no sample keeps
        seen.append(big.shape)
        labels = np.zeros(big.shape[:2], np.int32)
        labels[0:4, 0:4], labels[4:8, 8:16], labels[8, 0] = 1, 2, 3
        return SeedInstances(labels, np.array([0.9, 0.6, 0.3]))

    found = _predict_scaled(np.zeros((5, 8, 3), np.uint8), 2.0, fake)
    assert seen == [(10, 16, 3)] and found.labels.shape == (5, 8)
    assert found.labels[0:2, 0:2].tolist() == [[1, 1], [1, 1]] and (found.labels[2:4, 4:8] == 2).all()
    assert found.count == 2 and found.confidence.tolist() == [0.9, 0.6]  # seed 3 lies between samples
    empty = _predict_scaled(np.zeros((5, 8, 3), np.uint8), 0.5, lambda big: SeedInstances(np.zeros(big.shape[:2], np.int32), np.zeros(0)))
    assert empty.count == 0 and empty.labels.shape == (5, 8)
    for bad in (0, -1, float("nan")):
        with pytest.raises(ValueError, match="scale must be a positive number"):
            make_segmenter("network", model=object(), scale=bad)
