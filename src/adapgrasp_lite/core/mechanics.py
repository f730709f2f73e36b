"""The grip's mechanics, without a simulator: gripper specifications and the force model.

A parallel-jaw gripper (`GripperSpec`; the compliant and the rigid one of `GRIPPERS`) closes on an
object through its pads: object and pad are springs in series (`series_stiffness`), so a squeeze s
beyond first contact makes the grip force F = k_c s / 2 (`force_for_squeeze`, `squeeze_for_force`).
`grip_force_target` is the force the annotation (FGW) aims at. `sim.physics` simulates the same
gripper; `synth.annotate` and Algorithm 1's execution use these numbers directly.

Units: metres, newtons, N/m, kilograms.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRAVITY = 9.81

@dataclass(frozen=True)
class GripperSpec:
    """A floating parallel-jaw gripper.

    pad_stiffness: contact stiffness of the finger pads, N/m (series with the object's).
    pad_damping: contact damping of the pads, N s/m.
    pad_radius: radius of the spherical contact pad at each fingertip, m (one contact point per
    finger, so the contact force is exactly k_c times the pad's penetration);
    pad_size: the jaw's extent across the opening axis (the grasp's h), m; pad_height: finger z extent, m.
    max_width: largest jaw opening, m; max_force: finger motor force limit, N;
    close_speed: finger speed while closing, m/s (each finger).
    """
    name: str
    pad_stiffness: float
    pad_damping: float
    pad_friction: float = 1.0
    pad_radius: float = 0.004
    pad_size: float = 0.02
    pad_height: float = 0.03
    pad_thickness: float = 0.01
    max_width: float = 0.105
    max_force: float = 100.0
    close_speed: float = 0.05

GRIPPERS = {
    # fin-ray-like: a compliant pad in series with the object
    "compliant": GripperSpec("compliant", pad_stiffness=2500.0, pad_damping=30.0),
    # Robotiq-like aluminium finger: effectively incompressible next to any object
    "rigid": GripperSpec("rigid", pad_stiffness=1e6, pad_damping=300.0),
}

# Annotation constants shared with `synth.annotate` (the FGW rule) so both use one model.
HOLD_MARGIN = 2.5        # grip must carry margin * m * g through friction (lift acceleration, torques)

DAMAGE_SAFETY = 2.0      # grip force stays below damage_force / DAMAGE_SAFETY

FIRM_FORCE = 10.0        # the grip force aimed at on rigid objects, N

MIN_FORCE = 1.0          # no grip lighter than this (a feather-light grip loses contact at the first jolt), N

def gripper_spec(gripper) -> GripperSpec:
    if isinstance(gripper, GripperSpec):
        return gripper
    if gripper not in GRIPPERS:
        raise ValueError(f"unknown gripper {gripper!r}; choose one of {', '.join(GRIPPERS)}")
    return GRIPPERS[gripper]

def series_stiffness(k_object: float, k_finger: float) -> float:
    """Stiffness of object and finger in series, N/m: 1 / (1/k_o + 1/k_f)."""
    return 1.0 / (1.0 / k_object + 1.0 / k_finger)

def grip_force_target(profile: dict, gripper="compliant") -> float:
    """The grip force (N) the annotation aims at.

    F_hold = HOLD_MARGIN m g / (2 mu): two friction contacts carry the weight with margin
    (mu = object friction x pad friction, as Bullet combines them). A rigid object is gripped
    firmly, F = max(F_hold, FIRM_FORCE); a soft or fragile one just enough, F = max(F_hold, MIN_FORCE)
    (a careful human squeezes a cake no more than it needs). Either way F <= F_max = damage_force / DAMAGE_SAFETY.
    """
    spec = gripper_spec(gripper)
    mu = profile["friction"] * spec.pad_friction
    f_hold = HOLD_MARGIN * profile["mass"] * GRAVITY / (2.0 * mu)
    f_max = profile["damage_force"] / DAMAGE_SAFETY
    f = max(f_hold, FIRM_FORCE) if profile.get("kind", "rigid") == "rigid" else max(f_hold, MIN_FORCE)
    return float(min(f_max, f))

def squeeze_for_force(force: float, profile: dict, gripper="compliant") -> float:
    """Closing beyond first contact (m, both jaws together) that makes the grip force `force`: s = 2 F / k_c."""
    spec = gripper_spec(gripper)
    return 2.0 * force / series_stiffness(profile["stiffness"], spec.pad_stiffness)

def force_for_squeeze(squeeze, profile: dict, gripper="compliant"):
    """Grip force (N) at a squeeze s (m): F = k_c s / 2 (0 before contact)."""
    spec = gripper_spec(gripper)
    return np.maximum(np.asarray(squeeze, dtype=np.float64), 0.0) * series_stiffness(
        profile["stiffness"], spec.pad_stiffness) / 2.0
