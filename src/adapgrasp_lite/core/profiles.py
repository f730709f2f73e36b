"""Run profiles: data scale and schedule for `smoke` (tests), `book` (the rendered book, CI) and `paper`.

A profile sets how much data and how many epochs; a model preset (`cpu`, `paper`,
see `model.PRESETS`) sets model size. Modules read their own entries from here so
that every chapter and command agrees on what "book" means.
"""
from __future__ import annotations

from dataclasses import dataclass, field

NAMES = ("smoke", "book", "paper")


@dataclass(frozen=True)
class Profile:
    name: str
    images: int              # simulated dataset size (all splits)
    seed: int = 0            # dataset and training seed
    epochs: int = 1          # AdapGraspNet / baselines epochs
    sim_trials: int = 1      # trials per category / cell in simulated experiments
    extra: dict = field(default_factory=dict)


PROFILES = {
    "smoke": Profile("smoke", images=24, epochs=1, sim_trials=1),
    "book": Profile("book", images=600, epochs=70, sim_trials=10),
    "paper": Profile("paper", images=3000, epochs=50, sim_trials=10),
}


def get(name: str) -> Profile:
    """The named profile; a clear error for an unknown name."""
    if name not in PROFILES:
        raise ValueError(f"unknown profile {name!r}; choose one of {', '.join(NAMES)}")
    return PROFILES[name]
