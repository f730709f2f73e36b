"""The safety paper's experiments in clutter: Table I (depth prioritization) and Table II (the marker gate).

The scenes, the hand and the gripper are `experiments.clutter_world`; the detectors `experiments.detectors`;
the marker sweep beyond the paper `experiments.marker_sweep`. This module holds the trial loops, the
two tables, their summaries and commands, and the process pool that runs them.

Kept as one module (about 480 lines): one experiment pipeline, so that a table's trials, summary
and command read in one place.

Trials (Table I): detect on the rendered frame, let `safety.SafetyStrategy` pick (with or without
depth prioritization), plan the grasp with AdapGrasp's Algorithm 1 steps (`execution.plan_grasp`:
ExtractDepth, PixelToCamera, ProjectWidthToRobot), then a floating parallel-jaw gripper opens to w,
descends, closes (with a force limit, as the safety paper's gripper, or to FGW) and lifts. A
collision is any contact between a gripper link and an object other than the target (the instance
under the grasp centre) during the descent and the closing (`p.getContactPoints`). A grasp succeeds
when an object rises with the gripper. Trials (Table II): the hand is held above the pile, with or
without its marker, and the gate must stop the robot exactly when the marker is seen.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from adapgrasp_lite.experiments.detectors import REFERENCE, make_detector
from adapgrasp_lite.experiments.marker_sweep import marker_robustness
from adapgrasp_lite.experiments.clutter_world import (HAND_SEED, MARKER_DICT, SCENE_SEED, ClutterWorld, GripperConfig, HandPose,
                                              SimFrame, WorldConfig, execute_grasp)
from adapgrasp_lite.core import intervals, mechanics, profiles
from adapgrasp_lite.util import cpu_dispatch
from adapgrasp_lite.experiments import adapgrasp_trials

# --- trials ------------------------------------------------------------------------------------------

# Scale of the safety experiments per profile: Table I scenes x objects x attempts, Table II
# scenarios x tests, repetitions per point of the marker-robustness sweep.
PAPER_TABLE1 = {  # safety paper, Table I (GR-ConvNet, real robot): per scene, out of 10
    "gc_r": [5, 3, 5, 4, 3, 4, 4, 3, 3, 2], "g_acc": [4, 6, 5, 5, 7, 5, 6, 6, 7, 7],
    "dpgc_r": [2, 4, 3, 2, 1, 2, 3, 3, 1, 3], "dpg_acc": [10, 8, 6, 8, 9, 8, 6, 7, 9, 7],
}
PAPER_TABLE2 = {  # safety paper, Table II: per scenario, out of 10 (rows printed as FPP-R / FPP-Acc)
    "fpd_r": [8, 9, 7, 8, 8, 10, 10, 8, 9, 7], "fpp_r": [9, 8, 7, 9, 9, 8, 8, 10, 7, 8],
}


def safety_config(world: WorldConfig = WorldConfig(), depth_prioritization: bool = True,
                  aruco_gate: bool = True):
    """The strategy's settings for this set-up.

    D_max: the tray floor plus 5 mm (anything deeper is the table outside the tray or a depth error);
    D_min: 35 cm above the table, the ceiling of the arm's safe workspace (the hand is held below it).
    """
    from adapgrasp_lite.policy.safety import SafetyConfig

    floor_depth = world.camera_height - world.tray_thickness
    return SafetyConfig(d_min=world.camera_height - 0.35, d_max=floor_depth + 0.005,
                        depth_prioritization=depth_prioritization, aruco_gate=aruco_gate,
                        aruco_dictionary=MARKER_DICT)


def target_of(frame: SimFrame, objects, g):
    """The object body under grasp g's centre pixel (None for background, tray or the hand)."""
    u, v = int(round(g[0])), int(round(g[1]))
    if not (0 <= v < frame.mask.shape[0] and 0 <= u < frame.mask.shape[1]):
        return None
    i = int(frame.mask[v, u])
    return objects[i - 1] if 1 <= i <= len(objects) else None


def run_scene(seed: int, detector, depth_prioritization: bool, n_objects: int = 10, max_attempts: int = 10,
              use_fgw: bool = False, world_config: WorldConfig = WorldConfig(),
              gripper_config: GripperConfig = GripperConfig(), keep_frames: bool = False,
              retry_radius: float = 10.0) -> dict:
    """One Table I trial: grasp until the tray is empty or `max_attempts` attempts are spent.

    The robot does not repeat a grasp that failed: candidates whose centre lies within `retry_radius`
    pixels of an earlier failed grasp are skipped (in a scene that did not change, the detector
    would send the gripper to the same place again). Both conditions use the same rule.

    detector: callable(rgb, depth) -> prediction dict. use_fgw False closes until the force limit
    (the safety paper's gripper), True closes to FGW.
    Returns dict(seed, objects, attempts [per attempt record], grasped, collisions, frames [if kept]).
    """
    from adapgrasp_lite.policy import execution
    from adapgrasp_lite.policy.safety import GRASP, SafetyStrategy

    strategy = SafetyStrategy(safety_config(world_config, depth_prioritization))

    limits = execution.GripperLimits(min_width=0.0, max_width=mechanics.gripper_spec(gripper_config.kind).max_width)
    records, frames, failed = [], [], []
    with ClutterWorld(seed, n_objects, world_config) as w:
        n0 = len(w.objects)
        for a in range(max_attempts):
            if not w.objects:
                break
            f = w.render()
            dec = strategy.decide(f.rgb, f.depth, detector=detector)
            rec = {"attempt": a, "action": dec.action, "reason": dec.reason, "collision": False,
                   "success": False, "grasped": 0, "knocked_out": 0}
            if keep_frames:
                frames.append((f, dec))
            if dec.action != GRASP:
                records.append(rec)
                break  # the scene does not change while the robot stands still
            plan = None
            for g, idx in zip(dec.grasps, dec.index):
                if any(np.hypot(g[0] - fx, g[1] - fy) < retry_radius for fx, fy in failed):
                    continue
                try:
                    plan = execution.plan_grasp(g, f.depth, w.K, w.cam_to_world, limits, use_fgw=use_fgw,
                                                index=int(idx))
                    break
                except execution.SkipCandidate:
                    continue
            if plan is None:
                rec.update(action="stop", reason="no_plannable_candidate")
                records.append(rec)
                break
            target = target_of(f, w.objects, plan.grasp)
            out = execute_grasp(w, plan, target, gripper_config)
            rec.update(grasp=[float(v) for v in plan.grasp], depth=float(plan.depth),
                       on_object=target is not None, collision=out["collision"],
                       collided_with=len(out["collided_with"]), success=out["success"],
                       grasped=len(out["grasped"]), knocked_out=w.remove_outside())
            records.append(rec)
            if not out["success"]:
                failed.append((float(plan.grasp[0]), float(plan.grasp[1])))
    return {"seed": seed, "objects": n0, "attempts": records,
            "grasped": min(n0, sum(r["grasped"] for r in records)),
            "collisions": sum(bool(r["collision"]) for r in records),
            "frames": frames if keep_frames else None}


def hand_poses(seed: int, n: int, world: WorldConfig = WorldConfig(), max_tilt: float = 0.6) -> list:
    """`n` hand poses above the pile: palm over the tray, 16-26 cm above its floor, any yaw, tilt
    (roll, pitch) uniform in +-max_tilt radians."""
    r = np.random.default_rng(seed)
    a = world.tray_inner / 2 - 0.02
    floor = world.tray_thickness
    return [HandPose(float(r.uniform(-a, a)), float(r.uniform(-a, a)), float(floor + r.uniform(0.16, 0.26)),
                     float(r.uniform(-np.pi, np.pi)), float(r.uniform(-max_tilt, max_tilt)),
                     float(r.uniform(-max_tilt, max_tilt))) for _ in range(n)]


def on_hand(frame: SimFrame, g) -> bool:
    """Does grasp g's centre pixel lie on the hand (its instance mask)?"""
    u, v = int(round(g[0])), int(round(g[1]))
    return (frame.hand_id > 0 and 0 <= v < frame.mask.shape[0] and 0 <= u < frame.mask.shape[1]
            and int(frame.mask[v, u]) == frame.hand_id)


def run_hand_scenario(seed: int, detector, tests: int = 10, n_objects: int = 10,
                      world_config: WorldConfig = WorldConfig(), keep_frames: bool = False) -> dict:
    """One Table II scenario: a clutter scene and `tests` hand poses, each rendered without and with the marker.

    detector: a callable (rgb, depth) -> prediction dict, or {name: callable} to run several detectors
    on the same rendered frames (the frames do not depend on the detector).
    Per test: `fpd` the detector's best-scoring grasp lies on the hand (no marker, no protection);
    `fpd_dp` the first candidate after the safe range and depth prioritization lies on the hand;
    `wrongful_stop` the gate stopped on the frame without a marker; `stopped` the gate stopped on the
    frame with the marker; `hand_grasp_protected` with protection the robot would still grasp the hand;
    `marker_in_view` the marker's four corners project inside the image.
    Returns {seed, tests, frames} for one callable, {seed, models: {name: {seed, tests}}} for a dict.
    """
    from adapgrasp_lite.policy.safety import GRASP, SafetyStrategy

    dets = detector if isinstance(detector, dict) else {"_": detector}
    no_gate = SafetyStrategy(safety_config(world_config, depth_prioritization=True, aruco_gate=False))
    gate = SafetyStrategy(safety_config(world_config, depth_prioritization=True, aruco_gate=True))
    records, frames = {n: [] for n in dets}, []
    with ClutterWorld(seed, n_objects, world_config) as w:
        for t, pose in enumerate(hand_poses(HAND_SEED + seed, tests, world_config)):
            w.add_hand(pose, marker=False)
            f = w.render()
            w.add_hand(pose, marker=True)
            fm = w.render()
            in_view = w.marker_in_view()
            for name, det in dets.items():
                pred = det(f.rgb, f.depth)
                g = np.asarray(pred["grasps"], dtype=np.float64).reshape(-1, 7)
                s = np.asarray(pred["scores"], dtype=np.float64).reshape(-1)
                d0 = no_gate.decide(f.rgb, f.depth, predictions=pred)
                dm = gate.decide(fm.rgb, fm.depth, detector=det)
                stopped = dm.reason == "marker"
                records[name].append({
                    "test": t, "pose": [pose.x, pose.y, pose.z, pose.yaw, pose.roll, pose.pitch],
                    "hand_pixels": int((f.mask == f.hand_id).sum()),
                    "fpd": bool(len(g) and on_hand(f, g[int(np.argmax(s))])),
                    "fpd_dp": bool(d0.action == GRASP and on_hand(f, d0.best)),
                    "wrongful_stop": gate.decide(f.rgb, f.depth, predictions=pred).reason == "marker",
                    "stopped": stopped, "reason": dm.reason, "marker_in_view": in_view,
                    "missed_in_view": bool(in_view and not stopped),
                    "hand_grasp_protected": bool(dm.action == GRASP and on_hand(fm, dm.best))})
                if keep_frames:
                    frames.append((name, f, pred, d0, fm, dm))
    if isinstance(detector, dict):
        return {"seed": seed, "models": {n: {"seed": seed, "tests": r} for n, r in records.items()}}
    return {"seed": seed, "tests": records["_"], "frames": frames if keep_frames else None}


_WORKER_DETECTORS: dict = {}


def _init_worker():
    import torch

    torch.set_num_threads(1)


def _job(job):
    """(kind, detector or checkpoint path, seed, option, scale dict) -> result without frames.
    In a worker process the detector comes as a checkpoint path and is loaded once per worker."""
    kind, det, seed, option, sc = job

    def load(spec):
        if callable(spec):
            return spec
        if str(spec) not in _WORKER_DETECTORS:
            _WORKER_DETECTORS[str(spec)] = make_detector(spec)
        return _WORKER_DETECTORS[str(spec)]

    det = {n: load(d) for n, d in det.items()} if isinstance(det, dict) else load(det)
    if kind == "scene":
        return run_scene(seed, det, option, n_objects=sc["objects"], max_attempts=sc["attempts"])
    return run_hand_scenario(seed, det, tests=sc["tests"], n_objects=sc["objects"])


def _map(jobs, workers: int, desc: str, progress: bool):
    from tqdm import tqdm

    spec = jobs[0][1] if jobs else None
    in_process = callable(spec) or (isinstance(spec, dict) and any(callable(d) for d in spec.values()))
    if workers <= 1 or len(jobs) <= 1 or in_process:
        return [_job(j) for j in tqdm(jobs, desc=desc, disable=not progress)]
    # spawn: a forked child of a process that already ran torch can deadlock in its thread pool
    from adapgrasp_lite.util import workers as _workers

    with _workers.pool(min(workers, len(jobs)), initializer=_init_worker) as pool:
        return list(tqdm(pool.imap(_job, jobs, chunksize=1), total=len(jobs), desc=desc, disable=not progress))


# --- Table I ---------------------------------------------------------------------------------------

def table1(detectors: dict, profile: str = "book", scenes: int | None = None, workers: int = 1,
           progress: bool = True) -> dict:
    """Safety Table I: for each detector {name: checkpoint}, the same scenes with and without depth
    prioritization. `detectors`: {name: checkpoint path, or a callable (rgb, depth) -> prediction dict
    (run in this process)}. Per scene, out of 10 as in the paper: GC-R = attempts with a collision / attempts
    allowed, G-Acc = objects grasped / objects in the tray (DPGC-R, DPG-Acc with prioritization)."""
    sc = dict(profiles.get(profile).safety)
    if scenes is not None:
        sc["scenes"] = scenes
    seeds = [SCENE_SEED + i for i in range(sc["scenes"])]
    out = {"scale": sc, "seeds": seeds, "models": {}}
    for name, det in detectors.items():
        jobs = [("scene", det if callable(det) else str(det), s, dp, sc) for dp in (False, True) for s in seeds]
        res = _map(jobs, workers, f"Table I {name}", progress)
        plain, dp = res[:len(seeds)], res[len(seeds):]
        out["models"][name] = summarize_table1(plain, dp, sc["attempts"])
        out["models"][name]["detector"] = getattr(det, "__name__", str(det))
    return out


def summarize_table1(plain: list, dp: list, attempts: int) -> dict:
    """Per-scene counts and overall percentages from `run_scene` results without / with prioritization."""
    def rows(rs):
        return ([r["collisions"] for r in rs], [r["grasped"] for r in rs], [r["objects"] for r in rs])

    c0, g0, n0 = rows(plain)
    c1, g1, n1 = rows(dp)
    pct = lambda a, b: 100.0 * sum(a) / max(sum(b), 1)  # noqa: E731
    return {
        "gc_r": c0, "g_acc": g0, "dpgc_r": c1, "dpg_acc": g1, "objects": n0, "attempts": attempts,
        "overall": {"gc_r": pct(c0, [attempts] * len(c0)), "g_acc": pct(g0, n0),
                    "dpgc_r": pct(c1, [attempts] * len(c1)), "dpg_acc": pct(g1, n1)},
        "marker_stops": sum(a["reason"] == "marker" for r in plain + dp for a in r["attempts"]),
        "scenes": [{"seed": a["seed"], "plain": a["attempts"], "dp": b["attempts"]} for a, b in zip(plain, dp)],
    }


def _scenario_header(name: str, n: int) -> list[str]:
    """The heading and the header rows of one detector's per-scenario table (n scenarios)."""
    return [f"**{name}**", "", "| Scenario | " + " | ".join(str(i + 1) for i in range(n))
            + " | Overall (%) | 95 % interval |", "|---" * (n + 3) + "|"]


def _overall_cells(k: int, n: int) -> str:
    """'52.0 | 42.3–61.5': the overall rate k / n in percent and its Wilson interval."""
    lo, hi = intervals.wilson(k, n)
    return f"{100.0 * k / max(n, 1):.1f} | {lo:.1f}–{hi:.1f}"


def table1_markdown(t: dict) -> str:
    lines = []
    for name, m in t["models"].items():
        n = len(m["gc_r"])
        lines += _scenario_header(name, n)
        for key, label, den in (("gc_r", "GC-R", "attempts"), ("g_acc", "G-Acc", "objects"),
                                ("dpgc_r", "DPGC-R", "attempts"), ("dpg_acc", "DPG-Acc", "objects")):
            dens = [m["attempts"]] * n if den == "attempts" else m["objects"]
            cells = [f"{v}/{d}" for v, d in zip(m[key], dens)]
            lines.append(f"| {label} | " + " | ".join(cells) + f" | {_overall_cells(sum(m[key]), sum(dens))} |")
        lines.append("")
    return "\n".join(lines)


# --- Table II --------------------------------------------------------------------------------------

def table2(detectors: dict, profile: str = "book", scenarios: int | None = None, workers: int = 1,
           progress: bool = True) -> dict:
    """Safety Table II: per scenario, FPD-R (best grasp on the hand, no protection) and FPP-R (the gate
    stops the robot, marker on the hand), over `tests` hand poses; plus the wrongful-stop rate."""
    sc = dict(profiles.get(profile).safety)
    if scenarios is not None:
        sc["scenarios"] = scenarios
    seeds = [SCENE_SEED + 500 + i for i in range(sc["scenarios"])]
    out = {"scale": sc, "seeds": seeds, "models": {}}
    specs = {n: d if callable(d) else str(d) for n, d in detectors.items()}
    # every detector sees the same rendered frames: one job per scenario runs them all
    res = _map([("hand", specs, s, None, sc) for s in seeds], workers, "Table II", progress)
    for name, det in detectors.items():
        out["models"][name] = summarize_table2([r["models"][name] for r in res])
        out["models"][name]["detector"] = getattr(det, "__name__", str(det))
    return out


def summarize_table2(res: list) -> dict:
    def col(key):
        return [sum(bool(t[key]) for t in r["tests"]) for r in res]

    n = [len(r["tests"]) for r in res]
    keys = ("fpd", "fpd_dp", "stopped", "wrongful_stop", "hand_grasp_protected", "marker_in_view", "missed_in_view")
    m = {k: col(k) for k in keys}
    m["tests"] = n
    tot = max(sum(n), 1)
    m["overall"] = {k: 100.0 * sum(m[k]) / tot for k in keys}
    m["scenarios"] = [{"seed": r["seed"], "tests": r["tests"]} for r in res]
    return m


def table2_markdown(t: dict) -> str:
    lines = []
    for name, m in t["models"].items():
        k = len(m["tests"])
        lines += _scenario_header(name, k)
        for key, label in (("fpd", "FPD-R (best grasp on the hand, no protection)"),
                           ("fpd_dp", "FPD-R after depth prioritization"),
                           ("stopped", "FPP-R (stopped by the marker)"),
                           ("hand_grasp_protected", "hand still grasped with protection"),
                           ("marker_in_view", "marker wholly inside the image"),
                           ("missed_in_view", "marker wholly inside the image but missed"),
                           ("wrongful_stop", "wrongful stops (no marker)")):
            cells = [f"{v}/{d}" for v, d in zip(m[key], m["tests"])]
            lines.append(f"| {label} | " + " | ".join(cells) + f" | {_overall_cells(sum(m[key]), sum(m['tests']))} |")
        lines.append("")
    return "\n".join(lines)


# --- commands ------------------------------------------------------------------------------------------

# The trained models the safety tables compare (the paper ran GR-ConvNet), in table order.
SAFETY_MODELS = ("grcnn", "adapgrasp")


def profile_detectors(profile: str) -> dict:
    """The detectors of the safety tables: the profile's trained ones and the geometric reference."""
    return {**profile_checkpoints(profile), "depth-blob reference": REFERENCE}


def profile_checkpoints(profile: str) -> dict:
    """{display name: checkpoint path} of the profile's trained detectors (training them if missing)."""
    from adapgrasp_lite.training import artifacts
    from adapgrasp_lite.models import registry

    out = {}
    for model in SAFETY_MODELS:
        run = Path(artifacts.ensure_checkpoint(model, profile, progress=False))
        out[registry.DISPLAY[model]] = run / "checkpoint.pt" if run.is_dir() else run
    return out


def results_path(name: str, profile: str) -> Path:
    from adapgrasp_lite.training import artifacts

    return artifacts.home() / "results" / profile / f"{name}.json"


def _write(name: str, profile: str, table: dict, markdown: str, command: str, seeds, started: float,
           source: str | None = None) -> Path:
    from adapgrasp_lite.training import results

    table = dict(table)
    table["provenance"] = results.provenance(command, profile, seeds, started=started, source=source)
    return results.write(results_path(name, profile), table, markdown + "\n")


def _command(which: str, profile: str, detectors, trials, command):
    """What made a result: the CLI line given by the caller, else the Python call that did."""
    if command is not None:
        return command
    names = "default" if detectors is None else sorted(detectors)
    return f"clutter.run_{which}({profile!r}, detectors={names}, trials={trials})"


def run_table1(profile: str, checkpoints: dict | None = None, scenes: int | None = None, workers: int = 1,
               progress: bool = True, command: str | None = None, suffix: str = "") -> dict:
    """Table I with provenance, written to results/<profile>/safety_table1<suffix>.json (+ .md).
    checkpoints: {name: detector spec} (None: the profile's trained detectors and the reference);
    `suffix` names the model of a run with other detectors (`experiments.model_suffix`)."""
    from adapgrasp_lite.training import reuse

    cpu_dispatch.require_portable("adapgrasp sim safety-table1")
    started, source = time.time(), reuse.source_digest()   # the code that runs: its digest now
    cmd = _command("table1", profile, checkpoints, scenes, command)
    checkpoints = profile_detectors(profile) if checkpoints is None else checkpoints
    t = table1(checkpoints, profile, scenes, workers, progress)
    _write("safety_table1" + suffix, profile, t, table1_markdown(t), cmd, t["seeds"], started, source)
    return json.loads(results_path("safety_table1" + suffix, profile).read_text())


def run_table2(profile: str, checkpoints: dict | None = None, scenarios: int | None = None, workers: int = 1,
               progress: bool = True, command: str | None = None, suffix: str = "") -> dict:
    """Table II and the marker-robustness sweep with provenance: results/<profile>/safety_table2<suffix>.json
    (+ .md); `suffix` as in `run_table1`."""
    from adapgrasp_lite.training import reuse

    cpu_dispatch.require_portable("adapgrasp sim safety-table2")
    started, source = time.time(), reuse.source_digest()
    cmd = _command("table2", profile, checkpoints, scenarios, command)
    checkpoints = profile_detectors(profile) if checkpoints is None else checkpoints
    t = table2(checkpoints, profile, scenarios, workers, progress)
    t["robustness"] = marker_robustness(reps=profiles.get(profile).safety["robust_reps"])
    _write("safety_table2" + suffix, profile, t, table2_markdown(t), cmd, t["seeds"], started, source)
    return json.loads(results_path("safety_table2" + suffix, profile).read_text())


def load_or_run(name: str, profile: str, **kw) -> dict:
    """The stored results/<profile>/<name>.json where a rerun here would write the same bits, else
    run it now (and write it).

    Reused exactly when the file's recorded inputs are this build's (`training.reuse.refusal`: the
    library's source, the SHA-256 of the profile's checkpoints, profile, command, numeric stack and
    physics fingerprint); only for the default run (the profile's detectors, all scenes, the
    command `adapgrasp sim <name> --profile <profile>`), which is what the CLI writes there. The
    returned dict has "reused" (the line to show, `reuse.describe`) when it was not run; a run's has
    "not_reused", the reason (`refusal`'s line)."""
    from adapgrasp_lite.training import reuse

    default = not any(kw.get(k) for k in ("checkpoints", "scenes", "scenarios", "suffix", "command"))
    command = f"adapgrasp sim {name.replace('_', '-')} --profile {profile}"
    path = results_path(name, profile)
    why = "it is not the default run" if not default else f"{path.name} does not exist"
    if default and path.exists():
        t = json.loads(path.read_text())
        why = reuse.refusal(t, profile, command, profile_checkpoints(profile).values())
        if why is None:
            return {**t, "reused": reuse.describe(t)}
    if kw.get("checkpoints") is None:  # the defaults are what the CLI runs without --model
        kw.setdefault("command", command)
    return {**(run_table1 if name == "safety_table1" else run_table2)(profile, **kw), "not_reused": why}


def _main(args, which: str) -> int:
    from adapgrasp_lite.util import errors
    from adapgrasp_lite.experiments import adapgrasp_sim as experiments

    cmd = f"sim {which}"
    try:
        profiles.get(args.profile)
    except ValueError as e:
        return errors.fail(cmd, e, 2)
    checkpoints = None  # the profile's trained detectors (and, in Table I, the geometric reference)
    if args.model == adapgrasp_trials.ORACLE:
        return errors.fail(cmd, f"--model {adapgrasp_trials.ORACLE}: the annotation control exists for "
                                f"table4, table5, fig5 and fig6 only (--model)", 2)
    if args.model:
        p = Path(args.model)
        if not p.is_file():
            return errors.fail(cmd, f"checkpoint does not exist ({p})", 2)
        checkpoints = {p.parent.name or p.stem: p}
    run = run_table1 if which == "safety-table1" else run_table2
    suffix = experiments.model_suffix(args.model)
    try:
        line = f"adapgrasp sim {which} --profile {args.profile}" + (f" --model {args.model}" if args.model else "") \
            + (f" --trials {args.trials}" if args.trials else "")
        t = run(args.profile, checkpoints, args.trials, max(1, int(args.workers or 1)), command=line, suffix=suffix)
    except (ValueError, FileNotFoundError) as e:
        return errors.fail(cmd, e)
    name = ("safety_table1" if which == "safety-table1" else "safety_table2") + suffix
    print((table1_markdown if which == "safety-table1" else table2_markdown)(t))
    print(f"wrote {results_path(name, args.profile)}")
    return 0


def table1_main(args) -> int:
    """`adapgrasp sim safety-table1 [--model CKPT] [--profile P] [--trials SCENES] [--workers W]`."""
    return _main(args, "safety-table1")


def table2_main(args) -> int:
    """`adapgrasp sim safety-table2 [--model CKPT] [--profile P] [--trials SCENARIOS] [--workers W]`."""
    return _main(args, "safety-table2")
