"""CI's slice of the stress command (safedec stress): the same code paths at
a size that takes seconds, every category of its report."""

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


def test_threads_on_one_monitor_see_the_sequential_values():
    counts = stress.threads(n_threads=4, steps=60)
    assert counts["mismatches"] == counts["went_back"] == counts["copy_mismatches"] == 0, counts
    assert counts["copies_pushed"] == 4 * len(stress.THREAD_SPECS)


def test_mid_trace_copies_and_pickles_continue_bit_for_bit_and_nan_snapshots_are_refused():
    counts = stress.copies(specs=6, steps=50, seed=3)
    assert counts["specs"] == 6 and counts["copies"] == 24 and counts["nan_positions"] > 0
    assert counts["mismatches"] == counts["nan_accepted"] == 0, counts["examples"]


def test_the_wrapper_refuses_bad_arguments_and_nan_observations():
    counts = stress.wrapper(episodes=2)
    assert counts["refused"] == counts["bad_arguments"] == len(stress.BAD_WRAPPER_ARGUMENTS), counts["examples"]
    assert counts["nan_refused"] == counts["nan_observations"] == 2
    assert counts["crashes"] == counts["nan_accepted"] == counts["out_of_step"] == 0, counts["examples"]


def test_non_incremental_specs_are_warned_about_once_with_an_incremental_rewrite():
    counts = stress.linear_specs(steps=100)
    assert counts["warnings"] == counts["specs"] == len(stress.LINEAR_SPECS), counts["examples"]
    assert counts["called_incremental"] == counts["bad_rewrites"] == counts["mismatches"] == 0, counts["examples"]


def test_large_polygons_and_many_variables_give_their_values():
    counts = stress.sizes(max_vertices=1 << 13, max_variables=16_000)
    assert counts["largest_polygon"] == 1 << 13 and counts["most_variables"] == 16_000
    assert counts["mismatches"] == 0


def test_the_report_lists_every_category_with_counts():
    lines = []
    status = stress.main(pairs=4, max_len=60, soak_steps=200, fuzz_seconds=0, out=lines.append, max_vertices=1 << 11,
                         max_variables=2000)
    titles = [line.split(":")[0] for line in lines if not line.startswith("  ")]
    for category in ("rtamt differential", "bad-input catalogue", "soak", "fuzz", "threads", "copies and pickles",
                     "wrapper", "non-incremental specs", "sizes"):
        assert any(t.startswith(category) for t in titles), (category, lines)
    assert lines[-1].startswith("stress: ok") and status == 0, lines
