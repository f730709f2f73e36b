"""pybullet, imported once with its C-level start-up banner silenced.

pybullet's extension writes "pybullet build time: ..." from C when it is imported (to stderr in
the build we pin). In a Jupyter kernel, and in the workers it forks, that line lands in a cell's
output, so it appeared on the book's pages. Python-level redirection (`contextlib.redirect_*`)
cannot catch a C write, so the import runs with file descriptors 1 and 2 pointed at /dev/null
(C's stdio buffers flushed before they are restored). `p` is the pybullet module, unchanged.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

_SILENCED_FDS = (1, 2)


def _import_quietly():
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(fd) for fd in _SILENCED_FDS]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in _SILENCED_FDS:
            os.dup2(devnull, fd)
        import pybullet

        ctypes.CDLL(ctypes.util.find_library("c")).fflush(None)  # a buffered C stdout, if any
    finally:
        for fd, copy in zip(_SILENCED_FDS, saved):
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)
    return pybullet


p = _import_quietly()
