"""Typed configuration of the skeletonizer (thesis Sec. 5.3.2).

Every value the thesis gives is here with its section in a comment. Values the thesis leaves
open (voxel size, delta_l, segment length, contraction, line springs) are ours and say so.
Improvements over the thesis are on by default and switched off by
:meth:`SkeletonConfig.thesis`:

- ``line_objective="cylinder"``: fit the cane axis (distance to the axis minus the radius)
  instead of point-to-line MSE, which a one-sided stereo view pulls toward the seen surface;
- ``fit_rounds=3``: points are re-associated to the fitted lines and fitted twice more, with
  a Cauchy loss (``robust_scale`` 3 mm) so points of a crossing cane barely pull;
- ``crotch_max_slide=0.05``: before each later round a three-way junction slides along its
  parent to where its branch leaves (a narrow crotch sits a voxel too far out otherwise);
- ``tip_max_extension=0.04``: tips move out to the last points ahead of them;
- ``bridge_gaps=True``: join cluster ends that line up across a gap longer than r_s;
- ``close_leaf_to_any=True``: a broken loop is re-closed even when only one side of the
  MST's break is a leaf (two canes that merge where they touch);
- ``contraction_min_spread=0.003`` with 20 contraction steps (thesis(): 0 and 10): nodes on
  a thin cane's axis stop moving, so canes 1-3 cm apart are not pulled onto one line;
- ``prior_weight=0.1``: with axis distances from the cylinder fit the 5 mm radius prior is
  needed only where a segment has few points; at the thesis weight (gamma_p = k) it pulls an
  8 mm cane to 6.6 mm and a 2 cm cordon to 1.1 cm.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

LineObjective = Literal["point_to_line", "cylinder"]

# Every field that is a length. They scale together with the plant (``SkeletonConfig.scaled``);
# the defaults are for vines (canes of 2-8 mm radius, 1 cm voxels). ``line_tension`` compares
# squared lengths with squared lengths and needs no scaling.
LENGTH_FIELDS = (
    "voxel_size", "contraction_min_spread", "contraction_radius", "radius_search",
    "loop_min_graph_distance", "barb_length", "segment_length", "cylinder_min_radius",
    "robust_scale", "max_endpoint_shift", "radius_prior", "min_radius", "max_radius",
    "bridge_max_gap", "mask_bridge_max_gap", "min_cluster_length", "crotch_max_slide", "tip_max_extension",
)


@dataclass(frozen=True)
class SkeletonConfig:
    """Parameters of :func:`phenoskel.skeleton.skeletonize`. Lengths in metres.

    Examples
    --------
    >>> SkeletonConfig().radius_search
    0.025
    >>> SkeletonConfig.thesis().line_objective
    'point_to_line'
    """

    # Locally connected graph and MST path
    voxel_size: float = 0.01  # downsampling before the graph; the thesis gives no value (ours)
    contraction_iterations: int = 20  # steps pulling nodes onto the axis (ours; thesis(): 10; 3 left trunks hollow)
    contraction_min_spread: float = 0.003  # stop a node below this RMS spread across its axis; thesis(): 0 (ours)
    contraction_radius: float = 0.025  # neighbourhood of those steps (ours, = r_s)
    radius_search: float = 0.025  # r_s, Sec. 5.3.2 "Connect components"
    min_cluster_nodes: int = 3  # clusters with fewer downsampled nodes are noise (ours)
    # Clusters shorter than this after bridging are dropped; 0 keeps all (ours). Stereo clouds
    # leave many 1-5 cm fragments of stray points; the vine pipeline sets 15 cm.
    min_cluster_length: float = 0.0

    # Close MST cycles
    loop_min_graph_distance: float = 0.10  # delta_l, Sec. 5.3.2; no value given (ours, 4 r_s)
    close_leaf_to_any: bool = True  # thesis: False (leaf-to-leaf only, Sec. 5.3.2)
    loop_max_angle_deg: float = 45.0  # a leaf-to-any closure must continue the leaf (ours)

    # Remove barbs
    barb_length: float = 0.03  # delta_b, Sec. 5.3.2 "Remove barbs"

    # Get lines along topology
    segment_length: float = 0.04  # target line length along a topological edge (ours)
    line_objective: LineObjective = "cylinder"  # thesis: "point_to_line" (Sec. 5.3.2)
    fit_rounds: int = 3  # associate-and-fit rounds; thesis: 1; rounds > 1 use line_objective
    cylinder_min_radius: float = 0.008  # thinner segments keep point-to-line (ours, swept 0-8 mm)
    robust_scale: float = 0.003  # Cauchy loss scale of rounds > 1; thesis: 0 = squares (ours)
    # The Cauchy scale of a point-to-line segment is at least this times the mean distance of
    # its points (ours): below it a full tube or a flat blade pulls the line onto its surface.
    # 0 for vines (one-sided canes, their figures); scale.auto_config sets it on smaller plants.
    robust_per_spread: float = 0.0
    line_tension: float = 1e-3  # spring term keeping segment chains taut; 0 = bare thesis (ours)
    # Bending term on chains (ours): stops a chain zigzagging across a leaf blade wider than its
    # segments are long. 0 for vines (their figures); scale.auto_config sets it on smaller plants.
    line_bending: float = 0.0
    crotch_max_slide: float = 0.05  # farthest a junction slides along its parent to the crotch; 0 = off (ours)
    tip_max_extension: float = 0.04  # farthest a tip moves out to the last points ahead of it; 0 = off (ours)
    max_endpoint_shift: float = 0.025  # L-BFGS-B box around each start position (ours, = r_s)
    max_batch_endpoints: int = 3000  # states per L-BFGS-B batch, Sec. 5.3.2 (value ours)
    max_iterations: int = 40  # L-BFGS-B iterations per batch and round (ours; thesis(): 50, one round)
    max_fit_points: int = 120_000  # random subset of points used by the fit (ours)

    # Radius estimation
    radius_prior: float = 0.005  # r_prior = 5 mm, Sec. 5.3.2 "Radius Estimation"
    prior_weight: float = 0.1  # gamma_p / k; thesis: 1 (gamma_p = k, Sec. 5.3.2), see thesis()
    smoothing_weight: float = 0.1  # gamma_s / k, Sec. 5.3.2 (gamma_s = 0.1 k)
    min_radius: float = 0.001  # radii are clipped to [min_radius, max_radius] (ours)
    max_radius: float = 0.05

    # One-sided view (not in the thesis): the direction the stereo camera looks along, in the
    # cloud's frame; thin canes' lines are moved 2r/pi along it (ours). None = unknown, no move.
    view_direction: tuple[float, float, float] | None = None

    # Gap bridging (not in the thesis; Sec. 5.3.2 notes gaps > r_s split clusters)
    bridge_gaps: bool = True
    bridge_max_gap: float = 0.08  # longest gap bridged (ours)
    bridge_max_angle_deg: float = 30.0  # max angle between end directions and the gap (ours)
    # Mask-guided bridging (ours; only where the caller passes mask views to skeletonize): a
    # gap whose straight segment lands on mask pixels in the views that see it is bridged.
    mask_bridge_max_gap: float = 0.15  # longest gap bridged on the masks' word (ours)
    mask_bridge_max_angle_deg: float = 60.0  # looser than bridge_max_angle_deg: the masks decide (ours)
    mask_bridge_min_support: float = 0.8  # share of the gap on mask pixels for a view to agree (ours)
    mask_bridge_min_views: int = 2  # agreeing views needed, and at least half of those that see it (ours)

    def __post_init__(self) -> None:
        positive = (
            "voxel_size", "contraction_radius", "radius_search", "barb_length", "segment_length", "radius_prior",
            "min_radius", "max_radius", "bridge_max_gap", "max_endpoint_shift", "mask_bridge_max_gap",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"SkeletonConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("crotch_max_slide", "tip_max_extension", "min_cluster_length", "robust_scale", "robust_per_spread", "line_bending", "contraction_min_spread", "cylinder_min_radius", "line_tension", "contraction_iterations", "loop_min_graph_distance", "prior_weight", "smoothing_weight"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"SkeletonConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        if self.line_objective not in ("point_to_line", "cylinder"):
            raise ValueError(
                "SkeletonConfig.line_objective must be 'point_to_line' or 'cylinder', "
                f"got {self.line_objective!r}"
            )
        if self.view_direction is not None:
            try:
                view = tuple(float(v) for v in self.view_direction)
            except (TypeError, ValueError):
                view = ()
            if len(view) != 3 or not all(math.isfinite(v) for v in view) or not any(view):
                raise ValueError(
                    f"SkeletonConfig.view_direction must be 3 finite numbers, not all 0, got {self.view_direction!r}"
                )
            object.__setattr__(self, "view_direction", view)  # JSON/YAML give lists
        if self.min_radius >= self.max_radius:
            raise ValueError("SkeletonConfig.min_radius must be below max_radius")
        if not 0 < self.mask_bridge_min_support <= 1:
            raise ValueError(f"SkeletonConfig.mask_bridge_min_support must be in (0, 1], got {self.mask_bridge_min_support!r}")
        for name in ("fit_rounds", "min_cluster_nodes", "mask_bridge_min_views", "max_batch_endpoints", "max_iterations", "max_fit_points"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"SkeletonConfig.{name} must be >= 1, got {getattr(self, name)!r}")

    @classmethod
    def thesis(cls, **overrides: Any) -> "SkeletonConfig":
        """Sec. 5.3.2 as published: point-to-line fit, no gap bridging, gamma_p = k.

        Our choices where the thesis is silent keep their earlier values here (10 contraction
        steps without stopping, one fit round of 50 iterations), so thesis-mode figures stay
        comparable across versions.
        """
        thesis = {
            "line_objective": "point_to_line", "bridge_gaps": False, "prior_weight": 1.0,
            "close_leaf_to_any": False, "contraction_iterations": 10, "contraction_min_spread": 0.0,
            "fit_rounds": 1, "max_iterations": 50, "robust_scale": 0.0, "crotch_max_slide": 0.0, "tip_max_extension": 0.0,
        }
        return cls(**{**thesis, **overrides})

    def scaled(self, factor: float, *, keep: tuple[str, ...] | frozenset[str] = ()) -> "SkeletonConfig":
        """Every length field times ``factor``, except the fields named in ``keep``.

        >>> SkeletonConfig().scaled(0.2).voxel_size
        0.002
        """
        if not (math.isfinite(factor) and factor > 0):
            raise ValueError(f"SkeletonConfig.scaled: factor must be a finite number > 0, got {factor!r}")
        values = {name: float(f"{getattr(self, name) * factor:.12g}") for name in LENGTH_FIELDS if name not in keep}
        return dataclasses.replace(self, **values)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "SkeletonConfig":
        """Build from a mapping (a JSON/YAML file); unknown keys raise ``ValueError``."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"unknown skeleton config keys: {', '.join(unknown)}")
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)
