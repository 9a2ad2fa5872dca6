"""Property-based fuzzing of the public surface (hypothesis).

Every property draws a mix of valid and invalid inputs and checks one contract: a valid input works
(finite observations and actions, no warning of any kind), an invalid one raises ``ValueError`` whose
message names it (on the command line: an argparse usage error, exit code 2, naming the option), and
nothing else happens: no ``TypeError``, ``ZeroDivisionError``, ``AttributeError``, no numpy warning,
no NaN or inf in the observation of an episode that has not terminated. A diverging plant or closed
loop ends its episode with ``terminated`` and ``info["diverged"]``.

Inputs are tagged by how they were drawn: ``VALID`` must be accepted, ``INVALID`` must be rejected, and
``WILD`` (arbitrary floats, extreme magnitudes) may go either way but must keep the contract.
Hypothesis runs derandomized (fixed seed, no example database) with a bounded number of examples, so a
CI run is reproducible; the examples actually run are counted per property and printed when the module
finishes ("fuzz cases run: ...").
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import math
import sys
import warnings
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from baselines import CONTROLLERS, PRESETS, make_controller
from baselines.gains import MAX_GAIN
from ffsm_gym.env import FFSMTrackEnv
from ffsm_gym.params import MAX_REPORTED, Body, ChainParams, Disturbance, UnknownDynamics
from ffsm_gym.randomization import Randomization
from ffsm_gym.scenarios import Scenario, SinusoidalReference
from ffsm_gym.task import MAX_EPISODE_STEPS, DivergenceBounds, RewardWeights
from ffsm_gym.vector import FFSMTrackVectorEnv

ROOT = Path(__file__).resolve().parents[1]
N = 3  # coordinates of the default chain
OBS_DIM = 16
BOUNDS = DivergenceBounds()

#: Examples run per property (incremented in each test body), printed when the module finishes.
RUNS: Counter[str] = Counter()


def fuzz(max_examples: int, capsys: bool = False) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Hypothesis settings of every property: reproducible, no deadline, a bounded budget.

    ``capsys``: the test drains ``capsys`` at the start of each example, so sharing the
    function-scoped fixture between examples is safe.
    """
    checks = [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much]
    if capsys:
        checks.append(HealthCheck.function_scoped_fixture)
    return settings(max_examples=max_examples, deadline=None, derandomize=True, database=None,
                    suppress_health_check=checks)


@pytest.fixture(scope="module", autouse=True)
def _report_fuzz_cases(request: pytest.FixtureRequest) -> Iterator[None]:
    yield
    lines = [f"fuzz cases run: {sum(RUNS.values())}"] + [f"  {k}: {v}" for k, v in sorted(RUNS.items())]
    capture = request.config.pluginmanager.get_plugin("capturemanager")
    with capture.global_and_fixture_disabled() if capture is not None else contextlib.nullcontext():
        print("\n" + "\n".join(lines), file=sys.stderr)


@contextlib.contextmanager
def no_warnings() -> Iterator[None]:
    """Turn every warning (numpy's RuntimeWarning, ComplexWarning, DeprecationWarning...) into an error."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


# ---------------------------------------------------------------------------------------------
# Tagged inputs and lazily built objects.

VALID, INVALID, WILD = "valid", "invalid", "wild"


@dataclass(frozen=True)
class Tagged:
    """A drawn value, how it was drawn, and the names an error about it may use."""

    value: Any
    kind: str  # VALID, INVALID or WILD
    names: tuple[str, ...] = ()


@dataclass(frozen=True)
class Build:
    """A constructor call made inside the test: its validation errors are under test too."""

    factory: Callable[..., Any]
    kwargs: dict[str, Any] = field(default_factory=dict)

    def __call__(self) -> Any:
        return self.factory(**{k: realize(v) for k, v in self.kwargs.items()})

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.kwargs.items())
        return f"{getattr(self.factory, '__name__', 'build')}({args})"


def realize(value: Any) -> Any:
    """Call a :class:`Build` (also inside tuples); leave anything else alone."""
    if isinstance(value, Build):
        return value()
    if isinstance(value, tuple):
        return tuple(realize(v) for v in value)
    return value


def combine(kinds: list[str]) -> str:
    """The kind of a compound input: invalid if a part is, valid if all parts are, else wild."""
    if INVALID in kinds:
        return INVALID
    return VALID if all(k == VALID for k in kinds) else WILD


def tag(strategy: st.SearchStrategy[Any], kind: str, *names: str) -> st.SearchStrategy[Tagged]:
    return strategy.map(lambda v: Tagged(v, kind, names))


def weighted(*choices: tuple[int, st.SearchStrategy[Any]]) -> st.SearchStrategy[Any]:
    """Draw from one of ``choices``, picked with the given integer weights."""
    return st.sampled_from([s for w, s in choices for _ in range(w)]).flatmap(lambda s: s)


def floats(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def vec(element: st.SearchStrategy[Any], n: int = N) -> st.SearchStrategy[tuple[Any, ...]]:
    return st.tuples(*[element] * n)


def assert_names(exc: ValueError, candidates: list[Tagged]) -> None:
    """The message must name one of the candidate inputs (a keyword or one of its fields)."""
    message = str(exc)
    names = {n for t in candidates for n in t.names}
    assert any(n in message for n in names), f"{message!r} names none of {sorted(names)}"


#: Values that are no real number at all (strings are rejected even when they would parse as one).
NOT_NUMBERS = st.one_of(
    st.none(), st.booleans(), st.text(max_size=4), st.sampled_from(["1", "0.5", "123", "nan", "1e3"]),
    st.binary(max_size=3), st.just(object()),
    st.complex_numbers(max_magnitude=10, allow_nan=False), st.sets(st.integers(), max_size=3),
    st.dictionaries(st.text(max_size=2), st.integers(), max_size=2), st.just(np.bool_(True)),
)
NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf, 10**400, -(10**400)])
EXTREME = st.sampled_from([1e300, -1e300, 1e-300, 5e-324, 1.7976931348623157e308, MAX_REPORTED, 1e31, 0.0,
                           -0.0])
ANY_FLOAT = st.one_of(st.floats(), EXTREME, st.integers(-(10**6), 10**6))
SMALL = floats(-1.0, 1.0)
BAD_VEC = st.one_of(vec(NON_FINITE), st.tuples(SMALL, SMALL), NOT_NUMBERS)


def obj(factory: Callable[..., Any], valid: dict[str, st.SearchStrategy[Any]],
        invalid: dict[str, st.SearchStrategy[Any]], wild: dict[str, st.SearchStrategy[Any]],
        names: tuple[str, ...]) -> st.SearchStrategy[Tagged]:
    """A lazily built dataclass: some fields valid, or one of them invalid, or all of them wild."""

    @st.composite
    def draw_obj(draw: st.DrawFn) -> Tagged:
        kind = draw(st.sampled_from([VALID, VALID, INVALID, WILD]))
        chosen = draw(st.lists(st.sampled_from(sorted(valid)), unique=True, max_size=len(valid)))
        if kind == WILD:
            kwargs = {k: draw(wild[k]) for k in chosen}
        else:
            kwargs = {k: draw(valid[k]) for k in chosen}
            if kind == INVALID:
                bad = draw(st.sampled_from(sorted(invalid)))
                kwargs[bad] = draw(invalid[bad])
        return Tagged(Build(factory, kwargs), kind, (*names, *valid))

    return draw_obj()


# ---------------------------------------------------------------------------------------------
# 1. FFSMTrackEnv(**kwargs): every documented keyword.


def scenario(reference: Any = (0.0,) * N, **kwargs: Any) -> Scenario:
    reference = realize(reference)
    if isinstance(reference, tuple):
        reference = SinusoidalReference(reference)
    return Scenario("fuzzed", reference, **{"q0": (0.0,) * N, **kwargs})


def reference(offset: Any, amplitude: Any = (0.0,) * N, frequency: Any = (0.0,) * N,
              phase: Any = (0.0,) * N) -> Build:
    return Build(SinusoidalReference, {"offset": offset, "amplitude": amplitude, "frequency": frequency,
                                       "phase": phase})


SCENARIO_OBJECTS = obj(
    scenario,
    valid={"reference": st.builds(reference, vec(SMALL), vec(SMALL), vec(floats(0, 10)), vec(floats(-4, 4))),
           "q0": vec(SMALL), "qdot0": vec(SMALL)},
    invalid={"reference": st.one_of(
        vec(NON_FINITE).map(reference),
        st.just(Build(SinusoidalReference, {"offset": (0.0, 0.0)})),  # 2 coordinates for a 3-DOF chain
        st.just(reference((0.0,) * N, (1e31, 0.0, 0.0))),  # beyond the float32 observation
        st.just(reference((0.0,) * N, (1.0,) * N, (1e16, 0.0, 0.0))),  # qr_ddot = 1e32 rad/s^2
    ), "q0": st.one_of(BAD_VEC, st.just((1e31, 0.0, 0.0))),
        "qdot0": st.one_of(BAD_VEC, st.just((0.0, 2e30, 0.0)))},
    wild={"reference": st.builds(reference, vec(ANY_FLOAT), vec(ANY_FLOAT), vec(ANY_FLOAT)),
          "q0": vec(ANY_FLOAT), "qdot0": vec(ANY_FLOAT)},
    names=("offset", "amplitude", "frequency", "phase", "reference"),
)

DISTURBANCE_FIELDS = ("amplitude", "frequency", "phase", "onset")
DISTURBANCE_OBJECTS = obj(
    Disturbance,
    valid={"amplitude": st.one_of(floats(0, 50), vec(floats(-50, 50))),
           "frequency": st.one_of(floats(0, 20), vec(floats(0, 20))),
           "phase": st.one_of(floats(-4, 4), vec(floats(-4, 4))),
           "onset": st.one_of(floats(0, 30), vec(floats(0, 30)))},
    invalid={"amplitude": st.one_of(NON_FINITE, NOT_NUMBERS, st.tuples(SMALL, SMALL)),
             "onset": st.one_of(floats(-1e3, -1e-3), NON_FINITE), "phase": vec(SMALL, 4)},
    wild={k: st.one_of(ANY_FLOAT, vec(ANY_FLOAT)) for k in DISTURBANCE_FIELDS},
    names=DISTURBANCE_FIELDS,
)

UNKNOWN_FIELDS = ("mass_scale", "inertia_scale", "viscous", "coulomb", "coulomb_velocity")
UNKNOWN_OBJECTS = obj(
    UnknownDynamics,
    valid={"mass_scale": floats(0.5, 2.0), "inertia_scale": floats(0.5, 2.0), "viscous": vec(floats(0, 10)),
           "coulomb": vec(floats(0, 10)), "coulomb_velocity": floats(1e-4, 1.0)},
    invalid={"mass_scale": st.one_of(floats(-10, 0), NON_FINITE, NOT_NUMBERS, st.just(1e31)),
             "viscous": st.one_of(floats(0, 1), st.tuples(SMALL, SMALL), vec(floats(-5, -0.1)),
                                  vec(NON_FINITE)),
             "coulomb_velocity": st.one_of(st.just(0.0), NON_FINITE)},
    wild={"mass_scale": ANY_FLOAT, "inertia_scale": ANY_FLOAT, "viscous": vec(ANY_FLOAT),
          "coulomb": vec(ANY_FLOAT), "coulomb_velocity": ANY_FLOAT},
    names=UNKNOWN_FIELDS,
)

REWARD_OBJECTS = obj(
    RewardWeights, valid={"tracking": floats(0, 10), "torque": floats(0, 1)},
    invalid={"tracking": st.one_of(floats(-10, -1e-9), NON_FINITE, st.just(1e31)), "torque": NOT_NUMBERS},
    wild={"tracking": ANY_FLOAT, "torque": ANY_FLOAT}, names=())

DIVERGENCE_OBJECTS = obj(
    DivergenceBounds, valid={"max_rate": floats(1.0, 1e3), "max_angle": floats(2.0, 1e3)},
    invalid={"max_rate": st.one_of(floats(-10, 0), NON_FINITE, st.just(1e31)), "max_angle": NOT_NUMBERS},
    wild={"max_rate": ANY_FLOAT, "max_angle": ANY_FLOAT}, names=())


def ranges(lo: float, hi: float) -> st.SearchStrategy[tuple[float, float]]:
    return st.tuples(floats(lo, hi), floats(lo, hi)).map(lambda p: tuple(sorted(p)))


RANDOMIZATION_FIELDS = ("mass_scale", "inertia_scale", "friction_scale", "amplitude", "frequency", "phase",
                        "onset")
RANDOMIZATION_OBJECTS = obj(
    Randomization,
    valid={"mass_scale": ranges(0.5, 2.0), "inertia_scale": ranges(0.5, 2.0), "friction_scale": ranges(0, 3),
           "amplitude": ranges(0, 50), "frequency": ranges(0, 20), "phase": ranges(-7, 7),
           "onset": ranges(0, 20)},
    invalid={"mass_scale": st.one_of(st.just((2.0, 1.0)), st.just((0.0, 1.0)), st.just((1e300, 1e300)),
                                     vec(floats(0.5, 1), 3), floats(0.5, 1)),
             "phase": st.one_of(st.just((-1e308, 1e308)), st.tuples(NON_FINITE, SMALL)),
             "onset": st.one_of(st.just((-1.0, 1.0)), NOT_NUMBERS)},
    wild={k: st.tuples(ANY_FLOAT, ANY_FLOAT) for k in RANDOMIZATION_FIELDS},
    names=(),
)


def body(mass: Any, inertia: Any = 1.0, length: Any = 1.0) -> Build:
    return Build(Body, {"mass": mass, "inertia": inertia, "length": length})


BODY = st.builds(body, floats(0.1, 100), floats(0.1, 100), floats(0.1, 3))
BAD_BODY = st.builds(body, st.one_of(floats(-10, 0), NON_FINITE, NOT_NUMBERS, st.just(1e31)))
WILD_BODY = st.builds(body, ANY_FLOAT, ANY_FLOAT, ANY_FLOAT)
CHAIN_OBJECTS = obj(
    ChainParams,
    valid={"base": BODY, "links": st.tuples(BODY, BODY), "joint1_offset": floats(0, 2),
           "com_fraction": floats(0, 1)},
    invalid={"base": st.one_of(BAD_BODY, NOT_NUMBERS),
             "links": st.one_of(st.tuples(BAD_BODY, BODY), st.just(())),
             "com_fraction": st.one_of(floats(1.01, 10), NON_FINITE), "joint1_offset": st.just(1e31)},
    wild={"base": WILD_BODY, "links": st.tuples(WILD_BODY, WILD_BODY), "joint1_offset": ANY_FLOAT,
          "com_fraction": ANY_FLOAT},
    names=("mass", "inertia", "length"),
)


def keyword(name: str, valid: st.SearchStrategy[Any], invalid: st.SearchStrategy[Any],
            wild: st.SearchStrategy[Any] | None = None, objects: st.SearchStrategy[Tagged] | None = None,
            names: tuple[str, ...] = ()) -> st.SearchStrategy[Tagged]:
    """The values of one keyword; an error about it must name ``name`` (or one of ``names``)."""
    parts = [(2, tag(valid, VALID, name, *names)), (1, tag(invalid, INVALID, name, *names))]
    if wild is not None:
        parts.append((1, tag(wild, WILD, name, *names)))
    if objects is not None:
        parts.append((2, objects.map(lambda t: Tagged(t.value, t.kind, (name, *names, *t.names)))))
    return weighted(*parts)


def other_text(*valid: str) -> st.SearchStrategy[str]:
    return st.text(max_size=6).filter(lambda s: s not in valid)


DIVISORS_OF_20 = [1e-3, 2e-3, 4e-3, 5e-3, 0.01, 0.02, 0.05, 0.1, 0.5, 1.0, 2.0, 20.0]
BAD_POSITIVE = st.one_of(floats(-1, 0), NON_FINITE, NOT_NUMBERS)

KEYWORDS: dict[str, st.SearchStrategy[Tagged]] = {
    "scenario": keyword(
        "scenario", st.sampled_from(["time-varying", "constant"]),
        st.one_of(other_text("time-varying", "constant"), st.none(), st.integers(),
                  st.lists(st.integers(), max_size=2)),
        objects=SCENARIO_OBJECTS),
    "disturbance": keyword(
        "disturbance", st.sampled_from(["paper", None]),
        st.one_of(other_text("paper"), ANY_FLOAT, st.just(Randomization())), objects=DISTURBANCE_OBJECTS),
    "unknown_dynamics": keyword(
        "unknown_dynamics", st.sampled_from(["paper", None]),
        st.one_of(other_text("paper"), ANY_FLOAT, st.just(Disturbance())), objects=UNKNOWN_OBJECTS),
    "noise_std": keyword(
        "noise_std", floats(0, 1), st.one_of(floats(-1e3, -1e-12), NON_FINITE, NOT_NUMBERS, st.just(1e31)),
        wild=ANY_FLOAT),
    "integrator": keyword(
        "integrator", st.sampled_from(["euler", "rk4"]),
        st.one_of(other_text("euler", "rk4"), NOT_NUMBERS, st.just(np.array(["euler", "rk4"])))),
    "payload": keyword(
        "payload", st.booleans(),
        st.one_of(st.integers(), st.text(max_size=3), st.none(), st.just(np.bool_(True)))),
    "dt": keyword(
        "dt", st.sampled_from(DIVISORS_OF_20),
        st.one_of(BAD_POSITIVE, st.sampled_from([1e-300, 0.3, 1e300])),  # too many, fractional, zero steps
        wild=ANY_FLOAT, names=("duration",)),
    "duration": keyword(
        "duration", st.integers(1, 20_000).map(lambda k: k * 1e-3),
        st.one_of(BAD_POSITIVE, st.sampled_from([1e-300, 0.0105, 1e6, 1e300])),
        wild=ANY_FLOAT, names=("dt",)),
    "torque_limit": keyword(
        "torque_limit", st.one_of(floats(1, 1e4), vec(floats(1, 1e4))),
        st.one_of(BAD_POSITIVE, st.tuples(SMALL, SMALL), vec(floats(-10, 0))),
        wild=st.one_of(ANY_FLOAT, vec(ANY_FLOAT))),
    "reward_weights": keyword(
        "reward_weights", st.none(), st.one_of(st.integers(), st.just("paper"), st.just(DivergenceBounds())),
        objects=REWARD_OBJECTS),
    "divergence": keyword(
        "divergence", st.none(), st.one_of(st.integers(), st.just("paper"), st.just(RewardWeights())),
        objects=DIVERGENCE_OBJECTS),
    "randomization": keyword(
        "randomization", st.none(),
        st.one_of(st.integers(), st.just("paper"), st.just({"mass_scale": (1, 2)})),
        objects=RANDOMIZATION_OBJECTS),
    "render_mode": keyword(
        "render_mode", st.sampled_from([None, "rgb_array", "human"]),
        st.one_of(other_text("rgb_array", "human"), st.integers(), st.lists(st.none(), max_size=1))),
    "chain": keyword(
        "chain", st.none(), st.one_of(st.integers(), st.just("table1"), st.just(Body(1, 1, 1))),
        objects=CHAIN_OBJECTS),
}


def out_of_bounds(info: dict[str, Any], bounds: DivergenceBounds = BOUNDS) -> bool:
    """Whether the true state in ``info`` left ``bounds`` (or is not finite)."""
    q, qdot = np.asarray(info["q"]), np.asarray(info["qdot"])
    return not (np.all(np.abs(q) <= bounds.max_angle) and np.all(np.abs(qdot) <= bounds.max_rate))


def run_episode(env: FFSMTrackEnv, actions: list[np.ndarray]) -> None:
    """Step ``actions``: finite and in bounds until ``terminated``, which is exactly "left the bounds"."""
    obs, _ = env.reset(seed=0)
    assert np.isfinite(obs).all(), obs
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        assert terminated == info["diverged"] == out_of_bounds(info, env.divergence)
        if terminated:
            event("constructor: episode diverged")
            return
        assert np.isfinite(obs).all(), obs
        assert np.isfinite(reward)
        assert np.all(np.abs(info["tau"]) <= env.torque_limit)
        if truncated:
            return


def bad(value: Any, *names: str) -> Tagged:
    """An explicit invalid input (for the ``@example`` regressions of the bugs this file found)."""
    return Tagged(value, INVALID, names)


ZERO_ACTIONS = [np.zeros(N, np.float32)]


@fuzz(600)
# Regressions: each of these crashed, warned, named nothing or let NaN/inf through before the fix.
@example(drawn={"reward_weights": bad(1, "reward_weights")}, actions=ZERO_ACTIONS)  # AttributeError
@example(drawn={"divergence": bad(1, "divergence")}, actions=ZERO_ACTIONS)  # AttributeError
@example(drawn={"duration": bad(1e6, "duration")}, actions=ZERO_ACTIONS)  # MemoryError (1e9 steps)
@example(drawn={"dt": bad(1e-300, "dt")}, actions=ZERO_ACTIONS)  # "Maximum allowed size exceeded"
@example(drawn={"noise_std": bad(1e300, "noise_std")}, actions=ZERO_ACTIONS)  # inf observation
@example(drawn={"noise_std": bad("0.1", "noise_std")}, actions=ZERO_ACTIONS)  # a string taken as a number
@example(drawn={"torque_limit": bad("123", "torque_limit")}, actions=ZERO_ACTIONS)  # "123" -> (1, 2, 3) N m
@example(drawn={"integrator": bad(np.array(["euler", "rk4"]), "integrator")}, actions=ZERO_ACTIONS)
@example(drawn={"randomization": bad(Build(Randomization, {"phase": (-1e308, 1e308)}), "phase")},
         actions=ZERO_ACTIONS)  # OverflowError at reset
@example(drawn={"unknown_dynamics": bad(Build(UnknownDynamics, {"mass_scale": 1e308}), "mass_scale")},
         actions=ZERO_ACTIONS)  # "mass must be finite": the scale was not named
@example(drawn={"chain": bad(Build(ChainParams, {"links": (body(1e300, 1e300, 1e300), body(1.0))}), "mass")},
         actions=ZERO_ACTIONS)  # RuntimeWarning: overflow in the chain constants
@example(drawn={"scenario": bad(Build(scenario, {"reference": reference((0.0,) * N, (1e39, 0.0, 0.0))}),
                                "amplitude")}, actions=ZERO_ACTIONS)  # inf reference in the observation
@example(drawn={"scenario": bad(Build(scenario, {"reference": reference((0.0,) * N, (1.0,) * N,
                                                                        (1e20, 0.0, 0.0))}), "frequency")},
         actions=ZERO_ACTIONS)  # inf reference acceleration in the observation
@example(drawn={"divergence": bad(Build(DivergenceBounds, {"max_angle": 1e300}), "max_angle")},
         actions=ZERO_ACTIONS)  # would let a q of 1e39 rad through, inf in float32, without terminating
@given(drawn=st.dictionaries(st.sampled_from(sorted(KEYWORDS)), st.none(), max_size=5).flatmap(
    lambda keys: st.fixed_dictionaries({k: KEYWORDS[k] for k in keys})),
    actions=st.lists(hnp.arrays(np.float32, N, elements=floats(-1.5, 1.5).map(np.float32)), min_size=1,
                     max_size=4))
def test_constructor_keywords(drawn: dict[str, Tagged], actions: list[np.ndarray]) -> None:
    RUNS["FFSMTrackEnv keywords"] += 1
    suspects = [t for t in drawn.values() if t.kind != VALID]
    kinds = [t.kind for t in drawn.values()]
    if "dt" in drawn and "duration" in drawn:  # each valid alone, maybe not a whole number of steps together
        kinds.append(WILD)
        suspects += [drawn["dt"], drawn["duration"]]
    kind = combine(kinds)
    with no_warnings():
        try:
            env = FFSMTrackEnv(**{k: realize(t.value) for k, t in drawn.items()})
        except ValueError as exc:
            event(f"{kind} keywords: ValueError")
            assert kind != VALID, f"valid keywords rejected: {exc}"
            assert_names(exc, suspects)
            return
        event(f"{kind} keywords: accepted")
        assert kind != INVALID, f"invalid keywords accepted: {drawn}"
        env.render_mode = None  # rendering is not under test here (no figure windows)
        run_episode(env, actions)


# ---------------------------------------------------------------------------------------------
# 2. Random actions, single and batched.


@st.composite
def poisoned(draw: st.DrawFn, shape: tuple[int, ...], finite: st.SearchStrategy[float]) -> np.ndarray:
    """A float array of ``shape`` with at least one NaN or infinity."""
    a = draw(hnp.arrays(np.float64, shape, elements=finite))
    a.flat[draw(st.integers(0, a.size - 1))] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
    return a


def action_values(shape: tuple[int, ...]) -> st.SearchStrategy[Tagged]:
    """Arrays of ``shape`` (valid when finite, however large), and everything an action must not be."""
    finite = st.one_of(floats(-1.5, 1.5),
                       st.sampled_from([1e300, -1e300, 1.7976931348623157e308, 1e30, 5e-324]))
    shapes = [s for s in [(), (N,), (N - 1,), (N + 1,), (1, N), (2, N), (N, 1), (3, N), (2, 2)] if s != shape]
    return weighted(
        (2, tag(hnp.arrays(np.float64, shape, elements=finite), VALID)),
        (1, tag(hnp.arrays(st.sampled_from([np.float32, np.float16]), shape, elements=floats(-2, 2)), VALID)),
        (1, tag(hnp.arrays(np.int64, shape, elements=st.integers(-(2**62), 2**62)), VALID)),
        (1, tag(hnp.arrays(np.float64, shape, elements=finite).map(lambda a: a.tolist()), VALID)),
        (1, tag(poisoned(shape, finite), INVALID)),
        (1, tag(st.sampled_from(shapes).flatmap(lambda s: hnp.arrays(np.float64, s, elements=finite)),
                INVALID)),
        (1, tag(hnp.arrays(st.sampled_from([np.bool_, np.complex128, np.dtype("U2"), np.object_]), shape),
                INVALID)),
        (1, tag(st.one_of(NOT_NUMBERS, st.floats(), st.just([[0.0] * N, [0.0]]), st.just([10**400] * N)),
                INVALID)),
    )


@fuzz(400)
# Regressions: ValueError without "action", TypeError, ComplexWarning, OverflowError, or accepted.
@example(steps=[bad("abc"), bad(object()), bad(np.array([1 + 1j, 0, 0])), bad([1j, 0, 0]), bad({"a": 1}),
                bad([10**400, 0, 0]), bad(["1", "2", "3"]), bad(np.array([True, False, True])),
                bad(np.array(["2020-01-01"] * N, dtype="datetime64[D]")), bad([[0.0] * N, [0.0]])])
@example(steps=[Tagged(np.full(N, 1e300), VALID), Tagged([-1.7976931348623157e308, 0.0, 5e-324], VALID)])
@given(steps=st.lists(action_values((N,)), min_size=1, max_size=5))
def test_env_step_actions(steps: list[Tagged]) -> None:
    RUNS["FFSMTrackEnv.step actions"] += len(steps)
    env = FFSMTrackEnv()
    env.reset(seed=0)
    with no_warnings():
        for drawn in steps:
            t = env.time
            if drawn.kind == INVALID:
                with pytest.raises(ValueError, match="action"):
                    env.step(drawn.value)
                assert env.time == t  # a rejected action does not step
                continue
            obs, reward, terminated, _, info = env.step(drawn.value)
            assert np.isfinite(obs).all() and np.isfinite(reward) and not terminated
            assert np.isfinite(info["q"]).all() and np.isfinite(info["qdot"]).all()
            assert np.all(np.abs(info["tau"]) <= 500.0)  # saturation: huge commands clip to +/-500 N m
            np.testing.assert_array_equal(info["saturated"], np.abs(np.asarray(drawn.value, float)) > 1.0)


@fuzz(250)
@given(num_envs=st.sampled_from([1, 2, 3]), data=st.data())
def test_vector_step_actions(num_envs: int, data: st.DataObject) -> None:
    env = FFSMTrackVectorEnv(num_envs)
    env.reset(seed=0)
    steps = data.draw(st.lists(action_values((num_envs, N)), min_size=1, max_size=4))
    RUNS["FFSMTrackVectorEnv.step actions"] += len(steps)
    with no_warnings():
        for drawn in steps:
            if drawn.kind == INVALID:
                with pytest.raises(ValueError, match="actions"):
                    env.step(drawn.value)
                continue
            obs, rewards, terminated, _, infos = env.step(drawn.value)
            assert obs.shape == (num_envs, OBS_DIM) and np.isfinite(obs).all() and np.isfinite(rewards).all()
            assert not terminated.any() and np.all(np.abs(infos["tau"]) <= 500.0)


# ---------------------------------------------------------------------------------------------
# 3. Reset options and seeds; fast initial states; a diverging closed loop.


def state_vector(bound: float) -> st.SearchStrategy[Tagged]:
    inside = floats(-bound, bound)
    return weighted(
        (3, tag(vec(inside), VALID)), (1, tag(inside, VALID)),
        (1, tag(hnp.arrays(np.float32, N, elements=floats(-bound, bound).map(np.float32)), VALID)),
        (1, tag(vec(st.one_of(inside, NON_FINITE, floats(bound * 1.0001, 1e300))).filter(
            lambda v: not all(isinstance(x, float) and abs(x) <= bound for x in v)), INVALID)),
        (1, tag(st.lists(inside, max_size=5).filter(lambda v: len(v) != N), INVALID)),
        (1, tag(st.one_of(NOT_NUMBERS, st.sampled_from(["123", b"abc", {0: 1.0, 1: 2.0, 2: 3.0}, [True] * N]),
                          st.just(np.zeros((N, 1))), st.just(np.array(0.5))), INVALID)),
        (1, tag(st.one_of(vec(ANY_FLOAT), ANY_FLOAT), WILD)),
    )


RESET_OPTIONS = weighted(
    (1, tag(st.none(), VALID)),
    (6, st.fixed_dictionaries({}, optional={"q": state_vector(BOUNDS.max_angle),
                                            "qdot": state_vector(BOUNDS.max_rate)}).map(
        lambda d: Tagged({k: t.value for k, t in d.items()}, combine([t.kind for t in d.values()])))),
    (1, st.builds(lambda d, extra: Tagged({**d, **extra}, INVALID),  # unknown keys
                  st.fixed_dictionaries({}, optional={"q": st.just([0.0] * N)}),
                  st.dictionaries(st.one_of(other_text("q", "qdot"), st.integers()), st.integers(),
                                  min_size=1, max_size=2))),
    (1, tag(st.one_of(st.text(max_size=3), st.integers(), st.just([("q", [0.0] * N)])), INVALID)),  # no dict
)
SEEDS = weighted((2, tag(st.none(), VALID)), (3, tag(st.integers(0, 2**70), VALID)),
                 (1, tag(st.one_of(st.integers(max_value=-1), st.booleans(), st.floats(), st.text(max_size=2),
                                   st.just(np.int64(-1))), INVALID)))


NO_SEED = Tagged(None, VALID)
NO_OPTIONS = Tagged(None, VALID)


@fuzz(500)
# Regressions: inf observations without termination, gymnasium.error.Error, TypeError, bytes and strings
# read as numbers, a state already beyond the bounds, unsortable unknown keys; each single and batched.
@example(options=bad({"q": [1e39, 0.0, 0.0]}), seed=NO_SEED, vector=False)
@example(options=bad({"qdot": [60.0, 0.0, 0.0]}), seed=NO_SEED, vector=True)
@example(options=bad({"q": b"abc"}), seed=NO_SEED, vector=False)
@example(options=bad({"q": "123"}), seed=NO_SEED, vector=True)
@example(options=bad({"q": {0: 1.0, 1: 2.0, 2: 3.0}}), seed=NO_SEED, vector=False)
@example(options=bad({"q": True}), seed=NO_SEED, vector=False)
@example(options=bad({1: 2, "x": 3}), seed=NO_SEED, vector=False)
@example(options=bad("q"), seed=NO_SEED, vector=False)
@example(options=bad(1), seed=NO_SEED, vector=True)
@example(options=NO_OPTIONS, seed=bad(-1), vector=False)
@example(options=NO_OPTIONS, seed=bad("a"), vector=False)
@example(options=NO_OPTIONS, seed=bad(1.5), vector=True)
@example(options=NO_OPTIONS, seed=bad([1, "a"]), vector=True)
@given(options=RESET_OPTIONS, seed=SEEDS, vector=st.booleans())
def test_reset_options_and_seed(options: Tagged, seed: Tagged, vector: bool) -> None:
    RUNS["reset options and seeds"] += 1
    env: Any = FFSMTrackVectorEnv(2) if vector else FFSMTrackEnv()
    kind = combine([options.kind, seed.kind])
    with no_warnings():
        try:
            obs, _ = env.reset(seed=seed.value, options=options.value)
        except ValueError as exc:
            event(f"{kind} reset: ValueError")
            assert kind != VALID, f"valid reset rejected: {exc}"
            assert "option" in str(exc) or "seed" in str(exc), str(exc)
            return
        event(f"{kind} reset: accepted")
        assert kind != INVALID, f"invalid reset accepted: {options}, seed={seed}"
        assert np.isfinite(obs).all()
        zero = np.zeros((2, N) if vector else N)
        for _ in range(3):
            obs, _, terminated, _, info = env.step(zero)
            assert np.array_equal(terminated, info["diverged"])
            assert np.isfinite(obs[~np.asarray(terminated)]).all()
            if np.any(terminated):
                break


@fuzz(100)
@given(qdot=vec(floats(-BOUNDS.max_rate, BOUNDS.max_rate)), j=st.integers(0, N - 1), rate=floats(45.0, 50.0),
       sign=st.sampled_from([-1.0, 1.0]), integrator=st.sampled_from(["euler", "rk4"]),
       actions=st.lists(vec(st.sampled_from([-1.0, 0.0, 1.0, 1e300])), min_size=1, max_size=4))
def test_fast_initial_states_end_cleanly(qdot: tuple[float, ...], j: int, rate: float, sign: float,
                                         integrator: str, actions: list[tuple[float, ...]]) -> None:
    """From rates up to the bound (one of them near it), ``terminated`` is exactly "left the bounds".

    It comes with ``info["diverged"]`` and a still-finite observation; before it everything is finite.
    (Saturated pushes need not diverge: the free-floating coupling passes momentum to the other bodies.)
    """
    RUNS["fast initial states"] += 1
    env = FFSMTrackEnv(integrator=integrator, disturbance=None)
    start = np.array(qdot)
    start[j] = sign * rate
    with no_warnings():
        obs, _ = env.reset(seed=0, options={"qdot": start})
        assert np.isfinite(obs).all()
        for k in range(200):
            obs, reward, terminated, truncated, info = env.step(np.array(actions[k % len(actions)]))
            assert terminated == info["diverged"] == out_of_bounds(info)
            assert np.isfinite(obs).all()  # one step past the bound is still a number
            if terminated:
                event("terminated")
                assert not truncated
                return
            assert np.isfinite(reward)


@fuzz(40)
@given(name=st.sampled_from(sorted(CONTROLLERS)), amplitude=st.floats(1e4, 1e12),
       torque_limit=st.floats(10.0, 500.0), integrator=st.sampled_from(["euler", "rk4"]))
def test_diverging_closed_loop_terminates(name: str, amplitude: float, torque_limit: float,
                                          integrator: str) -> None:
    """A constant disturbance far above saturation defeats every controller: terminated, diverged."""
    RUNS["diverging closed loop"] += 1
    env = FFSMTrackEnv(disturbance=Disturbance(amplitude, 0.0, math.pi / 2, 0.0), torque_limit=torque_limit,
                       integrator=integrator, duration=2.0)
    ctrl = make_controller(name, env)
    with no_warnings():
        obs, _ = env.reset(seed=0)
        for _ in range(env.max_steps):
            action, _ = ctrl.predict(obs)
            assert np.isfinite(action).all()  # finite, in-bound observations give finite commands
            obs, _, terminated, truncated, info = env.step(action)
            if terminated:
                assert info["diverged"] and out_of_bounds(info)
                return
            assert np.isfinite(obs).all() and not truncated
    pytest.fail("the closed loop survived a disturbance far above saturation")


# ---------------------------------------------------------------------------------------------
# 4. Controllers: make_controller and predict.

GAIN_TYPES = {name: spec.cls.gains_type for name, spec in CONTROLLERS.items()}
ALL_GAINS = sorted({g for cls in GAIN_TYPES.values() for g in cls.names()})
RULE_VALUES = {  # rule -> (admissible, inadmissible)
    "positive": (floats(1e-6, 50.0), st.one_of(floats(-1e3, 0.0), st.sampled_from([MAX_GAIN * 1.01, 1e300]))),
    "open_unit": (floats(0.01, 0.99),
                  st.one_of(st.sampled_from([0.0, 1.0]), floats(1.0, 10.0), floats(-1, 0))),
    "unit_right_open": (floats(0.0, 0.99), st.one_of(st.just(1.0), floats(-1.0, -1e-9), floats(1.0, 10.0))),
}


@st.composite
def controller_call(draw: st.DrawFn) -> tuple[Tagged, Tagged, dict[str, Tagged]]:
    """``(name, preset, overrides)`` for :func:`baselines.make_controller`."""
    name = draw(weighted((5, tag(st.sampled_from(sorted(CONTROLLERS)), VALID)), (1, tag(st.one_of(
        other_text(*CONTROLLERS), st.none(), st.integers(), st.just(["lsmc"])), INVALID, "controller"))))
    preset = draw(weighted((5, tag(st.sampled_from([*PRESETS, None]), VALID)), (1, tag(st.one_of(
        other_text(*PRESETS), st.just([PRESETS[0]])), INVALID, "preset"))))
    gains = GAIN_TYPES.get(name.value) if name.kind == VALID else None
    own = ALL_GAINS if gains is None else [*gains.names(), *(["memory"] if name.value == "fosmc" else [])]
    keys = draw(st.lists(weighted((6, st.sampled_from(own)), (1, st.sampled_from([*ALL_GAINS, "memory"])),
                                  (1, st.text(max_size=3))), unique=True, max_size=3))
    overrides = {}
    for key in keys:
        if gains is not None and key in gains.names():
            good, bad = RULE_VALUES[gains.RULES[key]]
            overrides[key] = draw(weighted((4, tag(good, VALID, key)), (1, tag(ANY_FLOAT, WILD, key)),
                                           (1, tag(st.one_of(bad, NON_FINITE, NOT_NUMBERS), INVALID, key))))
        elif key == "memory" and name.value == "fosmc":
            overrides[key] = draw(st.one_of(tag(st.integers(1, 5000), VALID, key), tag(st.one_of(
                st.integers(max_value=0), st.just(MAX_EPISODE_STEPS + 1), st.floats(), st.booleans(),
                st.text(max_size=2)), INVALID, key)))
        else:  # not a gain of this controller (or no valid controller to have gains)
            overrides[key] = Tagged(draw(ANY_FLOAT), WILD if gains is None else INVALID,
                                    (key, "unknown gain"))
    return name, preset, overrides


@pytest.fixture(scope="module")
def short_env() -> FFSMTrackEnv:
    return FFSMTrackEnv(duration=1.0)  # FOSMC's default memory is the episode: 1000 samples


BOUNDED_OBS = hnp.arrays(np.float32, OBS_DIM, elements=floats(-1e3, 1e3).map(np.float32))


OK_LSMC = (Tagged("lsmc", VALID), Tagged("paper-high", VALID))
ZERO_OBS = [np.zeros(OBS_DIM, np.float32)]


@fuzz(500)
# Regressions: TypeError (unhashable preset, an override called "env"), OverflowError, a string gain, inf
# actions from a 1e300 gain, MemoryError from a huge FOSMC window.
@example(call=(Tagged("lsmc", VALID), bad(["paper-high"], "preset"), {}), observations=ZERO_OBS)
@example(call=(*OK_LSMC, {"k1": bad(10**400, "k1")}), observations=ZERO_OBS)
@example(call=(*OK_LSMC, {"k1": bad("1.5", "k1")}), observations=ZERO_OBS)
@example(call=(*OK_LSMC, {"k1": bad(1e300, "k1")}), observations=ZERO_OBS)
@example(call=(Tagged("lnsmc", VALID), Tagged("paper-low", VALID), {"beta": bad(1e300, "beta")}),
         observations=ZERO_OBS)
@example(call=(Tagged("fosmc", VALID), Tagged("paper-high", VALID), {"memory": bad(10**12, "memory")}),
         observations=ZERO_OBS)
@example(call=(Tagged("fosmc", VALID), Tagged("paper-high", VALID), {"env": bad(0.0, "env")}),
         observations=ZERO_OBS)  # TypeError: got multiple values for argument 'env'
@example(call=(*OK_LSMC, {"name": bad("k1", "name")}), observations=ZERO_OBS)
@given(call=controller_call(), observations=st.lists(BOUNDED_OBS, min_size=1, max_size=3))
def test_make_controller(short_env: FFSMTrackEnv, call: tuple[Tagged, Tagged, dict[str, Tagged]],
                         observations: list[np.ndarray]) -> None:
    RUNS["make_controller"] += 1
    name, preset, overrides = call
    parts = [name, preset, *overrides.values()]
    kind = combine([t.kind for t in parts])
    with no_warnings():
        try:
            ctrl = make_controller(name.value, short_env, preset.value,
                                   **{k: t.value for k, t in overrides.items()})
        except ValueError as exc:
            event(f"{kind} controller: ValueError")
            assert kind != VALID, f"valid controller rejected: {exc}"
            assert_names(exc, [t for t in parts if t.kind != VALID])
            return
        event(f"{kind} controller: accepted")
        assert kind != INVALID, f"invalid controller accepted: {call}"
        for obs in observations:  # |values| <= 1e3, far beyond the divergence bounds
            action, state = ctrl.predict(obs)
            assert state is None and action.shape == (N,) and action.dtype == np.float32
            assert np.isfinite(action).all(), (obs, action)


def observations() -> st.SearchStrategy[Tagged]:
    top = float(np.finfo(np.float32).max)
    return weighted(
        (2, tag(BOUNDED_OBS, VALID)),
        (1, tag(hnp.arrays(np.float64, st.tuples(st.integers(1, 4), st.just(OBS_DIM)),
                           elements=floats(-1e3, 1e3)), VALID)),
        # finite but possibly overflowing the law, and a diverged plant's inf: the action may be non-finite
        (1, tag(hnp.arrays(np.float32, OBS_DIM, elements=st.floats(-top, top, width=32)), WILD)),
        (1, tag(hnp.arrays(np.float32, OBS_DIM, elements=st.floats(width=32)), WILD)),
        (1, tag(st.sampled_from([(OBS_DIM - 1,), (OBS_DIM + 1,), (), (1, 1, OBS_DIM), (2, OBS_DIM - 1)])
                .flatmap(lambda s: hnp.arrays(np.float32, s, elements=floats(-1, 1))), INVALID)),
        (1, tag(hnp.arrays(st.sampled_from([np.complex64, np.bool_, np.dtype("U1"), np.object_]), OBS_DIM),
                INVALID)),
        (1, tag(st.one_of(NOT_NUMBERS, st.just([[0.0] * OBS_DIM, [0.0]])), INVALID)),
    )


EPISODE_STARTS = weighted(
    (2, tag(st.none(), VALID)), (2, tag(st.booleans(), VALID)),
    (2, tag(st.lists(st.booleans(), min_size=1, max_size=4).map(np.array), VALID)),  # valid if one per row
    (1, tag(st.one_of(st.text(max_size=2), st.lists(st.integers(0, 1), min_size=1, max_size=3), st.none().map(
        lambda _: [None])), INVALID)),
)


INF_OBS = np.zeros(OBS_DIM, np.float32)
INF_OBS[[0, 3]] = np.inf  # a diverged plant


@fuzz(400)
# Regressions: ComplexWarning, RuntimeWarning in FOSMC on a diverged plant's inf, a string flag read as True.
@example(name="tdlnsmc", obs=bad(np.zeros(OBS_DIM, np.complex64)), start=NO_SEED)
@example(name="fosmc", obs=Tagged(INF_OBS, WILD), start=NO_SEED)
@example(name="fosmc", obs=Tagged(-INF_OBS, WILD), start=NO_SEED)
@example(name="lsmc", obs=Tagged(np.zeros(OBS_DIM, np.float32), VALID), start=bad("no"))
@given(name=st.sampled_from(sorted(CONTROLLERS)), obs=observations(), start=EPISODE_STARTS)
def test_predict_observations(short_env: FFSMTrackEnv, name: str, obs: Tagged, start: Tagged) -> None:
    RUNS["predict observations"] += 1
    ctrl = make_controller(name, short_env)
    rows = int(np.prod(np.shape(obs.value)[:-1])) if obs.kind != INVALID else -1
    start_ok = start.kind == VALID and (start.value is None or np.size(start.value) == rows)
    with no_warnings():
        try:
            action, _ = ctrl.predict(obs.value, episode_start=start.value)
        except ValueError as exc:
            message = str(exc)
            assert obs.kind == INVALID or not start_ok, f"valid call rejected: {message}"
            assert "observation" in message or "episode_start" in message, message
            return
        assert obs.kind != INVALID and start_ok, f"invalid call accepted: {obs.value!r}, {start.value!r}"
        again, _ = ctrl.predict(obs.value)  # the memory (previous S, GL history) now holds the sample
        for a in (action, again):
            assert a.shape == (*np.shape(obs.value)[:-1], N) and a.dtype == np.float32
            if obs.kind == VALID:
                assert np.isfinite(a).all()


# ---------------------------------------------------------------------------------------------
# 5. Command lines.


def load_script(name: str) -> tuple[Any, str]:
    """Import a script of the repository root by path; ``(None, reason)`` if that is impossible."""
    path = ROOT / f"{name}.py"
    if not path.is_file():
        return None, f"{name}.py does not exist"
    spec = importlib.util.spec_from_file_location(f"_fuzzed_{name}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except ImportError as exc:  # e.g. without the ``rl`` extra
        return None, f"{name}.py cannot be imported: {exc}"
    return module, ""


TRAIN, TRAIN_MISSING = load_script("train")
EVALUATE, EVALUATE_MISSING = load_script("evaluate")
if EVALUATE is not None and not hasattr(EVALUATE, "build_parser"):
    EVALUATE, EVALUATE_MISSING = None, "evaluate.py exposes no build_parser()"

TOKENS = st.one_of(
    st.integers(-(2**40), 2**40).map(str), st.floats().map(str), st.text(max_size=4),
    st.sampled_from(["", "0", "-1", "1e3", "nan", "inf", "runs", "a/b", "..", ".", "\x00", "4294967296",
                     "9" * 5000]),
)


def argv_strategy(options: list[str], flags: list[str]) -> st.SearchStrategy[list[str]]:
    option = st.sampled_from([*options, "--bogus", "-x", "--see"])
    part = st.one_of(st.tuples(option, TOKENS).map(list), option.map(lambda o: [o]),
                     st.tuples(option, TOKENS).map(lambda p: [f"{p[0]}={p[1]}"]),
                     st.sampled_from(flags).map(lambda f: [f]), TOKENS.map(lambda t: [t]))
    return st.lists(part, max_size=4).map(lambda parts: [token for p in parts for token in p])


def parse_or_usage_error(parse: Callable[[list[str]], Any], argv: list[str], known: list[str],
                         capsys: pytest.CaptureFixture[str]) -> Any:
    """Return the parse result, or check the usage error: exit code 2, naming an option or a token."""
    capsys.readouterr()
    try:
        with no_warnings():
            return parse(argv)
    except SystemExit as exc:
        event("usage error")
        err = capsys.readouterr().err
        assert exc.code == 2, (argv, exc.code, err)
        assert "error:" in err, err
        message = err[err.index("error:"):]  # a token may hold line breaks
        assert any(o in message for o in known) or any(t and t in message for t in argv) \
            or "unrecognized arguments" in message, message
        return None


TRAIN_OPTIONS = ["--timesteps", "--seed", "--n-envs", "--out", "--resume", "--hyperparams", "--eval-freq",
                 "--checkpoint-freq", "--run-name"]


@pytest.mark.skipif(TRAIN is None, reason=TRAIN_MISSING)
@fuzz(500, capsys=True)
# Regressions: accepted, then failing in numpy's seeding or writing outside --out.
@example(argv=["--seed", "4294967296"])
@example(argv=["--run-name", "../elsewhere"])
@example(argv=["--run-name", ".."])
@example(argv=["--run-name", ""])
@example(argv=["--out", "runs\x00"])
@given(argv=argv_strategy(TRAIN_OPTIONS, ["--no-progress"]))
def test_train_command_line(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    RUNS["train.py argv"] += 1
    result = parse_or_usage_error(TRAIN.parse_args, argv, TRAIN_OPTIONS, capsys)
    if result is None:
        return
    assert type(result).__name__ == "TrainSettings"
    assert result.timesteps is None or result.timesteps >= 1
    assert result.n_envs is None or result.n_envs >= 1
    assert result.eval_freq >= 1 and result.checkpoint_freq >= 1
    assert 0 <= result.seed <= 2**32 - 1
    name = result.run_name
    assert name is None or (name not in ("", ".", "..") and "/" not in name and "\x00" not in name)


EVALUATE_OPTIONS = ["--policy", "--scenario", "--gains", "--episodes", "--seed", "--convention", "--duration",
                    "--out", "--model", "--batch-size", "--study"]


@pytest.mark.skipif(EVALUATE is None, reason=EVALUATE_MISSING)
@fuzz(300, capsys=True)
@given(argv=argv_strategy(EVALUATE_OPTIONS, ["--no-plots"]))
def test_evaluate_command_line(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    RUNS["evaluate.py argv"] += 1
    result = parse_or_usage_error(EVALUATE.build_parser().parse_args, argv, EVALUATE_OPTIONS, capsys)
    assert result is None or isinstance(result, argparse.Namespace)


@pytest.mark.skipif(EVALUATE is None, reason=EVALUATE_MISSING)
@pytest.mark.parametrize("argv", [["--duration", "nan"], ["--duration", "-1"], ["--duration", "inf"],
                                  ["--seed", "-1"]])
def test_evaluate_rejects_bad_numbers(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        EVALUATE.build_parser().parse_args(argv)
    assert exc.value.code == 2 and argv[0] in capsys.readouterr().err
