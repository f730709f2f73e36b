"""Where a command may write: outputs that never destroy inputs, checked before any work.

    guard = outputs.Guard("predict", inputs={"CHECKPOINT": ck, "IMAGE": image}, force=args.force)
    out = guard.file("--out", args.out, marker=outputs.marker("predict"))   # None for `--out -`

Each output is resolved (symlinks followed, `os.path.realpath`) and refused, with one line
naming it and what it would destroy, when it

1. is one of the command's inputs (the same path, or the same file through a hard link);
2. lies inside a dataset folder (a folder with `dataset.json` or `<split>_img/` / `<split>_label/`
   folders): only `data generate` writes datasets;
3. lies inside one of the project's source folders (`notebooks/`, `src/`, `book/` of the
   project root, `project.source_folders`): no command writes there;
4. is an existing file that this command did not write, unless `--force`: our files carry a
   structured marker, parsed by `util.markers` (`written_by` in a JSON object, the notebook's
   metadata, a PNG text chunk, a JPEG comment, a PDF/SVG creator), and a file is ours only when
   the marker is exactly this output's and its format is the one being written: a checkpoint,
   an image, a notes file that mentions the tool, or our drawing where JSON is to go is never
   replaced silently. With `--force` each such file is named on stderr, one line each.

`-` as a file output means standard output. `file` also runs `fileio.check_output_file` (the
name fits with its temporary twin, the folder accepts files), `folder` runs
`fileio.check_output_dir`.
"""
from __future__ import annotations

import os
from pathlib import Path

import sys

from adapgrasp_lite.util import fileio, markers, project
from adapgrasp_lite.util.fileio import OutputError

STDOUT = "-"
SPLITS = ("train", "val", "test", "unseen")   # the split folders that mark a dataset (data.formats.SPLITS)


def marker(command: str) -> str:
    """The text our outputs of `command` carry, e.g. 'adapgrasp-lite predict --draw'."""
    return f"adapgrasp-lite {command}"


def is_dataset_folder(folder) -> bool:
    """Whether `folder` holds a dataset: `dataset.json` or any `<split>_img/`, `<split>_label/`."""
    f = Path(folder)
    if (f / "dataset.json").exists():
        return True
    return any((f / f"{s}_{k}").is_dir() for s in SPLITS for k in ("img", "label"))


def dataset_around(path) -> Path | None:
    """The dataset folder that `path` (resolved) lies in or is, or None."""
    p = Path(os.path.realpath(path))
    for folder in (p, *p.parents):
        try:
            if folder.is_dir() and is_dataset_folder(folder):
                return folder
        except OSError:   # a name too long for the system: fileio's checks report it
            continue
    return None


def made_by(path, mark: str, kind: str | None = None) -> bool:
    """Whether the regular file `path` is one of our outputs with exactly the marker `mark`
    (parsed, `markers.read`) and, when `kind` is given, of that format ("json", "png", ...)."""
    found, marks = markers.read(path)
    return mark in marks and (kind is None or found == kind)


def source_folder_around(path) -> Path | None:
    """The project source folder (`project.source_folders`) that `path` (resolved) lies in or is."""
    p = Path(os.path.realpath(path))
    for folder in project.source_folders():
        if p == folder or folder in p.parents:
            return folder
    return None


def _same(a: Path, b: Path) -> bool:
    """Whether two paths name the same file or folder (after symlinks, or as hard links)."""
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


class Guard:
    """The output checks of one command run (see the module docstring).

    `inputs`: {name shown in messages: path} of what the command reads (files or folders);
    `writes_datasets`: True only for `data generate`; `force`: replace existing files that are
    not ours (the command's `--force`)."""

    def __init__(self, command: str, inputs: dict | None = None, force: bool = False,
                 writes_datasets: bool = False):
        self.command, self.force, self.writes_datasets = command, bool(force), bool(writes_datasets)
        self.inputs = {k: Path(v) for k, v in (inputs or {}).items() if v is not None}
        self.outputs: list[Path] = []
        self.stream = sys.stderr

    def existing(self, flag: str, p: Path, ours: bool, what: str = "") -> None:
        """The rule for an existing file `p` the command would replace or delete: ours, go on;
        else OutputError unless `force`, which names it on stderr (one line). `what`: how the
        file is not ours, for the message (default: not written by this command)."""
        if not (p.exists() or p.is_symlink()) or ours:
            return
        what = what or f"was not written by `adapgrasp {self.command}`"
        if not self.force:
            raise OutputError(f"{flag} {p} exists and {what} (it may be a checkpoint, an image or someone's "
                              f"file); choose another name or pass --force to replace it")
        print(f"adapgrasp {self.command} --force: replacing {p} ({what})", file=self.stream, flush=True)

    def _common(self, flag: str, p: Path) -> None:
        for name, src in self.inputs.items():
            if _same(p, src):
                raise OutputError(f"{flag} {p} is the input {name} ({src}); it would be overwritten: "
                                  f"choose another {flag}")
            if fileio.is_regular(src) and Path(os.path.realpath(src)) in Path(os.path.realpath(p)).parents:
                raise OutputError(f"{flag} {p} lies under the input file {name} ({src})")
        for other in self.outputs:
            if _same(p, other):
                raise OutputError(f"{flag} {p} is also another output of this command ({other})")
        if not self.writes_datasets:
            ds = dataset_around(p)
            if ds is not None:
                raise OutputError(f"{flag} {p} lies inside the dataset folder {ds}; only `data generate` writes "
                                  f"there: choose a folder outside it")
        src = source_folder_around(p)
        if src is not None:
            raise OutputError(f"{flag} {p} lies inside the project's source folder {src.name}/ ({src}); "
                              f"no command writes there: choose a folder outside it (e.g. build/)")

    def file(self, flag: str, path, mark: str | None = None, kind: str | None = None) -> Path | None:
        """Check a file output; returns its Path, or None for `-` (standard output).

        `mark`: the marker of our files of this kind; `kind`: the format written ("json", "png",
        ...; default by the name's suffix, `markers.kind_of_name`). An existing file that is not
        exactly that (`made_by`) is refused unless `force` (with `mark=None` every existing file
        is refused unless `force`)."""
        if path is None or str(path) == STDOUT:
            return None
        p = Path(path)
        self._common(flag, p)
        fileio.check_output_file(path)
        kind = kind or markers.kind_of_name(p)
        self.existing(flag, p, bool(mark) and made_by(p, mark, kind))
        self.outputs.append(p)
        return p

    def folder(self, flag: str, path, longest_name: str = "") -> Path:
        """Check (and create) a folder output; `longest_name` is the longest file name the
        command writes into it (its full path length is checked too)."""
        p = Path(path)
        self._common(flag, p)
        fileio.check_output_dir(p, longest_name=longest_name)
        self.outputs.append(p)
        return p
