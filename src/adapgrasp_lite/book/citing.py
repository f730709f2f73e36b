"""What a reader cites: the committed `results/<profile>/` files, and how a rebuild here compares.

A results file is cited by the commit and the physics fingerprint (`sim.fingerprint`) in its
provenance. A rebuild compares what it regenerated with the committed file (git HEAD) by
`compare(rel, new, committed)`:

- on the committed file's fingerprint the two must be equal (floats to 1e-9 relative, provenance
  and timings left out: `differences`); any difference means the committed results are stale, and
  so does any difference where the files name other checkpoints (their SHA-256 in provenance);
- on another fingerprint (or where the committed file has none: "unknown"), values may move by
  the physics' last bits, amplified. What a citation needs is judged on the numbers and claims the
  reproduction report reads from the file (`report.report_of`, passed in as `reader`: the report
  cites through this module, so this module does not import it):
  * each cited number that moved differs from the committed one by less than the 95 % interval of
    the difference: Newcombe's hybrid score interval (`core.intervals.rate_difference`) for a
    rate k of n, the same square-and-add construction (MOVER) of the two intervals for another
    number with an interval (a mean error); a number without an interval is counted, not judged;
  * no claim's verdict flips between supported and contradicted;
  * every cited number of the committed file is still there;
  and the line that says so: "regenerated here: N values moved, all within their intervals"
  (N counts every value of the file that differs, per-trial details included).

`cite(rel, new)` returns what the book shows: the committed file where the rebuild matches it
(exactly, or within the intervals on another fingerprint), this build's file where it is not
committed or stale on the same fingerprint, and raises `CitationError` (one line) where the rebuild
moves beyond the intervals on another fingerprint.
"""
from __future__ import annotations

import json
import math
import re

from adapgrasp_lite.core import intervals as ci
from adapgrasp_lite.core.intervals import CONTRADICTED, SUPPORTED
from adapgrasp_lite.sim import fingerprint as fp
from adapgrasp_lite.util import project

# keys whose values differ between machines or runs and say nothing about the results
IGNORED_KEYS = {"provenance", "wall_s", "stage_s", "path", "checkpoint", "date", "git_commit", "wall_time_s",
                "fingerprint"}
EXACT, WITHIN, BEYOND, STALE, NEW = "exact", "within", "beyond", "stale", "not committed"
# the line of a file this build did not regenerate and nobody said why: the committed file itself
SAME_FILE = ("not regenerated here: this build's file is the committed one itself (the same numbers, "
             "provenance and date)")


class CitationError(ValueError):
    """A rebuild on another fingerprint moved a cited number beyond its interval, flipped a verdict
    or lost a number: the committed results cannot be cited for this code."""


# ----------------------------------------------------------------------------------------------
# Exact comparison
# ----------------------------------------------------------------------------------------------
def _project_relative(s: str) -> str:
    """'/any/clone/runs/book/x.pt' -> 'runs/book/x.pt' (the clone's folder differs between machines)."""
    m = re.match(r"^/.*?/((?:runs|data|results)/.*)$", s)
    return m.group(1) if m else s


def differences(a, b, path: str = "") -> list[str]:
    """Paths where `a` (regenerated) and `b` (committed) differ, IGNORED_KEYS left out; floats
    equal to 1e-9 relative (the last bits of a JSON round trip), NaN equal to NaN."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k in IGNORED_KEYS:
                continue
            if k not in a or k not in b:
                out.append(f"{path}.{k}: only in {'new' if k in a else 'committed'}")
            else:
                out += differences(a[k], b[k], f"{path}.{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: {len(a)} entries != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in differences(x, y, f"{path}[{i}]")]
    if isinstance(a, float) and isinstance(b, (int, float)) or isinstance(b, float) and isinstance(a, (int, float)):
        if (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12):
            return []
        return [f"{path}: {a!r} != {b!r}"]
    if isinstance(a, str) and isinstance(b, str):
        a, b = _project_relative(a), _project_relative(b)
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


# ----------------------------------------------------------------------------------------------
# Fingerprints and the committed files
# ----------------------------------------------------------------------------------------------
def file_fingerprint(data) -> dict | None:
    """The physics fingerprint a results file records (`provenance.fingerprint`); for the report,
    which simulates nothing, the one fingerprint all its sources share; None: unknown or mixed."""
    if not isinstance(data, dict):
        return None
    f = (data.get("provenance") or {}).get("fingerprint")
    if isinstance(f, dict):
        return f
    sources = data.get("sources")
    if isinstance(sources, dict) and sources:
        prints = [s.get("fingerprint") if isinstance(s, dict) else None for s in sources.values()]
        if all(isinstance(p, dict) for p in prints) and all(fp.same(p, prints[0]) for p in prints):
            return prints[0]
    return None


def file_checkpoints(data) -> dict:
    """{checkpoint: SHA-256} a results file names in its provenance (the report: all its sources')."""
    if not isinstance(data, dict):
        return {}
    out = dict((data.get("provenance") or {}).get("checkpoints") or {})
    for s in (data.get("sources") or {}).values() if isinstance(data.get("sources"), dict) else ():
        if isinstance(s, dict):
            out.update(s.get("checkpoints") or {})
    return out


def committed(rel: str, root=None) -> dict | None:
    """The results file `rel` (e.g. "results/book/table4.json") as git HEAD holds it, or None."""
    text = project.committed_text(rel, root)
    if text is None:
        return None
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        return None
    return data if isinstance(data, dict) else None


# ----------------------------------------------------------------------------------------------
# Statistical comparison
# ----------------------------------------------------------------------------------------------
def _cited(rel: str, data: dict, profile: str, reader) -> tuple[dict, dict]:
    """({number id: report row}, {claim id: verdict}) the report reads from the one file `rel`
    (`reader`: `book.report.report_of`, passed in so that the report can cite without a cycle)."""
    if rel.endswith("/report.json") or rel == "report.json":
        r = data
    else:
        r = reader(rel, data, profile) or {}
    return ({n["id"]: n for n in r.get("numbers", [])}, {c["id"]: c["verdict"] for c in r.get("claims", [])})


def _rate_counts(row: dict) -> tuple[int, int] | None:
    """(k, n) of a report row that is a rate k / n with its Wilson interval, else None."""
    n, v = row.get("n_counted"), row.get("ours")
    if not isinstance(n, int) or n <= 0 or v is None or row.get("ours_lo") is None:
        return None
    k = round(v * n / 100.0)
    if abs(100.0 * k / n - v) > 1e-9 or not 0 <= k <= n:
        return None
    lo, hi = ci.wilson(k, n)
    return (k, n) if abs(lo - row["ours_lo"]) < 1e-6 and abs(hi - row["ours_hi"]) < 1e-6 else None


def move_interval(new: dict, old: dict) -> dict:
    """{"value", "lo", "hi"}: new minus old of one cited number with the 95 % interval of that
    difference (Newcombe for two rates, MOVER from the two intervals otherwise); NaN bounds where
    either has no interval."""
    a, b = _rate_counts(new), _rate_counts(old)
    if a is not None and b is not None:
        return ci.rate_difference(a[0], a[1], b[0], b[1])
    v1, v2 = new.get("ours"), old.get("ours")
    d = math.nan if v1 is None or v2 is None else v1 - v2
    bounds = (new.get("ours_lo"), new.get("ours_hi"), old.get("ours_lo"), old.get("ours_hi"))
    if math.isnan(d) or any(x is None or not math.isfinite(x) for x in bounds):
        return {"value": d, "lo": math.nan, "hi": math.nan}
    l1, u1, l2, u2 = bounds
    return {"value": d, "lo": d - math.hypot(v1 - l1, u2 - v2), "hi": d + math.hypot(u1 - v1, v2 - l2)}


def _same_number(a: dict, b: dict) -> bool:
    return not differences({k: a.get(k) for k in ("ours", "ours_lo", "ours_hi", "n_counted")},
                           {k: b.get(k) for k in ("ours", "ours_lo", "ours_hi", "n_counted")})


def compare(rel: str, new: dict, old: dict, reader, profile: str = "book") -> dict:
    """How regenerated `new` compares with committed `old` (both parsed results files `rel`);
    `reader(rel, data, profile)` gives the report of one file (`book.report.report_of`).

    STALE where values differ and the file names other checkpoints (other weights, whatever the
    CPU) or the fingerprint is the committed one.
    Returns {"file", "status" (EXACT | STALE | WITHIN | BEYOND), "reason", "same_fingerprint", "fingerprint",
    "committed_fingerprint", "moved" (values that differ), "differences" (the first 20),
    "judged" (cited numbers that moved and have an interval), "unjudged" (moved, no interval),
    "outside", "flips", "missing" (one text each), "line"}.
    """
    f_new, f_old = file_fingerprint(new), file_fingerprint(old)
    diffs = differences(new, old)
    out = {"file": rel, "same_fingerprint": fp.same(f_new, f_old), "fingerprint": f_new,
           "committed_fingerprint": f_old, "moved": len(diffs), "differences": diffs[:20], "judged": 0,
           "unjudged": [], "outside": [], "flips": [], "missing": [], "reason": ""}
    ck_new, ck_old = file_checkpoints(new), file_checkpoints(old)
    if not diffs:
        out["status"] = EXACT
    elif ck_new != ck_old:   # other weights: not a question of the CPU
        out["status"], out["reason"] = STALE, "made with other checkpoints"
    elif out["same_fingerprint"]:
        out["status"], out["reason"] = STALE, "on the committed fingerprint"
    else:
        (n_new, c_new), (n_old, c_old) = _cited(rel, new, profile, reader), _cited(rel, old, profile, reader)
        out["missing"] = [f"{i}: only in the {'committed' if i in n_old else 'regenerated'} file"
                          for i in sorted(set(n_new) ^ set(n_old))]
        for i in sorted(set(n_new) & set(n_old)):
            a, b = n_new[i], n_old[i]
            if _same_number(a, b):
                continue
            d = move_interval(a, b)
            if math.isnan(d["lo"]):
                out["unjudged"].append(f"{i}: {b.get('ours')} -> {a.get('ours')}")
                continue
            out["judged"] += 1
            if not d["lo"] <= 0.0 <= d["hi"]:
                out["outside"].append(f"{i}: {b['ours']:.4g} -> {a['ours']:.4g}, difference {d['value']:+.4g} "
                                      f"outside its interval [{d['lo']:+.4g}, {d['hi']:+.4g}]")
        for i in sorted(set(c_new) & set(c_old)):
            if {c_new[i], c_old[i]} == {SUPPORTED, CONTRADICTED}:
                out["flips"].append(f"{i}: {c_old[i]} -> {c_new[i]}")
        out["missing"] += [f"claim {i}: only in one file" for i in sorted(set(c_new) ^ set(c_old))]
        bad = (not n_old and not c_old) or out["outside"] or out["flips"] or out["missing"]
        out["status"] = BEYOND if bad else WITHIN
    out["line"] = status_line(out)
    return out


def status_line(c: dict) -> str:
    """The one line a table shows about its rebuild here."""
    where = fp.describe(c.get("fingerprint"))
    values = f"{c['moved']} value{'' if c['moved'] == 1 else 's'}"
    if c["status"] == EXACT:
        return f"regenerated here (fingerprint {where}): the same numbers"
    if c["status"] == STALE:
        return (f"regenerated here {c['reason']}: {values} differ, so the committed `{c['file']}` is stale: "
                f"these are this build's numbers (first: {c['differences'][0]})")
    if c["status"] == WITHIN:
        return (f"regenerated here: {values} moved, all within their intervals (fingerprint {where}, "
                f"committed on {fp.describe(c.get('committed_fingerprint'))}; {c['judged']} cited number"
                f"{'' if c['judged'] == 1 else 's'} moved)")
    problems = c["outside"] + c["flips"] + c["missing"] or ["the file holds no cited number to judge"]
    return (f"regenerated here: {values} moved, and not within their intervals: {len(c['outside'])} "
            f"beyond, {len(c['flips'])} verdicts flipped, {len(c['missing'])} missing (first: {problems[0]})")


def provenance_line(data: dict, rel: str) -> str:
    """'`results/book/x.json`: commit 0123456789ab, fingerprint ...': what a citation names."""
    prov = data.get("provenance") or {}
    return (f"`{rel}`: commit {(prov.get('git_commit') or 'unknown')[:12]}, physics fingerprint "
            f"{fp.describe(file_fingerprint(data))}")


def cite(rel: str, new: dict, reader, old: dict | None = None, profile: str = "book",
         reused: str | None = None) -> tuple[dict, str]:
    """(the results to show, the lines to show under the table) for `new`, regenerated here as `rel`.

    The committed file (`old`, default git HEAD's) where the rebuild matches it exactly or within
    its intervals on another fingerprint; `new` where nothing is committed or the committed file
    is stale on its own fingerprint. Raises CitationError on a rebuild beyond the intervals.
    `reused`: `new` was not regenerated but reused (`training.reuse`): the line says so, with this
    text, instead of "regenerated here"; where `new` equals `old` with the same provenance (a rerun
    would have its own date), it says SAME_FILE (the report's lines for files a chapter reused).
    """
    old = committed(rel) if old is None else old
    if old is None:
        return new, f"`{rel}` is not committed: this build's numbers"
    c = compare(rel, new, old, reader, profile)
    if c["status"] == BEYOND:
        raise CitationError(f"{rel}: {c['line']}; the committed results cannot be cited for this code: "
                            f"regenerate them on the committed fingerprint and commit them")
    shown = new if c["status"] == STALE else old
    if reused is None and c["status"] == EXACT and isinstance(new.get("provenance"), dict) \
            and new["provenance"] == old.get("provenance"):   # a rerun writes its own date and wall time
        reused = SAME_FILE
    if reused is not None:   # nothing was regenerated: say what stands for the rerun
        line = f"{reused[0].upper()}{reused[1:]}" + ("" if c["status"] == EXACT else f"; this build's file: {c['line']}")
        return shown, f"Cited: {provenance_line(old, rel)}. {line}."
    return shown, f"Cited: {provenance_line(old, rel)}. {c['line'][0].upper()}{c['line'][1:]}."


# ----------------------------------------------------------------------------------------------
# The book's pages
# ----------------------------------------------------------------------------------------------
def _written(rel: str):
    """The results file `rel` as this build wrote it (under the project), or None."""
    f = project.home() / rel
    try:
        data = json.loads(f.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


def cite_written(rel: str, reader, payload: dict | None = None, profile: str = "book",
                 reused: str | None = None) -> tuple[dict, str]:
    """`cite` for the file `rel` this build wrote (else `payload`, the in-memory result)."""
    new = _written(rel)
    new = payload if new is None else new
    if new is None:
        raise FileNotFoundError(f"{rel} does not exist: nothing to cite")
    return cite(rel, new, reader, profile=profile, reused=reused)


NOT_YET = " (not committed yet: these are this build's numbers)"


def cited_report(regenerated: dict, profile: str, reader) -> dict:
    """The report the book's report page shows: the committed `results/<profile>/report.json`
    where this build's report matches it (`cite`), else this build's, with "citation": {"what"
    (the sentence that says what a reader cites), "report" (the report's line), "files" ({results
    file: its line})}. Raises CitationError where a file moved beyond its intervals."""
    rel = f"results/{profile}/report.json"
    files = {f: cite_written(f, reader, profile=profile)[1] for f in regenerated.get("sources", {})
             if _written(f) is not None}   # first: an error names the results file, not the report
    shown, line = cite_written(rel, reader, regenerated, profile)
    shown = {**shown, "files": regenerated.get("files", []), "missing": regenerated.get("missing", [])}
    head = project.head_commit(project.package_root() or project.home()) or "unknown"
    csv_rel = f"results/{profile}/report.csv"
    what = (f"A reader cites `{csv_rel}` at commit {head[:12]}: every number and verdict on this page is a row of "
            f"it{'' if committed(rel) is not None else NOT_YET}; "
            f"each results file it reads is listed at the end with its commit and physics fingerprint.")
    shown["citation"] = {"what": what, "report": line, "files": files}
    return shown


def cited(payload: dict, reader, rel: str | None = None, markdown=None, profile: str = "book") -> dict:
    """What a chapter shows of a result it just made or loaded (`payload`, written as `rel`, default
    its "results_file"): `cite_written`'s choice, re-rendered with `markdown(shown)` into "markdown"
    where given, and "citation", the line to print under the table. A payload never written
    (smoke chapters) is shown as it is, with the line saying so. A payload with "reused" (a file
    a chapter reused instead of rerunning it, `training.reuse`) is cited with that line."""
    rel = rel or payload.get("results_file")
    if rel is None:
        return {**payload, "citation": "not written: this build's numbers"}
    shown, line = cite_written(rel, reader, payload, profile, reused=payload.get("reused"))
    shown = dict(shown)
    if markdown is not None:
        shown["markdown"] = markdown(shown)
    shown["citation"] = line
    return shown
