"""Parameter files and --ros-args, read without ROS, must agree with rcl."""

import pytest
import rclpy
import yaml
from rclpy.node import Node

from elbow_common.parameter_files import (check_parameter_files, format_parameter_value,
                                          load_ros_parameters, node_identity, node_overrides,
                                          node_pattern_matches, parse_parameter_value,
                                          unknown_sections)

FILE = {
    'fk_node': {'ros__parameters': {'a': 1}},
    '/**/fk_node': {'ros__parameters': {'b': 2, 'a': 10}},
    '/**': {'ros__parameters': {'c': 3}},
    '/arm1/*': {'ros__parameters': {'d': 4}},
    '/arm1/fk_node': {'ros__parameters': {'e': 5}},
    'controller_node': {'ros__parameters': {'f': 6}},
}


@pytest.fixture
def params_file(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text(yaml.safe_dump(FILE, sort_keys=False))
    return str(path)


def rcl_view(argv, name):
    """What rclpy itself gives the node ``name`` for ``argv`` (every override declared)."""
    context = rclpy.Context()
    rclpy.init(args=['x', *argv], context=context)
    try:
        node = Node(name, context=context, automatically_declare_parameters_from_overrides=True,
                    allow_undeclared_parameters=True)
        values = {p: node.get_parameter(p).value for p in node.get_parameters_by_prefix('')}
        node.destroy_node()
        return {k: v for k, v in values.items()
                if k not in ('use_sim_time', 'start_type_description_service')}
    finally:
        rclpy.try_shutdown(context=context)


@pytest.mark.parametrize('namespace', ['', '/arm1', '/a/b'])
def test_overrides_resolve_as_rcl_resolves_them(params_file, namespace):
    argv = ['--ros-args', '--params-file', params_file, '-p', 'c:=30', '-p', 'g:=7']
    if namespace:
        argv += ['-r', f'__ns:={namespace}']
    ours = {k: o.value for k, o in node_overrides(argv, 'fk_node', namespace or '/').items()}
    assert ours == rcl_view(argv, 'fk_node')
    assert node_overrides(argv, 'fk_node')['g'].origin == '-p g:=7'
    assert node_overrides(argv, 'fk_node', namespace or '/')['b'].origin == params_file


@pytest.mark.parametrize('pattern, name, matches', [
    ('fk_node', '/fk_node', True), ('fk_node', '/arm1/fk_node', False),
    ('/**/fk_node', '/fk_node', True), ('/**/fk_node', '/a/b/fk_node', True),
    ('/**', '/anything/at/all', True), ('/*/fk_node', '/arm1/fk_node', True),
    ('/*/fk_node', '/fk_node', False), ('/arm1/fk_*', '/arm1/fk_node', True)])
def test_node_patterns(pattern, name, matches):
    assert node_pattern_matches(pattern, name) is matches


def test_load_merges_every_matching_section_in_file_order(params_file):
    assert load_ros_parameters(params_file, 'fk_node') == {'a': 10, 'b': 2, 'c': 3}
    assert load_ros_parameters(params_file, 'fk_node', '/arm1') == {'b': 2, 'a': 10, 'c': 3, 'd': 4, 'e': 5}



def test_a_file_without_a_section_for_the_node_is_an_error(tmp_path):
    path = tmp_path / 'named.yaml'
    path.write_text(yaml.safe_dump({'fk_node': {'ros__parameters': {'a': 1}}}))
    with pytest.raises(ValueError, match='no section for /nobody'):
        load_ros_parameters(path, 'nobody')


def test_unknown_sections_are_typos_unless_wildcards_or_graph_names(tmp_path):
    path = tmp_path / 'typo.yaml'
    path.write_text(yaml.safe_dump({'controler_node': {'ros__parameters': {'kp': 1.0}},
                                    '/**/fk_node': {'ros__parameters': {}},
                                    '/**': {'ros__parameters': {}}}))
    argv = ['--ros-args', '--params-file', str(path)]
    assert unknown_sections(argv, ['fk_node', 'controller_node']) == [(str(path), 'controler_node')]


@pytest.mark.parametrize('remaps', [
    ['-r', '__node:=renamed', '-r', '__ns:=/arm2'],
    ['-r', 'other:__node:=x', '-r', '__node:=renamed'],
    ['-r', '__node:=renamed', '-r', 'other:__node:=x'],
    ['-r', 'fk_node:__ns:=/arm3']])
@pytest.mark.parametrize('name', ['fk_node', 'other'])
def test_node_identity_follows_remaps_as_rcl_does(remaps, name):
    context = rclpy.Context()
    rclpy.init(args=['x', '--ros-args', *remaps], context=context)
    try:
        node = Node(name, context=context)
        actual = (node.get_name(), node.get_namespace())
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    assert node_identity(['--ros-args', *remaps], name) == actual


def test_unreadable_and_malformed_files_are_one_line(tmp_path):
    missing = tmp_path / 'missing.yaml'
    assert 'cannot read' in check_parameter_files(['--ros-args', '--params-file', str(missing)])
    bad = tmp_path / 'bad.yaml'
    bad.write_text('a: [1, 2\n')
    problem = check_parameter_files(['--ros-args', '--params-file', str(bad)])
    assert 'not valid YAML' in problem and '\n' not in problem
    flat = tmp_path / 'flat.yaml'
    flat.write_text('fk_node: {kp: 1}\n')
    assert 'no ros__parameters' in check_parameter_files(['--ros-args', '--params-file', str(flat)])


@pytest.mark.parametrize('value', [True, False, 3, -7, 1.0, 1e-4, 2.5e10, 'text', '', '1.5', 'true',
                                   "it's", [1.0, 2.0], [1, 2], ['a', 'b']])
def test_parameter_values_round_trip_through_the_command_line_text(value):
    assert parse_parameter_value(format_parameter_value(value)) == value


def test_numbers_read_as_rcl_reads_them(tmp_path):
    path = tmp_path / 'numbers.yaml'
    path.write_text('/**:\n  ros__parameters:\n    a: 1e-4\n    b: 7E+6\n    c: 3\n    d: 2.5\n'
                    "    e: '1e-4'\n    f: 1e\n")
    argv = ['--ros-args', '--params-file', str(path)]
    ours = {k: o.value for k, o in node_overrides(argv, 'fk_node').items()}
    assert ours == rcl_view(argv, 'fk_node')
    assert ours == {'a': 1e-4, 'b': 7e6, 'c': 3, 'd': 2.5, 'e': '1e-4', 'f': '1e'}
