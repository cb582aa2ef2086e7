"""Hold-experiment planner on the thesis example 2 candidates {G21, G22, G31, G32} (0-based pairs)."""
from __future__ import annotations

import pytest

from cpa_stream.errors import InvalidParameterError
from cpa_stream.mismatch.planner import HoldExperiment, apply_result, initial_state, plan_experiments, predict

# thesis names → 0-based (output, input)
G21, G22, G31, G32 = (1, 0), (1, 1), (2, 0), (2, 1)
CANDIDATES = {G21, G22, G31, G32}
TRUTH = frozenset({G21, G22, G31})  # example 2: G21, G22 and G31 mismatched


def test_initial_state_keeps_hypotheses_that_cover_every_flagged_row_and_column():
    st = initial_state(CANDIDATES, 3, 3)
    assert len(st.hypotheses) == 7
    assert frozenset({G21, G32}) in st.hypotheses and frozenset({G21, G31}) not in st.hypotheses  # column 2 uncovered
    assert st.ambiguous == frozenset(CANDIDATES) and not st.resolved


def test_observation_model_contains_results_3_and_4():
    # Result 4: only u1 free, only ud1 excited: row i flagged iff θ_i1 ≠ 0
    only_u1 = HoldExperiment(frozenset({1, 2}), frozenset({0}))
    assert predict(TRUTH, only_u1, 3) == frozenset({G21, G31})
    # Result 3: holding the mismatched inputs of row 3 (u1) clears row 3
    hold_u1 = HoldExperiment(frozenset({0}), frozenset({1, 2}))
    assert not any(i == 2 for i, _ in predict(TRUTH, hold_u1, 3))
    # full control reproduces rows × columns
    full = HoldExperiment(frozenset(), frozenset({0, 1, 2}))
    assert predict(TRUTH, full, 3) == frozenset(CANDIDATES)


def test_plan_is_minimal_deterministic_and_resolves_the_truth():
    st = initial_state(CANDIDATES, 3, 3)
    plan = plan_experiments(st)
    assert plan == plan_experiments(initial_state(CANDIDATES, 3, 3))
    assert [e.describe() for e in plan] == ["hold u1; excite ud2", "hold u2; excite ud1"]
    for exp in plan:
        st = apply_result(st, exp, predict(TRUTH, exp, 3))
    assert st.resolved and st.mismatched == TRUTH and st.clean == frozenset({G32})


def test_no_single_experiment_separates_all_seven_hypotheses():
    """Each experiment's outcome is (rows reached) × (columns reached): at most 4 outcomes, 7 hypotheses."""
    st = initial_state(CANDIDATES, 3, 3)
    with pytest.raises(InvalidParameterError, match="max_experiments: 1 hold experiments cannot separate 7"):
        plan_experiments(st, max_experiments=1)


def test_one_hold_experiment_narrows_and_the_next_plan_finishes():
    st = initial_state(CANDIDATES, 3, 3)
    hold_u1 = HoldExperiment(frozenset({0}), frozenset({1}))
    st = apply_result(st, hold_u1, {G22})  # row 3 went quiet: G32 clean, so G31 carries row 3
    assert G32 in st.clean and {G22, G31} <= st.mismatched and st.ambiguous == frozenset({G21})
    nxt = plan_experiments(st)
    assert len(nxt) == 1
    st = apply_result(st, nxt[0], predict(TRUTH, nxt[0], 3))
    assert st.resolved and st.mismatched == TRUTH


def test_resolved_state_needs_no_plan_and_observations_are_filtered_to_excited_inputs():
    st = initial_state({(0, 0)}, 2, 2)
    assert st.resolved and plan_experiments(st) == ()
    exp = HoldExperiment(frozenset({1}), frozenset({0}))
    assert apply_result(st, exp, {(0, 0), (0, 1)}).mismatched == frozenset({(0, 0)})


def test_errors_name_the_parameter():
    with pytest.raises(InvalidParameterError, match="candidates: expected at least one"):
        initial_state(set(), 3, 3)
    with pytest.raises(InvalidParameterError, match=r"candidates: pairs must be 0-based within \(3, 3\)"):
        initial_state({(3, 0)}, 3, 3)
    with pytest.raises(InvalidParameterError, match="candidates: expected flagged rows x flagged columns"):
        initial_state({(1, 0), (2, 1)}, 3, 3)
    with pytest.raises(InvalidParameterError, match="candidates: at most 16 pairs"):
        initial_state({(i, j) for i in range(5) for j in range(4)}, 5, 4)
    st = initial_state(CANDIDATES, 3, 3)
    with pytest.raises(InvalidParameterError, match=r"observed_flags: \[\] in 'hold u2, u3; excite ud1' fits none"):
        apply_result(st, HoldExperiment(frozenset({1, 2}), frozenset({0})), set())
