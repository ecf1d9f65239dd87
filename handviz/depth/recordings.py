"""Recordings: sequences of depth frames on disk, read and written.

Readers, chosen by what the path is (:func:`open_recording`):

- native ``.npz`` (compressed): ``depth`` (N, H, W) uint16 mm, ``intrinsics`` (4,) fx fy cx cy,
  ``timestamps`` (N,) s, optional ``theta`` (N, 21) ground truth, optional ``labels`` (N, H, W)
  uint8 per-pixel classes (0 background, 1 hand, 2 arm, 3 body, 4 object), optional ``meta``
  (JSON text);
- a folder of 16-bit PNG depth images with ``intrinsics.json`` (fx, fy, cx, cy, width, height,
  ``depth_unit_mm``, optional ``fps``), or the same given as arguments or by a known sensor name
  (``sensor="sr305"``), for folders such as the SR305 frames that carry no ``intrinsics.json``;
- NYU hand data set frames: 8-bit RGB PNG, ``depth_mm = (G << 8) | B``, Kinect v1 intrinsics;
- ``.ply`` and ``.pcd`` point clouds, rendered into a depth image with given intrinsics.

The writer is :func:`save_recording` (native format, atomic). Any file that cannot be used raises
:class:`RecordingError`, which names the file and the problem.
"""

from __future__ import annotations

import json
import math
import re
import zipfile
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from handviz.depth.camera import KINECT_V1, SR305, Intrinsics, project, world_to_camera
from handviz.depth.frames import DepthFrame
from handviz.depth.labels import LABEL_CLASSES
from handviz.files import write_atomic
from handviz.model.parameters import N_PARAMETERS, ParameterError, prepare_thetas


class RecordingError(ValueError):
    """A recording that cannot be read or written; the message names the file and the problem."""


@dataclass(frozen=True)
class Sensor:
    """What a raw depth image needs to become mm and points: intrinsics and the depth unit."""

    intrinsics: Intrinsics
    depth_unit_mm: float
    description: str


#: Known sensors, for image folders without an ``intrinsics.json``.
SENSORS: dict[str, Sensor] = {
    "sr305": Sensor(SR305, 0.12498664727900177, "Intel RealSense SR305 (1 unit = 0.125 mm)"),
    "kinect_v1": Sensor(KINECT_V1, 1.0, "Kinect v1 / libfreenect DEPTH_MM (1 unit = 1 mm)"),
    "nyu": Sensor(KINECT_V1, 1.0, "NYU hand data set (Kinect v1, RGB-encoded mm)"),
}

NATIVE_KEYS = ("depth", "intrinsics", "timestamps")
DEFAULT_FPS = 30.0
_CLOUD_SUFFIXES = (".ply", ".pcd")


class Recording(Sequence[DepthFrame]):
    """A sequence of depth frames with one set of intrinsics.

    Frames are made on access (``rec[i]`` converts that frame to float32 mm, or decodes its file),
    so a long recording costs the memory of its raw data only.
    """

    def __init__(
        self,
        name: str,
        path: Path | None,
        intrinsics: Intrinsics,
        timestamps: np.ndarray,
        load: Callable[[int], np.ndarray],
        theta: np.ndarray | None = None,
        fps: float | None = None,
        meta: dict | None = None,
        labels: np.ndarray | None = None,
    ):
        self.name = name
        #: (N, H, W) uint8 per-pixel classes where the recording has them (synthetic scenes)
        self.labels = labels
        self.path = path
        self.intrinsics = intrinsics
        self.timestamps = np.asarray(timestamps, dtype=float)
        self.theta = theta
        self.meta = dict(meta or {})
        self._load = load
        self.fps = float(fps) if fps else _fps_from_timestamps(self.timestamps)

    @classmethod
    def from_arrays(
        cls,
        depth: np.ndarray,
        intrinsics: Intrinsics | np.ndarray,
        timestamps: np.ndarray | None = None,
        theta: np.ndarray | None = None,
        name: str = "memory",
        depth_unit_mm: float = 1.0,
        meta: dict | None = None,
    ) -> Recording:
        """A recording held in memory: depth (N, H, W) raw units, intrinsics, timestamps (s)."""
        depth = np.asarray(depth)
        if depth.ndim != 3 or depth.shape[0] == 0:
            raise RecordingError(f"{name}: depth must be (N, H, W) with N >= 1, got {depth.shape}")
        n, h, w = depth.shape
        if not isinstance(intrinsics, Intrinsics):
            intrinsics = Intrinsics.from_array(intrinsics, w, h)
        if timestamps is None:
            timestamps = np.arange(n) / DEFAULT_FPS
        unit = np.float32(depth_unit_mm)

        def load(i: int) -> np.ndarray:
            return depth[i].astype(np.float32) * unit

        return cls(name, None, intrinsics, timestamps, load, theta, meta=meta)

    def __len__(self) -> int:
        return len(self.timestamps)

    def __getitem__(self, i):  # type: ignore[override]
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        n = len(self)
        if isinstance(i, bool) or not isinstance(i, int | np.integer):
            raise TypeError(f"recording indices must be integers, got {type(i).__name__}")
        k = int(i) + n if i < 0 else int(i)
        if not 0 <= k < n:
            raise IndexError(f"frame {i} out of range: {self.name} has {n} frames")
        theta = None if self.theta is None else self.theta[k]
        return DepthFrame(self._load(k), self.intrinsics, self.timestamps[k], k, theta)

    def __iter__(self) -> Iterator[DepthFrame]:
        for k in range(len(self)):
            yield self[k]

    @property
    def duration(self) -> float:
        """Seconds from the first frame to one frame period after the last."""
        return float(self.timestamps[-1] - self.timestamps[0]) + 1.0 / self.fps

    def index_at(self, seconds: float) -> int:
        """The frame showing at ``seconds`` after the first frame."""
        t = self.timestamps[0] + seconds
        return int(np.clip(np.searchsorted(self.timestamps, t, side="right") - 1, 0, len(self) - 1))

    def depth_array(self) -> np.ndarray:
        """All frames as (N, H, W) uint16 mm (for re-saving in the native format)."""
        return np.stack([_to_uint16_mm(f.depth) for f in self])

    def __repr__(self) -> str:
        i = self.intrinsics
        return (
            f"Recording({self.name!r}, {len(self)} frames, {i.width}x{i.height}, "
            f"{self.fps:.3g} fps, theta={'yes' if self.theta is not None else 'no'})"
        )


def _fps_from_timestamps(timestamps: np.ndarray) -> float:
    if len(timestamps) < 2:
        return DEFAULT_FPS
    step = float(np.median(np.diff(timestamps)))
    return 1.0 / step if step > 0 else DEFAULT_FPS


def _to_uint16_mm(depth_mm: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(depth_mm), 0, 65535).astype(np.uint16)


# -- the native format ---------------------------------------------------------------------------
def _check_native(
    where: str,
    depth_shape: tuple[int, ...],
    depth_dtype: np.dtype,
    intrinsics: np.ndarray,
    timestamps: np.ndarray,
    theta: np.ndarray | None,
    labels: np.ndarray | None = None,
) -> None:
    """Raise RecordingError (prefixed by ``where``) for any array that breaks the format (of
    the depth images only their shape and dtype: a reader may not have decoded them all)."""
    if depth_dtype != np.uint16:
        raise RecordingError(f"{where}: 'depth' must be uint16 mm, got dtype {depth_dtype}")
    if len(depth_shape) != 3 or 0 in depth_shape:
        raise RecordingError(
            f"{where}: 'depth' must have shape (N, H, W) with N >= 1, got {depth_shape}"
        )
    n = depth_shape[0]
    if intrinsics.shape != (4,) or not np.issubdtype(intrinsics.dtype, np.number):
        raise RecordingError(
            f"{where}: 'intrinsics' must be 4 numbers fx, fy, cx, cy, got shape "
            f"{intrinsics.shape} dtype {intrinsics.dtype}"
        )
    try:
        Intrinsics.from_array(intrinsics, depth_shape[2], depth_shape[1])
    except ValueError as exc:
        raise RecordingError(f"{where}: bad 'intrinsics' {intrinsics.tolist()}: {exc}") from None
    if timestamps.shape != (n,) or not np.issubdtype(timestamps.dtype, np.number):
        raise RecordingError(
            f"{where}: 'timestamps' must be {n} numbers (one per frame), got shape "
            f"{timestamps.shape} dtype {timestamps.dtype}"
        )
    if not np.isfinite(timestamps).all():
        raise RecordingError(f"{where}: 'timestamps' contains values that are not finite")
    if n > 1 and (np.diff(timestamps) < 0).any():
        k = int(np.argmax(np.diff(timestamps) < 0)) + 1
        raise RecordingError(f"{where}: 'timestamps' go backwards at frame {k}")
    if theta is not None:
        if theta.shape != (n, N_PARAMETERS) or not np.issubdtype(theta.dtype, np.number):
            raise RecordingError(
                f"{where}: 'theta' must have shape ({n}, {N_PARAMETERS}), got {theta.shape} "
                f"dtype {theta.dtype}"
            )
        try:
            prepare_thetas(theta)
        except ParameterError as exc:
            raise RecordingError(f"{where}: 'theta': {exc}") from None
    if labels is not None:
        if labels.shape != tuple(depth_shape) or labels.dtype != np.uint8:
            raise RecordingError(
                f"{where}: 'labels' must be uint8 of the depth's shape {tuple(depth_shape)}, "
                f"got {labels.shape} dtype {labels.dtype}"
            )
        if labels.size and int(labels.max()) >= len(LABEL_CLASSES):
            raise RecordingError(
                f"{where}: 'labels' holds class {int(labels.max())}; the classes are "
                f"{', '.join(f'{k} {n}' for k, n in enumerate(LABEL_CLASSES))}"
            )


def save_recording(
    path: str | Path,
    depth: np.ndarray,
    intrinsics: Intrinsics | np.ndarray,
    timestamps: np.ndarray,
    theta: np.ndarray | None = None,
    meta: Mapping | None = None,
    labels: np.ndarray | None = None,
) -> Path:
    """Write a native recording (compressed ``.npz``) atomically: a temp file, then a rename.

    ``depth`` (N, H, W) uint16 mm (a float or other integer array is rounded into uint16 if its
    values fit), ``intrinsics`` an :class:`Intrinsics` (its size must match) or (4,) fx fy cx cy,
    ``timestamps`` (N,) s, ``theta`` (N, 21) optional ground truth, ``meta`` optional JSON-able
    mapping (e.g. how the recording was made), ``labels`` (N, H, W) uint8 optional per-pixel
    classes (:data:`LABEL_CLASSES`).
    """
    path = Path(path)
    if path.suffix != ".npz":
        raise RecordingError(f"{path}: a native recording must end in .npz")
    depth = np.asarray(depth)
    if depth.dtype != np.uint16:
        if not np.issubdtype(depth.dtype, np.number):
            raise RecordingError(f"{path}: depth must be numbers, got dtype {depth.dtype}")
        if depth.size and (
            not np.isfinite(depth).all() or depth.min() < 0 or depth.max() > 65535.5
        ):
            raise RecordingError(f"{path}: depth values must be finite mm in [0, 65535]")
        depth = _to_uint16_mm(depth)
    if isinstance(intrinsics, Intrinsics):
        if depth.ndim == 3 and depth.shape[1:] != intrinsics.shape:
            raise RecordingError(
                f"{path}: depth frames are {depth.shape[1:]} but the intrinsics are "
                f"{intrinsics.shape}"
            )
        intrinsics = intrinsics.as_array()
    intr = np.asarray(intrinsics, dtype=float)
    stamps = np.asarray(timestamps, dtype=float)
    th = None if theta is None else np.asarray(theta, dtype=float)
    lab = None if labels is None else np.asarray(labels)
    _check_native(str(path), depth.shape, depth.dtype, intr, stamps, th, lab)
    arrays = {"depth": depth, "intrinsics": intr, "timestamps": stamps}
    if th is not None:
        arrays["theta"] = th
    if lab is not None:
        arrays["labels"] = lab
    if meta:
        arrays["meta"] = np.array(json.dumps(dict(meta)))
    return write_atomic(path, lambda fh: np.savez_compressed(fh, **arrays))


def _read_depth_frames(path: Path, frames: range):
    """The depth images ``frames`` (consecutive) of a native recording, read from its zip
    stream: (the shape of all, dtype, the frames' array), or None for a layout this does not
    take (Fortran order, another .npy header version)."""
    fmt = np.lib.format
    with zipfile.ZipFile(path) as archive, archive.open("depth.npy") as member:
        version = fmt.read_magic(member)
        if version not in ((1, 0), (2, 0)):
            return None
        header = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
        shape, fortran_order, dtype = header(member)
        if fortran_order or len(shape) != 3:
            return None
        n, h, w = shape
        if not 0 <= frames.start < frames.stop <= n:
            raise RecordingError(
                f"{path}: frames [{frames.start}, {frames.stop}) beyond its {n} frames"
            )
        frame_bytes = h * w * dtype.itemsize
        member.seek(member.tell() + frames.start * frame_bytes)  # decompresses, keeps none
        raw = member.read(len(frames) * frame_bytes)
    if len(raw) < len(frames) * frame_bytes:
        raise EOFError("the depth images end early")
    return shape, dtype, np.frombuffer(raw, dtype=dtype).reshape(len(frames), h, w)


def _unreadable(path: Path, reason: str) -> RecordingError:
    return RecordingError(
        f"{path}: not a valid recording: not a readable .npz archive of "
        f"{', '.join(NATIVE_KEYS)} ({reason})"
    )


def read_native(path: str | Path, frames: range | None = None) -> Recording:
    """Read a native ``.npz`` recording, checking every key, shape and dtype.

    ``frames`` (indices ``start <= i < stop``): only those depth images are decompressed and
    kept, for a task that fits part of a long recording (a whole one costs about 3 ms and
    0.6 MB a 640x480 frame). A zip stream cannot skip, so the frames before are decompressed
    and dropped; those after are not read at all. Other frames then raise IndexError.
    """
    path = Path(path)
    if path.is_file() and not zipfile.is_zipfile(path):
        # np.load would try it as a pickle and say so; a recording is never one
        raise _unreadable(path, "the file is not a zip archive")
    try:
        with np.load(path, allow_pickle=False) as npz:
            keys = set(npz.files)
            missing = [k for k in NATIVE_KEYS if k not in keys]
            if missing:
                raise RecordingError(
                    f"{path}: missing key(s) {', '.join(map(repr, missing))} "
                    f"(it has {sorted(keys) or 'none'}; a recording needs {list(NATIVE_KEYS)})"
                )
            wanted = {*NATIVE_KEYS, "theta", "meta", "labels"}
            wanted -= {"depth", "labels"} if frames else set()
            arrays = {k: npz[k] for k in keys & wanted}
        streamed = _read_depth_frames(path, frames) if frames else None
        if streamed is not None:
            shape, dtype, depth = streamed
            first = frames.start
        else:
            if "depth" not in arrays:  # a layout the stream reader does not take: all frames
                with np.load(path, allow_pickle=False) as npz:
                    arrays["depth"] = npz["depth"]
            depth, first = arrays["depth"], 0
            shape, dtype = depth.shape, depth.dtype
    except RecordingError:
        raise
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError) as exc:
        # truncated or corrupt zip, a member that does not decompress, or an object array
        if "allow_pickle" in str(exc):
            raise _unreadable(
                path, "it holds Python objects, which a recording never does"
            ) from None
        raise _unreadable(path, f"corrupt or truncated? {exc}") from None
    theta, labels = arrays.get("theta"), arrays.get("labels")
    _check_native(
        str(path), shape, dtype, arrays["intrinsics"], arrays["timestamps"], theta, labels
    )
    meta = {}
    if "meta" in arrays:
        try:
            meta = json.loads(str(arrays["meta"]))
        except json.JSONDecodeError as exc:
            raise RecordingError(f"{path}: 'meta' is not valid JSON: {exc}") from None
    n, h, w = shape
    intr = Intrinsics.from_array(arrays["intrinsics"], w, h)

    def load(i: int) -> np.ndarray:
        if streamed is not None and i not in frames:
            raise IndexError(
                f"{path}: frame {i} is outside the chunk [{frames.start}, {frames.stop}) read"
            )
        return depth[i - first].astype(np.float32)

    theta = None if theta is None else theta.astype(float)
    return Recording(
        path.stem, path, intr, arrays["timestamps"], load, theta, meta=meta, labels=labels
    )


# -- image folders -------------------------------------------------------------------------------
_TRAILING_INT = re.compile(r"(\d+)(?!.*\d)")


def _natural_key(p: Path) -> tuple:
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name))


def _read_png(path: Path) -> np.ndarray:
    """A PNG as an array: (H, W) for 16-bit grey, (H, W, 3) uint8 for RGB."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            im.load()
            mode = im.mode
            arr = np.asarray(im)
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise RecordingError(
            f"{path}: not a readable PNG image (corrupt or truncated?): {exc}"
        ) from None
    if mode in ("I;16", "I;16B", "I;16L", "I"):
        if arr.min(initial=0) < 0 or arr.max(initial=0) > 65535:
            raise RecordingError(f"{path}: depth values outside 16 bits")
        return arr.astype(np.uint16, copy=False)
    if mode == "RGB":
        return arr
    raise RecordingError(
        f"{path}: PNG mode {mode!r} is not a depth image "
        "(expected 16-bit grey, or 8-bit RGB for NYU frames)"
    )


def nyu_depth_mm(rgb: np.ndarray) -> np.ndarray:
    """The depth (mm) of an NYU hand data set frame: ``(G << 8) | B`` of the 8-bit RGB image."""
    rgb = np.asarray(rgb)
    return ((rgb[..., 1].astype(np.uint16) << 8) | rgb[..., 2]).astype(np.float32)


def _load_intrinsics_json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise RecordingError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise RecordingError(f"{path}: expected a JSON object with fx, fy, cx, cy, width, height")
    return data


def _image_files(folder: Path, pattern: str | None) -> list[Path]:
    if pattern:
        files = sorted(folder.glob(pattern), key=_natural_key)
    else:
        files = sorted(folder.glob("*.png"), key=_natural_key)
        # NYU folders hold rgb_*, depth_* and synthdepth_* side by side: take camera 1's depth
        for prefix in ("depth_1_", "depth"):
            chosen = [f for f in files if f.name.startswith(prefix)]
            if chosen:
                files = chosen
                break
    return [f for f in files if f.is_file()]


def _timestamps_from_names(files: Sequence[Path], fps: float) -> np.ndarray:
    numbers = [_TRAILING_INT.search(f.stem) for f in files]
    if all(numbers):
        values = np.array([int(m.group(1)) for m in numbers], dtype=float)
        if len(values) < 2 or (np.diff(values) > 0).all():
            return (values - values[0]) / fps
    return np.arange(len(files)) / fps


def read_image_folder(
    path: str | Path,
    intrinsics: Intrinsics | Sequence[float] | None = None,
    depth_unit_mm: float | None = None,
    sensor: str | None = None,
    fps: float | None = None,
    pattern: str | None = None,
) -> Recording:
    """A folder of 16-bit PNG depth images (or NYU RGB frames), one frame a file.

    Intrinsics and the depth unit come from, in this order: the arguments (``intrinsics`` an
    :class:`Intrinsics` or fx, fy, cx, cy), ``sensor`` (a key of :data:`SENSORS`), the folder's
    ``intrinsics.json``. NYU frames need none of them. File names
    are sorted naturally; a trailing frame number in every name sets the timestamps
    (number / fps), so every-20th-frame folders keep their timing.
    """
    folder = Path(path)
    files = _image_files(folder, pattern)
    if not files:
        raise RecordingError(f"{folder}: no PNG images found")
    first = _read_png(files[0])
    nyu = first.ndim == 3
    info_path = folder / "intrinsics.json"
    info = _load_intrinsics_json(info_path) if info_path.is_file() else {}
    known = _sensor(sensor, folder) if sensor else (SENSORS["nyu"] if nyu else None)
    h, w = first.shape[:2]
    if intrinsics is not None and not isinstance(intrinsics, Intrinsics):
        try:  # fx, fy, cx, cy: the size is the images'
            intrinsics = Intrinsics.from_array(intrinsics, w, h)
        except ValueError as exc:
            raise RecordingError(f"{folder}: bad intrinsics {intrinsics!r}: {exc}") from None
    if intrinsics is None:
        if known is not None:
            intrinsics = known.intrinsics
        elif info:
            try:
                intrinsics = Intrinsics.from_dict(info)
            except ValueError as exc:
                raise RecordingError(f"{info_path}: {exc}") from None
        else:
            raise RecordingError(
                f"{folder}: 16-bit PNG depth images but no intrinsics.json; give the intrinsics "
                f"and depth unit (--intrinsics FX,FY,CX,CY --depth-unit MM) or a known sensor "
                f"(--sensor {'|'.join(k for k in SENSORS if k != 'nyu')})"
            )
    if depth_unit_mm is None:
        if nyu:
            depth_unit_mm = 1.0
        elif known is not None:
            depth_unit_mm = known.depth_unit_mm
        elif "depth_unit_mm" in info:
            depth_unit_mm = info["depth_unit_mm"]
        else:
            raise RecordingError(
                f'{folder}: the depth unit is not known; add "depth_unit_mm" to '
                f"{info_path.name} or give --depth-unit MM (mm per raw unit)"
            )
    if isinstance(depth_unit_mm, bool) or not isinstance(depth_unit_mm, int | float):
        raise RecordingError(f"{folder}: depth unit must be a number, got {depth_unit_mm!r}")
    if not (math.isfinite(depth_unit_mm) and depth_unit_mm > 0):
        raise RecordingError(f"{folder}: depth unit must be a positive number of mm")
    if (h, w) != intrinsics.shape:
        raise RecordingError(
            f"{files[0]}: image is {w}x{h} but the intrinsics are "
            f"{intrinsics.width}x{intrinsics.height}"
        )
    fps = float(fps or info.get("fps") or DEFAULT_FPS)
    unit = np.float32(depth_unit_mm)

    def load(i: int) -> np.ndarray:
        raw = first if i == 0 else _read_png(files[i])
        if (raw.ndim == 3) != nyu or raw.shape[:2] != (h, w):
            raise RecordingError(
                f"{files[i]}: shape {raw.shape} does not match the first frame {first.shape}"
            )
        return nyu_depth_mm(raw) if nyu else raw.astype(np.float32) * unit

    meta = {"depth_unit_mm": float(depth_unit_mm), "files": [f.name for f in files]}
    return Recording(
        folder.name,
        folder,
        intrinsics,
        _timestamps_from_names(files, fps),
        load,
        fps=fps,
        meta=meta,
    )


def _sensor(name: str, where: Path) -> Sensor:
    key = name.lower().replace("-", "_")
    if key not in SENSORS:
        raise RecordingError(f"{where}: unknown sensor {name!r}; known: {', '.join(SENSORS)}")
    return SENSORS[key]


# -- point clouds --------------------------------------------------------------------------------
def read_point_cloud(path: str | Path) -> np.ndarray:
    """The (P, 3) xyz of a .ply or .pcd file, as stored (no unit or frame change)."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    if path.suffix.lower() == ".pcd":
        pts = _read_pcd(path)
    else:
        pts = _read_ply(path)
    pts = np.asarray(pts, dtype=float).reshape(-1, 3)
    return pts[np.isfinite(pts).all(axis=1)]  # organized clouds mark missing points with NaN


def _read_ply(path: Path) -> np.ndarray:
    import trimesh

    try:
        loaded = trimesh.load(path, file_type="ply", process=False)
    except Exception as exc:  # trimesh raises many kinds for a broken file
        raise RecordingError(
            f"{path}: not a readable PLY file (corrupt or truncated?): {exc}"
        ) from None
    vertices = getattr(loaded, "vertices", None)
    if vertices is None or len(vertices) == 0:
        raise RecordingError(f"{path}: PLY file holds no vertices")
    return np.asarray(vertices)


_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4",
              ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4"}  # fmt: skip


def _read_pcd(path: Path) -> np.ndarray:
    raw = path.read_bytes()
    header: dict[str, list[str]] = {}
    offset = 0
    while True:
        end = raw.find(b"\n", offset)
        if end < 0:
            raise RecordingError(f"{path}: PCD header has no DATA line (truncated?)")
        line = raw[offset:end].decode("ascii", "replace").strip()
        offset = end + 1
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        header[key.upper()] = values
        if key.upper() == "DATA":
            break
    try:
        fields = header["FIELDS"]
        sizes = [int(s) for s in header["SIZE"]]
        types = header["TYPE"]
        counts = [int(c) for c in header.get("COUNT", ["1"] * len(fields))]
        n = (
            int(header["POINTS"][0])
            if "POINTS" in header
            else int(header["WIDTH"][0]) * int(header.get("HEIGHT", ["1"])[0])
        )
        data_kind = header["DATA"][0].lower()
    except (KeyError, IndexError, ValueError) as exc:
        raise RecordingError(f"{path}: PCD header incomplete or malformed ({exc})") from None
    if not {"x", "y", "z"} <= set(fields):
        raise RecordingError(f"{path}: PCD has no x, y, z fields (fields: {fields})")
    if data_kind == "ascii":
        try:
            table = np.loadtxt(raw[offset:].decode("ascii").splitlines(), ndmin=2)
        except ValueError as exc:
            raise RecordingError(f"{path}: PCD ascii data malformed: {exc}") from None
        cols = np.cumsum([0] + counts)
        if table.shape != (n, cols[-1]):
            raise RecordingError(
                f"{path}: PCD declares {n} points of {cols[-1]} values, data is {table.shape}"
            )
        return np.stack([table[:, cols[fields.index(a)]] for a in "xyz"], axis=1)
    if data_kind == "binary":
        try:
            dtype = np.dtype(
                [
                    (f, _PCD_TYPES[(t.upper(), s)], (c,))
                    for f, s, t, c in zip(fields, sizes, types, counts, strict=True)
                ]
            )
        except (KeyError, ValueError) as exc:
            raise RecordingError(f"{path}: PCD field types not supported ({exc})") from None
        need = n * dtype.itemsize
        if len(raw) - offset < need:
            raise RecordingError(
                f"{path}: PCD binary data truncated: {len(raw) - offset} bytes, needs {need}"
            )
        rec = np.frombuffer(raw, dtype=dtype, count=n, offset=offset)
        return np.stack([rec[a][:, 0] for a in "xyz"], axis=1)
    raise RecordingError(
        f"{path}: PCD DATA {data_kind!r} is not supported (use ascii or binary; "
        "pcl_convert_pcd_ascii_binary converts binary_compressed files)"
    )


def cloud_to_depth(
    points: np.ndarray, intr: Intrinsics, frame: str = "camera", unit_mm: float = 1.0
) -> np.ndarray:
    """A z-buffered depth image (H, W) float32 mm of points seen through ``intr``.

    ``frame`` is the frame the points are in: ``camera`` (OpenCV, z forward: what PCL and Open3D
    write for a depth camera) or ``world`` (ours). ``unit_mm`` is mm per stored unit (1000 for
    metres). Points outside the image or behind the camera are dropped.
    """
    pts = np.asarray(points, dtype=float) * unit_mm
    if frame == "camera":
        pts = world_to_camera(pts)  # the flip is its own inverse: camera -> world
    elif frame != "world":
        raise ValueError(f"frame must be 'camera' or 'world', got {frame!r}")
    u, v, z = project(pts, intr)
    ok = np.isfinite(u) & (z > 0)
    ui, vi = np.rint(u[ok]).astype(int), np.rint(v[ok]).astype(int)
    z = z[ok]
    inside = (ui >= 0) & (ui < intr.width) & (vi >= 0) & (vi < intr.height)
    lin, z = vi[inside] * intr.width + ui[inside], z[inside]
    order = np.lexsort((z, lin))  # by pixel, nearest first
    lin, z = lin[order], z[order]
    first = np.ones(len(lin), dtype=bool)
    first[1:] = lin[1:] != lin[:-1]
    depth = np.zeros(intr.height * intr.width, dtype=np.float32)
    depth[lin[first]] = z[first]
    return depth.reshape(intr.shape)


def _guess_unit_mm(points: np.ndarray) -> float:
    """Metres or mm: a cloud whose median distance is under 20 units is taken to be in metres."""
    if len(points) == 0:
        return 1.0
    return 1000.0 if float(np.median(np.linalg.norm(points, axis=1))) < 20.0 else 1.0


def read_cloud_files(
    files: Sequence[Path],
    name: str,
    intrinsics: Intrinsics | None = None,
    cloud_frame: str = "camera",
    cloud_unit_mm: float | None = None,
    fps: float | None = None,
    where: Path | None = None,
) -> Recording:
    """PLY/PCD point clouds, one frame a file, each rendered into a depth image."""
    intr = intrinsics or KINECT_V1
    if not isinstance(intr, Intrinsics):
        raise RecordingError(
            f"{where or files[0]}: point clouds need full intrinsics (fx, fy, cx, cy, width, "
            f"height) to be seen through, got {intrinsics!r}"
        )
    fps = float(fps or DEFAULT_FPS)
    depths = []
    for f in files:
        pts = read_point_cloud(f)
        unit = cloud_unit_mm if cloud_unit_mm is not None else _guess_unit_mm(pts)
        depth = cloud_to_depth(pts, intr, cloud_frame, unit)
        if not (depth > 0).any():
            raise RecordingError(
                f"{f}: none of its {len(pts)} points falls inside the {intr.width}x{intr.height} "
                f"image (frame {cloud_frame!r}, {unit:g} mm per unit); check the frame and unit"
            )
        depths.append(depth)
    meta = {"files": [f.name for f in files], "cloud_frame": cloud_frame}
    return Recording(
        name, where or files[0], intr, _timestamps_from_names(files, fps),
        lambda i: depths[i], fps=fps, meta=meta,
    )  # fmt: skip


# -- dispatch ------------------------------------------------------------------------------------
def open_recording(
    path: str | Path,
    *,
    intrinsics: Intrinsics | Sequence[float] | None = None,
    depth_unit_mm: float | None = None,
    sensor: str | None = None,
    fps: float | None = None,
    cloud_frame: str = "camera",
    cloud_unit_mm: float | None = None,
) -> Recording:
    """Open a recording, choosing the reader by what ``path`` is.

    ``.npz``: native. A ``.png`` file or a folder of PNGs: 16-bit depth images (intrinsics and
    unit from the arguments, ``sensor``, or ``intrinsics.json``) or NYU RGB frames. ``.ply`` /
    ``.pcd`` files or a folder of them: point clouds rendered through ``intrinsics`` (default
    Kinect v1) from ``cloud_frame`` (``camera`` or ``world``) in ``cloud_unit_mm`` mm per unit
    (default: metres if the cloud's median distance is under 20 units, else mm).
    """
    path = Path(path)
    if not path.exists():
        raise RecordingError(f"{path}: no such file or folder")
    cloud_opts = {"cloud_frame": cloud_frame, "cloud_unit_mm": cloud_unit_mm, "fps": fps}
    if path.is_dir():
        if any(path.glob("*.png")):
            return read_image_folder(path, intrinsics, depth_unit_mm, sensor, fps)
        clouds = sorted(
            (f for f in path.iterdir() if f.suffix.lower() in _CLOUD_SUFFIXES), key=_natural_key
        )
        if clouds:
            return read_cloud_files(clouds, path.name, intrinsics, where=path, **cloud_opts)
        raise RecordingError(f"{path}: folder holds no PNG depth images and no .ply/.pcd clouds")
    suffix = path.suffix.lower()
    if suffix == ".npz":
        return read_native(path)
    if suffix == ".png":
        return read_image_folder(
            path.parent, intrinsics, depth_unit_mm, sensor, fps, pattern=path.name
        )
    if suffix in _CLOUD_SUFFIXES:
        return read_cloud_files([path], path.stem, intrinsics, **cloud_opts)
    raise RecordingError(
        f"{path}: unknown kind of recording (expected .npz, .png, .ply, .pcd or a folder of them)"
    )
