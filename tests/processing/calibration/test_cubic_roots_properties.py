"""`real_cubic_roots` under hypothesis, against independent truth: polynomials built from known
roots, `numpy.roots`, and the sign changes of the polynomial evaluated on a grid — for random
coefficients, including the degenerate ones (a vanishing cubic or quadratic term, constants)."""
from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from processing.calibration.triangulation import real_cubic_roots

GRID = 4001
moderate = st.floats(-1e3, 1e3, allow_nan=False, allow_subnormal=False)
# A coefficient that may be exactly zero or negligible against the others (the degenerate
# cases the solver treats as quadratic or linear), or of any moderate size.
coefficient = st.one_of(st.just(0.0), st.floats(-1e-13, 1e-13, allow_subnormal=False),
                        moderate)
scales = st.sampled_from([0.1, 1.0, 10.0, 100.0])


def evaluate(c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """c0 + c1 s + c2 s² + c3 s³ for each column of ``c`` (4, N) and row of ``s`` (…, N)."""
    return ((c[3] * s + c[2]) * s + c[1]) * s + c[0]


def magnitude(c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The size of the terms at ``s``: the scale of the rounding error of `evaluate`."""
    a = np.abs(s)
    return ((np.abs(c[3]) * a + np.abs(c[2])) * a + np.abs(c[1])) * a + np.abs(c[0])


@st.composite
def coefficient_sets(draw) -> np.ndarray:
    """(4, N) coefficients c0…c3 of N polynomials, solved in one call."""
    return np.array(draw(st.lists(st.tuples(coefficient, coefficient, coefficient, coefficient),
                                  min_size=1, max_size=16))).T


@settings(max_examples=150, deadline=None)
@given(coefficient_sets(), scales)
def test_every_root_returned_within_the_scale_is_a_root(c, scale):
    roots = real_cubic_roots(*c, scale=scale)
    assert roots.shape == (3, c.shape[1])
    near = np.isfinite(roots) & (np.abs(roots) <= scale)
    # Over |s| ≤ scale the terms the solver may neglect are below 1e-12 of the polynomial's
    # size there, so a root is a zero to that accuracy (plus rounding).
    size = magnitude(c, np.full_like(roots, scale))
    residual = np.abs(evaluate(c, roots))
    assert np.all(residual[near] <= 1e-9 * size[near]), (c, roots)


@settings(max_examples=150, deadline=None)
@given(coefficient_sets(), scales)
def test_every_sign_change_within_the_scale_holds_a_returned_root(c, scale):
    """Where the polynomial changes sign between grid points of [−scale, scale] (by more than
    its rounding error), there is a real root, and the solver returns one there."""
    roots = real_cubic_roots(*c, scale=scale)
    s = np.linspace(-scale, scale, GRID)[:, None]
    values = evaluate(c, s)
    # The solver works to a precision relative to the polynomial's size over the scale (it
    # neglects terms below 1e-12 of it): a sign change must hold beyond that.
    clear = np.abs(values) > 1e-9 * magnitude(c, np.full((1, c.shape[1]), scale))
    step = 2 * scale / (GRID - 1)
    for n in range(c.shape[1]):
        found = roots[:, n][np.isfinite(roots[:, n])]
        changes = np.nonzero(clear[:-1, n] & clear[1:, n]
                             & (np.sign(values[:-1, n]) != np.sign(values[1:, n])))[0]
        for i in changes:
            low, high = s[i, 0] - step, s[i + 1, 0] + step
            assert np.any((found >= low) & (found <= high)), (c[:, n], found, low, high)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.floats(-1, 1, allow_nan=False), min_size=1, max_size=3), moderate.filter(
    lambda a: abs(a) > 1e-3), scales)
def test_roots_of_a_polynomial_built_from_its_roots_are_found(unit_roots, leading, scale):
    """a ∏(s − rᵢ) with 1 to 3 well-separated real roots inside the scale: exactly those roots
    (a degree below 3 leaves the higher coefficients exactly zero)."""
    known = np.sort(np.array(unit_roots) * scale)
    assume(np.all(np.diff(known) > 1e-2 * scale))
    poly = leading * np.poly(known)[::-1]             # c0 … c_degree
    c = np.zeros((4, 1))
    c[:len(poly), 0] = poly
    roots = real_cubic_roots(*c, scale=scale)[:, 0]
    found = np.sort(roots[np.isfinite(roots)])
    np.testing.assert_allclose(found, known, rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(found, np.sort(np.roots(poly[::-1]).real), rtol=0,
                               atol=1e-7 * scale)


@settings(max_examples=150, deadline=None)
@given(st.tuples(moderate, moderate, moderate, moderate.filter(lambda a: abs(a) > 1e-3)),
       scales)
def test_a_full_cubic_matches_numpy_roots(coefficients, scale):
    """Every clearly real, simple root numpy finds within the scale is returned (numpy's own
    error on a root is its rounding error over the slope there)."""
    c = np.array(coefficients, dtype=float)[:, None]
    roots = real_cubic_roots(*c, scale=scale)[:, 0]
    found = roots[np.isfinite(roots)]
    size = magnitude(c, np.array([scale]))[0]
    for root in np.roots(c[::-1, 0]):
        slope = abs((3 * c[3, 0] * root + 2 * c[2, 0]) * root + c[1, 0])
        # how far the root moves when the polynomial moves by 1e-12 of its size
        error = 1e-12 * size / max(slope, 1e-300)
        if abs(root.imag) > 1e-9 * max(1.0, abs(root)) or abs(root.real) > scale \
                or error > 1e-6 * scale:
            continue                   # complex, outside the scale, or (near-)multiple
        assert np.min(np.abs(found - root.real)) <= 1e-6 * scale + 10 * error, (c, found, root)


def test_constants_and_zero_have_no_roots():
    roots = real_cubic_roots(np.array([0.0, 1.0, -3.0]), np.zeros(3), np.zeros(3), np.zeros(3))
    assert np.isnan(roots).all()
