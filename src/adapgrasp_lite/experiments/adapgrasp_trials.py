"""One simulated grasp trial of AdapGrasp's Algorithm 1, and many in parallel.

A `TrialSpec` names a scene (one object or several), a detector (a checkpoint, or `ORACLE`: the
scene's own annotation), the gripper and whether it closes to FGW. `run_trial` renders the scene,
detects, plans with Algorithm 1 (`policy.execution`), executes in PyBullet (`sim.physics`) and
returns the outcome (success / damaged / unstable / no grasp) with the plan and the forces.
`run_trials` runs many in worker processes; `grasp_frames` replays one trial as images. The
AdapGrasp experiments (`experiments.adapgrasp_sim`: Tables IV-V, Figs. 5-6) are built from these.
"""
from __future__ import annotations

import json
import multiprocessing as mp
import sys
import time
from dataclasses import dataclass

import numpy as np

from adapgrasp_lite.core import camera
from adapgrasp_lite.policy.execution import (DEFAULT_THRESHOLD, RELATIVE, TOP_K, force_threshold, grasp_point,
                                             gripper_limits)
from adapgrasp_lite.experiments.detectors import trial_prediction

# name -> "module:function(args) -> int"
EXECUTION_NOISE = 0.002      # m, std of the executed position's x, y error (hand-eye calibration)


# --------------------------------------------------------------------------------------------
# One trial
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrialSpec:
    """One simulated trial: a fresh scene, one detection, Algorithm 1, the gripper's outcome.

    model        checkpoint path of the detector
    categories   category of the object of a single-object scene (ignored for multi-object scenes)
    seed         scene seed (pose, instance size and colour, camera height)
    gripper      "compliant" (fin-ray-like) or "rigid"
    use_fgw      close to the predicted FGW; False: close until the gripper's force threshold
    order        "gaw" (Algorithm 1) or "score" (GAW-blind ablation)
    threshold    absolute score floor for a prediction to be a candidate (RELATIVE and TOP_K apply too)
    keep_frames  also return the rendered RGB and the detection (for figures)
    label        free text, carried into the result (the experiment's cell)
    scene        "single" | "multi" (seen categories) | "multi-unseen" (the unseen split's categories)
    trace        also return the per-step finger forces, jaw width and object height of the grasp
    """

    model: str
    categories: tuple
    seed: int
    gripper: str = "compliant"
    use_fgw: bool = True
    order: str = "gaw"
    threshold: float = DEFAULT_THRESHOLD
    keep_frames: bool = False
    label: str = ""
    scene: str = "single"
    trace: bool = False


_DETECTORS: dict = {}


def cached_detector(path: str):
    """One detector per process and checkpoint (workers load theirs once)."""
    from adapgrasp_lite.training import evaluate

    if path not in _DETECTORS:
        _DETECTORS[path] = evaluate.load_detector(path)
        if _IN_WORKER:
            import torch

            torch.set_num_threads(1)
    return _DETECTORS[path]


ORACLE = "oracle"             # TrialSpec.model: the scene's own annotation as the "detector" (a control)


def oracle_prediction(scene: dict, seed: int) -> dict:
    """The annotated grasps of every object in `scene` as a prediction dict.

    A control, not a detector: it separates the physics and the annotation from the model.
    Scores are drawn uniformly in [0.9, 1) (seeded): a score-ordered ("GAW ignored") run picks
    annotated grasps in random order rather than in the annotation's order along the axis, and
    every annotated grasp passes the RELATIVE threshold (the TOP_K cut still applies, as to a detector).
    """
    from adapgrasp_lite.core import grasp as G
    from adapgrasp_lite.data.synth import scene as S

    sc = json.loads(json.dumps(scene))
    S.annotate_scene(sc, np.random.default_rng(seed))
    rows = [g for o in sc["objects"] for g in o["grasps_px"]]
    g = np.asarray(rows, dtype=np.float64).reshape(-1, 7) if rows else G.empty()
    labels = [o["category"] for o in sc["objects"] for _ in o["grasps_px"]]
    scores = np.random.default_rng(seed + 1).uniform(0.9, 1.0, len(g))
    return {"grasps": g, "scores": scores, "labels": np.asarray(labels, dtype=np.int64)}


def target_under(plan, instances, world_bodies) -> int:
    """Index (0-based, scene order) of the object a plan grasps: the instance under the grasp centre,
    else the object whose pixels lie nearest to it; -1 when the frame shows no object."""
    h, w = instances.shape
    x, y = plan.grasp[0], plan.grasp[1]
    u, v = int(np.clip(round(x), 0, w - 1)), int(np.clip(round(y), 0, h - 1))
    i = int(instances[v, u])
    if i > 0:
        return i - 1
    vv, uu = np.nonzero(instances)
    if len(vv) == 0:
        return -1
    k = int(np.argmin((uu - x) ** 2 + (vv - y) ** 2))
    return int(instances[vv[k], uu[k]]) - 1


def single_object_scene(category: int, seed: int) -> dict:
    """A scene of one instance of `category`: camera as the dataset's (`synth.scene.sample_camera`),
    the object at a random pose fully inside the image (seeded)."""
    from adapgrasp_lite.data.synth import scene as S

    rng = np.random.default_rng(seed)
    K, T = S.sample_camera(rng)
    margin = 4 * S.MARGIN_PX  # keep the whole grasp rectangle (w > the object) in view
    for _ in range(200):
        yaw = float(rng.uniform(-np.pi, np.pi))
        uv = rng.uniform([margin, margin], [S.WIDTH - margin, S.HEIGHT - margin])
        pos = camera.camera_to_world(camera.pixel_to_camera(uv[0], uv[1], T[2, 3], K), T)
        obj = S.instantiate(int(category), rng, (pos[0], pos[1]), yaw, str(int(category)), 1)
        pix = camera.world_to_pixel(np.c_[(f := S.world_footprint(obj)), np.zeros(len(f))], K, T)
        if (pix[:, 0].min() >= margin and pix[:, 0].max() <= S.WIDTH - 1 - margin
                and pix[:, 1].min() >= margin and pix[:, 1].max() <= S.HEIGHT - 1 - margin):
            break
    else:
        raise RuntimeError(f"could not place category {category} inside the image (seed {seed})")
    return {"image_size": [S.WIDTH, S.HEIGHT], "K": K.tolist(), "cam_to_world": T.tolist(),
            "objects": [obj]}


def multi_object_scene(seed: int, unseen: bool = False, min_objects: int = 2) -> dict:
    """A dataset-like scene (`synth.scene.sample_scene`) with at least `min_objects` objects: the
    first seed in seed, seed + 1, ... whose draw has that many."""
    from adapgrasp_lite.data.synth import scene as S

    for k in range(1000):
        sc = S.sample_scene(np.random.default_rng(int(seed) + 7919 * k), unseen=unseen)
        if len(sc["objects"]) >= min_objects:
            return sc
    raise RuntimeError(f"no scene with {min_objects} objects from seed {seed}")


def make_scene(spec: TrialSpec) -> dict:
    """The scene of a trial: one object of `spec.categories[0]`, or a multi-object scene."""
    if spec.scene == "single":
        return single_object_scene(spec.categories[0], spec.seed)
    return multi_object_scene(spec.seed, unseen=(spec.scene == "multi-unseen"))


def run_trial(spec: TrialSpec) -> dict:
    """One trial: scene, render, detect, Algorithm 1 (one executed grasp), the simulated outcome.

    Returns a plain dict: outcome ("success" | "damaged" | "unstable" | "no_grasp"), the category
    of the grasped object, the sim's measurements (peak force, slip, rotation, ...), the plan and
    the Algorithm 1 log (skipped candidates, clipped widths). `keep_frames` adds rgb and prediction.
    """
    from adapgrasp_lite.policy import execution
    from adapgrasp_lite.sim import physics as sim

    t0 = time.perf_counter()
    scene = make_scene(spec)
    K, cam_to_world = np.asarray(scene["K"]), np.asarray(scene["cam_to_world"])
    cid = sim.connect()
    try:
        world = sim.build_scene(cid, scene)
        rgb, depth, inst = sim.render(world, K, cam_to_world)
        t1 = time.perf_counter()
        pred = (oracle_prediction(scene, spec.seed) if spec.model == ORACLE
                else trial_prediction(cached_detector(spec.model), rgb))
        t2 = time.perf_counter()
        log: dict = {}

        def execute(plan):
            target = target_under(plan, inst, world.bodies)
            if target < 0:
                return {"success": False, "outcome": "no_grasp", "reason": "no object in the frame"}
            pos, scale = grasp_point(plan, cam_to_world, spec.gripper)
            lim = gripper_limits(spec.gripper)
            open_w = min(plan.init_width * scale, lim.max_width)
            kw = ({"final_width": min(plan.final_width * scale, open_w)} if plan.final_width is not None
                  else {"force_threshold": force_threshold()})
            trace = [] if spec.trace else None
            r = sim.run_grasp_trial(scene, target, pos, plan.yaw, open_w, gripper=spec.gripper, seed=spec.seed,
                                    position_noise=EXECUTION_NOISE, cid=cid, trace=trace, **kw).to_dict()
            log["target"] = target
            if trace is not None:
                log["trace"] = [{"phase": t["phase"], "t": round(t["t"], 4), "force": [round(f, 3) for f in t["force"]],
                                 "width": round(t["width"], 5), "object_z": round(t["object_z"], 5)} for t in trace]
            return {"success": r["outcome"] == "success", **r}

        # robot frame = world frame (the floating gripper's base), so T_c^r = cam_to_world
        res = execution.adapgrasp_execution(pred, depth, K, cam_to_world, execute, limits=gripper_limits(spec.gripper),
                                            use_fgw=spec.use_fgw, threshold=spec.threshold, top_k=TOP_K,
                                            relative=RELATIVE, max_executions=1, order=spec.order)
    finally:
        sim.disconnect(cid)
    out = {"label": spec.label, "seed": spec.seed, "categories": [int(o["category"]) for o in scene["objects"]],
           "gripper": spec.gripper, "scene": spec.scene,
           "use_fgw": spec.use_fgw, "order": spec.order, "candidates": len(execution.select_candidates(pred, spec.threshold, TOP_K, RELATIVE)[2]),
           "skipped": [a.skipped for a in res.skipped]}
    last = res.last
    if last is None:
        out.update(outcome="no_grasp", reason="no candidate with valid depth" if res.attempts else "no candidate")
    else:
        oc = dict(last.outcome)
        out.update(outcome=oc.pop("outcome"), plan=last.plan.as_dict(), sim=oc)
        t = log.get("target", -1)
        if "trace" in log:
            out["trace"] = log["trace"]
        out["target_category"] = int(scene["objects"][t]["category"]) if t >= 0 else -1
    if spec.keep_frames:
        out["rgb"] = rgb
        out["prediction"] = {k: np.asarray(v) for k, v in pred.items()}
    t3 = time.perf_counter()
    out["wall_s"] = t3 - t0
    out["stage_s"] = {"scene_render": t1 - t0, "detect": t2 - t1, "execute": t3 - t2}
    return out


def _init_worker():
    """One torch thread per worker (the workers are the parallelism); no torch import if unused."""
    global _IN_WORKER
    _IN_WORKER = True
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


_IN_WORKER = False


def run_trials(specs, workers: int = 2, progress: bool = True, desc: str = "trials") -> list[dict]:
    """Run `TrialSpec`s, in `workers` processes when > 1; returns their result dicts in input order."""
    from tqdm import tqdm

    specs = list(specs)
    if workers is None or workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if workers == 1 or len(specs) <= 1:
        return [run_trial(s) for s in tqdm(specs, desc=desc, disable=not progress)]
    # fork where available: a spawned worker re-imports torch (seconds on a loaded 2-core machine).
    # PyTorch resets its intra-op thread pool in a forked child (pthread_atfork), as DataLoader
    # workers rely on; the child runs one thread (`_init_worker`).
    from adapgrasp_lite.util import workers as _workers

    start = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
    with _workers.pool(min(workers, len(specs)), initializer=_init_worker, context=start) as pool:
        it = pool.imap(run_trial, specs, chunksize=1)
        return list(tqdm(it, total=len(specs), desc=desc, disable=not progress))


def count_outcomes(trials) -> dict:
    """{'unstable', 'damaged', 'success', 'no_grasp', 'trials', 'accuracy'} over trial results `trials`."""
    c = {"unstable": 0, "damaged": 0, "success": 0, "no_grasp": 0}
    for r in trials:
        c[r["outcome"]] += 1
    n = len(trials)
    c["trials"] = n
    c["accuracy"] = 100.0 * c["success"] / n if n else float("nan")
    return c


# --------------------------------------------------------------------------------------------
# Frames of one executed grasp (chapter "From pixels to a grasp")
# --------------------------------------------------------------------------------------------
PHASES = (("approach", {"descend": 1, "close": 0, "lift": 0, "hold": 0}),
          ("at the grasp", {"close": 0, "lift": 0, "hold": 0}),
          ("closed", {"lift": 0, "hold": 0}),
          ("lifted and held", {}))


def grasp_frames(scene: dict, target: int, plan, cam_to_world, gripper="compliant", view=None,
                 size=(320, 240), seed: int = 0):
    """Frames of the simulated execution of `plan` (an `execution.GraspPlan`) on object `target`.

    The trial is deterministic, so each phase is the same trial run up to that phase (PHASES)
    and rendered from `view` (a cam_to_world 4x4; default: oblique, 0.35 m from the grasp).
    Returns ([(caption, rgb (H, W, 3) uint8)], the full trial's `sim.TrialResult`, force trace list).
    """
    from adapgrasp_lite.sim import physics as sim

    pos, scale = grasp_point(plan, cam_to_world, gripper)
    lim = gripper_limits(gripper)
    open_w = min(plan.init_width * scale, lim.max_width)
    kw = ({"final_width": min(plan.final_width * scale, open_w)} if plan.final_width is not None
          else {"force_threshold": force_threshold()})
    if view is None:
        view = camera.look_at(pos + [0.22, -0.22, 0.18], pos + [0, 0, 0.02], [0, 0, 1])
    K = camera.intrinsics_from_fov(50.0, *size)
    frames, result, trace = [], None, []
    cid = sim.connect()
    try:
        for caption, steps in PHASES:
            tr = [] if not steps else None
            r = sim.run_grasp_trial(scene, target, pos, plan.yaw, open_w, gripper=gripper, seed=seed,
                                    position_noise=EXECUTION_NOISE, cid=cid, steps=steps, trace=tr, **kw)
            world = sim.World(cid, -1, [])
            rgb, _, _ = sim.render(world, K, view, *size)
            frames.append((caption, rgb))
            if not steps:
                result, trace = r, tr
    finally:
        sim.disconnect(cid)
    return frames, result, trace
