"""Run profiles: data scale and schedule for `smoke` (tests), `book` (the rendered book, CI) and `paper`.

A profile sets how much data, how many epochs and how many simulated trials; a model preset
(`cpu`, `paper`, see `models.adapgrasp.PRESETS`) sets model size. Modules read their own entries from here so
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
    sim_trials: int = 1      # AdapGrasp Table V: trials per category
    table4_trials: int = 2   # AdapGrasp Table IV: trials per row (the paper's 100)
    figure_trials: int = 1   # AdapGrasp Figs. 5 and 6: trials per cell
    # the safety tables: Table I scenes x objects x attempts, Table II scenarios x tests, and the
    # repetitions per point of the marker-robustness sweep
    safety: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def summary(self, width: int = 88) -> str:
        """The profile in short lines of at most `width` characters (a chapter's first output),
        e.g. 'profile book: 600 images, 70 epochs, seed 0' then the trial counts."""
        head = f"profile {self.name}: {self.images} images, {self.epochs} epochs, seed {self.seed}"
        trials = (f"trials: Table V {self.sim_trials}/category, Table IV {self.table4_trials}/row, "
                  f"Figs. 5-6 {self.figure_trials}/cell")
        safety = "safety: " + ", ".join(f"{k} {v}" for k, v in self.safety.items())
        lines = []
        for text in (head, trials, safety):
            while len(text) > width:   # wrap at the last ", " that fits
                cut = text.rfind(", ", 0, width)
                cut = width if cut < 0 else cut + 1
                lines.append(text[:cut].rstrip())
                text = "  " + text[cut:].lstrip()
            lines.append(text)
        return "\n".join(lines)


# `book` runs fewer robot trials than the paper (Table IV 50 a row, not 100) for the CI budget.
PROFILES = {
    "smoke": Profile("smoke", images=24, epochs=1, sim_trials=1, table4_trials=2, figure_trials=1,
                     safety=dict(scenes=1, objects=4, attempts=3, scenarios=2, tests=2, robust_reps=1)),
    "book": Profile("book", images=600, epochs=70, sim_trials=10, table4_trials=50, figure_trials=3,
                    safety=dict(scenes=10, objects=10, attempts=10, scenarios=10, tests=10, robust_reps=12)),
    "paper": Profile("paper", images=3000, epochs=50, sim_trials=10, table4_trials=100, figure_trials=10,
                     safety=dict(scenes=10, objects=10, attempts=10, scenarios=10, tests=10, robust_reps=40)),
}


def get(name: str) -> Profile:
    """The named profile; a clear error for an unknown name."""
    if name not in PROFILES:
        raise ValueError(f"unknown profile {name!r}; choose one of {', '.join(NAMES)}")
    return PROFILES[name]
