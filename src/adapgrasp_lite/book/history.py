"""What moved between two reports: a committed earlier `report.csv` against the report of this build.

`results/<profile>/history/report-<commit>.csv` keeps the report as it stood before a change that
moved the results (a new checkpoint, a new metric rule); the report chapter shows, generated from
the two files, every number that moved and every claim whose verdict changed. Nothing is typed by
hand, so the page follows the numbers when the models change again.

    from adapgrasp_lite.book import history
    rows = history.moved(history.read_csv(path), report)   # report: `report.write(profile)`
"""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from adapgrasp_lite.training import results


def read_csv(path) -> list[dict]:
    """The rows of a `report.csv` (`report.to_csv`'s columns), as dicts of strings."""
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(io.StringIO(f.read())))


def _float(v):
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def moved(before: list[dict], report: dict, rel_tol: float = 1e-9) -> dict:
    """{"numbers": [(id, unit, before, after)], "verdicts": [(id, claim, before, after)],
    "unchanged": n, "new": [ids], "gone": [ids]}: the numbers of `report` ("ours", by row id) that
    differ from `before` by more than `rel_tol`, and the claims whose verdict changed."""
    old = {r["id"]: r for r in before}
    now = {r["id"]: r for r in report["numbers"]}
    out = {"numbers": [], "verdicts": [], "unchanged": 0,
           "new": sorted(set(now) - {k for k, r in old.items() if r["kind"] == "number"}),
           "gone": sorted(k for k, r in old.items() if r["kind"] == "number" and k not in now)}
    for key, r in now.items():
        if key not in old:
            continue
        a, b = _float(old[key]["ours"]), _float(r.get("ours"))
        same = (a is None and b is None) or (a is not None and b is not None and math.isclose(a, b, rel_tol=rel_tol))
        if same:
            out["unchanged"] += 1
        else:
            out["numbers"].append((key, r.get("unit") or "", a, b))
    for c in report["claims"]:
        o = old.get(c["id"])
        if o is not None and o["kind"] == "claim" and o["verdict"] != c["verdict"]:
            out["verdicts"].append((c["id"], c["claim"], o["verdict"], c["verdict"]))
    return out


def _v(x) -> str:
    return "n/a" if x is None else f"{x:.4g}"


def moved_markdown(m: dict, label: str) -> str:
    """Two Markdown tables of `moved`: the numbers that moved (before -> after) and the verdicts."""
    lines = [f"{len(m['numbers'])} numbers moved and {m['unchanged']} did not, against {label}; "
             f"{len(m['verdicts'])} verdicts changed.", ""]
    if m["numbers"]:
        lines += [results.markdown_table(["number", "before", "now", "unit"],
                                         [[k, _v(a), _v(b), u] for k, u, a, b in m["numbers"]]), ""]
    if m["verdicts"]:
        lines += [results.markdown_table(["claim", "before", "now"],
                                         [[f"{k}: {c}", a, b] for k, c, a, b in m["verdicts"]]), ""]
    if m["new"] or m["gone"]:
        lines.append(f"New numbers: {len(m['new'])}; numbers no longer reported: {len(m['gone'])}.")
    return "\n".join(lines) + "\n"


def baseline(profile: str, home: Path) -> Path | None:
    """The newest committed `results/<profile>/history/report-*.csv` (by name), or None."""
    files = sorted((home / "results" / profile / "history").glob("report-*.csv"))
    return files[-1] if files else None
