"""`dataset.json`: a dataset folder's generator settings, its completeness, and the file manifest.

The generator writes `dataset.json` with `complete: false` first and `true` at the end, and
`files: {path: [size, sha256]}` for every file. `read_meta` reads it (a named DatasetError when it
is not a JSON object), `damaged_files` / `meta_problems` compare the folder with the manifest,
`require_complete` refuses an interrupted dataset with the command that completes it, and
`dataset_settings` is what a run records of its dataset (the settings, without the manifest).
"""
from __future__ import annotations

from pathlib import Path


from adapgrasp_lite.util import fileio
from adapgrasp_lite.data.formats import DatasetError, read_json

META = "dataset.json"


def read_meta(root):
    """The object in ROOT/dataset.json, or None when there is none; DatasetError naming the file
    and the field when it does not follow the schema (`validate_meta`)."""
    f = Path(root) / META
    if not f.exists() and not f.is_symlink():
        return None
    obj = read_json(f)
    validate_meta(obj, f)
    return obj


_HEX64 = set("0123456789abcdef")


def validate_meta(obj, f) -> None:
    """DatasetError naming the field unless `obj` is a manifest: an object with `settings` (an
    object), `complete` (true or false), optional `regenerating` (true or false) and `counts` (an
    object), and, once complete, `files`: {relative path: [size in bytes, hex SHA-256]}.

    A malformed manifest is an error, never a skipped check: `{"complete": "yes", "files": 5}`
    would otherwise switch the integrity check off."""
    def bad(field, what):
        raise DatasetError(f, key=field, message=f"{what}; not a dataset manifest (restore it, or generate "
                                                 f"the dataset again into a new folder)")

    if not isinstance(obj, dict):
        raise DatasetError(f, message=f"must hold a JSON object, got {type(obj).__name__}")
    if not isinstance(obj.get("settings"), dict):
        bad("settings", "missing or not an object")
    if not isinstance(obj.get("complete"), bool):
        bad("complete", f"must be true or false, got {str(obj.get('complete'))[:20]!r}")
    for key in ("regenerating",):
        if key in obj and not isinstance(obj[key], bool):
            bad(key, "must be true or false")
    if "counts" in obj and not isinstance(obj["counts"], dict):
        bad("counts", "must be an object")
    files = obj.get("files")
    if obj["complete"] and not isinstance(files, dict):
        bad("files", "a complete dataset needs its file manifest (an object)")
    for rel, rec in (files or {}).items() if isinstance(files, dict) else ():
        parts = Path(rel).parts
        if Path(rel).is_absolute() or ".." in parts or len(parts) != 2:
            bad(f"files[{rel[:60]!r}]", "must be a path <folder>/<file> inside the dataset")
        if not (isinstance(rec, list) and len(rec) == 2 and isinstance(rec[0], int) and not isinstance(rec[0], bool)
                and rec[0] >= 0 and isinstance(rec[1], str) and len(rec[1]) == 64 and set(rec[1]) <= _HEX64):
            bad(f"files[{rel[:60]!r}]", "must be [size in bytes, hex SHA-256]")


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


def _selected(rel: str, folders) -> bool:
    """Whether the manifest path `rel` lies in one of `folders` (all when None)."""
    return folders is None or Path(rel).parts[0] in folders


def damaged_files(root, meta: dict, hashes: bool = True, folders=None) -> list[tuple[str, str]]:
    """(relative path, what is wrong) for each file of the manifest (in `folders`, e.g.
    {"train_img", "train_label"}; all when None) that is missing, not a regular file, of another
    size or (with `hashes`) of other bytes than recorded."""
    root = Path(root)
    files = meta.get("files") or {}
    out = []
    for rel, rec in sorted(files.items()):
        if not _selected(rel, folders):
            continue
        p = root / rel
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


def unlisted_files(root, meta: dict, folders) -> list[str]:
    """Relative paths of the visible files in `folders` (names under `root`) that the manifest
    does not list: files the generator did not write (train would read them unverified)."""
    root, files = Path(root), meta.get("files") or {}
    out = []
    for name in sorted(folders):
        d = root / name
        if d.is_dir():
            out += [f"{name}/{p.name}" for p in sorted(d.iterdir())
                    if not p.name.startswith(".") and f"{name}/{p.name}" not in files]
    return out


def split_folders(root, splits=None) -> set:
    """Names of the `<split>_<kind>` folders of `root` (of `splits`; all splits when None)."""
    from adapgrasp_lite.data.formats import SPLITS

    splits = SPLITS if splits is None else tuple(splits)
    root = Path(root)
    if not root.is_dir():
        return set()
    return {p.name for p in root.iterdir() if p.is_dir() and "_" in p.name and p.name.split("_", 1)[0] in splits}


def meta_problems(root, hashes: bool = True, folders=None) -> list[str]:
    """What `dataset.json` says is wrong with the folder, one line each (empty when nothing):
    an unreadable or malformed dataset.json, an incomplete generation, damaged or missing files,
    files it does not list. `folders` (names like "train_img") restricts the file checks; all
    split folders when None."""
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
    bad = damaged_files(root, meta, hashes=hashes, folders=folders)
    lines = [f"{root / rel}: {why} (manifest {META})" for rel, why in bad]
    if bad:
        lines.append(f"{f}: {len(bad)} file(s) missing or damaged; repair them with `{generate_command(root, meta)}`")
    extra = unlisted_files(root, meta, split_folders(root) if folders is None else folders)
    lines += [f"{root / rel}: not in the manifest {META} (the generator did not write it); remove it"
              for rel in extra]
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


def dataset_settings(data_dir) -> dict:
    """The generator settings stored in a dataset's `dataset.json` ({} if absent), less its file
    manifest (`files`, sizes and hashes): what a run's settings record of its dataset.

    ValueError naming the file when dataset.json is not a readable JSON object."""
    try:
        meta = read_meta(data_dir)
    except DatasetError as e:
        raise ValueError(str(e)) from None
    return {k: v for k, v in (meta or {}).items() if k != "files"}
