"""Tests for ffsm_gym.metrics: closed-form integrals, conventions, windows, torque metrics, errors.

Tolerances for the trapezoidal rule come from its composite error bound
|E| <= (b - a) h^2 max|f''| / 12 (h = panel width). At h = 1e-3 s over a few seconds, this is
about 1e-6 times max|f''|. Integrands that are constant or linear in t are integrated exactly, so
only rounding tolerances apply to them.
"""

import math
import re

import numpy as np
import pytest

from ffsm_gym.metrics import (
    CONVENTIONS,
    MetricRow,
    TorqueMetrics,
    TrackingMetrics,
    metric_rows,
    torque_metrics,
    tracking_metrics,
)

DT = 1e-3
TORQUE_NAMES = ("peak_torque", "rms_torque", "control_energy", "saturation_time", "torque_tv")
TRACKING_NAMES = ("ISE", "IAE", "IATE")
UNITS = {
    "integral": {"ISE": "rad^2 s", "IAE": "rad s", "IATE": "rad s^2"},
    "paper": {"ISE": "rad^2", "IAE": "rad", "IATE": "rad s"},
    "-": {
        "peak_torque": "N m",
        "rms_torque": "N m",
        "control_energy": "N^2 m^2 s",
        "saturation_time": "s",
        "torque_tv": "N m",
    },
}


def grid(duration: float, dt: float = DT) -> np.ndarray:
    """Return the sample times of [0, duration] with N = round(duration/dt) panels ending at duration."""
    return np.linspace(0.0, duration, round(duration / dt) + 1)


def trapezoid_bound(duration: float, h: float, max_f2: float) -> float:
    """Return the composite trapezoid error bound, with headroom for rounding."""
    return 1.01 * duration * h**2 * max_f2 / 12 + 1e-12


# Each case: e(t), duration T, exact (ISE, IAE, IATE), and max|f''| of (e^2, |e|, t|e|) on [0, T].
CLOSED_FORM = {
    "constant": (
        lambda t: np.full_like(t, -0.7),
        2.0,
        (0.49 * 2.0, 0.7 * 2.0, 0.7 * 2.0**2 / 2),
        (0.0, 0.0, 0.0),
    ),
    "sine": (
        np.sin,
        math.pi,
        (math.pi / 2, 2.0, math.pi),
        (2.0, 1.0, 2.0 + math.pi),  # (sin^2)'' = 2 cos 2t; (t sin t)'' = 2 cos t - t sin t
    ),
    "ramp": (lambda t: t, 1.5, (1.5**3 / 3, 1.5**2 / 2, 1.5**3 / 3), (2.0, 0.0, 2.0)),
}


@pytest.mark.parametrize("case", CLOSED_FORM)
def test_integral_convention_matches_closed_form(case: str) -> None:
    signal, duration, exact, max_f2 = CLOSED_FORM[case]
    t = grid(duration)
    h = t[1] - t[0]
    result = tracking_metrics(t, signal(t)[:, None], convention="integral")
    assert isinstance(result, TrackingMetrics)
    for name, value, ref, m2 in zip(TRACKING_NAMES, result, exact, max_f2, strict=True):
        assert value.shape == (1,)
        assert abs(value[0] - ref) <= trapezoid_bound(duration, h, m2) + 1e-12 * abs(ref), name


def test_trapezoid_error_of_ramp_is_the_known_leading_term() -> None:
    # For f = t^2 the trapezoid error is exactly T h^2 / 6, so the rule (not just a tolerance) is pinned.
    t = grid(1.5)
    h = t[1] - t[0]
    ise = tracking_metrics(t, t[:, None]).ise[0]
    assert ise - 1.5**3 / 3 == pytest.approx(1.5 * h**2 / 6, rel=1e-6)


def test_joints_are_independent_columns() -> None:
    t = grid(math.pi)
    both = tracking_metrics(t, np.column_stack([np.sin(t), 2 * np.sin(t)]))
    assert both.iae == pytest.approx([2.0, 4.0], rel=1e-6)
    assert both.ise == pytest.approx([math.pi / 2, 2 * math.pi], rel=1e-6)


@pytest.fixture
def random_record() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    t = np.arange(501) * DT
    return t, rng.normal(scale=0.1, size=(501, 3))


def test_paper_convention_is_the_plain_sum(random_record: tuple[np.ndarray, np.ndarray]) -> None:
    t, e = random_record
    paper = tracking_metrics(t, e, convention="paper")
    for j in range(e.shape[1]):
        assert paper.ise[j] == pytest.approx(sum(ek**2 for ek in e[:, j]), rel=1e-12)
        assert paper.iae[j] == pytest.approx(sum(abs(ek) for ek in e[:, j]), rel=1e-12)
        assert paper.iate[j] == pytest.approx(
            sum(tk * abs(ek) for tk, ek in zip(t, e[:, j], strict=True)), rel=1e-12
        )


def test_paper_is_integral_over_dt_plus_half_end_samples(
    random_record: tuple[np.ndarray, np.ndarray],
) -> None:
    # On a uniform grid: sum_k f_k = (trapezoid integral)/dt + (f_0 + f_N)/2 exactly.
    t, e = random_record
    paper = tracking_metrics(t, e, convention="paper")
    integral = tracking_metrics(t, e, convention="integral")
    integrands = (e**2, np.abs(e), t[:, None] * np.abs(e))
    for p, i, f in zip(paper, integral, integrands, strict=True):
        assert p == pytest.approx(i / DT + (f[0] + f[-1]) / 2, rel=1e-9)
        assert p != pytest.approx(i, rel=0.5)  # the conventions differ by a factor of about 1/dt


def test_iate_weights_by_absolute_time() -> None:
    t = grid(3.0)
    iate = tracking_metrics(t, np.ones((t.size, 1)), window=(1.0, 2.0)).iate[0]
    assert iate == pytest.approx((2.0**2 - 1.0**2) / 2, rel=1e-9)  # not (2 - 1)^2 / 2


def test_single_sample_window_has_zero_integral_and_one_term_sum() -> None:
    t = grid(1.0)
    e = np.full((t.size, 1), 0.5)
    assert tracking_metrics(t, e, window=(0.5, 0.5)).iae[0] == 0.0
    assert tracking_metrics(t, e, convention="paper", window=(0.5, 0.5)).iae[0] == pytest.approx(0.5)


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_list_input_equals_array_input(convention: str) -> None:
    t = grid(0.01)
    e = np.sin(40 * t)[:, None]
    from_arrays = tracking_metrics(t, e, convention=convention)
    from_lists = tracking_metrics(t.tolist(), e.tolist(), convention=convention)
    for a, b in zip(from_arrays, from_lists, strict=True):
        np.testing.assert_array_equal(a, b)


def test_pre_and_post_add_up_to_full_when_onset_is_a_sample() -> None:
    t = np.arange(2001) * DT
    e = np.column_stack([np.sin(3 * t), np.exp(-t)])
    onset = t[700]
    full, pre, post = (tracking_metrics(t, e, window=w) for w in (None, (0.0, onset), (onset, t[-1])))
    np.testing.assert_allclose(pre.iae + post.iae, full.iae, rtol=1e-12)
    np.testing.assert_allclose(pre.ise + post.ise, full.ise, rtol=1e-12)


def test_pre_and_post_miss_at_most_one_panel_when_onset_is_between_samples() -> None:
    t = np.arange(2001) * DT
    e = np.column_stack([np.sin(3 * t), np.exp(-t)])
    onset = t[700] + 0.4 * DT
    full, pre, post = (tracking_metrics(t, e, window=w) for w in (None, (0.0, onset), (onset, t[-1])))
    gap = full.iae - (pre.iae + post.iae)
    assert np.all(gap > 0)  # the panel straddling the onset belongs to neither window
    assert np.all(gap <= DT * np.abs(e).max(axis=0))


@pytest.fixture
def torque_record() -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    dt = 0.1
    t = np.arange(6) * dt
    tau = np.array([[1.0, 0.5], [-3.0, 0.5], [2.0, 0.5], [2.0, 0.5], [0.0, 0.5]])
    saturated = np.zeros_like(tau, dtype=bool)
    saturated[[1, 2], 0] = True
    saturated[4, 1] = True
    return t, tau, saturated, dt


def test_torque_metrics_by_hand(torque_record: tuple[np.ndarray, np.ndarray, np.ndarray, float]) -> None:
    t, tau, saturated, dt = torque_record
    m = torque_metrics(t, tau, saturated, dt)
    assert isinstance(m, TorqueMetrics)
    np.testing.assert_allclose(m.peak, [3.0, 0.5])
    np.testing.assert_allclose(m.rms, [math.sqrt((1 + 9 + 4 + 4 + 0) / 5), 0.5])
    np.testing.assert_allclose(m.energy, [18 * dt, 5 * 0.25 * dt])
    np.testing.assert_allclose(m.saturation_time, [2 * dt, 1 * dt])
    np.testing.assert_allclose(m.total_variation, [4 + 5 + 0 + 2, 0.0])


def test_torque_window_is_half_open(torque_record: tuple[np.ndarray, np.ndarray, np.ndarray, float]) -> None:
    t, tau, saturated, dt = torque_record
    m = torque_metrics(t, tau, saturated, dt, window=(0.1, 0.3))  # steps starting at 0.1 and 0.2
    np.testing.assert_allclose(m.peak, [3.0, 0.5])
    np.testing.assert_allclose(m.rms, [math.sqrt((9 + 4) / 2), 0.5])
    np.testing.assert_allclose(m.energy, [13 * dt, 2 * 0.25 * dt])
    np.testing.assert_allclose(m.saturation_time, [2 * dt, 0.0])
    np.testing.assert_allclose(m.total_variation, [5.0, 0.0])


@pytest.mark.parametrize("k", [1, 3, 7, 29, 701])
@pytest.mark.parametrize("nudge", [-1e-12, 0.0, 1e-12])
def test_window_bounds_tolerate_rounding_of_sample_times(k: int, nudge: float) -> None:
    # A bound a rounding error away from t_k counts as t_k: [0, t_k] holds k+1 samples and k steps.
    t = np.arange(1001) * DT
    ones = np.ones((1000, 1), dtype=bool)
    window = (0.0, k * DT + nudge)
    assert torque_metrics(t, ones.astype(float), ones, DT, window=window).saturation_time[0] == (
        pytest.approx(k * DT)
    )
    paper_count = tracking_metrics(t, np.ones((1001, 1)), convention="paper", window=window).iae[0]
    assert paper_count == k + 1


def test_torque_windows_partition_the_steps(
    torque_record: tuple[np.ndarray, np.ndarray, np.ndarray, float],
) -> None:
    t, tau, saturated, dt = torque_record
    full, pre, post = (torque_metrics(t, tau, saturated, dt, window=w) for w in (None, (0, 0.2), (0.2, 0.5)))
    np.testing.assert_allclose(pre.energy + post.energy, full.energy)
    np.testing.assert_allclose(pre.saturation_time + post.saturation_time, full.saturation_time)
    # Total variation per window leaves out the jump across the boundary (-3 -> 2 here).
    np.testing.assert_allclose(pre.total_variation + post.total_variation, full.total_variation - [5, 0])


def make_record(n_steps: int = 400, n: int = 2) -> tuple[np.ndarray, ...]:
    t = np.arange(n_steps + 1) * DT
    error = np.cos(np.outer(t, np.arange(1, n + 1)))
    torque = np.sin(np.outer(t[:-1], np.arange(1, n + 1)) * 10)
    saturated = np.abs(torque) > 0.9
    return t, error, torque, saturated


def keys(rows: list[MetricRow]) -> set[tuple[str, str, str, str]]:
    return {(r.joint, r.metric, r.convention, r.window) for r in rows}


@pytest.mark.parametrize("conventions", [CONVENTIONS, ("paper",), ("integral",), ()])
@pytest.mark.parametrize(("onset", "windows"), [(None, ("full",)), (0.15, ("full", "pre", "post"))])
def test_metric_rows_keys(
    conventions: tuple[str, ...], onset: float | None, windows: tuple[str, ...]
) -> None:
    t, error, torque, saturated = make_record()
    rows = metric_rows(t, error, torque, saturated, DT, onset=onset, conventions=conventions)
    expected = {
        (j, m, c, w) for j in ("q0", "q1") for w in windows for c in conventions for m in TRACKING_NAMES
    }
    expected |= {(j, m, "-", w) for j in ("q0", "q1") for w in windows for m in TORQUE_NAMES}
    assert keys(rows) == expected
    assert len(rows) == len(expected)  # no duplicates
    assert all(isinstance(r.value, float) and math.isfinite(r.value) for r in rows)


def test_metric_rows_never_mix_conventions() -> None:
    t, error, torque, saturated = make_record()
    rows = metric_rows(t, error, torque, saturated, DT, onset=0.2)
    for r in rows:
        expected_convention = "-" if r.metric in TORQUE_NAMES else r.convention
        assert r.convention == expected_convention
        assert r.convention in (*CONVENTIONS, "-")
        assert r.unit == UNITS[r.convention][r.metric]


def test_metric_rows_values_match_the_functions() -> None:
    t, error, torque, saturated = make_record()
    onset = 0.2
    rows = {
        (r.joint, r.metric, r.convention, r.window): r.value
        for r in metric_rows(t, error, torque, saturated, DT, onset=onset)
    }
    windows = {"full": None, "pre": (0.0, onset), "post": (onset, t[-1])}
    for w, window in windows.items():
        for conv in CONVENTIONS:
            tm = tracking_metrics(t, error, convention=conv, window=window)
            assert rows[("q1", "IATE", conv, w)] == tm.iate[1]
        qm = torque_metrics(t, torque, saturated, DT, window=window)
        assert rows[("q0", "torque_tv", "-", w)] == qm.total_variation[0]
        assert rows[("q1", "saturation_time", "-", w)] == qm.saturation_time[1]
    assert rows[("q0", "IAE", "paper", "full")] != rows[("q0", "IAE", "integral", "full")]


@pytest.mark.parametrize("onset", [0.0, -1.0, 0.4, 0.3995, 5.0])
def test_metric_rows_onset_outside_record_reports_full_only(onset: float) -> None:
    # The record spans [0, 0.4] s; the last torque step starts at 0.399 s.
    t, error, torque, saturated = make_record()
    rows = metric_rows(t, error, torque, saturated, DT, onset=onset)
    assert {r.window for r in rows} == {"full"}


def test_metric_rows_joint_names_and_single_string_convention() -> None:
    t, error, torque, saturated = make_record()
    rows = metric_rows(t, error, torque, saturated, DT, conventions="paper", joint_names=["base", "elbow"])
    assert {r.joint for r in rows} == {"base", "elbow"}
    assert {r.convention for r in rows} == {"paper", "-"}


T_IDX, E_IDX, TAU_IDX, SAT_IDX = range(4)


def _record() -> tuple[np.ndarray, ...]:
    return make_record(n_steps=10, n=2)


def _with(index: int, value: object) -> tuple[object, ...]:
    args: list[object] = list(_record())
    args[index] = value
    return tuple(args)


def _tq(args: tuple[object, ...]) -> tuple[object, ...]:
    """Pick (t, torque, saturated) out of a (t, error, torque, saturated) record."""
    return args[T_IDX], args[TAU_IDX], args[SAT_IDX]


def _nan_at(index: int) -> tuple[object, ...]:
    arr = np.array(_record()[index], dtype=float)
    arr.flat[3] = np.nan
    return _with(index, arr)


BAD_TRACKING = {
    "t 2-D": ("t", lambda: tracking_metrics(np.zeros((11, 2)), _record()[E_IDX])),
    "t decreasing": ("t", lambda: tracking_metrics(_record()[T_IDX][::-1], _record()[E_IDX])),
    "t nan": ("t", lambda: tracking_metrics(*_nan_at(T_IDX)[:2])),
    "error rows": ("error", lambda: tracking_metrics(_record()[T_IDX], _record()[E_IDX][:-1])),
    "error 1-D": ("error", lambda: tracking_metrics(_record()[T_IDX], _record()[E_IDX][:, 0])),
    "error nan": ("error", lambda: tracking_metrics(*_nan_at(E_IDX)[:2])),
    "error text": ("error", lambda: tracking_metrics(_record()[T_IDX], "abc")),
    "convention": ("convention", lambda: tracking_metrics(*_record()[:2], convention="sum")),
    "window reversed": ("window", lambda: tracking_metrics(*_record()[:2], window=(0.005, 0.001))),
    "window empty": ("window", lambda: tracking_metrics(*_record()[:2], window=(1.0, 2.0))),
    "window not pair": ("window", lambda: tracking_metrics(*_record()[:2], window=(0.0,))),
    "window nan": ("window", lambda: tracking_metrics(*_record()[:2], window=(0.0, float("nan")))),
}
BAD_TORQUE = {
    "torque rows": ("torque", lambda: torque_metrics(*_tq(_with(TAU_IDX, np.zeros((11, 2)))), DT)),
    "torque nan": ("torque", lambda: torque_metrics(*_tq(_nan_at(TAU_IDX)), DT)),
    "saturated shape": (
        "saturated",
        lambda: torque_metrics(*_tq(_with(SAT_IDX, np.zeros((10, 3), bool))), DT),
    ),
    "saturated values": ("saturated", lambda: torque_metrics(*_tq(_with(SAT_IDX, np.full((10, 2), 2))), DT)),
    "dt zero": ("dt", lambda: torque_metrics(*_tq(_record()), 0.0)),
    "dt negative": ("dt", lambda: torque_metrics(*_tq(_record()), -DT)),
    "dt nan": ("dt", lambda: torque_metrics(*_tq(_record()), float("nan"))),
    "dt inf": ("dt", lambda: torque_metrics(*_tq(_record()), float("inf"))),
    "dt text": ("dt", lambda: torque_metrics(*_tq(_record()), "fast")),
    "t spacing vs dt": ("t", lambda: torque_metrics(*_tq(_record()), 2 * DT)),
    "window no steps": ("window", lambda: torque_metrics(*_tq(_record()), DT, window=(0.005, 0.005))),
}
BAD_ROWS = {
    "joint count": (
        "torque",
        lambda: metric_rows(*_with(TAU_IDX, np.zeros((10, 3)))[:3], np.zeros((10, 3), bool), DT),
    ),
    "joint_names length": ("joint_names", lambda: metric_rows(*_record(), DT, joint_names=["a"])),
    "joint_names repeated": ("joint_names", lambda: metric_rows(*_record(), DT, joint_names=["a", "a"])),
    "conventions unknown": (
        "conventions",
        lambda: metric_rows(*_record(), DT, conventions=("integral", "x")),
    ),
    "conventions repeated": (
        "conventions",
        lambda: metric_rows(*_record(), DT, conventions=("paper", "paper")),
    ),
    "onset nan": ("onset", lambda: metric_rows(*_record(), DT, onset=float("nan"))),
}
BAD_INPUTS = {**BAD_TRACKING, **BAD_TORQUE, **BAD_ROWS}


@pytest.mark.parametrize("case", BAD_INPUTS)
def test_bad_input_raises_value_error_naming_the_argument(case: str) -> None:
    argument, call = BAD_INPUTS[case]
    with pytest.raises(ValueError, match=rf"^{re.escape(argument)}\b") as excinfo:
        call()
    assert excinfo.value.__context__ is None or excinfo.value.__suppress_context__


def test_unknown_convention_message_lists_the_valid_ones() -> None:
    with pytest.raises(ValueError, match=r"'integral', 'paper'.*'sum'"):
        tracking_metrics(*_record()[:2], convention="sum")
