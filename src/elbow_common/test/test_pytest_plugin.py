"""The test tiers: a test runs in exactly the tiers asked for, and a misspelt tier is an
error rather than an empty, green run."""

import pytest

pytest_plugins = ['pytester']

TIERED = '''
import pytest

def test_unit():
    pass

@pytest.mark.graph
def test_processes():
    pass

@pytest.mark.timing
def test_rate():
    pass
'''


@pytest.mark.parametrize('tiers, ran', [
    ('default', ['test_unit']),
    ('graph', ['test_processes']),
    ('default,graph', ['test_unit', 'test_processes']),
    ('timing', ['test_rate']),
])
def test_only_the_asked_tiers_run(pytester, monkeypatch, tiers, ran):
    monkeypatch.setenv('ELBOW_TEST_TIER', tiers)
    pytester.makepyfile(TIERED)
    result = pytester.runpytest('-v')
    result.assert_outcomes(passed=len(ran), deselected=3 - len(ran))
    for name in ran:
        result.stdout.fnmatch_lines([f'*::{name} PASSED*'])


def test_a_misspelt_tier_is_an_error(pytester):
    pytester.makepyfile(TIERED)
    result = pytester.runpytest('--elbow-tier', 'default,grpah')
    assert result.ret != 0
    result.stderr.fnmatch_lines(["*expected a comma-separated subset of default, graph, timing*"])
