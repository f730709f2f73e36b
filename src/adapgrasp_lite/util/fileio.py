"""Atomic file writes: a crash never leaves a half-written file under the final name."""
from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from adapgrasp_lite.util.temporaries import TEMP_PREFIX, temporary_name

_ACTIVE: set = set()   # temporary files of the atomic writes under way in this process


def remove_temporaries() -> None:
    """Delete the temporary files of the atomic writes under way: what a process that is being
    terminated calls before it exits (`workers`' SIGTERM handler), so no temporary is left."""
    for tmp in list(_ACTIVE):
        try:
            os.unlink(tmp)
        except OSError:
            pass


@contextmanager
def atomic_path(path, suffix: str | None = None):
    """Yield a temporary path beside `path`; on success it is renamed onto `path`.

    `suffix` defaults to the final file's suffix so writers that look at the
    extension (cv2.imwrite, np.save) keep working.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f"{TEMP_PREFIX}{path.name}.",
                               suffix=suffix if suffix is not None else path.suffix, dir=path.parent)
    os.close(fd)
    _ACTIVE.add(tmp)
    try:
        yield Path(tmp)
        # mkstemp creates 0600; give the final file the usual umask-based mode.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None and exc.errno:   # a full disk: name the file
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
        raise
    finally:
        _ACTIVE.discard(tmp)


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


class DuplicateKeyError(ValueError):
    """A JSON object with the same key twice (`loads_strict`): Python's json keeps the last value
    silently, so a label with a repeated category key would lose grasps without a word."""


def loads_strict(text: str, source):
    """`json.loads(text)`, except that a key repeated inside one object is a DuplicateKeyError
    naming `source` (the file) and the key. The one JSON decoder for everything we read that we
    did not just write (labels, configs, dataset.json, results); other errors are json's own."""
    def pairs(items):
        out = {}
        for k, v in items:
            if k in out:
                detail = f"the key {k[:60]!r} appears twice in one JSON object (keys must be unique; remove one)"
                err = DuplicateKeyError(f"{source}: {detail}")
                err.key, err.detail = k, detail
                raise err
            out[k] = v
        return out

    return json.loads(text, object_pairs_hook=pairs)


def is_regular(path) -> bool:
    """Whether `path` is a regular file (following symlinks); False when it cannot be stat'ed."""
    import stat

    try:
        return stat.S_ISREG(os.stat(path).st_mode)
    except (OSError, ValueError):
        return False


# Decoded images are bounded: 4096 x 4096 pixels (48 MiB as RGB) holds any camera frame up to 4K,
# while a 100 KB PNG can declare 30000 x 30000 pixels and take 2.5 GB to decode.
MAX_SIDE = 4096
MAX_PIXELS = MAX_SIDE * MAX_SIDE


class ImageTooLarge(OSError):
    """An image whose header declares more than MAX_PIXELS pixels (refused before decoding)."""


def image_size(data: bytes):
    """(width, height) that the header of an encoded image declares, or None when Pillow does
    not recognise it. Only the header is parsed (Pillow opens lazily): nothing is decoded."""
    import io
    import warnings

    from PIL import Image

    bound = Image.MAX_IMAGE_PIXELS
    try:
        Image.MAX_IMAGE_PIXELS = None   # Pillow's own bomb check would hide the size; ours follows
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data)) as im:
                return tuple(int(v) for v in im.size)
    except Exception:   # not an image Pillow knows (OpenCV decides): UnidentifiedImageError, OSError, ...
        return None
    finally:
        Image.MAX_IMAGE_PIXELS = bound


def imread(path, flags=None):
    """An image decoded by OpenCV from the bytes of the regular file `path`, or None if they are
    not an image OpenCV decodes. OSError (NotARegularFile, ImageTooLarge included) when the file
    cannot be read or declares more than MAX_PIXELS pixels.

    `cv2.imdecode` of the bytes instead of `cv2.imread(path)`: OpenCV's own path handling crashes
    (segmentation fault) on names that are not valid UTF-8.
    """
    import cv2
    import numpy as np

    data = read_bytes(path)
    if not data:
        return None
    size = image_size(data)
    if size is not None and size[0] * size[1] > MAX_PIXELS:
        raise ImageTooLarge(0, f"the image is {size[0]}x{size[1]} pixels, more than the limit of "
                               f"{MAX_PIXELS / 1e6:.1f} million ({MAX_SIDE}x{MAX_SIDE})", os.fsdecode(path))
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


def with_comment(data: bytes, comment: str) -> bytes:
    """Encoded PNG or JPEG bytes with a text comment added (a PNG `tEXt` chunk "Comment" after
    the header, a JPEG COM segment after SOI); other formats unchanged. By hand because OpenCV
    writes no comments and re-encoding through Pillow would change the pixels' encoding; both
    layouts are fixed by their specifications (PNG 11.3.4.3, JPEG B.2.4.5)."""
    import struct
    import zlib

    text = comment.encode("latin-1", "replace")[:60000]
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        body = b"tEXt" + b"Comment\0" + text
        chunk = struct.pack(">I", len(body) - 4) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)
        end_ihdr = 8 + 8 + struct.unpack(">I", data[8:12])[0] + 4
        return data[:end_ihdr] + chunk + data[end_ihdr:]
    if data[:2] == b"\xff\xd8":
        return data[:2] + b"\xff\xfe" + struct.pack(">H", len(text) + 2) + text + data[2:]
    return data


def imwrite(path, image, comment: str | None = None) -> None:
    """Encode `image` (BGR) by the extension of `path` and write it atomically (bytes-safe path);
    `comment`: a text the file carries (`with_comment`; PNG and JPEG)."""
    import cv2

    if not image_writer_for(path):
        raise ValueError(f"cannot write an image with the extension {Path(path).suffix!r} "
                         f"(use .png or .jpg) ({path})")
    ok, buf = cv2.imencode(Path(path).suffix, image)
    if not ok:
        raise ValueError(f"image encoding failed ({path})")
    data = buf.tobytes()
    write_bytes(path, with_comment(data, comment) if comment else data)


# ---- output locations, checked before the work ------------------------------------------------

NAME_MAX = 255  # bytes of one path component on the file systems we write to


class OutputError(ValueError):
    """An output location that cannot be written (checked before any expensive work)."""


def _long_component(path: Path):
    return next((c for c in path.parts if len(os.fsencode(c)) > NAME_MAX), None)


def _path_max(folder: Path) -> int:
    """The longest path (bytes) the system accepts, from the nearest existing folder."""
    for f in (folder, *folder.parents):
        try:
            return int(os.pathconf(f if str(f) else ".", "PC_PATH_MAX"))
        except (OSError, ValueError):
            continue
    return 4096


def _check_lengths(folder: Path, name: str, shown) -> None:
    """OutputError unless `name` and its temporary twin fit NAME_MAX and the twin's whole path
    (as it will be passed to the system, and absolute) fits PATH_MAX: a run would otherwise fail
    at its first write, after the expensive part."""
    if not name:
        return
    twin = temporary_name(name)   # the longest name atomic_path gives it
    if len(os.fsencode(twin)) > NAME_MAX:
        raise OutputError(f"the file name {name[:40]}... is too long: with its temporary twin it exceeds "
                          f"{NAME_MAX} bytes ({shown})")
    limit = _path_max(folder)
    for full in (folder / twin, Path(os.path.abspath(folder)) / twin):
        if len(os.fsencode(str(full))) >= limit:
            raise OutputError(f"the path is too long: {len(os.fsencode(str(full)))} bytes with the file "
                              f"{name!r}, the system accepts fewer than {limit} ({str(shown)[:60]}...)")


def _probe_dir(folder: Path, shown) -> None:
    """Create `folder` (and parents) and write and delete a probe file in it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".write-probe.", dir=folder)
        os.close(fd)
        os.unlink(tmp)
    except (FileExistsError, NotADirectoryError):
        raise OutputError(f"cannot create the folder: {_blocker(folder)} ({shown})") from None
    except OSError as e:
        raise OutputError(f"cannot write there: {e.strerror or e} ({shown})") from None


def _blocker(folder: Path) -> str:
    """The first component of `folder` that is a dangling symlink or a file, in words."""
    for f in reversed((folder, *folder.parents)):
        if f.is_symlink() and not f.exists():
            return f"{f} is a dangling symlink (to {os.readlink(f)}, which does not exist)"
        if f.exists() and not f.is_dir():
            return f"a path component is a file, not a folder: {f}"
    return "a path component is a file"


def check_output_file(path) -> Path:
    """Check that the file `path` can be written: its name fits, it is not a folder, and its
    folder exists or can be made and accepts a new file. OutputError naming the path otherwise."""
    p = Path(path)
    if not p.name or p.name in (".", ".."):
        raise OutputError(f"not a file name ({path})")
    if isinstance(path, str) and path.endswith(os.sep):   # Path() drops it: `dir/` would write a file `dir`
        raise OutputError(f"ends with {os.sep!r}: a folder, not a file; give a file name (e.g. {path}NAME) ({path})")
    if _long_component(p) is not None:
        raise OutputError(f"a file or folder name is longer than {NAME_MAX} bytes ({path})")
    _check_lengths(p.parent, p.name, path)
    if p.is_symlink() and not p.exists():
        raise OutputError(f"is a dangling symlink (to {os.readlink(p)}); remove it or choose another name ({path})")
    if p.is_dir():
        raise OutputError(f"is a folder, expected a file name ({path})")
    if p.exists() and not is_regular(p):
        raise OutputError(f"exists and is not a regular file ({path})")
    _probe_dir(p.parent, path)
    return p


def check_output_dir(path, longest_name: str = "") -> Path:
    """Check that `path` is (or can be made) a folder that accepts new files; creates it.
    `longest_name`: the longest file name the caller writes there (its whole path is checked)."""
    p = Path(path)
    if _long_component(p) is not None:
        raise OutputError(f"a file or folder name is longer than {NAME_MAX} bytes ({path})")
    _check_lengths(p, longest_name or ".write-probe.XXXXXXXX", path)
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
