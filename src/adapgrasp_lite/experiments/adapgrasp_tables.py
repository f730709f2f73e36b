"""The AdapGrasp paper's Tables IV and V (`PAPER`), and the Markdown tables of our simulated
Tables IV-V and Figs. 5-6 beside them (each rate with its Wilson 95 % interval).

The results dicts are those `experiments.adapgrasp_sim` writes (`table4`, `table5`, `fig5`, `fig6`).
"""
from __future__ import annotations

import numpy as np

from adapgrasp_lite.core import intervals
from adapgrasp_lite.training import results

PAPER = {
    "table5": {"without": {"unstable": 30, "damaged": 24, "success": 166, "trials": 220},
               "with": {"unstable": 9, "damaged": 2, "success": 209, "trials": 220}},
    "table4": {"single": {"success": 92, "trials": 100}, "multi": {"success": 88, "trials": 100}},
}


def table5_markdown(t: dict) -> str:
    rows = []
    for v, name in (("without", "Without FGW&GAW"), ("with", "With FGW&GAW")):
        c, pp = t["rows"][v], PAPER["table5"][v]
        rows.append([name, c["unstable"], c["damaged"], c["success"], c["no_grasp"],
                     f"{c['accuracy']:.1f} ({c['success']}/{c['trials']})", _interval(c["success"], c["trials"]),
                     f"{100 * pp['success'] / pp['trials']:.1f} ({pp['success']}/{pp['trials']})"])
    return results.markdown_table(["Method", "Unstable", "Damaged", "Success", "No grasp", "Accuracy (%)",
                                   "95 % interval", "Paper (%)"], rows)


def _interval(k: int, n: int) -> str:
    """The Wilson 95 % interval of k / n in percent, 'lo–hi'."""
    lo, hi = intervals.wilson(k, n)
    return f"{lo:.1f}–{hi:.1f}"


def table4_markdown(t: dict) -> str:
    rows = []
    for k, name in (("single", "Single object"), ("multi", "Multiple objects")):
        c, pp = t["rows"][k], PAPER["table4"][k]
        rows.append([name, c["success"], c["trials"] - c["success"], c["damaged"], c["unstable"], c["no_grasp"],
                     f"{c['accuracy']:.1f} ({c['success']}/{c['trials']})", _interval(c["success"], c["trials"]),
                     f"{100 * pp['success'] / pp['trials']:.0f} ({pp['success']}/{pp['trials']})"])
    return results.markdown_table(["Method", "Success", "Failure", "of which damaged", "unstable", "no grasp",
                           "Accuracy (%)", "95 % interval", "Paper (%)"], rows)


def figure_summary(f: dict) -> list:
    """Rows [object, column, outcomes, mean peak force (N), damage limit (N)] for fig5/fig6 results."""
    rows = []
    for obj in f["objects"]:
        for col in f["columns"]:
            rs = [r for r in f["trials"] if r["label"] == f"{obj}|{col}"]
            peaks = [r["sim"]["peak_force"] for r in rs if "sim" in r]
            lim = next((r["sim"]["damage_force"] for r in rs if "sim" in r), float("nan"))
            oc = ", ".join(r["outcome"] for r in rs)
            rows.append([obj, col, oc, float(np.mean(peaks)) if peaks else float("nan"), float(lim)])
    return rows


def figure_markdown(f: dict) -> str:
    return results.markdown_table(["Object", "Column", "Outcome(s)", "Peak force (N)", "Damage limit (N)"], figure_summary(f))
