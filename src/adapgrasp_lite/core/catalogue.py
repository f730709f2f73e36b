"""The AdapGrasp-Sim object catalogue: 22 categories as one table of data.

Every category is a compound of PyBullet primitives laid out in an object frame whose x axis is
the graspable axis (grasps sit along x, their jaws close across it, along y) and whose z = 0 is the
table top: every part rests on the table (bottom-aligned), so a scene needs no settling.

Part shapes and their nominal `size` (metres, before the instance scale):

    box       (length_x, width_y, height_z)
    cyl       a cylinder lying along x: (length, diameter)
    cylz      a cylinder standing on its base: (diameter, height)
    sphere    (diameter,)
    capsule   a capsule lying along x: (total length with the caps, diameter)

`at` is the part centre (x, y) in the object frame, `yaw` its turn about z (radians), `color` RGB.

The physical profile (per category, the instance draws mass uniformly in its range):

    mass            kg range
    com_x           centre of mass on the graspable axis, metres (nominal, scaled with the instance)
    friction        lateral Coulomb coefficient mu
    spinning        spinning (torsional) friction, metres (Bullet's unit)
    stiffness       contact stiffness k_o, N/m (Bullet contactStiffness; series with the finger)
    damping         contact damping, N s/m
    damage_force    contact normal force above which the object is damaged (crushed, bruised), N
    kind            "rigid" | "fragile" (stiff but weak) | "soft" (compliant and weak)
    round           grasps through the middle in several directions (fruit, cups)
"""
from __future__ import annotations

GROUPS = ("tools/hygiene", "kitchenware/tableware", "foods")

_GREY = (0.62, 0.63, 0.66)
_STEEL = (0.75, 0.76, 0.78)
_WOOD = (0.72, 0.53, 0.32)
_BLACK = (0.12, 0.12, 0.13)
_WHITE = (0.93, 0.93, 0.9)
_GREEN = (0.25, 0.55, 0.2)


def _p(shape, size, at=(0.0, 0.0), color=_GREY, yaw=0.0):
    return {"shape": shape, "size": tuple(size), "at": tuple(at), "yaw": float(yaw), "color": tuple(color)}


def _grapes():
    """Berries to draw, and a two-capsule envelope that collides (the bunch is grasped as a whole)."""
    rows = [(-0.036, 4), (-0.018, 4), (0.0, 3), (0.018, 2), (0.034, 1)]
    parts = [_p("cyl", (0.02, 0.004), (-0.058, 0.0), _GREEN)]
    for x, n in rows:
        for j in range(n):
            berry = _p("sphere", (0.02,), (x, (j - (n - 1) / 2) * 0.019), (0.42, 0.16, 0.45))
            berry["collide"] = False
            parts.append(berry)
    for shape in (_p("cylz", (0.07, 0.02), (-0.022, 0)), _p("cylz", (0.045, 0.02), (0.02, 0))):
        shape["visual"] = False
        parts.append(shape)
    return parts


# One row per category: id, name, group, parts, mass range (kg), com_x (m), friction, spinning (m),
# stiffness (N/m), damping (N s/m), damage force (N), kind, round.
_ROWS = [
    (0, "screwdriver", 0, [_p("cyl", (0.09, 0.007), (-0.05, 0), _STEEL), _p("cyl", (0.10, 0.03), (0.045, 0), (0.85, 0.15, 0.1))],
     (0.07, 0.11), 0.03, 0.6, 0.004, 1e5, 200.0, 300.0, "rigid", False),
    (1, "brush", 0, [_p("box", (0.12, 0.022, 0.014), (-0.04, 0), _WOOD), _p("box", (0.08, 0.05, 0.035), (0.06, 0), (0.15, 0.3, 0.8))],
     (0.08, 0.12), 0.03, 0.6, 0.004, 5e4, 150.0, 200.0, "rigid", False),
    (2, "toothbrush", 0, [_p("box", (0.14, 0.013, 0.012), (-0.015, 0), (0.2, 0.6, 0.85)), _p("box", (0.03, 0.013, 0.022), (0.07, 0), _WHITE)],
     (0.015, 0.025), -0.01, 0.5, 0.004, 3e4, 40.0, 60.0, "rigid", False),
    (3, "eyedropper", 0, [_p("cyl", (0.07, 0.012), (-0.015, 0), (0.7, 0.85, 0.9)), _p("cyl", (0.03, 0.017), (0.035, 0), (0.55, 0.1, 0.1))],
     (0.01, 0.02), 0.01, 0.4, 0.006, 5e4, 30.0, 12.0, "fragile", False),
    (4, "toothpaste", 0, [_p("box", (0.15, 0.045, 0.028), (0.0, 0), (0.92, 0.92, 0.95)), _p("cyl", (0.015, 0.026), (0.082, 0), (0.1, 0.3, 0.75))],
     (0.08, 0.14), 0.01, 0.5, 0.010, 1500.0, 15.0, 8.0, "soft", False),
    (5, "comb", 0, [_p("box", (0.17, 0.035, 0.008), (0.0, 0), _BLACK)],
     (0.01, 0.02), 0.0, 0.5, 0.004, 3e4, 30.0, 40.0, "rigid", False),
    (6, "peeler", 1, [_p("box", (0.11, 0.024, 0.016), (-0.03, 0), _BLACK), _p("box", (0.06, 0.04, 0.008), (0.055, 0), _STEEL)],
     (0.05, 0.08), -0.015, 0.5, 0.004, 1e5, 150.0, 250.0, "rigid", False),
    (7, "rolling_pin", 1, [_p("cyl", (0.045, 0.024), (-0.1, 0), _WOOD), _p("cyl", (0.155, 0.05), (0.0, 0), _WOOD),
                           _p("cyl", (0.045, 0.024), (0.1, 0), _WOOD)],
     (0.22, 0.32), 0.0, 0.5, 0.004, 1e5, 300.0, 400.0, "rigid", False),
    (8, "plastic_cup", 1, [_p("cylz", (0.07, 0.09), (0.0, 0), (0.2, 0.7, 0.9))],
     (0.015, 0.03), 0.0, 0.5, 0.006, 1200.0, 10.0, 5.0, "fragile", True),
    (9, "spoon", 1, [_p("box", (0.13, 0.013, 0.008), (-0.03, 0), _STEEL), _p("cylz", (0.042, 0.012), (0.055, 0), _STEEL)],
     (0.03, 0.05), 0.03, 0.4, 0.004, 1e5, 100.0, 200.0, "rigid", False),
    (10, "fork", 1, [_p("box", (0.12, 0.013, 0.008), (-0.035, 0), _STEEL), _p("box", (0.06, 0.026, 0.006), (0.055, 0), _STEEL)],
     (0.03, 0.05), 0.015, 0.4, 0.004, 1e5, 100.0, 200.0, "rigid", False),
    (11, "spatula", 1, [_p("box", (0.14, 0.022, 0.014), (-0.06, 0), _BLACK), _p("box", (0.09, 0.07, 0.006), (0.055, 0), (0.35, 0.35, 0.37))],
     (0.05, 0.09), -0.02, 0.6, 0.004, 5e4, 120.0, 150.0, "rigid", False),
    (12, "apple", 2, [_p("sphere", (0.075,), (0.0, 0), (0.8, 0.12, 0.1))],
     (0.15, 0.22), 0.0, 0.6, 0.010, 5000.0, 40.0, 30.0, "soft", True),
    (13, "orange", 2, [_p("sphere", (0.072,), (0.0, 0), (0.98, 0.55, 0.08))],
     (0.13, 0.19), 0.0, 0.7, 0.010, 3000.0, 30.0, 25.0, "soft", True),
    (14, "cake", 2, [_p("cylz", (0.075, 0.05), (0.0, 0), (0.93, 0.82, 0.62))],
     (0.05, 0.08), 0.0, 0.9, 0.010, 800.0, 10.0, 3.0, "soft", True),
    (15, "grape", 2, _grapes(),
     (0.08, 0.12), -0.01, 0.6, 0.010, 1500.0, 15.0, 6.0, "soft", False),
    (16, "egg", 2, [_p("capsule", (0.058, 0.043), (0.0, 0), (0.95, 0.9, 0.8))],
     (0.05, 0.065), 0.0, 0.4, 0.006, 5e4, 40.0, 10.0, "fragile", False),
    (17, "eggplant", 2, [_p("capsule", (0.09, 0.06), (0.025, 0), (0.3, 0.1, 0.35)), _p("capsule", (0.07, 0.045), (-0.03, 0), (0.3, 0.1, 0.35)),
                         _p("cyl", (0.03, 0.014), (-0.075, 0), _GREEN)],
     (0.25, 0.35), 0.02, 0.6, 0.010, 2500.0, 40.0, 30.0, "soft", False),
    (18, "banana", 2, [_p("capsule", (0.075, 0.035), (-0.055, 0.012), (0.95, 0.85, 0.2), yaw=-0.3),
                       _p("capsule", (0.07, 0.035), (0.0, 0.0), (0.95, 0.85, 0.2)),
                       _p("capsule", (0.075, 0.035), (0.055, 0.012), (0.95, 0.85, 0.2), yaw=0.3)],
     (0.10, 0.15), 0.0, 0.5, 0.010, 2000.0, 20.0, 12.0, "soft", False),
    (19, "bread", 2, [_p("box", (0.15, 0.07, 0.06), (0.0, 0), (0.8, 0.58, 0.3))],
     (0.06, 0.10), 0.0, 0.9, 0.010, 1000.0, 12.0, 6.0, "soft", False),
    (20, "strawberry", 2, [_p("capsule", (0.04, 0.032), (0.0, 0), (0.85, 0.1, 0.15)), _p("cyl", (0.006, 0.02), (-0.022, 0), _GREEN)],
     (0.015, 0.025), -0.003, 0.7, 0.010, 1500.0, 10.0, 3.0, "soft", False),
    (21, "tomato", 2, [_p("sphere", (0.06,), (0.0, 0), (0.85, 0.15, 0.08))],
     (0.08, 0.12), 0.0, 0.5, 0.010, 2000.0, 25.0, 10.0, "soft", True),
]

_FIELDS = ("id", "name", "group", "parts", "mass", "com_x", "friction", "spinning", "stiffness", "damping",
           "damage_force", "kind", "round")

#: The catalogue: a tuple of 22 dicts, index = category id (see the module docstring for the fields).
CATALOGUE = tuple(dict(zip(_FIELDS, row), group=GROUPS[row[2]]) for row in _ROWS)
CATEGORY_NAMES = tuple(c["name"] for c in CATALOGUE)
#: Categories held out for the `unseen` split (one per group); they never appear in train/val/test.
UNSEEN_IDS = (5, 10, 20)
SEEN_IDS = tuple(c["id"] for c in CATALOGUE if c["id"] not in UNSEEN_IDS)
#: Instance scale range (all lengths of an instance are multiplied by one draw from it).
SCALE_RANGE = (0.9, 1.1)
#: Colour jitter per RGB channel (uniform +-).
COLOR_JITTER = 0.06

assert [c["id"] for c in CATALOGUE] == list(range(22))


def category(key) -> dict:
    """A catalogue row by id (int) or name (str); a clear error otherwise."""
    if isinstance(key, str):
        if key not in CATEGORY_NAMES:
            raise KeyError(f"unknown category name {key!r}; known: {', '.join(CATEGORY_NAMES)}")
        return CATALOGUE[CATEGORY_NAMES.index(key)]
    k = int(key)
    if not 0 <= k < len(CATALOGUE):
        raise KeyError(f"category id {key} out of range 0..{len(CATALOGUE) - 1}")
    return CATALOGUE[k]
