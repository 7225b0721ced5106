"""Paired comparisons of two policies on the same evaluation seeds (Table I and the studies).
Two policies evaluated on the same seeds face the same initial states, so their trials pair up:
`mcnemar` is the exact two-sided McNemar test on the discordant pairs (under no difference each goes
either way with probability 1/2: a binomial tail), the test the pre-registered claims use (α = 0.05),
and `compare_cells` pools it over the training seeds, pairing each trial with the other method's trial
of the same training and evaluation seed. `detectable_difference` is the smallest success-rate
difference the design detects at a given power: Connor's (1987) sample-size formula for McNemar's test,
n = (z_a sqrt(psi) + z_b sqrt(psi - d^2))^2 / d^2 with psi the share of discordant pairs, solved for d."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

__all__ = ["mcnemar", "paired_difference_ci", "detectable_difference", "paired_outcomes", "compare_cells"]


def _binom_two_sided(k: int, n: int) -> float:
    """Exact two-sided p of k successes in n fair coin flips (the doubled smaller tail, capped at 1)."""
    if n == 0:
        return 1.0
    k = min(k, n - k)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2 * tail)


def mcnemar(a: Sequence[bool | int], b: Sequence[bool | int]) -> dict[str, Any]:
    """Exact McNemar test of paired binary outcomes `a[i]`, `b[i]` (the same trial under two policies).

    Returns n pairs, the discordant counts (`a_only`: a succeeded and b failed; `b_only`), the
    difference in success rate a - b (in [−1, 1]) and the two-sided p-value."""
    if len(a) != len(b):
        raise ValueError(f"paired outcomes need equal lengths, got {len(a)} and {len(b)}")
    if not a:
        raise ValueError("no paired trials")
    a_only = sum(bool(x) and not bool(y) for x, y in zip(a, b, strict=True))
    b_only = sum(bool(y) and not bool(x) for x, y in zip(a, b, strict=True))
    n = len(a)
    return {
        "n": n,
        "a_only": a_only,
        "b_only": b_only,
        "diff": (a_only - b_only) / n,
        "p": _binom_two_sided(a_only, a_only + b_only),
    }


def paired_difference_ci(a_only: int, b_only: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95 % interval of the paired difference in success rate a - b from the discordant counts of `n`
    pairs: Bonett and Price's (2012) adjusted Wald interval (one pseudo-count added to each discordant
    cell), which keeps its coverage at small counts where the plain Wald interval does not."""
    if n < 1:
        raise ValueError(f"need n >= 1 pairs, got {n}")
    p12, p21 = (a_only + 1) / (n + 2), (b_only + 1) / (n + 2)
    d = p12 - p21
    half = z * math.sqrt(max(p12 + p21 - d * d, 0.0) / (n + 2))
    return max(-1.0, d - half), min(1.0, d + half)


def _z(q: float) -> float:
    """Standard normal quantile (inverse CDF) by bisection on erf: exact to 1e-10, no scipy needed."""
    lo, hi = -10.0, 10.0
    for _ in range(200):
        mid = (lo + hi) / 2
        if 0.5 * (1 + math.erf(mid / math.sqrt(2))) < q:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2


def detectable_difference(n: int, psi: float, alpha: float = 0.05, power: float = 0.8) -> float | None:
    """Smallest |p_a - p_b| McNemar detects at `power` with `n` pairs of which a share `psi` is
    discordant (two-sided α). None when even d = psi (every discordant pair one way) is not enough."""
    if n < 1 or not 0 < psi <= 1:
        raise ValueError(f"need n >= 1 and psi in (0, 1], got n={n}, psi={psi}")
    za, zb = _z(1 - alpha / 2), _z(power)

    def needed(d: float) -> float:
        return (za * math.sqrt(psi) + zb * math.sqrt(max(psi - d * d, 0.0))) ** 2 / (d * d)

    if needed(psi) > n:
        return None
    lo, hi = 1e-6, psi  # needed(d) falls as d grows
    for _ in range(100):
        mid = (lo + hi) / 2
        if needed(mid) > n:
            lo = mid
        else:
            hi = mid
    return hi


def paired_outcomes(
    cells_a: Sequence[dict[str, Any]],
    cells_b: Sequence[dict[str, Any]],
    view: str,
    unpaired: dict[int, str] | None = None,
) -> tuple[list[int], list[int]] | None:
    """The paired trials of two rows on one view: for every training seed both rows have, the per-trial
    outcomes (`eval[view]["outcomes"]`, in evaluation-seed order) of both, concatenated. A training seed
    whose cells cannot pair (one kept only counts, as older results did, or the evaluation seeds
    differ) makes the answer None; with `unpaired` (a dict) it is left out instead and recorded there
    as seed -> why. None when no trial pairs."""
    by_seed_b = {c["seed"]: c for c in cells_b}
    a_out: list[int] = []
    b_out: list[int] = []
    for ca in sorted(cells_a, key=lambda c: c["seed"]):
        cb = by_seed_b.get(ca["seed"])
        if cb is None:
            continue
        ea, eb = ca.get("eval", {}).get(view), cb.get("eval", {}).get(view)
        why = None
        if not ea or not eb or ea.get("outcomes") is None or eb.get("outcomes") is None:
            why = "a cell kept only counts"
        elif ea.get("seeds") != eb.get("seeds") or len(ea["outcomes"]) != len(eb["outcomes"]):
            why = "different evaluation seeds"
        if why is not None:
            if unpaired is None:
                return None
            unpaired[int(ca["seed"])] = why
            continue
        a_out += [int(x) for x in ea["outcomes"]]
        b_out += [int(x) for x in eb["outcomes"]]
    return (a_out, b_out) if a_out else None


def compare_cells(
    cells_a: Sequence[dict[str, Any]],
    cells_b: Sequence[dict[str, Any]],
    views: Sequence[str],
    partial: bool = False,
) -> dict[str, Any] | None:
    """Method a's cells against b's on `views` pooled: McNemar over every paired trial (same training
    seed, same evaluation seed), the training seeds paired and the detectable difference at 80 %
    power. None when some view's trials cannot be paired (see `paired_outcomes`); with `partial`, the
    training seeds that cannot pair on some view are left out of every view and listed in
    `unpaired_seeds` (seed -> why), and None only when no seed pairs."""
    unpaired: dict[int, str] = {}
    if partial:
        for v in views:  # one set of seeds for all views, so the pooled views stay balanced
            paired_outcomes(cells_a, cells_b, v, unpaired)
        cells_a = [c for c in cells_a if int(c["seed"]) not in unpaired]
    xa: list[int] = []
    xb: list[int] = []
    for v in views:
        pair = paired_outcomes(cells_a, cells_b, v)
        if pair is None:
            return None
        xa += pair[0]
        xb += pair[1]
    t = mcnemar(xa, xb)
    psi = (t["a_only"] + t["b_only"]) / t["n"]
    seeds = sorted({c["seed"] for c in cells_a} & {c["seed"] for c in cells_b})
    return {
        **t,
        "ci95": paired_difference_ci(t["a_only"], t["b_only"], t["n"]),
        "seeds": seeds,
        "unpaired_seeds": dict(sorted(unpaired.items())),
        "rate_a": sum(xa) / len(xa),
        "rate_b": sum(xb) / len(xb),
        "detectable_80": detectable_difference(t["n"], psi) if psi > 0 else None,
    }
