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

The numbers are `book.report_numbers`, the claims and their rules `book.report_claims`.
"""
from __future__ import annotations

import csv
import hashlib
import io
import json
from pathlib import Path

from adapgrasp_lite.core import intervals as ci
from adapgrasp_lite.training import artifacts, results
from adapgrasp_lite.experiments import reproduce
from adapgrasp_lite.book import citing
from adapgrasp_lite.book.report_claims import VERDICTS, claims as decide_claims
from adapgrasp_lite.book.report_numbers import load_results, named, numbers as read_numbers, results_paths
from adapgrasp_lite.sim import fingerprint
from adapgrasp_lite.util import errors, fileio, outputs

CSV_COLUMNS = ("kind", "id", "paper_table", "quantity", "method", "paper", "ours", "ours_std", "ours_lo", "ours_hi",
               "n_counted", "n_seeds", "difference", "unit", "verdict", "evidence", "results_file", "chapter")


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
    paths = results_paths(profile)
    return build_from(load_results(paths), {k: artifacts.project_relative(p) for k, p in paths.items()}, profile)


def build_from(R: dict, src: dict, profile: str) -> dict:
    """The report of parsed results `R` ({results name as in `report_numbers.results_paths`: dict},
    any subset) whose files are named `src` ({every results name: project-relative path}); `build`
    reads them from disk, `book.citing` passes a committed or regenerated file alone."""
    numbers = read_numbers(R, src)
    claims = named(" or ".join(src[k] for k in sorted(R)) or "results", decide_claims, R, src)
    sources = {src[k]: named(src[k], _source, r) for k, r in sorted(R.items())}
    return {"profile": profile, "numbers": numbers, "claims": claims, "sources": sources,
            "missing": sorted(src[k] for k in src if k not in R)}


def report_of(rel: str, data: dict, profile: str = "book") -> dict | None:
    """The report of the one results file `rel` (its numbers, and the claims it decides), or None
    for a file the report does not read; a control (`-oracle`) is read as its table. `book.citing`
    compares a regenerated file with the committed one through it."""
    key = rel.rsplit("/", 1)[-1].removesuffix(".json").removesuffix("-oracle")
    src = {k: artifacts.project_relative(p) for k, p in results_paths(profile).items()}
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
                     f"{fingerprint.describe(s.get('fingerprint'))}: {s['command'] or '–'}; checkpoints: {cks}")
    return "\n".join(lines) + "\n"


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
        return citing.cited_report(report, profile, report_of)
    return report


MARK = "adapgrasp-lite report"   # outputs.marker("report")


def check_outputs(out, force: bool = False, flag: str = "--out") -> None:
    """OutputError for an --out folder whose report.json / report.csv this command did not
    write, unless `force` (which names them on stderr). report.json is ours when it carries
    `written_by` MARK; report.csv (CSV has no place for a marker) when that report.json records
    its SHA-256 (`csv_sha256`): a hand-edited CSV is someone's file. `flag`: how the messages
    name the folder ("the default --out" when it is the profile's results folder)."""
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
