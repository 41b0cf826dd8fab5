"""Tests of the graph description, the launch file, ``elbow launch/run/topic/record``,
LaunchedGraph and the MCAP recorder.

Process tests use fake nodes (tests/fixtures): ``fake_node.py`` (no rclpy, starts in
~50 ms, behaviour set by its ROS parameters) installed under the graph's package and
executable names in a throw-away ament prefix, so ``elbow launch`` runs its real code
path (elbow_graph, parameter files, -p overrides) on them; ``fake_talker.py`` (rclpy)
publishes PistonLengths for the topic tools. Every wait is on a condition, bounded.
"""

from __future__ import annotations

import importlib.util
import json
import os
import py_compile
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import yaml

from elbow_control import graph as graph_mod
from elbow_control.graph import NodeSpec, elbow_graph, format_parameter_value, parse_parameter_value
from elbow_control.launcher import LaunchedGraph, find_executable, run_graph

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = Path(__file__).resolve().parent / 'fixtures'
FAKE_NODE = FIXTURES / 'fake_node.py'
FAKE_TALKER = FIXTURES / 'fake_talker.py'
LAUNCH_FILE = ROOT / 'src' / 'elbow_control' / 'launch' / 'elbow.launch.py'
ELBOW = [sys.executable, '-m', 'elbow_control.cli']


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------

@pytest.fixture
def fake_prefix(tmp_path):
    """An ament prefix holding the graph's packages with fake_node.py as every executable
    and a one-key parameter file per node; returns the env for children (prefix first)."""
    prefix = tmp_path / 'prefix'
    index = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
    index.mkdir(parents=True)
    for name, package, executable, filename, *_ in graph_mod.NODE_TABLE:
        (index / package).touch()
        config = prefix / 'share' / package / 'config'
        config.mkdir(parents=True, exist_ok=True)
        (config / filename).write_text(f'{name}:\n  ros__parameters:\n    from_file: {name}\n')
        (prefix / 'share' / 'elbow_control' / 'config').mkdir(parents=True, exist_ok=True)
        (prefix / 'share' / 'elbow_control' / 'config' / graph_mod.REALTIME_FILE).write_text(
            '/**:\n  ros__parameters:\n    realtime: true\n')
        exe = prefix / 'lib' / package / executable
        exe.parent.mkdir(parents=True, exist_ok=True)
        exe.write_text(f'#!{sys.executable}\nimport runpy, sys\nsys.argv[0] = __file__\n'
                       f'runpy.run_path({str(FAKE_NODE)!r}, run_name="__main__")\n')
        exe.chmod(0o755)
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = f'{prefix}:{env.get("AMENT_PREFIX_PATH", "")}'
    return env


def started_params(graph: LaunchedGraph, launcher: str) -> dict[str, dict]:
    """{node: params} from the fake nodes' 'started' lines in the launcher's output."""
    out = {}
    for line in graph.logs(launcher):
        m = re.match(r'\[(\w+)\] (\w+): started pid=\d+ files=(.*) params=(.*)$', line)
        if m:
            out[m.group(1)] = {'files': json.loads(m.group(3)), **json.loads(m.group(4))}
    return out


def child_pids(graph: LaunchedGraph, launcher: str) -> list[int]:
    return [int(m.group(1)) for line in graph.logs(launcher)
            for m in [re.search(r'\[elbow launch\] started \w+ \(pid (\d+)\)', line)] if m]


def assert_gone(pids, timeout=5.0):
    """Every pid has exited (and was reaped by its parent)."""
    deadline = time.monotonic() + timeout
    for pid in pids:
        while Path(f'/proc/{pid}').exists():
            status = Path(f'/proc/{pid}/status').read_text() if Path(f'/proc/{pid}').exists() else ''
            if 'State:\tZ' in status and time.monotonic() > deadline:
                break
            assert time.monotonic() < deadline, f'pid {pid} still alive'
            time.sleep(0.02)


@pytest.fixture
def launcher_graph():
    """A LaunchedGraph (not echoing) that runs `elbow launch` processes; tears down any
    grandchild a failed test would leave behind (by pid, only those it started)."""
    g = LaunchedGraph(echo=False, sigint_timeout=10.0)
    yield g
    leftovers = [pid for name in g.names for pid in child_pids(g, name)]
    g.stop()
    for pid in leftovers:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def fake_node_cmd(name: str, **params) -> list[str]:
    argv = [sys.executable, str(FAKE_NODE), '--ros-args', '-r', f'__node:={name}']
    for k, v in params.items():
        argv += ['-p', f'{k}:={format_parameter_value(v)}']
    return argv


# --------------------------------------------------------------------------------------
# graph description
# --------------------------------------------------------------------------------------

def test_graph_specs_resolve_installed_parameter_files():
    specs = elbow_graph()
    assert [s.name for s in specs] == ['reference_node', 'fk_node', 'controller_node', 'plant_sim_node']
    assert {s.role for s in specs} == {'reference', 'fk', 'controller', 'plant'}
    for spec in specs:
        assert spec.params_files, spec
        for path in spec.params_files:
            assert os.path.isabs(path) and os.path.isfile(path), path
            assert path.endswith(os.path.join('share', spec.package, 'config', os.path.basename(path)))
            with open(path) as f:
                data = yaml.safe_load(f)
            # the file's section must be this node's name, or launch would not apply it
            assert spec.name in data or '/**' in data, (path, list(data))
            assert 'ros__parameters' in (data.get(spec.name) or data.get('/**'))
        assert os.access(find_executable(spec.package, spec.executable), os.X_OK)
    assert specs[0].parameters == {'profile': 'trapezoid'}
    # every topic is published by exactly one node and read by someone
    pubs = [t for s in specs for t in s.publishes]
    assert sorted(pubs) == sorted(set(pubs)) and set(pubs) == set(graph_mod.TOPIC_TYPES)
    assert {t for s in specs for t in s.subscribes} <= set(pubs)


def test_real_graph_comes_up_and_stops_cleanly():
    """elbow_graph() as installed: every node starts, its topics connect, SIGINT stops all."""
    import rclpy
    specs = elbow_graph()
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        probe = rclpy.create_node('tooling_graph_probe', context=context)
        with LaunchedGraph(echo=False) as g:
            g.start(specs)
            deadline = time.monotonic() + 30
            missing = ['?']
            while missing:
                missing = [f'{t} (pub {s.name})' for s in specs for t in s.publishes
                           if probe.count_publishers(t) < 1]
                missing += [f'{t} (sub {s.name})' for s in specs for t in s.subscribes
                            if probe.count_subscribers(t) < 1]
                dead = {n: c for n, c in g.returncodes().items() if c is not None}
                assert not dead, {n: (c, g.logs(n)[-3:]) for n, c in dead.items()}
                assert time.monotonic() < deadline, f'not connected within 30 s: {missing}'
                time.sleep(0.05)  # polling the graph, not waiting for it to happen
            codes = g.stop()
        assert codes == {s.name: 0 for s in specs}, {n: g.logs(n)[-3:] for n in codes}
    finally:
        rclpy.try_shutdown(context=context)


def test_graph_without_sim_and_with_overrides(fake_prefix, monkeypatch):
    monkeypatch.setenv('AMENT_PREFIX_PATH', fake_prefix['AMENT_PREFIX_PATH'])
    specs = elbow_graph(use_sim=False, profile='sine',
                        extra_parameters={'controller_node': {'kp': 2.5}, 'reference_node': {'x': 1}})
    assert 'plant' not in {s.role for s in specs} and len(specs) == 3
    by_name = {s.name: s for s in specs}
    assert by_name['reference_node'].parameters == {'profile': 'sine', 'x': 1}
    assert by_name['controller_node'].parameters == {'kp': 2.5}
    with pytest.raises(ValueError, match='plant_sim_node'):
        elbow_graph(use_sim=False, extra_parameters={'plant_sim_node': {'a': 1}})
    hash(specs[0])  # frozen and hashable despite the parameters dict


def test_ros_arguments_and_parameter_values():
    spec = NodeSpec('n', 'pkg', 'exe', ('/a.yaml', '/b.yaml'),
                    {'kp': 2.0, 'on': True, 'count': 3, 'mode': 'step', 'num_text': '1.5', 'v': [1.0, 2]},
                    'controller')
    assert spec.ros_arguments() == [
        '--ros-args', '-r', '__node:=n', '--params-file', '/a.yaml', '--params-file', '/b.yaml',
        '-p', 'kp:=2.0', '-p', 'on:=true', '-p', 'count:=3', '-p', 'mode:=step',
        '-p', "num_text:='1.5'", '-p', 'v:=[1.0, 2]']
    assert format_parameter_value(1e-5) == '1.0e-05' and format_parameter_value(3.0) == '3.0'
    assert format_parameter_value('') == "''" and format_parameter_value('true') == "'true'"
    for text, value in [('2.5', 2.5), ('3', 3), ('1e-4', 1e-4), ('true', True), ('step', 'step'),
                        ('[1, 2]', [1, 2]), ('', '')]:
        assert parse_parameter_value(text) == value
        assert parse_parameter_value(format_parameter_value(value)) == value


def test_set_options_parse():
    from elbow_control.cli import parse_set_options
    assert parse_set_options(['controller_node.kp=2', 'controller_node.antiwindup=none',
                              'fk_node.refinement_steps=1']) == {
        'controller_node': {'kp': 2, 'antiwindup': 'none'}, 'fk_node': {'refinement_steps': 1}}
    for bad in ('kp=2', 'controller_node.kp', '.kp=1'):
        with pytest.raises(ValueError):
            parse_set_options([bad])


# --------------------------------------------------------------------------------------
# launch file (launch/launch_ros are not installable here: tiny stubs in tmp_path)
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
                self.parameters, self.kwargs = list(parameters or []), kwargs
        ''',
}


@pytest.fixture
def launch_stubs(tmp_path, monkeypatch):
    root = tmp_path / 'stubs'
    for rel, text in _STUBS.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))
    monkeypatch.syspath_prepend(str(root))
    monkeypatch.setattr(sys, 'dont_write_bytecode', True)  # no __pycache__ next to the launch file
    yield
    for name in [m for m in sys.modules if m.split('.')[0] in ('launch', 'launch_ros')]:
        del sys.modules[name]


class _Context:
    def __init__(self, **values):
        self.launch_configurations = values


def test_launch_file_compiles(tmp_path):
    py_compile.compile(str(LAUNCH_FILE), cfile=str(tmp_path / 'elbow.launch.pyc'), doraise=True)


def test_launch_file_builds_the_graph(launch_stubs, fake_prefix, monkeypatch):
    monkeypatch.setenv('AMENT_PREFIX_PATH', fake_prefix['AMENT_PREFIX_PATH'])
    spec = importlib.util.spec_from_file_location('elbow_launch_under_test', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    ld = module.generate_launch_description()
    args = {e.name: e for e in ld.entities if type(e).__name__ == 'DeclareLaunchArgument'}
    assert {n: a.default_value for n, a in args.items()} == {
        'use_sim': 'true', 'profile': 'trapezoid', 'realtime': 'false', 'run_time': '0'}
    (opaque,) = [e for e in ld.entities if type(e).__name__ == 'OpaqueFunction']

    def evaluate(**overrides):
        values = {n: a.default_value for n, a in args.items()}
        values.update(overrides)
        return opaque.function(_Context(**values), *opaque.args, **opaque.kwargs)

    actions = evaluate()  # defaults: the four nodes, no timer
    nodes = [a for a in actions if type(a).__name__ == 'Node']
    assert len(nodes) == len(actions) == 4
    for node, spec in zip(nodes, elbow_graph()):
        assert (node.package, node.executable, node.name) == (spec.package, spec.executable, spec.name)
        assert node.parameters[:len(spec.params_files)] == list(spec.params_files)
        assert node.kwargs['output'] == 'screen'
        assert type(node.kwargs['on_exit']).__name__ == 'Shutdown'
    assert nodes[0].parameters[-1] == {'profile': 'trapezoid'}

    actions = evaluate(use_sim='false', profile='sine', run_time='12.5')
    nodes = [a for a in actions if type(a).__name__ == 'Node']
    assert [n.name for n in nodes] == ['reference_node', 'fk_node', 'controller_node']
    assert nodes[0].parameters[-1] == {'profile': 'sine'}
    (timer,) = [a for a in actions if type(a).__name__ == 'TimerAction']
    assert timer.period == 12.5 and [type(a).__name__ for a in timer.actions] == ['Shutdown']
    realtime_file = graph_mod.config_file('elbow_control', graph_mod.REALTIME_FILE)
    for plain, rt in zip(nodes, [a for a in evaluate(use_sim='false', realtime='true')
                                 if type(a).__name__ == 'Node']):
        files = [p for p in rt.parameters if isinstance(p, str)]
        assert files == [p for p in plain.parameters if isinstance(p, str)] + [realtime_file]
    with pytest.raises(ValueError):
        evaluate(realtime='maybe')
    with pytest.raises(ValueError):
        evaluate(run_time='-1')
    with pytest.raises(ValueError):
        evaluate(use_sim='maybe')


# --------------------------------------------------------------------------------------
# LaunchedGraph API
# --------------------------------------------------------------------------------------

def test_launched_graph_api(fake_prefix, monkeypatch, capsys):
    monkeypatch.setenv('AMENT_PREFIX_PATH', fake_prefix['AMENT_PREFIX_PATH'])
    with LaunchedGraph(colour=False, sigint_timeout=0.5, sigterm_timeout=2.0) as g:
        g.start(elbow_graph(use_sim=False, extra_parameters={'fk_node': {'gain': 2.5}}))
        g.start_process('driver', fake_node_cmd('driver', ignore_sigint=True))
        with pytest.raises(ValueError, match='already running'):
            g.start_process('driver', fake_node_cmd('driver'))
        for name in ('reference_node', 'fk_node', 'controller_node', 'driver'):
            g.wait_for_log(name, r': ready$', timeout=10)
        started = g.wait_for_log('fk_node', 'started', timeout=1)
        assert json.loads(started.split('params=', 1)[1]) == {'from_file': 'fk_node', 'gain': 2.5}
        first_pid, seen = g.process('fk_node').pid, len(g.logs('fk_node'))
        g.restart('fk_node')
        assert g.process('fk_node').pid != first_pid
        g.wait_for_log('fk_node', 'got SIGINT', timeout=5, since=seen)
        g.wait_for_log('fk_node', 'started', timeout=10, since=seen)  # the new one's line
        g.kill('controller_node', signal.SIGKILL)
        assert g.wait_exit('controller_node', 5) == -signal.SIGKILL
        codes = g.stop()
        assert not g.early_exits  # kill/restart/stop were all asked for
    assert codes['reference_node'] == 0 and codes['fk_node'] == 0
    assert codes['controller_node'] == -signal.SIGKILL
    assert codes['driver'] == -signal.SIGTERM  # ignored SIGINT: escalated after 0.5 s
    out = capsys.readouterr()
    assert '[reference_node] reference_node: started' in out.out  # stdout, prefixed
    assert '[driver] driver: ready' in out.err                    # stderr, prefixed
    assert 'sending SIGTERM' in out.err


def test_run_graph_reports_unclean_stop(capsys):
    g = LaunchedGraph(colour=False, sigint_timeout=0.3)
    code = run_graph([], run_time=1.0, graph=g,
                     extra=[('good', fake_node_cmd('good')),
                            ('stubborn', fake_node_cmd('stubborn', ignore_sigint=True))])
    assert code == 1
    err = capsys.readouterr().err
    assert 'stubborn did not stop cleanly (killed by SIGTERM)' in err and 'good did not' not in err


# --------------------------------------------------------------------------------------
# elbow launch / elbow run (real CLI, fake nodes)
# --------------------------------------------------------------------------------------

def test_elbow_launch_ctrl_c_stops_everything(fake_prefix, launcher_graph):
    g = launcher_graph
    g.start_process('launcher', ELBOW + ['launch'], env=fake_prefix)
    for name in ('reference_node', 'fk_node', 'controller_node', 'plant_sim_node'):
        g.wait_for_log('launcher', rf'^\[{name}\] {name}: ready$', timeout=15)
    pids = child_pids(g, 'launcher')
    assert len(pids) == 4
    g.kill('launcher', signal.SIGINT)
    assert g.wait_exit('launcher', 15) == 0, g.logs('launcher')
    logs = g.logs('launcher')
    for name in ('reference_node', 'fk_node', 'controller_node', 'plant_sim_node'):
        assert f'[{name}] {name}: got SIGINT' in logs
    params = started_params(g, 'launcher')
    assert params['reference_node']['profile'] == 'trapezoid'
    assert params['plant_sim_node']['files'][0].endswith('share/elbow_plant_sim/config/plant.yaml')
    assert params['plant_sim_node']['from_file'] == 'plant_sim_node'
    assert_gone(pids)


def test_elbow_launch_early_death_shuts_down_with_failure(fake_prefix, launcher_graph):
    g = launcher_graph
    g.start_process('launcher', ELBOW + ['launch', '--set', 'plant_sim_node.exit_after=0.3',
                                         '--set', 'plant_sim_node.exit_code=3'], env=fake_prefix)
    assert g.wait_exit('launcher', 20) == 1, g.logs('launcher')
    logs = '\n'.join(g.logs('launcher'))
    assert 'plant_sim_node exited early (exit code 3)' in logs
    assert 'failed: plant_sim_node' in logs
    for name in ('reference_node', 'fk_node', 'controller_node'):
        assert f'[{name}] {name}: got SIGINT' in logs
    assert_gone(child_pids(g, 'launcher'))


def test_elbow_launch_run_time_no_sim_profile_and_set(fake_prefix, launcher_graph):
    g = launcher_graph
    t0 = time.monotonic()
    g.start_process('launcher', ELBOW + ['launch', '--no-sim', '--profile', 'step', '--run-time', '1',
                                         '--set', 'controller_node.kp=2.5'], env=fake_prefix)
    assert g.wait_exit('launcher', 20) == 0, g.logs('launcher')
    assert time.monotonic() - t0 >= 1.0
    params = started_params(g, 'launcher')
    assert set(params) == {'reference_node', 'fk_node', 'controller_node'}  # no plant
    assert params['reference_node']['profile'] == 'step'
    assert params['controller_node']['kp'] == 2.5
    assert any('run time of 1 s over' in line for line in g.logs('launcher'))


def test_elbow_launch_keep_going(fake_prefix, launcher_graph):
    g = launcher_graph
    g.start_process('launcher', ELBOW + ['launch', '--keep-going', '--run-time', '1.5',
                                         '--set', 'fk_node.exit_after=0.2'], env=fake_prefix)
    assert g.wait_exit('launcher', 20) == 1
    logs = '\n'.join(g.logs('launcher'))
    assert 'fk_node exited early (exit code 0)' in logs and 'run time of 1.5 s over' in logs
    assert '[controller_node] controller_node: got SIGINT' in logs


def test_elbow_launch_usage_errors(fake_prefix):
    for args, message in ((['--set', 'nobody.x=1'], 'no node named nobody'),
                          (['--no-sim', '--set', 'plant_sim_node.x=1'], 'no node named plant_sim_node'),
                          (['--set', 'bad'], 'NODE.PARAM=VALUE')):
        r = subprocess.run(ELBOW + ['launch', *args], env=fake_prefix, capture_output=True, text=True,
                           timeout=20)
        assert r.returncode == 2 and message in r.stderr, r.stderr


def test_elbow_run(fake_prefix):
    r = subprocess.run(ELBOW + ['run', 'elbow_fk', 'fk_node', '--ros-args', '-r', '__node:=x',
                                '-p', 'exit_after:=0.01', '-p', 'exit_code:=4'],
                       env=fake_prefix, capture_output=True, text=True, timeout=20)
    assert r.returncode == 4 and 'x: started' in r.stdout and '"exit_code": 4' in r.stdout
    r = subprocess.run(ELBOW + ['run', 'elbow_fk', 'nope'], env=fake_prefix, capture_output=True,
                       text=True, timeout=20)
    assert r.returncode == 1 and "no executable 'nope'" in r.stderr and 'fk_node' in r.stderr
    r = subprocess.run(ELBOW + ['run', 'no_such_pkg', 'x'], capture_output=True, text=True, timeout=20)
    assert r.returncode == 1 and "package 'no_such_pkg' not found" in r.stderr


# --------------------------------------------------------------------------------------
# topic tools and recorder (rclpy)
# --------------------------------------------------------------------------------------

def test_topic_echo_list_hz_record(tmp_path):
    from elbow_control.recorder import read_mcap
    out = tmp_path / 'cli.mcap'
    with LaunchedGraph(echo=False) as g:
        g.start_process('talker', [sys.executable, str(FAKE_TALKER), '--ros-args',
                                   '-p', 'l1:=0.0123', '-p', 'l2:=0.04', '-p', 'rate_hz:=50.0'])
        g.wait_for_log('talker', 'talker: publishing', timeout=15)
        # the tools run side by side (each needs its own discovery)
        g.start_process('echo', ELBOW + ['topic', 'echo', 'piston_lengths', '--once', '--timeout', '15'])
        g.start_process('list', ELBOW + ['topic', 'list', '--wait', '4'])
        g.start_process('hz', ELBOW + ['topic', 'hz', '/piston_lengths', '--duration', '3.5',
                                       '--timeout', '15'])
        # --duration runs from the recorder's start, discovery included (up to ~3 s here, and
        # more on a loaded machine: 3 s once recorded nothing), so it gets 8 s
        g.start_process('record', ELBOW + ['record', str(out), 'piston_lengths', '--duration', '8'])
        for name in ('echo', 'list', 'hz', 'record'):
            assert g.wait_exit(name, 25) == 0, (name, g.logs(name))
        echo = g.logs('echo')
    text = '\n'.join(echo)
    assert 'header:' in echo and '  stamp:' in echo and "  frame_id: 'fake'" in echo
    assert re.search(r'^    sec: \d+$', text, re.M) and re.search(r'^    nanosec: \d+$', text, re.M)
    assert 'l1: 0.012300 m  (12.300 mm)' in echo and 'l2: 0.040000 m  (40.000 mm)' in echo
    assert echo[-1] == '---' and echo.count('---') == 1
    assert any(re.match(r'^/piston_lengths +\[elbow_msgs/msg/PistonLengths\] +1 pub', line)
               for line in g.logs('list')), g.logs('list')
    rates = [float(m.group(1)) for line in g.logs('hz') for m in [re.match(r'average rate: ([\d.]+)', line)]
             if m]
    assert rates and 25.0 < rates[-1] < 75.0, g.logs('hz')
    recorded = read_mcap(out)['/piston_lengths']
    assert len(recorded) >= 5 and all((m.l1, m.l2) == (0.0123, 0.04) for _, m in recorded)


def test_cli_tools_join_with_the_nodes_dds_profile(monkeypatch):
    """`elbow` tools set the nodes' Fast DDS profile for themselves (node_tools.use_dds_profile),
    so they offer no shared-memory port a node would write into: stopped there (Ctrl-Z on
    an echo), such a reader could block a node's publish() (docs/safety.md, Faults)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent / 'fixtures'))
    import fault_harness as fh

    monkeypatch.delenv('FASTDDS_DEFAULT_PROFILES_FILE', raising=False)
    with LaunchedGraph(echo=False, env=dict(os.environ)) as g:
        g.start_process('echo', ELBOW + ['topic', 'echo', 'no_such_topic', '--timeout', '20'])
        g.wait_for_log('echo', 'waiting for /no_such_topic to appear', timeout=20)  # its node exists
        threads = fh.dds_receive_threads(g.process('echo').pid)
    assert any(n.startswith('dds.udp.') for n in threads), threads
    assert not any(n.startswith('dds.shm.') for n in threads), threads


def test_format_message_units_and_constants():
    from elbow_control.cli import format_message, rate_statistics
    from elbow_msgs.msg import ControllerState, ElbowAngles
    text = format_message(ElbowAngles(theta=0.6981317007977318, phi=0.0))
    assert 'theta: 0.6981 rad  (40.00 deg)\n' in text and 'phi: 0.0000 rad  (0.00 deg)\n' in text
    state = ControllerState(mode=ControllerState.MODE_RUNNING)
    state.error[:] = [0.001, -0.002]
    state.saturated[:] = [True, False]
    text = format_message(state)
    assert 'mode: 1  (MODE_RUNNING)\n' in text
    assert 'error: [0.001000, -0.002000] m  ([1.000, -2.000] mm)\n' in text
    assert 'p_term: [0.0, 0.0]\n' in text and 'saturated: [true, false]\n' in text
    assert 'deg' not in format_message(ElbowAngles(theta=1.0), units=False)
    stats = rate_statistics([0.0, 0.1, 0.2, 0.4])
    assert stats['n'] == 3 and abs(stats['rate'] - 7.5) < 1e-9 and abs(stats['max'] - 0.2) < 1e-12


def test_mcap_recorder_round_trip(tmp_path):
    import rclpy
    from elbow_msgs.msg import ControllerState, PistonLengths
    from mcap.reader import make_reader
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from elbow_control.recorder import McapRecorder, message_definition, read_mcap, SEPARATOR

    path = tmp_path / 'round_trip.mcap'
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        pub_node = rclpy.create_node('recorder_test_pub', context=context)
        rec_node = rclpy.create_node('recorder_test_rec', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(pub_node)
        executor.add_node(rec_node)
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        pub = pub_node.create_publisher(PistonLengths, 'rec_test_lengths', qos)
        pub_state = pub_node.create_publisher(ControllerState, 'rec_test_state', qos)
        recorder = McapRecorder(rec_node, ['rec_test_lengths', '/rec_test_state'], path)

        def spin_until(cond, timeout):
            deadline = time.monotonic() + timeout
            while not cond():
                assert time.monotonic() < deadline, 'timed out'
                executor.spin_once(timeout_sec=0.05)
        spin_until(lambda: pub.get_subscription_count() > 0 and pub_state.get_subscription_count() > 0,
                   10)
        sent = []
        for i in range(50):
            msg = PistonLengths(l1=i * 1e-3, l2=-i * 1e-4)
            msg.header.stamp.sec, msg.header.stamp.nanosec = 100 + i, 7 * i
            msg.header.frame_id = f'f{i}'
            pub.publish(msg)
            sent.append(msg)
        state = ControllerState(mode=ControllerState.MODE_ESTOP, reference_theta=0.25)
        state.duty[:] = [0.5, -1.0]
        state.saturated[:] = [False, True]
        pub_state.publish(state)
        spin_until(lambda: recorder.message_counts.get('/rec_test_lengths') == 50
                   and recorder.message_counts.get('/rec_test_state') == 1, 10)
        recorder.close()
        recorder.close()  # idempotent
    finally:
        rclpy.try_shutdown(context=context)

    data = read_mcap(path)
    assert [m for _, m in data['/rec_test_lengths']] == sent
    assert [m for _, m in data['/rec_test_state']] == [state]
    times = [t for t, _ in data['/rec_test_lengths']]
    assert times == sorted(times) and abs(times[0] * 1e-9 - time.time()) < 60
    with open(path, 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
    assert header.profile == 'ros2'
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {'elbow_msgs/msg/PistonLengths', 'elbow_msgs/msg/ControllerState'}
    for schema in schemas.values():
        assert schema.encoding == 'ros2msg'
    for channel in summary.channels.values():
        assert channel.message_encoding == 'cdr'
        assert 'reliability: 1' in channel.metadata['offered_qos_profiles']
        assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
    assert summary.statistics.message_count == 51
    text = schemas['elbow_msgs/msg/PistonLengths'].data.decode()
    assert text == message_definition('elbow_msgs/msg/PistonLengths')
    parts = text.split('\n' + SEPARATOR + '\n')
    assert [p.split('\n', 1)[0] for p in parts[1:]] == ['MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    assert parts[0].startswith('# Elongations of the two hydraulic pistons') and 'float64 l1' in parts[0]
    assert 'builtin_interfaces/Time stamp' in parts[1] and 'int32 sec' in parts[2]


def test_definition_fallback_matches_msg_files():
    """The fallback (from the class) has the same fields and types as each installed .msg."""
    from elbow_control.recorder import _definition_text, definition_from_class, import_message_type

    def fields(text):
        out = []
        for line in text.splitlines():
            line = line.split('#', 1)[0].strip()
            if line and '=' not in line:
                kind, name = line.split()[:2]
                out.append((kind.split('/')[-1], name))  # 'pkg/Type' and 'Type' alike
        return out
    for t in ('elbow_msgs/msg/ControllerState', 'elbow_msgs/msg/PistonLengths', 'std_msgs/msg/Header',
              'builtin_interfaces/msg/Time', 'diagnostic_msgs/msg/DiagnosticArray'):
        text, from_file = _definition_text(t)
        assert from_file, f'{t}: .msg not installed in share/'
        assert fields(definition_from_class(import_message_type(t))) == fields(text), t
