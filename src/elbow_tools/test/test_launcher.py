"""The process manager (elbow_tools.launcher) and ``elbow launch`` / ``elbow run`` on fake
nodes: fixtures/fake_node.py (no rclpy, ~50 ms to start, behaviour set by its parameters)
installed under the graph's package and executable names in a throw-away ament prefix, so
the real code paths (elbow_graph, the generated overrides file, -p) run on them. Every wait
is on a condition and bounded; nothing is judged against a clock."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from elbow_bringup import graph as graph_mod
from elbow_bringup.graph import elbow_graph
from elbow_common.parameter_files import format_parameter_value
from elbow_tools.launcher import LaunchedGraph, describe_returncode, find_executable, run_graph
from process_helpers import ELBOW, FAKE_NODE, kill_leftovers, pids_gone

GRAPH_NAMES = graph_mod.NODE_NAMES  # every process of the default graph


@pytest.fixture
def fake_prefix(tmp_path):
    """An ament prefix holding the graph's packages with fake_node.py as every executable
    (the container too) and elbow_bringup's real-time files; the env for children."""
    prefix = tmp_path / 'prefix'
    index = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
    index.mkdir(parents=True)
    executables = [(n.package, n.executable) for n in graph_mod.NODES] + [('elbow_bringup', graph_mod.CONTAINER)]
    for package, executable in executables:
        (index / package).touch()
        exe = prefix / 'lib' / package / executable
        exe.parent.mkdir(parents=True, exist_ok=True)
        exe.write_text(f'#!{sys.executable}\nimport runpy\n'
                       f'runpy.run_path({str(FAKE_NODE)!r}, run_name="__main__", '
                       f'init_globals={{"DEFAULT_NAME": {executable!r}}})\n')
        exe.chmod(0o755)
    config = prefix / 'share' / 'elbow_bringup' / 'config'
    config.mkdir(parents=True)
    for deployment in graph_mod.DEPLOYMENTS:
        shutil.copy(graph_mod.realtime_file(deployment), config)
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = f'{prefix}:{env.get("AMENT_PREFIX_PATH", "")}'
    return env


def started(lines) -> dict[str, dict]:
    """{name: {'nodes', 'files', 'params'}} from fake nodes' 'started' lines (prefixed or not)."""
    out = {}
    for line in lines:
        m = re.search(r'(\w+): started pid=\d+ nodes=(.*) files=(.*) params=(.*)$', line)
        if m:
            out[m.group(1)] = {'nodes': json.loads(m.group(2)), 'files': json.loads(m.group(3)),
                               'params': json.loads(m.group(4))}
    return out


def child_pids(lines) -> list[int]:
    return [int(m.group(1)) for line in lines
            for m in [re.search(r'\[elbow launch\] started \w+ \(pid (\d+)\)', line)] if m]


def fake_node_cmd(name: str, **params) -> list[str]:
    argv = [sys.executable, str(FAKE_NODE), '--ros-args', '-r', f'__node:={name}']
    for k, v in params.items():
        argv += ['-p', f'{k}:={format_parameter_value(v)}']
    return argv


@pytest.fixture
def launcher_graph():
    """A LaunchedGraph that runs `elbow launch` processes; kills any grandchild a failed
    test would leave behind (by pid: only those it started)."""
    g = LaunchedGraph(echo=False, sigint_timeout=10.0)
    yield g
    leftovers = [pid for name in g.names for pid in child_pids(g.logs(name))]
    g.stop()
    kill_leftovers(leftovers)


# --------------------------------------------------------------------------------------
# LaunchedGraph
# --------------------------------------------------------------------------------------

def test_launched_graph_api(fake_prefix, monkeypatch, capsys):
    monkeypatch.setenv('AMENT_PREFIX_PATH', fake_prefix['AMENT_PREFIX_PATH'])
    # grace periods far beyond what a fake node takes to obey: only the driver that
    # ignores SIGINT is escalated, however loaded the machine
    with LaunchedGraph(colour=False, sigint_timeout=5.0, sigterm_timeout=10.0) as g:
        g.start(elbow_graph(use_sim=False, deployment='processes', parameters={'fk_node': {'gain': 2.5}}))
        g.start_process('driver', fake_node_cmd('driver', ignore_sigint=True))
        with pytest.raises(ValueError, match='already running'):
            g.start_process('driver', fake_node_cmd('driver'))
        for name in ('reference_node', 'fk_node', 'controller_node', 'driver'):
            g.wait_for_log(name, r': ready$', timeout=60)  # stderr
            g.wait_for_log(name, r': started ', timeout=60)  # stdout: its own pipe, own order
        got = started(line for n in ('reference_node', 'fk_node', 'controller_node') for line in g.logs(n))
        # the overrides are one generated file, given to every process, a section per node
        files = {tuple(v['files']) for v in got.values()}
        assert len(files) == 1 and len(next(iter(files))) == 1
        overrides = Path(next(iter(files))[0])
        assert yaml.safe_load(overrides.read_text()) == {'/**/fk_node': {'ros__parameters': {'gain': 2.5}}}
        assert got['fk_node']['params'] == {'gain': 2.5} and got['reference_node']['params'] == {}
        first_pid, seen = g.process('fk_node').pid, len(g.logs('fk_node'))
        g.restart('fk_node')
        assert g.process('fk_node').pid != first_pid
        g.wait_for_log('fk_node', 'got SIGINT', timeout=60, since=seen)
        g.wait_for_log('fk_node', 'started', timeout=60, since=seen)  # the new one's line
        g.kill('controller_node', signal.SIGKILL)
        assert g.wait_exit('controller_node', 60) == -signal.SIGKILL
        codes = g.stop()
        assert not g.early_exits  # kill/restart/stop were all asked for
        assert not overrides.exists()  # removed with the graph
    assert codes['reference_node'] == 0 and codes['fk_node'] == 0
    assert codes['controller_node'] == -signal.SIGKILL
    assert codes['driver'] == -signal.SIGTERM  # ignored SIGINT: escalated after the grace period
    out = capsys.readouterr()
    assert '[reference_node] reference_node: started' in out.out  # stdout, prefixed
    assert '[driver] driver: ready' in out.err                    # stderr, prefixed
    assert 'sending SIGTERM' in out.err


def test_start_runs_each_spec_under_a_prefix(fake_prefix, monkeypatch):
    """start(specs, prefix=...): each spec's whole command line (overrides file included)
    runs under the prefix; here a shell that says what it got and execs it, as
    ``ip netns exec`` does, so the node keeps the pid the stop sequence signals."""
    monkeypatch.setenv('AMENT_PREFIX_PATH', fake_prefix['AMENT_PREFIX_PATH'])
    wrapper = ['sh', '-c', 'echo "prefixed: $*"; exec "$@"', 'wrapper']
    specs = {s.name: s for s in elbow_graph(use_sim=False, deployment='processes',
                                               parameters={'fk_node': {'gain': 2.5}})}
    with LaunchedGraph(echo=False) as g:
        g.start([specs['fk_node']], prefix=wrapper)
        g.start([specs['controller_node']])
        line = g.wait_for_log('fk_node', r'^prefixed: ', timeout=60)
        node_line = g.wait_for_log('fk_node', r': started ', timeout=60)
        g.wait_for_log('controller_node', r': started ', timeout=60)
        argv = line.split()[1:]
        assert argv[:5] == [find_executable('elbow_fk', 'fk_node'), '--ros-args', '-r',
                            '__node:=fk_node', '--params-file']
        got = started([node_line])['fk_node']
        assert got['files'] == argv[5:] and got['params'] == {'gain': 2.5}
        assert f'pid={g.process("fk_node").pid} ' in node_line  # exec'd: the pid we signal
        assert not [ln for ln in g.logs('controller_node') if ln.startswith('prefixed')]
        codes = g.stop()
    assert codes == {'fk_node': 0, 'controller_node': 0}  # both obeyed the SIGINT
    assert not g.early_exits


def test_an_early_exit_is_reported_and_a_missing_executable_named(fake_prefix, monkeypatch):
    monkeypatch.setenv('AMENT_PREFIX_PATH', fake_prefix['AMENT_PREFIX_PATH'])
    with LaunchedGraph(echo=False) as g:
        g.start_process('quitter', fake_node_cmd('quitter', exit_after=0.05, exit_code=3))
        assert g.wait_exit('quitter', 60) == 3
        assert g.changed.wait(60) and g.early_exits == {'quitter': 3}
        # what a caller that does not echo the output (elbow bench) tells the user: the
        # status and the last line the child printed (where a refused start says why)
        assert g.describe_early_exits() == 'quitter (exit code 3; last line: quitter: exiting with 3)'
        with pytest.raises(TimeoutError, match='ended'):
            g.wait_for_log('quitter', 'never printed', timeout=60)
    assert describe_returncode(3) == 'exit code 3' and describe_returncode(-9) == 'killed by SIGKILL'
    with pytest.raises(LookupError, match="no executable 'nope' in package 'elbow_fk'.*fk_node"):
        find_executable('elbow_fk', 'nope')


def wrapper_cmd(name: str, *, exit_at_once: bool = False) -> list[str]:
    """A shell that starts a fake node in the background and waits for it (or exits)."""
    return ['sh', '-c', f'{sys.executable} {FAKE_NODE} --ros-args -r __node:={name} &'
            + ('' if exit_at_once else ' wait')]


def inner_pid(graph, name: str, inner: str) -> int:
    line = graph.wait_for_log(name, rf'{inner}: started pid=\d+', timeout=60)
    return int(re.search(r'pid=(\d+)', line).group(1))


def test_group_signals_reach_a_wrappers_children():
    """group=True: the stop sequence goes to the process group, so the node a wrapper
    script started stops with it; without it, only the wrapper is signalled."""
    started_pids = []
    try:
        with LaunchedGraph(echo=False, sigint_timeout=10.0) as g:
            g.start_process('grouped', wrapper_cmd('inner_grouped'), group=True)
            g.start_process('plain', wrapper_cmd('inner_plain'))
            grouped, plain = inner_pid(g, 'grouped', 'inner_grouped'), inner_pid(g, 'plain', 'inner_plain')
            started_pids += [grouped, plain]
            g.stop()
            assert 'inner_grouped: got SIGINT' in g.logs('grouped')
        assert pids_gone([grouped]) == []
        assert pids_gone([plain], timeout=0.5) == [plain]  # the wrapper went, its child did not
    finally:
        kill_leftovers(started_pids)


def test_a_group_outlives_its_leader_until_stopped():
    """A wrapper that exits at once leaves its node running: the group still counts as
    running (its leader kept unreaped, so its id stays ours) and stop() ends the node."""
    started_pids = []
    try:
        with LaunchedGraph(echo=False) as g:
            g.start_process('wrapper', wrapper_cmd('inner', exit_at_once=True), group=True)
            started_pids.append(inner_pid(g, 'wrapper', 'inner'))
            assert g.wait_exit('wrapper', 60) == 0  # the shell itself is done
            assert g.running() == ['wrapper']  # ... its node is not
            codes = g.stop()
        assert codes == {'wrapper': 0}
        assert pids_gone(started_pids) == []
    finally:
        kill_leftovers(started_pids)


def test_run_graph_reports_unclean_stop(capsys):
    """SIGTERM to the launcher (once both children are ready) stops them: the one that
    ignores SIGINT is escalated and reported."""
    g = LaunchedGraph(colour=False, sigint_timeout=5.0)  # ample for 'good', never enough for 'stubborn'

    def terminate_when_ready():
        for name in ('good', 'stubborn'):
            while name not in g.names:
                time.sleep(0.01)
            g.wait_for_log(name, ': ready$', timeout=60)
        os.kill(os.getpid(), signal.SIGTERM)  # what a service manager would send run_graph
    helper = threading.Thread(target=terminate_when_ready, daemon=True)
    helper.start()
    code = run_graph([], graph=g, extra=[('good', fake_node_cmd('good')),
                                         ('stubborn', fake_node_cmd('stubborn', ignore_sigint=True))])
    helper.join(timeout=60)
    assert code == 1
    err = capsys.readouterr().err
    assert 'stubborn did not stop cleanly (killed by SIGTERM)' in err and 'good did not' not in err


# --------------------------------------------------------------------------------------
# elbow launch / elbow run (the real CLI on fake nodes)
# --------------------------------------------------------------------------------------

def test_elbow_launch_ctrl_c_stops_everything(fake_prefix, launcher_graph):
    g = launcher_graph
    g.start_process('launcher', ELBOW + ['launch', '--deployment', 'processes'], env=fake_prefix)
    for name in GRAPH_NAMES:
        g.wait_for_log('launcher', rf'^\[{name}\] {name}: ready$', timeout=60)
    pids = child_pids(g.logs('launcher'))
    assert len(pids) == len(GRAPH_NAMES)
    g.kill('launcher', signal.SIGINT)
    assert g.wait_exit('launcher', 120) == 0, g.logs('launcher')
    logs = g.logs('launcher')
    for name in GRAPH_NAMES:
        assert f'[{name}] {name}: got SIGINT' in logs
    got = started(logs)
    assert set(got) == set(GRAPH_NAMES)
    assert all(v['files'] == [] and v['params'] == {} for v in got.values())  # nothing to override
    assert pids_gone(pids) == []


def test_elbow_launch_early_death_shuts_down_with_failure(fake_prefix, launcher_graph):
    g = launcher_graph
    # the plant quits 3 s after its start: the others are up by then (they started first)
    g.start_process('launcher', ELBOW + ['launch', '--deployment', 'processes',
                                         '--set', 'plant_sim_node.exit_after=3',
                                         '--set', 'plant_sim_node.exit_code=3'], env=fake_prefix)
    assert g.wait_exit('launcher', 120) == 1, g.logs('launcher')
    logs = '\n'.join(g.logs('launcher'))
    assert 'plant_sim_node exited early (exit code 3)' in logs
    assert 'failed: plant_sim_node' in logs
    for name in ('reference_node', 'fk_node', 'controller_node'):
        assert f'[{name}] {name}: got SIGINT' in logs
    assert pids_gone(child_pids(g.logs('launcher'))) == []


def test_elbow_launch_run_time_no_sim_profile_and_set(fake_prefix, launcher_graph):
    g = launcher_graph
    g.start_process('launcher', ELBOW + ['launch', '--deployment', 'processes', '--no-sim',
                                         '--profile', 'step', '--run-time', '5',
                                         '--set', 'controller_node.kp=2.5'], env=fake_prefix)
    assert g.wait_exit('launcher', 120) == 0, g.logs('launcher')
    got = started(g.logs('launcher'))
    assert set(got) == {'reference_node', 'fk_node', 'controller_node', 'elbow_visualizer'}  # no plant
    assert got['reference_node']['params'] == {'profile': 'step'}
    assert got['controller_node']['params'] == {'kp': 2.5}
    assert len({tuple(v['files']) for v in got.values()}) == 1  # one overrides file for all
    assert any('run time of 5 s over' in line for line in g.logs('launcher'))


def test_elbow_launch_default_is_one_process_for_the_loop(fake_prefix, launcher_graph):
    """No --deployment: the shipped one (single_process), the four loop nodes in one
    elbow_container, the visualizer apart."""
    g = launcher_graph
    g.start_process('launcher', ELBOW + ['launch', '--run-time', '3'], env=fake_prefix)
    assert g.wait_exit('launcher', 120) == 0, g.logs('launcher')
    got = started(g.logs('launcher'))
    assert graph_mod.DEFAULT_DEPLOYMENT == 'single_process'
    assert set(got) == {graph_mod.CONTAINER, 'elbow_visualizer'}
    assert got[graph_mod.CONTAINER]['nodes'] == list(graph_mod.LOOP_NODE_NAMES)


def test_elbow_launch_container_deployment(fake_prefix, launcher_graph):
    """--deployment container: one elbow_container process holding reference, fk and
    controller (their names as arguments, no __node remap), the plant in its own; the
    container's process parameters and the nodes' overrides in the one generated file."""
    g = launcher_graph
    g.start_process('launcher', ELBOW + ['launch', '--deployment', 'container', '--realtime',
                                         '--set', 'elbow_container.executor=single_threaded',
                                         '--set', 'fk_node.refinement_steps=2'], env=fake_prefix)
    for name in (graph_mod.CONTAINER, 'plant_sim_node', 'elbow_visualizer'):
        g.wait_for_log('launcher', rf'^\[{name}\] {name}: ready$', timeout=60)
        g.wait_for_log('launcher', rf'^\[{name}\] {name}: started ', timeout=60)
    got = started(g.logs('launcher'))
    assert set(got) == {graph_mod.CONTAINER, 'plant_sim_node', 'elbow_visualizer'}
    container = got[graph_mod.CONTAINER]
    assert container['nodes'] == ['reference_node', 'fk_node', 'controller_node']
    realtime, overrides = container['files']
    assert realtime.endswith('realtime_container.yaml')
    assert got['plant_sim_node']['files'] == got['elbow_visualizer']['files'] == [realtime, overrides]
    assert container['params'] == {**yaml.safe_load(Path(realtime).read_text())['/**/elbow_container']['ros__parameters'],
                                   'executor': 'single_threaded'}
    assert yaml.safe_load(Path(overrides).read_text())['/**/fk_node'] == {'ros__parameters': {'refinement_steps': 2}}
    g.kill('launcher', signal.SIGINT)
    assert g.wait_exit('launcher', 120) == 0, g.logs('launcher')


def test_elbow_launch_keep_going(fake_prefix, launcher_graph):
    g = launcher_graph
    g.start_process('launcher', ELBOW + ['launch', '--deployment', 'processes', '--keep-going',
                                         '--run-time', '5',
                                         '--set', 'fk_node.exit_after=0.2'], env=fake_prefix)
    assert g.wait_exit('launcher', 120) == 1
    logs = '\n'.join(g.logs('launcher'))
    assert 'fk_node exited early (exit code 0)' in logs and 'run time of 5 s over' in logs
    assert '[controller_node] controller_node: got SIGINT' in logs


def test_elbow_launch_usage_errors(fake_prefix):
    for args, message in ((['--set', 'nobody.x=1'], 'no node named nobody'),
                          (['--no-sim', '--set', 'plant_sim_node.x=1'], 'no node named plant_sim_node'),
                          (['--deployment', 'processes', '--set', 'elbow_container.executor=events'],
                           'no node named elbow_container'),
                          (['--run-time', '-1'], 'must be >= 0'),
                          (['--set', 'bad'], 'NODE.PARAM=VALUE')):
        r = subprocess.run(ELBOW + ['launch', *args], env=fake_prefix, capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 2 and message in r.stderr, (args, r.stderr)
        assert 'Traceback' not in r.stderr


def test_elbow_run(fake_prefix):
    r = subprocess.run(ELBOW + ['run', 'elbow_fk', 'fk_node', '--ros-args', '-r', '__node:=x',
                                '-p', 'exit_after:=0.01', '-p', 'exit_code:=4'],
                       env=fake_prefix, capture_output=True, text=True, timeout=60)
    assert r.returncode == 4 and 'x: started' in r.stdout and '"exit_code": 4' in r.stdout
    r = subprocess.run(ELBOW + ['run', 'elbow_fk'], env=fake_prefix, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and r.stdout.split() == ['elbow_fk', 'fk_node']
    r = subprocess.run(ELBOW + ['run', 'elbow_fk', 'nope'], env=fake_prefix, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 1 and "no executable 'nope'" in r.stderr and 'fk_node' in r.stderr
    r = subprocess.run(ELBOW + ['run', 'no_such_pkg', 'x'], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "package 'no_such_pkg' not found" in r.stderr
