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


def _start(case: dict, tmp: str, i: int) -> dict:
    """Fork the child of case `i`; returns what `_poll` needs."""
    out_path, err_path = os.path.join(tmp, f"{i}.out"), os.path.join(tmp, f"{i}.err")
    pid = os.fork()
    if pid == 0:
        _child(case["argv"], case.get("cwd"), out_path, err_path)
    return {"case": case, "pid": pid, "out": out_path, "err": err_path,
            "deadline": time.monotonic() + float(case.get("timeout", TIMEOUT_S))}


def _poll(job: dict) -> dict | None:
    """The result of a started case once its child has ended (killed at its deadline), else None."""
    done, status = os.waitpid(job["pid"], os.WNOHANG)
    timed_out = False
    if not done:
        if time.monotonic() <= job["deadline"]:
            return None
        os.kill(job["pid"], signal.SIGKILL)
        status, timed_out = os.waitpid(job["pid"], 0)[1], True
    read = lambda p: Path(p).read_bytes().decode("utf-8", "backslashreplace")
    return {"argv": job["case"]["argv"], "rc": os.waitstatus_to_exitcode(status), "timed_out": timed_out,
            "stdout": read(job["out"]), "stderr": read(job["err"])}


def _run_all(cases: list, tmp: str, jobs: int) -> list[dict]:
    """Every case's result, in the order of `cases`, with at most `jobs` children at a time."""
    results, running, nxt = [None] * len(cases), {}, 0
    while nxt < len(cases) or running:
        while nxt < len(cases) and len(running) < jobs:
            running[nxt] = _start(cases[nxt], tmp, nxt)
            nxt += 1
        for i, job in list(running.items()):
            res = _poll(job)
            if res is not None:
                results[i] = res
                del running[i]
        time.sleep(0.01)
    return results


def main() -> int:
    spec = json.loads(sys.stdin.read())
    cases, jobs = (spec, 1) if isinstance(spec, list) else (spec["cases"], max(1, int(spec["jobs"])))
    import adapgrasp_lite.cli  # noqa: F401  (import once, before forking)
    import adapgrasp_lite.data.datasets  # noqa: F401
    import adapgrasp_lite.training.evaluate  # noqa: F401
    import torch

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        results = _run_all(cases, tmp, jobs)
    sys.stdout.write(json.dumps(results))
    return 0


def run(cases, timeout: float = 300.0, jobs: int = 1) -> list[dict]:
    """Results of `cases` (list of argv lists or case dicts), one dict each: argv, rc (negative:
    the signal that ended it), timed_out, stdout, stderr. `jobs`: children at a time (each one
    thread); more than 1 only for cases that read nothing another case writes."""
    cases = [c if isinstance(c, dict) else {"argv": [str(a) for a in c]} for c in cases]
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}
    env.pop("ADAPGRASP_TRACEBACK", None)
    spec = cases if jobs == 1 else {"cases": cases, "jobs": jobs}
    r = subprocess.run([sys.executable, __file__], input=json.dumps(spec), capture_output=True, text=True,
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
