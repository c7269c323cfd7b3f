"""Grapevine analysis (thesis Ch. 5): skeletonization, reprojection IoU, pruning weight."""
