"""ctkrs.Sampled: a logged input with its own timestamps (issue 14, item 2)."""

import numpy as np
import pytest

import ctkrs


def _first_order(t, u):
    """Output of 1 / (s + 1) driven by the input's level changes, from rest."""
    return sum(d * np.where(t > s, 1 - np.exp(-(t - s)), 0.0) for s, d in u.steps())


def test_components_are_the_level_changes():
    u = ctkrs.Sampled([0.0, 1.0, 2.0, 3.0, 4.0], [2.0, 3.0, 3.0, 1.0, 1.5])
    assert u.components() == ("step", [1.0, 3.0, 4.0], [1.0, -2.0, 0.5])
    assert u.start == 1.0
    np.testing.assert_array_equal(u(np.array([-1.0, 0.5, 1.0, 2.9, 3.0, 10.0])), [2.0, 2.0, 3.0, 3.0, 1.0, 1.5])


def test_same_model_as_the_piecewise_constant_it_holds():
    rng = np.random.default_rng(4)
    t = np.sort(rng.uniform(0, 10, 300))
    t_u = np.linspace(-0.5, 10, 22)
    u = rng.choice([0.0, 1.0, 2.0], t_u.size)
    u[1] = u[0] + 1.0
    pwc = ctkrs.PiecewiseConstant(t_u[1:], u[1:], initial=u[0])
    y = _first_order(t, pwc) + 0.01 * rng.standard_normal(t.size)
    a = ctkrs.identify(t, y, ctkrs.Sampled(t_u, u), orders=(1,), baseline=None, noise="white")
    b = ctkrs.identify(t, y, pwc, orders=(1,), baseline=None, noise="white")
    assert a.neg_log_likelihood == b.neg_log_likelihood
    np.testing.assert_array_equal(a.c, b.c)


def test_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    t = np.sort(rng.uniform(0, 5, 120))
    u = ctkrs.Sampled(np.linspace(0, 5, 11), (np.arange(11) % 3).astype(float))
    m = ctkrs.identify(t, _first_order(t, u) + 0.01 * rng.standard_normal(t.size), u, orders=(1,))
    m.save(tmp_path / "m.json")
    back = ctkrs.load(tmp_path / "m.json")
    assert back.input == u and back.to_dict() == m.to_dict()


@pytest.mark.parametrize(
    "t_u, u, match",
    [
        ([0.0, 1.0, 1.0], [0.0, 1.0, 2.0], "repeated"),
        ([0.0, 2.0, 1.0], [0.0, 1.0, 2.0], "decreasing"),
        ([0.0, np.nan, 2.0], [0.0, 1.0, 2.0], r"t_u\[1\] = nan"),
        ([0.0, 1.0, 2.0], [0.0, np.inf, 2.0], r"u\[1\] = inf"),
        ([0.0, 1.0], [0.0, 1.0, 2.0], "2 input timestamps but 3 input values"),
        ([0.0, 1.0, 2.0], [1.0, 1.0, 1.0], "never changes level"),
    ],
)
def test_bad_logs_are_input_errors(t_u, u, match):
    with pytest.raises(ctkrs.InputError, match=match):
        ctkrs.Sampled(t_u, u)


def test_log_must_cover_the_output():
    t = np.linspace(0.1, 10, 200)
    late = ctkrs.Sampled(np.linspace(1.0, 10, 10), np.arange(10) % 2)
    with pytest.raises(ctkrs.InputError, match="must be known over the whole output record"):
        ctkrs.identify(t, np.sin(t), late)
    short = ctkrs.Sampled(np.linspace(0.0, 5.0, 6), np.arange(6) % 2)
    with pytest.raises(ctkrs.InputError, match="covers"):
        ctkrs.identify(t, np.sin(t), short)


def test_hold_other_than_zoh_is_refused():
    with pytest.raises(ctkrs.InputError, match="zero-order hold"):
        ctkrs.Sampled([0.0, 1.0], [0.0, 1.0], hold="foh")  # type: ignore[arg-type]


def test_initial_level_is_a_step_at_the_first_timestamp():
    """A log that starts after the input moved: initial= is the level before t_u[0] (issue 23, item 3)."""
    u = ctkrs.Sampled([0.0, 1.0, 2.0], [100.0, 100.0, 50.0], initial=0.0)
    assert u.components() == ("step", [0.0, 2.0], [100.0, -50.0])
    assert u.start == 0.0
    np.testing.assert_array_equal(u(np.array([-1.0, 0.0, 1.5, 2.0])), [0.0, 100.0, 100.0, 50.0])
    # None keeps the old meaning (rest at u[0]); an initial equal to u[0] is the same input
    assert ctkrs.Sampled([0.0, 1.0, 2.0], [100.0, 100.0, 50.0]).components() == ("step", [2.0], [-50.0])
    assert ctkrs.Sampled([0.0, 1.0, 2.0], [100.0, 100.0, 50.0], initial=100.0) == ctkrs.Sampled([0.0, 1.0, 2.0], [100.0, 100.0, 50.0], initial=100.0)
    with pytest.raises(ctkrs.InputError, match="never changes"):
        ctkrs.Sampled([0.0, 1.0], [3.0, 3.0], initial=3.0)
    with pytest.raises(ctkrs.InputError, match="initial"):
        ctkrs.Sampled([0.0, 1.0], [3.0, 4.0], initial=float("nan"))
    assert ctkrs.inputs.input_from_dict(u.to_dict()) == u


def test_initial_level_identifies_a_log_that_starts_after_the_step():
    """The TCLab case: the heater is at 100 from the first sample. With initial=0 the step is in
    the input, and the model equals the one from the PiecewiseConstant that says the same."""
    rng = np.random.default_rng(5)
    t = np.sort(rng.uniform(0.01, 10, 250))
    t_u = np.linspace(0.0, 10.0, 11)
    levels = np.where(t_u < 6.0, 1.0, 0.4)
    u = ctkrs.Sampled(t_u, levels, initial=0.0)
    pwc = ctkrs.PiecewiseConstant(t_u, levels, initial=0.0)
    y = _first_order(t, u) + 0.01 * rng.standard_normal(t.size)
    a = ctkrs.identify(t, y, u, orders=(1,), baseline=0.0, noise="white")
    b = ctkrs.identify(t, y, pwc, orders=(1,), baseline=0.0, noise="white")
    assert a.neg_log_likelihood == b.neg_log_likelihood
    assert a.dc_gain == pytest.approx(1.0, abs=0.05)
