"""Why a simulated AdapGrasp trial failed: its outcome's cause in words (`failure_cause`), and how
far its executed grasp lies from the nearest annotated grasp of its scene (`annotation_error`,
pixels and degrees), averaged per outcome (`annotation_error_table`).

The trial results are those `experiments.adapgrasp_trials.run_trial` returns and the Table V
results file stores.
"""
from __future__ import annotations

import numpy as np

from adapgrasp_lite.core import grasp as G
from adapgrasp_lite.training import results
from adapgrasp_lite.experiments.adapgrasp_trials import ORACLE, TrialSpec, make_scene, oracle_prediction


def failure_cause(r: dict) -> str:
    """A trial result's outcome with its cause, without the numbers: "damaged: force over the
    limit", "unstable: dropped" / "slipped" / "turned", "no_grasp: no candidate", "success"."""
    if r["outcome"] == "success":
        return "success"
    why = r.get("sim", {}).get("reason", r.get("reason", ""))
    for key, name in (("peak force", "force over the limit"), ("dropped", "dropped"), ("slipped", "slipped"),
                      ("turned", "turned"), ("no valid depth", "no depth"), ("no candidate", "no candidate"),
                      ("no object", "no object under the grasp")):
        if key in why:
            return f"{r['outcome']}: {name}"
    return f"{r['outcome']}: {why}"


def annotation_error(r: dict) -> dict | None:
    """How far a trial's executed grasp is from the nearest annotated grasp of its scene (pixels,
    degrees): centre distance, axis angle, w, FGW (predicted - annotated) and GAW. None if nothing
    was executed. The scene is rebuilt from the trial's seed (scenes are deterministic)."""
    if "plan" not in r:
        return None
    spec = TrialSpec(model=ORACLE, categories=tuple(r["categories"][:1]), seed=r["seed"],
                     scene=r.get("scene", "single"))
    ann = oracle_prediction(make_scene(spec), spec.seed)["grasps"]
    if len(ann) == 0:
        return None
    g = np.asarray(r["plan"]["grasp"])
    d = np.hypot(ann[:, G.X] - g[G.X], ann[:, G.Y] - g[G.Y])
    k = int(np.argmin(d))
    return {"centre_px": float(d[k]), "angle_deg": float(np.degrees(G.angle_diff(ann[k, G.THETA], g[G.THETA]))),
            "w_px": float(g[G.W] - ann[k, G.W]), "fgw_px": float(g[G.FGW] - ann[k, G.FGW]),
            "gaw": float(g[G.GAW] - ann[k, G.GAW])}


def annotation_error_table(trials, label: str) -> str:
    """Markdown: mean `annotation_error` of the trials with `label`, one row per outcome."""
    rows = []
    for oc in ("success", "damaged", "unstable"):
        errs = [e for r in trials if r["label"] == label and r["outcome"] == oc
                for e in [annotation_error(r)] if e is not None]
        if not errs:
            continue
        m = {k: float(np.mean([abs(e[k]) if k in ("centre_px", "angle_deg") else e[k] for e in errs])) for k in errs[0]}
        rows.append([oc, len(errs), f"{m['centre_px']:.1f}", f"{m['angle_deg']:.1f}", f"{m['w_px']:+.1f}",
                     f"{m['fgw_px']:+.1f}", f"{m['gaw']:+.2f}"])
    return results.markdown_table(["outcome", "trials", "centre (px)", "angle (°)", "w error (px)", "FGW error (px)",
                           "GAW error"], rows)

