"""Aggregates of per-episode records: success rate, reward-stage rates, Wilson interval."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score 95 % interval of a binomial proportion k/n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def aggregate(episodes: Sequence[dict[str, Any]], max_reward: int = 4) -> dict[str, Any]:
    n = len(episodes)
    k = sum(bool(e["success"]) for e in episodes)
    lo, hi = wilson(k, n)
    return {
        "n": n,
        "successes": k,
        "success_rate": k / n if n else 0.0,
        "wilson95": [lo, hi],
        "stage_rates": {
            str(s): (sum(e["max_reward"] >= s for e in episodes) / n if n else 0.0)
            for s in range(1, max_reward + 1)
        },
        "mean_max_reward": sum(e["max_reward"] for e in episodes) / n if n else 0.0,
    }
