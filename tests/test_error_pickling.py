"""The core's exceptions and warnings cross process boundaries.

A run under Ray or a process pool sends a worker's error back pickled, and
pytest-xdist sends warnings the same way: both look the class up by its
``__module__``, which must be the importable ``safedec_env._core``.
"""

import pickle

import pytest

import safedec_env as sd
from safedec_env import _core


def _core_classes(base):
    return [obj for obj in vars(_core).values() if isinstance(obj, type) and issubclass(obj, base)]


EXCEPTIONS = [cls for cls in _core_classes(Exception) if not issubclass(cls, Warning)]
WARNINGS = _core_classes(Warning)


def test_the_core_defines_the_classes_this_file_checks():
    assert sd.SafeDecError in EXCEPTIONS and sd.InvalidArgumentError in EXCEPTIONS
    assert sd.LinearCostWarning in WARNINGS


@pytest.mark.parametrize("cls", EXCEPTIONS + WARNINGS, ids=lambda c: c.__name__)
def test_each_class_pickles_by_its_importable_name(cls):
    assert cls.__module__ == "safedec_env._core"
    back = pickle.loads(pickle.dumps(cls("what went wrong")))
    assert type(back) is cls and str(back) == "what went wrong"


def test_an_error_raised_by_the_core_pickles_with_its_message():
    with pytest.raises(sd.SpecError) as caught:
        sd.Spec("G (x >", variables=["x"])
    back = pickle.loads(pickle.dumps(caught.value))
    assert type(back) is type(caught.value) and str(back) == str(caught.value)
