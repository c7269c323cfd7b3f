"""What the renderer draws: triangle meshes with a class, an instance and an appearance.

Class ids follow the vine label maps (0 background, 1 cane, 2 cordon, 3 post, 4 leaf, 5 sign);
the sorghum scenes use their own small table. Instance id 0 means "no instance".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

TEXTURES = ("plain", "bark", "seed_coat", "metal", "leaf", "checker")


@dataclass(frozen=True)
class Appearance:
    """Surface look of a mesh.

    Parameters
    ----------
    albedo : (3,) floats in [0, 1]
        Linear RGB reflectance.
    texture : str
        Procedural solid texture, one of ``TEXTURES``. ``"checker"`` uses the mesh's per-vertex
        ``uv`` (for the black-and-white fiducial sign); the others are evaluated on the world
        position of the hit point, so both stereo views see the same pattern.
    texture_scale : float
        Size of one texture feature, metres.
    texture_strength : float
        Relative albedo variation in [0, 1].
    """

    albedo: tuple[float, float, float] = (0.5, 0.5, 0.5)
    texture: str = "plain"
    texture_scale: float = 0.005
    texture_strength: float = 0.3

    def __post_init__(self) -> None:
        if self.texture not in TEXTURES:
            raise ValueError(f"Appearance: unknown texture {self.texture!r}; choose one of {TEXTURES}")


@dataclass
class Mesh:
    """A triangle mesh with labels.

    Parameters
    ----------
    vertices : (V, 3) float array, metres, world frame.
    triangles : (T, 3) int array of vertex indices.
    class_id : int
    instance_id : int
    appearance : Appearance
    uv : (V, 2) float array, optional
        Texture coordinates in [0, 1], needed by the ``"checker"`` texture.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    class_id: int
    instance_id: int = 0
    appearance: Appearance = field(default_factory=Appearance)
    uv: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.vertices = np.asarray(self.vertices, dtype=np.float64)
        self.triangles = np.asarray(self.triangles, dtype=np.int64)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise ValueError(f"Mesh: vertices must be (V, 3), got {self.vertices.shape}")
        if self.triangles.ndim != 2 or self.triangles.shape[1] != 3:
            raise ValueError(f"Mesh: triangles must be (T, 3), got {self.triangles.shape}")
        if self.triangles.size and (self.triangles.min() < 0 or self.triangles.max() >= len(self.vertices)):
            raise ValueError("Mesh: triangle indices out of range of the vertices")
        if self.uv is not None:
            self.uv = np.asarray(self.uv, dtype=np.float64)
            if self.uv.shape != (len(self.vertices), 2):
                raise ValueError(f"Mesh: uv must be (V, 2) = ({len(self.vertices)}, 2), got {self.uv.shape}")


@dataclass
class Scene:
    """A list of meshes. ``ground_height`` (metres, world z) adds an infinite ground plane
    of class 0 when not None, which the flash lights only where it is near the camera;
    ``ground_appearance`` is its look (a solid texture: ``"checker"`` falls back to 3D)."""

    meshes: list[Mesh] = field(default_factory=list)
    ground_height: float | None = None
    ground_appearance: Appearance = field(
        default_factory=lambda: Appearance(albedo=(0.30, 0.27, 0.20), texture="bark", texture_scale=0.05, texture_strength=0.5)
    )

    @property
    def triangle_count(self) -> int:
        return sum(len(m.triangles) for m in self.meshes)
