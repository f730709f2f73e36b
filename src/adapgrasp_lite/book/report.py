"""The reproduction report: every number of both papers beside ours, and a verdict per claim.

`build(profile)` reads the results files the chapters write (`results/<profile>/*.json`) and
returns two lists, nothing typed by hand:

- numbers: one row per number of the papers' tables (and per measured quantity of the
  figures, which print no numbers): paper, ours (mean ± sample std where there are seeds),
  its 95 % interval (`core.intervals`: Wilson for a rate of counted trials or predictions, t for a
  mean of per-prediction errors or of seeds) and how many it counts, ours minus paper, unit, the
  results file and the chapter that explains it;
- claims: one row per claim of the papers, with the rule that decides it, the evidence
  (the numbers the rule compared, with the 95 % interval of each difference) and a verdict:
  "supported" (the interval of the difference excludes zero on the claim's side), "contradicted"
  (it excludes zero on the other side), "inconclusive" (the difference is inside the sampling
  noise), or "not comparable" (our results do not hold the numbers the rule needs).

`write(profile)` stores both as `report.json` and `report.csv` beside the results, with the
provenance of every results file it read (command, commit, checkpoints and their SHA-256).
`adapgrasp report --profile book` runs it; the book's "Reproduction report" page shows it.

Kept as one module (about 440 lines): each claim's rule sits beside the numbers it reads, so a
reader checks a verdict in one file.
"""
from __future__ import annotations

import csv
import hashlib
import io
import json
import math
from pathlib import Path

from adapgrasp_lite.core import intervals as ci
from adapgrasp_lite.core.intervals import CONTRADICTED, INCONCLUSIVE, SUPPORTED
from adapgrasp_lite.training import artifacts, results
from adapgrasp_lite.experiments import clutter, adapgrasp_sim as experiments, reproduce
from adapgrasp_lite.experiments.adapgrasp_trials import count_outcomes
from adapgrasp_lite.util import fileio

NOT_COMPARABLE = "not comparable"
VERDICTS = (SUPPORTED, CONTRADICTED, INCONCLUSIVE, NOT_COMPARABLE)
REPRODUCE_CHAPTER = "08_reproducing_tables"
SIM_CHAPTER = "10_fragile_objects"
SAFETY_CHAPTER = "11_safety_in_clutter"
DN_CHAPTER = "05_grasp_noise_queries"
CSV_COLUMNS = ("kind", "id", "paper_table", "quantity", "method", "paper", "ours", "ours_std", "ours_lo", "ours_hi",
               "n_counted", "n_seeds", "difference", "unit", "verdict", "evidence", "results_file", "chapter")
# The papers' real-robot accuracies are matched "within" this many percentage points; a claim
# stated as a level (Tables IV, safety II) is judged against it.
LEVEL_TOLERANCE = 10.0


# ----------------------------------------------------------------------------------------------
# Reading the results
# ----------------------------------------------------------------------------------------------
def _sources(profile: str) -> dict[str, Path]:
    """{results name: path} of every results file the report reads (whether or not it exists)."""
    r, e = reproduce.results_dir(profile), experiments.results_dir(profile)
    out = {t: r / f"{t}.json" for t in ("table1", "table2", "table3")}
    out.update({t: e / f"{t}.json" for t in ("table4", "table5", "fig5", "fig6", "table5-oracle")})
    out.update({t: clutter.results_path(t, profile) for t in ("safety_table1", "safety_table2")})
    return out


def _load(paths: dict[str, Path]) -> dict[str, dict]:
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


def _named(source: str, fn, *args):
    """`fn(*args)`, with a results file of an unexpected shape reported as one line naming it."""
    from adapgrasp_lite.util import errors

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
        c, pp = t["rows"][key], experiments.PAPER[table][key]
        rows.append(_row(label, "success rate", method, 100.0 * pp["success"] / pp["trials"], c["accuracy"],
                         "%", source, SIM_CHAPTER, interval=ci.wilson(c["success"], c["trials"]),
                         counted=c["trials"]))
        for k in ("unstable", "damaged"):
            if k in pp:
                rows.append(_row(label, f"{k} (of {c['trials']}; paper of {pp['trials']})", method, pp[k], c[k],
                                 "trials", source, SIM_CHAPTER))
    return rows


def _figure_counts(f: dict) -> dict[str, dict]:
    """{column: `count_outcomes` of its trials} over every object of a Fig. 5 / Fig. 6 results dict."""
    return {c: count_outcomes([r for r in f["trials"] if r["label"].split("|", 1)[1] == c]) for c in f["columns"]}


def _figure_rows(f: dict, label: str, source: str) -> list[dict]:
    rows = []
    for col, c in _figure_counts(f).items():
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


# ----------------------------------------------------------------------------------------------
# Claims
# ----------------------------------------------------------------------------------------------
def _claim(cid, paper_name, claim, rule, verdict, evidence, chapter, source):
    assert verdict in VERDICTS
    return {"kind": "claim", "id": cid, "paper": paper_name, "claim": claim, "rule": rule, "verdict": verdict,
            "evidence": evidence, "chapter": chapter, "results_file": source}


def _fmt(v, unit=""):
    return "n/a" if v is None else f"{v:.1f}{unit}"


def _diff_text(d: dict, unit: str = " pts") -> str:
    """'+4.2 pts [-3.1, 11.5]': a difference and its 95 % interval."""
    if d["value"] is None or math.isnan(d["value"]):
        return "n/a"
    iv = "no interval" if math.isnan(d["lo"]) else f"[{d['lo']:+.1f}, {d['hi']:+.1f}]"
    return f"{d['value']:+.1f}{unit} {iv}"


def _ratio_text(d: dict) -> str:
    """'x2.61 [2.21, 3.08]': a ratio and its 95 % interval ('no interval' where it has none)."""
    if d["value"] is None or not math.isfinite(d["value"]):
        return "n/a"
    iv = "no interval" if not math.isfinite(d["lo"]) else f"[{d['lo']:.2f}, {d['hi']:.2f}]"
    return f"x{d['value']:.2f} {iv}"


def _run_counts(row: dict) -> dict:
    runs = row.get("runs") or [{}]
    return {**(runs[0].get("counts") or {}), **(runs[0].get("metrics") or {})}


def _model_difference(a: dict, b: dict, key: str) -> dict:
    """A's metric against B's (Tables I-II rows) with its 95 % interval: for GP A minus B in points
    (Welch over seeds when both have two or more, else Newcombe from the one run's counts); for the
    positive errors FW-MAE / FW-MRE the ratio A / B on the log scale (`intervals.positive_mean_ratio`,
    over seeds or over the correct predictions), "ratio": True, so no bound implies an error < 0."""
    sa, sb = a["ours"][key], b["ours"][key]
    if sa.get("n", 0) >= 2 and sb.get("n", 0) >= 2:
        f = ci.positive_mean_ratio if key in reproduce.MEAN_COUNTS else ci.mean_difference
        return f(sa["mean"], sa["std"], sa["n"], sb["mean"], sb["std"], sb["n"])
    ca, cb = _run_counts(a), _run_counts(b)
    if key in reproduce.RATE_COUNTS:
        k, n = reproduce.RATE_COUNTS[key]
        if None in (ca.get(k), ca.get(n), cb.get(k), cb.get(n)):
            return {"value": math.nan, "lo": math.nan, "hi": math.nan}
        return ci.rate_difference(ca[k], ca[n], cb[k], cb[n])
    sd, nk, f = reproduce.MEAN_COUNTS[key]
    if sa["mean"] is None or sb["mean"] is None or None in (ca.get(sd), cb.get(sd)):
        return {"value": math.nan, "lo": math.nan, "hi": math.nan, "ratio": True}
    return ci.positive_mean_ratio(sa["mean"], ca[sd] * f, ca.get(nk), sb["mean"], cb[sd] * f, cb.get(nk))


def _best_is_adapgrasp(res: dict | None, key: str, lower: bool) -> tuple[str, str]:
    """AdapGraspNet ahead of every other model: each difference's interval excludes zero."""
    if res is None:
        return NOT_COMPARABLE, "no results file"
    rows = {r["method"]: r for r in res["rows"]}
    ours = rows.get("AdapGraspNet")
    others = {m: r for m, r in rows.items() if m != "AdapGraspNet"}
    vals = "; ".join(f"{m} {_fmt(r['ours'][key]['mean'])}" for m, r in rows.items())
    if ours is None or ours["ours"][key]["mean"] is None or not others:
        return NOT_COMPARABLE, vals
    verdicts, ev = [], []
    for m, r in others.items():
        if r["ours"][key]["mean"] is None:   # keeps no (correct) prediction: nothing to be ahead of
            verdicts.append(NOT_COMPARABLE)
            ev.append(f"{m} has no value: not comparable")
            continue
        d = _model_difference(r, ours, key) if lower else _model_difference(ours, r, key)  # > 0: AdapGraspNet ahead
        if d.get("ratio"):   # an error ratio: ahead where its interval is above 1
            ok = all(math.isfinite(d[k]) and d[k] > 0 for k in ("lo", "hi"))
            verdicts.append(ci.verdict(math.log(d["lo"]), math.log(d["hi"])) if ok else INCONCLUSIVE)
            ev.append(f"ahead of {m}: its {key.replace('_', '-').upper()} is {_ratio_text(d)} ours")
            continue
        verdicts.append(ci.verdict(d["lo"], d["hi"]))
        ev.append(f"ahead of {m} by {_diff_text(d, '')}")
    return combine(verdicts), vals + " (" + "; ".join(ev) + ")"


def combine(verdicts) -> str:
    """A claim of several comparisons: contradicted if one is; else not comparable if one is (or
    there are none); else `intervals.combine` (supported if all are, inconclusive otherwise)."""
    v = list(verdicts)
    if CONTRADICTED in v:
        return CONTRADICTED
    if not v or NOT_COMPARABLE in v:
        return NOT_COMPARABLE
    return ci.combine(v)


def _rate_claim(k1, n1, k2, n2, what: str) -> tuple[str, str]:
    """"rate 1 > rate 2" with Newcombe's interval of the difference."""
    d = ci.rate_difference(k1, n1, k2, n2)
    return ci.verdict(d["lo"], d["hi"]), f"{what}: {k1}/{n1} vs {k2}/{n2}, difference {_diff_text(d)}"


def _level_claim(k: int, n: int, floor: float) -> str:
    """"the rate k / n is at least `floor` %": its Wilson interval above or below the floor."""
    lo, hi = ci.wilson(k, n)
    return ci.verdict(lo - floor, hi - floor)


def _dn_claim(t3: dict | None) -> tuple[str, str]:
    """DN ahead at every snapshot on a threshold-free score (`reproduce.comparison_score`: GP at 50 %
    recall, else best F1), by a paired bootstrap interval over the test images of DN minus no-DN
    that excludes zero (`reproduce.arm_comparison`). An arm that predicts nothing at a snapshot makes
    it not comparable (never "behind"); results without per-image counts are not comparable and name
    the command that regenerates them."""
    if t3 is None:
        return NOT_COMPARABLE, "no results file"
    # a snapshot a run did not keep (trained across sessions: reproduce.ablation_metrics) is no evidence
    unkept = [r["epoch"] for r in t3["rows"] if r.get("not_kept")]
    rows = [r for r in t3["rows"] if not r.get("not_kept")]
    regen = reproduce.REGENERATE_TABLE3.format(profile=t3.get("profile", "book"))
    if not rows:
        return NOT_COMPARABLE, f"no snapshot kept by both arms (epochs {unkept} not kept)"
    if any(not (r.get("dn_vs_no_dn") or {}).get("computed") for r in rows):
        return NOT_COMPARABLE, f"per-image scores not computed (the results file predates them); regenerate with `{regen}`"
    score = reproduce.comparison_score(rows)
    name = reproduce.SCORE_NAMES[score]
    ev, verdicts = [], []
    for r in rows:
        c = r["dn_vs_no_dn"]
        empty = [("the DN arm" if a == "dn" else "the arm without DN") for a, v in c["predicts_nothing"].items() if v]
        if empty:
            verdicts.append(NOT_COMPARABLE)
            ev.append(f"epoch {r['epoch']}: {' and '.join(empty)} predicts nothing (not comparable)")
            continue
        x = c["scores"][score]
        pts = {k: math.nan if x[k] is None else 100.0 * x[k] for k in ("value", "lo", "hi")}
        verdicts.append(NOT_COMPARABLE if x["value"] is None else ci.verdict(pts["lo"], pts["hi"]))
        ev.append(f"epoch {r['epoch']}: {name} with {_fmt(None if x['a'] is None else 100 * x['a'])} vs without "
                  f"{_fmt(None if x['b'] is None else 100 * x['b'])}, difference {_diff_text(pts)}")
    boot = next((r["dn_vs_no_dn"] for r in rows if "resamples" in r["dn_vs_no_dn"]), None)
    how = (f" (paired bootstrap over {boot['images']} test images, {boot['resamples']} resamples, seed {boot['seed']})"
           if boot else "")
    skipped = f"; epochs {', '.join(map(str, unkept))} not judged (a snapshot was not kept)" if unkept else ""
    return combine(verdicts), "; ".join(ev) + how + skipped


def _claims(R: dict, src: dict) -> list[dict]:
    A, S = "AdapGrasp", "Safety-optimized strategy"
    out = []
    v, ev = _best_is_adapgrasp(R.get("table1"), "fw_mae", lower=True)
    out.append(_claim("adapgrasp/table1/lowest-fw-mae", A, "AdapGraspNet has the lowest FW-MAE (Table I)",
                      "our AdapGraspNet's FW-MAE is below each other model's: the 95 % interval of their ratio "
                      "(log scale) excludes 1",
                      v, ev, REPRODUCE_CHAPTER, src["table1"]))
    v, ev = _best_is_adapgrasp(R.get("table1"), "fw_mre", lower=True)
    out.append(_claim("adapgrasp/table1/lowest-fw-mre", A, "AdapGraspNet has the lowest FW-MRE (Table I)",
                      "our AdapGraspNet's FW-MRE is below each other model's: the 95 % interval of their ratio "
                      "(log scale) excludes 1",
                      v, ev, REPRODUCE_CHAPTER, src["table1"]))
    v, ev = _best_is_adapgrasp(R.get("table2"), "gp", lower=False)
    out.append(_claim("adapgrasp/table2/highest-gp", A, "AdapGraspNet has the highest grasp precision (Table II)",
                      "our AdapGraspNet's GP at score 0.5 is above each other model's by a 95 % interval that excludes "
                      "zero", v, ev, REPRODUCE_CHAPTER, src["table2"]))
    v, ev = _dn_claim(R.get("table3"))
    out.append(_claim("adapgrasp/table3/dn-speeds-convergence", A,
                      "Grasp noise queries speed convergence (Table III)",
                      "at every epoch snapshot the arm with noise queries has the higher threshold-free score (GP at "
                      "50 % recall; best F1 where an arm does not reach 50 % recall), by a 95 % paired bootstrap "
                      "interval over the test images that excludes zero (an arm that predicts nothing: not "
                      "comparable)", v, ev, DN_CHAPTER,
                      src["table3"]))
    t4 = R.get("table4")
    if t4 is None:
        v, ev = NOT_COMPARABLE, "no results file"
    else:
        verdicts, parts = [], []
        for k, p in experiments.PAPER["table4"].items():
            c, paper = t4["rows"][k], 100.0 * p["success"] / p["trials"]
            verdicts.append(_level_claim(c["success"], c["trials"], paper - LEVEL_TOLERANCE))
            lo, hi = ci.wilson(c["success"], c["trials"])
            parts.append(f"{k}: ours {c['accuracy']:.1f} % [{lo:.1f}, {hi:.1f}] vs paper {paper:.0f} %")
        v, ev = ci.combine(verdicts), "; ".join(parts)
    out.append(_claim("adapgrasp/table4/success-level", A,
                      "Algorithm 1 with AdapGraspNet grasps single and cluttered objects reliably (Table IV: 92 %, 88 %)",
                      f"the 95 % interval of our success rate lies above {LEVEL_TOLERANCE:.0f} points below the paper's "
                      f"(contradicted: below it)", v, ev, SIM_CHAPTER, src["table4"]))
    t5 = R.get("table5")
    if t5 is None:
        v, ev = NOT_COMPARABLE, "no results file"
    else:
        w, wo = t5["rows"]["with"], t5["rows"]["without"]
        v, ev = _rate_claim(w["success"], w["trials"], wo["success"], wo["trials"], "success with vs without FGW & GAW")
        o = R.get("table5-oracle")
        if o is not None:
            ev += (f" (control with the annotation as detector: {o['rows']['with']['accuracy']:.1f} % vs "
                   f"{o['rows']['without']['accuracy']:.1f} %)")
    out.append(_claim("adapgrasp/table5/fgw-gaw-raise-success", A, "FGW & GAW raise the grasp success rate (Table V)",
                      "success with FGW & GAW is above the model trained without them, by a 95 % interval of the "
                      "difference that excludes zero", v, ev, SIM_CHAPTER, src["table5"]))
    f5 = R.get("fig5")
    if f5 is None:
        v, ev = NOT_COMPARABLE, "no results file"
    else:
        c = _figure_counts(f5)
        fgw = [k for k in c if k.endswith(", FGW")]
        others = [k for k in c if k not in fgw]
        if not fgw or not others:
            v, ev = NOT_COMPARABLE, "; ".join(f"{k}: {c[k]['damaged']} of {c[k]['trials']} damaged" for k in c)
        else:
            res = [_rate_claim(c[k]["damaged"], c[k]["trials"], c[fgw[0]]["damaged"], c[fgw[0]]["trials"],
                               f"damaged, {k} vs {fgw[0]}") for k in others]
            v, ev = ci.combine(r[0] for r in res), "; ".join(r[1] for r in res)
    out.append(_claim("adapgrasp/fig5/fgw-prevents-damage", A, "Closing to the FGW spares fragile objects (Fig. 5)",
                      "the compliant gripper closing to FGW damages fewer objects than either gripper without FGW, by "
                      "95 % intervals of the differences that exclude zero", v, ev, SIM_CHAPTER, src["fig5"]))
    f6 = R.get("fig6")
    if f6 is None:
        v, ev = NOT_COMPARABLE, "no results file"
    else:
        c = _figure_counts(f6)
        v, ev = _rate_claim(c["with GAW"]["success"], c["with GAW"]["trials"], c["without GAW"]["success"],
                            c["without GAW"]["trials"], "lifted and held, with vs without GAW")
    out.append(_claim("adapgrasp/fig6/gaw-stabilises", A, "Grasping at high GAW (near the centre of mass) is more stable (Fig. 6)",
                      "more grasps succeed with GAW than without, by a 95 % interval of the difference that excludes "
                      "zero", v, ev, SIM_CHAPTER, src["fig6"]))
    t1 = R.get("safety_table1")
    if t1 is None:
        v1 = v2 = NOT_COMPARABLE
        ev1 = ev2 = "no results file"
    else:
        r1, r2 = [], []
        for n, x in t1["models"].items():
            (a, na), (b, nb) = safety1_counts(x, "gc_r"), safety1_counts(x, "dpgc_r")
            r1.append(_rate_claim(a, na, b, nb, f"{n}, collisions without vs with"))
            (a, na), (b, nb) = safety1_counts(x, "dpg_acc"), safety1_counts(x, "g_acc")
            r2.append(_rate_claim(a, na, b, nb, f"{n}, grasped with vs without"))
        v1, ev1 = ci.combine(r[0] for r in r1), "; ".join(r[1] for r in r1)
        v2, ev2 = ci.combine(r[0] for r in r2), "; ".join(r[1] for r in r2)
    out.append(_claim("safety/table1/dp-cuts-collisions", S, "Depth prioritization cuts collisions (Table I)",
                      "for every detector DPGC-R is below GC-R, by a 95 % interval of the difference that excludes zero",
                      v1, ev1, SAFETY_CHAPTER, src["safety_table1"]))
    out.append(_claim("safety/table1/dp-raises-accuracy", S, "Depth prioritization raises grasp accuracy (Table I)",
                      "for every detector DPG-Acc is above G-Acc, by a 95 % interval of the difference that excludes "
                      "zero", v2, ev2, SAFETY_CHAPTER, src["safety_table1"]))
    t2 = R.get("safety_table2")
    if t2 is None:
        v, ev = NOT_COMPARABLE, "no results file"
    else:
        paper = 10.0 * sum(clutter.PAPER_TABLE2["fpp_r"]) / len(clutter.PAPER_TABLE2["fpp_r"])
        verdicts, parts = [], []
        for n, x in t2["models"].items():
            k, tests = safety2_counts(x, "stopped")
            wrongful, _ = safety2_counts(x, "wrongful_stop")
            verdicts.append(CONTRADICTED if wrongful else _level_claim(k, tests, paper - LEVEL_TOLERANCE))
            lo, hi = ci.wilson(k, tests)
            parts.append(f"{n}: FPP-R {k}/{tests} = {100.0 * k / tests:.1f} % [{lo:.1f}, {hi:.1f}], "
                         f"wrongful stops {wrongful}")
        v, ev = ci.combine(verdicts), "; ".join(parts) + f" (paper FPP-R {paper:.0f} %)"
    out.append(_claim("safety/table2/marker-stops-robot", S, "The marker gate stops the robot (Table II)",
                      f"for every detector the 95 % interval of FPP-R lies above {LEVEL_TOLERANCE:.0f} points below "
                      "the paper's, and the gate never stops without a marker (a wrongful stop contradicts)", v, ev,
                      SAFETY_CHAPTER, src["safety_table2"]))
    return out


# ----------------------------------------------------------------------------------------------
# The report
# ----------------------------------------------------------------------------------------------
def _source(r: dict) -> dict:
    """What the report records of one results file: its command, commit, date, checkpoints and the
    physics fingerprint of the machine that made it (`sim.fingerprint`; None in older files)."""
    prov = r.get("provenance", {})
    return {"command": prov.get("command"), "git_commit": prov.get("git_commit"), "date": prov.get("date"),
            "checkpoints": prov.get("checkpoints", {}), "fingerprint": prov.get("fingerprint")}


def build(profile: str) -> dict:
    """The report of `profile` from its results files: {"numbers", "claims", "sources", "profile"}."""
    paths = _sources(profile)
    return build_from(_load(paths), {k: artifacts.project_relative(p) for k, p in paths.items()}, profile)


def build_from(R: dict, src: dict, profile: str) -> dict:
    """The report of parsed results `R` ({results name as in `_sources`: dict}, any subset) whose
    files are named `src` ({every results name: project-relative path}); `build` reads them from
    disk, `book.citing` passes a committed or regenerated file alone."""
    numbers = []
    for t, label in (("table1", "AdapGrasp Table I"), ("table2", "AdapGrasp Table II"), ("table3", "AdapGrasp Table III")):
        if t in R:
            numbers += _named(src[t], _reproduce_numbers, R[t], label, src[t])
    if "table4" in R:
        numbers += _named(src["table4"], _count_rows, R["table4"], "table4", "AdapGrasp Table IV", src["table4"],
                          {"single": "single object", "multi": "multiple objects"})
    if "table5" in R:
        numbers += _named(src["table5"], _count_rows, R["table5"], "table5", "AdapGrasp Table V", src["table5"],
                          {"without": "without FGW & GAW", "with": "with FGW & GAW"})
    for f, label in (("fig5", "AdapGrasp Fig. 5"), ("fig6", "AdapGrasp Fig. 6")):
        if f in R:
            numbers += _named(src[f], _figure_rows, R[f], label, src[f])
    safety = " or ".join(src[k] for k in ("safety_table1", "safety_table2") if k in R) or "safety"
    numbers += _named(safety, _safety_rows, R.get("safety_table1"), R.get("safety_table2"), src)
    claims = _named(" or ".join(src[k] for k in sorted(R)) or "results", _claims, R, src)
    sources = {src[k]: _named(src[k], _source, r) for k, r in sorted(R.items())}
    return {"profile": profile, "numbers": numbers, "claims": claims, "sources": sources,
            "missing": sorted(src[k] for k in src if k not in R)}


def report_of(rel: str, data: dict, profile: str = "book") -> dict | None:
    """The report of the one results file `rel` (its numbers, and the claims it decides), or None
    for a file the report does not read; a control (`-oracle`) is read as its table. `book.citing`
    compares a regenerated file with the committed one through it."""
    key = rel.rsplit("/", 1)[-1].removesuffix(".json").removesuffix("-oracle")
    src = {k: artifacts.project_relative(p) for k, p in _sources(profile).items()}
    if key not in src:
        return None
    src[key] = rel
    r = build_from({key: data}, src, profile)
    r["claims"] = [c for c in r["claims"] if c["results_file"] == rel]
    return r


# ----------------------------------------------------------------------------------------------
# Rendering (the book page)
# ----------------------------------------------------------------------------------------------
CLAIMS_HEADER = ("Claim", "Paper", "Verdict", "Rule", "Evidence (ours)", "Chapter")
NUMBERS_HEADER = ("Method", "Quantity", "Paper", "Ours", "95 % interval (n)", "Ours − paper", "Unit")


def _link(chapter: str) -> str:
    return f"[{chapter.split('_', 1)[0]}]({chapter}.html)"


def _value(v, std=None) -> str:
    if v is None:
        return "–"
    return f"{v:.2f} ± {std:.2f}" if std is not None else f"{v:.2f}"


def _interval(r: dict) -> str:
    if r.get("ours_lo") is None or r.get("ours_hi") is None:
        return f"n too small ({r['n_counted']})" if r.get("ours") is not None and ci.too_few(r.get("n_counted")) \
            else "–"
    return f"[{r['ours_lo']:.2f}, {r['ours_hi']:.2f}] ({r['n_counted']})"


def claims_markdown(report: dict) -> str:
    """The claims as a Markdown table (one row and one verdict per claim)."""
    rows = [[c["claim"], c["paper"], f"**{c['verdict']}**", c["rule"], c["evidence"], _link(c["chapter"])]
            for c in report["claims"]]
    cited = report.get("citation")   # book.citing: what a reader cites, and this rebuild's line
    head = f"{cited['what']}\n\n{cited['report']}\n\n" if cited else ""
    return head + results.markdown_table(CLAIMS_HEADER, rows)


def tables_of(report: dict) -> list[str]:
    """The paper tables and figures the report has numbers for, in reading order."""
    seen = []
    for r in report["numbers"]:
        if r["paper_table"] not in seen:
            seen.append(r["paper_table"])
    return seen


def numbers_markdown(report: dict, paper_table: str) -> str:
    """The numbers of one paper table or figure as a Markdown table, with where they come from."""
    rows = [r for r in report["numbers"] if r["paper_table"] == paper_table]
    body = results.markdown_table(NUMBERS_HEADER, [
        [r["method"], r["quantity"], _value(r["paper"]), _value(r["ours"], r["ours_std"]), _interval(r),
         _value(r["difference"]), r["unit"]] for r in rows])
    files = sorted({r["results_file"] for r in rows})
    cited = (report.get("citation") or {}).get("files", {})   # book.citing: the line of each file's rebuild
    lines = "".join(f"\n{cited[f]}\n" for f in files if f in cited)
    return (f"**{paper_table}** (from {', '.join(f'`{f}`' for f in files)}; chapter {_link(rows[0]['chapter'])})"
            f"\n\n{body}{lines}")


def sources_markdown(report: dict) -> str:
    """Each results file read, as a Markdown list (a table of these long commands and paths is
    wider than the page, and the theme does not wrap table cells): the file, the commit of the
    code that made it, its command, and the checkpoints it used with their weights' SHA-256
    (first 12)."""
    lines = []
    for f, s in report["sources"].items():
        cks = ", ".join(f"{c} ({h[:12]})" for c, h in sorted(s["checkpoints"].items())) or "none"
        lines.append(f"- **{f}**, commit {(s['git_commit'] or 'unknown')[:12]}, physics fingerprint "
                     f"{_fingerprint(s.get('fingerprint'))}: {s['command'] or '–'}; checkpoints: {cks}")
    return "\n".join(lines) + "\n"


def _fingerprint(f) -> str:
    from adapgrasp_lite.sim import fingerprint

    return fingerprint.describe(f)


def to_csv(report: dict) -> str:
    """numbers and claims as one CSV (CSV_COLUMNS; a claim's text goes in `quantity`)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in report["numbers"]:
        w.writerow({k: ("" if r.get(k) is None else r[k]) for k in CSV_COLUMNS})
    for c in report["claims"]:
        w.writerow({"kind": "claim", "id": c["id"], "paper_table": c["paper"], "quantity": c["claim"],
                    "verdict": c["verdict"], "evidence": c["evidence"], "results_file": c["results_file"],
                    "chapter": c["chapter"]})
    return buf.getvalue()


def write(profile: str, out_dir=None, cite: bool = True) -> dict:
    """Build the report of `profile` and write `report.json` and `report.csv` (atomically).

    Args:
        profile: "smoke" | "book" | "paper".
        out_dir: the folder to write to (default: the profile's results folder).
        cite: in the profile's own folder, return what the book page shows: `book.citing.cited_report`
            (the committed report where this build matches it, and each table's line); it raises
            `citing.CitationError` where a results file moved beyond its intervals on another fingerprint.
    Returns:
        the report dict, with "files" naming what was written (relative to the project).
    """
    report = build(profile)
    out = Path(out_dir) if out_dir is not None else reproduce.results_dir(profile)
    report["provenance"] = results.provenance(f"adapgrasp report --profile {profile}", profile, [])
    text = to_csv(report)
    report["written_by"], report["csv_sha256"] = MARK, hashlib.sha256(text.encode()).hexdigest()
    fileio.write_text(out / "report.csv", text)   # first: report.json vouches for it
    fileio.write_json(out / "report.json", report)
    report["files"] = [artifacts.project_relative(out / n) for n in ("report.json", "report.csv")]
    if cite and out_dir is None:
        from adapgrasp_lite.book import citing

        return citing.cited_report(report, profile, report_of)
    return report


MARK = "adapgrasp-lite report"   # outputs.marker("report")


def check_outputs(out, force: bool = False, flag: str = "--out") -> None:
    """OutputError for an --out folder whose report.json / report.csv this command did not
    write, unless `force` (which names them on stderr). report.json is ours when it carries
    `written_by` MARK; report.csv (CSV has no place for a marker) when that report.json records
    its SHA-256 (`csv_sha256`): a hand-edited CSV is someone's file. `flag`: how the messages
    name the folder ("the default --out" when it is the profile's results folder)."""
    from adapgrasp_lite.util import outputs

    guard = outputs.Guard("report", force=force)
    folder = guard.folder(flag, out, longest_name="report.json")
    js, cs = folder / "report.json", folder / "report.csv"
    ours_json = outputs.made_by(js, MARK, "json")
    guard.file(flag, js, mark=MARK, kind="json")
    try:
        recorded = json.loads(fileio.read_text(js)).get("csv_sha256") if ours_json else None
        ours_csv = recorded is not None and fileio.sha256_file(cs) == recorded
    except (OSError, ValueError, AttributeError):
        ours_csv = False
    fileio.check_output_file(cs)
    guard.existing(flag, cs, ours_csv, "is not the CSV that our report.json beside it records")


def main(args) -> int:
    """`adapgrasp report --profile P [--out DIR] [--force]`: write the report; 1 and one line on
    a bad results file or an --out (given, or the default: the profile's results folder) holding
    report files this command did not write."""
    from adapgrasp_lite.util import errors

    try:
        if args.out is not None:
            check_outputs(args.out, force=getattr(args, "force", False))
        else:
            check_outputs(reproduce.results_dir(args.profile), force=getattr(args, "force", False),
                          flag="the default --out")
        r = write(args.profile, args.out, cite=False)
    except errors.UsageError as exc:
        return errors.fail("report", exc, 2)
    except ValueError as exc:
        return errors.fail("report", exc)
    counts = {v: sum(c["verdict"] == v for c in r["claims"]) for v in VERDICTS}
    print(f"report ({args.profile}): {len(r['numbers'])} numbers, {len(r['claims'])} claims "
          f"({', '.join(f'{n} {v}' for v, n in counts.items())}) -> {', '.join(r['files'])}")
    if r["missing"]:
        print(f"missing results (their numbers and claims are not comparable): {', '.join(r['missing'])}")
    return 0
