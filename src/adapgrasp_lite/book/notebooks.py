"""The notebook runner: execute the book's chapters with papermill.

`adapgrasp notebooks --profile book --out build/notebooks [--only 01_grasp_representation ...]`
runs every `notebooks/NN_name.ipynb` in sorted (reading) order with the papermill parameter
`profile`, writes the executed copy to `<out>/NN_name.ipynb` and stops at the first failure.

Conventions:

- The kernel is the Jupyter kernel named `python3`; `scripts/setup` registers it for the
  virtual environment (`python -m ipykernel install --sys-prefix --name python3`).
- Each notebook runs with its working directory set to the folder that holds the source
  notebook (`notebooks/`), as when a reader opens it in Jupyter. Chapters find project files
  through `adapgrasp_lite.training.artifacts.home()`, never through relative paths.
- An executed copy appears under its final name only when the whole notebook ran; a failed run
  removes any earlier copy and leaves `<out>/NN_name.failed.ipynb` (with the error in its
  outputs) for inspection.
- `<out>/timings.json` records the seconds each notebook took in the last run, the commit that
  ran them and the SHA-256 of each source notebook: the stamp `fresh_run` reads, so that CI's test
  stage can tell that the book stage has just executed every chapter of this commit.
- What it writes carries our marker (`MARK`: `written_by` in timings.json, the notebook
  metadata of `util.markers.mark_notebook` in each copy), and `main` checks every output before
  the first chapter runs (`check_outputs`): never a source notebook, never inside the project's
  source folders, never a file it did not write unless `--force`.
- SIGINT and SIGTERM stop a run in one line (exit 130 / 143): papermill runs in a worker thread
  and the main thread kills the kernel, waits for the thread and lets the temporary copy go
  (`book.kernel.stoppable`); what a SIGKILL left (the copy's temporary, the kernel's socket
  folder) the next run removes.
- The executed copy has one parameters cell, holding the values that ran: papermill adds its
  own "injected-parameters" cell after the notebook's; `merge_parameters` folds it into the
  notebook's cell (keeping that cell's tags), so a reader never sees two disagreeing values.
"""
from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from adapgrasp_lite.util import fileio
from adapgrasp_lite.util.project import git_commit
from adapgrasp_lite.core import profiles
from adapgrasp_lite.book.kernel import (KERNEL_DIR_PREFIX, drop_interrupted, kernel_options,  # noqa: F401
                                        remove_stale_kernel_dirs, stoppable)

KERNEL = "python3"
MARK = "adapgrasp-lite notebooks"   # outputs.marker("notebooks")
DEFAULT_TIMEOUT = 3600  # seconds per cell
LOCK_NAME = ".notebooks.lock"   # held in --out while a run writes there (its temporaries are its own)


class NotebookError(RuntimeError):
    """A notebook failed: the message names the notebook, the cell and the error."""


@dataclass
class Outcome:
    name: str
    seconds: float
    output: Path


def notebooks_dir() -> Path:
    """The folder of the source notebooks: `<project root>/notebooks`."""
    from adapgrasp_lite.training import artifacts

    return artifacts.home() / "notebooks"


def discover(folder=None, only=None) -> list[Path]:
    """Source notebooks `NN_name.ipynb` in `folder`, sorted by name.

    `only` is a list of name stems (`01_grasp_representation`) or numeric prefixes (`01`);
    an entry that matches no notebook is an error.
    """
    folder = Path(folder) if folder is not None else notebooks_dir()
    found = sorted(p for p in folder.glob("*.ipynb") if not p.name.startswith("."))
    if only:
        chosen = []
        for key in only:
            hits = [p for p in found if p.stem == key or p.stem.split("_", 1)[0] == key]
            if not hits:
                raise NotebookError(f"--only {key!r}: no notebook {key}.ipynb in {folder}")
            chosen += [p for p in hits if p not in chosen]
        found = sorted(chosen)
    return found


def _describe_failure(path: Path, exc: Exception) -> str:
    """One readable line for a papermill failure: notebook, cell, exception type and message.

    papermill's PapermillExecutionError carries the cell index and the error's name and value;
    other failures (kernel start-up, a cell time-out) only have their own type and message.
    """
    ename = getattr(exc, "ename", type(exc).__name__)
    lines = str(getattr(exc, "evalue", exc)).strip().splitlines()
    message = lines[0] if lines else ""
    index = getattr(exc, "cell_index", None)
    if index is None:
        return f"{path.name} failed: {ename}: {message}"
    source = (getattr(exc, "source", "") or "").strip().splitlines()
    first_line = f" `{source[0][:60]}`" if source else ""
    # papermill counts cells of the executed copy, which has the injected-parameters cell
    return f"{path.name} failed in cell {index} of the executed copy{first_line}: {ename}: {message}"


def merge_parameters(nb: dict) -> dict:
    """Fold papermill's "injected-parameters" cell into the notebook's "parameters" cell.

    Args:
        nb: an executed notebook as a JSON dict (nbformat 4).
    Returns:
        `nb`, changed in place: the "parameters" cell's source is the injected source, the
        injected cell is removed. A notebook without both cells is returned unchanged.
    """
    tags = lambda c: c.get("metadata", {}).get("tags", [])
    cells = nb.get("cells", [])
    params = next((c for c in cells if "parameters" in tags(c)), None)
    injected = next((c for c in cells if "injected-parameters" in tags(c)), None)
    if params is None or injected is None:
        return nb
    params["source"] = injected["source"]
    nb["cells"] = [c for c in cells if c is not injected]
    return nb


def run_notebook(path, out, profile: str = "book", timeout: int | None = DEFAULT_TIMEOUT) -> Path:
    """Execute one notebook with papermill, with parameter `profile`.

    Args:
        path: the source notebook.
        out: the executed copy to write (its folder is created).
        profile: "smoke" | "book" | "paper", passed as the papermill parameter `profile`.
        timeout: seconds allowed per cell (None: no limit).
    Returns:
        `out` as a Path. Raises NotebookError naming the notebook and the failing cell.
    """
    from adapgrasp_lite.util import markers

    profiles.get(profile)
    path, out = Path(path).resolve(), Path(out)
    if not path.exists():
        raise NotebookError(f"{path}: no such notebook")
    if out.resolve() == path or (out.exists() and os.path.samefile(out, path)):
        raise NotebookError(f"{out} is the source notebook {path}; write the executed copy elsewhere")
    out.parent.mkdir(parents=True, exist_ok=True)
    failed = out.with_name(out.stem + ".failed.ipynb")
    if failed.exists():
        failed.unlink()
    with fileio.atomic_path(out) as tmp:
        try:
            stoppable(lambda stopping: _papermill(path, tmp, profile, timeout, stopping))
        except KeyboardInterrupt as stop:   # SIGINT, or the cli's Terminated for SIGTERM: `stoppable` ended it
            drop_interrupted(stop)
            raise stop from None
        except Exception as exc:  # papermill's own errors and kernel start-up failures alike
            if Path(tmp).exists() and Path(tmp).stat().st_size > 0:
                try:
                    nb = markers.mark_notebook(json.loads(Path(tmp).read_text()), MARK)
                    Path(tmp).write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n")
                except ValueError:   # not JSON: kept as papermill left it (then it is not ours)
                    pass
                os.replace(tmp, failed)
            if out.exists():  # an executed copy from an earlier run would now be stale
                out.unlink()
            saved = f" (outputs up to the error: {failed})" if failed.exists() else ""
            raise NotebookError(_describe_failure(path, exc) + saved) from exc
        executed = markers.mark_notebook(merge_parameters(json.loads(Path(tmp).read_text())), MARK)
        Path(tmp).write_text(json.dumps(executed, indent=1, ensure_ascii=False) + "\n")
    return out


def _papermill(path: Path, tmp: Path, profile: str, timeout, stopping) -> None:
    """papermill's run of `path` into `tmp` (in `kernel.stoppable`'s thread: papermill and its kernel
    libraries are imported there too, so that the main thread, where signals land, runs none of
    their code); nothing when `stopping` (a threading.Event) is set once they are imported."""
    import papermill

    if stopping.is_set():
        return
    papermill.execute_notebook(
        str(path), str(tmp), parameters={"profile": profile}, kernel_name=KERNEL, language="python",
        cwd=str(path.parent), execution_timeout=timeout, progress_bar=False, log_output=False,
        **kernel_options(),
    )


def run_all(profile: str = "book", out="build/notebooks", only=None, folder=None,
            timeout: int | None = DEFAULT_TIMEOUT, stream=sys.stdout) -> list[Outcome]:
    """Run the notebooks of `folder` (default `notebooks/`) in sorted order; stop at the first failure.

    Prints one progress line per notebook and a timing table at the end; writes
    `<out>/timings.json`. Raises NotebookError for the first notebook that fails.
    """
    profiles.get(profile)
    out = Path(out)
    paths = discover(folder, only)
    if not paths:
        raise NotebookError(f"no notebooks found in {folder or notebooks_dir()}")
    done: list[Outcome] = []
    start = time.time()
    commit = git_commit()   # before the run: what a chapter writes is not the code that ran it
    sources = {p.stem: fileio.sha256_file(p) for p in paths}
    try:
        for i, p in enumerate(paths, 1):
            print(f"[{i}/{len(paths)}] {p.stem} (profile {profile}) ...", file=stream, flush=True)
            t0 = time.time()
            target = run_notebook(p, out / p.name, profile=profile, timeout=timeout)
            done.append(Outcome(p.stem, time.time() - t0, target))
            print(f"[{i}/{len(paths)}] {p.stem} ok in {done[-1].seconds:.1f} s", file=stream, flush=True)
    finally:
        fileio.write_json(out / "timings.json", {
            "written_by": MARK, "profile": profile,
            "seconds": {o.name: round(o.seconds, 1) for o in done},
            "total_s": round(time.time() - start, 1),
            "completed": len(done),
            "requested": len(paths),
            "git_commit": commit,
            "sources": sources,
        })
    print(f"notebooks: {len(done)} ran in {time.time() - start:.1f} s (profile {profile})", file=stream)
    for o in done:
        print(f"  {o.seconds:8.1f} s  {o.name}", file=stream)
    return done


def check_outputs(out, paths: list[Path], force: bool = False) -> None:
    """OutputError, before any chapter runs, for an --out that is (or would overwrite) a source
    notebook, lies inside the project's source folders or a dataset, or holds a file this
    runner did not write (an executed or failed copy, timings.json) that it would replace or
    delete, unless `force` (which names each such file on stderr)."""
    from adapgrasp_lite.util import outputs

    inputs = {"notebooks/": notebooks_dir(), **{f"notebook {p.name}": p for p in paths}}
    guard = outputs.Guard("notebooks", inputs=inputs, force=force)
    longest = max((p.stem + ".failed.ipynb" for p in paths), key=len, default="00_a_chapter_name.ipynb")
    out = guard.folder("--out", out, longest_name=longest)
    for p in paths:
        guard.file("--out", out / p.name, mark=MARK, kind="ipynb")
        guard.file("--out", out / (p.stem + ".failed.ipynb"), mark=MARK, kind="ipynb")
    guard.file("--out", out / "timings.json", mark=MARK, kind="json")


def fresh_run(out, folder=None) -> dict | None:
    """The stamp `<out>/timings.json` of a `run_all` that executed every notebook of `folder`
    (default `notebooks/`) as they are now, at this clean commit; None when there is no such run.

    Fresh means: every requested notebook completed and its executed copy is in `out`; the
    notebooks are exactly those `discover(folder)` finds, with the recorded SHA-256 each; and the
    recorded commit is the current one, clean (`git_commit()` without "-dirty", not "unknown").
    CI's test stage reads it to skip re-running the chapters the book stage has just run.
    """
    out = Path(out)
    try:
        stamp = json.loads((out / "timings.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(stamp, dict) or not isinstance(stamp.get("sources"), dict):
        return None
    commit = git_commit()
    if commit == "unknown" or commit.endswith("-dirty") or stamp.get("git_commit") != commit:
        return None
    paths = discover(folder)
    if stamp.get("completed") != len(paths) or stamp.get("requested") != len(paths):
        return None
    if stamp["sources"] != {p.stem: fileio.sha256_file(p) for p in paths}:
        return None
    if not all((out / p.name).is_file() for p in paths):
        return None
    return stamp


def main(args) -> int:
    """`adapgrasp notebooks`: 0 when every notebook ran, 1 (and one line on stderr) otherwise.
    Every output is checked first (`check_outputs`)."""
    from adapgrasp_lite.util import errors, temporaries

    try:
        check_outputs(args.out, discover(None, args.only), force=getattr(args, "force", False))
        busy = f"{args.out} is being written by another notebooks run (lock {Path(args.out) / LOCK_NAME}); wait for it"
        with fileio.folder_lock(Path(args.out) / LOCK_NAME, wait=False, busy_message=busy):
            # what a run killed with SIGKILL left: the temporary twin of the copy it was writing
            temporaries.remove_stale_temporaries(args.out, of=lambda n: n.endswith(".ipynb") or n == "timings.json")
            remove_stale_kernel_dirs()   # and the socket folder of its kernel
            run_all(profile=args.profile, out=args.out, only=args.only)
    except (NotebookError, ValueError, fileio.LockedError) as exc:
        return errors.fail("notebooks", exc)
    return 0
