"""The chapters' Jupyter kernel, for `book.notebooks`: how it runs and how a run is stopped.

- `kernel_options()`: what papermill passes to nbclient: the kernel over IPC in a private socket
  folder (`adapgrasp-kernel-<pid>-*` in the temporary folder), killed at once when its notebook
  is done.
- `stoppable(execute)`: papermill runs in a worker thread; SIGINT or SIGTERM land in the main
  thread, which kills the run's kernels, waits for the thread and raises the stop again, so the
  command ends with its one line and nothing half-written.
- `remove_stale_kernel_dirs()`: the socket folders of runs that were killed with SIGKILL.
"""
from __future__ import annotations

import os
import time
from pathlib import Path


STOP_WAIT_S = 30.0   # how long a stop waits for papermill's thread once the kernel is killed


def stoppable(execute):
    """Run `execute(stopping)` (papermill; `stopping` is a threading.Event set when the run is
    stopped) in a worker thread and return its result or raise its error;
    the main thread only waits, so that SIGINT or SIGTERM (the cli's `Terminated`) always lands
    here and never inside papermill's event loop, where it raced with nbclient (which then logged
    "Kernel died while waiting for execute reply" and left an unretrieved DeadKernelError).

    On such a stop (a KeyboardInterrupt while waiting) the kernels this run started are killed
    with their process groups (`_kill_kernels`, again until the thread has ended: one may still
    be starting), the thread is waited for (STOP_WAIT_S at most) with the records its libraries
    log about the dying kernel dropped (`_quiet`), and the stop is raised again: papermill no
    longer writes the temporary copy, so `fileio.atomic_path` removes it and the cli prints its
    one line. A second signal during the stop is ignored: the first decides the exit status."""
    import threading

    done: dict = {}
    stopping = threading.Event()
    finished = threading.Event()   # not Thread.join: a join that a signal interrupts can leave
    started = len(_KERNELS)        # is_alive() False while the thread still runs (Python 3.11)

    def work():
        try:
            done["result"] = execute(stopping)
        except BaseException as exc:   # handed to the main thread
            done["error"] = exc
        finally:
            finished.set()

    threading.Thread(target=work, name="adapgrasp-papermill", daemon=True).start()
    try:
        while not finished.wait(0.2):   # interruptible: a signal's handler runs in this thread
            pass
    except KeyboardInterrupt as stop:
        stopping.set()
        with _quiet():
            deadline = time.monotonic() + STOP_WAIT_S
            while not finished.is_set() and time.monotonic() < deadline:
                try:
                    _kill_kernels(_KERNELS[started:])
                    finished.wait(0.1)
                except KeyboardInterrupt:   # a second signal: the first one is being handled
                    continue
            for km in _KERNELS[started:]:
                import shutil

                shutil.rmtree(km._ipc_dir, ignore_errors=True)   # where the thread never cleaned up
            done.clear()   # the thread's own error (a dead kernel) is the stop's consequence
            drop_interrupted(stop)
        raise
    finally:
        del _KERNELS[started:]
    if "error" in done:
        raise done.pop("error")
    return done.get("result")


def _kill_kernels(managers) -> None:
    """SIGKILL the kernel of each manager with its process group (jupyter_client starts a kernel
    as the leader of a new session, so the group is the kernel and whatever its cells started)."""
    import signal

    for km in managers:
        proc = getattr(getattr(km, "provisioner", None), "process", None)
        if proc is None or proc.poll() is not None:
            continue
        try:
            if os.getpgid(proc.pid) == proc.pid != os.getpgrp():
                os.killpg(proc.pid, signal.SIGKILL)
            else:
                proc.kill()
        except (ProcessLookupError, PermissionError):
            pass


class _DropAll:
    """A logging filter that drops every record (`_quiet`)."""

    def filter(self, record) -> bool:
        return False


QUIET_LOGGERS = ("papermill", "nbclient", "traitlets", "jupyter_client", "asyncio")


def _quiet():
    """While a stopped run ends: drop what papermill, nbclient, jupyter_client (traitlets) and
    asyncio log about the kernel this run has just killed ("Kernel died ...", a task's
    DeadKernelError). Only these loggers, and only during the stop."""
    import contextlib
    import logging

    @contextlib.contextmanager
    def quiet():
        drop = _DropAll()
        loggers = [logging.getLogger(n) for n in QUIET_LOGGERS]
        for lg in loggers:
            lg.addFilter(drop)
        try:
            yield
        finally:
            for lg in loggers:
                lg.removeFilter(drop)

    return quiet()


def drop_interrupted(stop: BaseException) -> None:
    """Free what the interrupted notebook client left (its frames hold a coroutine that will
    never run) now, so that Python's "coroutine ... was never awaited" RuntimeWarning for it is
    not printed after the command's own line; only that warning is ignored, only here."""
    import gc
    import warnings

    stop.__traceback__, stop.__context__ = None, None
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="coroutine .* was never awaited", category=RuntimeWarning)
        gc.collect()


def kernel_options() -> dict:
    """How the chapters' kernel runs (papermill passes these to nbclient's NotebookClient):

    - over IPC (Unix sockets in a private temporary folder, `_ipc_manager_class`, which holds
      the connection file too), not TCP: no other user of the machine can connect to it, and
      ipykernel no longer opens every run with its "running over TCP without encryption ...
      susceptible to eavesdropping" warning; a folder that a SIGKILL left is removed by the next
      run (`remove_stale_kernel_dirs`);
    - `shutdown_kernel="immediate"`: the kernel is killed once its notebook is done. A graceful
      shutdown sent mid-cell made the kernel close its sockets under the running cell and print a
      20-line ZMQError traceback; a kernel whose outputs have all been received has nothing left
      to save. A run stopped by SIGTERM or SIGINT kills its kernel from the main thread
      (`stoppable`)."""
    return {"kernel_manager_class": _ipc_manager_class(), "shutdown_kernel": "immediate"}


KERNEL_DIR_PREFIX = "adapgrasp-kernel-"   # + "<pid of the run>-<random>": a kernel's socket folder


def remove_stale_kernel_dirs(folder=None) -> list[Path]:
    """Remove the kernel socket folders that runs killed with SIGKILL left in `folder` (default:
    the temporary folder, `tempfile.gettempdir()`): exactly `adapgrasp-kernel-<pid>-<random>`,
    a real folder (never through a symlink), owned by this user, whose pid no longer runs.
    Returns the folders removed. A folder of a run still under way is kept."""
    import re
    import shutil
    import stat
    import tempfile

    base = Path(folder) if folder is not None else Path(tempfile.gettempdir())
    name = re.compile(re.escape(KERNEL_DIR_PREFIX) + r"(\d+)-[A-Za-z0-9_]+")
    removed = []
    try:
        entries = list(base.iterdir())
    except OSError:
        return removed
    for d in entries:
        m = name.fullmatch(d.name)
        try:
            st = d.lstat()
        except OSError:
            continue
        if not m or not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid() or _runs(int(m.group(1))):
            continue
        shutil.rmtree(d, ignore_errors=True)
        removed.append(d)
    return removed


def _runs(pid: int) -> bool:
    """Whether a process `pid` exists (one of another user counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


_IPC_CLASS = []
_KERNELS: list = []   # the kernel managers made by the runs under way (`stoppable` kills their kernels)


def _ipc_manager_class():
    """`kernel_options`' kernel manager class (built on first use: jupyter_client is imported only
    when a notebook runs)."""
    if _IPC_CLASS:
        return _IPC_CLASS[0]
    from jupyter_client.manager import AsyncKernelManager

    class _IPC(AsyncKernelManager):
        """An AsyncKernelManager whose kernel listens on Unix sockets in a private folder."""

        def __init__(self, **kwargs):
            import tempfile

            self._ipc_dir = tempfile.mkdtemp(prefix=f"{KERNEL_DIR_PREFIX}{os.getpid()}-")   # mode 0700
            kwargs.setdefault("transport", "ipc")
            kwargs.setdefault("ip", os.path.join(self._ipc_dir, "k"))
            kwargs.setdefault("connection_file", os.path.join(self._ipc_dir, "kernel.json"))   # not $TMPDIR/tmp*.json
            super().__init__(**kwargs)
            _KERNELS.append(self)

        async def _async_cleanup_resources(self, restart: bool = False) -> None:
            await super()._async_cleanup_resources(restart=restart)
            if not restart:
                import shutil

                shutil.rmtree(self._ipc_dir, ignore_errors=True)

        cleanup_resources = _async_cleanup_resources

    _IPC_CLASS.append(_IPC)
    return _IPC
