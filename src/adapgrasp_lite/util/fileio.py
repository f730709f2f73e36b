"""Atomic file writes: a crash never leaves a half-written file under the final name."""
from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path, suffix: str | None = None):
    """Yield a temporary path beside `path`; on success it is renamed onto `path`.

    `suffix` defaults to the final file's suffix so writers that look at the
    extension (cv2.imwrite, np.save) keep working.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix if suffix is not None else path.suffix,
                               dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        # mkstemp creates 0600; give the final file the usual umask-based mode.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_text(path, text: str) -> None:
    """Write text atomically."""
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text)


def write_json(path, obj, indent: int | None = 1) -> None:
    """Write JSON atomically (sorted keys, so the same object gives the same bytes)."""
    write_text(path, json.dumps(obj, indent=indent, sort_keys=True) + "\n")


def write_bytes(path, data: bytes) -> None:
    """Write bytes atomically."""
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)


# ---- safe reading ------------------------------------------------------------------------------
# Paths may hold any bytes (a file name that is not valid UTF-8 reaches Python as a str with
# surrogate escapes): they are only ever handed to the OS through `os.fsencode`-aware calls
# (`open`, `os.stat`), never to OpenCV's own file functions, which crash on such names. Only
# regular files are read: a FIFO or a device named like an image would block the reader forever.

class NotARegularFile(OSError):
    """A path that exists but is not a regular file (a directory, FIFO, socket or device)."""


def _kind(mode: int) -> str:
    import stat

    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device")):
        if test(mode):
            return name
    return "not a regular file"


def read_bytes(path) -> bytes:
    """The bytes of the regular file `path`; NotARegularFile for anything else, without blocking.

    The file is opened with O_NONBLOCK (opening a FIFO for reading does not wait for a writer)
    and checked with fstat on the open descriptor, so the check and the read see the same file.
    """
    import stat

    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise NotARegularFile(0, f"is {_kind(mode)}, not a regular file", os.fsdecode(path))
        chunks = []
        while True:
            b = os.read(fd, 1 << 20)
            if not b:
                return b"".join(chunks)
            chunks.append(b)
    finally:
        os.close(fd)


def read_text(path) -> str:
    """`read_bytes` decoded as UTF-8 (UnicodeDecodeError for other bytes)."""
    return read_bytes(path).decode("utf-8")


def is_regular(path) -> bool:
    """Whether `path` is a regular file (following symlinks); False when it cannot be stat'ed."""
    import stat

    try:
        return stat.S_ISREG(os.stat(path).st_mode)
    except (OSError, ValueError):
        return False


def imread(path, flags=None):
    """An image decoded by OpenCV from the bytes of the regular file `path`, or None if they are
    not an image OpenCV decodes. OSError (NotARegularFile included) when the file cannot be read.

    `cv2.imdecode` of the bytes instead of `cv2.imread(path)`: OpenCV's own path handling crashes
    (segmentation fault) on names that are not valid UTF-8.
    """
    import cv2
    import numpy as np

    data = read_bytes(path)
    if not data:
        return None
    try:
        return cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR if flags is None else flags)
    except cv2.error:
        return None


def image_writer_for(path) -> bool:
    """Whether OpenCV can encode an image with the extension of `path`."""
    import cv2

    suffix = Path(path).suffix
    try:
        return bool(suffix) and bool(cv2.haveImageWriter("x" + suffix.encode("ascii", "replace").decode()))
    except cv2.error:
        return False


def imwrite(path, image) -> None:
    """Encode `image` (BGR) by the extension of `path` and write it atomically (bytes-safe path)."""
    import cv2

    if not image_writer_for(path):
        raise ValueError(f"cannot write an image with the extension {Path(path).suffix!r} "
                         f"(use .png or .jpg) ({path})")
    ok, buf = cv2.imencode(Path(path).suffix, image)
    if not ok:
        raise ValueError(f"image encoding failed ({path})")
    write_bytes(path, buf.tobytes())


# ---- output locations, checked before the work ------------------------------------------------

NAME_MAX = 255  # bytes of one path component on the file systems we write to


class OutputError(ValueError):
    """An output location that cannot be written (checked before any expensive work)."""


def _long_component(path: Path):
    return next((c for c in path.parts if len(os.fsencode(c)) > NAME_MAX), None)


def _probe_dir(folder: Path, shown) -> None:
    """Create `folder` (and parents) and write and delete a probe file in it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".write-probe.", dir=folder)
        os.close(fd)
        os.unlink(tmp)
    except FileExistsError:
        raise OutputError(f"cannot create the folder: a path component is a file ({shown})") from None
    except NotADirectoryError:
        raise OutputError(f"cannot create the folder: a path component is a file ({shown})") from None
    except OSError as e:
        raise OutputError(f"cannot write there: {e.strerror or e} ({shown})") from None


def check_output_file(path) -> Path:
    """Check that the file `path` can be written: its name fits, it is not a folder, and its
    folder exists or can be made and accepts a new file. OutputError naming the path otherwise."""
    p = Path(path)
    if not p.name or p.name in (".", ".."):
        raise OutputError(f"not a file name ({path})")
    if _long_component(p) is not None:
        raise OutputError(f"a file or folder name is longer than {NAME_MAX} bytes ({path})")
    if p.is_dir():
        raise OutputError(f"is a folder, expected a file name ({path})")
    if p.exists() and not is_regular(p):
        raise OutputError(f"exists and is not a regular file ({path})")
    _probe_dir(p.parent, path)
    return p


def check_output_dir(path) -> Path:
    """Check that `path` is (or can be made) a folder that accepts new files; creates it."""
    p = Path(path)
    if _long_component(p) is not None:
        raise OutputError(f"a file or folder name is longer than {NAME_MAX} bytes ({path})")
    if p.exists() and not p.is_dir():
        raise OutputError(f"exists and is not a folder ({path})")
    _probe_dir(p, path)
    return p


# ---- locks --------------------------------------------------------------------------------------

class LockedError(RuntimeError):
    """Another process holds the lock of a folder."""


@contextmanager
def folder_lock(path, wait: bool, busy_message: str = ""):
    """Hold an exclusive `flock` on the file `path` (created; removed on release).

    `wait=False` raises LockedError(busy_message) at once when another process holds it. The
    lock file is unlinked while still held, and a holder checks after locking that the name
    still points to its file (else it locks the new one), so two holders never coexist.
    """
    import fcntl

    path = Path(path)
    while True:
        fh = open(path, "a+")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            fh.close()
            raise LockedError(busy_message or f"locked by another process ({path})") from None
        try:
            same = os.stat(path).st_ino == os.fstat(fh.fileno()).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        fh.close()
    try:
        yield path
    finally:
        try:
            os.unlink(path)
        except OSError:
            pass
        fcntl.flock(fh, fcntl.LOCK_UN)
        fh.close()


# ---- digests ------------------------------------------------------------------------------------

def sha256_file(path) -> str:
    """Hex SHA-256 of a regular file's bytes."""
    import hashlib

    return hashlib.sha256(read_bytes(path)).hexdigest()
