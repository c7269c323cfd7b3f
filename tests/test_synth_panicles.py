"""Synthetic sorghum panicles, the UR5 double ring, the seed truth and ``phenoskel synth
panicles``: presets, counts and weights, masks against the seed truth, the 20 % visibility rule
(also on a subset of views), the scan kind in the index, the real panicle folder loader, and
the CLI's resume and bad-input handling. Few seeds, few views and small images throughout."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from phenoskel.cli import app
from phenoskel.datasets import (
    Frame,
    Scan,
    read_dataset_table,
    read_panicle_folder,
    read_scan,
    scan_kind,
    write_scan,
)
from phenoskel.datasets.io import calibration_dict, write_json, write_png, write_pose
from phenoskel.geometry import invert_pose, look_at, pose_error, transform_points
from phenoskel.render.raycast import Renderer
from phenoskel.render.scene import Mesh, Scene
from phenoskel.synth.panicles import (
    FIELD,
    LABEL,
    SEED,
    SEED_COLOURS,
    SPECIES,
    PanicleConfig,
    generate_panicle,
    seed_template,
)
from phenoskel.synth.ring_rig import (
    RingRigConfig,
    ring_heights,
    ring_rig,
    ring_views,
    scan_panicle,
    write_panicle_scan,
)
from phenoskel.synth.seed_visibility import projected_seed_areas, seed_pixel_counts, seed_visibility

TINY_RIG = RingRigConfig(width=320, height=240, views_per_ring=4)


@pytest.fixture(scope="module")
def panicle():
    """A compact head with fewer seeds than a real one, still dense enough to hide some."""
    return generate_panicle(PanicleConfig(species="durra_dense", seed_count=900, label="8"), seed=5)


@pytest.fixture(scope="module")
def scan(panicle):
    return scan_panicle(panicle, TINY_RIG, seed=1)


def test_same_seed_same_panicle_other_seed_other_panicle(panicle):
    again = generate_panicle(PanicleConfig(species="durra_dense", seed_count=900, label="8"), seed=5)
    assert np.array_equal(again.ground_truth.seed_centres, panicle.ground_truth.seed_centres)
    assert again.ground_truth.seed_weight_g == panicle.ground_truth.seed_weight_g
    other = generate_panicle(PanicleConfig(species="durra_dense", seed_count=900), seed=6)
    assert not np.allclose(other.ground_truth.seed_centres, panicle.ground_truth.seed_centres)


def test_bad_config_raises():
    with pytest.raises(ValueError, match="unknown species"):
        PanicleConfig(species="maize")
    with pytest.raises(ValueError, match="seed_count"):
        PanicleConfig(seed_count=0)
    with pytest.raises(ValueError, match="background"):
        PanicleConfig(background="studio")
    with pytest.raises(ValueError, match="label"):
        PanicleConfig(label="A1")
    with pytest.raises(ValueError, match="seed"):
        generate_panicle(seed=-1)
    with pytest.raises(ValueError, match="image size"):
        RingRigConfig(width=4, height=4)


def test_presets_span_what_breeders_grow():
    assert len(SPECIES) == 10
    presets = list(SPECIES.values())
    assert {p.shape for p in presets} == {"conical", "cylindrical", "oval"}
    assert {p.seed_colour for p in presets} == set(SEED_COLOURS)
    lengths = [p.head_length for p in presets]
    counts = [p.seed_count for p in presets]
    assert min(lengths) == pytest.approx(0.15) and max(lengths) == pytest.approx(0.36)
    assert min(counts) == 1000 and max(counts) == 4000 and 1800 < np.median(counts) < 2600
    for p in presets:
        assert 20.0 <= p.thousand_kernel_weight_g <= 35.0, p.name
        assert 3.0 < np.mean(p.seed_size_mm) < 3.7
    assert abs(np.mean([np.mean(p.seed_size_mm) for p in presets]) - 3.3) < 0.15  # mean seed diameter 3.3 mm
    compact = [p for p in presets if p.compactness >= 0.8]
    loose = [p for p in presets if p.compactness <= 0.3]
    assert compact and loose
    assert max(p.head_radius for p in compact) < min(p.head_radius for p in loose)


def test_compact_and_open_heads_differ_as_documented():
    """An open head spreads its seeds wider and its branches at a wider angle than a compact one."""
    compact = generate_panicle(PanicleConfig(species="milo_bronze", seed_count=400), seed=1).ground_truth
    open_head = generate_panicle(PanicleConfig(species="guinea_open", seed_count=400), seed=1).ground_truth
    radial = [np.percentile(np.linalg.norm(t.seed_centres[:, :2], axis=1), 90) for t in (compact, open_head)]
    assert radial[1] > 2 * radial[0]
    for truth, preset in ((compact, SPECIES["milo_bronze"]), (open_head, SPECIES["guinea_open"])):
        z = truth.seed_centres[:, 2]
        assert z.max() <= preset.head_length * 1.25 and z.min() > -0.03


def test_seeds_of_a_dense_head_barely_overlap():
    from scipy.spatial import cKDTree

    truth = generate_panicle(PanicleConfig(species="durra_dense"), seed=0).ground_truth
    assert 1000 <= truth.seed_count <= 4000
    radius = truth.seed_semi_axes.mean(axis=1)
    d, i = cKDTree(truth.seed_centres).query(truth.seed_centres, k=2)
    closeness = d[:, 1] / (radius + radius[i[:, 1]])
    assert np.mean(closeness < 0.8) < 0.01


def test_compact_head_hides_more_seeds_than_a_loose_one():
    """Grain fills a compact head, so its inner seeds are seen from no view; an open head's
    seeds hang on spread branches and nearly all are seen."""
    hidden = {}
    for name in ("dwarf_white", "bicolor_loose"):  # the smallest heads of each kind, at full seed count
        truth = scan_panicle(generate_panicle(PanicleConfig(species=name), seed=2), TINY_RIG, seed=2).ground_truth
        assert truth.seed_count >= 1000
        hidden[name] = truth.hidden_seeds / truth.seed_count
    assert hidden["dwarf_white"] > 0.05
    assert hidden["bicolor_loose"] < 0.05
    assert hidden["dwarf_white"] > hidden["bicolor_loose"] + 0.03


def test_counts_and_weights_add_up(panicle):
    truth = panicle.ground_truth
    preset = SPECIES["durra_dense"]
    assert truth.seed_count == 900 and list(truth.seed_ids[:3]) == [1, 2, 3]
    volume_cm3 = 4.0 / 3.0 * np.pi * np.prod(truth.seed_semi_axes, axis=1) * 1e6
    density = truth.seed_mass_g / volume_cm3
    assert np.all((density >= 1.24 - 1e-9) & (density <= 1.39 + 1e-9))
    assert density.std() > 0.005  # per-seed spread
    assert truth.seed_weight_g == pytest.approx(truth.seed_mass_g.sum())
    assert 20.0 < truth.seed_mass_g.mean() * 1000 < 40.0  # thousand-kernel weight, g
    assert truth.panicle_weight_g > truth.seed_weight_g
    # The hand count: a few seeds lost, a few husks counted.
    assert truth.counted_seeds == truth.seed_count - truth.lost.sum() + truth.husks_counted
    assert 0 < truth.lost.sum() < 0.05 * truth.seed_count and truth.husks_counted < 0.05 * truth.seed_count
    # Some seeds sit in glumes covering part of them; seed sizes near 4 x 3.5 x 3 mm.
    assert 0.5 < np.mean(truth.glume_cover > 0) < 0.95 and truth.glume_cover.max() <= 0.85
    assert np.allclose(np.median(truth.seed_semi_axes, axis=0) * 2000, preset.seed_size_mm, rtol=0.08)
    assert np.allclose(np.einsum("nji,njk->nik", truth.seed_rotations, truth.seed_rotations), np.eye(3), atol=1e-9)


def test_seed_template_is_cheap_and_area_matched():
    vertices, triangles = seed_template()
    assert len(triangles) == 80 and len(vertices) == 42
    tri = vertices[triangles]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    assert area == pytest.approx(4 * np.pi)


def test_analytic_area_matches_a_seed_rendered_alone():
    """The analytic ellipse area of a seed against the pixels of its mesh rendered on its own,
    at 1440 x 1080 from the working distance, in several orientations and image positions."""
    camera = ring_rig(RingRigConfig.full_resolution()).camera
    vertices, triangles = seed_template()
    rng = np.random.default_rng(0)
    T = look_at([0.3, 0.0, 0.0], [0.0, 0.0, 0.0])
    ratios = []
    for _ in range(8):
        q, r = np.linalg.qr(rng.normal(size=(3, 3)))
        R = q * np.sign(np.diag(r))
        semi = np.array([2.2, 1.75, 1.35]) * 1e-3
        centre = np.array([rng.uniform(-0.02, 0.02), rng.uniform(-0.06, 0.06), rng.uniform(-0.08, 0.08)])
        seed = Mesh(centre + (vertices * semi) @ R.T, triangles, SEED, 1)
        pixels = (Renderer(Scene([seed])).render(camera, T).instance_map == 1).sum()
        area = projected_seed_areas(centre[None], R[None], semi[None], camera.K, T)[0]
        assert 100 < area < 500  # a seed is 11-25 px across at the working distance
        ratios.append(pixels / area)
    assert np.all(np.abs(np.array(ratios) - 1) < 0.06) and abs(np.mean(ratios) - 1) < 0.03


def test_seeds_are_10_to_25_px_at_1440x1080():
    """Equivalent diameter of every seed facing a camera of the full-size rig, in pixels."""
    config = RingRigConfig.full_resolution(views_per_ring=4)
    camera = ring_rig(config).camera
    for species in ("dwarf_white", "guinea_open"):
        truth = generate_panicle(PanicleConfig(species=species, seed_count=600), seed=2).ground_truth
        for view in ring_views(config, head_length=0.2, head_radius=0.05, rng=np.random.default_rng(0))[:4]:
            cam_centres = transform_points(invert_pose(view.T_true), truth.seed_centres)
            near = cam_centres[:, 2] < np.percentile(cam_centres[:, 2], 25)  # the side facing the camera
            area = projected_seed_areas(truth.seed_centres, truth.seed_rotations, truth.seed_semi_axes, camera.K,
                                        view.T_true)[near]
            diameter = 2 * np.sqrt(area / np.pi)
            assert np.percentile(diameter, 2) > 10 and np.percentile(diameter, 98) < 25, species


def test_rendered_masks_match_the_seed_truth(panicle, scan):
    truth = scan.ground_truth
    n = truth.seed_count
    assert [f.name for f in scan.frames] == [f"{r}_{k:03d}" for r in ("lower", "upper") for k in range(4)]
    assert truth.view_names == [f.name for f in scan.frames]
    seen = np.zeros(n, bool)
    for v, frame in enumerate(scan.frames):
        ids = frame.instance_map
        assert ids.dtype == np.uint16 and ids.max() <= n
        assert np.array_equal((ids > 0), frame.class_map == SEED)  # the mask is the seed class, by instance
        pixels = seed_pixel_counts(ids, n)
        assert np.array_equal(pixels, truth.seed_pixels[v])
        seen |= pixels > 0
        # Every seed pixel lies on its own seed's ellipsoid (true depth, true pose).
        rows, cols = np.nonzero(ids)
        points = transform_points(frame.T_world_left_true, frame.rig.camera.backproject(
            np.stack([cols, rows], 1).astype(float), frame.depth[rows, cols]))
        k = ids[rows, cols].astype(int) - 1
        local = np.einsum("nji,nj->ni", truth.seed_rotations[k], points - truth.seed_centres[k]) / truth.seed_semi_axes[k]
        radius = np.linalg.norm(local, axis=1)
        assert np.percentile(np.abs(radius - 1), 95) < 0.12  # faceting and 1 mm depth steps
    visible = truth.visible.any(axis=0)
    assert truth.visible_seeds == visible.sum() and truth.hidden_seeds == n - visible.sum()
    assert np.all(seen[visible])  # every visible seed appears in some mask
    assert not np.any(visible[~seen])  # seeds in no mask are hidden
    assert (~seen).sum() > 0 and truth.hidden_seeds >= (~seen).sum()  # the head hides some seeds from all views
    vis = seed_visibility(truth)
    assert np.all(vis.fraction[truth.visible] >= 0.2) and np.all(vis.fraction[~truth.visible] < 0.2)


def test_visibility_on_a_subset_of_views(scan):
    truth = scan.ground_truth
    full = seed_visibility(truth)
    keep = ["lower_000", "lower_002", "upper_001"]
    subset = seed_visibility(truth, views=keep)
    rows = [truth.view_names.index(name) for name in keep]
    assert subset.view_names == keep
    assert np.array_equal(subset.visible, full.visible[rows])
    assert subset.visible_seeds <= full.visible_seeds
    by_index = seed_visibility(truth, views=rows)
    assert np.array_equal(by_index.visible, subset.visible)
    # From masks instead of the stored pixel counts: the same answer.
    masks = [scan.frame(name).instance_map for name in keep]
    assert np.array_equal(seed_visibility(truth, views=keep, masks=masks).visible, subset.visible)
    assert seed_visibility(truth, views=[]).visible.shape == (0, truth.seed_count)
    stricter = seed_visibility(truth, min_fraction=0.8)
    assert stricter.visible_seeds < full.visible_seeds
    with pytest.raises(ValueError, match="no view"):
        seed_visibility(truth, views=["side_00"])
    with pytest.raises(ValueError, match="masks"):
        seed_visibility(truth, views=keep, masks=masks[:1])
    with pytest.raises(ValueError, match="min_fraction"):
        seed_visibility(truth, min_fraction=0.0)


def test_label_tag_seen_from_the_lower_ring(scan):
    lower = [f for f in scan.frames if f.name.startswith("lower")]
    upper = [f for f in scan.frames if f.name.startswith("upper")]
    assert sum((f.class_map == LABEL).sum() for f in lower) > 20
    assert sum((f.class_map == SEED).sum() for f in upper) > 0


def test_ring_geometry_and_kinematic_priors():
    config = RingRigConfig()
    views = ring_views(config, head_length=0.3, head_radius=0.05, rng=np.random.default_rng(3))
    assert len(views) == 150 and views[75].name == "upper_000" and views[-1].name == "upper_074"
    eyes = np.array([v.T_prior[:3, 3] for v in views])
    assert np.allclose(np.linalg.norm(eyes[:, :2], axis=1), 0.34)
    step = np.linalg.norm(eyes[1] - eyes[0])
    assert 0.025 < step < 0.032  # ~85 views are left at 5 cm spacing
    lower, upper = ring_heights(config, 0.3, 0.05)
    assert eyes[0, 2] == pytest.approx(lower) and eyes[-1, 2] == pytest.approx(upper) and upper > lower + 0.1
    # Priors are off by the hand-eye error (fixed) plus a small per-view error.
    errors = np.array([pose_error(v.T_prior, v.T_true) for v in views])
    assert np.all(errors[:, 1] > 1e-4) and np.all(errors[:, 1] < 0.015)
    offsets = np.array([(invert_pose(v.T_prior) @ v.T_true)[:3, 3] for v in views])
    assert np.linalg.norm(offsets.mean(axis=0)) > 3 * offsets.std(axis=0).max()  # mostly the common offset
    exact = RingRigConfig(hand_eye_translation_sigma=0, hand_eye_rotation_sigma=0, view_translation_sigma=0,
                          view_rotation_sigma=0)
    assert all(np.allclose(v.T_prior, v.T_true) for v in ring_views(exact, head_length=0.2, head_radius=0.04,
                                                                     rng=np.random.default_rng(0)))
    full = ring_rig(RingRigConfig.full_resolution())
    assert (full.camera.width, full.camera.height) == (1440, 1080)
    assert full.camera.fx == pytest.approx(2 * ring_rig().camera.fx)


def test_lab_background_is_black_and_field_is_not():
    config = RingRigConfig(width=160, height=120, views_per_ring=1)
    lab = scan_panicle(generate_panicle(PanicleConfig(species="bicolor_loose", seed_count=200), seed=1), config, seed=0)
    field = scan_panicle(generate_panicle(PanicleConfig(species="bicolor_loose", seed_count=200, background="field"),
                                          seed=1), config, seed=0)
    for lab_frame, field_frame in zip(lab.frames, field.frames):
        empty = lab_frame.class_map == 0
        assert lab_frame.left[empty].mean() < 20
        assert field_frame.left[field_frame.class_map == 0].mean() > lab_frame.left[empty].mean() + 40
    assert sum((f.class_map == FIELD).sum() for f in field.frames) > 0
    assert lab.metadata["background"] == "lab" and field.metadata["lighting"] == "day"


def test_scan_round_trip_and_kind_in_the_index(tmp_path, panicle):
    config = RingRigConfig(width=96, height=72, views_per_ring=2)
    written = write_panicle_scan(panicle, tmp_path / "p", config, seed=2)
    assert scan_kind(tmp_path / "p") == "panicle" and (tmp_path / "p" / "contact_sheet.png").is_file()
    back = read_scan(tmp_path / "p")
    assert back.kind == "panicle" and len(back.frames) == 4
    truth, again = written.ground_truth, back.ground_truth
    assert again.species == "durra_dense" and again.seed_count == truth.seed_count
    assert np.array_equal(again.seed_centres, truth.seed_centres) and np.array_equal(again.visible, truth.visible)
    assert again.counted_seeds == truth.counted_seeds and again.view_names == truth.view_names
    assert np.array_equal(back.frames[0].instance_map, back.frames[0].instance_map.astype(np.uint16))
    assert back.metadata["row"]["seed_count"] == truth.seed_count
    # A vine scan, and one written before scan.json had a kind: both read as vines.
    rig = ring_rig(RingRigConfig(width=8, height=8))
    image = np.zeros((8, 8, 3), np.uint8)
    write_scan(Scan("old", [Frame("f0", image, image, rig, np.eye(4))]), tmp_path / "old")
    index = json.loads((tmp_path / "old" / "scan.json").read_text())
    assert index["kind"] == "vine"
    del index["kind"]
    (tmp_path / "old" / "scan.json").write_text(json.dumps(index))
    assert scan_kind(tmp_path / "old") == "vine" and read_scan(tmp_path / "old").kind == "vine"
    index["kind"] = "tomato"
    (tmp_path / "old" / "scan.json").write_text(json.dumps(index))
    with pytest.raises(ValueError, match="kind: input should be .vine. or .panicle."):
        read_scan(tmp_path / "old")
    with pytest.raises(ValueError, match="kind"):
        Scan("x", [], kind="tomato")


def test_real_panicle_folder(tmp_path):
    rig = ring_rig(RingRigConfig(width=16, height=12))
    folder = tmp_path / "real"
    write_json(folder / "calibration.json", calibration_dict(rig))
    poses = {name: look_at([0.34 * np.cos(a), 0.34 * np.sin(a), 0.1], [0, 0, 0.1]).tolist()
             for name, a in (("0", 0.0), ("1", 0.1), ("2", 0.2))}
    write_json(folder / "poses.json", poses)
    rgb = np.full((12, 16, 3), 40, np.uint8)
    for name in poses:
        write_png(folder / "left" / f"{name}.png", rgb)
        write_png(folder / "right" / f"{name}.png", rgb)
    depth_mm = np.full((12, 16), 300, np.uint16)
    depth_mm[0, 0] = 0
    write_png(folder / "depth" / "0.png", depth_mm)
    np.save(folder / "depth" / "1.npy", np.full((12, 16), 0.31, np.float32))
    seeds = np.zeros((12, 16), np.uint16)
    seeds[3:6, 4:7] = 1
    seeds[7:9, 9:12] = 300
    write_png(folder / "seeds" / "1.png", seeds)
    write_json(folder / "panicle.json", {"species": "unknown", "seed_count": 1834, "seed_weight_g": 51.2})
    scan = read_panicle_folder(folder)
    assert scan.kind == "panicle" and [f.name for f in scan.frames] == ["0", "1", "2"]
    assert np.isnan(scan.frames[0].depth[0, 0]) and scan.frames[0].depth[1, 1] == pytest.approx(0.3)
    assert scan.frames[1].depth[0, 0] == pytest.approx(0.31) and scan.frames[2].depth is None
    assert scan.frames[0].instance_map is None and scan.frames[1].instance_map.max() == 300
    assert scan.metadata["panicle"]["seed_count"] == 1834 and scan.ground_truth is None
    write_pose(folder / "unused.json", np.eye(4))  # extra files are ignored
    (folder / "right" / "2.png").unlink()
    with pytest.raises(FileNotFoundError, match="right"):
        read_panicle_folder(folder)
    with pytest.raises(FileNotFoundError, match="not found"):
        read_panicle_folder(tmp_path / "missing")


CLI = ["synth", "panicles", "--resolution", "64x48", "--views-per-ring", "2", "--seed", "4"]


def test_cli_generates_resumes_and_writes_table(tmp_path):
    runner = CliRunner()
    first = runner.invoke(app, CLI + ["--out", str(tmp_path), "--count", "1"])
    assert first.exit_code == 0, first.output
    sheet = tmp_path / "panicle_0000" / "contact_sheet.png"
    stamp = sheet.stat().st_mtime_ns
    second = runner.invoke(app, CLI + ["--out", str(tmp_path), "--count", "2"])
    assert second.exit_code == 0, second.output
    assert "1 panicles written, 1 already complete" in second.output
    assert sheet.stat().st_mtime_ns == stamp  # the complete panicle was skipped
    rows = read_dataset_table(tmp_path)
    assert [r["scan"] for r in rows] == ["panicle_0000", "panicle_0001"]
    assert [r["species"] for r in rows] == list(SPECIES)[:2]  # --species all cycles with the index
    for column in ("seed_count", "visible_seeds", "counted_seeds", "seed_weight_g"):
        assert all(float(r[column]) > 0 for r in rows)
    scan = read_scan(tmp_path / "panicle_0001")
    assert scan.kind == "panicle" and len(scan.frames) == 4 and scan.frames[0].left.shape == (48, 64, 3)
    assert int(rows[1]["seed_count"]) == scan.ground_truth.seed_count
    assert float(rows[1]["seed_weight_g"]) == pytest.approx(scan.ground_truth.seed_weight_g, abs=1e-3)
    assert not list(tmp_path.glob("*.partial"))
    other = runner.invoke(app, CLI[:-1] + ["5", "--out", str(tmp_path), "--count", "1"])
    assert other.exit_code == 2 and "--seed" in other.output


@pytest.mark.parametrize(
    "args, message",
    [
        (["--count", "0"], "--count"),
        (["--species", "maize"], "'maize' is not one of 'all', 'kafir_compact'"),
        (["--resolution", "big"], "--resolution"),
        (["--resolution", "64x"], "--resolution"),
        (["--background", "studio"], "--background"),
    ],
)
def test_cli_rejects_bad_options(tmp_path, args, message):
    out = tmp_path / "out"
    result = CliRunner().invoke(app, CLI + ["--out", str(out)] + args)
    assert result.exit_code == 2 and message in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not out.exists()  # nothing written


def test_cli_rejects_foreign_or_unwritable_out(tmp_path):
    runner = CliRunner()
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    result = runner.invoke(app, CLI + ["--out", str(foreign), "--count", "1"])
    assert result.exit_code == 2 and "not empty" in result.output and "did not write" in result.output
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for out in (blocker, blocker / "sub"):
        result = runner.invoke(app, CLI + ["--out", str(out), "--count", "1"])
        assert result.exit_code == 2 and str(blocker) in result.output, result.output
        assert "Traceback" not in result.output and len(result.output.strip().splitlines()) == 1


def test_vine_readers_refuse_panicle_scans(tmp_path, panicle):
    from phenoskel.segmentation.data import find_labelled_images
    from phenoskel.vine.pipeline import load_scan

    write_panicle_scan(panicle, tmp_path / "p", RingRigConfig(width=64, height=48, views_per_ring=1), seed=0)
    with pytest.raises(ValueError, match="panicle scan"):
        load_scan(tmp_path / "p")
    with pytest.raises(ValueError, match="panicle scan"):
        find_labelled_images(tmp_path / "p")
