"""The reproduction report's claims: one row per claim of the papers, with the rule that decides
it, the evidence (the numbers the rule compared, with the 95 % interval of each difference) and a
verdict: "supported" (the interval of the difference excludes zero on the claim's side),
"contradicted" (it excludes zero on the other side), "inconclusive" (the difference is inside the
sampling noise), or "not comparable" (our results do not hold the numbers the rule needs).

`claims(R, src)` decides every claim from parsed results (as `book.report_numbers.numbers` reads
them); each claim's rule sits beside the numbers it reads, so a reader checks a verdict here.
"""
from __future__ import annotations

import math

from adapgrasp_lite.core import intervals as ci
from adapgrasp_lite.core.intervals import CONTRADICTED, INCONCLUSIVE, SUPPORTED
from adapgrasp_lite.experiments import clutter, reproduce
from adapgrasp_lite.experiments.adapgrasp_tables import PAPER
from adapgrasp_lite.book.report_numbers import (DN_CHAPTER, REPRODUCE_CHAPTER, SAFETY_CHAPTER, SIM_CHAPTER,
                                                figure_counts, safety1_counts, safety2_counts)

NOT_COMPARABLE = "not comparable"
VERDICTS = (SUPPORTED, CONTRADICTED, INCONCLUSIVE, NOT_COMPARABLE)
# The papers' real-robot accuracies are matched "within" this many percentage points; a claim
# stated as a level (Tables IV, safety II) is judged against it.
LEVEL_TOLERANCE = 10.0


def _claim(cid, paper_name, claim, rule, verdict, evidence, chapter, source):
    assert verdict in VERDICTS
    return {"kind": "claim", "id": cid, "paper": paper_name, "claim": claim, "rule": rule, "verdict": verdict,
            "evidence": evidence, "chapter": chapter, "results_file": source}


def _fmt(v, unit=""):
    return "n/a" if v is None else f"{v:.1f}{unit}"


def diff_text(d: dict, unit: str = " pts") -> str:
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
        ev.append(f"ahead of {m} by {diff_text(d, '')}")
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
    return ci.verdict(d["lo"], d["hi"]), f"{what}: {k1}/{n1} vs {k2}/{n2}, difference {diff_text(d)}"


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
                  f"{_fmt(None if x['b'] is None else 100 * x['b'])}, difference {diff_text(pts)}")
    boot = next((r["dn_vs_no_dn"] for r in rows if "resamples" in r["dn_vs_no_dn"]), None)
    how = (f" (paired bootstrap over {boot['images']} test images, {boot['resamples']} resamples, seed {boot['seed']})"
           if boot else "")
    skipped = f"; epochs {', '.join(map(str, unkept))} not judged (a snapshot was not kept)" if unkept else ""
    return combine(verdicts), "; ".join(ev) + how + skipped


def claims(R: dict, src: dict) -> list[dict]:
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
        for k, p in PAPER["table4"].items():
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
        c = figure_counts(f5)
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
        c = figure_counts(f6)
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
