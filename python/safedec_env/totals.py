"""``LifetimeTotals``: a shielded env's safety counts over its whole life, episode after episode.

The shield counts one episode (``Shield.episode``, ``VectorShield.episode``); the wrappers add each
episode that ends, or that a reset abandons, to these totals once (``SafeDecWrapper.totals``, the
vector wrappers' ``totals``; ``safedec_env.sb3.masked_action_count`` reads them).

>>> totals = LifetimeTotals()
>>> totals.add({"steps": 12, "interventions": 2, "masked": 1, "dead_ends": 0, "cost": 1.0})
>>> totals.add_done({"steps": [5, 7], "interventions": [0, 1], "masked": [0, 1], "dead_ends": [0, 0],
...                  "cost": [0.0, 1.0]}, done=[False, True])
>>> totals["episodes"], totals["steps"], totals["masked"], totals["cost"]
(2, 19, 2, 2.0)
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

__all__ = ["LifetimeTotals", "COUNTS"]

#: The integer counts of an episode's statistics that add up over episodes (``cost`` adds up as a float).
COUNTS = ("steps", "interventions", "masked", "dead_ends")


class LifetimeTotals(dict):
    """``episodes``, ``steps``, ``interventions``, ``masked``, ``dead_ends`` and ``cost`` over every episode
    added; a dict, so it reads and pickles as one."""

    def __init__(self) -> None:
        super().__init__(episodes=0, steps=0, interventions=0, masked=0, dead_ends=0, cost=0.0)

    def add(self, episode: Mapping[str, Any]) -> None:
        """Add one episode's statistics (``Shield.episode``)."""
        self["episodes"] += 1
        for k in COUNTS:
            self[k] += int(episode[k])
        self["cost"] += float(episode["cost"])

    def add_done(self, episodes: Mapping[str, Any], done: Any) -> None:
        """Add the episodes of a batch (``VectorShield.episode``, one entry per env) where ``done``."""
        done = np.asarray(done, dtype=bool)
        self["episodes"] += int(done.sum())
        for k in COUNTS:
            self[k] += int(np.asarray(episodes[k])[done].sum())
        self["cost"] += float(np.asarray(episodes["cost"])[done].sum())
