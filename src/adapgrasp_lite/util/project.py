"""Where the project is and which code made something: its root folder and its git commit.

The lowest layer: everything that names a project file (results, pages, runs) goes through
`home()` and `project_relative()`, and every results file records `git_commit()`.

The root comes from the installed package (`adapgrasp_lite.__file__`), never from the current
folder: a folder someone merely stands in, with a `pyproject.toml`, a `src/adapgrasp_lite/` and a
`.git/config` of its own, must neither become the project nor have its commit recorded as the
code's, and no git configuration of it may run (`core.fsmonitor`, hooks and filter drivers are
commands). The commit is read in Python (`head_commit`: `.git/HEAD`, loose refs, `packed-refs`,
a worktree's `.git` file); see `git_commit` for how "-dirty" is decided.
"""
from __future__ import annotations

import hashlib
import os
import re
import struct
import subprocess
from pathlib import Path

import adapgrasp_lite

SOURCE_FOLDERS = ("notebooks", "src", "book")   # the project's sources: no command writes there


def package_root() -> Path | None:
    """The source checkout the running package comes from (`<root>/src/adapgrasp_lite/`, with
    `<root>/pyproject.toml`), or None for an installed wheel."""
    root = Path(adapgrasp_lite.__file__).resolve().parents[2]
    if (root / "pyproject.toml").is_file() and (root / "src" / "adapgrasp_lite").is_dir():
        return root
    return None


def home() -> Path:
    """The project root: $ADAPGRASP_HOME, else the package's checkout (`package_root`). An
    installed wheel has no checkout: its files then go under the current folder (which is only
    ever a place to write, never a source of code or of a commit)."""
    env = os.environ.get("ADAPGRASP_HOME")
    if env:
        return Path(env).resolve()
    return package_root() or Path.cwd()


def source_folders() -> list[Path]:
    """The source folders (SOURCE_FOLDERS, resolved) of the package's checkout and of `home()`."""
    roots = {r for r in (package_root(), home()) if r is not None}
    return sorted({Path(os.path.realpath(r / name)) for r in roots for name in SOURCE_FOLDERS})


# Folders the build itself writes into while it runs: a change there says nothing about the code
# that made a result, so it does not make the recorded commit "-dirty".
BUILD_OUTPUTS = ("results",)
_SHA = re.compile(r"[0-9a-f]{40}|[0-9a-f]{64}")
_REF = re.compile(r"[A-Za-z0-9._/-]+")


def _git_dirs(root: Path):
    """(the repository's git folder, its common folder) for a checkout or a worktree, or None."""
    g = root / ".git"
    if g.is_file():   # a worktree (or submodule): "gitdir: <path>"
        text = g.read_text(errors="replace").strip()
        if not text.startswith("gitdir:"):
            return None
        g = (root / text[len("gitdir:"):].strip()).resolve()
    if not (g / "HEAD").is_file():
        return None
    common = g
    if (g / "commondir").is_file():
        common = (g / (g / "commondir").read_text().strip()).resolve()
    return g, common


def _ref(gitdir: Path, common: Path, name: str) -> str | None:
    """The value of the ref `name` (loose in the worktree's or the common folder, else packed)."""
    if not _REF.fullmatch(name) or ".." in name.split("/") or name.startswith("/"):
        return None
    for d in (gitdir, common):
        f = d / name
        if f.is_file():
            return f.read_text(errors="replace").strip()
    packed = common / "packed-refs"
    if packed.is_file():
        for line in packed.read_text(errors="replace").splitlines():
            parts = line.split()
            if len(parts) == 2 and not line.startswith(("#", "^")) and parts[1] == name:
                return parts[0]
    return None


def head_commit(root) -> str | None:
    """The commit `HEAD` of the git checkout at `root`, read from the files (no git runs)."""
    try:
        dirs = _git_dirs(Path(root))
        if dirs is None:
            return None
        value = (dirs[0] / "HEAD").read_text(errors="replace").strip()
        for _ in range(8):   # a symbolic ref may point to another one
            if _SHA.fullmatch(value):
                return value
            if not value.startswith("ref:"):
                return None
            value = _ref(*dirs, value[4:].strip())
            if value is None:
                return None
    except OSError:
        return None
    return None


def _index_entries(index: bytes, sha_len: int):
    """(path, mode, mtime (s, ns), size, sha hex, flags) of each entry of a git index (v2-v4)."""
    if index[:4] != b"DIRC":
        raise ValueError("not a git index")
    version, count = struct.unpack(">II", index[4:12])
    if version not in (2, 3, 4):
        raise ValueError(f"git index version {version}")
    pos, name = 12, b""
    for _ in range(count):
        start = pos
        (_cs, _cn, ms, mn, _dev, _ino, mode, _uid, _gid, size) = struct.unpack(">10I", index[pos:pos + 40])
        pos += 40
        sha = index[pos:pos + sha_len].hex()
        pos += sha_len
        flags = struct.unpack(">H", index[pos:pos + 2])[0]
        pos += 2
        extended = 0
        if flags & 0x4000 and version >= 3:
            extended = struct.unpack(">H", index[pos:pos + 2])[0]
            pos += 2
        if version == 4:   # the name: strip N bytes of the previous one, then a NUL-ended suffix
            n, shift = 0, 0
            while True:
                b = index[pos]
                pos += 1
                n = (n << 7) | (b & 0x7F) if shift else b & 0x7F
                if not b & 0x80:
                    break
                n += 1
                shift = 1
            end = index.index(b"\0", pos)
            name = name[:len(name) - n] + index[pos:end]
            pos = end + 1
        else:
            end = index.index(b"\0", pos)
            name = index[pos:end]
            pos = start + ((end - start + 8) // 8) * 8
        yield os.fsdecode(name), mode, (ms, mn), size, sha, flags | (extended << 16)


def _blob_sha(data: bytes, sha_len: int) -> str:
    h = hashlib.sha1() if sha_len == 20 else hashlib.sha256()
    h.update(b"blob %d\0" % len(data))
    h.update(data)
    return h.hexdigest()


def worktree_changed(root, sha_len: int = 20) -> bool:
    """Whether a tracked file outside BUILD_OUTPUTS differs from the git index (or is missing,
    or in conflict), decided in Python: a file whose size and mtime match its entry (and is
    older than the index) is unchanged, as git decides; any other one is hashed as a blob and
    compared. Files that a clean/smudge filter or line-ending conversion changes count as
    changed (erring on "-dirty"); submodules and skip-worktree / assume-unchanged entries are
    not looked at."""
    import stat

    root = Path(root)
    gitdir, _ = _git_dirs(root)
    index_path = gitdir / "index"
    if not index_path.is_file():
        return False
    index_mtime = index_path.stat().st_mtime_ns
    for name, mode, (ms, mn), size, sha, flags in _index_entries(index_path.read_bytes(), sha_len):
        if name.split("/", 1)[0] in BUILD_OUTPUTS or mode >> 12 == 0o16:   # results/, submodules
            continue
        if flags & 0x3000:   # stage 1-3: an unresolved conflict
            return True
        if flags & 0x8000 or flags & (0x4000 << 16):   # assume-unchanged, skip-worktree
            continue
        f = root / name
        try:
            st = os.lstat(f)
        except OSError:
            return True
        if stat.S_ISLNK(st.st_mode):
            data = os.fsencode(os.readlink(f))
        elif stat.S_ISREG(st.st_mode):
            if (st.st_size & 0xFFFFFFFF == size and st.st_mtime_ns // 10**9 == ms
                    and st.st_mtime_ns % 10**9 == mn and st.st_mtime_ns < index_mtime):
                continue
            data = f.read_bytes()
        else:
            return True
        if _blob_sha(data, sha_len) != sha:
            return True
    return False


def _owned_by_me(path: Path) -> bool:
    try:
        return os.stat(path).st_uid == os.getuid()
    except OSError:
        return False


def index_differs_from_head(root, gitdir: Path) -> bool:
    """Whether staged changes (the index against HEAD) touch a file outside BUILD_OUTPUTS.

    This one question runs git, hardened: `git diff-index --cached` compares the index with
    HEAD's tree and reads no file of the work tree, so no fsmonitor, clean filter or hook is
    involved; `core.fsmonitor` and `core.hooksPath` are emptied on the command line anyway, and
    the repository must be owned by this user (git's own `safe.directory` rule; otherwise the
    question is skipped and only `worktree_changed` decides). Reading HEAD's tree in Python
    would mean parsing pack files; the root is the package's own checkout, whose configuration
    is as trusted as its code."""
    if not (_owned_by_me(gitdir) and _owned_by_me(root)):
        return False
    excluded = [f":(exclude){d}" for d in BUILD_OUTPUTS]
    cmd = ["git", "-c", "core.fsmonitor=", "-c", "core.hooksPath=/dev/null", "--no-optional-locks",
           "diff-index", "--cached", "--quiet", "HEAD", "--", ".", *excluded]
    env = {**os.environ, "GIT_DIR": str(gitdir), "GIT_WORK_TREE": str(root), "GIT_CONFIG_NOSYSTEM": "1"}
    try:
        r = subprocess.run(cmd, cwd=root, capture_output=True, env=env, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return False
    return r.returncode == 1


def committed_text(rel: str, root=None) -> str | None:
    """The text of file `rel` (project-relative, POSIX) as git HEAD of the package's checkout holds
    it, or None (no checkout, not tracked, not ours to trust, git missing). Runs `git cat-file blob`
    hardened as `index_differs_from_head` (no fsmonitor, hooks or filters; owner checked): reading
    a blob in Python would mean parsing pack files."""
    root = Path(root) if root is not None else package_root()
    if root is None or not _REF.fullmatch(rel) or ".." in rel.split("/") or rel.startswith("/"):
        return None
    dirs = _git_dirs(root)
    if dirs is None or not (_owned_by_me(dirs[0]) and _owned_by_me(root)):
        return None
    cmd = ["git", "-c", "core.fsmonitor=", "-c", "core.hooksPath=/dev/null", "--no-optional-locks",
           "cat-file", "blob", f"HEAD:{rel}"]
    env = {**os.environ, "GIT_DIR": str(dirs[0]), "GIT_WORK_TREE": str(root), "GIT_CONFIG_NOSYSTEM": "1"}
    try:
        r = subprocess.run(cmd, cwd=root, capture_output=True, env=env, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.decode("utf-8", errors="replace") if r.returncode == 0 else None


def git_commit(root=None) -> str:
    """The commit of the code that runs: `head_commit` of the package's checkout (`root`,
    default `package_root()`), with "-dirty" when tracked files outside BUILD_OUTPUTS differ
    from it (`worktree_changed`, in Python; staged changes, `index_differs_from_head`); else
    'unknown'. Never the commit of the current folder."""
    root = Path(root) if root is not None else package_root()
    if root is None:
        return "unknown"
    sha = head_commit(root)
    if sha is None:
        return "unknown"
    try:
        gitdir = _git_dirs(root)[0]
        dirty = worktree_changed(root, len(sha) // 2) or index_differs_from_head(root, gitdir)
    except (OSError, ValueError, IndexError, struct.error):
        dirty = True   # an index we cannot read: do not claim a clean tree
    return sha + ("-dirty" if dirty else "")


def project_relative(path) -> str:
    """`path` relative to the project root (POSIX separators) when it lies inside it, else unchanged.

    Results and pages name files this way, so no folder of the machine that built them shows.
    """
    p = Path(path)
    if not p.is_absolute():
        return p.as_posix()
    try:
        return p.resolve().relative_to(home().resolve()).as_posix()
    except ValueError:
        return str(path)
