"""Published numbers that our results are shown beside (success rates in %, from the papers' tables).

These are the references, never our results: ours always come from `partflow eval` outputs.
"""

from __future__ import annotations

METAWORLD_TASKS = ("door-open", "door-close", "basketball", "shelf-place", "button-press", "button-press-topdown",
                   "faucet-close", "faucet-open", "handle-press", "hammer", "assembly")

# Tang et al., "Embodiment-agnostic Action Planning via Object-Part Scene Flow", Table I; AVDC (Ko et al. 2023).
METAWORLD_REFERENCES: dict[str, dict[str, float]] = {
    "AVDC": dict(zip(METAWORLD_TASKS, (72.0, 89.3, 37.3, 18.7, 60.0, 24.0, 53.3, 24.0, 81.3, 8.0, 6.7)), overall=43.1),
    "paper (LISA masks)": dict(zip(METAWORLD_TASKS, (86.7, 92.0, 96.0, 29.3, 50.7, 96.0, 100.0, 64.0, 40.0, 77.3, 46.7)),
                               overall=70.8),
    "paper (GT masks)": dict(zip(METAWORLD_TASKS, (93.5, 98.7, 96.0, 100.0, 100.0, 100.0, 100.0, 64.0, 100.0, 79.3, 55.3)),
                             overall=89.7),
}

# The same paper, Table IV: real-world success out of 10 trials (a LEAP hand posed as a two-finger gripper on a FANUC
# arm; BC: behaviour cloning on 30 teleoperated demonstrations). Its pour-water is the tabletop's pour; it has no
# hinge task and gives no overall rate.
TABLETOP_REFERENCES: dict[str, dict[str, float]] = {
    "paper Table IV, real world, LEAP hand": {"open-drawer": 80.0, "pour": 50.0, "pick-place": 90.0},
    "BC, paper Table IV, real world": {"open-drawer": 20.0, "pour": 0.0, "pick-place": 60.0},
}

KITCHEN_TASKS = ("sliding-door", "turning-light-on", "opening-door", "turning-knob", "opening-microwave")

# The same paper, Table II (Franka Kitchen; mean over 25/50/100 demos per task and camera). Its overall leaves the
# knob out, since VIP, Eureka and Ag2Manip give none: ``overall_without`` is that overall.
# Table III (the ablation, on the same benchmark): its overall is over all five tasks.
KITCHEN_REFERENCES: dict[str, dict[str, float]] = {
    "BC-R3M, paper Table II": dict(zip(KITCHEN_TASKS, (82.5, 65.7, 34.0, 39.2, 34.8)), overall_without=54.3),
    "Ag2Manip, paper Table II": {"sliding-door": 80.0, "turning-light-on": 70.0, "opening-door": 70.0,
                                 "opening-microwave": 10.0, "overall_without": 57.5},
    "paper Table II/III (full)": dict(zip(KITCHEN_TASKS, (82.0, 60.0, 90.5, 58.2, 76.1)), overall=73.4,
                                      overall_without=77.2),
    "paper Table III, w/o scene flow": dict(zip(KITCHEN_TASKS, (23.5, 6.0, 65.8, 58.2, 50.0)), overall=44.0),
    "paper Table III, w/o scene flow & object motion pred.": dict(zip(KITCHEN_TASKS, (20.0, 6.0, 43.5, 40.5, 31.6)),
                                                                  overall=28.3),
}

REFERENCES_BY_SUITE = {"metaworld": METAWORLD_REFERENCES, "tabletop": TABLETOP_REFERENCES,
                       "kitchen": KITCHEN_REFERENCES}

REPORTED_SEPARATELY: dict[str, tuple[str, ...]] = {"kitchen": ("turning-knob",)}
"""Tasks a suite's published protocol leaves out of one overall (the kitchen's Table II: the knob); results show the
overall both with them and without them."""
