"""Occupancy grid maps: ROS ``map_server`` files (YAML + PGM/PNG) and histloc's text worlds.

Conventions (shared by every stage):

* ``GridMap.occupancy`` is ``int8`` of shape ``(height, width)``, row 0 at the *bottom* (smallest y),
  values ``100`` occupied, ``0`` free, ``-1`` unknown, exactly as ``nav_msgs/OccupancyGrid.data``.
* ``origin_x_m, origin_y_m`` is the position (frame ``map``) of the lower-left corner of cell (0, 0);
  map yaw (``origin[2]``) must be 0.
* Cell (row r, column c) covers ``[ox + c*res, ox + (c+1)*res) x [oy + r*res, oy + (r+1)*res)``.

map_server rule (trinary mode): ``p = (255 - v) / 255`` (``v / 255`` if ``negate``); ``p > occupied_thresh``
is occupied, ``p < free_thresh`` free, else unknown. Image row 0 is the top of the map.

Text worlds (``*.world``) are line based, units metres, ``#`` starts a comment::

    histloc-world 1
    size 18 55              # width height [m]; the map spans [0, w] x [0, h]
    resolution 0.05         # [m/cell]
    border 0.1              # outer wall of this thickness [m]
    wall x1 y1 x2 y2 [t]    # straight wall, thickness t [m] (default 0.1)
    room x0 y0 x1 y1 [t]    # rectangular outline of walls
    door x1 y1 x2 y2 [w]    # clears a gap of width w [m] (default 0.9) around segment (x1,y1)-(x2,y2)
    box x0 y0 x1 y1         # filled rectangle (furniture, cabinets)
    pillar x y r            # filled disc of radius r [m]
    unknown x0 y0 x1 y1     # cells the map does not know (rendered -1)

Commands apply in order, so a ``door`` clears only walls drawn before it.
"""

from __future__ import annotations

import hashlib
import io
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from histloc_cli.errors import MapError

OCCUPIED = 100
FREE = 0
UNKNOWN = -1


@dataclass(frozen=True)
class GridMap:
    """A 2-D occupancy grid in frame ``map`` (see module docstring for conventions)."""

    occupancy: np.ndarray  # int8 (height, width): 100 occupied, 0 free, -1 unknown
    resolution_m: float  # cell edge [m]
    origin_x_m: float  # x of the lower-left corner of cell (0, 0) [m]
    origin_y_m: float  # y of the lower-left corner of cell (0, 0) [m]
    name: str = "map"

    @property
    def height(self) -> int:
        return int(self.occupancy.shape[0])

    @property
    def width(self) -> int:
        return int(self.occupancy.shape[1])

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) [m]."""
        return self.width * self.resolution_m, self.height * self.resolution_m

    def occupied_mask(self) -> np.ndarray:
        """bool (height, width): True where the cell is occupied (unknown counts as free)."""
        return self.occupancy == OCCUPIED

    def world_to_cell(self, x_m: float, y_m: float) -> tuple[int, int]:
        """(row, col) of the cell containing point (x, y); may lie outside the grid."""
        col = math.floor((x_m - self.origin_x_m) / self.resolution_m)
        row = math.floor((y_m - self.origin_y_m) / self.resolution_m)
        return row, col

    def is_free(self, x_m: float, y_m: float) -> bool:
        row, col = self.world_to_cell(x_m, y_m)
        if not (0 <= row < self.height and 0 <= col < self.width):
            return False
        return bool(self.occupancy[row, col] == FREE)

    def digest(self) -> str:
        """Content hash (hex), stable across runs: keys caches built from this map."""
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.occupancy, dtype=np.int8).tobytes())
        h.update(repr((self.occupancy.shape, self.resolution_m, self.origin_x_m, self.origin_y_m)).encode())
        return h.hexdigest()


# --------------------------------------------------------------------------------------------- loading


def load_map(path: str | Path) -> GridMap:
    """Load a map from a map_server YAML (``.yaml``/``.yml``) or a text world (``.world``)."""
    p = Path(path)
    if not p.is_file():
        raise MapError("map file not found", file=p)
    suffix = p.suffix.lower()
    if suffix in (".yaml", ".yml"):
        return load_map_server(p)
    if suffix == ".world":
        return load_world(p)
    raise MapError(f"unknown map format {suffix!r}; expected a map_server .yaml or a .world file", file=p)


#: Largest map accepted [cells] (map_server images, text worlds and ``/map`` messages alike): 50 M cells
#: is 350 x 350 m at 5 cm, and costs about 50 MB as int8 plus the float grey values while loading.
MAX_MAP_CELLS = 50_000_000
#: Accepted map resolution [m/cell]: a millimetre to a kilometre.
MIN_RESOLUTION_M = 1e-3
MAX_RESOLUTION_M = 1e3
#: Largest |coordinate| of a map origin or a world command [m].
MAX_COORDINATE_M = 1e7


def check_resolution(
    value: object, *, file: str | Path, field: str = "resolution", line: int | None = None
) -> float:
    """``value`` as a finite resolution [m/cell] in [:data:`MIN_RESOLUTION_M`, :data:`MAX_RESOLUTION_M`],
    else a :class:`MapError` naming ``field``."""
    try:
        res = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise MapError(f"must be a number [m/cell], got {value!r}", file=file, field=field,
                       line=line) from None
    if res <= 0:
        raise MapError(f"must be > 0, got {res!r}", file=file, field=field, line=line)
    if not math.isfinite(res) or not MIN_RESOLUTION_M <= res <= MAX_RESOLUTION_M:
        raise MapError(
            f"must be a finite number in [{MIN_RESOLUTION_M:g}, {MAX_RESOLUTION_M:g}] m/cell, got {res!r}",
            file=file, field=field, line=line,
        )
    return res


def check_map_size(width: int, height: int, *, file: str | Path, field: str | None = None) -> None:
    """Width and height [cells] both > 0 and their product at most :data:`MAX_MAP_CELLS` (checked
    before anything of that size is allocated)."""
    if width <= 0 or height <= 0:
        raise MapError(f"width and height must be > 0 cells, got {width} x {height}", file=file, field=field)
    if width * height > MAX_MAP_CELLS:
        raise MapError(
            f"map of {width} x {height} cells is larger than the cap of {MAX_MAP_CELLS:,} cells",
            file=file, field=field,
        )


def load_map_server(path: str | Path) -> GridMap:
    """Read a ROS map_server map (YAML metadata + PGM or PNG image), trinary mode.

    Every number is checked where it enters (issue 11): resolution finite in
    [:data:`MIN_RESOLUTION_M`, :data:`MAX_RESOLUTION_M`], origin finite, ``0 <= free_thresh <
    occupied_thresh <= 1``, image size > 0 and at most :data:`MAX_MAP_CELLS`; a duplicate key is an error.
    """
    from histloc_cli.yamlio import first_duplicate_key, yaml_loader

    p = Path(path)
    try:
        text = p.read_text()
        loader = yaml_loader()
        dup = first_duplicate_key(yaml.compose(text, Loader=loader))
        if dup is not None:
            raise MapError(f"duplicate key {dup.value!r}", file=p, line=dup.start_mark.line + 1)
        meta = yaml.load(text, Loader=loader)  # noqa: S506 (a SafeLoader)
    except (OSError, UnicodeDecodeError, yaml.YAMLError, ValueError) as exc:
        if isinstance(exc, MapError):
            raise
        raise MapError(f"cannot read map YAML: {exc}".splitlines()[0], file=p) from None
    if not isinstance(meta, dict):
        raise MapError("expected a mapping with image, resolution, origin", file=p)
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise MapError("missing required key", file=p, field=key)
    mode = meta.get("mode", "trinary")
    if mode != "trinary":
        raise MapError(f"only mode 'trinary' is supported, got {mode!r}", file=p, field="mode")
    resolution = check_resolution(meta["resolution"], file=p)
    if not isinstance(meta["origin"], list | tuple) or len(meta["origin"]) != 3:
        raise MapError(f"expected [x, y, yaw], got {meta['origin']!r}", file=p, field="origin")
    try:
        origin = [float(v) for v in meta["origin"]]
        occ_t = float(meta.get("occupied_thresh", 0.65))
        free_t = float(meta.get("free_thresh", 0.196))
        negate = bool(int(meta.get("negate", 0)))
    except (TypeError, ValueError, OverflowError):
        raise MapError("origin, thresholds and negate must be numbers", file=p) from None
    if not all(math.isfinite(v) and abs(v) <= MAX_COORDINATE_M for v in origin):
        raise MapError(f"must be finite numbers within +-{MAX_COORDINATE_M:g} m, got {meta['origin']!r}",
                       file=p, field="origin")
    if abs(origin[2]) > 1e-9:
        raise MapError("rotated maps (origin yaw != 0) are not supported", file=p, field="origin")
    if not (math.isfinite(occ_t) and math.isfinite(free_t) and 0.0 <= free_t < occ_t <= 1.0):
        raise MapError(
            f"thresholds must be finite with 0 <= free_thresh < occupied_thresh <= 1, got free_thresh "
            f"{free_t!r}, occupied_thresh {occ_t!r}", file=p, field="occupied_thresh",
        )
    image_path = Path(str(meta["image"]))
    if not image_path.is_absolute():
        image_path = p.parent / image_path
    if not image_path.is_file():
        raise MapError(f"image {image_path} not found", file=p, field="image")
    pixels = _read_image(image_path)
    prob = pixels.astype(np.float64) / 255.0 if negate else (255.0 - pixels.astype(np.float64)) / 255.0
    occ = np.full(pixels.shape, UNKNOWN, dtype=np.int8)
    occ[prob > occ_t] = OCCUPIED
    occ[prob < free_t] = FREE
    return GridMap(np.ascontiguousarray(occ[::-1]), resolution, origin[0], origin[1], name=p.stem)


def _read_image(path: Path) -> np.ndarray:
    """Grey values (uint8, image row order: top first) of a PGM (P2/P5) or PNG file."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MapError(f"cannot read image: {exc.strerror}", file=path) from None
    if data[:2] in (b"P5", b"P2"):
        return _read_pgm(data, path)
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return _read_png(data, path)
    raise MapError("image is neither PGM (P2/P5) nor PNG", file=path)


def _read_png(data: bytes, path: Path) -> np.ndarray:
    """Grey values of a PNG; its size (IHDR) is checked against the cap before the body is decoded."""
    if len(data) < 24 or data[12:16] != b"IHDR":
        raise MapError("truncated PNG header (no IHDR chunk)", file=path)
    width = int.from_bytes(data[16:20], "big")
    height = int.from_bytes(data[20:24], "big")
    check_map_size(width, height, file=path)
    import matplotlib.image

    try:
        img = matplotlib.image.imread(io.BytesIO(data), format="png")
    except Exception as exc:  # PIL raises OSError, SyntaxError, ValueError, zlib.error, ... on a bad body
        raise MapError(f"cannot decode PNG: {exc}".splitlines()[0], file=path) from None
    if img.ndim == 3:
        img = img[..., :3].mean(axis=2)
    if img.dtype != np.uint8:
        img = np.round(np.asarray(img, dtype=np.float64) * 255.0).astype(np.uint8)
    return np.asarray(img, dtype=np.uint8)


def _read_pgm(data: bytes, path: Path) -> np.ndarray:
    tokens: list[bytes] = []
    pos = 2
    magic = data[:2]
    while len(tokens) < 3:
        while pos < len(data) and data[pos : pos + 1].isspace():
            pos += 1
        if data[pos : pos + 1] == b"#":
            while pos < len(data) and data[pos : pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < len(data) and not data[pos : pos + 1].isspace():
            pos += 1
        if start == pos:
            raise MapError("truncated PGM header", file=path)
        tokens.append(data[start:pos])
    try:
        width, height, maxval = (int(t) for t in tokens)
    except ValueError:
        raise MapError("malformed PGM header: width, height and maxval must be integers", file=path) from None
    check_map_size(width, height, file=path)
    if maxval <= 0 or maxval > 65535:
        raise MapError(f"PGM maxval {maxval} out of range 1..65535", file=path)
    if magic == b"P2":
        words = data[pos:].split()
        if len(words) < width * height:
            raise MapError(f"PGM has {len(words)} pixels, expected {width * height}", file=path)
        try:
            values = np.array(words[: width * height], dtype=np.int64)
        except (ValueError, OverflowError):
            bad = next((w for w in words[: width * height] if not w.isdigit()), b"?")
            word = bad.decode(errors="replace")
            raise MapError(f"P2 PGM pixel {word!r} is not a number", file=path) from None
        if values.size and (values.min() < 0 or values.max() > maxval):
            raise MapError(f"P2 PGM pixel values must lie in 0..{maxval}", file=path)
    else:
        pos += 1  # exactly one whitespace byte after maxval
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
        n_avail = max(0, len(data) - pos) // dtype.itemsize
        if n_avail < width * height:
            raise MapError(f"PGM has {n_avail} pixels, expected {width * height}", file=path)
        values = np.frombuffer(data, dtype=dtype, count=width * height, offset=pos)
    img = np.minimum(values[: width * height], maxval).reshape(height, width).astype(np.float64)
    return np.round(img * (255.0 / maxval)).astype(np.uint8)


def save_map_server(grid: GridMap, yaml_path: str | Path) -> None:
    """Write ``grid`` as a map_server pair ``NAME.yaml`` + ``NAME.pgm`` (each written atomically)."""
    yp = Path(yaml_path)
    pgm_path = yp.with_suffix(".pgm")
    img = np.full(grid.occupancy.shape, 205, dtype=np.uint8)
    img[grid.occupancy == OCCUPIED] = 0
    img[grid.occupancy == FREE] = 254
    header = f"P5\n{grid.width} {grid.height}\n255\n".encode()
    atomic_write_bytes(pgm_path, header + np.ascontiguousarray(img[::-1]).tobytes())
    meta = {
        "image": pgm_path.name,
        "resolution": grid.resolution_m,
        "origin": [grid.origin_x_m, grid.origin_y_m, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    atomic_write_bytes(yp, yaml.safe_dump(meta, sort_keys=False).encode())


def _process_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


#: Permission bits of new files: what ``open()`` would give (mkstemp alone makes them 0600).
_FILE_MODE = 0o666 & ~_process_umask()


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and a rename.

    The temporary name carries the pid (:mod:`histloc_cli.tempnames`), so a later run can remove what a
    killed one left. A failed write (read-only folder, full disk) becomes one :class:`OutputError`; the
    temporary file is removed and an old ``path`` stays as it was.
    """
    from histloc_cli.errors import OutputError
    from histloc_cli.tempnames import temp_prefix

    p = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=temp_prefix(p.name), suffix=".tmp", dir=p.parent or ".")
    except OSError as exc:
        raise OutputError(f"could not write: {exc.strerror}", file=p) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), _FILE_MODE)
            fh.write(data)
        os.replace(tmp, p)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise OutputError(f"could not write: {exc.strerror}", file=p) from None
        raise


# ----------------------------------------------------------------------------------------- text worlds

_WORLD_ARGS: dict[str, tuple[int, int]] = {  # command -> (min args, max args)
    "size": (2, 2),
    "resolution": (1, 1),
    "border": (1, 1),
    "wall": (4, 5),
    "room": (4, 5),
    "door": (4, 5),
    "box": (4, 4),
    "pillar": (3, 3),
    "unknown": (4, 4),
}


def load_world(path: str | Path) -> GridMap:
    """Rasterize a text world file (format in the module docstring)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise MapError(f"cannot read world file: {exc.strerror}", file=p) from None
    except UnicodeDecodeError:
        raise MapError("not a text world file (it is not UTF-8 text)", file=p) from None
    if "\x00" in text:
        raise MapError("not a text world file (it holds NUL bytes)", file=p)
    return parse_world(text, name=p.stem, file=str(p))


def parse_world(text: str, *, name: str = "world", file: str = "<world>") -> GridMap:
    """Rasterize world ``text``; errors name ``file`` and the line."""
    lines = text.splitlines()
    commands: list[tuple[int, str, list[float]]] = []
    header_seen = False
    for lineno, raw in enumerate(lines, start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        words = line.split()
        if not header_seen:
            if words != ["histloc-world", "1"]:
                raise MapError("first line must be 'histloc-world 1'", file=file, line=lineno)
            header_seen = True
            continue
        cmd, args = words[0], words[1:]
        if cmd not in _WORLD_ARGS:
            raise MapError(
                f"unknown command {cmd!r}; expected one of {', '.join(sorted(_WORLD_ARGS))}",
                file=file,
                line=lineno,
            )
        lo, hi = _WORLD_ARGS[cmd]
        if not lo <= len(args) <= hi:
            want = str(lo) if lo == hi else f"{lo} to {hi}"
            raise MapError(f"{cmd} takes {want} numbers, got {len(args)}", file=file, line=lineno)
        try:
            values = [float(a) for a in args]
        except ValueError:
            raise MapError(f"{cmd}: arguments must be numbers, got {' '.join(args)!r}", file=file,
                           line=lineno) from None
        if not all(math.isfinite(v) and abs(v) <= MAX_COORDINATE_M for v in values):
            raise MapError(f"{cmd}: arguments must be finite numbers within +-{MAX_COORDINATE_M:g} m, "
                           f"got {' '.join(args)!r}", file=file, line=lineno)
        commands.append((lineno, cmd, values))
    if not header_seen:
        raise MapError("empty world file; expected 'histloc-world 1'", file=file)
    settings = {cmd: (lineno, vals) for lineno, cmd, vals in commands if cmd in ("size", "resolution")}
    if "size" not in settings:
        raise MapError("missing 'size WIDTH HEIGHT'", file=file)
    width_m, height_m = settings["size"][1]
    res = settings["resolution"][1][0] if "resolution" in settings else 0.05
    if width_m <= 0 or height_m <= 0 or res <= 0:
        raise MapError("size and resolution must be > 0", file=file, line=settings["size"][0])
    if "resolution" in settings:
        check_resolution(res, file=file, field="resolution", line=settings["resolution"][0])
    w = int(round(width_m / res))
    h = int(round(height_m / res))
    if w * h > MAX_MAP_CELLS:
        raise MapError(f"world of {w} x {h} cells is larger than the cap of {MAX_MAP_CELLS:,} cells",
                       file=file, line=settings["size"][0])
    if w <= 0 or h <= 0:
        raise MapError(f"size {width_m:g} x {height_m:g} m is less than one cell of {res:g} m", file=file,
                       line=settings["size"][0])
    occ = np.zeros((h, w), dtype=np.int8)
    # cell centres
    xs = (np.arange(w) + 0.5) * res
    ys = (np.arange(h) + 0.5) * res
    for _lineno, cmd, v in commands:
        if cmd in ("size", "resolution"):
            continue
        if cmd == "border":
            t = v[0]
            nb = max(1, int(round(t / res)))
            occ[:nb, :] = OCCUPIED
            occ[-nb:, :] = OCCUPIED
            occ[:, :nb] = OCCUPIED
            occ[:, -nb:] = OCCUPIED
        elif cmd == "wall":
            t = v[4] if len(v) > 4 else 0.1
            _paint_segment(occ, xs, ys, v[0], v[1], v[2], v[3], t / 2.0, OCCUPIED)
        elif cmd == "room":
            t = v[4] if len(v) > 4 else 0.1
            x0, y0, x1, y1 = v[:4]
            for a, b, c, d in ((x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)):
                _paint_segment(occ, xs, ys, a, b, c, d, t / 2.0, OCCUPIED)
        elif cmd == "door":
            width = v[4] if len(v) > 4 else 0.9
            _paint_segment(occ, xs, ys, v[0], v[1], v[2], v[3], width / 2.0, FREE, only=OCCUPIED)
        elif cmd in ("box", "unknown"):
            x0, x1 = sorted((v[0], v[2]))
            y0, y1 = sorted((v[1], v[3]))
            cols = (xs >= x0) & (xs <= x1)
            rows = (ys >= y0) & (ys <= y1)
            occ[np.ix_(rows, cols)] = OCCUPIED if cmd == "box" else UNKNOWN
        elif cmd == "pillar":
            cx, cy, r = v
            c0, c1 = np.searchsorted(xs, cx - r), np.searchsorted(xs, cx + r, side="right")
            r0, r1 = np.searchsorted(ys, cy - r), np.searchsorted(ys, cy + r, side="right")
            mask = (xs[None, c0:c1] - cx) ** 2 + (ys[r0:r1, None] - cy) ** 2 <= r * r
            occ[r0:r1, c0:c1][mask] = OCCUPIED
    return GridMap(occ, res, 0.0, 0.0, name=name)


def _paint_segment(
    occ: np.ndarray,
    xs: np.ndarray,
    ys: np.ndarray,
    x1: float,
    y1: float,
    x2: float,
    y2: float,
    half_width: float,
    value: int,
    only: int | None = None,
) -> None:
    """Set cells whose centre is within ``half_width`` of segment (x1,y1)-(x2,y2) to ``value``."""
    res = float(xs[1] - xs[0]) if xs.size > 1 else 1.0
    pad = half_width + res
    c0 = max(0, int(np.searchsorted(xs, min(x1, x2) - pad)))
    c1 = min(xs.size, int(np.searchsorted(xs, max(x1, x2) + pad)))
    r0 = max(0, int(np.searchsorted(ys, min(y1, y2) - pad)))
    r1 = min(ys.size, int(np.searchsorted(ys, max(y1, y2) + pad)))
    if c0 >= c1 or r0 >= r1:
        return
    px = xs[None, c0:c1]
    py = ys[r0:r1, None]
    dx, dy = x2 - x1, y2 - y1
    seg2 = dx * dx + dy * dy
    t = np.zeros(np.broadcast_shapes(px.shape, py.shape)) if seg2 == 0 else np.clip(
        ((px - x1) * dx + (py - y1) * dy) / seg2, 0.0, 1.0
    )
    d2 = (px - (x1 + t * dx)) ** 2 + (py - (y1 + t * dy)) ** 2
    # half a cell of tolerance so a 0.1 m wall on a 0.05 m grid is two cells thick, whatever its position
    mask = d2 <= (half_width + 0.5 * res * 0.999) ** 2 if value == OCCUPIED else d2 <= half_width**2
    block = occ[r0:r1, c0:c1]
    if only is not None:
        mask &= block == only
    block[mask] = value
