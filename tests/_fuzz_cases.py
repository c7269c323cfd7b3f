"""Fuzz cases for every reader of phenoskel, shared by tests/test_fuzz_readers.py and
benchmarks/fuzz_readers.py.

Each reader gets three kinds of input, drawn by hypothesis:

- garbage: random bytes;
- mutated: a valid file with bytes flipped, inserted, deleted, repeated or cut off;
- structured but wrong: the right syntax with wrong content (a JSON field replaced by any
  JSON value, a PLY/PCD header with other counts and types, CSV cells of any text, arrays of
  any shape and dtype).

The contract (:func:`run_case`): a reader returns, or raises ``ValueError`` / ``OSError``
whose message names the file (or folder) it was given. Anything else is a failure.
"""

from __future__ import annotations

import io
import json
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from hypothesis import strategies as st

W, H = 8, 6


@dataclass(frozen=True)
class Reader:
    """One reader: the file name it reads, valid seed files, a call, and wrong-content inputs."""

    name: str
    file_name: str  # written in the case folder; the reader is given `target(folder)`
    seeds: Callable[[], list[bytes]]
    call: Callable[[Path], object]  # called with the case folder
    structured: Callable[[], st.SearchStrategy[bytes]] | None = None
    target: Callable[[Path], Path] = lambda folder: folder  # what the message must name
    available: Callable[[], bool] = lambda: True


# --- seeds ----------------------------------------------------------------------------------

def _cloud():
    from phenoskel.pointcloud import PointCloud

    rng = np.random.default_rng(0)
    return PointCloud(rng.uniform(-1, 1, (12, 3)), rng.integers(0, 256, (12, 3)).astype(np.uint8),
                      {"class": rng.integers(0, 6, 12).astype(np.uint8)})


def _cloud_bytes(suffix: str, **kwargs) -> bytes:
    from phenoskel.pointcloud import write_cloud

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"c{suffix}"
        write_cloud(path, _cloud(), **kwargs)
        return path.read_bytes()


def _compressed_pcd() -> bytes:
    from _lzf import compressed_pcd

    cloud = _cloud()
    x, y, z = cloud.points.astype(np.float32).T
    return compressed_pcd({"x": x, "y": y, "z": z, "class": cloud.attributes["class"]},
                          {"x": 4, "y": 4, "z": 4, "class": 1}, {"x": "F", "y": "F", "z": "F", "class": "U"})


def _las() -> bytes:
    import laspy

    cloud = _cloud()
    las = laspy.create(point_format=3, file_version="1.2")
    las.x, las.y, las.z = cloud.points.T
    las.classification = cloud.attributes["class"]
    buffer = io.BytesIO()
    las.write(buffer)
    return buffer.getvalue()


def _png(array: np.ndarray) -> bytes:
    import cv2

    ok, data = cv2.imencode(".png", array)
    assert ok
    return data.tobytes()


def _calibration() -> dict:
    from phenoskel.datasets.io import calibration_dict
    from phenoskel.geometry import PinholeCamera, StereoRig

    return calibration_dict(StereoRig(PinholeCamera.from_fov(width=W, height=H, hfov_deg=60), baseline=0.1))


def _calibration_yaml() -> bytes:
    values = _calibration()
    K = values["camera_matrix"]
    return ("%YAML:1.0\n---\nK: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: ["
            + ", ".join(f"{v:.6g}" for row in K for v in row) + " ]\n"
            f"image_width: {W}\nimage_height: {H}\nbaseline: 0.1\n").encode()


def _scan_json() -> dict:
    return {"format": "phenoskel.scan", "version": 1, "name": "s", "frames": ["f0", "f1"], "metadata": {"lighting": "day"}}


def _model_meta() -> dict:
    from phenoskel.segmentation import DEFAULT_CHECKPOINT

    return json.loads(DEFAULT_CHECKPOINT.with_suffix(".json").read_text())


def _pruning_model() -> dict:
    return {"kind": "phenoskel.pruning_weight.zscored_linear", "features": ["cane_voxels", "skeleton_length"],
            "mean": [2000.0, 30.0], "std": [500.0, 8.0], "coef": [0.3, 0.1], "intercept": 1.1}


DATASET_CSV = (b"scan,seed,vigour,lighting,frames,cane_count,neighbour_cane_count,cane_length_m,pruning_weight_kg,"
               b"pruning_weight_true_kg,has_sign\nvine_0000,1,0.5,day,14,20,4,12.5,1.1,1.05,False\n"
               b"vine_0001,2,0.7,night,14,25,3,15.0,1.4,1.38,True\n")
PHENOTYPES_CSV = (b"scan,cane_voxels,cordon_voxels,pole_distance,skeleton_length,cane_pixels,pruning_weight\n"
                  b"vine_0,2000,800,1.2,20,100000,0.9\nvine_1,2500,820,1.3,25,120000,1.1\n")


def _ground_truth() -> bytes:
    from phenoskel.datasets.scan import Branch, VineGroundTruth
    from phenoskel.datasets.synthetic import _write_ground_truth

    truth = VineGroundTruth([Branch(np.array([[0, 0, 1.0], [0.1, 0, 1.0]]), np.full(2, 0.005))],
                            [Branch(np.array([[0, 0, 0.0], [0, 0, 1.0]]), np.full(2, 0.02))], 1.0, 0.98, {"seed": 1})
    with tempfile.TemporaryDirectory() as tmp:
        _write_ground_truth(truth, Path(tmp) / "ground_truth.npz")
        return (Path(tmp) / "ground_truth.npz").read_bytes()


# --- template folders (scan and real-scan layouts without their index file) ----------------

_TEMPLATES: dict[str, Path] = {}


def _template(kind: str) -> Path:
    """A scan folder (kind "scan") or generic real-scan folder ("real"), made once per process."""
    if kind not in _TEMPLATES:
        from phenoskel.datasets import Frame, Scan, write_scan
        from phenoskel.geometry import PinholeCamera, StereoRig

        root = Path(tempfile.mkdtemp(prefix="phenoskel-fuzz-"))
        rig = StereoRig(PinholeCamera.from_fov(width=W, height=H, hfov_deg=60), baseline=0.1)
        image = np.zeros((H, W, 3), np.uint8)
        folder = write_scan(Scan("s", [Frame(f, image, image, rig, np.eye(4)) for f in ("f0", "f1")]), root / "s",
                            contact_sheet=False)
        if kind == "real":
            real = root / "real"
            for sub in ("left", "right"):
                (real / sub).mkdir(parents=True)
                for name in ("a", "b"):
                    shutil.copy(folder / "frames" / "f0" / "left.png", real / sub / f"{name}.png")
            (real / "calibration.json").write_text(json.dumps(_calibration()))
            folder = real
        _TEMPLATES[kind] = folder
    return _TEMPLATES[kind]


def _in_template(kind: str, index: str, reader):
    """A call that reads a copy of the template folder with the case's file as ``index``."""

    def call(case: Path):
        folder = case / "scan"
        if not folder.exists():
            shutil.copytree(_template(kind), folder, dirs_exist_ok=True)
        shutil.copy(case / index, folder / index)
        return reader(folder)

    return call


# --- structured-but-wrong inputs ------------------------------------------------------------

JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-10**12, 10**12) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=20) | st.sampled_from(["../x", "/etc/passwd", "a/b", "..", "", "f0", "f1", "\x00"]),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5),
    max_leaves=12,
)


def _json_variants(valid: dict) -> st.SearchStrategy[bytes]:
    """``valid`` with a field replaced by any JSON value, removed, or the whole document replaced."""

    @st.composite
    def variant(draw):
        doc = json.loads(json.dumps(valid))
        action = draw(st.sampled_from(["replace", "remove", "nest", "whole", "add"]))
        node = doc
        keys = list(node)
        while True:  # walk down to a random field
            key = draw(st.sampled_from(keys))
            child = node[key] if isinstance(node, dict) else node[key]
            if isinstance(child, (dict, list)) and child and draw(st.booleans()):
                node, keys = child, (list(child) if isinstance(child, dict) else list(range(len(child))))
                continue
            break
        if action == "whole":
            doc = draw(JSON_VALUES)
        elif action == "remove" and isinstance(node, dict):
            del node[key]
        elif action == "add" and isinstance(node, dict):
            node[draw(st.text(max_size=8))] = draw(JSON_VALUES)
        elif action == "nest":
            node[key] = [node[key]]
        else:
            node[key] = draw(JSON_VALUES)
        return json.dumps(doc, allow_nan=True).encode()

    return variant()


PLY_TYPES = ["char", "uchar", "short", "ushort", "int", "uint", "float", "double", "int8", "uint8", "float32",
             "float64", "list uchar int", "list int float", "bogus"]


@st.composite
def _ply_headers(draw):
    fmt = draw(st.sampled_from(["ascii", "binary_little_endian", "binary_big_endian", "binary_middle_endian"]))
    props = draw(st.lists(st.tuples(st.sampled_from(PLY_TYPES), st.sampled_from(["x", "y", "z", "red", "green", "blue", "class", "x"])),
                          max_size=7))
    count = draw(st.integers(-2, 10**10) | st.integers(0, 20))
    header = ["ply", f"format {fmt} 1.0", f"element {draw(st.sampled_from(['vertex', 'face', 'v']))} {count}"]
    header += [f"property {t} {n}" for t, n in props] + ["end_header"]
    body = draw(st.binary(max_size=300)) if fmt != "ascii" else "\n".join(
        " ".join(draw(st.lists(st.sampled_from(["0", "1.5", "-3", "nan", "inf", "x", "255", "1e400"]), max_size=8)))
        for _ in range(draw(st.integers(0, 20)))).encode()
    return "\n".join(header).encode() + b"\n" + body


PCD_KINDS = [("F", 4), ("F", 8), ("U", 1), ("U", 2), ("U", 4), ("I", 1), ("I", 2), ("I", 4), ("I", 8), ("U", 8), ("F", 2), ("X", 4)]


@st.composite
def _pcd_headers(draw):
    names = draw(st.lists(st.sampled_from(["x", "y", "z", "rgb", "rgba", "class", "normal_x", "_"]), min_size=0, max_size=6))
    kinds = [draw(st.sampled_from(PCD_KINDS)) for _ in names]
    counts = [draw(st.integers(0, 3)) for _ in names]
    points = draw(st.integers(0, 30) | st.integers(-5, 10**12))
    data = draw(st.sampled_from(["ascii", "binary", "binary_compressed", "binary_compressed", "weird"]))
    lines = ["VERSION 0.7", "FIELDS " + " ".join(names), "SIZE " + " ".join(str(s) for _, s in kinds),
             "TYPE " + " ".join(t for t, _ in kinds), "COUNT " + " ".join(map(str, counts)),
             f"WIDTH {points}", "HEIGHT 1", f"POINTS {points}", f"DATA {data}"]
    if draw(st.booleans()):
        del lines[draw(st.integers(0, len(lines) - 2))]
    if data == "ascii":
        body = "\n".join(" ".join(draw(st.lists(st.sampled_from(["0", "1.5", "-3", "nan", "x", "1e400"]), max_size=6)))
                         for _ in range(draw(st.integers(0, 10)))).encode()
    elif data == "binary_compressed" and draw(st.booleans()):
        body = np.array([draw(st.integers(0, 2**32 - 1)), draw(st.integers(0, 2**32 - 1))], "<u4").tobytes()
        body += draw(st.binary(max_size=200))
    else:
        body = draw(st.binary(max_size=300))
    return "\n".join(lines).encode() + b"\n" + body


def _xyz_text():
    token = st.sampled_from(["0", "1.5", "-3", "nan", "inf", "x", "255", "1e400", "#", "", "0x10"])
    line = st.lists(token, max_size=8).map(" ".join)
    return st.lists(line, max_size=20).map(lambda lines: "\n".join(lines).encode())


DTYPES = ["u1", "i4", "f4", "f8", "?", "U3", "c8", "i8", "f2"]


@st.composite
def _npz_arrays(draw):
    arrays = {}
    for name in draw(st.lists(st.sampled_from(["points", "colors", "attr_class", "attr_x", "other"]), max_size=4, unique=True)):
        shape = tuple(draw(st.lists(st.integers(0, 5), max_size=3)))
        dtype = np.dtype(draw(st.sampled_from(DTYPES)))
        arrays[name] = np.zeros(shape, dtype) if dtype.kind == "U" else np.asarray(
            draw(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=16), min_size=int(np.prod(shape)),
                          max_size=int(np.prod(shape))))).astype(dtype, copy=False).reshape(shape)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


@st.composite
def _npz_ground_truth(draw):
    with np.load(io.BytesIO(_ground_truth())) as data:
        arrays = {k: data[k] for k in data.files}
    key = draw(st.sampled_from(sorted(arrays)))
    if draw(st.booleans()):
        del arrays[key]
    else:
        shape = tuple(draw(st.lists(st.integers(0, 4), max_size=2)))
        value = np.array(draw(st.sampled_from([0, -1, 7, 10**6]))).astype(draw(st.sampled_from(["i8", "f8", "u1"])))
        arrays[key] = np.full(shape, value)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


@st.composite
def _png_arrays(draw):
    dtype = draw(st.sampled_from([np.uint8, np.uint16]))
    channels = draw(st.sampled_from([None, 1, 3, 4]))
    shape = (draw(st.integers(1, 12)), draw(st.integers(1, 12))) + (() if channels is None else (channels,))
    values = draw(st.sampled_from([0, 1, 5, 6, 254, 255, 65535]))
    array = np.full(shape, min(values, np.iinfo(dtype).max), dtype)
    array.flat[:: max(1, array.size // 3)] = draw(st.integers(0, int(np.iinfo(dtype).max)))
    return _png(array)


def _csv_text(header: bytes):
    cell = st.sampled_from(["", "1", "1.5", "nan", "inf", "abc", "vine_0", "../x", "/etc", "True", "\"", "a,b", "\x00", "é"])
    row = st.lists(cell, max_size=14).map(",".join)
    return st.tuples(st.sampled_from([header.split(b"\n")[0].decode(), "scan", "", "a,b,c"]), st.lists(row, max_size=6)).map(
        lambda parts: ("\n".join([parts[0], *parts[1]]) + "\n").encode())


@st.composite
def _yaml_text(draw):
    value = st.sampled_from(["1", "0", "-4", "4.5", "abc", "[1, 2]", "{a: 1}", "!!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [1, 0]",
                             "\"x\"", "", "1e400", ".nan"])
    keys = draw(st.lists(st.sampled_from(["K", "camera_matrix", "D", "image_width", "image_height", "image_size", "baseline", "T"]),
                         max_size=8))
    start = draw(st.sampled_from(["%YAML:1.0\n---\n", "%YAML:1.0\n", "", "---\n"]))
    return (start + "".join(f"{k}: {draw(value)}\n" for k in keys)).encode()


# --- the readers ----------------------------------------------------------------------------

def _read_cloud(name: str):
    def call(case: Path):
        from phenoskel.pointcloud import read_cloud

        return read_cloud(case / name)

    return call


def _file(name: str, reader):
    return lambda case: reader(case / name)


def _read_class_map(path):
    from phenoskel.datasets.io import read_class_map

    return read_class_map(path)


def _read_training_label(path):
    from phenoskel.segmentation.data import read_label

    return read_label(path)


def _read_image(path):
    from phenoskel.datasets.io import read_image

    return read_image(path)


def _read_training_image(path):
    from phenoskel.segmentation.data import read_image

    return read_image(path)


def _calibration_reader(path):
    from phenoskel.datasets.io import read_calibration

    return read_calibration(path)


def _model_meta_reader(path):
    from phenoskel.segmentation.train import read_model_meta

    return read_model_meta(path)


def _pruning_model_reader(path):
    from phenoskel.vine.pruning import PruningModel

    return PruningModel.load(path)


def _pruning_table_reader(path):
    from phenoskel.vine.pruning import read_table

    return read_table(path)


def _ground_truth_reader(path):
    from phenoskel.datasets.synthetic import read_ground_truth

    return read_ground_truth(path)


def _dataset_reader(case: Path):
    from phenoskel.datasets import read_dataset_table

    return read_dataset_table(case)


def _read_scan(folder):
    from phenoskel.datasets import read_scan

    return read_scan(folder)


def _read_folder(folder):
    from phenoskel.datasets import read_folder

    return read_folder(folder)


def _has_laspy() -> bool:
    try:
        import laspy  # noqa: F401
    except ImportError:
        return False
    return True


def _mutations(seeds: list[bytes]) -> st.SearchStrategy[bytes]:
    @st.composite
    def mutate(draw):
        data = bytearray(draw(st.sampled_from(seeds)))
        for _ in range(draw(st.integers(1, 4))):
            op = draw(st.sampled_from(["flip", "insert", "delete", "repeat", "truncate", "byte"]))
            at = draw(st.integers(0, max(0, len(data) - 1)))
            if op == "flip" and data:
                data[at] ^= 1 << draw(st.integers(0, 7))
            elif op == "byte" and data:
                data[at] = draw(st.sampled_from([0, 0xFF, 0x7F, 0x80, ord("9"), ord("\n"), ord(" ")]))
            elif op == "insert":
                data[at:at] = draw(st.binary(min_size=1, max_size=16))
            elif op == "delete":
                del data[at:at + draw(st.integers(1, 32))]
            elif op == "repeat":
                data[at:at] = data[at:at + draw(st.integers(1, 64))]
            else:
                del data[at:]
        return bytes(data)

    return mutate()


def _scan_target(case: Path) -> Path:
    return case / "scan"


READERS: dict[str, Reader] = {r.name: r for r in [
    Reader("ply", "c.ply", lambda: [_cloud_bytes(".ply"), _cloud_bytes(".ply", ascii=True)], _read_cloud("c.ply"),
           lambda: _ply_headers()),
    Reader("pcd", "c.pcd", lambda: [_cloud_bytes(".pcd"), _cloud_bytes(".pcd", ascii=True)], _read_cloud("c.pcd"),
           lambda: _pcd_headers()),
    Reader("pcd_binary_compressed", "c.pcd", lambda: [_compressed_pcd()], _read_cloud("c.pcd"), lambda: _pcd_headers()),
    Reader("xyz", "c.xyz", lambda: [_cloud_bytes(".xyz")], _read_cloud("c.xyz"), _xyz_text),
    Reader("npz", "c.npz", lambda: [_cloud_bytes(".npz")], _read_cloud("c.npz"), lambda: _npz_arrays()),
    Reader("las", "c.las", lambda: [_las()], _read_cloud("c.las"), available=_has_laspy),
    Reader("png_labels", "class.png", lambda: [_png(np.arange(W * H, dtype=np.uint8).reshape(H, W) % 6)],
           _file("class.png", _read_class_map), lambda: _png_arrays()),
    Reader("png_labels_training", "class.png", lambda: [_png(np.arange(W * H, dtype=np.uint8).reshape(H, W) % 6)],
           _file("class.png", _read_training_label), lambda: _png_arrays()),
    Reader("png_image", "left.png", lambda: [_png(np.zeros((H, W, 3), np.uint8))], _file("left.png", _read_image),
           lambda: _png_arrays()),
    Reader("png_image_training", "left.png", lambda: [_png(np.zeros((H, W, 3), np.uint8))],
           _file("left.png", _read_training_image), lambda: _png_arrays()),
    Reader("calibration_json", "calibration.json", lambda: [json.dumps(_calibration()).encode()],
           _file("calibration.json", _calibration_reader), lambda: _json_variants(_calibration())),
    Reader("calibration_yaml", "calibration.yaml", lambda: [_calibration_yaml()], _file("calibration.yaml", _calibration_reader),
           lambda: _yaml_text()),
    Reader("scan_json", "scan.json", lambda: [json.dumps(_scan_json()).encode()], _in_template("scan", "scan.json", _read_scan),
           lambda: _json_variants(_scan_json()), target=_scan_target),
    Reader("poses_json", "poses.json", lambda: [json.dumps({"a": np.eye(4).tolist(), "b": np.eye(4).tolist()}).encode()],
           _in_template("real", "poses.json", _read_folder),
           lambda: _json_variants({"a": np.eye(4).tolist(), "b": {"T_world_cam": np.eye(4).tolist()}}), target=_scan_target),
    Reader("dataset_csv", "dataset.csv", lambda: [DATASET_CSV], _dataset_reader, lambda: _csv_text(DATASET_CSV)),
    Reader("phenotype_table_csv", "phenotypes.csv", lambda: [PHENOTYPES_CSV], _file("phenotypes.csv", _pruning_table_reader),
           lambda: _csv_text(PHENOTYPES_CSV)),
    Reader("segmentation_model_json", "model.json", lambda: [json.dumps(_model_meta()).encode()],
           _file("model.json", _model_meta_reader), lambda: _json_variants(_model_meta())),
    Reader("pruning_model_json", "pruning.json", lambda: [json.dumps(_pruning_model()).encode()],
           _file("pruning.json", _pruning_model_reader), lambda: _json_variants(_pruning_model())),
    Reader("ground_truth_npz", "ground_truth.npz", lambda: [_ground_truth()], _file("ground_truth.npz", _ground_truth_reader),
           lambda: _npz_ground_truth()),
]}


def cases(reader: Reader) -> st.SearchStrategy[bytes]:
    """Garbage, mutated seeds and (where the reader has them) structured-but-wrong files."""
    seeds = reader.seeds()
    kinds = [st.binary(max_size=512), _mutations(seeds), st.sampled_from(seeds)]
    if reader.structured is not None:
        kinds += [reader.structured(), reader.structured()]  # weighted: the most informative kind
    return st.one_of(*kinds)


class _Hang(BaseException):
    """Raised by the alarm of :func:`run_case`: a reader ran past its time limit."""


def _alarm(signum, frame):
    raise _Hang()


def run_case(reader: Reader, data: bytes, *, time_limit: float = 30.0) -> str | None:
    """Run ``reader`` on ``data``; None when it kept the contract, else what went wrong.

    A reader still running after ``time_limit`` seconds is a failure too (a header that
    makes it loop); the limit needs SIGALRM, so it holds on Unix in the main thread.
    """
    import signal
    import threading

    timed = hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()
    with tempfile.TemporaryDirectory(prefix="phenoskel-fuzz-") as tmp:
        case = Path(tmp)
        (case / reader.file_name).write_bytes(data)
        target = reader.target(case)
        previous = signal.signal(signal.SIGALRM, _alarm) if timed else None
        if timed:
            signal.setitimer(signal.ITIMER_REAL, time_limit)
        try:
            reader.call(case)
        except _Hang:
            return f"hang: still reading after {time_limit:g} s"
        except (ValueError, OSError) as exc:
            message = str(exc)
            if str(target) not in message:
                return f"{type(exc).__name__} without the path: {message[:300]}"
            if "\n" in message.strip():
                return f"{type(exc).__name__} over several lines: {message[:300]}"
        except Exception as exc:  # noqa: BLE001 - the contract allows no other exception
            return f"{type(exc).__name__}: {str(exc)[:300]}"
        finally:
            if timed:
                signal.setitimer(signal.ITIMER_REAL, 0)
                signal.signal(signal.SIGALRM, previous)
    return None
