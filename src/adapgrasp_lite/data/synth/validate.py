"""Physical validation of the annotations: do FGW and GAW mean in the simulator what they claim?

For a category, each trial draws a fresh instance (size, mass, colour) at a random pose,
annotates it, and grasps it with the simulator under one of these conditions:

    fgw_high_gaw   compliant gripper, the highest-GAW grasp, closing to its FGW (the AdapGrasp way)
    fgw_low_gaw    compliant gripper, the lowest-GAW grasp, closing to its FGW
    fixed_force    compliant gripper, the highest-GAW grasp, closing until FIXED_FORCE (no FGW)
    beyond_fgw     compliant gripper, the highest-GAW grasp, closing BEYOND m past FGW
    rigid_fgw      rigid gripper, the highest-GAW grasp, closing to the FGW annotated for the
                   compliant gripper (the rigid finger adds no compliance)

Outcomes come from `sim.run_grasp_trial` (forces measured from contacts, slip and turn measured
from poses). A trial's executed position is perturbed by POSITION_NOISE (Gaussian, per axis).
"""
from __future__ import annotations

from collections import Counter

import numpy as np

from adapgrasp_lite.sim import physics as sim
from adapgrasp_lite.data.synth import annotate, scene
from adapgrasp_lite.core.catalogue import CATALOGUE

CONDITIONS = ("fgw_high_gaw", "fgw_low_gaw", "fixed_force", "beyond_fgw", "rigid_fgw")
FIXED_FORCE = 20.0      # N: a typical fixed grip-force threshold
BEYOND = 0.02           # m: "far beyond FGW"
POSITION_NOISE = 0.001  # m


def trial_setup(category: int, seed: int, trial: int):
    """(object dict, world grasps (K, 7)) of trial `trial`: an instance at a random pose, annotated."""
    rng = np.random.default_rng([seed, category, trial])
    yaw = float(rng.uniform(-np.pi, np.pi))
    obj = scene.instantiate(category, rng, rng.uniform(-0.05, 0.05, 2), yaw, str(category), 1)
    gw = annotate.to_world(obj, annotate.object_grasps(obj, rng))
    return obj, gw


def pick(gw: np.ndarray, obj: dict, which: str) -> np.ndarray:
    """The highest- (`"high"`) or lowest-GAW (`"low"`) grasp; ties go to the one nearest to /
    farthest from the centre of mass."""
    yaw = obj["yaw"]
    com = np.asarray(obj["position"][:2]) + obj["profile"]["com"][0] * np.array([np.cos(yaw), np.sin(yaw)])
    d = np.hypot(gw[:, 0] - com[0], gw[:, 1] - com[1])
    key = gw[:, 6] - 1e-3 * d if which == "high" else -gw[:, 6] - 1e-3 * (1 - d)
    return gw[int(np.argmax(key))]


def run_condition(category: int, condition: str, trial: int, seed: int = 0, cid: int | None = None) -> sim.TrialResult:
    """One validation trial of `category` under `condition` (see the module docstring)."""
    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; choose one of {', '.join(CONDITIONS)}")
    obj, gw = trial_setup(category, seed, trial)
    if len(gw) == 0:
        raise RuntimeError(f"category {category}: no annotated grasp in trial {trial}")
    g = pick(gw, obj, "low" if condition == "fgw_low_gaw" else "high")
    x, y, z, yaw, open_w, fgw, _ = g
    kw = dict(scene=obj, target=0, grasp_position=(x, y, z), grasp_yaw=yaw, open_width=open_w,
              seed=int(seed * 1000 + trial), position_noise=POSITION_NOISE, cid=cid)
    if condition == "fixed_force":
        return sim.run_grasp_trial(force_threshold=FIXED_FORCE, **kw)
    if condition == "beyond_fgw":
        return sim.run_grasp_trial(final_width=max(fgw - BEYOND, 0.0), **kw)
    if condition == "rigid_fgw":
        return sim.run_grasp_trial(final_width=fgw, gripper="rigid", **kw)
    return sim.run_grasp_trial(final_width=fgw, **kw)


def validate(categories=None, conditions=CONDITIONS, trials: int = 5, seed: int = 0, progress: bool = False) -> dict:
    """Outcome counts {category name: {condition: {"success": n, "damaged": n, "unstable": n}}}
    plus "records": one dict per trial (category, condition, trial, outcome, peak_force, slip, rotation)."""
    cats = range(len(CATALOGUE)) if categories is None else list(categories)
    jobs = [(c, cond, t) for c in cats for cond in conditions for t in range(trials)]
    from tqdm import tqdm

    cid = sim.connect()
    out, records = {}, []
    try:
        for c, cond, t in tqdm(jobs, desc="validation", disable=not progress):
            r = run_condition(c, cond, t, seed, cid)
            name = CATALOGUE[c]["name"]
            out.setdefault(name, {}).setdefault(cond, Counter())[r.outcome] += 1
            records.append({"category": name, "condition": cond, "trial": t, "outcome": r.outcome,
                            "peak_force": r.peak_force, "damage_force": r.damage_force, "slip": r.slip,
                            "rotation": r.rotation})
    finally:
        sim.disconnect(cid)
    counts = {n: {k: {o: int(v.get(o, 0)) for o in ("success", "damaged", "unstable")} for k, v in d.items()}
              for n, d in out.items()}
    return {"counts": counts, "records": records, "trials": trials, "seed": seed}
