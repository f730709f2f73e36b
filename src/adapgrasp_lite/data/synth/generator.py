"""Write AdapGrasp-Sim to disk in the official AdapGraspDataset layout.

Per split S in train, val, test, unseen and image NNNN:

    S_img/NNNN.png      RGB 640 x 480
    S_label/NNNN.json   official label: {"<category>[a]": [[x, y, width_i, width_e, height, angle_deg, rank], ...]}
    S_depth/NNNN.npy    float32 (480, 640) metric depth (camera z), m
    S_mask/NNNN.png     uint8 instance ids (0 background, i = i-th object of the scene JSON)
    S_scene/NNNN.json   the scene (camera, objects, profiles, grasps in world and pixels)

and `dataset.json` at the top (settings, counts, `complete`, and `files`: the size and SHA-256 of
every file, `dataset_json.damaged_files`). Image i of a dataset is drawn from
its own generator seeded by (seed, i), so the bytes do not depend on the number of workers or on
which images were made before. Each file is written atomically and the label last, so an image
counts as done exactly when its label exists; an interrupted run resumes where it stopped.
Rerunning on a complete dataset verifies every file against `files` and makes again exactly the
images with a missing or damaged file.
"""
from __future__ import annotations

import io
import json
import os
import re
from pathlib import Path

import cv2
import numpy as np

from adapgrasp_lite.util import fileio, temporaries
from adapgrasp_lite.core import grasp as G
from adapgrasp_lite.sim import physics as sim
from adapgrasp_lite.data.synth import scene as S
from adapgrasp_lite.core.catalogue import CATEGORY_NAMES, UNSEEN_IDS

SPLITS = ("train", "val", "test", "unseen")
KINDS = ("img", "depth", "mask", "scene", "label")   # write order: the label last
SUFFIX = {"img": ".png", "depth": ".npy", "mask": ".png", "scene": ".json", "label": ".json"}
VERSION = 3   # bump whenever the bytes a seed gives change (catalogue, physics rule, layout)
FRACTIONS = {"val": 0.1, "test": 0.1, "unseen": 0.1}


def split_sizes(images: int) -> dict:
    """Images per split: 10% val, 10% test, 10% unseen (at least one each from 10 images), the rest train."""
    if images < 1:
        raise ValueError(f"images must be >= 1, got {images}")
    sizes = {k: (max(1, int(round(images * f))) if images >= 10 else 0) for k, f in FRACTIONS.items()}
    sizes["train"] = images - sum(sizes.values())
    return {k: sizes[k] for k in SPLITS}


def plan(images: int) -> list[tuple[str, int]]:
    """(split, index within the split) of every global image index 0 .. images-1."""
    out = []
    for split, n in split_sizes(images).items():
        out += [(split, i) for i in range(n)]
    return out


def settings(images: int, seed: int) -> dict:
    """What determines the bytes of a dataset (compared before reusing a folder)."""
    return {"generator": "adapgrasp_lite.synth", "version": VERSION, "images": int(images), "seed": int(seed),
            "image_size": [S.WIDTH, S.HEIGHT], "fov_deg": S.FOV_DEG, "camera_heights": list(S.CAMERA_HEIGHTS),
            "unseen_ids": list(UNSEEN_IDS), "splits": split_sizes(images)}


def paths(root, split: str, index: int) -> dict:
    root = Path(root)
    return {k: root / f"{split}_{k}" / f"{index:04d}{SUFFIX[k]}" for k in KINDS}


def is_complete(root, split: str, index: int) -> bool:
    return all(f.exists() for f in paths(root, split, index).values())


def label_arrays(scene: dict):
    """The label of a scene as (grasps (K, 7), category ids (K,), instances (K,)): instance 1 for a key "<id>a"."""
    g, lab, inst = [], [], []
    for obj in scene["objects"]:
        rows = np.asarray(obj["grasps_px"], dtype=np.float64).reshape(-1, 7)
        g.append(rows)
        lab += [obj["category"]] * len(rows)
        inst += [1 if obj["key"].endswith("a") else 0] * len(rows)
    grasps = np.concatenate(g) if g else G.empty()
    return grasps, np.asarray(lab, dtype=np.int64), np.asarray(inst, dtype=np.int64)


def make_image(seed: int, index: int, split: str, cid: int) -> dict:
    """Everything of one image, as bytes per kind, plus a small summary."""
    rng = np.random.default_rng([seed, index, 0])
    scene = S.sample_scene(rng, unseen=(split == "unseen"))
    S.annotate_scene(scene, np.random.default_rng([seed, index, 1]))
    scene.update({"split": split, "seed": int(seed), "global_index": int(index)})
    world = sim.build_scene(cid, scene)
    rgb, depth, mask = sim.render(world, scene["K"], scene["cam_to_world"], S.WIDTH, S.HEIGHT,
                                  scene["light_direction"])
    ok, png = cv2.imencode(".png", rgb[..., ::-1])
    ok2, mpng = cv2.imencode(".png", mask)
    if not (ok and ok2):
        raise RuntimeError(f"PNG encoding failed for image {index}")
    buf = io.BytesIO()
    np.save(buf, depth.astype(np.float32))
    return {"img": png.tobytes(), "depth": buf.getvalue(), "mask": mpng.tobytes(),
            "scene": (json.dumps(scene, indent=1, sort_keys=True) + "\n").encode(),
            "label": label_arrays(scene)}


def annotation_counts(images: int, seed: int = 0) -> dict:
    """Images, objects and grasps per split that `generate(images, seed)` writes, without rendering.

    The scene and its annotation depend only on (seed, index), not on the render, so these are
    exactly the dataset's counts (used to report the grasp count at the paper's 3000 images).
    """
    out = {k: {"images": 0, "objects": 0, "grasps": 0} for k in SPLITS}
    for gi, (split, _) in enumerate(plan(images)):
        sc = S.sample_scene(np.random.default_rng([seed, gi, 0]), unseen=(split == "unseen"))
        S.annotate_scene(sc, np.random.default_rng([seed, gi, 1]))
        c = out[split]
        c["images"] += 1
        c["objects"] += sum(1 for o in sc["objects"] if o["grasps_px"])
        c["grasps"] += sum(len(o["grasps_px"]) for o in sc["objects"])
    out["total"] = {k: sum(out[s][k] for s in SPLITS) for k in ("images", "objects", "grasps")}
    return out


def write_image(root, split: str, index: int, files: dict) -> None:
    """Write the files of one image, each atomically, the label last (`formats.save_adapgrasp_label`)."""
    from adapgrasp_lite.data.formats import save_adapgrasp_label

    ps = paths(root, split, index)
    for k in KINDS[:-1]:
        fileio.write_bytes(ps[k], files[k])
    save_adapgrasp_label(ps["label"], *files["label"])


# --- worker processes --------------------------------------------------------------------------
_CID = None


def _init_worker():
    global _CID
    _CID = sim.connect()


def _work(job):
    root, seed, gi, split, li = job
    write_image(root, split, li, make_image(seed, gi, split, _CID))
    return gi


def _clean_temporaries(root: Path) -> list[str]:
    """Remove the temporary files an interrupted run left in the split folders: only our atomic
    writes' twins (`temporaries.is_temporary`) of the files this generator writes (`NNNN.<ext>`),
    regular files only, and never through a symlinked split folder or file
    (`temporaries.remove_stale_temporaries`); every other file, hidden or not, is left alone."""
    ours = re.compile(r"\d{4,}\.(png|npy|json)").fullmatch
    gone = []
    for split in SPLITS:
        for k in KINDS:
            d = root / f"{split}_{k}"
            gone += [f"{d.name}/{n}" for n in temporaries.remove_stale_temporaries(d, of=ours)]
    return gone


def _refuse_symlinked_splits(root: Path) -> None:
    """ValueError for a split folder that is a symlink: writing or cleaning through it would
    change another folder (a repair never follows a symlink)."""
    for split in SPLITS:
        for k in KINDS:
            d = root / f"{split}_{k}"
            if d.is_symlink():
                raise ValueError(f"{d} is a symlink (to {os.readlink(d)}); data generate never writes or cleans "
                                 f"through a symlink: replace it with a real folder, or choose another --out")


LOCK_NAME = ".generate.lock"   # inside the output folder; not part of the dataset


# The largest dataset `generate` makes: 33 times the official AdapGraspDataset's 3,000 images,
# about 130 GB and a day of CPU; a larger request is a typo.
MAX_IMAGES = 100_000
# Bytes on disk per image, all five files: data/generated/book holds 600 images in 724 MiB
# (1.27 MB each, most of it the float32 depth map); with 10 % headroom.
BYTES_PER_IMAGE = 1_400_000


def check_request(images: int, seed: int, workers=None) -> None:
    """UsageError naming the flag for an image count, seed or worker count out of range."""
    from adapgrasp_lite.util.errors import UsageError

    if int(images) < 1:
        raise UsageError(f"--images must be >= 1, got {images}")
    if int(images) > MAX_IMAGES:
        raise UsageError(f"--images must be at most {MAX_IMAGES:,}, got {images:,}")
    if int(seed) < 0:
        raise UsageError(f"--seed must be >= 0, got {seed}")
    if workers is not None and int(workers) < 1:
        raise UsageError(f"--workers must be >= 1, got {workers}")


def check_space(root: Path, images: int) -> None:
    """OutputError when the free space under `root` cannot hold `images` images
    (BYTES_PER_IMAGE each, less what the folder's manifest already holds)."""
    import shutil

    from adapgrasp_lite.data.dataset_json import read_meta
    from adapgrasp_lite.data.formats import DatasetError

    try:
        meta = read_meta(root) or {}
    except DatasetError:
        meta = {}
    have = sum(r[0] for r in (meta.get("files") or {}).values())
    need = images * BYTES_PER_IMAGE - have
    free = shutil.disk_usage(root).free
    if need > free:
        raise fileio.OutputError(f"{images:,} images need about {need / 1e9:.1f} GB, and {root} has "
                                 f"{free / 1e9:.1f} GB free; free space or choose a smaller --images")


def generate(out_dir, images: int = 3000, seed: int = 0, workers: int | None = None, progress: bool = True,
             verify: str = "size") -> Path:
    """Generate AdapGrasp-Sim into `out_dir`; returns the folder.

    Skips the work when `dataset.json` says a complete dataset with the same settings is there
    and its files pass `verify` ("size": each file of the manifest exists with its recorded
    size, a stat per file; "hash": also its SHA-256); else makes again exactly the images whose
    files are missing or damaged. Resumes an interrupted run with the same settings; refuses a
    folder holding other data. Arguments and the folder are checked before anything is written.
    A second call on the same folder while one runs waits for it (the lock `.generate.lock`
    lives inside the folder and is removed at the end), then usually skips.
    """
    from adapgrasp_lite.util import fileio, temporaries

    check_request(images, seed, workers)
    root = Path(out_dir)
    fileio.check_output_dir(root, longest_name=f"{max(split_sizes(images).values()):04d}.json")
    check_space(root, images)
    with fileio.folder_lock(root / LOCK_NAME, wait=True):
        return _generate(root, images, seed, workers, progress, verify)


def manifest(root) -> dict:
    """{relative path: [size, SHA-256]} of every file of the dataset's split folders."""
    from adapgrasp_lite.data.dataset_json import file_record

    root = Path(root)
    out = {}
    for split in SPLITS:
        for k in KINDS:
            d = root / f"{split}_{k}"
            if d.is_dir():
                for f in sorted(d.iterdir()):
                    if not f.name.startswith("."):
                        out[f"{d.name}/{f.name}"] = file_record(f)
    return out


def _damaged_images(root: Path, meta: dict, images: int, verify: str) -> set:
    """Global indices of the images that have a file missing, or one the manifest says is damaged."""
    from adapgrasp_lite.data.dataset_json import damaged_files

    bad_rel = {rel for rel, _ in damaged_files(root, meta, hashes=(verify == "hash"))}
    out = set()
    for gi, (split, li) in enumerate(plan(images)):
        ps = paths(root, split, li)
        if any(f"{p.parent.name}/{p.name}" in bad_rel or not p.is_file() for p in ps.values()):
            out.add(gi)
    return out


def _generate(root: Path, images: int, seed: int, workers, progress: bool, verify: str = "size") -> Path:
    from adapgrasp_lite.data.dataset_json import read_meta
    from adapgrasp_lite.data.formats import DatasetError

    want = settings(images, seed)
    meta_path = root / "dataset.json"
    stale = False
    repair = None   # global indices to make again in a complete dataset
    if meta_path.exists() or meta_path.is_symlink():
        try:
            meta = read_meta(root)
        except DatasetError as e:
            raise ValueError(str(e)) from None
        have = meta.get("settings") or {}
        if have != want:
            same_request = all(have.get(k) == want[k] for k in ("generator", "images", "seed"))
            if not same_request:
                from adapgrasp_lite.util import errors

                diff = errors.diff_fields({k: have.get(k) for k in ("generator", "images", "seed")},
                                          {k: want[k] for k in ("generator", "images", "seed")})
                raise ValueError(f"{root} holds a dataset made with other settings ({errors.diff_line(diff)}); "
                                 f"choose another --out or delete it")
            # the same request answered by an older version of this generator: stale. Make every
            # image again, overwriting file by file (atomic renames, the same file names), so that
            # a reader of the old folder never meets a missing file.
            stale = True
        elif meta.get("regenerating"):
            stale = True  # an interrupted regeneration: older files may remain, make them all again
        elif meta.get("complete"):
            repair = _damaged_images(root, meta, images, verify)
            if not repair and "files" in meta:
                return root
    elif root.exists() and any(f.name != LOCK_NAME for f in root.iterdir()):
        raise ValueError(f"{root} is not empty and has no dataset.json; choose an empty or new folder")
    root.mkdir(parents=True, exist_ok=True)
    _refuse_symlinked_splits(root)
    _clean_temporaries(root)
    fileio.write_json(meta_path, {"settings": want, "complete": False, "regenerating": stale})
    jobs = [(str(root), seed, gi, split, li) for gi, (split, li) in enumerate(plan(images))
            if stale or (gi in repair if repair is not None else not is_complete(root, split, li))]
    from adapgrasp_lite.util import workers as _workers

    workers = min(2, _workers.cores()) if workers is None else _workers.cap(workers)
    from tqdm import tqdm

    bar = tqdm(total=images, initial=images - len(jobs), desc="AdapGrasp-Sim", unit="img", disable=not progress)
    try:
        if workers <= 1 or len(jobs) <= 2:
            cid = sim.connect()
            try:
                for job in jobs:
                    write_image(root, job[3], job[4], make_image(seed, job[2], job[3], cid))
                    bar.update(1)
            finally:
                sim.disconnect(cid)
        else:
            with _workers.pool(workers, initializer=_init_worker) as pool:
                for _ in pool.imap_unordered(_work, jobs, chunksize=4):
                    bar.update(1)
    finally:
        bar.close()   # before any error line, so that the line is not drawn over
    from adapgrasp_lite.data.synth.stats import count

    fileio.write_json(meta_path, {"settings": want, "complete": True, "counts": count(root),
                                  "files": manifest(root)})
    return root


def generate_main(args) -> int:
    """`adapgrasp data generate --out DIR --images N --seed S [--workers W]`: every existing
    file is verified by its SHA-256 (`generate(verify="hash")`); a failure is one line. --out is
    checked by `outputs.Guard` first (never inside the project's source folders)."""
    from adapgrasp_lite.util import errors, outputs

    cmd = "data generate"
    try:
        check_request(args.images, args.seed, args.workers)
        outputs.Guard(cmd, writes_datasets=True).folder("--out", args.out)
        root = generate(args.out, images=args.images, seed=args.seed, workers=args.workers, progress=True,
                        verify="hash")
    except (errors.UsageError, fileio.OutputError) as e:   # a flag out of range: 2; an unwritable --out: 1
        return errors.fail(cmd, e, 1 if isinstance(e, fileio.OutputError) else 2)
    except ValueError as e:   # --out holds other data
        return errors.fail(cmd, e, 2)
    meta = json.loads((root / "dataset.json").read_text())
    c = meta["counts"]["total"]
    print(f"{root}: {c['images']} images, {c['objects']} objects, {c['grasps']} grasps "
          f"({', '.join(f'{k} {v}' for k, v in meta['settings']['splits'].items())})")
    return 0


__all__ = ["annotation_counts", "generate", "generate_main", "label_arrays", "make_image", "plan", "split_sizes", "CATEGORY_NAMES"]
