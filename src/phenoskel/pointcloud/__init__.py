"""Point clouds: the :class:`PointCloud` type, file I/O and filters."""

from phenoskel.pointcloud.cloud import PointCloud, concatenate
from phenoskel.pointcloud.filters import (
    radius_outlier_mask,
    remove_radius_outliers,
    remove_statistical_outliers,
    statistical_outlier_mask,
    voxel_downsample,
    voxel_indices,
)
from phenoskel.pointcloud.io import read_cloud, write_cloud

__all__ = [
    "PointCloud",
    "concatenate",
    "radius_outlier_mask",
    "read_cloud",
    "remove_radius_outliers",
    "remove_statistical_outliers",
    "statistical_outlier_mask",
    "voxel_downsample",
    "voxel_indices",
    "write_cloud",
]
