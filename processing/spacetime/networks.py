"""Comparator networks for the exact 3×3×3 median (seed §3.5.2: median before the gradient).

A comparator (i, j) puts min(w_i, w_j) on wire i and max on wire j. The networks are built
from Batcher's odd-even merge (padded to powers of two with +∞ wires that are propagated away)
and pruned to the outputs that are needed, so the median of 27 values costs far fewer
comparators than a full sort. By the 0-1 principle a network is correct if it is correct on
every 0-1 input; `tests/processing/spacetime/test_median.py` checks this exhaustively.
"""
from __future__ import annotations

from functools import lru_cache

Comparator = tuple[int, int]


def _odd_even_merge(lo: int, n: int, r: int, out: list[Comparator]) -> None:
    step = r * 2
    if step < n:
        _odd_even_merge(lo, n, step, out)
        _odd_even_merge(lo + r, n, step, out)
        for i in range(lo + r, lo + n - r, step):
            out.append((i, i + r))
    else:
        out.append((lo, lo + r))


def merge_network(sizes: tuple[int, ...]) -> tuple[list[Comparator], list[int]]:
    """Comparators merging sorted runs of ``sizes`` (wires numbered run after run).

    Returns the comparators and, for each rank of the merged output, the wire holding it.
    """
    # Merge pairwise; each merge pads both runs to a power of two with +inf wires (id None).
    runs: list[list[int | None]] = []
    start = 0
    for size in sizes:
        runs.append(list(range(start, start + size)))
        start += size
    comparators: list[Comparator] = []
    while len(runs) > 1:
        a, b = runs[0], runs[1]
        half = 1
        while half < max(len(a), len(b)):
            half *= 2
        slots: list[int | None] = a + [None] * (half - len(a)) + b + [None] * (half - len(b))
        # The second run must be ascending after the first in slot order: pads at its end.
        network: list[Comparator] = []
        _odd_even_merge(0, 2 * half, 1, network)
        for i, j in network:
            wi, wj = slots[i], slots[j]
            if wj is None:          # max is +inf: nothing moves
                continue
            if wi is None:          # the real value goes to the lower slot
                slots[i], slots[j] = wj, None
                continue
            comparators.append((wi, wj))
        merged = [w for w in slots if w is not None]
        runs = [merged] + runs[2:]
    return comparators, [w for w in runs[0]]


def prune(comparators: list[Comparator], outputs: list[int]) -> list[Comparator]:
    """Drop comparators that cannot influence the wires in ``outputs``."""
    needed = set(outputs)
    kept: list[Comparator] = []
    for i, j in reversed(comparators):
        if i in needed or j in needed:
            kept.append((i, j))
            needed.update((i, j))
    kept.reverse()
    return kept


@lru_cache(maxsize=None)
def sort3_network() -> tuple[Comparator, ...]:
    """Sorts wires 0, 1, 2 ascending."""
    return ((0, 1), (1, 2), (0, 1))


@lru_cache(maxsize=None)
def sorted9_network() -> tuple[tuple[Comparator, ...], tuple[int, ...]]:
    """Merge three sorted triples (wires 0–2, 3–5, 6–8): comparators, wire of each rank."""
    comparators, order = merge_network((3, 3, 3))
    return tuple(comparators), tuple(order)


@lru_cache(maxsize=None)
def median27_network() -> tuple[tuple[Comparator, ...], int]:
    """Rank 13 (the median) of three sorted runs of nine (wires 0–8, 9–17, 18–26)."""
    comparators, order = merge_network((9, 9, 9))
    wire = order[13]
    return tuple(prune(comparators, [wire])), wire


def apply_network(values: list, comparators, minimum, maximum) -> list:
    """Apply ``comparators`` to ``values`` (a list, copied) with the given min/max functions."""
    wires = list(values)
    for i, j in comparators:
        a, b = wires[i], wires[j]
        wires[i], wires[j] = minimum(a, b), maximum(a, b)
    return wires
