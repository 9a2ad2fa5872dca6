"""Tests for baselines.fractional: GL weights, GL operators against closed forms, the short memory.

Closed forms (Podlubny 1999, sections 2.2, 7.2): ``w_j = (-1)^j binom(a, j)``; the fractional
integral of order ``a`` of a constant ``c`` (lower terminal 0) is ``c t^a / Gamma(1 + a)``. The GL
sum of a constant is ``h^a c sum_{j<=k} w^(-a)_j``, which converges to it with relative error
``O(h / t)``; at ``t = k h`` with ``k = 1000`` that is about ``1e-3``.
"""

import math

import numpy as np
import pytest

from baselines.fractional import ShortMemoryGL, gl_apply, gl_weights

DT = 1e-3


def binomial_weight(a: float, j: int) -> float:
    """``(-1)^j binom(a, j)`` from the product formula, independent of the recursion."""
    return (-1) ** j * math.prod((a - i) / (i + 1) for i in range(j))


@pytest.mark.parametrize("a", [-1.5, -0.6, -0.4, 0.0, 0.4, 0.6, 1.0, 2.0])
def test_gl_weights_recursion_and_binomials(a):
    w = gl_weights(a, 12)
    assert w[0] == 1.0
    for j in range(1, 12):
        assert w[j] == pytest.approx(w[j - 1] * (1 - (a + 1) / j), rel=1e-14, abs=1e-300)
        assert w[j] == pytest.approx(binomial_weight(a, j), rel=1e-12, abs=1e-15)


def test_gl_weights_integer_orders():
    np.testing.assert_array_equal(gl_weights(1.0, 5), [1, -1, 0, 0, 0])
    np.testing.assert_array_equal(gl_weights(2.0, 5), [1, -2, 1, 0, 0])
    np.testing.assert_array_equal(gl_weights(-1.0, 5), [1, 1, 1, 1, 1])


@pytest.mark.parametrize("count", [0, -1, 2.5])
def test_gl_weights_rejects_bad_count(count):
    with pytest.raises(ValueError, match="count"):
        gl_weights(0.5, count)


@pytest.mark.parametrize("alpha", [0.4, 0.6, 0.9])
@pytest.mark.parametrize("c", [1.0, -2.5])
def test_gl_integral_of_constant(alpha, c):
    n = 2001  # t = 0 .. 2 s
    t = DT * np.arange(n)
    integral = gl_apply(-alpha, np.full(n, c), DT)
    exact = c * t**alpha / math.gamma(1 + alpha)
    for k in (1000, 2000):  # relative error O(h / t) <= ~1e-3 here
        assert integral[k] == pytest.approx(exact[k], rel=2e-3)
    # the streaming operator gives the same numbers
    op = ShortMemoryGL(-alpha, DT, n)
    streamed = np.array([op.push(np.array([[c]]))[0][0, 0] for _ in range(n)])
    np.testing.assert_allclose(streamed, integral, rtol=1e-12)


def test_gl_derivative_of_order_one_is_backward_difference():
    rng = np.random.default_rng(1)
    f = rng.normal(size=50)
    d = gl_apply(1.0, f, DT)
    expected = np.diff(f, prepend=0.0) / DT  # zero before the lower terminal
    np.testing.assert_allclose(d, expected, rtol=1e-12)
    op = ShortMemoryGL(0.0, DT, 7)  # order 0 and order 1 (the pair), short memory
    pairs = [op.push(np.array([[x]])) for x in f]
    np.testing.assert_allclose([p[0][0, 0] for p in pairs], f, rtol=1e-14)
    np.testing.assert_allclose([p[1][0, 0] for p in pairs], expected, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("memory", [1, 5, 64, 400, 1000])
@pytest.mark.parametrize("order", [-0.4, -0.6, 0.3])
def test_short_memory_operator_matches_offline_sums(memory, order):
    rng = np.random.default_rng(2)
    f = rng.normal(size=(700, 2, 3))  # 700 samples of a (B=2, n=3) signal
    op = ShortMemoryGL(order, DT, memory)
    out = [op.push(x) for x in f]
    lower = np.array([o[0] for o in out])
    upper = np.array([o[1] for o in out])
    ref_lower = gl_apply(order, f, DT, memory)
    ref_upper = gl_apply(order + 1.0, f, DT, memory)
    np.testing.assert_allclose(lower, ref_lower, rtol=1e-10, atol=1e-10 * np.abs(ref_lower).max())
    np.testing.assert_allclose(upper, ref_upper, rtol=1e-9, atol=1e-10 * np.abs(ref_upper).max())


def test_short_memory_equals_full_memory_until_the_window_fills():
    f = np.sin(np.arange(300) * 0.05)
    full = gl_apply(-0.4, f, DT)
    short = gl_apply(-0.4, f, DT, memory=100)
    np.testing.assert_allclose(short[:100], full[:100], rtol=1e-14)
    assert not np.allclose(short[100:], full[100:])


def test_clear_with_mask_restarts_only_the_flagged_elements():
    rng = np.random.default_rng(3)
    f = rng.normal(size=(40, 2, 3))
    op = ShortMemoryGL(-0.4, DT, 16)
    for x in f[:25]:
        op.push(x)
    op.clear(np.array([False, True]))
    out = np.array([op.push(x)[1] for x in f[25:]])
    ref_kept = gl_apply(0.6, f[:, 0], DT, 16)[25:]
    ref_restarted = gl_apply(0.6, f[25:, 1], DT, 16)
    np.testing.assert_allclose(out[:, 0], ref_kept, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(out[:, 1], ref_restarted, rtol=1e-9, atol=1e-9)


def test_batch_shape_change_needs_full_clear():
    """A new batch size needs ``clear()``; after it the history is empty: the first sum is ``h^-a f_0``."""
    op = ShortMemoryGL(-0.4, DT, 10)
    op.push(np.ones((2, 3)))
    with pytest.raises(ValueError, match="clear"):
        op.push(np.zeros((1, 3)))
    op.clear()
    x = np.array([[0.5, -1.0, 2.0]])
    lower, upper = op.push(x)
    assert lower.shape == upper.shape == (1, 3)
    # only w_0 = 1 enters: D^-0.4 x = h^0.4 x and D^0.6 x = h^-0.6 x (nothing left of the old history)
    np.testing.assert_allclose(lower, DT**0.4 * x, rtol=1e-14)
    np.testing.assert_allclose(upper, DT**-0.6 * x, rtol=1e-14)


@pytest.mark.parametrize("memory", [0, -3, 2.0, True, None])
def test_memory_must_be_a_positive_integer(memory):
    with pytest.raises(ValueError, match="memory"):
        ShortMemoryGL(-0.4, DT, memory)
