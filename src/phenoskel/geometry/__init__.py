"""Poses, pinhole cameras and rectified stereo rigs (metres, pixels, OpenCV frames)."""

from phenoskel.geometry.camera import PinholeCamera, project_points
from phenoskel.geometry.pose import (
    axis_angle_from_rotation,
    check_pose,
    compose,
    invert_pose,
    look_at,
    make_pose,
    perturb_pose,
    pose_error,
    rotation_from_axis_angle,
    transform_points,
)
from phenoskel.geometry.rig import StereoRig

__all__ = [
    "PinholeCamera",
    "StereoRig",
    "axis_angle_from_rotation",
    "check_pose",
    "compose",
    "invert_pose",
    "look_at",
    "make_pose",
    "perturb_pose",
    "pose_error",
    "project_points",
    "rotation_from_axis_angle",
    "transform_points",
]
