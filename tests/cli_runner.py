"""Run many `adapgrasp` command lines in child processes of one interpreter (tests only).

    python tests/cli_runner.py < cases.json > results.json

cases: a JSON list of {"argv": [...], "cwd": str or null}. The interpreter imports the package
once, then forks one child per case with stdout and stderr sent to files and a time limit: a
child that crashes reports its signal, one that overruns is killed and reported as timed out.
Forking skips the 2-3 s interpreter and torch start-up of a fresh process per case, while a
signal or a hang still shows as such. `run(cases)` is the helper the tests call.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TIMEOUT_S = 30.0


def _child(argv, cwd, out_path, err_path) -> None:
    out_fd = os.open(out_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    err_fd = os.open(err_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    os.dup2(out_fd, 1)
    os.dup2(err_fd, 2)
    sys.stdout = open(1, "w", encoding="utf-8", closefd=False)
    sys.stderr = open(2, "w", encoding="utf-8", closefd=False)
    rc = 70
    try:
        if cwd:
            os.chdir(cwd)
        from adapgrasp_lite import cli

        rc = cli.main(argv)
    except SystemExit as e:
        rc = e.code if isinstance(e.code, int) else 1
    except BaseException:
        import traceback

        traceback.print_exc()
        rc = 71
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(int(rc or 0))


def _one(case: dict, tmp: str, i: int) -> dict:
    out_path, err_path = os.path.join(tmp, f"{i}.out"), os.path.join(tmp, f"{i}.err")
    pid = os.fork()
    if pid == 0:
        _child(case["argv"], case.get("cwd"), out_path, err_path)
    deadline = time.monotonic() + float(case.get("timeout", TIMEOUT_S))
    status, timed_out = None, False
    while status is None:
        done, st = os.waitpid(pid, os.WNOHANG)
        if done:
            status = st
        elif time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            status, timed_out = os.waitpid(pid, 0)[1], True
        else:
            time.sleep(0.01)
    read = lambda p: Path(p).read_bytes().decode("utf-8", "backslashreplace")
    return {"argv": case["argv"], "rc": os.waitstatus_to_exitcode(status), "timed_out": timed_out,
            "stdout": read(out_path), "stderr": read(err_path)}


def main() -> int:
    cases = json.loads(sys.stdin.read())
    import adapgrasp_lite.cli  # noqa: F401  (import once, before forking)
    import adapgrasp_lite.data.datasets  # noqa: F401
    import adapgrasp_lite.training.evaluate  # noqa: F401
    import torch

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        results = [_one(c, tmp, i) for i, c in enumerate(cases)]
    sys.stdout.write(json.dumps(results))
    return 0


def run(cases, timeout: float = 300.0) -> list[dict]:
    """Results of `cases` (list of argv lists or case dicts), one dict each: argv, rc (negative:
    the signal that ended it), timed_out, stdout, stderr."""
    cases = [c if isinstance(c, dict) else {"argv": [str(a) for a in c]} for c in cases]
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}
    env.pop("ADAPGRASP_TRACEBACK", None)
    r = subprocess.run([sys.executable, __file__], input=json.dumps(cases), capture_output=True, text=True,
                       timeout=timeout, env=env, errors="backslashreplace")
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout)


def assert_clean(res: dict, rcs=(0, 1, 2)) -> None:
    """A case ended by itself with an allowed status, and a failure is one line naming the command."""
    assert not res["timed_out"], f"hung: {res['argv']}"
    assert res["rc"] >= 0, f"killed by signal {-res['rc']}: {res['argv']}"
    assert res["rc"] in rcs, res
    assert "Traceback" not in res["stderr"], res["stderr"][-2000:]
    if res["rc"] != 0:
        lines = [ln for ln in res["stderr"].splitlines() if ln.startswith("adapgrasp ")]
        assert lines, res
        last = res["stderr"].strip().splitlines()[-1]
        assert last.startswith("adapgrasp "), res["stderr"][-2000:]


if __name__ == "__main__":
    sys.exit(main())
