"""CI's slice of the stress command (python -m safedec_env stress): the same
code paths at a size that takes seconds."""

import pytest

from safedec_env import stress

pytest.importorskip("rtamt")


def test_rtamt_differential_slice_on_long_traces():
    counts = stress.differential(pairs=12, max_len=400, seed=1000)
    # Draws with infinite samples are refused by design and counted apart.
    assert counts["pairs"] + counts["infinite_refused"] == 12 and counts["pairs"] >= 8
    assert counts["disagreements"] == counts["monitor_disagreements"] == counts["crashes"] == 0, counts["examples"]


def test_bad_input_catalogue_of_the_spec_api():
    # The decode entries belong to the decode bindings; this slice checks
    # the spec, region and monitor entries.
    bad = [(name, thunk) for name, thunk in stress.catalogue() if not name.startswith(("decode", "rcd"))]
    assert len(bad) > 60
    for name, thunk in bad:
        try:
            result = thunk()
        except (stress.sd.SafeDecError, MemoryError, TypeError):
            continue
        pytest.fail(f"{name}: returned {result!r} instead of an error")


def test_soak_slice_has_bounded_memory():
    counts = stress.soak(steps=3000)
    assert counts["nan_values"] == 0 and counts["stored_after_reset"] == 0
    assert counts["stored_values_growth"] < 1000


def test_fuzz_cases_of_the_spec_api_raise_only_documented_errors():
    import random

    for seed in range(30):
        try:
            stress.fuzz_case(random.Random(seed), decode=False)
        except (stress.sd.SafeDecError, MemoryError, TypeError):
            pass
