"""Frequency sets for sum-of-sinusoids synthesis, and the checker for small-integer relations.

The seed (§5.3.2) chooses frequencies that "relate like large prime numbers" so that the terms
act as independent random variables. That is not enough: evenly spaced primes (199, 211, 223)
satisfy f₁ + f₃ = 2·f₂, and then the phase combination φ₁ + φ₃ − 2φ₂ is fixed for ever; the
fourth moment of the slope sum — the lobe's kurtosis, its shape — depends on it.

A *relation* is an integer vector c ≠ 0 with Σ cᵢ·fᵢ ≈ 0. The moment of order m of a sum of
sinusoids contains the phase-dependent averages of the products of m cosines, which are
non-zero exactly for the relations of order Σ|cᵢ| ≤ m. The checker therefore looks at every
combination of terms — on one axis and across both axes — with coefficients |cᵢ| ≤ 3 and order
up to ``max_order`` (default 4: mean, variance, skewness and kurtosis, the shape of the lobe).

Tolerance. A relation with residual r = |Σ cᵢ·fᵢ| makes its phase combination drift by 2π·r·T
over an averaging time T; the time average over T no longer depends on the phases when
r·T ≥ 1. So the tolerance is 1/T: ``averaging_time_s`` = 4 s (a long exposure, a slow eye
average; also 2.5 bins of the 0.1 Hz FFT resolution of a 10 s render) gives 0.25 Hz.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

DEFAULT_AVERAGING_TIME_S = 4.0
DEFAULT_MAX_ORDER = 4
DEFAULT_MAX_COEFFICIENT = 3


@dataclass(frozen=True)
class Relation:
    """Σ coefficients·frequencies ≈ 0 over the terms at ``indices`` (into the combined set)."""

    indices: tuple[int, ...]
    coefficients: tuple[int, ...]
    residual_hz: float
    labels: tuple[str, ...]
    frequencies_hz: tuple[float, ...]

    @property
    def order(self) -> int:
        return sum(abs(c) for c in self.coefficients)

    def describe(self) -> str:
        """E.g. ``x1 + x3 − 2·x2 = 0.000 Hz (199 + 223 − 2·211)``."""
        def term(c: int, name: str, first: bool) -> str:
            sign = ("−" if c < 0 else "") if first else (" − " if c < 0 else " + ")
            mag = abs(c)
            return f"{sign}{'' if mag == 1 else f'{mag}·'}{name}"
        symbolic = "".join(term(c, n, i == 0) for i, (c, n) in
                           enumerate(zip(self.coefficients, self.labels)))
        numeric = "".join(term(c, f"{f:g}", i == 0) for i, (c, f) in
                          enumerate(zip(self.coefficients, self.frequencies_hz)))
        return f"{symbolic} = {self.residual_hz:.3f} Hz ({numeric})"

    def to_json(self) -> dict:
        return {"terms": list(self.labels), "coefficients": list(self.coefficients),
                "frequencies_hz": list(self.frequencies_hz),
                "residual_hz": self.residual_hz, "order": self.order,
                "text": self.describe()}


@dataclass(frozen=True)
class FrequencyVerdict:
    """The checker's answer: ``ok`` when no relation lies within the tolerance."""

    ok: bool
    relations: tuple[Relation, ...]     # worst first (lowest order, then smallest residual)
    tolerance_hz: float
    max_order: int
    max_coefficient: int
    problems: tuple[str, ...] = ()      # e.g. a frequency outside the band

    @property
    def relation(self) -> Relation | None:
        return self.relations[0] if self.relations else None

    def describe(self) -> str:
        if self.problems:
            return "rejected: " + "; ".join(self.problems)
        if self.ok:
            return (f"ok: no integer relation of order ≤ {self.max_order} "
                    f"(|c| ≤ {self.max_coefficient}) within {self.tolerance_hz:g} Hz")
        more = len(self.relations) - 1
        return (f"rejected: {self.relation.describe()}"
                + (f" and {more} more" if more > 0 else ""))

    def to_json(self) -> dict:
        return {"ok": self.ok, "verdict": self.describe(),
                "relation": self.relation.to_json() if self.relation else None,
                "relations_found": len(self.relations), "tolerance_hz": self.tolerance_hz,
                "max_order": self.max_order, "max_coefficient": self.max_coefficient,
                "problems": list(self.problems)}


@lru_cache(maxsize=32)
def _coefficient_patterns(order: int, max_coefficient: int) -> dict[int, np.ndarray]:
    """Non-zero coefficient tuples by support size k, order ≤ ``order``, first entry > 0."""
    patterns: dict[int, list[tuple[int, ...]]] = {}
    values = [v for v in range(-max_coefficient, max_coefficient + 1) if v != 0]
    for k in range(2, order + 1):
        found = [c for c in itertools.product(values, repeat=k)
                 if c[0] > 0 and sum(abs(v) for v in c) <= order]
        if found:
            patterns[k] = found
    return {k: np.array(v, dtype=np.int64) for k, v in patterns.items()}


def find_relations(frequencies_hz: ArrayLike, *, tolerance_hz: float,
                   max_order: int = DEFAULT_MAX_ORDER,
                   max_coefficient: int = DEFAULT_MAX_COEFFICIENT,
                   labels: list[str] | None = None, limit: int = 50) -> list[Relation]:
    """Every integer relation |Σ cᵢ·fᵢ| < ``tolerance_hz`` (worst first, at most ``limit``).

    Single terms cannot relate (f > 0); a repeated frequency is the relation f₁ − f₂ = 0.
    """
    f = np.asarray(frequencies_hz, dtype=float).ravel()
    if np.any(~np.isfinite(f)) or np.any(f <= 0):
        raise ValueError(f"frequencies_hz must be positive and finite, got {f.tolist()!r}")
    if not tolerance_hz > 0:
        raise ValueError(f"tolerance_hz must be > 0, got {tolerance_hz!r}")
    if not 2 <= max_order <= 8:
        raise ValueError(f"max_order must be within 2 … 8, got {max_order!r}")
    if not 1 <= max_coefficient <= 8:
        raise ValueError(f"max_coefficient must be within 1 … 8, got {max_coefficient!r}")
    names = labels or [f"f{i + 1}" for i in range(len(f))]
    found: list[tuple[int, float, tuple[int, ...], tuple[int, ...]]] = []
    for k, patterns in _coefficient_patterns(max_order, max_coefficient).items():
        if k > len(f):
            continue
        supports = np.array(list(itertools.combinations(range(len(f)), k)), dtype=np.int64)
        residual = np.abs(f[supports] @ patterns.T)            # (supports, patterns)
        # a residual equal to the tolerance (r·T = 1) is not a relation, whatever the rounding
        hits = np.argwhere(residual < tolerance_hz * (1 - 1e-9))
        for s, p in hits:
            coefficients = tuple(int(c) for c in patterns[p])
            found.append((sum(abs(c) for c in coefficients), float(residual[s, p]),
                          tuple(int(i) for i in supports[s]), coefficients))
    found.sort(key=lambda item: (item[0], item[1]))
    return [Relation(indices, coefficients, residual, tuple(names[i] for i in indices),
                     tuple(float(f[i]) for i in indices))
            for _, residual, indices, coefficients in found[:limit]]


def check_frequencies(x_hz: ArrayLike, y_hz: ArrayLike = (), *,
                      averaging_time_s: float = DEFAULT_AVERAGING_TIME_S,
                      tolerance_hz: float | None = None,
                      max_order: int = DEFAULT_MAX_ORDER,
                      max_coefficient: int = DEFAULT_MAX_COEFFICIENT,
                      band_hz: tuple[float, float] | None = None) -> FrequencyVerdict:
    """Check the x and y frequency sets together (terms of one axis and across both axes).

    Parameters
    ----------
    x_hz, y_hz
        Frequencies of the left (x) and right (y) channel.
    averaging_time_s
        Averaging time T; the tolerance is 1/T unless ``tolerance_hz`` is given.
    band_hz
        The actuator's usable band; a frequency outside it is a problem.
    """
    x = [float(v) for v in np.asarray(x_hz, dtype=float).ravel()]
    y = [float(v) for v in np.asarray(y_hz, dtype=float).ravel()]
    if not x and not y:
        raise ValueError("x_hz and y_hz are both empty: give at least one frequency")
    if tolerance_hz is None:
        if not averaging_time_s > 0:
            raise ValueError(f"averaging_time_s must be > 0, got {averaging_time_s!r}")
        tolerance_hz = 1.0 / averaging_time_s
    labels = [f"x{i + 1}" for i in range(len(x))] + [f"y{i + 1}" for i in range(len(y))]
    problems = []
    if band_hz is not None:
        low, high = band_hz
        outside = [f"{n}={v:g} Hz" for n, v in zip(labels, x + y) if not low <= v <= high]
        if outside:
            problems.append(f"outside the actuator band {low:g}–{high:g} Hz: "
                            + ", ".join(outside))
    relations = find_relations(x + y, tolerance_hz=tolerance_hz, max_order=max_order,
                               max_coefficient=max_coefficient, labels=labels)
    return FrequencyVerdict(ok=not relations and not problems, relations=tuple(relations),
                            tolerance_hz=float(tolerance_hz), max_order=max_order,
                            max_coefficient=max_coefficient, problems=tuple(problems))


def search_frequency_set(band_hz: tuple[float, float], count: int, *,
                         step_hz: float = 1.0, tolerance_hz: float = 1.0 / DEFAULT_AVERAGING_TIME_S,
                         max_order: int = DEFAULT_MAX_ORDER, primes_only: bool = False,
                         seed: int = 0, attempts: int = 200) -> list[float]:
    """A set of ``count`` frequencies on a ``step_hz`` grid inside ``band_hz`` free of relations.

    Randomised greedy search (deterministic for ``seed``); raises `ValueError` when none of
    ``attempts`` orderings yields a full set (the band is too narrow for that many terms).
    """
    low, high = band_hz
    grid = np.arange(math.ceil(low / step_hz), math.floor(high / step_hz) + 1) * step_hz
    if primes_only:
        grid = np.array([g for g in grid if float(g).is_integer() and _is_prime(int(g))])
    rng = np.random.default_rng(seed)
    for _ in range(attempts):
        chosen: list[float] = []
        for candidate in rng.permutation(grid):
            trial = chosen + [round(float(candidate), 6)]
            if not find_relations(trial, tolerance_hz=tolerance_hz, max_order=max_order,
                                  limit=1):
                chosen = trial
                if len(chosen) == count:
                    return chosen
    raise ValueError(f"no set of {count} frequencies in {low:g}–{high:g} Hz on a {step_hz:g} Hz "
                     f"grid avoids relations of order ≤ {max_order} within {tolerance_hz:g} Hz")


def _is_prime(n: int) -> bool:
    return n >= 2 and all(n % d for d in range(2, int(math.isqrt(n)) + 1))
