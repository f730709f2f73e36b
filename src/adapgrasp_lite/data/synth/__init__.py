"""AdapGrasp-Sim: the simulated stiffness and affordance dataset in the official format.

- `catalogue`: the 22 categories as one table (`CATALOGUE`, `CATEGORY_NAMES`, `UNSEEN_IDS`);
- `annotate`: grasps of an object (FGW from the stiffness model, GAW from the centre of mass);
- `scene`: random scenes under a top-down camera;
- `generator`: rendering and writing the dataset (`generate`, `generate_main`);
- `stats`: counts and the Fig. 2f-h distributions (`stats`, `stats_main`).
"""
from adapgrasp_lite.core.catalogue import CATALOGUE, CATEGORY_NAMES, GROUPS, SEEN_IDS, UNSEEN_IDS, category
from adapgrasp_lite.data.synth.generator import (
    generate,
    generate_main,
    label_arrays,
    make_image,
    plan,
    split_sizes,
)
from adapgrasp_lite.data.synth.stats import stats, stats_main

__all__ = ["CATALOGUE", "CATEGORY_NAMES", "GROUPS", "SEEN_IDS", "UNSEEN_IDS", "category", "generate",
           "generate_main", "label_arrays", "make_image", "plan", "split_sizes", "stats", "stats_main"]
