"""Baselines of the thesis's comparisons, run by the same evaluation as the method."""

from phenoskel.skeleton.baselines.adtree import AdTreeConfig, adtree_skeleton
from phenoskel.skeleton.baselines.laplacian import LaplacianConfig, laplacian_skeleton

__all__ = ["AdTreeConfig", "LaplacianConfig", "adtree_skeleton", "laplacian_skeleton"]
