"""Read and write point clouds: PLY (binary or ASCII), PCD (ASCII or binary), XYZ, NPZ, LAS.

The format follows the file suffix. Colours travel as ``red green blue`` (PLY), packed ``rgb``
(PCD), three extra columns (XYZ) or a ``colors`` array (NPZ); every other per-point scalar
travels as an attribute of the same name (``class``, ``instance``, ``view`` ...).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from phenoskel.atomic import atomic_path
from phenoskel.pointcloud.cloud import PointCloud

SUFFIXES = (".ply", ".pcd", ".xyz", ".txt", ".npz", ".las", ".laz")
_COLOR_NAMES = (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue"))


def read_cloud(path: str | os.PathLike, *, nonfinite: str = "error") -> PointCloud:
    """Read a point cloud; the suffix picks the format.

    Parameters
    ----------
    path : path-like
        ``.ply``, ``.pcd``, ``.xyz``/``.txt``, ``.npz``, or ``.las``/``.laz`` (needs ``laspy``).
    nonfinite : {"error", "drop"}
        What to do with points whose coordinates are NaN or infinite (organised PCD files mark
        missing pixels so): raise a ``ValueError`` naming the file, or drop those rows.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "c.xyz"
    >>> write_cloud(p, PointCloud(np.eye(3)))
    >>> read_cloud(p).points.shape
    (3, 3)
    """
    path = Path(path)
    if nonfinite not in ("error", "drop"):
        raise ValueError(f"read_cloud: nonfinite must be 'error' or 'drop', got {nonfinite!r}")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such point-cloud file")
    reader = _READERS.get(path.suffix.lower())
    if reader is None:
        raise ValueError(f"{path}: unknown point-cloud format {path.suffix!r}; use one of {', '.join(SUFFIXES)}")
    try:
        points, colors, attributes = reader(path)
    except Exception as exc:  # parsers (plyfile, numpy, laspy) raise many types for a bad file
        raise ValueError(f"{path}: cannot read point cloud: {exc}") from exc
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3 or points.dtype.kind not in "fiu":
        raise ValueError(f"{path}: expected (N, 3) numeric point coordinates, got shape {points.shape} {points.dtype}")
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any() and nonfinite == "error":
        raise ValueError(
            f"{path}: {int(bad.sum())} of {len(points)} points are NaN or infinite "
            "(phenoskel skeletonize --drop-nonfinite or read_cloud(..., nonfinite='drop') skips them)"
        )
    try:
        return PointCloud.from_arrays(points, colors, attributes, drop_nonfinite=True)
    except (ValueError, TypeError, IndexError) as exc:  # colours or attributes of another length or kind
        raise ValueError(f"{path}: {exc}") from None


def write_cloud(path: str | os.PathLike, cloud: PointCloud, *, ascii: bool = False) -> None:
    """Write a point cloud atomically; the suffix picks the format (see :func:`read_cloud`).

    ``ascii=True`` writes text PLY or PCD instead of binary.
    """
    path = Path(path)
    writer = _WRITERS.get(path.suffix.lower())
    if writer is None:
        raise ValueError(f"{path}: cannot write format {path.suffix!r}; use .ply, .pcd, .xyz or .npz")
    with atomic_path(path) as tmp:
        writer(tmp, cloud, ascii)


# --- PLY ---------------------------------------------------------------------------------

def _read_ply(path: Path):
    from plyfile import PlyData

    _check_ply_counts(path)
    ply = PlyData.read(str(path))
    if "vertex" not in ply:
        raise ValueError("no 'vertex' element")
    v = ply["vertex"].data
    names = v.dtype.names
    for axis in "xyz":
        if axis not in names:
            raise ValueError(f"vertex element has no '{axis}' property (has {', '.join(names)})")
    points = np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)
    colors, used = None, {"x", "y", "z"}
    for triple in _COLOR_NAMES:
        if all(c in names for c in triple):
            colors = np.stack([v[c] for c in triple], axis=1)
            used |= set(triple)
            break
    attributes = {n: np.asarray(v[n]) for n in names if n not in used and v[n].ndim == 1}
    return points, colors, attributes


_PLY_SIZES = {"char": 1, "int8": 1, "uchar": 1, "uint8": 1, "short": 2, "int16": 2, "ushort": 2, "uint16": 2,
              "int": 4, "int32": 4, "uint": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}


def _check_ply_counts(path: Path) -> None:
    """Refuse element counts the file cannot hold before plyfile allocates them: it sizes its
    arrays from the header, and parses list properties element by element, so a count of a
    hundred million in a small file takes gigabytes and minutes."""
    with open(path, "rb") as f:
        head = f.read(65536)
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        return  # plyfile gives the reason
    body = path.stat().st_size - head.find(b"\n", end) - 1
    text = head[:end].decode("ascii", errors="replace").split("\n")
    binary = any(line.split()[:2] in (["format", "binary_little_endian"], ["format", "binary_big_endian"]) for line in text)
    need, count, name = 0, 0, ""
    for line in text + ["element end 0"]:
        words = line.split()
        if words[:1] == ["element"] and len(words) >= 3:
            need += count * (element_bytes if binary else 2 * max(properties, 1)) if name else 0
            name, properties, element_bytes = words[1], 0, 0
            count = int(words[2]) if words[2].isdigit() else 0
        elif words[:1] == ["property"] and len(words) >= 3:
            properties += 1
            kind = words[2] if words[1] == "list" else words[1]  # a list holds at least its length
            element_bytes += _PLY_SIZES.get(kind, 1)
    if need > body:
        raise ValueError(f"PLY header asks for at least {need} bytes of elements but the file holds {body} after its header")


def _write_ply(path: Path, cloud: PointCloud, ascii: bool) -> None:
    from plyfile import PlyData, PlyElement

    fields = [("x", "f8"), ("y", "f8"), ("z", "f8")]
    columns = [cloud.points[:, 0], cloud.points[:, 1], cloud.points[:, 2]]
    if cloud.colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        columns += [cloud.colors[:, 0], cloud.colors[:, 1], cloud.colors[:, 2]]
    for name, values in cloud.attributes.items():
        fields.append((name, _ply_dtype(values)))
        columns.append(values)
    data = np.empty(len(cloud), dtype=fields)
    for (name, _), col in zip(fields, columns):
        data[name] = col
    PlyData([PlyElement.describe(data, "vertex")], text=ascii).write(str(path))


def _ply_dtype(values: np.ndarray) -> str:
    # PLY has no 64-bit integers or booleans.
    kind, size = values.dtype.kind, values.dtype.itemsize
    if kind == "b":
        return "u1"
    if kind in "iu":
        return f"{kind}{min(size, 4)}"
    return "f8" if size >= 8 else "f4"


# --- PCD ---------------------------------------------------------------------------------

_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4",
              ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("I", 8): "i8", ("U", 8): "u8"}


def _read_pcd(path: Path):
    raw = path.read_bytes()
    header, offset = {}, 0
    while True:
        end = raw.find(b"\n", offset)
        if end < 0:
            raise ValueError("PCD header has no DATA line")
        line = raw[offset:end].decode("ascii", errors="replace").strip()
        offset = end + 1
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        header[key.upper()] = values
        if key.upper() == "DATA":
            break
    names = header["FIELDS"]
    sizes = [int(s) for s in header["SIZE"]]
    types = header["TYPE"]
    counts = [int(c) for c in header.get("COUNT", ["1"] * len(names))]
    npoints = int(header["POINTS"][0])
    dtype = np.dtype([(n, _PCD_TYPES[(t, s)]) if c == 1 else (n, _PCD_TYPES[(t, s)], (c,))
                      for n, s, t, c in zip(names, sizes, types, counts)])
    kind = header["DATA"][0].lower()
    if kind == "ascii":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # an empty body is checked against POINTS below
            table = np.loadtxt(raw[offset:].decode("ascii").splitlines(), ndmin=2)
        if table.shape != (npoints, sum(counts)):
            raise ValueError(f"PCD body has shape {table.shape}, header says {npoints} points x {sum(counts)} values")
        data = np.empty(npoints, dtype=dtype)
        col = 0
        for n, c in zip(names, counts):
            data[n] = table[:, col] if c == 1 else table[:, col:col + c]
            col += c
    elif kind == "binary":
        need = npoints * dtype.itemsize
        if len(raw) - offset < need:
            raise ValueError(f"PCD body is truncated: {len(raw) - offset} bytes, need {need}")
        data = np.frombuffer(raw, dtype=dtype, count=npoints, offset=offset)
    elif kind == "binary_compressed":
        data = _pcd_compressed_body(raw, offset, npoints, dtype)
    else:
        raise ValueError(f"PCD DATA {kind!r} is not supported (use ascii, binary or binary_compressed)")
    for axis in "xyz":
        if axis not in names:
            raise ValueError(f"PCD has no '{axis}' field (has {', '.join(names)})")
    points = np.stack([data["x"], data["y"], data["z"]], axis=1).astype(np.float64)
    colors = None
    for rgb_name in ("rgb", "rgba"):
        if rgb_name in names:
            # PCL packs colour as the bytes of a float32 (or a uint32): reinterpret, don't cast.
            packed = np.ascontiguousarray(data[rgb_name]).view(np.uint32)
            colors = np.stack([(packed >> 16) & 255, (packed >> 8) & 255, packed & 255], axis=1).astype(np.uint8)
    skip = {"x", "y", "z", "rgb", "rgba"}
    attributes = {n: np.array(data[n]) for n, c in zip(names, counts) if n not in skip and c == 1}
    return points, colors, attributes


def _pcd_compressed_body(raw: bytes, offset: int, npoints: int, dtype: np.dtype) -> np.ndarray:
    """PCL's ``binary_compressed`` body: two uint32 sizes, then LZF-compressed fields, each
    field's values stored together (x of every point, then y, ...)."""
    if len(raw) - offset < 8:
        raise ValueError("PCD binary_compressed body has no size header")
    packed, size = (int(v) for v in np.frombuffer(raw, dtype="<u4", count=2, offset=offset))
    need = npoints * dtype.itemsize
    if size != need:
        raise ValueError(f"PCD binary_compressed body unpacks to {size} bytes, header says {npoints} points x {dtype.itemsize} bytes")
    if len(raw) - offset - 8 < packed:
        raise ValueError(f"PCD body is truncated: {len(raw) - offset - 8} compressed bytes, need {packed}")
    if size > _LZF_MAX_RATIO * packed + 64:  # an LZF back reference unpacks 3 bytes to at most 264
        raise ValueError(f"PCD binary_compressed body claims {size} bytes from {packed}: not LZF data")
    body = _lzf_decompress(np.frombuffer(raw, dtype=np.uint8, count=packed, offset=offset + 8), size)
    data = np.empty(npoints, dtype=dtype)
    start = 0
    for name in dtype.names:
        field = dtype.fields[name][0]
        length = npoints * field.itemsize
        data[name] = np.frombuffer(body[start:start + length].tobytes(), dtype=field.base).reshape((npoints, *field.shape))
        start += length
    return data


_LZF_MAX_RATIO = 88


def _lzf_decompress(packed: np.ndarray, size: int) -> np.ndarray:
    """LZF (liblzf's format, used by PCL) -> ``size`` bytes; ValueError for corrupt data."""
    from phenoskel.pointcloud._lzf import lzf_decompress

    out, written = lzf_decompress(packed, size)
    if written < 0:
        raise ValueError(f"PCD binary_compressed body is corrupt (LZF data breaks at byte {-written - 1})")
    if written != size:
        raise ValueError(f"PCD binary_compressed body unpacks to {written} bytes, expected {size}")
    return out


def _write_pcd(path: Path, cloud: PointCloud, ascii: bool) -> None:
    fields = [("x", "f4"), ("y", "f4"), ("z", "f4")]
    columns = [cloud.points[:, 0], cloud.points[:, 1], cloud.points[:, 2]]
    if cloud.colors is not None:
        c = cloud.colors.astype(np.uint32)
        fields.append(("rgb", "u4"))
        columns.append((c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2])
    for name, values in cloud.attributes.items():
        dt = np.dtype(_ply_dtype(values))
        fields.append((name, dt.str[1:]))
        columns.append(values)
    data = np.empty(len(cloud), dtype=fields)
    for (name, _), col in zip(fields, columns):
        data[name] = col
    type_letter = {"f": "F", "u": "U", "i": "I"}
    header = "\n".join([
        "# .PCD v0.7 - written by phenoskel",
        "VERSION 0.7",
        "FIELDS " + " ".join(n for n, _ in fields),
        "SIZE " + " ".join(str(np.dtype(t).itemsize) for _, t in fields),
        "TYPE " + " ".join(type_letter[np.dtype(t).kind] for _, t in fields),
        "COUNT " + " ".join("1" for _ in fields),
        f"WIDTH {len(cloud)}", "HEIGHT 1", "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {len(cloud)}",
        f"DATA {'ascii' if ascii else 'binary'}",
    ]) + "\n"
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        if ascii:
            np.savetxt(f, np.column_stack([data[n].astype(np.float64) for n, _ in fields]), fmt="%.9g")
        else:
            f.write(data.tobytes())


# --- XYZ, NPZ, LAS -----------------------------------------------------------------------

def _read_xyz(path: Path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # an empty file is a valid empty cloud
        table = np.loadtxt(path, comments="#", ndmin=2)
    if table.size == 0:
        return np.empty((0, 3)), None, {}
    if table.shape[1] not in (3, 6):
        raise ValueError(f"expected 3 (x y z) or 6 (x y z r g b) columns, got {table.shape[1]}")
    colors = table[:, 3:6] if table.shape[1] == 6 else None
    if colors is not None and colors.max(initial=0) > 1.0:
        colors = colors.astype(np.uint8)
    return table[:, :3], colors, {}


def _write_xyz(path: Path, cloud: PointCloud, ascii: bool) -> None:
    table = cloud.points if cloud.colors is None else np.column_stack([cloud.points, cloud.colors])
    fmt = ["%.6f"] * 3 + (["%d"] * 3 if cloud.colors is not None else [])
    np.savetxt(path, table, fmt=fmt, header="x y z" + (" r g b" if cloud.colors is not None else ""))


def _read_npz(path: Path):
    with np.load(path, allow_pickle=False) as z:
        if "points" not in z:
            raise ValueError(f"NPZ has no 'points' array (has {', '.join(z.files)})")
        colors = z["colors"] if "colors" in z else None
        attributes = {k[5:]: z[k] for k in z.files if k.startswith("attr_")}
        return z["points"], colors, attributes


def _write_npz(path: Path, cloud: PointCloud, ascii: bool) -> None:
    arrays = {"points": cloud.points, **{f"attr_{k}": v for k, v in cloud.attributes.items()}}
    if cloud.colors is not None:
        arrays["colors"] = cloud.colors
    with open(path, "wb") as f:
        np.savez_compressed(f, **arrays)


def _read_las(path: Path):
    try:
        import laspy
    except ImportError as exc:
        raise ValueError("reading LAS/LAZ needs the optional extra: pip install 'phenoskel[las]'") from exc
    _check_las_counts(path)
    with laspy.open(str(path)) as reader:
        header = reader.header
        if path.suffix.lower() == ".las":  # LAZ points are compressed: their size is unknown here
            need = header.offset_to_point_data + header.point_count * header.point_format.size
            if need > path.stat().st_size:
                # laspy would allocate the header's count first: a few flipped bits ask for gigabytes
                raise ValueError(f"LAS header says {header.point_count} points ({need} bytes) but the file has "
                                 f"{path.stat().st_size} bytes")
        las = reader.read()
    points = np.stack([las.x, las.y, las.z], axis=1).astype(np.float64)
    colors = None
    if {"red", "green", "blue"} <= set(las.point_format.dimension_names):
        rgb = np.stack([las.red, las.green, las.blue], axis=1)
        colors = (rgb >> 8).astype(np.uint8) if rgb.max(initial=0) > 255 else rgb.astype(np.uint8)
    attributes = {"class": np.asarray(las.classification)} if "classification" in las.point_format.dimension_names else {}
    return points, colors, attributes


def _check_las_counts(path: Path) -> None:
    """Refuse record counts the file cannot hold: laspy reads (and appends) as many variable-
    length records as the header says, past the end of the file, so a few flipped bits of a
    header make it loop over billions of empty records."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(375)
    if len(head) < 227 or head[:4] != b"LASF":
        raise ValueError("not a LAS file (no LASF header)")
    vlrs = int.from_bytes(head[100:104], "little")
    if vlrs * 54 > size:  # a VLR header alone is 54 bytes
        raise ValueError(f"LAS header says {vlrs} variable-length records but the file has {size} bytes")
    if head[25] >= 4 and len(head) >= 247:
        evlrs = int.from_bytes(head[243:247], "little")
        if evlrs * 60 > size:  # an extended VLR header is 60 bytes
            raise ValueError(f"LAS header says {evlrs} extended variable-length records but the file has {size} bytes")


_READERS = {".ply": _read_ply, ".pcd": _read_pcd, ".xyz": _read_xyz, ".txt": _read_xyz,
            ".npz": _read_npz, ".las": _read_las, ".laz": _read_las}
_WRITERS = {".ply": _write_ply, ".pcd": _write_pcd, ".xyz": _write_xyz, ".txt": _write_xyz, ".npz": _write_npz}
