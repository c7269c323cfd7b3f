"""Grapevine analysis (thesis Ch. 5): the vine pipeline, reprojection IoU, pruning weight (the skeletonizer is phenoskel.skeleton)."""
