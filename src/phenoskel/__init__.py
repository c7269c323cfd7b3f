"""phenoskel: 3D plant phenotyping and skeletonization for agricultural robotics.

The package follows the thesis "Phenotyping and Skeletonization for Agricultural Robotics":
``sorghum`` (Ch. 3), ``segmentation`` (Ch. 4), ``vine`` (Ch. 5). Shared building blocks live in
``geometry`` (poses, cameras, stereo rigs), ``pointcloud`` (clouds, I/O, filters), ``render``
(flash-stereo ray casting), ``stereo`` (SGBM), ``synth`` (procedural scenes) and ``datasets``.
"""

__version__ = "0.1.0"
