"""Dataset formats (AdapGraspDataset, Cornell, Jacquard) and the torch Dataset over an AdapGrasp folder.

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
import torch
import torch.utils.data

from adapgrasp_lite.util import errors, fileio
from adapgrasp_lite.core import grasp

SPLITS = ("train", "val", "test", "unseen")
N_CATEGORY_IDS = 23  # ids 0..22 as in the official configuration
LABEL_FIELDS = ("x", "y", "width_i", "width_e", "height", "angle", "rank")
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


# ---- AdapGraspDataset labels -------------------------------------------------------------------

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


def _parse_label(obj, path):
    """Parse a decoded label object. Returns grasps (K, 7), labels (K,), instances (K,), object
    count and a list of every problem as DatasetError (empty when the file is valid)."""
    if not isinstance(obj, dict):
        return None, None, None, 0, [DatasetError(path, message=f"a label file must be a JSON object, "
                                                                 f"got {type(obj).__name__}")]
    rows, labels, instances, problems = [], [], [], []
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


def _read_json(path):
    """The decoded JSON of a regular file; DatasetError naming the file for anything else
    (unreadable, not a regular file, not UTF-8, not JSON, numbers beyond Python's digit limit,
    nesting beyond the recursion limit)."""
    text = _read_text(path)
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise DatasetError(path, message=f"not valid JSON: {e}") from None
    except RecursionError:
        raise DatasetError(path, message="not valid JSON here: nested too deeply") from None
    except ValueError as e:  # e.g. an integer with more digits than Python converts
        why = (f"a number has more than {sys.get_int_max_str_digits()} digits" if "digits" in str(e)
               else str(e).splitlines()[0])
        raise DatasetError(path, message=f"not valid JSON here: {why}") from None


def load_adapgrasp_label(path, return_instances: bool = False):
    """Read an official label file -> (grasps (K, 7) float64, labels (K,) int64 category ids).

    Grasps come in file order: key by key, each key's list in order. With
    `return_instances=True` also returns instances (K,) int64: 0 for a key "3", 1 for "3a".
    Raises DatasetError at the first problem.
    """
    grasps_arr, labels, instances, _, problems = _parse_label(_read_json(path), path)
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


# ---- Cornell and Jacquard ----------------------------------------------------------------------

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


# ---- dataset.json: completeness and the file manifest ------------------------------------------
# A generated dataset's `dataset.json` holds its settings, `complete` (false while a generation
# runs or after one was cut short) and `files`: {relative path: [size in bytes, hex SHA-256]} of
# every file the generator wrote. A folder without dataset.json (the official dataset) has
# nothing to verify here.

META = "dataset.json"


def read_meta(root):
    """The object in ROOT/dataset.json, or None when there is none; DatasetError naming the file
    when it is not a JSON object."""
    f = Path(root) / META
    if not f.exists() and not f.is_symlink():
        return None
    obj = _read_json(f)
    if not isinstance(obj, dict):
        raise DatasetError(f, message=f"must hold a JSON object, got {type(obj).__name__}")
    return obj


def generate_command(root, meta: dict) -> str:
    """The `adapgrasp data generate` line that completes or repairs the dataset of `meta`."""
    st = meta.get("settings") if isinstance(meta.get("settings"), dict) else {}
    cmd = f"adapgrasp data generate --out {root}"
    if "images" in st:
        cmd += f" --images {st['images']}"
    if "seed" in st:
        cmd += f" --seed {st['seed']}"
    return cmd


def file_record(path) -> list:
    """[size, hex SHA-256] of a regular file: its entry in the manifest."""
    data = fileio.read_bytes(path)
    import hashlib

    return [len(data), hashlib.sha256(data).hexdigest()]


def damaged_files(root, meta: dict, hashes: bool = True) -> list[tuple[str, str]]:
    """(relative path, what is wrong) for each file of the manifest that is missing, not a regular
    file, of another size or (with `hashes`) of other bytes than recorded."""
    root = Path(root)
    files = meta.get("files")
    if not isinstance(files, dict):
        return []
    out = []
    for rel, rec in sorted(files.items()):
        p = root / rel
        if not (isinstance(rec, list) and len(rec) == 2):
            out.append((rel, "bad manifest entry"))
            continue
        try:
            st = p.stat()
        except OSError:
            out.append((rel, "missing"))
            continue
        if not fileio.is_regular(p):
            out.append((rel, "not a regular file"))
        elif st.st_size != rec[0]:
            out.append((rel, f"{st.st_size} bytes, {rec[0]} recorded"))
        elif hashes:
            try:
                ok = file_record(p)[1] == rec[1]
            except OSError as e:
                out.append((rel, f"unreadable: {e.strerror or e}"))
                continue
            if not ok:
                out.append((rel, "content differs from its recorded SHA-256"))
    return out


def meta_problems(root, hashes: bool = True) -> list[str]:
    """What `dataset.json` says is wrong with the folder, one line each (empty when nothing):
    an unreadable dataset.json, an incomplete generation, damaged or missing files."""
    root = Path(root)
    try:
        meta = read_meta(root)
    except DatasetError as e:
        return [str(e)]
    if meta is None:
        return []
    f = root / META
    if not meta.get("complete"):
        return [f"{f}: incomplete dataset (its generation was interrupted or is running); "
                f"complete it with `{generate_command(root, meta)}`"]
    bad = damaged_files(root, meta, hashes=hashes)
    lines = [f"{root / rel}: {why} (manifest {META})" for rel, why in bad]
    if bad:
        lines.append(f"{f}: {len(bad)} file(s) missing or damaged; repair them with `{generate_command(root, meta)}`")
    return lines


def require_complete(root, hashes: bool = False) -> None:
    """Raise DatasetError (naming the file and the completing command) unless the dataset at
    `root` is complete: `train` and `evaluate` call it before any work. Without `hashes` only
    the sizes of the manifest are compared (a stat per file)."""
    problems = meta_problems(root, hashes=hashes)
    if problems:
        raise DatasetError(Path(root) / META, message=problems[-1].split(": ", 1)[1] if len(problems) == 1
                           else f"{len(problems) - 1} file(s) missing or damaged, e.g. {problems[0]}; repair "
                                f"them with `{generate_command(root, read_meta(root) or {})}`")


# ---- folder scan and `adapgrasp data check` -----------------------------------------------------

def _visible(folder: Path, suffix: str) -> dict[str, Path]:
    """stem -> path of the non-hidden files with `suffix` in `folder`."""
    return {p.stem: p for p in sorted(folder.iterdir()) if p.suffix == suffix and not p.name.startswith(".")}


def _image_size(path: Path):
    """((H, W), None) of an image, or (None, what is wrong) if it cannot be read or decoded."""
    import cv2

    try:
        im = fileio.imread(path, cv2.IMREAD_UNCHANGED)
    except OSError as e:
        return None, f"unreadable image: {e.strerror or e}"
    return (None, "unreadable image") if im is None else (im.shape[:2], None)


def scan_dataset(root) -> list[str]:
    """Check an AdapGraspDataset-layout folder; returns every problem, one line each.

    For every split present (`<split>_img/` and/or `<split>_label/` for train, val, test,
    unseen): each image readable and of the same size as the others, each label valid and
    paired with an image (and each image with a label), each grasp centre inside its image,
    no other files in those folders. A line reads `path: key[index]: what is wrong` (or
    `path: what is wrong` for a whole file). An empty list means the folder is valid.
    """
    return _scan(root)[0]


def _scan(root) -> tuple[list[str], dict]:
    """`scan_dataset` plus counts {images, objects, grasps} over the valid image/label pairs."""
    root = Path(root)
    problems: list[str] = []
    counts = {"images": 0, "objects": 0, "grasps": 0}
    if not root.is_dir():
        return [f"{root}: no such directory"], counts
    sizes: dict[Path, tuple] = {}
    labelled = []  # (label path, grasps, objects, image path)
    found = False
    for split in SPLITS:
        img_dir, lab_dir = root / f"{split}_img", root / f"{split}_label"
        if not img_dir.is_dir() and not lab_dir.is_dir():
            continue
        found = True
        if not lab_dir.is_dir():
            problems.append(f"{lab_dir}: missing (its images in {img_dir.name}/ have no labels)")
            continue
        if not img_dir.is_dir():
            problems.append(f"{img_dir}: missing (the labels in {lab_dir.name}/ have no images)")
            continue
        images, labels = _visible(img_dir, ".png"), _visible(lab_dir, ".json")
        for folder, keep in ((img_dir, ".png"), (lab_dir, ".json")):
            for p in sorted(folder.iterdir()):
                if p.suffix != keep and not p.name.startswith("."):
                    problems.append(f"{p}: unexpected file (expected only NNNN{keep} here)")
        for stem, ip in images.items():
            if stem not in labels:
                problems.append(f"{ip}: no label {lab_dir.name}/{stem}.json")
            size, err = _image_size(ip)
            if size is None:
                problems.append(f"{ip}: {err}")
            else:
                sizes[ip] = size
        for stem, lp in labels.items():
            try:
                obj = _read_json(lp)
            except DatasetError as e:
                problems.append(str(e))
                continue
            g, _, _, n_obj, errs = _parse_label(obj, lp)
            problems.extend(str(e) for e in errs)
            if stem not in images:
                problems.append(f"{lp}: missing image {img_dir.name}/{stem}.png")
            elif not errs:
                labelled.append((lp, obj, g, n_obj, images[stem]))
    if not found:
        problems.append(f"{root}: no {'/'.join(SPLITS)} folders (<split>_img/ and <split>_label/)")
    problems.extend(meta_problems(root, hashes=True))
    # The common image size is the most frequent one; others are reported.
    if sizes:
        values = list(sizes.values())
        common = max(set(values), key=values.count)
        for ip, s in sizes.items():
            if s != common:
                problems.append(f"{ip}: image is {s[1]}x{s[0]}, the others are {common[1]}x{common[0]}")
    for lp, obj, g, n_obj, ip in labelled:
        if ip not in sizes:
            continue
        h, w = sizes[ip]
        keys = [(k, i) for k, v in obj.items() for i in range(len(v))]  # same order as the rows of g
        outside = (g[:, grasp.X] < 0) | (g[:, grasp.X] > w) | (g[:, grasp.Y] < 0) | (g[:, grasp.Y] > h)
        for r in np.flatnonzero(outside):
            k, i = keys[r]
            problems.append(f"{lp}: {k}[{i}]: centre ({g[r, 0]:g}, {g[r, 1]:g}) outside the {w}x{h} image")
        counts["images"] += 1
        counts["objects"] += n_obj
        counts["grasps"] += len(g)
    return problems, counts


def check_main(args) -> int:
    """`adapgrasp data check PATH`: print every problem (exit 1) or a summary line (exit 0)."""
    root = Path(args.path)
    if not root.is_dir():
        what = "not a directory" if root.exists() else "no such directory"
        return errors.fail("data check", f"{what} ({root})", 2)
    try:
        problems, counts = _scan(root)
    except OSError as e:
        return errors.fail("data check", e)
    for p in problems:
        print(p)
    if problems:
        return errors.fail("data check", f"{len(problems)} problem(s) ({root})")
    print(f"{counts['images']} images, {counts['objects']} objects, {counts['grasps']} grasps")
    return 0


# ---- torch Dataset ----------------------------------------------------------------------------

def _read_bgr(path) -> np.ndarray:
    """The image at `path` as a BGR uint8 array; DatasetError naming it when it cannot be read."""
    import cv2

    try:
        im = fileio.imread(path, cv2.IMREAD_COLOR)
    except OSError as e:
        raise DatasetError(path, message=f"cannot read: {e.strerror or e}") from None
    if im is None:
        raise DatasetError(path, message="unreadable image")
    return im


class AdapGraspDataset(torch.utils.data.Dataset):
    """Images and grasps of one split of an AdapGraspDataset-layout folder.

    Item i: (image float32 tensor (3, H, W) in [0, 1], resized with cv2.INTER_AREA to
    `input_size` = (H, W); target dict with `grasps` float32 (K, 7) in ORIGINAL pixels,
    `labels` int64 (K,), `orig_size` int64 tensor (H0, W0), `image_id` str (the file stem)).

    With hflip=True an item is mirrored with probability 0.5, drawn from a generator seeded by
    (seed, epoch, index): the same epoch gives the same flips in any process. Call
    `set_epoch(e)` before each epoch (with persistent DataLoader workers, set it before the
    workers start). Items are the label files in sorted order; labels are read and checked
    when the dataset is built (an image without a label, e.g. one whose generation was cut
    short, is not an item; `scan_dataset` reports it).
    """

    def __init__(self, root, split: str, input_size=(480, 640), hflip: bool = False, seed: int = 0):
        root = Path(root)
        self.root, self.split = root, split
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.hflip, self.seed, self.epoch = bool(hflip), int(seed), 0
        img_dir, lab_dir = root / f"{split}_img", root / f"{split}_label"
        for d in (img_dir, lab_dir):
            if not d.is_dir():
                raise DatasetError(d, message=f"missing: split {split!r} needs {img_dir.name}/ and {lab_dir.name}/")
        labels = _visible(lab_dir, ".json")
        images = _visible(img_dir, ".png")
        self.items = []
        for stem, lp in labels.items():
            if stem not in images:
                raise DatasetError(lp, message=f"missing image {img_dir.name}/{stem}.png")
            if not fileio.is_regular(images[stem]):
                raise DatasetError(images[stem], message="not a regular file")
            g, lab = load_adapgrasp_label(lp)
            self.items.append((stem, images[stem], g, lab))

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def verify_images(self) -> None:
        """DatasetError naming the first image that is not a regular file or cannot be decoded:
        `train` and `evaluate` call it before their work, so a bad image fails in seconds."""
        for _, ip, _, _ in self.items:
            _read_bgr(ip)

    def __len__(self) -> int:
        return len(self.items)

    def flipped(self, index: int) -> bool:
        """Whether item `index` is mirrored in the current epoch."""
        if not self.hflip:
            return False
        return bool(np.random.default_rng([self.seed, self.epoch, index]).random() < 0.5)

    def __getitem__(self, index: int):
        import cv2

        stem, ip, g, lab = self.items[index]
        rgb = cv2.cvtColor(_read_bgr(ip), cv2.COLOR_BGR2RGB)
        h0, w0 = rgb.shape[:2]
        if self.flipped(index):
            rgb = np.ascontiguousarray(rgb[:, ::-1])
            g = grasp.hflip(g, w0) if len(g) else g
        h, w = self.input_size
        if (h, w) != (h0, w0):
            rgb = cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA)
        image = torch.from_numpy(rgb).permute(2, 0, 1).float().div_(255.0)
        target = {
            "grasps": torch.as_tensor(g, dtype=torch.float32).reshape(-1, 7),
            "labels": torch.as_tensor(lab, dtype=torch.int64).reshape(-1),
            "orig_size": torch.tensor([h0, w0], dtype=torch.int64),
            "image_id": stem,
        }
        return image, target


def collate(batch):
    """[(image (3, H, W), target)] -> (images (B, 3, H, W), [targets])."""
    images, targets = zip(*batch)
    return torch.stack(images), list(targets)


def dataset_settings(data_dir) -> dict:
    """The generator settings stored in a dataset's `dataset.json` ({} if absent), less its file
    manifest (`files`, sizes and hashes): what a run's settings record of its dataset.

    ValueError naming the file when dataset.json is not a readable JSON object."""
    try:
        meta = read_meta(data_dir)
    except DatasetError as e:
        raise ValueError(str(e)) from None
    return {k: v for k, v in (meta or {}).items() if k != "files"}


def verify_splits(data, splits) -> None:
    """Check the labels and decode every image of each split present (train always) before any
    work: DatasetError naming the first bad file."""
    for split in splits:
        if split == "train" or ((Path(data) / f"{split}_img").is_dir() and (Path(data) / f"{split}_label").is_dir()):
            AdapGraspDataset(data, split, input_size=(1, 1)).verify_images()
