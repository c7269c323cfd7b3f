"""Junctions slid to the crotch and tips extended to the last points."""

import numpy as np
import pytest

from phenoskel.skeleton import SkeletonConfig, skeletonize
from phenoskel.skeleton.crotch import slide_junctions
from phenoskel.skeleton.lines import Lines, associate_points
from phenoskel.skeleton.scale import auto_config
from phenoskel.skeleton.tips import extend_tips


def _tube(a, b, radius, n, rng):
    a, b = np.asarray(a, float), np.asarray(b, float)
    axis = (b - a) / np.linalg.norm(b - a)
    u = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    t, angle = rng.uniform(0, 1, n), rng.uniform(0, 2 * np.pi, n)
    return a + t[:, None] * (b - a) + radius * (np.cos(angle)[:, None] * u + np.sin(angle)[:, None] * v)


def _lines(endpoints, segments):
    return Lines(np.asarray(endpoints, float), np.asarray(segments, np.int64), np.full(len(segments), np.nan),
                 np.zeros(len(segments), np.int64))


def _stem_and_branch(angle_deg, rng, crotch=0.03):
    """A 2 mm stem up z and a 1 mm branch leaving it at ``crotch`` at ``angle_deg`` from z."""
    tip = np.array([np.sin(np.radians(angle_deg)), 0, np.cos(np.radians(angle_deg))]) * 0.08 + [0, 0, crotch]
    points = np.vstack([_tube([0, 0, 0], [0, 0, 0.12], 0.002, 6000, rng), _tube([0, 0, crotch], tip, 0.001, 3000, rng)])
    return points, tip


def test_junction_found_too_far_out_slides_back_to_the_crotch():
    rng = np.random.default_rng(0)
    points, tip = _stem_and_branch(25, rng)
    # The graph put the junction 2 cm above the true crotch at z = 0.03.
    lines = _lines([[0, 0, 0], [0, 0, 0.05], [0, 0, 0.12], tip], [[0, 1], [1, 2], [1, 3]])
    owner, _ = associate_points(points, lines, max_distance=0.02, spacing=0.001)
    moved = slide_junctions(points, lines, owner, max_slide=0.03, step=0.001, scale=0.003)
    start = moved.endpoints[moved.segments[2, 0]]  # the branch keeps its segment index
    assert abs(start[2] - 0.03) < 0.004 and np.hypot(start[0], start[1]) < 0.002
    # The stem is split there and still runs through: four stem-or-branch pieces, one junction.
    degree = np.bincount(moved.segments.ravel(), minlength=len(moved.endpoints))
    assert (degree == 3).sum() == 1 and (degree == 1).sum() == 3


def test_a_branch_at_a_right_angle_and_a_parallel_line_stay():
    rng = np.random.default_rng(1)
    points, tip = _stem_and_branch(90, rng, crotch=0.05)
    lines = _lines([[0, 0, 0], [0, 0, 0.05], [0, 0, 0.12], tip], [[0, 1], [1, 2], [1, 3]])
    owner, _ = associate_points(points, lines, max_distance=0.02, spacing=0.001)
    moved = slide_junctions(points, lines, owner, max_slide=0.03, step=0.001, scale=0.003)
    np.testing.assert_allclose(moved.endpoints[:4], lines.endpoints)
    assert len(moved.segments) == 3
    # A short piece along the stem's surface must not slide down it (narrower than the minimum angle).
    stem = _tube([0, 0, 0], [0, 0, 0.12], 0.002, 6000, rng)
    lines = _lines([[0, 0, 0], [0, 0, 0.05], [0, 0, 0.12], [0.0015, 0, 0.07]], [[0, 1], [1, 2], [1, 3]])
    owner, _ = associate_points(stem, lines, max_distance=0.02, spacing=0.001)
    assert len(slide_junctions(stem, lines, owner, max_slide=0.03, step=0.001, scale=0.003).segments) == 3


def test_slide_edge_cases():
    lines = _lines([[0, 0, 0], [0, 0, 0.1]], [[0, 1]])
    points = np.zeros((0, 3))
    same = slide_junctions(points, lines, np.zeros(0, int), max_slide=0.03, step=0.001, scale=0.003)
    np.testing.assert_array_equal(same.segments, lines.segments)
    star = _lines([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]], [[0, 1], [0, 2], [0, 3]])
    no_points = slide_junctions(np.ones((5, 3)), star, np.full(5, -1), max_slide=0.03, step=0.001, scale=0.003)
    np.testing.assert_array_equal(no_points.segments, star.segments)
    # A loop hanging from a stem (the walk along the loop comes back to the junction) and a
    # zero-length segment on the parent.
    lollipop = _lines([[0, 0, 0], [0, 0, 0.05], [0.02, 0, 0.07], [-0.02, 0, 0.07], [0, 0, 0.05]],
                      [[0, 1], [1, 2], [2, 3], [3, 1], [4, 0]])
    rng = np.random.default_rng(2)
    pts = rng.normal(0, 0.01, (300, 3)) + [0, 0, 0.05]
    owner, _ = associate_points(pts, lollipop, max_distance=0.05, spacing=0.001)
    out = slide_junctions(pts, lollipop, owner, max_slide=0.03, step=0.001, scale=0.003)
    assert len(out.segments) >= len(lollipop.segments) and np.isfinite(out.endpoints).all()
    with pytest.raises(ValueError, match="must be > 0"):
        slide_junctions(points, lines, np.zeros(0, int), max_slide=0, step=0.001, scale=0.003)


def test_tip_extends_to_the_last_points_but_not_across_a_gap():
    x = np.r_[np.linspace(0, 0.1, 201), np.linspace(0.13, 0.2, 100)]
    points = np.column_stack([x, 0 * x, 0 * x])
    short = _lines([[0.005, 0, 0], [0.09, 0, 0]], [[0, 1]])
    out = extend_tips(points, short, lateral=0.002, max_extension=0.05, max_step=0.002)
    np.testing.assert_allclose(out.endpoints, [[0, 0, 0], [0.1, 0, 0]], atol=1e-9)  # both tips, not to 0.2
    capped = extend_tips(points, short, lateral=0.002, max_extension=0.004, max_step=0.002)
    assert abs(capped.endpoints[1, 0] - 0.094) < 1e-9
    # Points beside the line, beyond ``lateral``, do not count.
    off = np.column_stack([np.linspace(0.09, 0.12, 50), np.full(50, 0.01), np.zeros(50)])
    assert extend_tips(off, short, lateral=0.002, max_extension=0.05, max_step=0.002).endpoints[1, 0] == 0.09


def test_tips_edge_cases():
    loop = _lines([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1], [1, 2], [2, 0]])
    np.testing.assert_array_equal(extend_tips(np.ones((3, 3)), loop, lateral=0.01, max_extension=0.1, max_step=0.01).endpoints,
                                  loop.endpoints)
    line = _lines([[0, 0, 0], [1, 0, 0]], [[0, 1]])
    np.testing.assert_array_equal(extend_tips(np.zeros((0, 3)), line, lateral=0.01, max_extension=0.1, max_step=0.01).endpoints,
                                  line.endpoints)
    with pytest.raises(ValueError, match="must be > 0"):
        extend_tips(np.zeros((0, 3)), line, lateral=0.01, max_extension=0.0, max_step=0.01)


def test_thesis_mode_and_zero_switch_both_off():
    assert SkeletonConfig.thesis().crotch_max_slide == 0 and SkeletonConfig.thesis().tip_max_extension == 0
    assert SkeletonConfig().scaled(0.5).crotch_max_slide == SkeletonConfig().crotch_max_slide / 2
    with pytest.raises(ValueError, match="crotch_max_slide"):
        SkeletonConfig(crotch_max_slide=-1)


def test_pipeline_puts_a_narrow_crotch_where_it_is():
    # A 25 degree branch from a thin stem: without the slide the junction sits where the two
    # tubes come a voxel apart, well above the crotch.
    rng = np.random.default_rng(3)
    points, _ = _stem_and_branch(25, rng)
    config, _ = auto_config(points)
    error = {}
    for name, cfg in (("slide", config), ("no slide", SkeletonConfig(**{**config.to_dict(), "crotch_max_slide": 0.0}))):
        skeleton = skeletonize(points, cfg)
        degree = np.bincount(skeleton.edges.ravel(), minlength=len(skeleton.nodes))
        junctions = skeleton.nodes[degree >= 3]
        assert len(junctions) == 1
        error[name] = np.linalg.norm(junctions[0] - [0, 0, 0.03])
    assert error["slide"] < 0.004
    assert error["slide"] < error["no slide"]


def test_a_crotch_on_a_node_of_the_grid_leaves_no_zero_length_segment():
    # The true crotch lies on a parent node at a whole number of steps from the junction: the
    # candidate there is not used to split the segment (it would leave one of no length).
    rng = np.random.default_rng(4)
    points, tip = _stem_and_branch(25, rng, crotch=0.009)
    lines = _lines([[0, 0, 0], [0, 0, 0.009], [0, 0, 0.029], [0, 0, 0.12], tip], [[0, 1], [1, 2], [2, 3], [2, 4]])
    owner, _ = associate_points(points, lines, max_distance=0.02, spacing=0.001)
    moved = slide_junctions(points, lines, owner, max_slide=0.04, step=0.005, scale=0.003)
    length = np.linalg.norm(moved.endpoints[moved.segments[:, 1]] - moved.endpoints[moved.segments[:, 0]], axis=1)
    assert length.min() > 0.001
    assert len(moved.segments) > len(lines.segments)  # it still slid, next to the node


def test_slide_and_tips_refuse_non_finite_endpoints_and_skip_degenerate_ones():
    bad = _lines([[0, 0, 0], [np.nan, 0, 0]], [[0, 1]])
    with pytest.raises(ValueError, match="finite"):
        slide_junctions(np.zeros((1, 3)), bad, np.zeros(1, int), max_slide=0.03, step=0.001, scale=0.003)
    with pytest.raises(ValueError, match="finite"):
        extend_tips(np.zeros((1, 3)), bad, lateral=0.002, max_extension=0.03, max_step=0.002)
    # A tip segment far shorter than a step has no direction to extend along.
    y = np.linspace(-0.03, 0.03, 100)
    crossing = np.column_stack([np.full(100, 0.05), y, np.zeros(100)])
    stub = _lines([[0.05, 0, 0], [0.05, 1e-15, 0]], [[0, 1]])
    np.testing.assert_array_equal(extend_tips(crossing, stub, lateral=0.002, max_extension=0.03, max_step=0.002).endpoints,
                                  stub.endpoints)
    # A junction with a zero-length segment is left alone.
    star = _lines([[0, 0, 0], [0, 0, 0], [0, 0, 0.1], [0.05, 0, 0.1]], [[0, 1], [0, 2], [0, 3]])
    pts = np.column_stack([np.zeros(50), np.zeros(50), np.linspace(0, 0.1, 50)])
    owner, _ = associate_points(pts, star, max_distance=0.02, spacing=0.001)
    assert len(slide_junctions(pts, star, owner, max_slide=0.03, step=0.001, scale=0.003).segments) == 3
