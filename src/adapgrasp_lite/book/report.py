"""The reproduction report: every number of both papers beside ours, and a verdict per claim.

`build(profile)` reads the results files the chapters write (`results/<profile>/*.json`) and
returns two lists, nothing typed by hand:

- numbers: one row per number of the papers' tables (and per measured quantity of the
  figures, which print no numbers): paper, ours (mean ± sample std where there are seeds),
  ours minus paper, unit, the results file and the chapter that explains it;
- claims: one row per claim of the papers, with the rule that decides it, the evidence
  (the numbers the rule compared) and a verdict: "supported", "not supported", or
  "not comparable" (our results do not hold the numbers the rule needs).

`write(profile)` stores both as `report.json` and `report.csv` beside the results, with the
provenance of every results file it read (command, commit, checkpoints and their SHA-256).
`adapgrasp report --profile book` runs it; the book's "Reproduction report" page shows it.

Kept as one module (about 440 lines): each claim's rule sits beside the numbers it reads, so a
reader checks a verdict in one file.
"""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

from adapgrasp_lite.training import artifacts, results
from adapgrasp_lite.experiments import clutter, adapgrasp_sim as experiments, reproduce
from adapgrasp_lite.experiments.adapgrasp_trials import count_outcomes
from adapgrasp_lite.util import fileio

SUPPORTED, NOT_SUPPORTED, NOT_COMPARABLE = "supported", "not supported", "not comparable"
VERDICTS = (SUPPORTED, NOT_SUPPORTED, NOT_COMPARABLE)
REPRODUCE_CHAPTER = "08_reproducing_tables"
SIM_CHAPTER = "10_fragile_objects"
SAFETY_CHAPTER = "11_safety_in_clutter"
DN_CHAPTER = "05_grasp_noise_queries"
CSV_COLUMNS = ("kind", "id", "paper_table", "quantity", "method", "paper", "ours", "ours_std", "n_seeds",
               "difference", "unit", "verdict", "results_file", "chapter")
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
    return out


def _num(v):
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def _row(paper_table, quantity, method, paper, ours, unit, source, chapter, std=None, n=1):
    paper, ours = _num(paper), _num(ours)
    return {"kind": "number", "id": f"{paper_table}/{method}/{quantity}", "paper_table": paper_table,
            "quantity": quantity, "method": method, "paper": paper, "ours": ours, "ours_std": _num(std),
            "n_seeds": n, "difference": None if paper is None or ours is None else ours - paper, "unit": unit,
            "verdict": "", "results_file": source, "chapter": chapter}


# ----------------------------------------------------------------------------------------------
# Numbers, table by table
# ----------------------------------------------------------------------------------------------
def _reproduce_numbers(res: dict, label: str, source: str) -> list[dict]:
    """Tables I-III of AdapGrasp from a `reproduce` results dict."""
    rows = []
    units = res.get("units", {})
    if res["table"] in ("table1", "table2"):
        for r in res["rows"]:
            for k, ours in r["ours"].items():
                name = reproduce.COLUMNS[k][0] if k in reproduce.COLUMNS else "GP (%) at 50 % recall"
                rows.append(_row(label, name, r["method"], r["paper"].get(k), ours["mean"], units.get(k, "%"), source,
                                 REPRODUCE_CHAPTER, ours.get("std"), ours.get("n", 1)))
    else:
        for r in res["rows"]:
            for arm, name in (("no_dn", "without noise queries"), ("dn", "with noise queries")):
                for k, ours in r[arm]["ours"].items():
                    rows.append(_row(label, f"{reproduce.COLUMNS[k][0]} at paper epoch {r['paper_epoch']} "
                                            f"(ours: {r['epoch']} of {r['epochs']})", f"AdapGraspNet {name}",
                                     r[arm]["paper"].get(k), ours["mean"], units.get(k, "%"), source,
                                     REPRODUCE_CHAPTER, ours.get("std"), ours.get("n", 1)))
    return rows


def _count_rows(t: dict, table: str, label: str, source: str, methods: dict) -> list[dict]:
    """Accuracy (and, where the paper gives them, outcome counts) of AdapGrasp Tables IV / V."""
    rows = []
    for key, method in methods.items():
        c, pp = t["rows"][key], experiments.PAPER[table][key]
        rows.append(_row(label, "success rate", method, 100.0 * pp["success"] / pp["trials"], c["accuracy"],
                         "%", source, SIM_CHAPTER))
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
            rows.append(_row(label, f"{k} (of {c['trials']} trials)", col, None, c[k], "trials", source, SIM_CHAPTER))
    return rows


SAFETY_T1 = (("gc_r", "GC-R (collision rate)"), ("g_acc", "G-Acc (grasp accuracy)"),
             ("dpgc_r", "DPGC-R (collision rate, depth prioritization)"),
             ("dpg_acc", "DPG-Acc (grasp accuracy, depth prioritization)"))
SAFETY_T2 = (("fpd", "FPD-R (best grasp on the hand, no protection)", "fpd_r"),
             ("fpd_dp", "FPD-R after depth prioritization", None),
             ("stopped", "FPP-R (stopped by the marker)", "fpp_r"),
             ("wrongful_stop", "wrongful stops (no marker)", None))
PAPER_DETECTOR = "GR-CNN-M"  # the paper ran GR-ConvNet; ours is its -M variant


def _safety_rows(t1: dict | None, t2: dict | None, sources: dict) -> list[dict]:
    rows = []
    if t1 is not None:
        for name, m in t1["models"].items():
            for k, q in SAFETY_T1:
                paper = 10.0 * sum(clutter.PAPER_TABLE1[k]) / len(clutter.PAPER_TABLE1[k]) if name == PAPER_DETECTOR else None
                rows.append(_row("Safety Table I", q, name, paper, m["overall"][k], "%", sources["safety_table1"],
                                 SAFETY_CHAPTER))
    if t2 is not None:
        for name, m in t2["models"].items():
            for k, q, pk in SAFETY_T2:
                # FPD-R is the paper's GR-ConvNet; FPP-R is the strategy's, whatever the detector
                paper = None
                if pk is not None and (pk == "fpp_r" or name == PAPER_DETECTOR):
                    paper = 10.0 * sum(clutter.PAPER_TABLE2[pk]) / len(clutter.PAPER_TABLE2[pk])
                rows.append(_row("Safety Table II", q, name, paper, m["overall"][k], "%", sources["safety_table2"],
                                 SAFETY_CHAPTER))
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


def _best_is_adapgrasp(res: dict | None, key: str, lower: bool) -> tuple[str, str]:
    if res is None:
        return NOT_COMPARABLE, "no results file"
    vals = {r["method"]: r["ours"][key]["mean"] for r in res["rows"]}
    known = {m: v for m, v in vals.items() if v is not None}
    if "AdapGraspNet" not in known or len(known) < 2:
        return NOT_COMPARABLE, "; ".join(f"{m} {_fmt(v)}" for m, v in vals.items())
    best = (min if lower else max)(known, key=known.get)
    return (SUPPORTED if best == "AdapGraspNet" else NOT_SUPPORTED), "; ".join(f"{m} {_fmt(v)}" for m, v in vals.items())


def _dn_claim(t3: dict | None) -> tuple[str, str]:
    """DN ahead at every snapshot: higher GP, where the arm without DN keeps no prediction counting
    as behind (its GP is undefined because it predicts nothing above the threshold)."""
    if t3 is None:
        return NOT_COMPARABLE, "no results file"
    ev, ahead, compared = [], 0, 0
    for r in t3["rows"]:
        dn, no = r["dn"]["ours"]["gp"]["mean"], r["no_dn"]["ours"]["gp"]["mean"]
        top1 = [reproduce.summarize([run["metrics"]["top1"] for run in r[arm].get("runs", [])
                                     if run["metrics"].get("top1") is not None])["mean"] for arm in ("dn", "no_dn")]
        ev.append(f"epoch {r['epoch']}: GP with {_fmt(dn)} vs without {_fmt(no)}, top-1 "
                  f"{_fmt(None if top1[0] is None else 100 * top1[0])} vs {_fmt(None if top1[1] is None else 100 * top1[1])}")
        if dn is None and no is None:
            continue
        compared += 1
        ahead += dn is not None and (no is None or dn > no)
    if compared == 0:
        return NOT_COMPARABLE, "; ".join(ev)
    return (SUPPORTED if ahead == compared else NOT_SUPPORTED), "; ".join(ev)


def _claims(R: dict, src: dict) -> list[dict]:
    A, S = "AdapGrasp", "Safety-optimized strategy"
    out = []
    v, ev = _best_is_adapgrasp(R.get("table1"), "fw_mae", lower=True)
    out.append(_claim("adapgrasp/table1/lowest-fw-mae", A, "AdapGraspNet has the lowest FW-MAE (Table I)",
                      "our AdapGraspNet's FW-MAE is the lowest of the four models", v, ev, REPRODUCE_CHAPTER, src["table1"]))
    v, ev = _best_is_adapgrasp(R.get("table1"), "fw_mre", lower=True)
    out.append(_claim("adapgrasp/table1/lowest-fw-mre", A, "AdapGraspNet has the lowest FW-MRE (Table I)",
                      "our AdapGraspNet's FW-MRE is the lowest of the four models", v, ev, REPRODUCE_CHAPTER, src["table1"]))
    v, ev = _best_is_adapgrasp(R.get("table2"), "gp", lower=False)
    out.append(_claim("adapgrasp/table2/highest-gp", A, "AdapGraspNet has the highest grasp precision (Table II)",
                      "our AdapGraspNet's GP at score 0.5 is the highest of the four models", v, ev, REPRODUCE_CHAPTER,
                      src["table2"]))
    v, ev = _dn_claim(R.get("table3"))
    out.append(_claim("adapgrasp/table3/dn-speeds-convergence", A,
                      "Grasp noise queries speed convergence (Table III)",
                      "at every epoch snapshot the arm with noise queries has the higher GP (an arm that keeps "
                      "no prediction counts as behind)", v, ev, DN_CHAPTER, src["table3"]))
    t4 = R.get("table4")
    if t4 is None:
        v, ev = NOT_COMPARABLE, "no results file"
    else:
        gaps = {k: t4["rows"][k]["accuracy"] - 100.0 * p["success"] / p["trials"] for k, p in experiments.PAPER["table4"].items()}
        v = SUPPORTED if all(g >= -LEVEL_TOLERANCE for g in gaps.values()) else NOT_SUPPORTED
        ev = "; ".join(f"{k}: ours {t4['rows'][k]['accuracy']:.1f} % vs paper "
                       f"{100.0 * experiments.PAPER['table4'][k]['success'] / experiments.PAPER['table4'][k]['trials']:.0f} %"
                       for k in gaps)
    out.append(_claim("adapgrasp/table4/success-level", A,
                      "Algorithm 1 with AdapGraspNet grasps single and cluttered objects reliably (Table IV: 92 %, 88 %)",
                      f"our success rates are at most {LEVEL_TOLERANCE:.0f} points below the paper's", v, ev, SIM_CHAPTER,
                      src["table4"]))
    t5 = R.get("table5")
    if t5 is None:
        v, ev = NOT_COMPARABLE, "no results file"
    else:
        w, wo = t5["rows"]["with"]["accuracy"], t5["rows"]["without"]["accuracy"]
        v = SUPPORTED if w > wo else NOT_SUPPORTED
        ev = f"with FGW & GAW {w:.1f} % vs without {wo:.1f} %"
        o = R.get("table5-oracle")
        if o is not None:
            ev += (f" (control with the annotation as detector: {o['rows']['with']['accuracy']:.1f} % vs "
                   f"{o['rows']['without']['accuracy']:.1f} %)")
    out.append(_claim("adapgrasp/table5/fgw-gaw-raise-success", A, "FGW & GAW raise the grasp success rate (Table V)",
                      "success with FGW & GAW is higher than with the model trained without them", v, ev, SIM_CHAPTER,
                      src["table5"]))
    f5 = R.get("fig5")
    if f5 is None:
        v, ev = NOT_COMPARABLE, "no results file"
    else:
        c = _figure_counts(f5)
        fgw = [k for k in c if k.endswith(", FGW")]
        others = [k for k in c if k not in fgw]
        v = (SUPPORTED if fgw and all(c[fgw[0]]["damaged"] < c[k]["damaged"] for k in others) else NOT_SUPPORTED)
        ev = "; ".join(f"{k}: {c[k]['damaged']} of {c[k]['trials']} damaged" for k in c)
    out.append(_claim("adapgrasp/fig5/fgw-prevents-damage", A, "Closing to the FGW spares fragile objects (Fig. 5)",
                      "the compliant gripper closing to FGW damages fewer objects than either gripper without FGW", v, ev,
                      SIM_CHAPTER, src["fig5"]))
    f6 = R.get("fig6")
    if f6 is None:
        v, ev = NOT_COMPARABLE, "no results file"
    else:
        c = _figure_counts(f6)
        v = SUPPORTED if c["with GAW"]["success"] > c["without GAW"]["success"] else NOT_SUPPORTED
        ev = "; ".join(f"{k}: {c[k]['success']} of {c[k]['trials']} lifted and held" for k in c)
    out.append(_claim("adapgrasp/fig6/gaw-stabilises", A, "Grasping at high GAW (near the centre of mass) is more stable (Fig. 6)",
                      "more grasps succeed with GAW than without", v, ev, SIM_CHAPTER, src["fig6"]))
    t1 = R.get("safety_table1")
    if t1 is None:
        v1 = v2 = NOT_COMPARABLE
        ev1 = ev2 = "no results file"
    else:
        m = t1["models"]
        v1 = SUPPORTED if all(x["overall"]["dpgc_r"] < x["overall"]["gc_r"] for x in m.values()) else NOT_SUPPORTED
        ev1 = "; ".join(f"{n}: {x['overall']['gc_r']:.1f} -> {x['overall']['dpgc_r']:.1f} %" for n, x in m.items())
        v2 = SUPPORTED if all(x["overall"]["dpg_acc"] > x["overall"]["g_acc"] for x in m.values()) else NOT_SUPPORTED
        ev2 = "; ".join(f"{n}: {x['overall']['g_acc']:.1f} -> {x['overall']['dpg_acc']:.1f} %" for n, x in m.items())
    out.append(_claim("safety/table1/dp-cuts-collisions", S, "Depth prioritization cuts collisions (Table I)",
                      "DPGC-R is below GC-R for every detector", v1, ev1, SAFETY_CHAPTER, src["safety_table1"]))
    out.append(_claim("safety/table1/dp-raises-accuracy", S, "Depth prioritization raises grasp accuracy (Table I)",
                      "DPG-Acc is above G-Acc for every detector", v2, ev2, SAFETY_CHAPTER, src["safety_table1"]))
    t2 = R.get("safety_table2")
    if t2 is None:
        v, ev = NOT_COMPARABLE, "no results file"
    else:
        paper = 10.0 * sum(clutter.PAPER_TABLE2["fpp_r"]) / len(clutter.PAPER_TABLE2["fpp_r"])
        m = t2["models"]
        ok = all(x["overall"]["stopped"] >= paper - LEVEL_TOLERANCE and x["overall"]["wrongful_stop"] == 0
                 for x in m.values())
        v = SUPPORTED if ok else NOT_SUPPORTED
        ev = "; ".join(f"{n}: FPP-R {x['overall']['stopped']:.1f} %, wrongful stops {x['overall']['wrongful_stop']:.1f} %"
                       for n, x in m.items()) + f" (paper FPP-R {paper:.0f} %)"
    out.append(_claim("safety/table2/marker-stops-robot", S, "The marker gate stops the robot (Table II)",
                      f"for every detector FPP-R is at most {LEVEL_TOLERANCE:.0f} points below the paper's and the gate "
                      "never stops without a marker", v, ev, SAFETY_CHAPTER, src["safety_table2"]))
    return out


# ----------------------------------------------------------------------------------------------
# The report
# ----------------------------------------------------------------------------------------------
def build(profile: str) -> dict:
    """The report of `profile` from its results files: {"numbers", "claims", "sources", "profile"}."""
    paths = _sources(profile)
    R = _load(paths)
    src = {k: artifacts.project_relative(p) for k, p in paths.items()}
    numbers = []
    for t, label in (("table1", "AdapGrasp Table I"), ("table2", "AdapGrasp Table II"), ("table3", "AdapGrasp Table III")):
        if t in R:
            numbers += _reproduce_numbers(R[t], label, src[t])
    if "table4" in R:
        numbers += _count_rows(R["table4"], "table4", "AdapGrasp Table IV", src["table4"],
                               {"single": "single object", "multi": "multiple objects"})
    if "table5" in R:
        numbers += _count_rows(R["table5"], "table5", "AdapGrasp Table V", src["table5"],
                               {"without": "without FGW & GAW", "with": "with FGW & GAW"})
    for f, label in (("fig5", "AdapGrasp Fig. 5"), ("fig6", "AdapGrasp Fig. 6")):
        if f in R:
            numbers += _figure_rows(R[f], label, src[f])
    numbers += _safety_rows(R.get("safety_table1"), R.get("safety_table2"), src)
    sources = {src[k]: {"command": r.get("provenance", {}).get("command"),
                        "git_commit": r.get("provenance", {}).get("git_commit"),
                        "date": r.get("provenance", {}).get("date"),
                        "checkpoints": r.get("provenance", {}).get("checkpoints", {})} for k, r in sorted(R.items())}
    return {"profile": profile, "numbers": numbers, "claims": _claims(R, src), "sources": sources,
            "missing": sorted(src[k] for k in paths if k not in R)}


# ----------------------------------------------------------------------------------------------
# Rendering (the book page)
# ----------------------------------------------------------------------------------------------
CLAIMS_HEADER = ("Claim", "Paper", "Verdict", "Rule", "Evidence (ours)", "Chapter")
NUMBERS_HEADER = ("Method", "Quantity", "Paper", "Ours", "Ours − paper", "Unit")


def _link(chapter: str) -> str:
    return f"[{chapter.split('_', 1)[0]}]({chapter}.html)"


def _value(v, std=None) -> str:
    if v is None:
        return "–"
    return f"{v:.2f} ± {std:.2f}" if std is not None else f"{v:.2f}"


def claims_markdown(report: dict) -> str:
    """The claims as a Markdown table (one row and one verdict per claim)."""
    rows = [[c["claim"], c["paper"], f"**{c['verdict']}**", c["rule"], c["evidence"], _link(c["chapter"])]
            for c in report["claims"]]
    return results.markdown_table(CLAIMS_HEADER, rows)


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
        [r["method"], r["quantity"], _value(r["paper"]), _value(r["ours"], r["ours_std"]),
         _value(r["difference"]), r["unit"]] for r in rows])
    files = sorted({r["results_file"] for r in rows})
    return (f"**{paper_table}** (from {', '.join(f'`{f}`' for f in files)}; chapter {_link(rows[0]['chapter'])})"
            f"\n\n{body}")


def sources_markdown(report: dict) -> str:
    """Each results file read: the command, the commit of the code that made it, its checkpoints."""
    rows = []
    for f, s in report["sources"].items():
        cks = ", ".join(f"`{c}` ({h[:12]})" for c, h in sorted(s["checkpoints"].items())) or "–"
        rows.append([f"`{f}`", f"`{s['command']}`", f"`{(s['git_commit'] or 'unknown')[:12]}`", cks])
    return results.markdown_table(["Results file", "Command", "Commit", "Checkpoints (SHA-256, first 12)"], rows)


def to_csv(report: dict) -> str:
    """numbers and claims as one CSV (CSV_COLUMNS; a claim's text goes in `quantity`)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in report["numbers"]:
        w.writerow({k: ("" if r.get(k) is None else r[k]) for k in CSV_COLUMNS})
    for c in report["claims"]:
        w.writerow({"kind": "claim", "id": c["id"], "paper_table": c["paper"], "quantity": c["claim"],
                    "verdict": c["verdict"], "results_file": c["results_file"], "chapter": c["chapter"]})
    return buf.getvalue()


def write(profile: str, out_dir=None) -> dict:
    """Build the report of `profile` and write `report.json` and `report.csv` (atomically).

    Args:
        profile: "smoke" | "book" | "paper".
        out_dir: the folder to write to (default: the profile's results folder).
    Returns:
        the report dict, with "files" naming what was written (relative to the project).
    """
    report = build(profile)
    out = Path(out_dir) if out_dir is not None else reproduce.results_dir(profile)
    report["provenance"] = results.provenance(f"adapgrasp report --profile {profile}", profile, [])
    fileio.write_json(out / "report.json", report)
    fileio.write_text(out / "report.csv", to_csv(report))
    report["files"] = [artifacts.project_relative(out / n) for n in ("report.json", "report.csv")]
    return report


def main(args) -> int:
    """`adapgrasp report --profile P [--out DIR]`: write the report; 1 and one line on a bad results file."""
    import sys

    try:
        r = write(args.profile, args.out)
    except ValueError as exc:
        print(f"adapgrasp report: {exc}", file=sys.stderr)
        return 1
    counts = {v: sum(c["verdict"] == v for c in r["claims"]) for v in VERDICTS}
    print(f"report ({args.profile}): {len(r['numbers'])} numbers, {len(r['claims'])} claims "
          f"({', '.join(f'{n} {v}' for v, n in counts.items())}) -> {', '.join(r['files'])}")
    if r["missing"]:
        print(f"missing results (their numbers and claims are not comparable): {', '.join(r['missing'])}")
    return 0
