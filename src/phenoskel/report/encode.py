"""What the report inlines: PNG data URIs (optionally shrunk) and the 3D view's data.

The 3D data of a scan is one JSON object: every layer's coordinates as little-endian int16
on a common grid (``origin`` + ``scale`` metres per step, the scan's extent over 32,000
steps: 0.1 mm for a 3 m vine), zlib-compressed and in base64 (the browser inflates them with
its own ``DecompressionStream``), so a few thousand points cost a few tens of kilobytes; a
skeleton's segments share their ends and compress to about 60 %.
"""

from __future__ import annotations

import base64
import io
import zlib
from pathlib import Path

import numpy as np

from phenoskel.report.read import Layer

_STEPS = 32000  # int16 grid half-width: the scan's half extent maps to this many steps


def png_data_uri(path: str | Path, *, max_width: int | None = None, colors: int | None = None) -> tuple[str, int, int]:
    """``data:image/png;base64,...`` of the image at ``path``, with its width and height.

    Parameters
    ----------
    path : path
        A PNG (or any image Pillow reads).
    max_width : int, optional
        Shrink (keeping the aspect ratio) to at most this many pixels wide.
    colors : int, optional
        Quantise to a palette of this many colours: 3-4x smaller for the overlays and plots of
        a batch report.

    Returns
    -------
    (str, int, int)
        The data URI, width and height in pixels.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from PIL import Image
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "a.png"
    >>> Image.new("RGB", (400, 200), "white").save(path)
    >>> uri, width, height = png_data_uri(path, max_width=100)
    >>> uri.startswith("data:image/png;base64,"), width, height
    (True, 100, 50)
    """
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    try:
        with Image.open(path) as opened:
            image = opened.convert("RGBA" if opened.mode in ("RGBA", "LA", "P") else "RGB")
    except UnidentifiedImageError:
        raise ValueError(f"{path}: not a readable image") from None
    if image.mode == "RGBA" and image.getextrema()[3][0] == 255:
        image = image.convert("RGB")  # an opaque plot: no alpha channel to store
    if max_width is not None and image.width > max_width:
        height = max(1, round(image.height * max_width / image.width))
        image = image.resize((max_width, height), Image.Resampling.LANCZOS)
    if colors is not None:
        method = Image.Quantize.FASTOCTREE if image.mode == "RGBA" else Image.Quantize.MEDIANCUT
        image = image.quantize(colors=colors, method=method, dither=Image.Dither.NONE)
    buffer = io.BytesIO()
    image.save(buffer, format="PNG", optimize=True)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii"), image.width, image.height


def view_data(layers: list[Layer], *, points: int, seed: int = 0) -> dict | None:
    """The 3D view of a scan: its layers read, clouds subsampled to ``points`` in all, encoded.

    A cloud's share of ``points`` follows its size (a layer's ``share`` caps it); the skeleton
    is kept whole. Returns None when there is nothing to draw.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from phenoskel.pointcloud import PointCloud
    >>> from phenoskel.pointcloud.io import write_cloud
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "cane.ply"
    >>> write_cloud(path, PointCloud(np.random.default_rng(0).random((500, 3))))
    >>> data = view_data([Layer("cane", "points", path, "#d9a441")], points=100)
    >>> data["layers"][0]["n"]
    100
    """
    if points < 0:
        raise ValueError(f"points must be >= 0, got {points}")
    read = [(layer, *_read_layer(layer)) for layer in layers]
    read = [(layer, xyz, extra) for layer, xyz, extra in read if len(xyz)]
    if not read:
        return None
    clouds = [(layer, xyz) for layer, xyz, _ in read if layer.kind == "points"]
    budget = _point_budget([len(xyz) for _, xyz in clouds], [layer.share for layer, _ in clouds], points)
    everything = np.concatenate([xyz.reshape(-1, 3) for _, xyz, _ in read])
    low, high = everything.min(axis=0), everything.max(axis=0)
    origin = (low + high) / 2
    scale = float(max((high - low).max() / 2, 1e-9)) / _STEPS
    rng = np.random.default_rng(seed)
    out = []
    for layer, xyz, extra in read:
        entry = {"name": layer.name, "kind": layer.kind, "color": layer.color, "size": layer.size}
        if layer.kind == "points":
            keep = budget.pop(0)
            if keep < len(xyz):
                index = np.sort(rng.choice(len(xyz), size=keep, replace=False))
                xyz = xyz[index]
                extra = None if extra is None else extra[index]
            if keep == 0:
                continue
        entry["n"] = int(len(xyz))
        entry["xyz"] = _packed(np.clip(np.rint((xyz.reshape(-1, 3) - origin) / scale), -32767, 32767).astype("<i2"))
        if extra is not None:
            entry["extra"] = _packed(np.asarray(extra, dtype="<u2" if layer.kind == "segments" else np.uint8))
        out.append(entry)
    return {"origin": [float(v) for v in origin], "scale": scale, "packing": "zlib", "layers": out}


def _read_layer(layer: Layer):
    """(xyz, extra) of a layer: points (N, 3) with RGB (N, 3) uint8 when its colour is ``"rgb"``,
    or segments (S, 2, 3) with their cluster ids."""
    if layer.kind == "segments":
        return _read_segments(layer.path)
    from phenoskel.pointcloud.io import read_cloud

    cloud = read_cloud(layer.path, nonfinite="drop")
    colors = cloud.colors if layer.color == "rgb" else None
    if layer.color == "rgb" and colors is None:
        colors = np.full((len(cloud), 3), 128, np.uint8)
    return np.asarray(cloud.points, dtype=np.float64), colors


def _read_segments(path: Path):
    """Segments and cluster ids of a skeleton's segments.csv (start_x..end_z, cluster)."""
    import pandas as pd

    try:
        table = pd.read_csv(path)
    except pd.errors.EmptyDataError:
        return np.empty((0, 2, 3)), np.empty(0, np.uint16)
    except pd.errors.ParserError as exc:
        raise ValueError(f"{path}: not a readable segments table ({' '.join(str(exc).split())[:200]})") from None
    columns = ["start_x", "start_y", "start_z", "end_x", "end_y", "end_z"]
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise ValueError(f"{path}: no column(s) {', '.join(missing)}; expected a skeleton's segments.csv")
    xyz = table[columns].to_numpy(dtype=np.float64).reshape(-1, 2, 3)
    finite = np.isfinite(xyz).all(axis=(1, 2))
    cluster = table["cluster"].to_numpy() if "cluster" in table.columns else np.zeros(len(table))
    cluster = np.nan_to_num(np.asarray(cluster, dtype=np.float64), nan=0).astype(np.int64) % 65536
    return xyz[finite], cluster[finite].astype(np.uint16)


def _point_budget(sizes: list[int], shares: list[float], total: int) -> list[int]:
    """Points kept of each cloud. A cloud with a ``share`` below 1 (seed sites, cordon: small or
    context) first gets what it has, up to that share of ``total``; the clouds of share 1
    split the rest in proportion to their sizes, never more than they have.

    Examples
    --------
    >>> _point_budget([10000, 30000], [1.0, 1.0], 2000)
    [500, 1500]
    >>> _point_budget([500000, 3000, 4], [1.0, 0.25, 0.25], 20000)
    [16996, 3000, 4]
    """
    keep = [min(n, int(share * total)) if share < 1 else 0 for n, share in zip(sizes, shares)]
    left = max(total - sum(keep), 0)
    rest = [i for i, share in enumerate(shares) if share >= 1]
    while left > 0 and rest:
        weight = sum(sizes[i] - keep[i] for i in rest)
        if weight <= 0:
            break
        given = 0
        for i in rest:
            add = min(sizes[i] - keep[i], int(left * (sizes[i] - keep[i]) / weight))
            keep[i] += add
            given += add
        rest = [i for i in rest if keep[i] < sizes[i]]
        left -= given
        if given == 0:  # rounding left a few points: the largest remaining cloud takes them
            i = max(rest, key=lambda j: sizes[j] - keep[j])
            add = min(left, sizes[i] - keep[i])
            keep[i] += add
            left -= add
            rest = [j for j in rest if keep[j] < sizes[j]]
    return keep


def _packed(values: np.ndarray) -> str:
    """base64 of the zlib-compressed bytes of ``values`` (the browser's "deflate" format)."""
    return base64.b64encode(zlib.compress(np.ascontiguousarray(values).tobytes(), 9)).decode("ascii")
