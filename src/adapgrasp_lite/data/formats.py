"""Dataset label formats: AdapGraspDataset (official JSON), Cornell and Jacquard grasp files.

Every loader returns grasps as the one array of `adapgrasp_lite.core.grasp`: float64 (K, 7) with
columns x, y, w, h, theta (radians, folded into [-pi/2, pi/2)), FGW, GAW, in pixels of the
original image. Bad input raises `DatasetError` naming the file, the key or line, the index
and what is wrong; `scan_dataset` collects every problem of a folder instead of stopping.

AdapGraspDataset label file (official): a JSON object whose keys are category ids "0" ... "22",
optionally followed by one letter "a" (a second instance of the category in the image), and
whose values are lists of grasps [x, y, width_i, width_e, height, angle_deg, rank]:
width_i = w, width_e = FGW, height = h, angle in degrees (values such as 270 occur and are
folded), rank an integer 1..4 with GAW = rank / 4 - 0.125.

Cornell and Jacquard have no final width and no affordance: their loaders set FGW = w (the
jaws close from the annotated opening, no FGW information) and GAW = nan (no level; the
metrics waive the GAW condition for such ground truth).
"""
from __future__ import annotations

import json
import math
import re
import sys
from pathlib import Path

import numpy as np

from adapgrasp_lite.util import fileio
from adapgrasp_lite.core import grasp

SPLITS = ("train", "val", "test", "unseen")
N_CATEGORY_IDS = 23  # ids 0..22 as in the official configuration


LABEL_FIELDS = ("x", "y", "width_i", "width_e", "height", "angle", "rank")

# Bounds of one label file, checked before it is parsed (a 200 MB label with 4 million grasps took
# 89 s and 3.1 GB to check). The official labels hold tens of grasps (the generated ones at most
# 27, about 2 KB); 1 MiB holds some 20 000 grasps, MAX_LABEL_GRASPS bounds a denser file.
MAX_LABEL_BYTES = 1 << 20
MAX_LABEL_GRASPS = 10000
# No width or height exceeds the diagonal of the largest image we read (fileio.MAX_SIDE square,
# 5793 px); `data check` bounds them by each image's own diagonal. 1e39 passed as finite and
# overflowed float32 30 s into `train`.
MAX_EXTENT = math.hypot(fileio.MAX_SIDE, fileio.MAX_SIDE)


_KEY = re.compile(r"^(0|[1-9][0-9]?)(a?)$")


class DatasetError(ValueError):
    """Bad dataset input. `file`, `key` (a label key, or "line N"), `index` (grasp index) may be None."""

    def __init__(self, file, key=None, index=None, message: str = ""):
        self.file, self.key, self.index, self.message = str(file), key, index, message
        super().__init__(_where(self.file, key, index) + message)


def _where(file, key, index) -> str:
    """`path: key[index]: ` (the parts that are known)."""
    s = f"{file}: "
    if key is not None:
        s += f"{key}[{index}]: " if index is not None else f"{key}: "
    return s


def _parse_key(key: str):
    """'3' -> (3, 0), '3a' -> (3, 1); None if the key is not a valid category key."""
    m = _KEY.match(key) if isinstance(key, str) else None
    if not m or int(m.group(1)) >= N_CATEGORY_IDS:
        return None
    return int(m.group(1)), 1 if m.group(2) else 0


def _parse_grasp(row):
    """One official grasp list -> (values (7,) float, None) or (None, what is wrong)."""
    if not isinstance(row, list):
        return None, f"a grasp must be a list of 7 numbers {list(LABEL_FIELDS)}, got {type(row).__name__}"
    if len(row) != 7:
        return None, f"a grasp needs 7 values {list(LABEL_FIELDS)}, got {len(row)}"
    for name, v in zip(LABEL_FIELDS, row):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return None, f"{name} is not a number: {_short(v)}"
        try:
            finite = math.isfinite(v)
        except OverflowError:  # an integer beyond float range (JSON allows any number of digits)
            return None, f"{name} is too large: {_short(v)}"
        if not finite:
            return None, f"{name} is not finite: {v!r}"
    x, y, wi, we, h, angle, rank = (float(v) for v in row)
    for name, v in (("x", x), ("y", y), ("width_i", wi), ("height", h), ("angle", angle)):
        if abs(v) > (360.0 * 1e6 if name == "angle" else MAX_EXTENT):
            return None, (f"{name} {v:g} is beyond any image (at most {MAX_EXTENT:.0f} px, the diagonal of "
                          f"{fileio.MAX_SIDE}x{fileio.MAX_SIDE})" if name != "angle" else f"angle {v:g} is absurd")
    if wi <= 0:
        return None, f"width_i must be > 0, got {wi:g}"
    if h <= 0:
        return None, f"height must be > 0, got {h:g}"
    if we <= 0:
        return None, f"width_e (FGW) must be > 0, got {we:g}"
    if we > wi:
        return None, f"width_e (FGW) {we:g} exceeds width_i {wi:g}"
    if rank != int(rank) or not 1 <= rank <= 4:
        return None, f"rank must be an integer 1..4, got {row[6]!r}"
    return np.array([x, y, wi, h, float(grasp.fold_angle(np.radians(angle))), we,
                     float(grasp.rank_to_gaw(rank))]), None


def _short(v, limit: int = 60) -> str:
    """repr(v) cut to `limit` characters (a label value may be a huge number or a deep list)."""
    try:
        r = repr(v)
    except (RecursionError, ValueError):
        r = f"<{type(v).__name__}>"
    return r if len(r) <= limit else r[:limit - 3] + "..."


def parse_label(obj, path):
    """Parse a decoded label object. Returns grasps (K, 7), labels (K,), instances (K,), object
    count and a list of every problem as DatasetError (empty when the file is valid)."""
    if not isinstance(obj, dict):
        return None, None, None, 0, [DatasetError(path, message=f"a label file must be a JSON object, "
                                                                 f"got {type(obj).__name__}")]
    rows, labels, instances, problems = [], [], [], []
    n = sum(len(v) for v in obj.values() if isinstance(v, list))
    if n > MAX_LABEL_GRASPS:
        return None, None, None, 0, [DatasetError(path, message=f"{n} grasps, more than the limit of "
                                                                 f"{MAX_LABEL_GRASPS} per label file")]
    for key, grasps in obj.items():
        parsed = _parse_key(key)
        if parsed is None:
            problems.append(DatasetError(path, key, message=f"unknown key: expected a category id 0..{N_CATEGORY_IDS - 1} "
                                                            "with an optional trailing 'a'"))
            continue
        if not isinstance(grasps, list):
            problems.append(DatasetError(path, key, message=f"value must be a list of grasps, "
                                                            f"got {type(grasps).__name__}"))
            continue
        for i, row in enumerate(grasps):
            g, err = _parse_grasp(row)
            if err:
                problems.append(DatasetError(path, key, i, err))
            else:
                rows.append(g)
                labels.append(parsed[0])
                instances.append(parsed[1])
    grasps_arr = np.stack(rows) if rows else grasp.empty()
    return (grasps_arr, np.array(labels, dtype=np.int64), np.array(instances, dtype=np.int64),
            len(obj), problems)


def _read_text(path) -> str:
    """The UTF-8 text of a regular file; DatasetError naming the file when it cannot be read."""
    try:
        return fileio.read_text(path)
    except UnicodeDecodeError as e:
        raise DatasetError(path, message=f"cannot read: not UTF-8 text ({e.reason} at byte {e.start})") from None
    except OSError as e:
        raise DatasetError(path, message=f"cannot read: {e.strerror or e}") from None


def read_json(path, max_bytes: int | None = None):
    """The decoded JSON of a regular file; DatasetError naming the file for anything else
    (unreadable, not a regular file, larger than `max_bytes` (checked before reading), not UTF-8,
    not JSON, a key twice in one object (`fileio.loads_strict`), numbers beyond Python's digit
    limit, nesting beyond the recursion limit)."""
    if max_bytes is not None:
        import os

        try:
            size = os.stat(path).st_size
        except OSError as e:
            raise DatasetError(path, message=f"cannot read: {e.strerror or e}") from None
        if size > max_bytes:
            raise DatasetError(path, message=f"{size / 2**20:.1f} MiB, larger than the limit of "
                                             f"{max_bytes / 2**20:g} MiB for this file")
    text = _read_text(path)
    try:
        return fileio.loads_strict(text, path)
    except fileio.DuplicateKeyError as e:
        raise DatasetError(path, message=e.detail) from None
    except json.JSONDecodeError as e:
        raise DatasetError(path, message=f"not valid JSON: {e}") from None
    except RecursionError:
        raise DatasetError(path, message="not valid JSON here: nested too deeply") from None
    except ValueError as e:  # e.g. an integer with more digits than Python converts
        why = (f"a number has more than {sys.get_int_max_str_digits()} digits" if "digits" in str(e)
               else str(e).splitlines()[0])
        raise DatasetError(path, message=f"not valid JSON here: {why}") from None


def read_label_json(path):
    """The decoded JSON of a label file, bounded by MAX_LABEL_BYTES before it is read."""
    return read_json(path, max_bytes=MAX_LABEL_BYTES)


def load_adapgrasp_label(path, return_instances: bool = False):
    """Read an official label file -> (grasps (K, 7) float64, labels (K,) int64 category ids).

    Grasps come in file order: key by key, each key's list in order. With
    `return_instances=True` also returns instances (K,) int64: 0 for a key "3", 1 for "3a".
    Raises DatasetError at the first problem.
    """
    grasps_arr, labels, instances, _, problems = parse_label(read_label_json(path), path)
    if problems:
        raise problems[0]
    return (grasps_arr, labels, instances) if return_instances else (grasps_arr, labels)


def save_adapgrasp_label(path, grasps, labels, instances=None) -> None:
    """Write grasps (K, 7) with category ids (K,) as an official label file, atomically.

    `instances` (K,) says which instance of its category a grasp belongs to: 0 -> key "3",
    1 -> key "3a". The official format has only the one letter "a", so a third instance
    (instance >= 2) is refused. Keys appear in the order of their first grasp; GAW must be
    one of the four levels (it is written as the rank); the angle is written in degrees.
    """
    g = grasp.as_grasps(grasps) if len(grasps) else grasp.empty()
    labels = np.asarray(labels).reshape(-1)
    instances = np.zeros(len(g), dtype=np.int64) if instances is None else np.asarray(instances).reshape(-1)
    if len(labels) != len(g) or len(instances) != len(g):
        raise ValueError(f"{path}: {len(g)} grasps but {len(labels)} labels and {len(instances)} instances")
    out = {}
    for i in range(len(g)):
        lab, inst = int(labels[i]), int(instances[i])
        if not 0 <= lab < N_CATEGORY_IDS:
            raise ValueError(f"{path}: grasp {i}: category id {lab} outside 0..{N_CATEGORY_IDS - 1}")
        if inst not in (0, 1):
            raise ValueError(f"{path}: grasp {i}: instance {inst} of category {lab}: the official format "
                             "has keys '<id>' and '<id>a' only, so at most 2 instances per category and image")
        x, y, w, h, theta, fgw, gaw = (float(v) for v in g[i])
        rank = int(grasp.gaw_to_rank(gaw))
        if not np.isfinite(gaw) or abs(float(grasp.rank_to_gaw(rank)) - gaw) > 1e-9:
            raise ValueError(f"{path}: grasp {i}: GAW {gaw} is not one of the levels {grasp.GAW_LEVELS.tolist()}")
        row, err = _parse_grasp([x, y, w, fgw, h, math.degrees(theta), rank])
        if err:
            raise ValueError(f"{path}: grasp {i}: {err}")
        out.setdefault(f"{lab}{'a' if inst else ''}", []).append([x, y, w, fgw, h, math.degrees(theta), rank])
    fileio.write_text(path, json.dumps(out) + "\n")


def _numbers(path, lineno: int, line: str, sep, n: int) -> list[float]:
    parts = line.split(sep) if sep else line.split()
    if len(parts) != n:
        raise DatasetError(path, f"line {lineno}", message=f"expected {n} values, got {len(parts)}: {line!r}")
    try:
        return [float(p) for p in parts]
    except ValueError:
        raise DatasetError(path, f"line {lineno}", message=f"not a number in {line!r}") from None


def _read_lines(path) -> list[tuple[int, str]]:
    """Non-empty lines with their 1-based numbers."""
    text = _read_text(path)
    return [(i + 1, ln.strip()) for i, ln in enumerate(text.splitlines()) if ln.strip()]


def load_cornell_grasps(path) -> np.ndarray:
    """Read a Cornell `pcdNNNNcpos.txt` -> grasps (K, 7).

    Four lines `x y` per rectangle; p0 -> p1 is the opening direction (w = |p1 - p0|,
    h = |p2 - p1|, centre the mean of the corners). Rectangles with a NaN are skipped.
    FGW = w, GAW = nan (Cornell has neither).
    """
    lines = _read_lines(path)
    if len(lines) % 4:
        raise DatasetError(path, f"line {lines[-1][0]}", message=f"{len(lines)} point lines is not a multiple "
                                                                 "of 4 (four corners per rectangle)")
    rows = []
    for k in range(0, len(lines), 4):
        pts = np.array([_numbers(path, n, ln, None, 2) for n, ln in lines[k:k + 4]])
        if np.isnan(pts).any():
            continue
        if not np.isfinite(pts).all():
            raise DatasetError(path, f"line {lines[k][0]}", message="corner is not finite")
        x, y, w, h, t = grasp.from_corners(pts[None])[0]
        if w <= 0 or h <= 0:
            raise DatasetError(path, f"line {lines[k][0]}", message=f"degenerate rectangle (w = {w:g}, h = {h:g})")
        rows.append([x, y, w, h, t, w, np.nan])
    return np.array(rows, dtype=np.float64) if rows else grasp.empty()


def load_jacquard_grasps(path) -> np.ndarray:
    """Read a Jacquard `*_grasps.txt` -> grasps (K, 7).

    Lines `x;y;theta;w;h` in pixels of the 1024 x 1024 image, theta in degrees with the
    opposite sign to ours (theta_ours = -theta), w the opening, h the jaw size.
    FGW = w, GAW = nan (Jacquard has neither).
    """
    rows = []
    for n, ln in _read_lines(path):
        x, y, t, w, h = _numbers(path, n, ln, ";", 5)
        if not all(math.isfinite(v) for v in (x, y, t, w, h)):
            raise DatasetError(path, f"line {n}", message=f"not finite: {ln!r}")
        if w <= 0 or h <= 0:
            raise DatasetError(path, f"line {n}", message=f"w and h must be > 0, got w = {w:g}, h = {h:g}")
        rows.append([x, y, w, h, float(grasp.fold_angle(np.radians(-t))), w, np.nan])
    return np.array(rows, dtype=np.float64) if rows else grasp.empty()


def visible_files(folder: Path, suffix: str) -> dict[str, Path]:
    """stem -> path of the non-hidden files with `suffix` in `folder`."""
    return {p.stem: p for p in sorted(folder.iterdir()) if p.suffix == suffix and not p.name.startswith(".")}
