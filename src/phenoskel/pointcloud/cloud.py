"""The point-cloud type shared by every pipeline.

A :class:`PointCloud` holds (N, 3) points in metres, optional (N, 3) uint8 colours and any
number of per-point attributes (N,) such as ``"class"``, ``"instance"`` or ``"view"``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class PointCloud:
    """Points with optional colours and per-point attributes.

    Parameters
    ----------
    points : (N, 3) array
        Coordinates in metres; must be finite (see :meth:`from_arrays` to drop NaN rows).
    colors : (N, 3) uint8 array, optional
        RGB colours. Float colours in [0, 1] are converted to uint8.
    attributes : dict of str -> (N,) array
        Per-point scalars: ``"class"`` (label id), ``"instance"``, ``"view"`` (frame index) ...

    Examples
    --------
    >>> cloud = PointCloud(np.zeros((2, 3)), attributes={"class": np.array([1, 2])})
    >>> len(cloud), cloud.select(cloud.attributes["class"] == 1).points.shape
    (2, (1, 3))
    """

    points: np.ndarray
    colors: np.ndarray | None = None
    attributes: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.points = np.asarray(self.points, dtype=np.float64)
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            if self.points.size == 0:
                self.points = self.points.reshape(0, 3)
            else:
                raise ValueError(f"PointCloud: points must have shape (N, 3), got {self.points.shape}")
        bad = ~np.isfinite(self.points).all(axis=1)
        if bad.any():
            raise ValueError(
                f"PointCloud: {int(bad.sum())} of {len(self.points)} points are NaN or infinite; "
                "drop them first (PointCloud.from_arrays(..., drop_nonfinite=True))"
            )
        n = len(self.points)
        if self.colors is not None:
            self.colors = _as_uint8_colors(self.colors, n)
        self.attributes = dict(self.attributes)
        for name, values in self.attributes.items():
            values = np.asarray(values)
            if values.shape != (n,):
                raise ValueError(f"PointCloud: attribute {name!r} must have shape ({n},), got {values.shape}")
            self.attributes[name] = values

    @classmethod
    def from_arrays(
        cls,
        points: np.ndarray,
        colors: np.ndarray | None = None,
        attributes: dict[str, np.ndarray] | None = None,
        *,
        drop_nonfinite: bool = False,
    ) -> PointCloud:
        """Build a cloud, optionally dropping rows whose coordinates are NaN or infinite."""
        points = np.asarray(points, dtype=np.float64)
        attributes = dict(attributes or {})
        if drop_nonfinite and points.ndim == 2 and points.shape[1] == 3:
            keep = np.isfinite(points).all(axis=1)
            points = points[keep]
            colors = None if colors is None else np.asarray(colors)[keep]
            attributes = {k: np.asarray(v)[keep] for k, v in attributes.items()}
        return cls(points, colors, attributes)

    def __len__(self) -> int:
        return len(self.points)

    @property
    def is_empty(self) -> bool:
        return len(self.points) == 0

    def select(self, index: np.ndarray) -> PointCloud:
        """Subset by a boolean mask or an integer index array."""
        return PointCloud(
            self.points[index],
            None if self.colors is None else self.colors[index],
            {k: v[index] for k, v in self.attributes.items()},
        )

    def transformed(self, T: np.ndarray) -> PointCloud:
        """The cloud moved by a (4, 4) rigid transform."""
        T = np.asarray(T, dtype=float)
        return PointCloud(self.points @ T[:3, :3].T + T[:3, 3], self.colors, self.attributes)

    def with_attribute(self, name: str, values: np.ndarray) -> PointCloud:
        """A copy with one attribute added or replaced."""
        return PointCloud(self.points, self.colors, {**self.attributes, name: values})


def concatenate(clouds: list[PointCloud]) -> PointCloud:
    """Stack clouds. Colours are kept only if every cloud has them; attributes only if shared."""
    clouds = list(clouds)
    if not clouds:
        return PointCloud(np.empty((0, 3)))
    colors = None
    if all(c.colors is not None for c in clouds):
        colors = np.concatenate([c.colors for c in clouds])
    shared = set.intersection(*(set(c.attributes) for c in clouds))
    return PointCloud(
        np.concatenate([c.points for c in clouds]),
        colors,
        {k: np.concatenate([c.attributes[k] for c in clouds]) for k in sorted(shared)},
    )


def _as_uint8_colors(colors: np.ndarray, n: int) -> np.ndarray:
    colors = np.asarray(colors)
    if colors.shape != (n, 3):
        raise ValueError(f"PointCloud: colors must have shape ({n}, 3), got {colors.shape}")
    if colors.dtype == np.uint8:
        return colors
    if np.issubdtype(colors.dtype, np.floating):
        if colors.size and np.nanmax(colors) <= 1.0:
            colors = colors * 255.0
        return np.clip(np.nan_to_num(colors), 0, 255).round().astype(np.uint8)
    return np.clip(colors, 0, 255).astype(np.uint8)
