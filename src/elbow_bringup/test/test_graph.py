"""The graph description (elbow_bringup.graph), the shipped real-time files and the launch
file's mapping of the graph onto launch_ros (launch and launch_ros are not installable on
the pip stack: tiny stand-ins record what the launch file asks of them)."""

from __future__ import annotations

import importlib.util
import os
import sys
import textwrap
from pathlib import Path

import pytest
import yaml

from elbow_bringup.graph import (CONTAINER, DEFAULT_DEPLOYMENT, DEPLOYMENTS, LOOP_NODE_NAMES, NODE_NAMES, PROFILES,
                                 REFERENCE_STARTS, TOPIC_TYPES, ProcessSpec, elbow_graph,
                                 executor_and_qos, namespace_of, overrides_yaml, process_of, realtime_file,
                                 with_overrides_file)
from elbow_common.node_main import process_params
from elbow_common.parameter_files import load_ros_parameters
from elbow_common.params import overlay

LAUNCH_FILE = Path(__file__).resolve().parents[1] / 'launch' / 'elbow.launch.py'
PROCESS_PARAMS = {p.name for p in process_params()}


def process_node(spec: ProcessSpec) -> str:
    """The node of a process that declares its process parameters."""
    return CONTAINER if spec.composed else spec.name


# --------------------------------------------------------------------------------------
# elbow_graph
# --------------------------------------------------------------------------------------

def test_processes_deployment_is_one_process_per_node():
    specs = elbow_graph(deployment='processes')
    assert [s.name for s in specs] == list(NODE_NAMES)
    assert [s.roles for s in specs] == [('reference',), ('fk',), ('controller',), ('plant',),
                                        ('display',)]
    for spec in specs:
        assert not spec.composed and spec.arguments == () and spec.params_files == ()
        assert spec.ros_arguments() == ['--ros-args', '-r', f'__node:={spec.name}']
        assert spec.parameters == {}  # the shipped defaults are the nodes' declared ones
    # every topic is published by exactly one node and read by someone
    pubs = [t for s in specs for t in s.publishes]
    assert sorted(pubs) == sorted(set(pubs)) and set(pubs) == set(TOPIC_TYPES)
    assert {t for s in specs for t in s.subscribes} <= set(pubs)


def test_container_deployment_keeps_the_plant_apart():
    specs = elbow_graph(deployment='container')
    assert [s.name for s in specs] == [CONTAINER, 'plant_sim_node', 'elbow_visualizer']
    container, plant, visualizer = specs
    assert container.composed and container.package == 'elbow_bringup' and container.executable == CONTAINER
    assert container.arguments == ('reference_node', 'fk_node', 'controller_node')
    assert [n.name for n in container.nodes] == list(container.arguments)
    # a container takes its node list as arguments and no __node remap (it would rename all)
    assert container.ros_arguments() == [*container.arguments, '--ros-args']
    assert plant.ros_arguments() == ['--ros-args', '-r', '__node:=plant_sim_node']
    assert set(container.publishes) | set(plant.publishes) | set(visualizer.publishes) == set(TOPIC_TYPES)


def test_single_process_holds_every_node_the_graph_starts():
    spec, visualizer = elbow_graph(deployment='single_process')
    assert spec.composed and spec.arguments == tuple(LOOP_NODE_NAMES)
    assert not visualizer.composed and visualizer.roles == ('display',)
    # with a hardware driver (not the graph's: its own process) it is the container
    assert elbow_graph(deployment='single_process', use_sim=False) == elbow_graph(
        deployment='container', use_sim=False)


@pytest.mark.parametrize('deployment, names', [
    ('processes', ['reference_node', 'fk_node', 'controller_node', 'elbow_visualizer']),
    ('container', [CONTAINER, 'elbow_visualizer'])])
def test_without_the_simulator_a_driver_takes_the_plants_place(deployment, names):
    specs = elbow_graph(use_sim=False, deployment=deployment)
    assert [s.name for s in specs] == names
    assert 'plant' not in {r for s in specs for r in s.roles}
    # what the driver must offer is exactly what the plant did
    assert {t for s in specs for t in s.subscribes} - {t for s in specs for t in s.publishes} == \
        {'piston_lengths'}
    with pytest.raises(ValueError, match='no node named plant_sim_node'):
        elbow_graph(use_sim=False, deployment=deployment, parameters={'plant_sim_node': {'a': 1}})


@pytest.mark.parametrize('deployment', DEPLOYMENTS)
def test_the_visualizer_is_outside_the_loop_and_can_be_left_out(deployment):
    specs = elbow_graph(deployment=deployment)
    (visualizer,) = [s for s in specs if 'display' in s.roles]
    assert visualizer.roles == ('display',) and visualizer.name == 'elbow_visualizer'  # alone
    assert set(visualizer.subscribes) == {'joint_states', 'controller_state'}
    without = elbow_graph(deployment=deployment, visualize=False)
    assert [s.name for s in without] == [s.name for s in specs if s is not visualizer]
    assert {t for s in without for t in s.publishes} == set(TOPIC_TYPES) - {'elbow_markers'}
    # the loop's process parameters never reach it (it declares no executor or QoS)
    assert 'elbow_visualizer' not in executor_and_qos(deployment, 'events', 'reliable')


def test_parameters_go_to_their_process_and_the_container_only_where_there_is_one():
    specs = elbow_graph(profile='sine', deployment='container',
                        parameters={'controller_node': {'kp': 2.5}, CONTAINER: {'executor': 'single_threaded'},
                                    'plant_sim_node': {'random_seed': 3}})
    container, plant, _ = specs
    assert container.parameters == {'reference_node': {'profile': 'sine'}, 'controller_node': {'kp': 2.5},
                                    CONTAINER: {'executor': 'single_threaded'}}
    assert plant.parameters == {'plant_sim_node': {'random_seed': 3}}
    hash(container)  # frozen and hashable despite the parameters dict
    with pytest.raises(ValueError, match=f'no node named {CONTAINER}'):
        elbow_graph(deployment='processes', parameters={CONTAINER: {'executor': 'events'}})
    with pytest.raises(ValueError, match='no node named nobody'):
        elbow_graph(parameters={'nobody': {'x': 1}})


def test_bad_names_are_refused_with_the_choices():
    with pytest.raises(ValueError, match='deployment .*expected one of processes, container, single_process'):
        elbow_graph(deployment='cluster')
    with pytest.raises(ValueError, match='profile .*expected one of'):
        elbow_graph(profile='zigzag')
    assert set(PROFILES) >= {'trapezoid', 'step', 'sine', 'csv'}


def test_namespace_and_files_in_their_order(tmp_path):
    mine = str(tmp_path / 'mine.yaml')
    for deployment in DEPLOYMENTS:
        specs = elbow_graph(deployment=deployment, namespace='arm1/', realtime=True, params_files=(mine,))
        for spec in specs:
            args = spec.ros_arguments()
            assert args[args.index('__ns:=/arm1') - 1] == '-r'
            # the user's files first, then the deployment's scheduling file
            assert spec.params_files == (mine, realtime_file(deployment))
            assert args[-4:] == ['--params-file', mine, '--params-file', realtime_file(deployment)]
    assert namespace_of('/arm1/') == '/arm1' and namespace_of(' ') == ''
    spec = elbow_graph()[0].with_remaps(('piston_lengths', 'relayed'))
    assert spec.ros_arguments()[-2:] == ['-r', 'piston_lengths:=relayed']


def test_overrides_are_one_file_a_section_per_node(tmp_path):
    specs = elbow_graph(deployment='container', profile='step',
                        parameters={'fk_node': {'refinement_steps': 2}, CONTAINER: {'executor': 'events'}})
    text = overrides_yaml(specs)
    assert yaml.safe_load(text) == {
        '/**/reference_node': {'ros__parameters': {'profile': 'step'}},
        '/**/fk_node': {'ros__parameters': {'refinement_steps': 2}},
        f'/**/{CONTAINER}': {'ros__parameters': {'executor': 'events'}}}
    path = tmp_path / 'overrides.yaml'
    path.write_text(text)
    # read as rcl reads it: each node gets its section, in any namespace
    assert load_ros_parameters(path, 'fk_node', '/arm1') == {'refinement_steps': 2}
    assert load_ros_parameters(path, 'reference_node') == {'profile': 'step'}
    with_file = with_overrides_file(specs, str(path))
    assert all(s.params_files[-1] == str(path) for s in with_file)
    assert overrides_yaml(elbow_graph()) == ''  # nothing to override: no file at all


@pytest.mark.parametrize('deployment', DEPLOYMENTS)
def test_each_realtime_file_sets_only_process_parameters_of_its_processes(deployment):
    """config/realtime*.yaml: every section names a node that holds its process's
    parameters in that deployment (a node alone in its process, or the container), and
    sets only those parameters, with values their declarations accept."""
    path = realtime_file(deployment)
    data = yaml.safe_load(Path(path).read_text())
    holders = {process_node(s) for s in elbow_graph(deployment=deployment)}
    sections = {}
    for key, entry in data.items():
        assert key.startswith('/**/'), key  # any namespace
        sections[key[len('/**/'):]] = entry['ros__parameters']
    assert set(sections) <= holders, (path, set(sections) - holders)
    assert set(sections) >= {process_node(s) for s in elbow_graph(deployment=deployment)
                             if 'plant' in s.roles}  # the loop's clock is always scheduled
    for node, values in sections.items():
        assert set(values) <= PROCESS_PARAMS, (path, node, set(values) - PROCESS_PARAMS)
        overlay(process_params(), values, f'{path} {node}')  # raises on a value out of range


# --------------------------------------------------------------------------------------
# launch file (launch/launch_ros are not installable here: tiny stand-ins in tmp_path)
# --------------------------------------------------------------------------------------

_STUBS = {
    'launch/__init__.py': '''
        class LaunchDescription:
            def __init__(self, initial_entities=None, *, deprecated_reason=None):
                self.entities = list(initial_entities or [])
        ''',
    'launch/actions.py': '''
        class _Action:
            def __repr__(self):
                return f'{type(self).__name__}({self.__dict__})'
        class DeclareLaunchArgument(_Action):
            def __init__(self, name, *, default_value=None, description=None, choices=None):
                self.name, self.default_value = name, default_value
                self.description, self.choices = description, choices
        class OpaqueFunction(_Action):
            def __init__(self, *, function, args=None, kwargs=None):
                self.function, self.args, self.kwargs = function, args or [], kwargs or {}
        class TimerAction(_Action):
            def __init__(self, *, period, actions, cancel_on_shutdown=True):
                self.period, self.actions = period, list(actions)
        class Shutdown(_Action):
            def __init__(self, *, reason='reason not given'):
                self.reason = reason
        class RegisterEventHandler(_Action):
            def __init__(self, event_handler):
                self.event_handler = event_handler
        ''',
    'launch/event_handlers.py': '''
        class OnProcessExit:
            def __init__(self, *, target_action=None, on_exit=None):
                self.target_action, self.on_exit = target_action, on_exit
        ''',
    'launch/substitutions.py': '''
        class LaunchConfiguration:
            def __init__(self, variable_name, *, default=None):
                self.variable_name = variable_name
            def perform(self, context):
                return context.launch_configurations[self.variable_name]
        ''',
    'launch_ros/__init__.py': '',
    'launch_ros/actions.py': '''
        _PROCESS_KWARGS = {'output', 'on_exit', 'respawn', 'respawn_delay', 'emulate_tty',
                           'sigterm_timeout', 'sigkill_timeout', 'cwd', 'env', 'additional_env',
                           'prefix', 'log_cmd', 'condition'}
        class Node:
            def __init__(self, *, executable, package=None, name=None, namespace=None,
                         exec_name=None, parameters=None, remappings=None, ros_arguments=None,
                         arguments=None, **kwargs):
                unknown = set(kwargs) - _PROCESS_KWARGS
                assert not unknown, unknown
                assert kwargs.get('output', 'log') in ('screen', 'log', 'both', 'own_log')
                self.package, self.executable, self.name = package, executable, name
                self.namespace, self.arguments = namespace, list(arguments or [])
                self.parameters, self.remappings = list(parameters or []), remappings
                self.kwargs = kwargs
        ''',
}
DEFAULTS = {'use_sim': 'true', 'visualize': 'true', 'deployment': DEFAULT_DEPLOYMENT, 'profile': 'trapezoid',
            'reference_start': 'on_subscriber', 'csv_file': '',
            'namespace': '', 'params_file': '', 'realtime': 'false', 'run_time': '0'}


@pytest.fixture
def launch_file(tmp_path, monkeypatch):
    """The launch file's module, imported against the stand-ins; the overrides files it
    generates are removed afterwards."""
    root = tmp_path / 'stubs'
    for rel, text in _STUBS.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))
    monkeypatch.syspath_prepend(str(root))
    for name in [m for m in sys.modules if m.split('.')[0] in ('launch', 'launch_ros')]:
        monkeypatch.delitem(sys.modules, name)
    spec = importlib.util.spec_from_file_location('elbow_launch_under_test', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    generated = []
    yield module, generated
    for path in generated:
        os.unlink(path)


class Context:
    def __init__(self, **arguments):
        self.launch_configurations = {**DEFAULTS, **arguments}


def actions_for(launch_file, **arguments):
    """(Node actions, other actions) the launch file's OpaqueFunction returns for ``arguments``."""
    module, generated = launch_file
    description = module.generate_launch_description()
    (opaque,) = [e for e in description.entities if type(e).__name__ == 'OpaqueFunction']
    actions = opaque.function(Context(**arguments), *opaque.args, **opaque.kwargs)
    nodes = [a for a in actions if type(a).__name__ == 'Node']
    generated += sorted({p for n in nodes for p in n.parameters if os.path.basename(p).startswith('elbow_overrides_')})
    return nodes, [a for a in actions if type(a).__name__ != 'Node']


def test_launch_arguments_and_their_choices(launch_file):
    module, _ = launch_file
    entities = module.generate_launch_description().entities
    declared = {e.name: e for e in entities if type(e).__name__ == 'DeclareLaunchArgument'}
    assert list(declared) == list(DEFAULTS)
    assert {n: a.default_value for n, a in declared.items()} == DEFAULTS
    assert declared['deployment'].choices == list(DEPLOYMENTS)
    assert declared['profile'].choices == list(PROFILES)
    assert declared['reference_start'].choices == list(REFERENCE_STARTS)
    for flag in ('use_sim', 'visualize', 'realtime'):
        assert declared[flag].choices == ['true', 'false']
    for free in ('csv_file', 'namespace', 'params_file', 'run_time'):
        assert declared[free].choices is None
    assert all(a.description for a in declared.values())
    assert type(entities[-1]).__name__ == 'OpaqueFunction'  # resolved at launch time


class ExitEvent:
    def __init__(self, name, returncode):
        self.action = type('Action', (), {'name': name})()
        self.returncode = returncode


@pytest.mark.parametrize('shutting_down', [False, True])
def test_a_process_failing_fails_the_launch_unless_we_stopped_it(launch_file, shutting_down):
    # launch's own exit code ignores child statuses; the handler's exception is what makes
    # `ros2 launch` exit 1 when, say, fk_node refuses its network at start-up.
    module, _ = launch_file
    (handler,) = [e.event_handler for e in module.generate_launch_description().entities
                  if type(e).__name__ == 'RegisterEventHandler']
    context = type('Context', (), {'is_shutdown': shutting_down})()
    handler.on_exit(ExitEvent('fk_node-2', 0), context)  # a clean exit is not a failure
    if shutting_down:
        handler.on_exit(ExitEvent('fk_node-2', -15), context)  # SIGTERM from our own shutdown
    else:
        with pytest.raises(module.ProcessFailed, match='fk_node-2 exited with status 1'):
            handler.on_exit(ExitEvent('fk_node-2', 1), context)


def assert_nodes_match(nodes, specs):
    """One launch_ros Node per ProcessSpec: a container gets no name and its node list as
    arguments; every process shuts the launch down when it exits."""
    assert [(n.package, n.executable) for n in nodes] == [(s.package, s.executable) for s in specs]
    for node, spec in zip(nodes, specs):
        assert node.name == (None if spec.composed else spec.name)
        assert node.arguments == list(spec.arguments)
        assert type(node.kwargs['on_exit']).__name__ == 'Shutdown'
        assert node.kwargs['output'] == 'screen'


def test_default_launch_is_the_shipped_deployment(launch_file):
    nodes, others = actions_for(launch_file)
    assert_nodes_match(nodes, elbow_graph(deployment=DEFAULT_DEPLOYMENT))
    assert [n.executable for n in nodes] == ['elbow_container', 'elbow_visualizer']
    assert all(n.parameters == [] and n.namespace is None for n in nodes)  # nothing to override
    assert others == []  # run_time 0: no timer


@pytest.mark.parametrize('deployment', DEPLOYMENTS)
def test_every_deployment_maps_onto_launch_ros_nodes(launch_file, deployment):
    nodes, _ = actions_for(launch_file, deployment=deployment)
    assert_nodes_match(nodes, elbow_graph(deployment=deployment))


def test_arguments_reach_the_processes_through_one_overrides_file(launch_file, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # relative paths are made absolute against the launch's cwd
    nodes, others = actions_for(launch_file, deployment='container', profile='csv', csv_file='way.csv',
                                params_file='mine.yaml', realtime='true', namespace='arm1',
                                run_time='30', reference_start='on_request')
    assert_nodes_match(nodes, elbow_graph(deployment='container', profile='csv', namespace='arm1'))
    files = {tuple(n.parameters) for n in nodes}
    assert len(files) == 1  # the same files for every process
    mine, realtime, overrides = next(iter(files))
    assert mine == str(tmp_path / 'mine.yaml') and realtime == realtime_file('container')
    assert yaml.safe_load(Path(overrides).read_text()) == {'/**/reference_node': {'ros__parameters': {
        'profile': 'csv', 'csv_file': str(tmp_path / 'way.csv'), 'start': 'on_request'}}}
    assert all(n.namespace == 'arm1' for n in nodes)
    (timer,) = others
    assert timer.period == 30.0 and type(timer.actions[0]).__name__ == 'Shutdown'


def test_use_sim_false_leaves_the_plant_out(launch_file):
    nodes, _ = actions_for(launch_file, use_sim='false', deployment='processes')
    assert [n.name for n in nodes] == ['reference_node', 'fk_node', 'controller_node', 'elbow_visualizer']
    nodes, _ = actions_for(launch_file, use_sim='false')  # the default: the control side composed
    assert_nodes_match(nodes, elbow_graph(use_sim=False))
    assert [n.executable for n in nodes] == ['elbow_container', 'elbow_visualizer']


def test_visualize_false_leaves_the_visualizer_out(launch_file):
    nodes, _ = actions_for(launch_file, visualize='false', deployment='processes')
    assert [n.name for n in nodes] == list(LOOP_NODE_NAMES)
    nodes, _ = actions_for(launch_file, visualize='false')
    assert [n.executable for n in nodes] == ['elbow_container']


@pytest.mark.parametrize('run_time', ['-1', 'soon', 'nan'])
def test_a_bad_run_time_is_refused_in_one_line(launch_file, run_time):
    with pytest.raises(ValueError, match='run_time'):
        actions_for(launch_file, run_time=run_time)


def test_process_of_names_the_process_that_holds_a_node():
    assert process_of(elbow_graph(deployment='processes'), 'controller_node') == 'controller_node'
    assert process_of(elbow_graph(deployment='container'), 'controller_node') == CONTAINER
    assert process_of(elbow_graph(deployment='container'), 'plant_sim_node') == 'plant_sim_node'
    assert process_of(elbow_graph(), 'plant_sim_node') == CONTAINER
