"""The recipe search: arms against a control, judged at equal CPU-seconds.

A search result (`benchmarks/bench_convergence.py --score-data ...`) holds, per arm (variant), the
threshold-free scores (`evaluate.recipe_scores`) of every kept snapshot on the search set ("eval")
and on the arm's own train images ("train"), each with the CPU-seconds of training up to it:

    points = [{"epoch": int, "cpu_s": float, "eval": {metric: value}, "train": {metric: value}}, ...]

`value_at(points, cpu_s, part, metric)` reads a curve at a CPU budget, `judge(arm, controls, ...)`
gives the search's rule: an arm counts ("beats") when its value at the controls' budget is above
every control seed's value (it beats the control's spread), "loses" when it is below every one, and
is "within the spread" otherwise. `summarize(results, control)` makes the table of a round.

Why at equal CPU-seconds and not at equal epochs: a lever that costs time per step (one-to-many
matching, a bigger head) must pay for it within the same budget (issue 26).
"""
from __future__ import annotations

import math

METRICS = ("gp_at_recall50", "best_f1", "top1")   # threshold-free scores compared, first = the verdict's


def _val(x):
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else float(x)


def value_at(points: list[dict], cpu_s: float, part: str = "eval", metric: str = "gp_at_recall50"):
    """The curve of `metric` in `points[*][part]` read at `cpu_s` CPU-seconds of training.

    Linear between the two snapshots around `cpu_s`; an arm that ended before `cpu_s` (a faster
    one) is read at its last snapshot, never extrapolated; None when the curve has no value there
    (e.g. GP at 50 % recall on a model that never reaches 50 % recall).
    """
    pts = sorted((p for p in points if p.get("cpu_s") is not None), key=lambda p: p["cpu_s"])
    if not pts:
        return None
    if cpu_s >= pts[-1]["cpu_s"]:
        return _val(pts[-1][part].get(metric))
    if cpu_s <= pts[0]["cpu_s"]:
        return _val(pts[0][part].get(metric))
    for a, b in zip(pts, pts[1:]):
        if a["cpu_s"] <= cpu_s <= b["cpu_s"]:
            va, vb = _val(a[part].get(metric)), _val(b[part].get(metric))
            if va is None or vb is None:
                return vb if cpu_s == b["cpu_s"] else None
            t = (cpu_s - a["cpu_s"]) / (b["cpu_s"] - a["cpu_s"])
            return va + t * (vb - va)
    return None  # unreachable: the loop covers [first, last]


def budget(controls: list[list[dict]]) -> float:
    """The CPU-seconds at which arms are compared: the smallest final budget among the control seeds."""
    return min(max(p["cpu_s"] for p in c if p.get("cpu_s") is not None) for c in controls)


def judge(arm: list[dict], controls: list[list[dict]], part: str = "eval", metric: str = "gp_at_recall50") -> dict:
    """Verdict of one arm against the control seeds at the controls' budget.

    Returns {"cpu_s", "value", "control": [per seed], "verdict"} with verdict "beats" (above every
    control seed), "loses" (below every one), "within the spread", or "not comparable" (a value
    missing: the arm or a control has none at that budget, e.g. GP at 50 % recall on a model that
    never reaches 50 % recall).
    """
    if not controls:
        raise ValueError("judge needs at least one control curve")
    at = budget(controls)
    v = value_at(arm, at, part, metric)
    cs = [value_at(c, at, part, metric) for c in controls]
    if v is None or any(c is None for c in cs):
        verdict = "not comparable"
    elif v > max(cs):
        verdict = "beats"
    elif v < min(cs):
        verdict = "loses"
    else:
        verdict = "within the spread"
    return {"cpu_s": round(at, 1), "value": v, "control": cs, "verdict": verdict}


def summarize(results: dict[str, list[list[dict]]], control: str) -> list[dict]:
    """The table of a round: `results` maps an arm name to its curves (one per seed); `control`
    names the control arm. One row per arm and metric part, each seed's value at the controls'
    budget, the train-to-eval gap (generalisation), and the verdict of every seed against the
    control's seeds (an arm with 2 seeds counts only when both beat; "mixed seeds" otherwise)."""
    if control not in results:
        raise KeyError(f"the control arm {control!r} is not among the results ({', '.join(sorted(results))})")
    controls = results[control]
    at = budget(controls)
    rows = []
    for name, curves in results.items():
        row = {"arm": name, "seeds": len(curves), "cpu_s": round(at, 1)}
        for m in METRICS:
            row[m] = [value_at(c, at, "eval", m) for c in curves]
            row["train_" + m] = [value_at(c, at, "train", m) for c in curves]
        ev, tr = row["gp_at_recall50"], row["train_gp_at_recall50"]
        row["gap"] = [None if e is None or t is None else t - e for e, t in zip(ev, tr)]
        if name == control:
            row["verdict"] = "control"
        else:
            row["verdict"] = _verdict(curves, controls)
        rows.append(row)
    return rows


def _verdict(curves, controls) -> str:
    """All seeds' verdict by GP at 50 % recall; where that is not comparable, by best F1 (said so)."""
    for metric, note in (("gp_at_recall50", ""), ("best_f1", " (by best F1)")):
        vs = {judge(c, controls, metric=metric)["verdict"] for c in curves}
        if vs != {"not comparable"} and "not comparable" not in vs:
            return (vs.pop() if len(vs) == 1 else "mixed seeds") + note
    return "not comparable"


def _fmt(vs) -> str:
    return " / ".join("–" if v is None else f"{v:.3f}" for v in vs)


def markdown(rows: list[dict]) -> str:
    """The table of `summarize` as Markdown (values per seed, separated by /)."""
    head = ("| arm | seeds | CPU-s | GP @ 50 % R | best F1 | top-1 | train GP @ 50 % R | gap | verdict |\n"
            "|---|---|---|---|---|---|---|---|---|\n")
    body = "".join(f"| {r['arm']} | {r['seeds']} | {r['cpu_s']:.0f} | {_fmt(r['gp_at_recall50'])} | "
                   f"{_fmt(r['best_f1'])} | {_fmt(r['top1'])} | {_fmt(r['train_gp_at_recall50'])} | "
                   f"{_fmt(r['gap'])} | {r['verdict']} |\n" for r in rows)
    return head + body
