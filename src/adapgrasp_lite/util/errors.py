"""The one way a command fails: `adapgrasp <cmd>: <what> (<path or field>)` on one line of stderr.

Exit status 1 for bad input, a bad output location or a failure of the work; 2 for a usage
error (`UsageError`: a flag value out of range, an unknown name). `cli.main` catches whatever
a command lets escape and reports it through `fail`, so no command ends in a traceback;
ADAPGRASP_TRACEBACK=1 re-raises instead (for debugging).
"""
from __future__ import annotations

import os
import sys


class UsageError(ValueError):
    """A command-line value that is out of range or unknown: exit status 2."""


def one_line(text) -> str:
    """`text` with its lines joined by '; ' and runs of blanks collapsed (never empty)."""
    parts = [" ".join(s.split()) for s in str(text).splitlines()]
    return "; ".join(p for p in parts if p) or "failed"


class NamedStream:
    """A text stream whose write errors name it: `cli.main` wraps sys.stdout in one, so that a
    print into a full disk (`> file`, /dev/full) or a closed pipe fails as OSError(errno, strerror,
    "standard output") and `describe` names where the output went, instead of a bare "No space
    left on device". Everything else is the wrapped stream's."""

    def __init__(self, stream, name: str):
        self._stream, self._name, self.failed = stream, name, False

    def _named(self, e: OSError) -> OSError:
        self.failed = True
        return OSError(e.errno, e.strerror or str(e), self._name) if e.filename is None else e

    def write(self, text):
        try:
            return self._stream.write(text)
        except OSError as e:
            raise self._named(e) from None

    def flush(self):
        try:
            return self._stream.flush()
        except OSError as e:
            raise self._named(e) from None

    def silence(self) -> None:
        """Point the stream's descriptor at /dev/null after a failure, so that Python's own flush
        at exit does not print a second, unnamed error."""
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._stream.fileno())
            os.close(devnull)
        except (OSError, ValueError):
            pass

    def __getattr__(self, name):
        return getattr(self._stream, name)


def describe(exc: BaseException) -> str:
    """A one-line description of an exception: an OSError as `what (path)`, others by message."""
    if isinstance(exc, OSError) and exc.strerror:
        what = exc.strerror
        where = exc.filename
        if exc.filename2 is not None:
            where = f"{exc.filename} -> {exc.filename2}"
        return one_line(f"{what} ({where})" if where is not None else what)
    if isinstance(exc, RecursionError):
        return "input nested too deeply to process"
    msg = str(exc).strip()
    if isinstance(exc, (KeyError, IndexError)) or not msg:
        return one_line(f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__)
    return one_line(msg)


def fail(command: str, message, rc: int = 1) -> int:
    """Print `adapgrasp <command>: <message>` as one line on stderr and return `rc`."""
    text = describe(message) if isinstance(message, BaseException) else one_line(message)
    print(f"adapgrasp {command}: {text}", file=sys.stderr, flush=True)
    return rc


def traceback_wanted() -> bool:
    """ADAPGRASP_TRACEBACK set to anything but '', '0', 'false': let exceptions through."""
    return os.environ.get("ADAPGRASP_TRACEBACK", "").strip().lower() not in ("", "0", "false")


# ---- lines that name the field or variable ---------------------------------------------------

def _short(v, limit: int = 40) -> str:
    r = repr(v)
    return r if len(r) <= limit else r[:limit - 3] + "..."


LEADING_FIELDS = ("model", "model_name")


def diff_fields(a: dict, b: dict, prefix: str = "") -> list[str]:
    """The fields in which two settings differ, each `field.path: old != new` with short values
    (nested dicts are compared field by field, so a mismatch names its field, not whole dicts)."""
    out = []   # the model's name first: a ggcnn run against an adapgrasp one is that, not "53 more fields"
    for k in sorted(set(a) | set(b), key=lambda k: (k not in LEADING_FIELDS, str(k))):
        x, y = a.get(k), b.get(k)
        if x == y:
            continue
        if isinstance(x, dict) and isinstance(y, dict):
            out += diff_fields(x, y, f"{prefix}{k}.")
        else:
            out.append(f"{prefix}{k}: {_short(x)} != {_short(y)}")
    return out


def diff_line(diff: list[str], limit: int = 200) -> str:
    """`diff` joined by '; ' within about `limit` characters, with the count of those left out."""
    shown, n = [], 0
    for d in diff:
        if shown and n + len(d) > limit:
            break
        shown.append(d)
        n += len(d) + 2
    rest = len(diff) - len(shown)
    return "; ".join(shown) + (f"; and {rest} more field(s)" if rest else "")


def env_int(name: str, default: int) -> int:
    """The integer environment variable `name` (e.g. torchrun's WORLD_SIZE, RANK, LOCAL_RANK), or
    `default` when unset; UsageError naming the variable when it is not a non-negative integer."""
    raw = os.environ.get(name)
    if raw is None or raw.strip() == "":
        return default
    try:
        v = int(raw)
    except ValueError:
        v = -1
    if v < 0:
        raise UsageError(f"the environment variable {name} must be a non-negative integer, got {raw[:40]!r}")
    return v
