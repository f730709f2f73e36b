"""Process pools whose workers stay quiet: one place for how the package runs work in parallel.

    with workers.pool(n, initializer=_init) as p:      # multiprocessing.Pool, "spawn" by default
        for r in p.imap_unordered(job, items): ...

Each worker, before the caller's initializer,

- ignores SIGINT: Ctrl-C reaches the whole process group, and only the parent should act on it
  (it leaves the `with`, which terminates the pool). Without this every worker printed its own
  KeyboardInterrupt traceback, thousands of lines for a large pool;
- ends on SIGTERM at once, after deleting the temporary file of the write under way
  (`fileio.remove_temporaries`): no traceback, no `.NAME.XXXX` left (`Pool.terminate` sends SIGTERM);
- ends when its parent process ends (`_watch_parent`), so a parent killed with SIGKILL leaves no
  orphans;
- ends quietly on SIGPIPE (`_orphaned`): a worker that finishes a task in the half second
  before its watch sees the parent gone writes its result into a pipe nobody reads, and
  multiprocessing printed that BrokenPipeError as a traceback (the flaky SIGKILL test of issue 27).

`pool` also takes the pool's semaphores off the resource tracker's books once every worker has
opened them (`_settle`): a parent killed with SIGKILL then leaves no named semaphore behind, and the
tracker prints no "leaked semaphore objects" warning (it had cleaned them up and warned).

`cap(workers, flag)` bounds a `--workers` value by the CPU cores (a UsageError naming the flag below 1).
"""
from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
from contextlib import contextmanager

def cores() -> int:
    """The CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def cap(workers, flag: str = "--workers") -> int:
    """`workers` bounded by cores(): UsageError naming `flag` below 1; above the cores, the
    number of cores, with a note on stderr (more processes than cores only add start-up time and
    memory: 1000 workers started 138 processes that wrote nothing in 120 s)."""
    from adapgrasp_lite.util.errors import UsageError

    n = int(workers)
    if n < 1:
        raise UsageError(f"{flag} must be >= 1, got {workers}")
    if n > cores():
        print(f"note: {flag} {workers} is more than the {cores()} CPU core(s) of this machine; using {cores()}",
              file=sys.stderr)
        return cores()
    return n


def _terminate(signum, frame):
    """SIGTERM in a worker: delete the temporary file of the write under way, then end at once.
    `os._exit`, not SystemExit: `Pool.terminate` signals idle workers too, and an exception
    raised inside the pool's own shutdown code is printed as 'Exception ignored ...'."""
    from adapgrasp_lite.util import fileio

    fileio.remove_temporaries()
    os._exit(128 + signum)


def _orphaned(signum, frame):
    """SIGPIPE in a worker: its results pipe has no reader, so the parent is gone (SIGKILL): delete
    the temporary file under way and end, before multiprocessing prints the BrokenPipeError.
    Python runs this handler at the next function call after the failed write, which is before
    the pool's error path or the process's traceback printer can run."""
    from adapgrasp_lite.util import fileio

    fileio.remove_temporaries()
    os._exit(0)


def _watch_parent(interval_s: float = 0.5) -> None:
    """End this worker when its parent process ends, however it ends (SIGKILL included).

    A daemon thread checks every `interval_s` whether the worker was re-parented (its parent
    process id changed: the parent is gone), then removes the temporary file under way and
    exits. Polling the parent id cannot fire early, unlike
    - Linux's `prctl(PR_SET_PDEATHSIG)`, which fires when the parent *thread* that started the
      worker ends (a Jupyter kernel starts pools from threads that end), and
    - waiting on the parent's sentinel pipe, which returns as soon as anything in the worker
      closes that descriptor;
    both killed a worker in the middle of chapter 11's pool, which then waited forever."""
    import threading
    import time

    parent = mp.parent_process()
    if parent is None:
        return
    pid = parent.pid

    def watch():
        while os.getppid() == pid:
            time.sleep(interval_s)
        from adapgrasp_lite.util import fileio

        fileio.remove_temporaries()
        os._exit(0)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def quiet_worker(initializer=None, *args) -> None:
    """The pool initializer: the signal rules of the module docstring, then `initializer(*args)`."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _terminate)
    signal.signal(signal.SIGPIPE, _orphaned)
    _watch_parent()
    if initializer is not None:
        initializer(*args)


def _ready_worker(ready, initializer=None, *args) -> None:
    """`quiet_worker`, after telling the parent through `ready` that this worker runs (and so has
    opened the pool's semaphores, which happens when the worker unpickles its queues)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        ready.send_bytes(b"r")
        ready.close()
    except OSError:
        pass
    quiet_worker(initializer, *args)


SETTLE_TIMEOUT_S = 60.0


def _settle(p, ready, processes: int) -> None:
    """Once all `processes` workers report through `ready`, unlink the pool's named semaphores and
    take them off the resource tracker now (their finalizer, which would do it at exit), so none is
    left for the tracker to clean up and warn about after a SIGKILL. Workers keep their open
    handles. Without every report within SETTLE_TIMEOUT_S the semaphores stay as multiprocessing
    made them (correct, only not quiet on SIGKILL)."""
    import time
    from multiprocessing import synchronize, util

    deadline, seen = time.monotonic() + SETTLE_TIMEOUT_S, 0
    try:
        while seen < processes and ready.poll(max(0.0, deadline - time.monotonic())):
            ready.recv_bytes()
            seen += 1
    except (EOFError, OSError):
        pass
    ready.close()
    if seen < processes:
        return
    names = {getattr(getattr(lock, "_semlock", None), "name", None)
             for q in (getattr(p, "_inqueue", None), getattr(p, "_outqueue", None), getattr(p, "_change_notifier", None))
             for lock in (getattr(q, "_rlock", None), getattr(q, "_wlock", None))} - {None}
    for f in list(getattr(util, "_finalizer_registry", {}).values()):
        if getattr(f, "_callback", None) is synchronize.SemLock._cleanup and f._args and f._args[0] in names:
            f()   # sem_unlink + resource_tracker.unregister, once; the registry forgets it


@contextmanager
def pool(processes: int, initializer=None, initargs=(), context: str = "spawn", **kw):
    """A `multiprocessing.Pool` of quiet workers (`quiet_worker`), terminated on leaving.

    Without `maxtasksperchild` (whose replacement workers open the semaphores by name later) and
    unless forked (forked semaphores are never named), the pool's semaphores are unlinked once the
    workers run (`_settle`)."""
    ctx = mp.get_context(context)
    if context == "fork" or kw.get("maxtasksperchild") is not None:
        with ctx.Pool(processes, initializer=quiet_worker, initargs=(initializer, *initargs), **kw) as p:
            yield p
        return
    ready, tell = ctx.Pipe(duplex=False)
    with ctx.Pool(processes, initializer=_ready_worker, initargs=(tell, initializer, *initargs), **kw) as p:
        tell.close()   # each worker has its own copy of the writing end
        _settle(p, ready, processes)
        yield p
