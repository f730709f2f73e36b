"""The simulated robot experiments: AdapGrasp Tables IV and V, Figs. 5 and 6 (and the safety tables' entry).

`adapgrasp sim table4|table5|fig5|fig6|safety-table1|safety-table2 --model CKPT --profile P
[--trials N] [--workers W]` dispatches through `EXPERIMENTS`. Each AdapGrasp experiment is a
list of `TrialSpec`s run by `run_trials` in parallel worker processes (one detector per worker);
a trial is one fresh scene: render, detect, Algorithm 1 (`execution.adapgrasp_execution`),
execute with the simulated gripper, and the outcome the dynamics gave (`run_trial`).
Results go to `results/<profile>/<name>.json` (with `artifacts.provenance`) and a Markdown
table beside it; `run_named` is the same run for the chapters.

`--model oracle` replaces the detector by the scene's own annotation (`oracle_prediction`): a
control that separates the physics and the annotation from the model (files `<name>-oracle`).

Executor conventions (`run_trial`): the robot frame is the simulation's world frame, so
T_c^r = cam_to_world; the first executed grasp of a trial decides its outcome (a damaged or
dropped object is not retried); the strategy without FGW closes to `force_threshold()`.

Seeds: trial i of cell c uses seed `base_seed + 1000 * c + i`; the with/without variants of
an experiment see the same scenes.
"""
from __future__ import annotations

import importlib
import json
import multiprocessing as mp
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from adapgrasp_lite.training import artifacts, results
from adapgrasp_lite.core import camera, profiles
from adapgrasp_lite.util import errors

# name -> "module:function(args) -> int"
EXPERIMENTS = {
    "table4": "experiments.adapgrasp_sim:table4_main",
    "table5": "experiments.adapgrasp_sim:table5_main",
    "fig5": "experiments.adapgrasp_sim:fig5_main",
    "fig6": "experiments.adapgrasp_sim:fig6_main",
    "safety-table1": "experiments.clutter:table1_main",
    "safety-table2": "experiments.clutter:table2_main",
}

PAPER = {
    "table5": {"without": {"unstable": 30, "damaged": 24, "success": 166, "trials": 220},
               "with": {"unstable": 9, "damaged": 2, "success": 209, "trials": 220}},
    "table4": {"single": {"success": 92, "trials": 100}, "multi": {"success": 88, "trials": 100}},
}
FIG5_OBJECTS = ("apple", "plastic_cup", "toothpaste")
FIG6_OBJECTS = ("eggplant", "banana", "screwdriver", "spoon")


# Which predictions are Algorithm 1's candidates: the TOP_K best by score with a score of at least
# DEFAULT_THRESHOLD and at least RELATIVE x the best score. The paper's detector is thresholded
# at an absolute score; a model trained for minutes on a CPU is not calibrated (its best scores
# sit near 0.3), so an absolute 0.5 would leave it without candidates.
DEFAULT_THRESHOLD = 0.1
RELATIVE = 0.75
TOP_K = 10
MAX_GRIP_DEPTH = 0.03        # m, pads at most this far below the seen top surface (see `grasp_height`)
PAD_CLEARANCE = 0.001        # m, the spherical pads stay this far above the table (as `synth.annotate`)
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


def _detector(path: str):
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


def trial_prediction(detector, rgb) -> dict:
    """The detector's predictions on one frame with every query kept (thresholding is Algorithm 1's)."""
    import torch

    from adapgrasp_lite.training import evaluate

    # one thread: the network is small, and on a shared 2-core machine more threads only contend
    # (measured here: 0.15 s with one thread, 1.8 s with two under load)
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return evaluate.predict_image(detector, rgb, threshold=0.0)
    finally:
        torch.set_num_threads(before)


def gripper_limits(gripper="compliant"):
    """`execution.GripperLimits` of a simulated gripper: [0, its max opening]."""
    from adapgrasp_lite.policy import execution
    from adapgrasp_lite.sim import physics as sim

    return execution.GripperLimits(0.0, sim.gripper_spec(gripper).max_width)


def force_threshold(gripper="compliant") -> float:
    """The fixed closing force (N) of the strategy without FGW.

    Chosen as a practitioner would without stiffness knowledge: enough to hold the heaviest,
    most slippery catalogue object with the margin the annotation uses,
    max over categories of HOLD_MARGIN m_max g / (2 mu).
    """
    from adapgrasp_lite.sim import physics as sim
    from adapgrasp_lite.core import catalogue as synth

    spec = sim.gripper_spec(gripper)
    return float(max(sim.HOLD_MARGIN * c["mass"][1] * sim.GRAVITY / (2.0 * c["friction"] * spec.pad_friction)
                     for c in synth.CATALOGUE))


def grasp_height(top_z: float, gripper="compliant") -> float:
    """Height (m) of the gripper frame (pad centres) for a grasp whose surface point is at `top_z`.

    The depth camera sees the object's top; the table plane (z = 0 in the robot frame) is known.
    The pads go down to the middle of the object's height, at most MAX_GRIP_DEPTH below its top,
    and the spherical pads (radius `pad_radius`) never come closer than PAD_CLEARANCE to the table.
    """
    from adapgrasp_lite.sim import physics as sim

    spec = sim.gripper_spec(gripper)
    z = top_z - min(top_z / 2.0, MAX_GRIP_DEPTH)
    return float(max(z, spec.pad_radius + PAD_CLEARANCE))


def grasp_point(plan, cam_to_world, gripper="compliant"):
    """Where the gripper frame goes for a plan, and the factor its widths scale by.

    Algorithm 1 back-projects the grasp pixel at the depth of the surface the camera sees (the
    object's top). The pads close lower, at `grasp_height`; the point there is the one on the same
    camera ray (the pixel is the projection of the grasp centre, not of the top above it), and a
    width seen at the surface depth spans (depth there / surface depth) as much at that height.
    Returns (position (3,) m, scale).
    """
    T = np.asarray(cam_to_world, dtype=np.float64)
    origin, p_top = T[:3, 3], np.asarray(plan.position_robot, dtype=np.float64)
    z = grasp_height(p_top[2], gripper)
    ray = p_top - origin
    if abs(ray[2]) < 1e-9:
        return np.array([p_top[0], p_top[1], z]), 1.0
    t = (z - origin[2]) / ray[2]          # p_top is t = 1; depth (camera z) scales with t
    return origin + t * ray, float(t)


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
                else trial_prediction(_detector(spec.model), rgb))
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
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    with ctx.Pool(min(workers, len(specs)), initializer=_init_worker) as pool:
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
# Results
# --------------------------------------------------------------------------------------------
def results_dir(profile: str) -> Path:
    profiles.get(profile)
    return artifacts.home() / "results" / profile


def write_results(name: str, profile: str, payload: dict, markdown: str) -> Path:
    """Write results/<profile>/<name>.json and .md atomically; returns the JSON path."""
    return results.write(results_dir(profile) / f"{name}.json", payload, markdown)


def load_results(name: str, profile: str) -> dict:
    """The JSON a previous `adapgrasp sim <name>` wrote for `profile`."""
    f = results_dir(profile) / f"{name}.json"
    if not f.exists():
        raise FileNotFoundError(f"{f} does not exist: run `adapgrasp sim {name} --profile {profile}`")
    return json.loads(f.read_text())



# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------
def model_suffix(model) -> str:
    """What a results file name adds for the detector that made it: "" for the profile's own
    model (no --model), "-oracle" for the annotation control, else "-<run folder>-<checkpoint
    stem>-<8 hex of the absolute path>", so that results of different models never overwrite
    each other (or the profile's)."""
    import hashlib
    import re

    if model is None:
        return ""
    if model == ORACLE:
        return "-oracle"
    p = Path(model)
    slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", f"{p.parent.name}-{p.stem}".strip("-"))[:60]
    digest = hashlib.sha256(str(p.resolve()).encode("utf-8", "surrogateescape")).hexdigest()[:8]
    return f"-{slug}-{digest}"


def main(args) -> int:
    """`adapgrasp sim NAME ...`: look NAME up in EXPERIMENTS and call its `module:function(args)`."""
    name = args.experiment
    if name not in EXPERIMENTS:
        return errors.fail("sim", f"unknown experiment {name!r}; choose one of {', '.join(EXPERIMENTS)}", 2)
    try:
        profiles.get(args.profile)
    except ValueError as e:
        return errors.fail("sim", str(e), 2)
    if getattr(args, "trials", None) is not None and args.trials < 1:
        return errors.fail("sim", f"--trials must be >= 1, got {args.trials}", 2)
    if getattr(args, "workers", 2) is not None and args.workers < 1:
        return errors.fail("sim", f"--workers must be >= 1, got {args.workers}", 2)
    model = getattr(args, "model", None)
    if model is not None and model != ORACLE and not Path(model).is_file():
        return errors.fail("sim", f"--model {model}: no such checkpoint file (or '{ORACLE}' for the annotation control)", 2)
    mod, fn = EXPERIMENTS[name].split(":")
    try:
        func = getattr(importlib.import_module(f"adapgrasp_lite.{mod}"), fn)
    except (ImportError, AttributeError) as e:
        return errors.fail("sim", f"experiment {name!r} is not available ({mod}:{fn}: {e})", 1)
    try:
        return int(func(args) or 0)
    except (FileNotFoundError, ValueError) as e:
        return errors.fail("sim", str(e), 1)


# --------------------------------------------------------------------------------------------
# The experiments
# --------------------------------------------------------------------------------------------
def _seed(base: int, cell: int, i: int) -> int:
    return int(base + 1000 * cell + i)


def table5(models: dict, trials: int, workers: int = 2, seed: int = 0, categories=None,
           progress: bool = True) -> dict:
    """AdapGrasp Table V: each category x `trials`, the model with FGW & GAW vs the one without.

    models: {"with": ckpt, "without": ckpt}. "without" orders by score (its GAW is uniform) and
    closes to the force threshold; "with" orders by GAW and closes to FGW. Same scenes for both.
    Returns {"rows": {variant: counts}, "per_category": {variant: {name: counts}}, "trials": [...]}.
    """
    from adapgrasp_lite.core import catalogue as synth

    cats = list(range(len(synth.CATALOGUE))) if categories is None else list(categories)
    variants = {"without": dict(use_fgw=False, order="score"), "with": dict(use_fgw=True, order="gaw")}
    specs = [TrialSpec(model=models[v], categories=(c,), seed=_seed(seed, c, i), label=v, **kw)
             for v, kw in variants.items() for c in cats for i in range(trials)]
    res = run_trials(specs, workers, progress, desc="table5")
    out = {"rows": {}, "per_category": {}, "trials": [_slim(r) for r in res]}
    for v in variants:
        rv = [r for r in res if r["label"] == v]
        out["rows"][v] = count_outcomes(rv)
        out["per_category"][v] = {synth.CATEGORY_NAMES[c]: count_outcomes([r for r in rv if r["categories"] == [c]])
                                  for c in cats}
    return out


def table4(model: str, trials: int, workers: int = 2, seed: int = 0, progress: bool = True) -> dict:
    """AdapGrasp Table IV: unseen categories (`synth.UNSEEN_IDS`), single- and multi-object scenes.

    Single: `trials` scenes of one unseen object (cycling through the unseen categories).
    Multi: `trials` scenes of the unseen split's kind (`synth.scene.sample_scene(unseen=True)`) with
    2 or 3 objects; one grasp per scene, on whatever object Algorithm 1 picks.
    """
    from adapgrasp_lite.core import catalogue as synth

    unseen = list(synth.UNSEEN_IDS)
    single = [TrialSpec(model=model, categories=(unseen[i % len(unseen)],), seed=_seed(seed, 100, i), label="single")
              for i in range(trials)]
    multi = [TrialSpec(model=model, categories=(), seed=_seed(seed, 200, i), label="multi", scene="multi-unseen")
             for i in range(trials)]
    res = run_trials(single + multi, workers, progress, desc="table4")
    return {"rows": {k: count_outcomes([r for r in res if r["label"] == k]) for k in ("single", "multi")},
            "trials": [_slim(r) for r in res]}


def fig5(model: str, trials: int = 1, workers: int = 2, seed: int = 0, progress: bool = True) -> dict:
    """AdapGrasp Fig. 5: rigid without FGW, compliant without FGW, compliant with FGW on three objects.

    The same detection (the FGW model) and grasp position in every column; only the gripper and
    the closing rule change. Returns per object and column the trials (peak force, damage limit, outcome).
    """
    from adapgrasp_lite.core import catalogue as synth

    cols = {"rigid, no FGW": dict(gripper="rigid", use_fgw=False),
            "compliant, no FGW": dict(gripper="compliant", use_fgw=False),
            "compliant, FGW": dict(gripper="compliant", use_fgw=True)}
    specs = [TrialSpec(model=model, categories=(synth.category(name)["id"],), seed=_seed(seed, 300 + j, i),
                       label=f"{name}|{col}", keep_frames=(i == 0), trace=(i == 0), **kw)
             for j, name in enumerate(FIG5_OBJECTS) for col, kw in cols.items() for i in range(trials)]
    res = run_trials(specs, workers, progress, desc="fig5")
    return {"columns": list(cols), "objects": list(FIG5_OBJECTS), "trials": res}


def fig6(models: dict, trials: int = 1, workers: int = 2, seed: int = 0, progress: bool = True) -> dict:
    """AdapGrasp Fig. 6: where the grasp lands with and without GAW, on four elongated objects.

    Columns: "without GAW" (the model trained without FGW & GAW: score order, force closing),
    "with GAW" (the full model, GAW order, FGW), and "GAW ignored" (the full model in score
    order with FGW: isolates the ordering). Same scenes in every column.
    """
    from adapgrasp_lite.core import catalogue as synth

    cols = {"without GAW": dict(model=models["without"], use_fgw=False, order="score"),
            "GAW ignored": dict(model=models["with"], use_fgw=True, order="score"),
            "with GAW": dict(model=models["with"], use_fgw=True, order="gaw")}
    specs = [TrialSpec(categories=(synth.category(name)["id"],), seed=_seed(seed, 400 + j, i),
                       label=f"{name}|{col}", keep_frames=(i == 0), **kw)
             for j, name in enumerate(FIG6_OBJECTS) for col, kw in cols.items() for i in range(trials)]
    res = run_trials(specs, workers, progress, desc="fig6")
    return {"columns": list(cols), "objects": list(FIG6_OBJECTS), "trials": res}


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
    from adapgrasp_lite.core import grasp as G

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


def _slim(r: dict) -> dict:
    """A trial result without its image arrays (for JSON)."""
    return {k: v for k, v in r.items() if k not in ("rgb", "prediction")}


# --------------------------------------------------------------------------------------------
# Markdown
# --------------------------------------------------------------------------------------------
def table5_markdown(t: dict) -> str:
    rows = []
    for v, name in (("without", "Without FGW&GAW"), ("with", "With FGW&GAW")):
        c, pp = t["rows"][v], PAPER["table5"][v]
        rows.append([name, c["unstable"], c["damaged"], c["success"], c["no_grasp"],
                     f"{c['accuracy']:.1f} ({c['success']}/{c['trials']})",
                     f"{100 * pp['success'] / pp['trials']:.1f} ({pp['success']}/{pp['trials']})"])
    return results.markdown_table(["Method", "Unstable", "Damaged", "Success", "No grasp", "Accuracy (%)", "Paper (%)"], rows)


def table4_markdown(t: dict) -> str:
    rows = []
    for k, name in (("single", "Single object"), ("multi", "Multiple objects")):
        c, pp = t["rows"][k], PAPER["table4"][k]
        rows.append([name, c["success"], c["trials"] - c["success"], c["damaged"], c["unstable"], c["no_grasp"],
                     f"{c['accuracy']:.1f} ({c['success']}/{c['trials']})",
                     f"{100 * pp['success'] / pp['trials']:.0f} ({pp['success']}/{pp['trials']})"])
    return results.markdown_table(["Method", "Success", "Failure", "of which damaged", "unstable", "no grasp",
                           "Accuracy (%)", "Paper (%)"], rows)


def figure_summary(f: dict) -> list:
    """Rows [object, column, outcomes, mean peak force (N), damage limit (N)] for fig5/fig6 results."""
    rows = []
    for obj in f["objects"]:
        for col in f["columns"]:
            rs = [r for r in f["trials"] if r["label"] == f"{obj}|{col}"]
            peaks = [r["sim"]["peak_force"] for r in rs if "sim" in r]
            lim = next((r["sim"]["damage_force"] for r in rs if "sim" in r), float("nan"))
            oc = ", ".join(r["outcome"] for r in rs)
            rows.append([obj, col, oc, float(np.mean(peaks)) if peaks else float("nan"), float(lim)])
    return rows


def figure_markdown(f: dict) -> str:
    return results.markdown_table(["Object", "Column", "Outcome(s)", "Peak force (N)", "Damage limit (N)"], figure_summary(f))


# --------------------------------------------------------------------------------------------
# CLI entries
# --------------------------------------------------------------------------------------------
# Trials per row of Table IV and per cell of Figs. 5 and 6 (Table V uses the profile's sim_trials
# per category): the paper's 100 per Table IV row in `paper`, fewer in `book` for the CI budget.
TABLE4_TRIALS = {"smoke": 2, "book": 50, "paper": 100}
FIGURE_TRIALS = {"smoke": 1, "book": 3, "paper": 10}


def default_trials(name: str, profile: str) -> int:
    """Trials per cell of experiment `name` in `profile` (see TABLE4_TRIALS, FIGURE_TRIALS)."""
    prof = profiles.get(profile)
    if name == "table5":
        return prof.sim_trials
    return (TABLE4_TRIALS if name == "table4" else FIGURE_TRIALS)[prof.name]


def resolve_models(profile: str, model: str | None = None, need_without: bool = True, progress: bool = True) -> dict:
    """{"with": ckpt, "without": ckpt or None}: `model` (or the profile's checkpoint) and the
    profile's model trained without FGW & GAW; ORACLE for both when model is ORACLE."""
    if model == ORACLE:
        return {"with": ORACLE, "without": ORACLE}
    if model is None:
        with_ = str(artifacts.ensure_checkpoint("adapgrasp", profile, progress=progress))
    else:
        with_ = str(model)
    without = None
    if need_without:
        without = str(artifacts.ensure_checkpoint("adapgrasp", profile, tag=artifacts.NO_FGW_GAW_TAG, fgw_gaw=False,
                                                  progress=progress))
    return {"with": with_, "without": without}


def checkpoint_info(path: str) -> dict:
    """What a results file records of a detector: its epoch and training settings (profile, epochs,
    FGW & GAW on or off, the dataset generator settings); {"oracle": True} for the control."""
    if path == ORACLE:
        return {"oracle": True}
    from adapgrasp_lite.models.checkpoint import load_checkpoint

    st = load_checkpoint(path)
    s = st["settings"]
    return {"path": str(path), "epoch": st["epoch"], "profile": s.get("profile"), "epochs": s.get("epochs"),
            "preset": s.get("preset"), "fgw_gaw": s.get("fgw_gaw"), "dn": s.get("dn"),
            "dataset": s.get("dataset", {}).get("settings")}


def run_named(name: str, profile: str, model: str | None = None, trials: int | None = None, workers: int = 2,
              progress: bool = True, categories=None, write: bool = True, baseline: str | None = None,
              tag: str = "") -> dict:
    """Run experiment `name` (table4 | table5 | fig5 | fig6) as `adapgrasp sim NAME` does and
    return its payload; with `write`, also results/<profile>/<name>.json (provenance) and .md.

    `categories` restricts Table V to some category ids (the smoke profile's chapters use it; the
    payload records it). The files are named <name><model_suffix(model)><tag>: <name>-oracle for
    the control, a suffix naming the checkpoint for --model.
    `baseline` overrides the "without FGW & GAW" checkpoint of Table V and Fig. 6 (default: the
    profile's model trained without them); `tag` is appended to the results file name.
    """
    if name not in ("table4", "table5", "fig5", "fig6"):
        raise ValueError(f"unknown AdapGrasp experiment {name!r}; choose table4, table5, fig5 or fig6")
    t0 = time.time()
    prof = profiles.get(profile)
    n = default_trials(name, profile) if trials is None else int(trials)
    if n < 1:
        raise ValueError(f"trials must be >= 1, got {n}")
    need = name in ("table5", "fig6") and baseline is None
    models = resolve_models(profile, model, need_without=need, progress=progress)
    if baseline is not None:
        models["without"] = str(baseline)
    if name == "table5":
        payload = table5(models, n, workers, seed=prof.seed, categories=categories, progress=progress)
        md = table5_markdown(payload)
    elif name == "table4":
        payload = table4(models["with"], n, workers, seed=prof.seed, progress=progress)
        md = table4_markdown(payload)
    else:
        f = (fig5(models["with"], n, workers, seed=prof.seed, progress=progress) if name == "fig5"
             else fig6(models, n, workers, seed=prof.seed, progress=progress))
        payload, md = f, figure_markdown(f)
    cmd = f"adapgrasp sim {name} --profile {profile} --trials {n} --workers {workers}"
    if model is not None:
        cmd += f" --model {model}"
    if baseline is not None:   # not a CLI option: name the library call that made the file
        cmd = (f"python -c \"from adapgrasp_lite.experiments import adapgrasp_sim as experiments; experiments.run_named({name!r}, {profile!r}, "
               f"model={model!r}, baseline={str(baseline)!r}, trials={n}, workers={workers}, tag={tag!r})\"")
    data = artifacts.dataset_dir(profile)
    meta = {"models": models, "model_info": {k: checkpoint_info(v) for k, v in models.items() if v is not None},
            "trials_per_cell": n, "categories": None if categories is None else list(categories),
            "force_threshold_N": force_threshold(), "threshold": DEFAULT_THRESHOLD, "relative": RELATIVE,
            "top_k": TOP_K,
            "provenance": results.provenance(cmd, profile, [prof.seed], data_dir=data if data.exists() else None,
                                               started=t0)}
    payload.update(meta)
    if write:
        slim = {**payload, "trials": [_slim(r) for r in payload["trials"]]}
        fname = name + model_suffix(model) + tag   # a run of another model never overwrites the profile's
        payload["results_file"] = artifacts.project_relative(write_results(fname, profile, slim, md))
    payload["markdown"] = md
    return payload


def _cli(name: str):
    def entry(args) -> int:
        r = run_named(name, args.profile, model=args.model, trials=args.trials, workers=args.workers)
        print(r["markdown"])
        print(f"wrote {r['results_file']}")
        return 0

    entry.__name__ = f"{name}_main"
    entry.__doc__ = f"`adapgrasp sim {name}`: see `run_named`."
    return entry


table4_main, table5_main, fig5_main, fig6_main = (_cli(n) for n in ("table4", "table5", "fig5", "fig6"))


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
