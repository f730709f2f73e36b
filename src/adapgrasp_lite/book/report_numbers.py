"""The reproduction report's numbers: the results files it reads, and one row per number of the
papers' tables (and per measured quantity of the figures, which print no numbers).

`results_paths(profile)` names the results files (where `experiments.reproduce`, `adapgrasp_sim`
and `clutter` write them), `load_results` parses the ones that exist, and `numbers(R, src)` turns parsed results into
rows: paper, ours (mean ± sample std where there are seeds), its 95 % interval (`core.intervals`:
Wilson for a rate of counted trials or predictions, t for a mean of per-prediction errors or of
seeds) and how many it counts, ours minus paper, unit, the results file and the chapter that
explains it. `named` reports a results file of an unexpected shape as one line naming it.
The claims these numbers decide are `book.report_claims`; `book.report` puts both together.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from adapgrasp_lite.core import intervals as ci
from adapgrasp_lite.training import artifacts
from adapgrasp_lite.experiments import clutter, adapgrasp_sim as experiments, reproduce
from adapgrasp_lite.experiments.adapgrasp_tables import PAPER
from adapgrasp_lite.experiments.adapgrasp_trials import count_outcomes
from adapgrasp_lite.util import errors

REPRODUCE_CHAPTER = "08_reproducing_tables"
SIM_CHAPTER = "10_fragile_objects"
SAFETY_CHAPTER = "11_safety_in_clutter"
DN_CHAPTER = "05_grasp_noise_queries"


def results_paths(profile: str) -> dict[str, Path]:
    """{results name: path} of every results file the report reads (whether or not it exists)."""
    r, e = reproduce.results_dir(profile), experiments.results_dir(profile)
    out = {t: r / f"{t}.json" for t in ("table1", "table2", "table3")}
    out.update({t: e / f"{t}.json" for t in ("table4", "table5", "fig5", "fig6", "table5-oracle")})
    out.update({t: clutter.results_path(t, profile) for t in ("safety_table1", "safety_table2")})
    return out


def load_results(paths: dict[str, Path]) -> dict[str, dict]:
    """The results files that exist, parsed; a file that is not valid JSON is a named error."""
    out = {}
    for name, p in paths.items():
        if p.is_file():
            try:
                out[name] = json.loads(p.read_text())
            except json.JSONDecodeError as exc:
                raise ValueError(f"{artifacts.project_relative(p)}: not valid JSON ({exc})") from exc
            if not isinstance(out[name], dict):
                raise ValueError(f"{artifacts.project_relative(p)}: not a results file (a JSON object), "
                                 f"got a {type(out[name]).__name__}; regenerate it")
    return out


_SHAPE_ERRORS = (KeyError, IndexError, TypeError, AttributeError, ValueError)


def named(source: str, fn, *args):
    """`fn(*args)`, with a results file of an unexpected shape reported as one line naming it."""
    try:
        return fn(*args)
    except _SHAPE_ERRORS as exc:
        raise ValueError(f"{source}: not a results file of the expected shape ({errors.describe(exc)}); "
                         f"regenerate it") from None


def _num(v):
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def _row(paper_table, quantity, method, paper, ours, unit, source, chapter, std=None, n=1, interval=None,
         counted=None):
    """One number. `interval` (lo, hi) is its 95 % interval, `counted` how many trials, predictions
    or seeds the interval rests on."""
    paper, ours = _num(paper), _num(ours)
    lo, hi = interval if interval is not None else (None, None)
    return {"kind": "number", "id": f"{paper_table}/{method}/{quantity}", "paper_table": paper_table,
            "quantity": quantity, "method": method, "paper": paper, "ours": ours, "ours_std": _num(std),
            "ours_lo": _num(lo), "ours_hi": _num(hi), "n_counted": counted,
            "n_seeds": n, "difference": None if paper is None or ours is None else ours - paper, "unit": unit,
            "verdict": "", "results_file": source, "chapter": chapter}


def _reproduce_numbers(res: dict, label: str, source: str) -> list[dict]:
    """Tables I-III of AdapGrasp from a `reproduce` results dict."""
    rows = []
    units = res.get("units", {})
    if res["table"] in ("table1", "table2"):
        for r in res["rows"]:
            for k, ours in r["ours"].items():
                name = reproduce.COLUMNS[k][0] if k in reproduce.COLUMNS else "GP (%) at 50 % recall"
                iv, counted = reproduce.metric_interval(r.get("runs", []), k, ours)
                rows.append(_row(label, name, r["method"], r["paper"].get(k), ours["mean"], units.get(k, "%"), source,
                                 REPRODUCE_CHAPTER, ours.get("std"), ours.get("n", 1), iv, counted))
    else:
        for r in res["rows"]:
            for arm, name in (("no_dn", "without noise queries"), ("dn", "with noise queries")):
                for k, ours in r[arm]["ours"].items():
                    iv, counted = reproduce.metric_interval(r[arm].get("runs", []), k, ours)
                    rows.append(_row(label, f"{reproduce.COLUMNS[k][0]} at paper epoch {r['paper_epoch']} "
                                            f"(ours: {r['epoch']} of {r['epochs']})", f"AdapGraspNet {name}",
                                     r[arm]["paper"].get(k), ours["mean"], units.get(k, "%"), source,
                                     REPRODUCE_CHAPTER, ours.get("std"), ours.get("n", 1), iv, counted))
    return rows


def _count_rows(t: dict, table: str, label: str, source: str, methods: dict) -> list[dict]:
    """Accuracy (and, where the paper gives them, outcome counts) of AdapGrasp Tables IV / V."""
    rows = []
    for key, method in methods.items():
        c, pp = t["rows"][key], PAPER[table][key]
        rows.append(_row(label, "success rate", method, 100.0 * pp["success"] / pp["trials"], c["accuracy"],
                         "%", source, SIM_CHAPTER, interval=ci.wilson(c["success"], c["trials"]),
                         counted=c["trials"]))
        for k in ("unstable", "damaged"):
            if k in pp:
                rows.append(_row(label, f"{k} (of {c['trials']}; paper of {pp['trials']})", method, pp[k], c[k],
                                 "trials", source, SIM_CHAPTER))
    return rows


def figure_counts(f: dict) -> dict[str, dict]:
    """{column: `count_outcomes` of its trials} over every object of a Fig. 5 / Fig. 6 results dict."""
    return {c: count_outcomes([r for r in f["trials"] if r["label"].split("|", 1)[1] == c]) for c in f["columns"]}


def _figure_rows(f: dict, label: str, source: str) -> list[dict]:
    rows = []
    for col, c in figure_counts(f).items():
        for k in ("success", "damaged", "unstable"):
            rows.append(_row(label, f"{k} rate", col, None, 100.0 * c[k] / max(c["trials"], 1), "%", source,
                             SIM_CHAPTER, interval=ci.wilson(c[k], c["trials"]), counted=c["trials"]))
    return rows


SAFETY_T1 = (("gc_r", "GC-R (collision rate)"), ("g_acc", "G-Acc (grasp accuracy)"),
             ("dpgc_r", "DPGC-R (collision rate, depth prioritization)"),
             ("dpg_acc", "DPG-Acc (grasp accuracy, depth prioritization)"))
SAFETY_T2 = (("fpd", "FPD-R (best grasp on the hand, no protection)", "fpd_r"),
             ("fpd_dp", "FPD-R after depth prioritization", None),
             ("stopped", "FPP-R (stopped by the marker)", "fpp_r"),
             ("wrongful_stop", "wrongful stops (no marker)", None))
PAPER_DETECTOR = "GR-CNN-M"  # the paper ran GR-ConvNet; ours is its -M variant


def safety1_counts(m: dict, key: str) -> tuple[int, int]:
    """(k, n) behind a Safety Table I rate: collisions of the attempts (every scene's attempt budget),
    or grasped of the objects."""
    if key in ("gc_r", "dpgc_r"):
        return sum(m[key]), m["attempts"] * len(m[key])
    return sum(m[key]), sum(m["objects"])


def safety2_counts(m: dict, key: str) -> tuple[int, int]:
    """(k, n) behind a Safety Table II rate: tests with the event, of all tests."""
    return sum(m[key]), sum(m["tests"])


def _safety_rows(t1: dict | None, t2: dict | None, sources: dict) -> list[dict]:
    rows = []
    if t1 is not None:
        for name, m in t1["models"].items():
            for k, q in SAFETY_T1:
                paper = 10.0 * sum(clutter.PAPER_TABLE1[k]) / len(clutter.PAPER_TABLE1[k]) if name == PAPER_DETECTOR else None
                kk, n = safety1_counts(m, k)
                rows.append(_row("Safety Table I", q, name, paper, m["overall"][k], "%", sources["safety_table1"],
                                 SAFETY_CHAPTER, interval=ci.wilson(kk, n), counted=n))
    if t2 is not None:
        for name, m in t2["models"].items():
            for k, q, pk in SAFETY_T2:
                # FPD-R is the paper's GR-ConvNet; FPP-R is the strategy's, whatever the detector
                paper = None
                if pk is not None and (pk == "fpp_r" or name == PAPER_DETECTOR):
                    paper = 10.0 * sum(clutter.PAPER_TABLE2[pk]) / len(clutter.PAPER_TABLE2[pk])
                kk, n = safety2_counts(m, k)
                rows.append(_row("Safety Table II", q, name, paper, m["overall"][k], "%", sources["safety_table2"],
                                 SAFETY_CHAPTER, interval=ci.wilson(kk, n), counted=n))
    return rows


def numbers(R: dict, src: dict) -> list[dict]:
    """One row per number that parsed results `R` hold ({results name as in `results_paths`: dict},
    any subset; `src`: {every results name: project-relative path}), in reading order: Tables I-III,
    Tables IV and V, Figs. 5 and 6, then the safety tables."""
    rows = []
    for t, label in (("table1", "AdapGrasp Table I"), ("table2", "AdapGrasp Table II"), ("table3", "AdapGrasp Table III")):
        if t in R:
            rows += named(src[t], _reproduce_numbers, R[t], label, src[t])
    if "table4" in R:
        rows += named(src["table4"], _count_rows, R["table4"], "table4", "AdapGrasp Table IV", src["table4"],
                      {"single": "single object", "multi": "multiple objects"})
    if "table5" in R:
        rows += named(src["table5"], _count_rows, R["table5"], "table5", "AdapGrasp Table V", src["table5"],
                      {"without": "without FGW & GAW", "with": "with FGW & GAW"})
    for f, label in (("fig5", "AdapGrasp Fig. 5"), ("fig6", "AdapGrasp Fig. 6")):
        if f in R:
            rows += named(src[f], _figure_rows, R[f], label, src[f])
    safety = " or ".join(src[k] for k in ("safety_table1", "safety_table2") if k in R) or "safety"
    rows += named(safety, _safety_rows, R.get("safety_table1"), R.get("safety_table2"), src)
    return rows
