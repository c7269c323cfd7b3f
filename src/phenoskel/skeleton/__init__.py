"""Plant skeletonization (thesis Sec. 5.3.2): cloud -> graph -> MST -> topology -> lines.

>>> from phenoskel.skeleton import skeletonize, SkeletonConfig, write_skeleton
"""

from phenoskel.skeleton.config import SkeletonConfig
from phenoskel.skeleton.pipeline import skeletonize
from phenoskel.skeleton.skeleton import (
    Skeleton,
    read_ply,
    save_three_views,
    skeleton_from_segments,
    write_ply,
    write_segments_csv,
    write_skeleton,
    write_swc,
)

__all__ = [
    "Skeleton",
    "SkeletonConfig",
    "read_ply",
    "save_three_views",
    "skeleton_from_segments",
    "skeletonize",
    "write_ply",
    "write_segments_csv",
    "write_skeleton",
    "write_swc",
]
