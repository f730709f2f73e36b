"""When a results file may stand for a rerun here: a digest of everything that decides it.

A sim result (`adapgrasp sim table4 | table5 | fig5 | fig6 | safety-table1 | safety-table2`) is a
function of

- the library's code: every file of the package folder `src/adapgrasp_lite/` up to the
  experiments layer (``source``, SHA-256 over each file's path and bytes, `__pycache__` left out).
  The layers above it, `book/` and `cli.py` (EXCLUDED), are left out: a module imports only its
  own layer or those below (`tests/test_layers.py` reads every import, function-level ones
  included, and the one dynamic import, in `experiments.adapgrasp_sim`, names experiments modules),
  so no code there runs inside an experiment, and a change to a chapter's figures or the report
  does not make the sims rerun;
- the checkpoints it loads: {project-relative path: SHA-256 of the file} (``checkpoints``);
- what was asked: the profile and the command line (trials, workers, --model) (``profile``,
  ``command``);
- the numeric stack: Python, numpy, scipy, torch, OpenCV, PyBullet and Pillow versions, ATen's CPU
  capability, oneDNN's ISA and MKL's instruction cap (``runtime``);
- the machine's simulation: the physics fingerprint (`sim.fingerprint`: PyBullet's physics and
  renderer bits, numpy's kernels) (``fingerprint``).

On one machine the results are deterministic (issue 25: the same bits on three reruns, with one
worker or two), so a file whose recorded inputs equal this tree's is what a rerun would write. The
commit is deliberately not an input: a results file can never name the commit that adds it, and
a commit that changes nothing above (a README, a test, a run log) changes no result.

`record(profile, command, checkpoints)` is the block `results.write` stores as
`provenance["inputs"]` (with ``digest``, the SHA-256 of the rest); `refusal(data, profile, command,
checkpoints)` returns None where a file may be reused and otherwise the one line that says why not
(the first input that differs). Pure Python: files are read and hashed, no git runs (a foreign
`.git/config` can run commands, issue 27).
"""
from __future__ import annotations

import hashlib
import json
import os
import platform
from pathlib import Path

from adapgrasp_lite.util import fileio, project

# the distributions whose code computes a sim result (besides this package)
RUNTIME_PACKAGES = ("numpy", "scipy", "torch", "opencv-python-headless", "pybullet", "pillow")
SKIPPED_DIRS = {"__pycache__"}
SKIPPED_SUFFIXES = (".pyc", ".pyo")
# the layers above `experiments` (tests/test_layers.LAYERS): nothing an experiment runs lies there
EXCLUDED = ("book", "cli.py")


def package_dir() -> Path:
    """The folder of the running package (`src/adapgrasp_lite/` of a checkout)."""
    import adapgrasp_lite

    return Path(adapgrasp_lite.__file__).resolve().parent


def source_digest(folder=None) -> str:
    """SHA-256 (hex) over every file of `folder` (default `package_dir()`): its POSIX path relative
    to the folder and the SHA-256 of its bytes, in sorted order; `__pycache__`, *.pyc and the
    top-level EXCLUDED entries left out. One byte changed, a file added, removed or renamed
    (outside EXCLUDED): another digest."""
    folder = Path(folder) if folder is not None else package_dir()
    h = hashlib.sha256()
    for root, dirs, files in os.walk(folder):
        top = Path(root) == folder
        dirs[:] = sorted(d for d in dirs if d not in SKIPPED_DIRS and not (top and d in EXCLUDED))
        for name in sorted(files):
            if name.endswith(SKIPPED_SUFFIXES) or (top and name in EXCLUDED):
                continue
            f = Path(root) / name
            rel = f.relative_to(folder).as_posix()
            h.update(rel.encode() + b"\0" + fileio.sha256_file(f).encode() + b"\n")
    return h.hexdigest()


def runtime() -> dict:
    """{"python", each of RUNTIME_PACKAGES: its version ("absent" where not installed), and torch's
    kernels: "aten_capability", "onednn_isa", "mkl_instructions"} of this process."""
    from importlib import metadata

    out = {"python": f"{platform.python_implementation()} {platform.python_version()}"}
    for name in RUNTIME_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "absent"
    from adapgrasp_lite.models import numerics

    k = numerics.kernel_fingerprint()
    out.update({key: k[key] for key in ("aten_capability", "onednn_isa", "mkl_instructions")})
    return out


def checkpoint_digests(checkpoints) -> dict[str, str]:
    """{project-relative path: SHA-256} of checkpoint files (paths or strings); a missing file
    maps to "missing"."""
    out = {}
    for c in checkpoints:
        p = Path(c) if os.path.isabs(str(c)) else project.home() / str(c)
        out[project.project_relative(p)] = fileio.sha256_file(p) if p.is_file() else "missing"
    return dict(sorted(out.items()))


def _digest(inputs: dict) -> str:
    body = {k: v for k, v in inputs.items() if k != "digest"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def record(profile, command, checkpoints: dict, source: str | None = None) -> dict:
    """The inputs of a result made here: {"source", "checkpoints", "profile", "command", "runtime",
    "fingerprint", "digest"}. `checkpoints`: {project-relative path: SHA-256} of the files it
    loaded; `source`: the source digest taken when the run started (default: now), so that code
    edited during a run is never recorded as the code that made it."""
    from adapgrasp_lite.sim import fingerprint

    inputs = {"source": source or source_digest(), "checkpoints": dict(sorted(checkpoints.items())),
              "profile": profile, "command": command, "runtime": runtime(),
              "fingerprint": fingerprint.fingerprint()}
    inputs["digest"] = _digest(inputs)
    return inputs


def _first_difference(recorded: dict, here: dict) -> str:
    """The first input (in the order of `record`) where `recorded` and `here` differ, in words."""
    for key in ("source", "checkpoints", "profile", "command", "runtime", "fingerprint"):
        a, b = recorded.get(key), here.get(key)
        if a == b:
            continue
        if key == "source":
            return (f"the library's source differs (src/adapgrasp_lite digest {str(b)[:12]} here, "
                    f"{str(a)[:12]} recorded)")
        if isinstance(a, dict) and isinstance(b, dict):
            k = next(k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k))
            what = "checkpoint" if key == "checkpoints" else key
            return f"{what} {k}: {str(b.get(k, 'none'))[:16]} here, {str(a.get(k, 'none'))[:16]} recorded"
        return f"{key}: {b!r} here, {a!r} recorded"
    return "the recorded digest does not match its inputs"


def refusal(data, profile, command, checkpoints) -> str | None:
    """None where results file `data` (parsed) may stand for a rerun of `command` in `profile` with
    `checkpoints` (paths of the files the rerun would load) on this tree and machine; else one line
    saying why not: no inputs recorded, or the first input that differs."""
    prov = data.get("provenance") if isinstance(data, dict) else None
    recorded = prov.get("inputs") if isinstance(prov, dict) else None
    if not isinstance(recorded, dict) or not isinstance(recorded.get("digest"), str):
        return "it records no inputs digest (made before results recorded one)"
    digests = checkpoint_digests(checkpoints)
    missing = [k for k, v in digests.items() if v == "missing"]
    if missing:
        return f"checkpoint {missing[0]} does not exist"
    here = record(profile, command, digests)
    if recorded["digest"] == here["digest"] and _digest(recorded) == recorded["digest"]:
        return None
    return _first_difference(recorded, here)


def describe(data) -> str:
    """The line a chapter shows for a reused file: what matched, with the digest's first 12 hex."""
    inputs = data["provenance"]["inputs"]
    return (f"not regenerated here: its recorded inputs are this build's (library source up to the experiments "
            f"layer, checkpoints' SHA-256, profile, command, numeric stack, physics fingerprint; digest {inputs['digest'][:12]}), "
            f"and on one machine a rerun makes the same bits")
