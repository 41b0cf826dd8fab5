"""Param: the one home of a parameter's default, description and admissible values."""

import pytest

from elbow_common.params import ConfigError, Param, ParameterValueError, defaults, overlay


def test_an_integer_is_taken_for_a_float_parameter():
    p = Param('kp', 1500.0, 'gain', (0.0, 10000.0))
    assert p.problem(300) is None
    assert p.coerce(300) == 300.0 and type(p.coerce(300)) is float
    assert p.problem(True) is not None  # a bool is not a number here


@pytest.mark.parametrize('value, words', [
    ('1.0', 'expected a number'), (float('nan'), 'finite'), (2e4, 'outside its range'),
    (float('inf'), 'finite')])
def test_bad_float_values_say_why(value, words):
    assert words in Param('kp', 1500.0, 'gain', (0.0, 10000.0)).problem(value)


def test_choices_and_lists():
    mode = Param('mode', 'a', 'choice', choices=('a', 'b'))
    assert mode.problem('b') is None and 'not one of a, b' in mode.problem('c')
    stroke = Param('stroke', [-0.007, -0.007], 'pair')
    assert stroke.problem([0, 1]) is None and stroke.coerce([0, 1]) == [0.0, 1.0]
    assert 'expected 2 numbers' in stroke.problem([0.0])


def test_a_shipped_default_outside_its_own_range_is_a_programming_error():
    with pytest.raises(ValueError, match='shipped default'):
        Param('kp', -1.0, 'gain', (0.0, 1.0))
    with pytest.raises(ValueError, match='exclude'):
        Param('x', 1.0, 'both', read_only=True, tighten_only=True)


def test_run_time_changes_read_only_and_safety_limits():
    assert 'read-only' in Param('rate', 1.0, 'r', read_only=True).change_problem(1.0, 2.0)
    limit = Param('timeout_s', 0.05, 't', (0.005, 0.1), tighten_only=True)
    assert limit.change_problem(0.05, 0.02) is None
    assert 'can only be lowered' in limit.change_problem(0.05, 0.08)
    assert 'outside its range' in limit.change_problem(0.05, 0.001)


def test_overlay_refuses_unknown_names_with_the_close_match():
    params = [Param('kp', 1.0, 'gain'), Param('ki', 2.0, 'gain')]
    assert overlay(params, {'kp': 3}) == {'kp': 3.0, 'ki': 2.0}
    assert overlay(params, {}) == defaults(params)
    with pytest.raises(ConfigError, match=r'unknown parameter kpp \(did you mean kp\?\)'):
        overlay(params, {'kpp': 5.0}, 'my.yaml')
    with pytest.raises(ParameterValueError, match='my.yaml'):
        overlay(params, {'kp': 'fast'}, 'my.yaml')
