"""Each core error variant maps to one Python class; no panic crosses the boundary."""

import pytest

import ctkrs
from ctkrs import _core


@pytest.mark.parametrize(
    "variant,cls",
    [
        ("Input", ctkrs.InputError),
        ("TooLarge", ctkrs.TooLargeError),
        ("NotPositiveDefinite", ctkrs.NumericalError),
        ("Numerical", ctkrs.NumericalError),
        ("Convergence", ctkrs.ConvergenceError),
    ],
)
def test_variant_mapping(variant, cls):
    with pytest.raises(cls) as err:
        _core._raise_error(variant)
    assert isinstance(err.value, ctkrs.CtkrsError)
    assert type(err.value) is cls


def test_panic_is_an_internal_error_not_a_data_error():
    from ctkrs.errors import InternalError

    with pytest.raises(InternalError, match="deliberate test panic") as err:
        _core._raise_error("panic")
    assert not isinstance(err.value, ctkrs.CtkrsError)


def test_hierarchy():
    assert issubclass(ctkrs.InputError, ValueError)
    assert issubclass(ctkrs.TooLargeError, ctkrs.InputError)
    assert issubclass(ctkrs.ConvergenceError, ctkrs.NumericalError)
    for cls in (ctkrs.InputError, ctkrs.NumericalError, ctkrs.ModelFileError):
        assert issubclass(cls, ctkrs.CtkrsError)


def test_dense_refuses_large_n():
    import numpy as np

    n = _core.DENSE_MAX_SAMPLES + 1
    t = np.linspace(0.001, 1, n)
    with pytest.raises(ctkrs.TooLargeError, match='method "structured"'):
        ctkrs.identify(t, np.sin(t), ctkrs.Step(0, 1), method="dense")


def test_non_positive_definite_is_numerical_error():
    import numpy as np

    # Repeated times make O exactly singular; a negligible tau cannot rescue it.
    t = np.repeat(np.linspace(0.1, 1, 20), 2)
    for method in ("dense", "structured"):
        with pytest.raises(ctkrs.NumericalError):
            ctkrs.neg_log_likelihood(t, np.sin(t), ctkrs.Step(), order=1, lam=1.0, beta=1.0, tau=1e-300, method=method)
