"""The torch Dataset over an AdapGraspDataset-layout folder, and the check `train`/`evaluate` run first.

`AdapGraspDataset(root, split, input_size, hflip, seed)` yields (image (3, H, W) float32 in [0, 1],
target {grasps (K, 7) float32 in original pixels, labels (K,), orig_size, image_id}); its flips are
drawn from (seed, epoch, index). Label files are read with `data.formats`, whose DatasetError names
the bad file; `scan.require_valid` checks the splits a command uses before its work.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.utils.data

from adapgrasp_lite.util import fileio
from adapgrasp_lite.core import grasp
from adapgrasp_lite.data.formats import DatasetError, load_adapgrasp_label, visible_files



# ---- AdapGraspDataset labels -------------------------------------------------------------------


# ---- Cornell and Jacquard ----------------------------------------------------------------------


# ---- dataset.json: completeness and the file manifest ------------------------------------------
# A generated dataset's `dataset.json` holds its settings, `complete` (false while a generation
# runs or after one was cut short) and `files`: {relative path: [size in bytes, hex SHA-256]} of
# every file the generator wrote. A folder without dataset.json (the official dataset) has
# nothing to verify here.


# ---- folder scan and `adapgrasp data check` -----------------------------------------------------


# ---- torch Dataset ----------------------------------------------------------------------------

def _read_bgr(path) -> np.ndarray:
    """The image at `path` as a BGR uint8 array; DatasetError naming it when it cannot be read."""
    import cv2

    try:
        im = fileio.imread(path, cv2.IMREAD_COLOR)
    except OSError as e:
        raise DatasetError(path, message=f"cannot read: {e.strerror or e}") from None
    if im is None:
        raise DatasetError(path, message="unreadable image")
    return im


class AdapGraspDataset(torch.utils.data.Dataset):
    """Images and grasps of one split of an AdapGraspDataset-layout folder.

    Item i: (image float32 tensor (3, H, W) in [0, 1], resized with cv2.INTER_AREA to
    `input_size` = (H, W); target dict with `grasps` float32 (K, 7) in ORIGINAL pixels,
    `labels` int64 (K,), `orig_size` int64 tensor (H0, W0), `image_id` str (the file stem)).

    With hflip=True an item is mirrored with probability 0.5, drawn from a generator seeded by
    (seed, epoch, index): the same epoch gives the same flips in any process. Call
    `set_epoch(e)` before each epoch (with persistent DataLoader workers, set it before the
    workers start). Items are the label files in sorted order; labels are read and checked
    when the dataset is built (an image without a label, e.g. one whose generation was cut
    short, is not an item; `scan_dataset` reports it).
    """

    def __init__(self, root, split: str, input_size=(480, 640), hflip: bool = False, seed: int = 0):
        root = Path(root)
        self.root, self.split = root, split
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.hflip, self.seed, self.epoch = bool(hflip), int(seed), 0
        img_dir, lab_dir = root / f"{split}_img", root / f"{split}_label"
        for d in (img_dir, lab_dir):
            if not d.is_dir():
                raise DatasetError(d, message=f"missing: split {split!r} needs {img_dir.name}/ and {lab_dir.name}/")
        labels = visible_files(lab_dir, ".json")
        images = visible_files(img_dir, ".png")
        self.items = []
        for stem, lp in labels.items():
            if stem not in images:
                raise DatasetError(lp, message=f"missing image {img_dir.name}/{stem}.png")
            if not fileio.is_regular(images[stem]):
                raise DatasetError(images[stem], message="not a regular file")
            g, lab = load_adapgrasp_label(lp)
            self.items.append((stem, images[stem], g, lab))

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.items)

    def flipped(self, index: int) -> bool:
        """Whether item `index` is mirrored in the current epoch."""
        if not self.hflip:
            return False
        return bool(np.random.default_rng([self.seed, self.epoch, index]).random() < 0.5)

    def __getitem__(self, index: int):
        import cv2

        stem, ip, g, lab = self.items[index]
        rgb = cv2.cvtColor(_read_bgr(ip), cv2.COLOR_BGR2RGB)
        h0, w0 = rgb.shape[:2]
        if self.flipped(index):
            rgb = np.ascontiguousarray(rgb[:, ::-1])
            g = grasp.hflip(g, w0) if len(g) else g
        h, w = self.input_size
        if (h, w) != (h0, w0):
            rgb = cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA)
        image = torch.from_numpy(rgb).permute(2, 0, 1).float().div_(255.0)
        target = {
            "grasps": torch.as_tensor(g, dtype=torch.float32).reshape(-1, 7),
            "labels": torch.as_tensor(lab, dtype=torch.int64).reshape(-1),
            "orig_size": torch.tensor([h0, w0], dtype=torch.int64),
            "image_id": stem,
        }
        return image, target


def collate(batch):
    """[(image (3, H, W), target)] -> (images (B, 3, H, W), [targets])."""
    images, targets = zip(*batch)
    return torch.stack(images), list(targets)
