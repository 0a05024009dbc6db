"""The implement-it-yourself exercises: the kept-apart solutions pass, wrong answers fail.

Each wrong answer is a mistake a student makes (a sign, an index, a forgotten term); the
checker must reject it with a message that names the case and shows expected against got.
"""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from vompc_edu import exercises
from vompc_edu.exercises import CheckReport, ExerciseFailure

ROOT = Path(__file__).resolve().parents[1]
SOLUTIONS_FILE = ROOT / "notebooks" / "solutions" / "implement_it_yourself.py"


def _load_solutions():
    spec = importlib.util.spec_from_file_location("implement_it_yourself", SOLUTIONS_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


S = _load_solutions()

CHECKS = {
    "check_escape_vector": S.my_escape_vector,
    "check_condensed_matrices": S.my_condensed_matrices,
    "check_linearised_oca_row": S.my_linearised_oca_row,
    "check_formation_term": S.my_formation_term,
    "check_oca_row_along": S.my_oca_row_along,
}


@pytest.mark.parametrize("name", sorted(CHECKS))
@pytest.mark.parametrize("seed", [0, 1])
def test_solution_passes_its_checker(name, seed):
    report = getattr(exercises, name)(CHECKS[name], seed=seed)
    assert isinstance(report, CheckReport)
    assert report.implemented
    assert report.cases >= 5
    assert "agree with the library" in repr(report)


@pytest.mark.parametrize("name", sorted(CHECKS))
def test_open_exercise_reports_not_written_instead_of_failing(name):
    def stub(*args):
        raise NotImplementedError

    report = getattr(exercises, name)(stub)
    assert not report.implemented
    assert "not written yet" in repr(report)


def test_checker_names_a_non_function():
    with pytest.raises(TypeError, match="pass your function itself"):
        exercises.check_escape_vector(np.zeros(2))


def _escape_sign_flipped(*args):
    return -S.my_escape_vector(*args)


def _escape_never_overlapping(p_rel, v_rel, radius, tau, dt):
    # the overlap branch forgotten: the cut-off test runs with the VO horizon
    p = np.asarray(p_rel, float)
    if p @ p < radius**2:
        w = np.asarray(v_rel, float) - p / tau
        return (radius / tau - np.linalg.norm(w)) * w / np.linalg.norm(w)
    return S.my_escape_vector(p_rel, v_rel, radius, tau, dt)


def _condensed_without_c(A, B, c, x0):
    return S.my_condensed_matrices(A, B, np.zeros_like(c), x0)


def _row_without_the_guess_term(model, x_bar, normal, offset):
    g, h = S.my_linearised_oca_row(model, x_bar, normal, offset)
    return g, h - g @ x_bar


def _formation_off_by_one(positions, predictions, offset, neighbour_offsets, w_f):
    # the neighbours' predictions taken at t_k instead of t_{k+1}
    shifted = np.concatenate([predictions[:, :1], predictions[:, :-1]], axis=1)
    return S.my_formation_term(positions, shifted, offset, neighbour_offsets, w_f)


def _row_without_the_turn(model, x_k, k, p_obs, v_obs, radius, settings):
    return S.my_oca_row_along(
        model, x_k, k, p_obs, v_obs, radius, settings.with_changes(passing_angle=0.0)
    )


def _row_obstacle_not_predicted(model, x_k, k, p_obs, v_obs, radius, settings):
    return S.my_oca_row_along(model, x_k, 0, p_obs, v_obs, radius, settings)


def _wrong_shape(*args):
    return np.zeros(3)


WRONG = [
    ("check_escape_vector", _escape_sign_flipped, "case 'cut-off arc, inside'"),
    ("check_escape_vector", _escape_never_overlapping, "case 'overlapping discs'"),
    ("check_escape_vector", _wrong_shape, "expected shape (2,), got shape (3,)"),
    ("check_condensed_matrices", _condensed_without_c, "case 'asr, N = 1, moving'"),
    ("check_linearised_oca_row", _row_without_the_guess_term, "case 'asr, random 1'"),
    ("check_formation_term", _formation_off_by_one, "case 'one neighbour'"),
    ("check_oca_row_along", _row_without_the_turn, "passing_angle = 0.1'"),
    ("check_oca_row_along", _row_obstacle_not_predicted, "head-on obstacle, k = 1,"),
]


@pytest.mark.parametrize(
    ("name", "wrong", "case"), WRONG, ids=[f"{n}-{w.__name__}" for n, w, _ in WRONG]
)
def test_wrong_answer_fails_naming_the_case_and_both_answers(name, wrong, case):
    with pytest.raises(ExerciseFailure) as failure:
        getattr(exercises, name)(wrong)
    message = str(failure.value)
    assert case in message
    assert "expected" in message
    assert "got" in message


def test_a_crashing_answer_is_reported_with_its_case():
    def crashes(p_rel, v_rel, radius, tau, dt):
        return np.linalg.solve(np.zeros((2, 2)), v_rel)

    with pytest.raises(ExerciseFailure, match=r"case 'cut-off arc, inside' .* raised LinAlgError"):
        exercises.check_escape_vector(crashes)


def test_failure_message_shows_the_expected_and_the_received_numbers():
    with pytest.raises(ExerciseFailure) as failure:
        exercises.check_escape_vector(_escape_sign_flipped)
    expected = S.my_escape_vector(np.array([2.4, 0.2]), np.array([0.44, 0.07]), 0.65, 5.0, 0.5)
    message = str(failure.value)
    assert f"{expected[0]:.6g}"[:6] in message
    assert f"{-expected[0]:.6g}"[:7] in message
