"""elbow_control.references: profiles, joint-range checks, CSV waypoints, factory."""

import math

import numpy as np
import pytest

import elbow_control.references as refs
from elbow_common.params import defaults
from elbow_control.references import (
    Constant, CsvWaypoints, DEFAULT_LIMITS, PROFILE_DEFAULTS, Sine, Step, Trapezoid,
    make_profile, paper_trapezoids,
)

R = math.radians


def deg(xy):
    return tuple(round(math.degrees(v), 9) for v in xy)


# ------------------------------------------------------------------------- trapezoid
@pytest.mark.parametrize('t,expected', [
    (-1.0, (0, 10)), (0.0, (0, 10)), (1.0, (0, 10)),   # initial rest (delay)
    (1.75, (20, 40)),                                   # half-way up, both axes together
    (2.5, (40, 70)), (4.0, (40, 70)), (5.5, (40, 70)),  # plateau
    (6.25, (20, 40)),                                   # half-way down
    (7.0, (0, 10)), (9.99, (0, 10)), (10.0, (0, 10)), (60.0, (0, 10)),  # rest, then held
])
def test_paper_trapezoid_key_times(t, expected):
    assert deg(paper_trapezoids()(t)) == pytest.approx(expected, abs=1e-9)


def test_paper_trapezoid_duration_and_simultaneity():
    prof = paper_trapezoids()
    assert prof.duration == pytest.approx(10.0)
    t = np.linspace(0, 12, 1201)
    s = prof.sample(t)
    assert s.shape == (1201, 2)
    # both axes leave the start and reach the plateau at the same instants
    moving = np.abs(s - s[0]) > 1e-12
    assert np.array_equal(moving[:, 0], moving[:, 1])
    at_top = np.isclose(s, [R(40), R(70)], atol=1e-12, rtol=0)
    assert np.array_equal(at_top[:, 0], at_top[:, 1])
    assert np.all(s[:, 0] >= 0) and np.all(s[:, 0] <= R(40))
    assert np.all(s[:, 1] >= R(10)) and np.all(s[:, 1] <= R(70))


def test_sample_matches_call_and_keeps_shape():
    prof = paper_trapezoids()
    t = np.array([[0.3, 1.9], [3.3, 6.6]])
    s = prof.sample(t)
    assert s.shape == (2, 2, 2)
    for idx in np.ndindex(t.shape):
        assert tuple(s[idx]) == prof(float(t[idx]))
    assert prof.sample(2.0).shape == (2,)
    with pytest.raises(refs.ReferenceError):
        prof(np.array([1.0, 2.0]))


@pytest.mark.parametrize('kw', [
    dict(refs.PAPER_TRAPEZOID),
    dict(start=(0.0, 0.5), plateau=(0.5, 1.0), rise_time=(0.0, 2.0), hold_time=1.0,
         fall_time=0.0, rest_time=1.0),                                    # steps, per axis
    dict(start=(R(30), R(80)), plateau=(R(-20), R(5)), rise_time=0.7, hold_time=0.0,
         fall_time=1.3, rest_time=0.0, delay=(0.2, 0.9), repeats=0),      # down, forever
    dict(start=(0.1, 0.2), plateau=(0.3, 0.4), rise_time=0.0, hold_time=0.0, fall_time=0.0,
         rest_time=0.0, repeats=3),                                       # a zero period
])
def test_one_stamp_takes_the_scalar_path_and_gives_the_vectorised_value_to_the_bit(kw):
    """reference_node evaluates one stamp per publish: that path is plain floats (numpy on
    one element cost ~70 us); it must be the same function as sample(), exactly."""
    prof = Trapezoid(**kw)
    knots = [0.0]
    for ax in prof.axes:
        edges = np.cumsum([ax.delay, ax.rise, ax.hold, ax.fall, ax.rest])
        for k in range(4):
            knots += list(edges + k * ax.period)
    t = np.concatenate([np.linspace(-1.0, 40.0, 4001), np.random.default_rng(7).uniform(-2, 60, 3000),
                        knots, np.nextafter(knots, np.inf), np.nextafter(knots, -np.inf)])
    vectorised = prof.sample(t)
    scalar = np.array([prof(float(x)) for x in t])
    assert np.array_equal(scalar, vectorised)
    assert type(prof(1.5)[0]) is float and prof(2) == prof(2.0)  # an int stamp too


def test_trapezoid_repeats_and_forever():
    kw = dict(start=(0.0, R(10)), plateau=(R(20), R(30)), rise_time=1.0, hold_time=1.0,
              fall_time=1.0, rest_time=1.0, delay=0.5)
    twice = Trapezoid(repeats=2, **kw)
    assert twice.duration == pytest.approx(8.5)
    assert deg(twice(0.5 + 4 + 1.5)) == pytest.approx((20, 30))  # second plateau
    assert deg(twice(0.5 + 8 + 1.5)) == pytest.approx((0, 10))   # over: start held
    forever = Trapezoid(repeats=0, **kw)
    assert forever.duration == math.inf
    assert deg(forever(0.5 + 40 * 4 + 1.5)) == pytest.approx((20, 30))
    assert deg(forever(0.5 + 40 * 4 + 0.5)) == pytest.approx((10, 20))


def test_trapezoid_zero_ramps_are_steps_and_per_axis_timing():
    prof = Trapezoid(start=(0.0, 0.5), plateau=(0.5, 1.0), rise_time=(0.0, 2.0),
                     hold_time=1.0, fall_time=0.0, rest_time=1.0)
    assert prof(0.0) == (0.5, 0.5)       # theta steps at once, phi ramps
    assert prof(1.0) == (0.0, 0.75)      # theta plateau over at t = 1 (step back down)
    assert prof.duration == pytest.approx(4.0)


def test_trapezoid_before_start_holds_start_even_without_delay():
    prof = Trapezoid(start=(0.0, R(10)), plateau=(R(20), R(30)), rise_time=1.0, hold_time=1.0,
                     fall_time=1.0, rest_time=0.0, repeats=0)
    assert prof(-0.5) == (0.0, R(10))
    assert deg(prof(2.5)) == pytest.approx((10, 20))


def test_limits_have_no_slack_beyond_rounding():
    Constant((R(70), math.pi / 2))  # exactly on the limits: fine
    with pytest.raises(refs.ReferenceError, match='phi reference 90.000 deg'):
        Constant((0.0, 1.5708))  # 4e-6 rad past pi/2 (a rounded yaml value): refused
    with pytest.raises(refs.ReferenceError, match='theta'):
        Constant((R(-70) - 1e-9, 0.5))


def test_trapezoid_at_the_joint_limits_never_steps_outside():
    prof = Trapezoid(start=(R(-70), 0.0), plateau=(R(70), R(90)), rise_time=0.7,
                     hold_time=0.3, fall_time=1.3, rest_time=0.1, repeats=0)
    s = prof.sample(np.linspace(0, 50, 100_001))
    assert s[:, 0].min() >= DEFAULT_LIMITS.theta[0] and s[:, 0].max() <= DEFAULT_LIMITS.theta[1]
    assert s[:, 1].min() >= DEFAULT_LIMITS.phi[0] and s[:, 1].max() <= DEFAULT_LIMITS.phi[1]


@pytest.mark.parametrize('start,plateau,words', [
    ((0.0, R(10)), (R(80), R(70)), ['theta', '80.000 deg', 't = 2.500 s', '[-70.000, 70.000]']),
    ((0.0, R(-5)), (R(40), R(70)), ['phi', '-5.000 deg', 't = 0.000 s', '[0.000, 90.000]']),
    ((0.0, R(10)), (R(40), R(95)), ['phi', '95.000 deg', 't = 2.500 s']),
    ((R(-71), R(10)), (R(40), R(70)), ['theta', '-71.000 deg']),
])
def test_trapezoid_out_of_range_refused_with_message(start, plateau, words):
    with pytest.raises(refs.ReferenceError) as info:
        Trapezoid(start=start, plateau=plateau, delay=1.0, rise_time=1.5, hold_time=3,
                  fall_time=1.5, rest_time=3)
    for word in words:
        assert word in str(info.value)


@pytest.mark.parametrize('kw,word', [
    (dict(rise_time=-1.0), 'rise_time'), (dict(hold_time=math.nan), 'hold_time'),
    (dict(repeats=1.5), 'repeats'), (dict(repeats=-1), 'repeats'),
    (dict(start=0.1), 'start'), (dict(plateau=(0.1, 0.2, 0.3)), 'plateau'),
    (dict(rise_time=0, hold_time=0, fall_time=0, rest_time=0, repeats=0), 'period'),
])
def test_trapezoid_bad_parameters(kw, word):
    base = dict(start=(0.0, 0.2), plateau=(0.5, 1.0), rise_time=1, hold_time=1, fall_time=1,
                rest_time=1)
    base.update(kw)
    with pytest.raises(refs.ReferenceError, match=word):
        Trapezoid(**base)


def test_reference_error_is_a_value_error_not_the_builtin():
    assert issubclass(refs.ReferenceError, ValueError)
    assert refs.ReferenceError is not ReferenceError


@pytest.mark.parametrize('t', [math.nan, math.inf, -math.inf])
def test_evaluation_rejects_non_finite_time(t):
    for prof in (paper_trapezoids(), Sine((0.1, 0.1), 1.0, (0.0, 0.5)), Constant((0.0, 0.5))):
        with pytest.raises(refs.ReferenceError, match='finite'):
            prof(t)
        with pytest.raises(refs.ReferenceError, match='finite'):
            prof.sample(np.array([0.0, t, 1.0]))


# ---------------------------------------------------------------------- step / constant
def test_step_and_constant():
    step = Step(initial=(0.0, R(10)), final=(R(30), R(50)), step_time=2.0)
    assert deg(step(1.999)) == pytest.approx((0, 10))
    assert deg(step(2.0)) == pytest.approx((30, 50))
    assert step.duration == 2.0
    const = Constant((R(-20), R(45)))
    assert deg(const(123.4)) == pytest.approx((-20, 45))
    assert const.duration == math.inf
    assert const.sample(np.zeros(3)).shape == (3, 2)


def test_step_and_constant_range_checked():
    with pytest.raises(refs.ReferenceError, match=r'phi reference 100\.000 deg at t = 2\.000 s'):
        Step(initial=(0.0, R(10)), final=(0.0, R(100)), step_time=2.0)
    with pytest.raises(refs.ReferenceError, match='theta'):
        Constant((R(75), R(45)))


# -------------------------------------------------------------------------------- sine
def test_sine_values():
    s = Sine(amplitude=(R(30), R(20)), frequency=(0.25, 0.5), offset=(0.0, R(45)))
    assert deg(s(0.0)) == pytest.approx((0, 45))
    assert deg(s(1.0)) == pytest.approx((30, 45))   # theta quarter period, phi half
    assert deg(s(0.5)) == pytest.approx((30 * math.sin(math.pi / 4), 65))
    assert s.duration == math.inf


def test_sine_whole_band_checked_and_edge_allowed():
    Sine(amplitude=(R(70), R(45)), frequency=0.1, offset=(0.0, R(45)))  # touches all four limits
    with pytest.raises(refs.ReferenceError) as info:
        Sine(amplitude=(R(20), R(20)), frequency=0.5, offset=(0.0, R(10)))
    # phi minimum 10 - 20 = -10 deg, first reached at 3/4 period = 1.5 s
    assert 'phi' in str(info.value) and '-10.000 deg' in str(info.value)
    assert 't = 1.500 s' in str(info.value)
    with pytest.raises(refs.ReferenceError, match='theta reference 80.000 deg at t = 0.250 s'):
        Sine(amplitude=(R(40), 0.0), frequency=1.0, offset=(R(40), R(45)))


def test_sine_zero_frequency_and_bad_parameters():
    s = Sine(amplitude=(R(10), 0.0), frequency=0.0, offset=(R(65), R(45)), phase=(-math.pi / 2, 0))
    assert deg(s(3.0)) == pytest.approx((55, 45))  # constant: offset + a sin(phase)
    with pytest.raises(refs.ReferenceError, match='theta reference 75.000 deg'):
        Sine(amplitude=(R(10), 0.0), frequency=0.0, offset=(R(65), R(45)), phase=math.pi / 2)
    with pytest.raises(refs.ReferenceError, match='amplitude'):
        Sine(amplitude=(-0.1, 0.1), frequency=1.0, offset=(0.0, 0.5))
    with pytest.raises(refs.ReferenceError, match='frequency'):
        Sine(amplitude=(0.1, 0.1), frequency=-1.0, offset=(0.0, 0.5))


# --------------------------------------------------------------------------------- csv
def write(tmp_path, text, name='wp.csv'):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_example_csv_parses_and_interpolates():
    prof = CsvWaypoints(refs.EXAMPLE_CSV)
    w = prof.waypoints
    assert w.shape[1] == 3 and w.shape[0] >= 3
    assert prof.duration == w[-1, 0]
    mid = 0.5 * (w[1, 0] + w[2, 0])
    assert prof(mid) == pytest.approx(tuple(0.5 * (w[1, 1:] + w[2, 1:])))
    assert prof(w[-1, 0] + 100.0) == tuple(w[-1, 1:])
    assert 10.0 <= prof.duration <= 12.0


def test_csv_linear_interpolation_holds_ends_any_column_order(tmp_path):
    path = write(tmp_path, '# comment\n\nphi_rad, t_s ,theta_rad\n0.2,1.0,0.0\n0.6,3.0,0.4\n\n')
    prof = CsvWaypoints(path)
    assert prof(0.0) == (0.0, 0.2)          # before the first waypoint: held
    assert prof(2.0) == pytest.approx((0.2, 0.4))
    assert prof(2.5) == pytest.approx((0.3, 0.5))
    assert prof(99.0) == (0.4, 0.6)         # after the last: held
    assert prof.duration == 3.0


@pytest.mark.parametrize('text,pattern', [
    ('', 'empty'),
    ('# only a comment\n\n', 'empty'),
    ('t_s,theta_rad,phi_rad\n', 'no waypoints'),
    ('t_s,theta_rad\n0,0\n', r':1: missing column\(s\) phi_rad'),
    ('t_s,theta_deg,phi_rad\n0,0,0\n', 'missing column.*theta_rad'),
    ('t_s,theta_rad,phi_rad,extra\n0,0,0,0\n', ':1: header must be exactly'),
    ('t_s,theta_rad,phi_rad\n0,0,0.1\n1,abc,0.1\n', ":3: theta_rad is not a number: 'abc'"),
    ('t_s,theta_rad,phi_rad\n0,0,0.1\n1,0\n', ':3: expected 3 values, got 2'),
    ('t_s,theta_rad,phi_rad\n0,0,0.1\n2,0,0.1\n1,0,0.1\n', ':4: t_s must increase strictly'),
    ('t_s,theta_rad,phi_rad\n0,0,0.1\n0,0,0.2\n', ':3: t_s must increase strictly'),
    ('t_s,theta_rad,phi_rad\n-1,0,0.1\n', ':2: t_s must be >= 0'),
    ('t_s,theta_rad,phi_rad\n0,nan,0.1\n', ':2: theta_rad must be finite'),
    ('t_s,theta_rad,phi_rad\n0,0,0.1\n\n5,0,2.0\n', r':4: phi reference 114\.592 deg at t = 5\.000 s'),
    ('t_s,theta_rad,phi_rad\n0,-1.3,0.1\n', ':2: theta reference'),
])
def test_malformed_csv_names_file_and_line(tmp_path, text, pattern):
    path = write(tmp_path, text)
    with pytest.raises(refs.ReferenceError, match=pattern) as info:
        CsvWaypoints(path)
    assert str(path) in str(info.value)


def test_missing_csv_file(tmp_path):
    with pytest.raises(refs.ReferenceError, match='cannot read'):
        CsvWaypoints(tmp_path / 'nope.csv')


# ------------------------------------------------------------------------------ factory
def shipped_params():
    """reference_node's declared parameters: the shipped values (no reference.yaml any more)."""
    return defaults(refs.reference_params())


def test_declared_parameters_are_the_profile_defaults():
    params = shipped_params()
    assert params['profile'] == 'trapezoid' and params['publish_rate_hz'] == 100.0
    assert params['csv_file'] == '' and params['start'] == 'on_subscriber'
    for kind, keys in PROFILE_DEFAULTS.items():
        for key, value in keys.items():
            assert params[key] == value and type(params[key]) is type(value), key
    flat = {k for keys in PROFILE_DEFAULTS.values() for k in keys}
    assert set(params) - flat == {'profile', 'publish_rate_hz', 'start', 'geometry_file'}
    assert set(refs.PROFILE_KEYS) == flat | {'profile'}


def test_shipped_parameters_build_the_paper_trapezoid():
    params = shipped_params()
    prof = refs.Profile.from_ros_params(params)
    assert isinstance(prof, Trapezoid)
    t = np.linspace(-1, 12, 300)
    assert np.array_equal(prof.sample(t), paper_trapezoids().sample(t))


@pytest.mark.parametrize('kind,cls', [('trapezoid', Trapezoid), ('step', Step), ('sine', Sine),
                                      ('constant', Constant)])
def test_factory_kinds_with_shipped_params(kind, cls):
    prof = make_profile(kind, shipped_params())
    assert type(prof) is cls
    assert np.all(np.isfinite(prof.sample(np.linspace(0, 20, 50))))


def test_factory_uses_given_values():
    step = make_profile('step', {'step_theta_final_rad': R(-30), 'step_time_s': 0.5})
    assert deg(step(0.6)) == pytest.approx((-30, 50))
    sine = make_profile('sine', {'sine_theta_frequency_hz': 1.0, 'sine_phi_amplitude_rad': 0.0})
    assert deg(sine(0.25)) == pytest.approx((30, 45))
    const = make_profile('constant', {'constant_theta_rad': 0.1, 'constant_phi_rad': 0.2})
    assert const(5.0) == (0.1, 0.2)
    trap = make_profile('trapezoid', {'trapezoid_repeats': 0})
    assert trap.duration == math.inf


def test_factory_csv(tmp_path):
    prof = make_profile('csv', {'csv_file': 'waypoints_example.csv'}, base_dir=tmp_path)
    assert prof.path == refs.EXAMPLE_CSV  # falls back to the package data directory
    path = write(tmp_path, 't_s,theta_rad,phi_rad\n0,0.1,0.2\n')
    assert make_profile('csv', {'csv_file': 'wp.csv'}, base_dir=tmp_path)(0.0) == (0.1, 0.2)
    assert make_profile('csv', {'csv_file': str(path)})(7.0) == (0.1, 0.2)
    with pytest.raises(refs.ReferenceError, match='csv_file'):
        make_profile('csv', {'csv_file': ''})


@pytest.mark.parametrize('kind,params,pattern', [
    ('ramp', {}, "unknown profile kind 'ramp'"),
    ('trapezoid', {'trapezoid_rise_tme_s': 1.0}, 'trapezoid_rise_tme_s'),
    ('sine', {'sine_theta_offset_rad': 'zero'}, 'sine_theta_offset_rad must be a number'),
    ('csv', {'csv_file': 3}, 'csv_file must be a string'),
    ('trapezoid', {'trapezoid_phi_plateau_rad': R(100)}, 'phi reference 100.000 deg'),
    ('constant', {'constant_theta_rad': True}, 'must be a number'),
])
def test_factory_errors(kind, params, pattern):
    with pytest.raises(refs.ReferenceError, match=pattern):
        make_profile(kind, params)


def test_factory_ignores_node_and_other_kind_keys():
    prof = make_profile('constant', {'publish_rate_hz': 50.0, 'use_sim_time': False,
                                     'sine_theta_amplitude_rad': 99.0})
    assert isinstance(prof, Constant)


# ------------------------------------------------------------------------------- limits
def test_default_limits_match_the_geometry():
    from elbow_fk.kinematics import Geometry
    geom = Geometry.from_yaml()
    assert refs.JointLimits.from_geometry(geom) == DEFAULT_LIMITS
    defaults = Geometry(geom.platform_points, geom.base_points, geom.rest_length)
    assert (defaults.theta_limits, defaults.phi_limits) == DEFAULT_LIMITS


def test_custom_limits_apply():
    narrow = refs.JointLimits((R(-10), R(10)), (0.0, R(90)))
    with pytest.raises(refs.ReferenceError, match=r'\[-10\.000, 10\.000\]'):
        paper_trapezoids(limits=narrow)
    with pytest.raises(refs.ReferenceError, match='limits'):
        Constant((0.0, 0.5), limits=((1.0, -1.0), (0.0, 1.0)))
