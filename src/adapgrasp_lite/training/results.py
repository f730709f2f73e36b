"""Writing a results file: portable paths, the checkpoints' SHA-256, atomic JSON + Markdown.

Every `results/<profile>/<name>.json` carries a `provenance(...)` block and goes through `write`,
whichever experiment made it:

- every string that is an absolute path inside the project is written relative to the project
  root (`runs/book/adapgrasp/checkpoint.pt`), so no folder of the machine that built it shows;
- `provenance["checkpoints"]` maps each checkpoint file the payload names (a string ending in
  `.pt` that is a file) to its SHA-256, so a number can be cited against the exact weights;
- `provenance["fingerprint"]` is the physics fingerprint of the machine that made the file
  (`sim.fingerprint`: hashes of a canonical PyBullet run, frame and numpy probe), so that a rerun
  elsewhere knows whether to expect the same bits (`tests/test_results.py`);
- `provenance["inputs"]` is everything that decides the file, with its digest (`training.reuse`:
  the library's source, the checkpoints' SHA-256, profile, command, numeric stack, fingerprint), so
  that a chapter reuses a file exactly when a rerun here would write the same bits;
- the JSON and its Markdown rendering are written atomically (`fileio`).
"""
from __future__ import annotations

import datetime as _dt
import os
import time
from pathlib import Path

from adapgrasp_lite.util import fileio, project
from adapgrasp_lite.data import dataset_json

CHECKPOINT_SUFFIX = ".pt"


def provenance(command: str, profile: str, seeds, data_dir=None, started: float | None = None,
               source: str | None = None) -> dict:
    """The block every results/*.json carries: how to regenerate each figure in it. `source`: the
    library's source digest when the run started (`reuse.source_digest()`); `write` records it in
    the inputs (default: the digest when the file is written)."""
    extra = {} if source is None else {"source_digest": source}
    return {**extra,
        "command": command,
        "profile": profile,
        "seeds": list(seeds) if not isinstance(seeds, int) else [seeds],
        "git_commit": project.git_commit(),
        "dataset": dataset_json.dataset_settings(data_dir) if data_dir is not None else {},
        "wall_time_s": None if started is None else round(time.time() - started, 1),
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }


def portable(obj):
    """A copy of a JSON-like `obj` whose absolute project paths are relative to the project root."""
    if isinstance(obj, dict):
        return {k: portable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [portable(v) for v in obj]
    if isinstance(obj, Path) or (isinstance(obj, str) and os.path.isabs(obj)):
        return project.project_relative(obj)
    return obj


def _on_disk(name: str) -> Path:
    """A path as a results file writes it (absolute, or relative to the project) as a file on disk."""
    return Path(name) if os.path.isabs(name) else project.home() / name


def checkpoint_files(obj) -> list[str]:
    """Every string in `obj` that names an existing checkpoint file (suffix .pt), sorted, unique."""
    found: set[str] = set()

    def walk(o):
        if isinstance(o, dict):
            for v in o.values():
                walk(v)
        elif isinstance(o, (list, tuple)):
            for v in o:
                walk(v)
        elif isinstance(o, str) and o.endswith(CHECKPOINT_SUFFIX) and _on_disk(o).is_file():
            found.add(o)

    walk(obj)
    return sorted(found)


def checkpoint_digests(obj) -> dict[str, str]:
    """{checkpoint path as written: SHA-256 of the file} for every checkpoint `obj` names."""
    return {name: fileio.sha256_file(_on_disk(name)) for name in checkpoint_files(obj)}


def markdown_table(header, rows) -> str:
    """A GitHub-style Markdown table: `header` (list of str) over `rows` (lists of values).

    Floats print with one decimal; everything else with `str`. A `|` inside a cell is escaped.
    """
    def cell(v):
        return (f"{v:.1f}" if isinstance(v, float) else str(v)).replace("|", "\\|")

    lines = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def write(json_path, payload: dict, markdown: str) -> Path:
    """Write `payload` (portable paths, checkpoint digests in its provenance) and `markdown` beside it.

    Args:
        json_path: the `.json` file to write; the Markdown goes to the same name with `.md`.
        payload: a JSON-serialisable dict; its "provenance" block (if any) gains "checkpoints",
            "fingerprint" (this machine's `sim.fingerprint.fingerprint()`) and "inputs"
            (`reuse.record`; a "source_digest" from `provenance(source=...)` moves into it).
        markdown: the human-readable rendering.
    Returns:
        `json_path` as a Path.
    """
    json_path = Path(json_path)
    data = portable(payload)
    if isinstance(data.get("provenance"), dict):
        from adapgrasp_lite.sim import fingerprint

        from adapgrasp_lite.training import reuse

        prov = data["provenance"]
        prov["checkpoints"] = checkpoint_digests(data)
        prov["fingerprint"] = fingerprint.fingerprint()
        prov["inputs"] = reuse.record(prov.get("profile"), prov.get("command"), prov["checkpoints"],
                                      source=prov.pop("source_digest", None))
    fileio.write_json(json_path, data)
    fileio.write_text(json_path.with_suffix(".md"), markdown)
    return json_path
