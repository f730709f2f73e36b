"""Readings of the negative results: the paragraph a chapter shows under a result that differs
from the paper's, written from the results it shows, so that it follows the numbers.

Each function takes parsed results (`results/<profile>/*.json`, as the chapters load or cite them)
and returns Markdown. Every claim of a sentence (which is larger, the sign of a difference,
whether its 95 % interval holds zero, which arm is at fault) is computed here, never typed; the
numbers it quotes are those of the page's tables, the results files or the reproduction report
(`tests/test_readings.py` checks both: flipped hand-made results flip the sentences, and every
number quoted on the committed results is one of theirs).

    table5(t5, oracle)            chapter 10, Table V: with vs without FGW & GAW (any number of
                                  arms without them), the control with the annotation as detector
    fig6(f6, oracle)              chapter 10, Fig. 6: with GAW, GAW ignored, without GAW
    reproduce_gaps(tables)        chapter 08, the largest gaps between ours and the paper in Tables I-III
    depth_prioritization(t1)      chapter 11, Safety Table I's depth-prioritization columns, with
                                  the report's verdicts and intervals
    banana(trials, walkthrough)   chapter 09, the banana trials (which slipped, and why)

A chapter shows one with `IPython.display.Markdown(readings.table5(t5, t5o))`.
"""
from __future__ import annotations

import math

from adapgrasp_lite.core import intervals as ci
from adapgrasp_lite.core.intervals import CONTRADICTED, INCONCLUSIVE, SUPPORTED
from adapgrasp_lite.book import report as R
from adapgrasp_lite.book.report_claims import combine, diff_text
from adapgrasp_lite.book.report_numbers import figure_counts, safety1_counts
from adapgrasp_lite.experiments import clutter
from adapgrasp_lite.experiments.adapgrasp_tables import PAPER, figure_summary

# what a verdict says of the paper's direction, in a sentence
DIRECTION = {SUPPORTED: "the paper's direction, beyond the sampling noise",
             CONTRADICTED: "the opposite of the paper's direction, beyond the sampling noise",
             INCONCLUSIVE: "no direction the sampling noise could not produce"}
# settings of two checkpoints that make them one recipe, apart from the lever compared
RECIPE_KEYS = ("profile", "preset", "epochs", "dn", "dataset")


def _diff(d: dict, unit: str = " pts") -> str:
    """'+6.4 pts [-2.7, +15.3]' (the report's format: `report_claims.diff_text`)."""
    return diff_text(d, unit)


def _holds_zero(d: dict) -> str:
    v = ci.verdict(d["lo"], d["hi"])
    return "its 95 % interval holds zero" if v == INCONCLUSIVE else "its 95 % interval excludes zero"


def _compare(a: float, b: float, more: str, less: str, same: str = "as") -> str:
    """`more` where a > b, `less` where a < b, `same` where equal."""
    return more if a > b else less if a < b else same


def _rate(k: int, n: int) -> str:
    return f"{100.0 * k / n:.1f} % ({k}/{n})" if n else "n/a (0 trials)"


# ----------------------------------------------------------------------------------------------
# Chapter 10: Table V
# ----------------------------------------------------------------------------------------------
def recipe_differences(info: dict, a: str, b: str) -> list[str]:
    """'epochs 150 vs 70' for each training setting (RECIPE_KEYS) where arms `a` and `b` of a
    results file's `model_info` differ; [] where they share the recipe (or record nothing)."""
    x, y = info.get(a) or {}, info.get(b) or {}
    out = []
    for k in RECIPE_KEYS:
        if k in x and k in y and x[k] != y[k]:
            out.append(f"{k} {x[k]} vs {y[k]}" if not isinstance(x[k], dict) else f"{k} settings differ")
    return out


def _without_arms(t5: dict) -> list[str]:
    """The arms of a Table V results file without FGW & GAW: every row but "with"."""
    return [k for k in t5["rows"] if k != "with"]


def table5(t5: dict, oracle: dict | None = None) -> str:
    """Chapter 10's reading of Table V: the difference with its interval and verdict against the
    paper's, for each arm without FGW & GAW (today "without"; a later arm of the same recipe
    reads the same way), whether the arms share a recipe, what the outcome counts say (FGW's
    damage, GAW's instability), and, from the control with the annotation as the detector,
    whether the strategy or the detector is at fault."""
    w = t5["rows"]["with"]
    pp = PAPER["table5"]
    paper_w, paper_wo = (100.0 * pp[k]["success"] / pp[k]["trials"] for k in ("with", "without"))
    info = t5.get("model_info") or {}
    parts, verdicts = [], []
    for arm in _without_arms(t5):
        wo = t5["rows"][arm]
        d = ci.rate_difference(w["success"], w["trials"], wo["success"], wo["trials"])
        v = ci.verdict(d["lo"], d["hi"])
        verdicts.append(v)
        name = "without FGW & GAW" if arm == "without" else f"without FGW & GAW ({arm})"
        s = (f"**Table V, read.** With FGW & GAW the detector succeeds in {_rate(w['success'], w['trials'])} of its "
             f"trials, {name} in {_rate(wo['success'], wo['trials'])}: "
             f"{_compare(d['value'], 0, 'more', 'fewer', 'as many')} successes with them, {_diff(d)}, where the "
             f"paper measured {paper_w:.1f} % against {paper_wo:.1f} %. {_holds_zero(d)[0].upper()}{_holds_zero(d)[1:]}: {DIRECTION[v]} "
             f"(the report's verdict: {v}).")
        rec = recipe_differences(info, "with", arm)
        s += (f" The two checkpoints were not trained alike ({'; '.join(rec)}), so the difference mixes the "
              f"recipe with the lever." if rec else
              " Both checkpoints share the recipe (profile, preset, epochs, noise queries, data): only FGW & GAW differ.")
        s += (f" The outcomes say where: damaged {w['damaged']} with against {wo['damaged']} without "
              f"({_compare(w['damaged'], wo['damaged'], 'more', 'fewer', 'as many')} with FGW closing), unstable "
              f"{w['unstable']} against {wo['unstable']} "
              f"({_compare(w['unstable'], wo['unstable'], 'more', 'fewer', 'as many')} with GAW ordering).")
        parts.append(s)
    if oracle is not None:
        ow, owo = oracle["rows"]["with"], oracle["rows"]["without"]
        do = ci.rate_difference(ow["success"], ow["trials"], owo["success"], owo["trials"])
        vo = ci.verdict(do["lo"], do["hi"])
        gap = ci.rate_difference(ow["success"], ow["trials"], w["success"], w["trials"])
        s = (f"With the annotation as the detector the same strategy succeeds in {_rate(ow['success'], ow['trials'])} "
             f"with FGW & GAW and {_rate(owo['success'], owo['trials'])} without: {DIRECTION[vo]}.")
        if vo == SUPPORTED and any(v != SUPPORTED for v in verdicts):
            s += (f" The strategy and the physics do their part, so the detector is at fault: with FGW & GAW the "
                  f"annotation's grasps succeed {_compare(gap['value'], 0, 'more', 'less', 'as')} often than the "
                  f"detector's ({ow['accuracy']:.1f} % against {w['accuracy']:.1f} %, "
                  f"{'beyond' if ci.verdict(gap['lo'], gap['hi']) != INCONCLUSIVE else 'within'} the sampling noise), "
                  f"with unstable {ow['unstable']} in the control against the detector's {w['unstable']}.")
        elif vo != SUPPORTED:
            s += (" The control does not show the paper's direction either, so the strategy, the physics or the "
                  "annotation is at fault, not the detector alone.")
        else:
            s += " The detector reproduces what the control shows."
        parts.append(s)
    return "\n\n".join(parts)


# ----------------------------------------------------------------------------------------------
# Chapter 10: Fig. 6
# ----------------------------------------------------------------------------------------------
def _peaks(f: dict) -> dict:
    """{(object, column): mean peak force (N)} of a Fig. 5/6 results file, as its table shows."""
    return {(r[0], r[1]): r[3] for r in figure_summary(f)}


def _pairs(objs, a: dict, col_a: str, b: dict, col_b: str) -> str:
    """' (banana 1.8 N against 3.8 N, ...)': the mean peak forces of `objs` in two columns."""
    if not objs:
        return ""
    return " (" + ", ".join(f"{o} {a[(o, col_a)]:.1f} N against {b[(o, col_b)]:.1f} N" for o in objs) + ")"


def fig6(f6: dict, oracle: dict | None = None) -> str:
    """Chapter 10's reading of Fig. 6: lifted-and-held with GAW against without (interval,
    verdict), what ordering by GAW does on its own (with GAW against GAW ignored, the same
    model), how hard the grasps with GAW squeeze against those without, and the control."""
    c = figure_counts(f6)
    a, b, g = c["with GAW"], c["without GAW"], c["GAW ignored"]
    d = ci.rate_difference(a["success"], a["trials"], b["success"], b["trials"])
    v = ci.verdict(d["lo"], d["hi"])
    s = (f"**Fig. 6, read.** Lifted and held: {a['success']}/{a['trials']} with GAW against "
         f"{b['success']}/{b['trials']} without, {_diff(d)}; {_holds_zero(d)}: {DIRECTION[v]} (the report's "
         f"verdict: {v}). Ordering by GAW on its own, the same model and closing, holds "
         f"{a['success']}/{a['trials']} against {g['success']}/{g['trials']} in score order: the ordering "
         f"{_compare(a['success'], g['success'], 'helps', 'hurts', 'changes nothing')}.")
    pk = _peaks(f6)
    objs = f6["objects"]
    weaker = [o for o in objs if pk[(o, "with GAW")] < pk[(o, "without GAW")]]
    s += (f" The grasps with GAW close to the predicted FGW, those without to the fixed force: the peak force with "
          f"GAW is below the force-closing one on {len(weaker)} of {len(objs)} objects"
          + _pairs(weaker, pk, "with GAW", pk, "without GAW") + ".")
    if oracle is not None:
        co = figure_counts(oracle)
        oa, ob = co["with GAW"], co["without GAW"]
        do = ci.rate_difference(oa["success"], oa["trials"], ob["success"], ob["trials"])
        vo = ci.verdict(do["lo"], do["hi"])
        po = _peaks(oracle)
        shared = [o for o in objs if (o, "with GAW") in po]   # a control of other objects compares none
        softer = [o for o in shared if pk[(o, "with GAW")] < po[(o, "with GAW")]]
        s += (f" With the annotation as the detector: {oa['success']}/{oa['trials']} with GAW against "
              f"{ob['success']}/{ob['trials']} without: {DIRECTION[vo]}.")
        if vo == SUPPORTED and v != SUPPORTED:
            s += (f" So the figure's shortfall is the detector's: its grasps with GAW squeeze less than the "
                  f"annotation's on {len(softer)} of {len(shared)} objects"
                  + _pairs(softer, pk, "with GAW", po, "with GAW") + ".")
        elif vo != SUPPORTED:
            s += " The control does not show the paper's direction either: the physics or the annotation is at fault."
    return s


# ----------------------------------------------------------------------------------------------
# Chapter 08: the largest gaps of Tables I-III
# ----------------------------------------------------------------------------------------------
def _higher_is_better(quantity: str) -> bool:
    return not quantity.startswith("FW-")


def gaps(tables: dict, profile: str = "book") -> list[dict]:
    """The report's numbers of Tables I-III (`tables`: {"table1": results, ...}, any subset) where
    ours is worse than the paper's, largest first: each row with "factor" (how many times worse:
    paper / ours for GP, ours / paper for an error)."""
    rows = []
    for name, t in tables.items():
        if t is None:
            continue
        r = R.report_of(f"results/{profile}/{name}.json", t, profile) or {}
        for n in r.get("numbers", []):
            p, o = n.get("paper"), n.get("ours")
            if p is None or o is None or p <= 0 or o <= 0:
                continue
            factor = p / o if _higher_is_better(n["quantity"]) else o / p
            if factor > 1.0:
                rows.append({**n, "factor": factor, "table_name": name})
    seen, out = set(), []
    for x in sorted(rows, key=lambda x: -x["factor"]):   # Table III repeats Tables I/II's final checkpoint
        key = (x["method"].split(" with")[0].split(" without")[0], x["quantity"].split(" at paper")[0],
               round(x["ours"], 9), x["paper"])
        if key not in seen:
            seen.add(key)
            out.append(x)
    return out


def _run_counts(t: dict, method: str) -> dict:
    """The counts of the first run behind `method`'s row of a Table I/II results file ({} if none)."""
    for row in t.get("rows", []):
        if row.get("method") == method:
            runs = row.get("runs") or [{}]
            return {**(runs[0].get("counts") or {}), **{"images": runs[0].get("images")}}
    return {}


FEW_CORRECT = 30   # fewer correct predictions than this: an error's interval is wide


def _gap_reason(g: dict, tables: dict, profile: str) -> str:
    t = tables.get(g["table_name"]) or {}
    c = _run_counts(t, g["method"])
    q = g["quantity"]
    if not c.get("n_kept"):
        return ""
    wrong = c["n_kept"] - c["n_correct"]
    if q.startswith("GP"):
        return (f" It keeps {c['n_kept']} predictions at score ≥ 0.5 on the {c.get('images') or 'test'} test images, "
                f"{c['n_correct']} of them correct: {_compare(wrong, c['n_correct'], 'most', 'fewer than half', 'half')} "
                f"of what it keeps misses every label, and it covers {c['n_covered']} of the {c['n_gt']} labelled "
                f"grasps.")
    numbers = (R.report_of(f"results/{profile}/table1.json", t, profile) or {}).get("numbers", []) \
        if g["table_name"] == "table1" else []
    other = next((x for x in numbers if x["method"] == g["method"] and x["quantity"].startswith("FW-")
                  and x["quantity"] != q and x.get("paper") and x.get("ours")), None)
    s = f" The error is measured over its {c['n_correct']} correct predictions only"
    s += (", too few for a narrow interval." if c["n_correct"] < FEW_CORRECT else ".")
    if other is not None:
        of = other["ours"] / other["paper"]
        s += (f" Its {other['quantity']} is {other['ours']:.2f} against the paper's {other['paper']:.2f}: the "
              f"{'relative' if q.startswith('FW-MRE') else 'absolute'} error is "
              f"{_compare(g['factor'], of, 'further', 'less far', 'as far')} from the paper than the "
              f"{'absolute' if q.startswith('FW-MRE') else 'relative'} one"
              + (", so its large errors fall on the narrow grasps." if q.startswith("FW-MRE") and g["factor"] > of
                 else "."))
    return s


def reproduce_gaps(tables: dict, n: int = 3, profile: str = "book") -> str:
    """Chapter 08's reading of Tables I-III: the `n` numbers furthest from the paper's on the bad
    side (`gaps`), each with whether the paper's value lies in our interval and what its counts
    say, then the report's verdicts on the claims these tables decide (the ranking by model)."""
    G = gaps(tables, profile)[:n]
    if not G:
        return "**Tables I–III, read.** No number of ours is worse than the paper's."
    lines = [f"**Tables I–III, read: the {len(G)} largest gaps.** Furthest from the paper, on the bad side:"]
    for i, g in enumerate(G, 1):
        inside = g.get("ours_lo") is not None and g["ours_lo"] <= g["paper"] <= g["ours_hi"]
        iv = "" if g.get("ours_lo") is None else f" [{g['ours_lo']:.1f}, {g['ours_hi']:.1f}]"
        side = "higher" if _higher_is_better(g["quantity"]) else "lower"
        lines.append(f"{i}. {g['paper_table'].replace('AdapGrasp ', '')}, {g['method']}, {g['quantity']}: ours "
                     f"{g['ours']:.2f}{iv} against the paper's {g['paper']:.2f} ({side} is better); the paper's "
                     f"value lies {'inside' if inside else 'outside'} our 95 % interval."
                     + _gap_reason(g, tables, profile))
    claims = []
    for name in ("table1", "table2"):
        t = tables.get(name)
        if t is not None:
            claims += (R.report_of(f"results/{profile}/{name}.json", t, profile) or {}).get("claims", [])
    if claims:
        lines.append("")
        lines.append("The paper's claims on these tables rank the models, whatever the values; the report's verdicts: "
                     + "; ".join(f"{c['claim']}: **{c['verdict']}**" for c in claims) + ".")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------
# Chapter 11: Safety Table I, depth prioritization
# ----------------------------------------------------------------------------------------------
DP_ACCURACY, DP_COLLISIONS = "safety/table1/dp-raises-accuracy", "safety/table1/dp-cuts-collisions"


def _named_rate(name: str, v: float) -> str:
    return f"{name} {v:.1f} %"


def depth_prioritization(t1: dict, profile: str = "book") -> str:
    """Chapter 11's reading of Safety Table I's depth-prioritization columns: per detector, the
    collisions and the grasped objects with against without depth prioritization (Newcombe
    intervals), the report's two verdicts, and what the geometric reference shows of the
    detectors (its G-Acc against theirs, the paper's)."""
    rep = R.report_of(f"results/{profile}/safety_table1.json", t1, profile) or {}
    verdict = {c["id"]: c["verdict"] for c in rep.get("claims", [])}
    paper = {k: 10.0 * sum(v) / len(v) for k, v in clutter.PAPER_TABLE1.items()}
    rows = []
    for name, m in t1["models"].items():
        (a, na), (b, nb) = safety1_counts(m, "gc_r"), safety1_counts(m, "dpgc_r")
        dc = ci.rate_difference(a, na, b, nb)
        (a2, na2), (b2, nb2) = safety1_counts(m, "dpg_acc"), safety1_counts(m, "g_acc")
        da = ci.rate_difference(a2, na2, b2, nb2)
        rows.append((name, dc, da, m["overall"]))
    s = [f"**Safety Table I, read.** The paper's GR-ConvNet collided in {paper['gc_r']:.0f} % of its attempts "
         f"without depth prioritization and {paper['dpgc_r']:.0f} % with it, and grasped {paper['g_acc']:.0f} % of "
         f"the objects without against {paper['dpg_acc']:.0f} % with it."]
    for name, dc, da, o in rows:
        s.append(f"{name}: collisions {o['gc_r']:.1f} % → {o['dpgc_r']:.1f} %, "
                 f"{_compare(dc['value'], 0, 'fewer', 'more', 'as many')} with depth prioritization by "
                 f"{_diff(dc)} ({_holds_zero(dc)}); objects grasped {o['g_acc']:.1f} % → {o['dpg_acc']:.1f} %, "
                 f"{_compare(da['value'], 0, 'more', 'fewer', 'as many')} by {_diff(da)} ({_holds_zero(da)}).")
    cut = [ci.verdict(dc["lo"], dc["hi"]) for _, dc, _, _ in rows]
    raised = [ci.verdict(da["lo"], da["hi"]) for _, _, da, _ in rows]
    s.append(f"The report judges \"depth prioritization cuts collisions\" **{verdict.get(DP_COLLISIONS, combine(cut))}** "
             f"and \"depth prioritization raises grasp accuracy\" **{verdict.get(DP_ACCURACY, combine(raised))}**.")
    # the geometric reference is the detector of the file whose path is clutter's REFERENCE
    ref = next((r for r in rows if t1["models"][r[0]].get("detector") == clutter.REFERENCE), None)
    learned = [r for r in rows if r is not ref]
    if any(v == SUPPORTED for v in cut) and not all(v == SUPPORTED for v in raised):
        s.append("Fewer collisions did not buy grasped objects here: a collision is not what fails most of these "
                 "grasps.")
    if ref is not None and learned:
        below = [r[0] for r in learned if r[3]["g_acc"] < ref[3]["g_acc"]]
        if below:
            s.append(f"The geometric reference, with the same strategy and gripper, grasps {ref[3]['g_acc']:.1f} % "
                     f"without depth prioritization, against "
                     f"{', '.join(_named_rate(r[0], r[3]['g_acc']) for r in learned if r[0] in below)}"
                     f" and the paper's {paper['g_acc']:.0f} %: the learned detectors' grasps fail on their own, so the "
                     f"accuracy column measures the detectors more than the ordering.")
        else:
            s.append(f"The learned detectors grasp at least as well as the geometric reference "
                     f"({ref[3]['g_acc']:.1f} %): the accuracy column measures the ordering, not the detectors.")
    return "\n\n".join(s)


# ----------------------------------------------------------------------------------------------
# Chapter 09: the banana
# ----------------------------------------------------------------------------------------------
def _limit_word(value: float, limit: float) -> str:
    return "above" if value > limit else "below" if value < limit else "at"


LOOSE = 0.8   # a failed grasp holding with less than this share of the weakest hold that held: too loose


def banana(trials: list, walkthrough: dict | None = None) -> str:
    """Chapter 09's reading of its banana grasps: the walk-through's outcome against each limit
    that decides it (`walkthrough`: a `sim.TrialResult.to_dict()`), then, over `trials` (trial
    records as `adapgrasp_trials.run_trial` returns and Table V stores them), which failed and
    why: each slip or drop's hold force against the range of the trials that held (too little
    squeeze where it lies well below them: under LOOSE times the weakest)."""
    from adapgrasp_lite.sim import physics as sim

    out = []
    if walkthrough is not None:
        w = walkthrough
        out.append(f"**The banana, read.** The walk-through's grasp: {w['outcome']} ({w['reason']}). Its peak "
                   f"force, {w['peak_force']:.2f} N, is {_limit_word(w['peak_force'], w['damage_force'])} the "
                   f"damage limit of {w['damage_force']:.2f} N; it slipped {w['slip'] * 1000:.1f} mm, "
                   f"{_limit_word(w['slip'], sim.SLIP_LIMIT)} the limit of {sim.SLIP_LIMIT * 1000:.0f} mm, and turned "
                   f"{w['rotation']:.1f}°, {_limit_word(w['rotation'], sim.ROTATION_LIMIT)} the limit of "
                   f"{sim.ROTATION_LIMIT:.0f}°.")
    done = [r for r in trials if "sim" in r]
    held = [r for r in done if r["outcome"] == "success"]
    failed = [r for r in done if r["outcome"] != "success"]
    if not done:
        return "\n\n".join(out)
    head = "" if out else "**The banana, read.** "
    s = f"{head}Of {len(done)} trials, {len(held)} lifted and held the banana."
    if held:
        lo, hi = min(r["sim"]["hold_force"] for r in held), max(r["sim"]["hold_force"] for r in held)
        s += f" Those that held gripped it with {lo:.2f} to {hi:.2f} N during the hold."
    for r in failed:
        f = r["sim"]["hold_force"]
        s += f" Seed {r['seed']}: {r['outcome']}, {r['sim']['reason']}, gripping with {f:.2f} N"
        if held:
            s += (", well below every trial that held: too little squeeze, the predicted FGW left the banana loose."
                  if f < LOOSE * lo else
                  ", within (or at the edge of) the range of those that held: the squeeze alone does not explain "
                  "it, so the place of the grasp (its distance from the centre of mass) decided it." if f <= hi else
                  ", above every trial that held: not the squeeze, so the place of the grasp decided it.")
        else:
            s += "."
    out.append(s)
    return "\n\n".join(out)
