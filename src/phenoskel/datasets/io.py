"""File helpers shared by the scan loaders: PNG images and label maps, OpenCV-style
calibration (JSON or YAML), 4x4 pose JSON. Every reader names the file in its errors;
every writer is atomic (temporary name in the same folder, then ``os.replace``).

Calibration files describe one rectified stereo pair, OpenCV style::

    {"camera_matrix": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],   # pixels ("K" also accepted)
     "dist_coeffs": [k1, k2, p1, p2, k3],                      # zeros after rectification ("D")
     "image_width": W, "image_height": H,                      # or "image_size": [W, H]
     "baseline_m": b,                                          # metres ("baseline" also accepted)
     "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],                   # left -> right rotation
     "T": [-b, 0, 0]}                                          # left -> right translation, metres

If ``baseline_m`` is absent the baseline is ``|T|``. YAML files are read with
``cv2.FileStorage`` and use the same keys.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from phenoskel import atomic
from phenoskel.datasets.schema import Calibration, validate
from phenoskel.datasets.scan import CLASS_NAMES
from phenoskel.geometry import PinholeCamera, StereoRig, check_pose


def read_image(path: str | Path) -> np.ndarray:
    """Read a PNG/JPEG as an (H, W, 3) uint8 RGB array."""
    image = _decode(path)
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    if image.dtype != np.uint8:
        raise ValueError(f"{path}: expected an 8-bit image, got {image.dtype}")
    return np.ascontiguousarray(image[:, :, 2::-1])  # BGR(A) -> RGB


def read_label(path: str | Path, *, dtype=np.uint8) -> np.ndarray:
    """Read a single-channel label PNG (uint8 class ids or uint16 instance ids / depth in mm)."""
    image = _decode(path)
    if image.ndim != 2:
        raise ValueError(f"{path}: expected a single-channel label image, got shape {image.shape}")
    if image.dtype != np.dtype(dtype) and not (dtype == np.uint16 and image.dtype == np.uint8):
        raise ValueError(f"{path}: expected a {np.dtype(dtype)} image, got {image.dtype}")
    return image.astype(dtype)


def read_class_map(path: str | Path) -> np.ndarray:
    """Read a uint8 class-id PNG whose every pixel is one of the classes 0..5 (Sec. 4.1).

    Other values are refused, naming them: they have no class, and 255 would be taken for
    the pipeline's own marker of thinned cane pixels.
    """
    labels = read_label(path)
    bad = np.unique(labels[labels >= len(CLASS_NAMES)])
    if bad.size:
        names = ", ".join(f"{k} {n}" for k, n in enumerate(CLASS_NAMES))
        raise ValueError(f"{path}: label ids {bad.tolist()[:10]} are not class ids ({names})")
    return labels


def read_npy(path: str | Path, *, what: str = "array") -> np.ndarray:
    """Load a ``.npy`` array without pickles; errors name the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {what} file not found")
    try:
        return np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise ValueError(f"{path}: not a readable .npy {what} ({exc})") from None


def read_disparity(path: str | Path) -> np.ndarray:
    """A float32 (H, W) disparity map from ``.npy``; errors name the file."""
    array = read_npy(path, what="disparity")
    if array.ndim != 2 or array.dtype.kind not in "fiu":
        raise ValueError(f"{path}: expected an (H, W) array of numbers, got shape {array.shape} {array.dtype}")
    return array.astype(np.float32)


def write_png(path: str | Path, image: np.ndarray) -> Path:
    """Write uint8 RGB (H, W, 3) or uint8/uint16 single-channel (H, W) as lossless PNG,
    atomically; returns the path."""
    import cv2

    image = np.asarray(image)
    params = []
    if image.ndim == 3:
        image = image[:, :, ::-1]  # RGB -> BGR
        # Camera images carry sensor noise, which PNG's prediction filters only spread: without
        # them (and run-length zlib) a noisy 720 x 540 frame encodes about 15 % faster and 20 %
        # smaller than with OpenCV's defaults, which stay best for the flat label maps.
        params = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE,
                  cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]
    ok, data = cv2.imencode(".png", np.ascontiguousarray(image), params)
    if not ok:
        raise ValueError(f"{path}: could not encode a {image.dtype} image of shape {image.shape} as PNG")
    return atomic.write_bytes(path, data.tobytes())


def write_json(path: str | Path, value) -> None:
    """Write JSON atomically."""
    atomic.write_json(path, value, indent=1)


def read_json(path: str | Path, *, what: str = "file"):
    """Parse a UTF-8 JSON file; every failure is an ``OSError``/``ValueError`` naming the file.

    ``what`` names the file's role in the not-found message ("calibration file", ...).
    """
    return json_from_text(read_text(path, what=what), path)


def read_text(path: str | Path, *, what: str = "file") -> str:
    """The UTF-8 text of ``path``; a missing file or one in another encoding names the path."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {what} not found")
    data = path.read_bytes()
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text (byte {exc.start} is 0x{data[exc.start]:02x}); "
                         "save it as UTF-8") from None


def json_from_text(text: str, path: str | Path):
    """Parse JSON ``text`` read from ``path`` (named in the error)."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    except RecursionError:
        raise ValueError(f"{path}: not valid JSON (nested too deeply)") from None


def read_pose(path: str | Path, key: str | None = None) -> np.ndarray:
    """A 4x4 world-from-camera pose from JSON: ``{"T_world_cam": [[...], ...]}`` or a bare
    4x4 list; with ``key``, the entry ``key`` of a JSON object of poses."""
    value = read_json(path, what="pose file")
    if key is not None:
        if not isinstance(value, dict) or key not in value:
            raise ValueError(f"{path}: no pose for {key!r}")
        value = value[key]
    return parse_pose(value, f"{path}" + (f" [{key}]" if key else ""))


def parse_pose(value, where: str) -> np.ndarray:
    """A 4x4 pose from a parsed JSON value (``{"T_world_cam": ...}`` or a bare 4x4 list);
    errors start with ``where`` (the file and the entry)."""
    if isinstance(value, dict):
        value = value.get("T_world_cam")
    try:
        matrix = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{where}: bad pose: expected a 4x4 list of numbers, got {_short(value)}") from None
    try:
        return check_pose(matrix, name=where)
    except ValueError as exc:
        raise ValueError(f"{exc}".replace(f"{where}: ", f"{where}: bad pose: ", 1)) from None


def _short(value, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def write_pose(path: str | Path, T_world_cam: np.ndarray) -> None:
    T = check_pose(T_world_cam)
    write_json(path, {"T_world_cam": T.tolist(), "convention": "world-from-camera (left camera), metres"})


def calibration_dict(rig: StereoRig) -> dict:
    """The OpenCV-style calibration of a rectified rig (see the module docstring)."""
    cam = rig.camera
    return {
        "camera_matrix": cam.K.tolist(),
        "dist_coeffs": cam.distortion.tolist(),
        "image_width": cam.width,
        "image_height": cam.height,
        "baseline_m": float(rig.baseline),
        "R": np.eye(3).tolist(),
        "T": [-float(rig.baseline), 0.0, 0.0],
    }


def read_calibration(path: str | Path, key: str | None = None) -> StereoRig:
    """A StereoRig from an OpenCV-style calibration JSON or YAML file (see module docstring).

    ``key`` selects one pair of a file that holds several (e.g. ``"cams01"``). The content is
    checked against :class:`phenoskel.datasets.schema.Calibration`; errors name the file and
    the field.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: calibration file not found")
    values = _read_yaml(path) if path.suffix.lower() in (".yaml", ".yml") else read_json(path)
    if key is not None:
        if not isinstance(values, dict) or key not in values:
            raise ValueError(f"{path}: no calibration for {key!r}")
        values = values[key]
    calibration = validate(Calibration, values, path, context=f"{key}." if key is not None else "")
    width, height = calibration.size
    K = np.array(calibration.camera_matrix).reshape(3, 3)
    try:
        return StereoRig(PinholeCamera(K, width, height, np.array(calibration.dist_coeffs)), calibration.baseline)
    except ValueError as exc:
        raise ValueError(f"{path}: bad calibration: {exc}") from None


def _read_yaml(path: Path) -> dict:
    import cv2

    read_text(path, what="calibration file")  # names the file when it is not UTF-8
    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # OpenCV's parser raises on malformed YAML
        raise ValueError(f"{path}: not a readable OpenCV YAML file ({_cv_reason(exc)})") from None
    if not storage.isOpened():
        raise ValueError(f"{path}: not a readable OpenCV YAML file")
    try:
        return {key: _yaml_node(storage.getNode(key)) for key in storage.root().keys()}
    except (cv2.error, SystemError, RecursionError) as exc:
        raise ValueError(f"{path}: not a readable OpenCV YAML file ({_cv_reason(exc)})") from None
    finally:
        storage.release()


def _cv_reason(exc: Exception) -> str:
    """The one-line reason inside an OpenCV error (its message holds the C++ source location)."""
    text = str(exc).strip().splitlines()
    return text[-1].split(") ", 1)[-1] if text else type(exc).__name__


def _yaml_node(node):
    if node.isMap() and {"rows", "cols", "data"} <= set(node.keys()):  # an !!opencv-matrix
        matrix = node.mat()
        return None if matrix is None else matrix.tolist()
    if node.isMap():
        return {key: _yaml_node(node.getNode(key)) for key in node.keys()}
    if node.isSeq():
        return [_yaml_node(node.at(i)) for i in range(node.size())]
    if node.isString():
        return node.string()
    return node.real()


def _decode(path: str | Path) -> np.ndarray:
    import cv2

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: image file not found")
    data = np.frombuffer(path.read_bytes(), dtype=np.uint8)
    try:
        image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    except cv2.error:  # some malformed headers raise instead of returning None
        image = None
    if image is None:
        raise ValueError(f"{path}: not a readable image (truncated or corrupt)")
    return image

