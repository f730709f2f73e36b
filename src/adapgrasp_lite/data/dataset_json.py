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
    when it is not a JSON object."""
    f = Path(root) / META
    if not f.exists() and not f.is_symlink():
        return None
    obj = read_json(f)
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


def dataset_settings(data_dir) -> dict:
    """The generator settings stored in a dataset's `dataset.json` ({} if absent), less its file
    manifest (`files`, sizes and hashes): what a run's settings record of its dataset.

    ValueError naming the file when dataset.json is not a readable JSON object."""
    try:
        meta = read_meta(data_dir)
    except DatasetError as e:
        raise ValueError(str(e)) from None
    return {k: v for k, v in (meta or {}).items() if k != "files"}
