"""Runs the examples in the compiled core's docstrings (pytest's
--doctest-modules only collects Python source files)."""

import doctest

import pytest

import safedec_env._core as core


def _examples():
    finder = doctest.DocTestFinder(exclude_empty=True)
    for name in sorted(dir(core)):
        obj = getattr(core, name)
        if getattr(obj, "__module__", None) == "safedec_env._core" or callable(obj):
            for test in finder.find(obj, name=f"safedec_env._core.{name}", module=False):
                if test.examples:
                    yield test


EXAMPLES = list(_examples())


def test_core_has_docstring_examples():
    assert len(EXAMPLES) >= 3


@pytest.mark.parametrize("test", EXAMPLES, ids=lambda t: t.name)
def test_core_docstring_example(test):
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    runner.run(test)
    assert runner.summarize(verbose=False).failed == 0
