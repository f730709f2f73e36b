"""Our temporary files: the name an atomic write (`fileio.atomic_path`) gives its twin, and
the clean-up of the twins a killed writer left, which removes those and nothing else.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

# The temporary twin of `NAME` is `.adapgrasp-tmp.NAME.XXXXXXXX<suffix of NAME>` (X: mkstemp's
# random part, [a-z0-9_]). The tool's name in the prefix keeps users' files out of the pattern: a
# hidden `.checkpoint.pt.orig` or `.log.jsonl.bak` is not a temporary, and clean-ups
# (`remove_stale_temporaries`) delete only names `is_temporary` accepts.
TEMP_PREFIX = ".adapgrasp-tmp."
_TEMP_RE = re.compile(r"\.adapgrasp-tmp\.(?P<name>.+)\.[a-z0-9_]{8}(?P<suffix>(\.[^.]*)?)", re.DOTALL)


def temporary_name(name: str, random_part: str = "XXXXXXXX") -> str:
    """The name `atomic_path` gives the temporary twin of the file `name` (with `random_part`)."""
    return f"{TEMP_PREFIX}{name}.{random_part}{Path(name).suffix}"


def is_temporary(name: str, of=None) -> bool:
    """Whether the file name `name` is one of our temporaries (exactly the pattern of
    `temporary_name`, the suffix that of the final name); `of`: only a twin of one of these
    final names (an iterable of names, or a callable taking the final name)."""
    m = _TEMP_RE.fullmatch(name)
    if m is None or m["suffix"] != Path(m["name"]).suffix:
        return False
    if of is None:
        return True
    return bool(of(m["name"])) if callable(of) else m["name"] in set(of)


def remove_stale_temporaries(folder, of=None) -> list[str]:
    """Delete the temporaries (`is_temporary(name, of)`) that an interrupted writer left in
    `folder`, and nothing else; returns their names. Never follows a symlink: the folder itself
    must be a real folder (a symlinked folder is skipped), only regular files owned by this user
    are removed (lstat), a symlink named like a temporary is left alone. Call it with the
    folder's lock held, so that no live writer owns them."""
    import stat

    folder, gone = Path(folder), []
    try:
        if not stat.S_ISDIR(os.lstat(folder).st_mode):
            return gone
        names = sorted(os.listdir(folder))
    except OSError:
        return gone
    for name in names:
        if not is_temporary(name, of):
            continue
        f = folder / name
        try:
            st = os.lstat(f)
            if stat.S_ISREG(st.st_mode) and st.st_uid == os.getuid():
                os.unlink(f)
                gone.append(name)
        except OSError:
            continue
    return gone
