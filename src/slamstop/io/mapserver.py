"""ROS map_server maps: a YAML file naming a PGM/PNG image, read and written.

The YAML fields are those of ROS ``map_server`` / ``nav2_map_server``:

* ``image`` (required): image path, relative to the YAML file's folder unless absolute;
* ``resolution`` (required): metres per pixel, > 0;
* ``origin`` (required): ``[x, y, yaw]`` of the lower-left pixel's lower-left corner;
* ``negate`` (default 0): 0/1 or a boolean; when set, white means occupied;
* ``occupied_thresh`` (default 0.65), ``free_thresh`` (default 0.196): in [0, 1],
  ``free_thresh < occupied_thresh``;
* ``mode`` (default ``trinary``): ``trinary``, ``scale`` or ``raw``.

Pixels are turned into occupancy values as nav2's map_server does: the colour channels are
averaged to ``c`` in 0..255 (alpha excluded), negated if asked (``c = 255 - c``), and
``p = (255 - c) / 255``; then ``p > occupied_thresh`` gives 100 (occupied), ``p < free_thresh``
gives 0 (free), otherwise -1 (unknown) in trinary mode, or in scale mode
``1 + 98 (p - free) / (occ - free)`` (a fully transparent pixel is unknown in scale mode). In
raw mode the pixel value is the occupancy value itself (values above 100 are unknown).

The grid follows the ``nav_msgs/OccupancyGrid`` convention: ``int8`` values -1 (unknown) and
0..100, indexed ``grid[row, col]`` with row 0 at the *bottom* of the image (the row of the
origin, smallest y) and col 0 at the left (smallest x). Cell ``(row, col)`` covers
``x in [ox + col*res, ox + (col+1)*res)``, ``y in [oy + row*res, oy + (row+1)*res)``.

Limits (a FormatError naming the field and its line): ``resolution`` in
[:data:`MIN_RESOLUTION`, :data:`MAX_RESOLUTION`] m, origin coordinates within
:data:`MAX_COORDINATE` m, an image of at most :data:`MAX_MAP_PIXELS` pixels (checked from its
header, before it is decoded: about 2 GiB of working memory). Both files must be regular files.
Numbers in exponent form without a dot (``1e-3``) are numbers (plain YAML 1.1 reads them as text).

This module only knows the file format; it imports nothing of the simulator.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, FormatError
from .atomic import atomic_path
from .files import clip, open_regular, read_text_regular

__all__ = ["MapServerMap", "read_map_yaml", "write_map_yaml", "MAP_MODES", "MIN_RESOLUTION", "MAX_RESOLUTION",
           "MAX_COORDINATE", "MAX_MAP_PIXELS"]

#: Smallest and largest map resolution read (m per pixel).
MIN_RESOLUTION = 1e-6
MAX_RESOLUTION = 1e3
#: Largest |x|, |y| of the origin (m).
MAX_COORDINATE = 1e6
#: Largest image read, in pixels (8192 x 8192): decoding takes about 32 bytes per pixel.
MAX_MAP_PIXELS = 2**26

MAP_MODES = ("trinary", "scale", "raw")
_DEFAULTS: dict[str, Any] = {
    "negate": 0,
    "occupied_thresh": 0.65,
    "free_thresh": 0.196,
    "mode": "trinary",
}
_IMAGE_SUFFIXES = (".pgm", ".png")


@dataclass(frozen=True, eq=False)
class MapServerMap:
    """A map read from (or to be written as) a map_server YAML file.

    Attributes:
        grid: ``int8`` occupancy values (-1 unknown, 0..100), row 0 at the bottom (see module).
        resolution: metres per cell.
        origin: ``(x, y, yaw)`` of the lower-left corner of cell ``(0, 0)``.
        negate, occupied_thresh, free_thresh, mode: the YAML settings used to read it.
        yaml_path, image_path: where it came from (``None`` for maps built in memory).
    """

    grid: np.ndarray
    resolution: float
    origin: tuple[float, float, float]
    negate: bool = False
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    mode: str = "trinary"
    yaml_path: Path | None = None
    image_path: Path | None = None

    @property
    def occupied(self) -> np.ndarray:
        """Boolean mask of cells with value > 50 (map_server's occupied cells are 100)."""
        return self.grid > 50

    @property
    def free(self) -> np.ndarray:
        """Boolean mask of cells with 0 <= value <= 50."""
        return (self.grid >= 0) & (self.grid <= 50)

    @property
    def unknown(self) -> np.ndarray:
        """Boolean mask of cells with value -1."""
        return self.grid < 0


# --------------------------------------------------------------------------- reading


def _loader() -> type:
    """A SafeLoader that reads ``1e-3`` (no dot) as a float, as YAML 1.2 and ROS do."""
    import yaml

    class Loader(yaml.SafeLoader):
        pass

    Loader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
        list("-+0123456789"),
    )
    return Loader


def _key_lines(text: str) -> dict[str, int]:
    """1-based line of each top-level key of a YAML mapping (best effort)."""
    import yaml

    try:
        node = yaml.compose(text, Loader=_loader())
    except (yaml.YAMLError, RecursionError):
        return {}
    lines: dict[str, int] = {}
    if isinstance(node, yaml.MappingNode):
        for key, _value in node.value:
            if isinstance(key, yaml.ScalarNode):
                lines[str(key.value)] = key.start_mark.line + 1
    return lines


def _number(doc: dict[str, Any], key: str, path: Path, lines: dict[str, int]) -> float:
    value = doc[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise FormatError(f"field '{key}' must be a number, got {value!r}", path, lines.get(key))
    value = float(value)
    if not math.isfinite(value):
        raise FormatError(f"field '{key}' must be finite, got {value!r}", path, lines.get(key))
    return value


def _shown(value: object) -> str:
    return clip(repr(value), 60)


def read_map_yaml(path: str | os.PathLike[str]) -> MapServerMap:
    """Read a map_server YAML file and its image.

    Raises:
        FormatError: the YAML cannot be parsed, a field is missing or invalid (the message
            names the field and its line), or the image is missing or unreadable.
    """
    import yaml

    path = Path(path)
    try:
        text = read_text_regular(path)
    except FormatError as exc:
        if exc.detail == "no such file":
            raise FormatError("map YAML file not found", path) from None
        raise
    try:
        doc = yaml.load(text, Loader=_loader())  # a SafeLoader subclass: no arbitrary objects
    except RecursionError:
        raise FormatError("invalid YAML: nested too deeply", path) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = None if mark is None else mark.line + 1
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise FormatError(f"invalid YAML: {problem}", path, line) from None
    if not isinstance(doc, dict):
        raise FormatError("a map YAML must be a mapping of fields (image, resolution, ...)",
                          path, 1)
    lines = _key_lines(text)
    for key in ("image", "resolution", "origin"):
        if key not in doc:
            raise FormatError(f"missing required field '{key}'", path)
    fields = dict(_DEFAULTS)
    fields.update(doc)

    image = fields["image"]
    if not isinstance(image, str) or not image.strip():
        raise FormatError(f"field 'image' must be a file name, got {image!r}", path,
                          lines.get("image"))
    resolution = _number(fields, "resolution", path, lines)
    if resolution <= 0:
        raise FormatError(f"field 'resolution' must be > 0, got {resolution}", path,
                          lines.get("resolution"))
    if not MIN_RESOLUTION <= resolution <= MAX_RESOLUTION:
        raise FormatError(f"field 'resolution' {resolution:g} m is beyond the limits "
                          f"[{MIN_RESOLUTION:g}, {MAX_RESOLUTION:g}] m per pixel", path, lines.get("resolution"))
    origin = fields["origin"]
    if (not isinstance(origin, (list, tuple)) or len(origin) != 3
            or any(isinstance(v, bool) or not isinstance(v, (int, float))
                   or not math.isfinite(float(v)) for v in origin)):
        raise FormatError(f"field 'origin' must be a list [x, y, yaw] of 3 numbers, got "
                          f"{_shown(origin)}", path, lines.get("origin"))
    if max(abs(float(v)) for v in origin) > MAX_COORDINATE:
        raise FormatError(f"field 'origin' {list(origin)!r} is beyond the limit |x|, |y|, |yaw| <= "
                          f"{MAX_COORDINATE:g}", path, lines.get("origin"))
    negate = fields["negate"]
    if isinstance(negate, bool):
        negate_flag = negate
    elif isinstance(negate, int) and negate in (0, 1):
        negate_flag = bool(negate)
    else:
        raise FormatError(f"field 'negate' must be 0 or 1, got {negate!r}", path,
                          lines.get("negate"))
    occ = _number(fields, "occupied_thresh", path, lines)
    free = _number(fields, "free_thresh", path, lines)
    for key, val in (("occupied_thresh", occ), ("free_thresh", free)):
        if not 0.0 <= val <= 1.0:
            raise FormatError(f"field '{key}' must be in [0, 1], got {val}", path,
                              lines.get(key))
    if not free < occ:
        raise FormatError(f"field 'free_thresh' ({free}) must be smaller than "
                          f"'occupied_thresh' ({occ})", path, lines.get("free_thresh"))
    mode = fields["mode"]
    if not isinstance(mode, str) or mode.lower() not in MAP_MODES:
        raise FormatError(f"field 'mode' must be one of {', '.join(MAP_MODES)}, got {mode!r}",
                          path, lines.get("mode"))
    mode = mode.lower()

    image_path = Path(image)
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    pixels, alpha = _load_image(image_path, path, lines.get("image"))
    grid = _pixels_to_grid(pixels, alpha, negate_flag, occ, free, mode)
    return MapServerMap(
        grid=grid,
        resolution=resolution,
        origin=(float(origin[0]), float(origin[1]), float(origin[2])),
        negate=negate_flag,
        occupied_thresh=occ,
        free_thresh=free,
        mode=mode,
        yaml_path=path,
        image_path=image_path,
    )


def _load_image(image_path: Path, yaml_path: Path,
                line: int | None) -> tuple[np.ndarray, np.ndarray | None]:
    """Channel-averaged pixel values (float, top row first) and the alpha channel or None."""
    from PIL import Image, UnidentifiedImageError

    try:
        handle = open_regular(image_path)
    except FormatError as exc:
        what = "image file not found" if exc.detail == "no such file" else f"image file {exc.detail}"
        raise FormatError(f"field 'image': {what}: {image_path}", yaml_path, line) from None
    try:
        with handle, Image.open(handle) as img:
            width, height = img.size
            if width * height > MAX_MAP_PIXELS:
                raise FormatError(f"field 'image': {image_path} is {width} x {height} pixels, beyond the limit "
                                  f"of {MAX_MAP_PIXELS} pixels", yaml_path, line)
            if width * height == 0:
                raise FormatError(f"field 'image': {image_path} is {width} x {height} pixels (empty)",
                                  yaml_path, line)
            img.load()
            if img.mode == "P":
                img = img.convert("RGBA" if "transparency" in img.info else "RGB")
            elif img.mode == "1":
                img = img.convert("L")
            elif img.mode in ("I;16", "I;16B", "I;16L", "I"):
                # 16-bit grey: map_server works on 8 bits; keep the high byte.
                arr16 = np.asarray(img, dtype=np.int64)
                img = Image.fromarray((np.clip(arr16, 0, 65535) >> 8).astype(np.uint8), "L")
            if img.mode not in ("L", "LA", "RGB", "RGBA"):
                raise FormatError(f"field 'image': unsupported image mode {img.mode!r} in "
                                  f"{image_path}", yaml_path, line)
            arr = np.asarray(img, dtype=np.float64)
    except FormatError:
        raise
    except Image.DecompressionBombError:
        raise FormatError(f"field 'image': {image_path} is beyond the limit of {MAX_MAP_PIXELS} pixels (Pillow "
                          "refuses it as a decompression bomb)", yaml_path, line) from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError, EOFError) as exc:
        # Pillow reports bad headers (PNM maxval, token lengths, P2 on binary data) as ValueError
        detail = clip(str(exc) or type(exc).__name__)
        raise FormatError(f"field 'image': cannot read image {image_path}: {detail}", yaml_path,
                          line) from None
    if arr.ndim == 2:
        return arr, None
    if arr.shape[2] not in (2, 4):
        return arr.mean(axis=2), None
    return arr[..., :-1].mean(axis=2), arr[..., -1]


def _pixels_to_grid(pixels: np.ndarray, alpha: np.ndarray | None, negate: bool, occ: float,
                    free: float, mode: str) -> np.ndarray:
    c = 255.0 - pixels if negate else pixels
    if mode == "raw":
        raw = np.floor(c).astype(np.int64)
        grid = np.where(raw <= 100, raw, -1)
    else:
        p = (255.0 - c) / 255.0
        grid = np.full(p.shape, -1, dtype=np.int64)
        grid[p > occ] = 100
        grid[p < free] = 0
        if mode == "scale":
            mid = (p <= occ) & (p >= free)
            if alpha is not None:
                mid &= alpha > 0
            grid[mid] = np.rint(1.0 + 98.0 * (p[mid] - free) / (occ - free)).astype(np.int64)
    return np.ascontiguousarray(np.flipud(grid)).astype(np.int8)


# --------------------------------------------------------------------------- writing


def write_map_yaml(
    path: str | os.PathLike[str],
    grid: np.ndarray,
    resolution: float,
    origin: tuple[float, float] | tuple[float, float, float],
    *,
    image: str | None = None,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.196,
) -> Path:
    """Write a map_server map: a trinary PGM image and its YAML file, as ``map_saver`` does.

    Args:
        path: the YAML file to write (``.yaml``); the image goes beside it.
        grid: occupancy values in the OccupancyGrid convention (see module), any integer or
            float array of shape (rows, cols): negative = unknown, otherwise 0..100. A boolean
            array is read as True = occupied, False = free.
        resolution: metres per cell (> 0).
        origin: ``(x, y)`` or ``(x, y, yaw)`` of the lower-left corner of cell (0, 0).
        image: the image file name (default: the YAML name with ``.pgm``; ``.png`` also works).
        occupied_thresh, free_thresh: written to the YAML; a cell is written occupied (black,
            0) when its value > ``100 * occupied_thresh``, free (254) when 0 <= value <
            ``100 * free_thresh``, unknown (205) otherwise, so that reading the files back
            gives the same free/occupied/unknown classification.

    Returns:
        The path of the YAML file. Both files are written to temporary names and renamed, so
        a failure never leaves a half-written map.

    Raises:
        ConfigError: bad grid, resolution, origin, thresholds or image name.
    """
    import yaml
    from PIL import Image

    path = Path(path)
    arr = np.asarray(grid)
    if arr.ndim != 2 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ConfigError(f"grid must be a non-empty 2-D array, got shape {arr.shape}")
    if arr.dtype == bool:
        values = np.where(arr, 100.0, 0.0)
    elif np.issubdtype(arr.dtype, np.number):
        values = arr.astype(np.float64)
        if not np.all(np.isfinite(values)) or np.any(values > 100):
            raise ConfigError("grid values must be finite and <= 100 (negative = unknown)")
    else:
        raise ConfigError(f"grid must be numeric or boolean, got dtype {arr.dtype}")
    if not (isinstance(resolution, (int, float)) and math.isfinite(resolution)
            and resolution > 0):
        raise ConfigError(f"resolution must be a positive number, got {resolution!r}")
    org = [float(v) for v in origin]
    if len(org) == 2:
        org.append(0.0)
    if len(org) != 3 or not all(math.isfinite(v) for v in org):
        raise ConfigError(f"origin must be (x, y) or (x, y, yaw), got {origin!r}")
    if not 0.0 <= free_thresh < occupied_thresh <= 1.0:
        raise ConfigError(f"need 0 <= free_thresh < occupied_thresh <= 1, got "
                          f"{free_thresh}, {occupied_thresh}")
    if image is None:
        image = path.with_suffix(".pgm").name
    if Path(image).name != image or Path(image).suffix.lower() not in _IMAGE_SUFFIXES:
        raise ConfigError(f"image must be a plain file name ending in .pgm or .png, got "
                          f"{image!r}")
    image_path = path.parent / image

    pix = np.full(values.shape, 205, dtype=np.uint8)
    known = values >= 0
    pix[known & (values < 100.0 * free_thresh)] = 254
    pix[known & (values > 100.0 * occupied_thresh)] = 0
    pix = np.ascontiguousarray(np.flipud(pix))

    doc = {
        "image": image,
        "resolution": float(resolution),
        "origin": org,
        "negate": 0,
        "occupied_thresh": float(occupied_thresh),
        "free_thresh": float(free_thresh),
        "mode": "trinary",
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    # the YAML is renamed into place first and the image last (inner context exits first)
    with atomic_path(image_path) as tmp_img, atomic_path(path) as tmp_yaml:
        fmt = "PNG" if image_path.suffix.lower() == ".png" else "PPM"
        Image.fromarray(pix, "L").save(tmp_img, format=fmt)
        tmp_yaml.write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None),
                            encoding="utf-8")
    return path
