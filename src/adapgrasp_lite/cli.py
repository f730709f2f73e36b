"""The `adapgrasp` command line.

Each sub-command imports its implementation lazily so that `adapgrasp --help`
is fast and a command needs only its own dependencies. An implementation is a
function `main(args) -> int` in the module that owns the concept.
"""
from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys


def _call(target: str):
    """`module:function` -> an argparse handler that imports on use."""
    mod, fn = target.split(":")

    def handler(args):
        return getattr(importlib.import_module(f"adapgrasp_lite.{mod}"), fn)(args)

    return handler


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="adapgrasp", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    # --- data ---------------------------------------------------------------
    data = sub.add_parser("data", help="dataset tools").add_subparsers(dest="data_command", required=True)
    c = data.add_parser("check", help="scan an AdapGraspDataset-layout folder and list every problem")
    c.add_argument("path")
    c.set_defaults(func=_call("data.scan:check_main"))
    g = data.add_parser("generate", help="generate the simulated AdapGrasp-Sim dataset")
    g.add_argument("--out", required=True)
    g.add_argument("--images", type=int, default=3000)
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--workers", type=int, default=None)
    g.set_defaults(func=_call("data.synth:generate_main"))
    s = data.add_parser("stats", help="counts and distributions of a dataset")
    s.add_argument("path")
    s.add_argument("--plot", default=None, help="write the distribution figure to this file (.png, .pdf, .svg, .jpg)")
    s.add_argument("--force", action="store_true", help="replace an existing --plot file that is not one of ours")
    s.set_defaults(func=_call("data.synth:stats_main"))

    # --- model --------------------------------------------------------------
    t = sub.add_parser("train", help="train AdapGraspNet or a baseline")
    t.add_argument("--model", default="adapgrasp", choices=["adapgrasp", "ggcnn", "grcnn", "tfgrasp"])
    t.add_argument("--config", default="cpu", help="model preset: cpu | paper")
    t.add_argument("--profile", default="book", help="schedule profile: smoke | book | paper")
    t.add_argument("--data", required=True)
    t.add_argument("--out", required=True)
    t.add_argument("--epochs", type=int, default=None, help="override the profile's epochs")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--resume", action="store_true")
    t.add_argument("--force", action="store_true", help="clear a run folder that holds another run and train anew")
    t.add_argument("--no-dn", action="store_true", help="disable grasp noise queries (ablation)")
    t.add_argument("--no-fgw-gaw", action="store_true", help="train on rectangles only (uniform GAW, FGW = w)")
    t.set_defaults(func=_call("training.train:main"))
    e = sub.add_parser("evaluate", help="GP, recall, FW-MAE, FW-MRE, top-1 of a checkpoint")
    e.add_argument("checkpoint")
    e.add_argument("--data", required=True)
    e.add_argument("--split", default="test", help="train | val | test | unseen")
    e.add_argument("--out", default=None, help="JSON file for the metrics (default RUN/metrics_SPLIT.json; - for stdout)")
    e.add_argument("--force", action="store_true", help="replace an existing --out file that evaluate did not write")
    e.set_defaults(func=_call("training.evaluate:evaluate_main"))
    pr = sub.add_parser("predict", help="grasps for one image")
    pr.add_argument("checkpoint")
    pr.add_argument("image")
    pr.add_argument("--out", default=None, help="JSON file for the grasps (default, or -: stdout)")
    pr.add_argument("--draw", default=None, help="PNG or JPEG file with the grasps drawn on the image")
    pr.add_argument("--threshold", type=float, default=0.5)
    pr.add_argument("--force", action="store_true", help="replace existing --out/--draw files that predict did not write")
    pr.set_defaults(func=_call("training.evaluate:predict_main"))

    # --- reproduction -------------------------------------------------------
    r = sub.add_parser("reproduce", help="reproduce the papers' tables")
    r.add_argument("table", help="table1 | table2 | table3 | all (Tables I-III), or a sim experiment: "
                   "table4 | table5 | fig5 | fig6 | safety-table1 | safety-table2")
    r.add_argument("--profile", default="book")
    r.add_argument("--seeds", type=int, default=1)
    r.set_defaults(func=_call("experiments.reproduce:main"))
    sm = sub.add_parser("sim", help="simulated robot experiments")
    sm.add_argument("experiment", help="table4 | table5 | fig5 | fig6 | safety-table1 | safety-table2")
    sm.add_argument("--model", default=None, help="checkpoint (default: the profile's trained model), "
                    "or 'oracle' to use the scene's own annotation as the detector (control; table4, table5, "
                    "fig5, fig6)")
    sm.add_argument("--profile", default="book")
    sm.add_argument("--trials", type=int, default=None)
    sm.add_argument("--workers", type=int, default=2)
    sm.set_defaults(func=_call("experiments.adapgrasp_sim:main"))

    # --- book ---------------------------------------------------------------
    pp = sub.add_parser("prepare", help="generate the profile's dataset and make every checkpoint the chapters use ready "
                        "(shipped profiles: verify; --train: train what is missing)")
    pp.add_argument("--profile", default="book")
    pp.add_argument("--jobs", type=int, default=2, help="training processes (one torch thread each)")
    pp.add_argument("--train", action="store_true", help="train the runs a shipped profile (book) lacks, "
                    "then slim them for committing; without it a shipped profile's checkpoints are only verified")
    pp.add_argument("--only", nargs="+", default=None, help="run names (adapgrasp, adapgrasp_nodn, "
                    "adapgrasp-nofgwgaw, ggcnn, grcnn, tfgrasp)")
    pp.set_defaults(func=_call("training.artifacts:prepare_main"))
    nb = sub.add_parser("notebooks", help="execute every notebook with papermill into a build folder")
    nb.add_argument("--profile", default="book")
    nb.add_argument("--out", default="build/notebooks")
    nb.add_argument("--only", nargs="+", default=None, help="notebook name stems to run")
    nb.add_argument("--force", action="store_true", help="replace files in --out that notebooks did not write")
    nb.set_defaults(func=_call("book.notebooks:main"))
    rp = sub.add_parser("report", help="the reproduction report: every paper number beside ours and a verdict "
                        "per claim, from the profile's results files, as report.json and report.csv")
    rp.add_argument("--profile", default="book")
    rp.add_argument("--out", default=None, help="folder for report.json and report.csv (default: the results folder)")
    rp.add_argument("--force", action="store_true", help="replace a report.json / report.csv that report did not write")
    rp.set_defaults(func=_call("book.report:main"))
    return p


def _command_name(args) -> str:
    """'data check', 'train', 'sim' ...: the words that name the command in its error lines."""
    sub = getattr(args, "data_command", None)
    return f"{args.command} {sub}" if sub else args.command


def _safe_streams() -> None:
    """Print paths that are not valid UTF-8 (surrogate escapes) with backslashes, not a crash."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.reconfigure(errors="backslashreplace")
        except (AttributeError, ValueError, OSError):
            pass


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like Ctrl-C so that every `finally` and atomic write
    cleans up (no temporary file is left) and the command ends with status 143."""


def _on_sigterm(signum, frame):
    raise Terminated()


def _closed_streams() -> str | None:
    """'standard output' or 'standard error' when that stream is closed (Python sets it None)."""
    if sys.stderr is None:   # nowhere to report: keep the error lines from crashing, drop them
        sys.stderr = open(os.devnull, "w")
    return "standard output" if sys.stdout is None else None


def main(argv=None) -> int:
    """Parse `argv` and run the command; any failure is one line (`errors.fail`), never a traceback.
    SIGINT and SIGTERM end a command with one line and status 130 / 143, cleaning up first."""
    from adapgrasp_lite.util import errors

    closed = _closed_streams()
    args = build_parser().parse_args(argv)
    _safe_streams()
    if argv is None and sys.stdout is not None and not isinstance(sys.stdout, errors.NamedStream):
        sys.stdout = errors.NamedStream(sys.stdout, "standard output")   # the real command line only
    name = _command_name(args)
    if closed:
        return errors.fail(name, f"{closed} is closed; redirect it (e.g. > /dev/null) to run the command")
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if _main_thread() else None
    try:
        rc = args.func(args)
        if isinstance(sys.stdout, errors.NamedStream):
            sys.stdout.flush()   # what is still buffered: Python's own flush at exit would fail unnamed
    except Terminated:
        return errors.fail(name, "terminated (SIGTERM); nothing half-written is left: run it again to go on", 143)
    except KeyboardInterrupt:
        return errors.fail(name, "interrupted; nothing half-written is left: run it again to go on", 130)
    except SystemExit:
        raise
    except Exception as e:  # the last net: one line naming what failed (ADAPGRASP_TRACEBACK=1 to see more)
        if errors.traceback_wanted():
            raise
        return errors.fail(name, e, 2 if isinstance(e, errors.UsageError) else 1)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        if isinstance(sys.stdout, errors.NamedStream) and sys.stdout.failed:
            sys.stdout.silence()
    return int(rc or 0)


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


if __name__ == "__main__":
    sys.exit(main())
