"""The elbow graph: which nodes run, in which processes, with which parameters.

This is the one description of the graph. ``launch/elbow.launch.py`` turns it into
launch_ros ``Node`` actions for ``ros2 launch``; ``elbow launch`` (elbow_tools) starts the
same processes on the pip-installed stack; the main job, the benchmark and the tests
start it through elbow_tools' process manager. Pure Python: no rclpy, no launch (only
ament_index_python, to find installed files).

    reference_node --reference_angles--> controller_node --duty_cycles--> plant_sim_node
                                              ^                                 |
                                              +---elbow_angles-- fk_node <--piston_lengths
                                                                    |
    elbow_visualizer (display, outside the loop) <--joint_states----+  --elbow_markers--> RViz

Deployments (``DEPLOYMENTS``):

* ``processes``: every node its own process (``ros2 run`` of each);
* ``container``: reference, fk and controller in one process (``elbow_container``), the
  plant or driver in its own: a dead control process leaves the driver's command timeout
  to close the valves;
* ``single_process``: every node this graph starts in one container: the four with the
  simulator; with a hardware driver (``use_sim=False``) the driver is not the graph's and
  stays its own process, so this is then the same as ``container``.

Every process gets the same parameter files: the user's and, if ``realtime``, the
scheduling file of its deployment; overrides (``parameters``) are one generated file with
a section per node (``overrides_yaml``), so a container and separate processes take them
the same way.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace

import yaml
from ament_index_python.packages import get_package_share_directory
from elbow_msgs.msg import Topics

from elbow_control.references import PROFILE_KINDS as PROFILES
from elbow_control.references import reference_params

#: when reference_node starts its profile (its parameter 'start'), and its declared default
_START = next(p for p in reference_params() if p.name == 'start')
REFERENCE_STARTS, REFERENCE_START_DEFAULT = _START.choices, _START.default


# Roles: what a node does in the loop (a hardware driver takes the 'plant' role).
REFERENCE, FK, CONTROLLER, PLANT = 'reference', 'fk', 'controller', 'plant'
DISPLAY = 'display'  # outside the loop: markers for RViz / Foxglove
DEPLOYMENTS = ('processes', 'container', 'single_process')
#: the shipped deployment: with the simulator, one process for the whole loop (the fastest:
#: docs/performance.md, Deployments); with a hardware driver that is the same as 'container'
DEFAULT_DEPLOYMENT = 'single_process'
CONTAINER = 'elbow_container'

# Every topic of the graph and its type, as 'pkg/msg/Type' (the form the ROS graph reports).
TOPIC_TYPES: dict[str, str] = {
    Topics.PISTON_LENGTHS: 'elbow_msgs/msg/PistonLengths',
    Topics.MEASURED_ANGLES: 'elbow_msgs/msg/ElbowAngles',
    Topics.REFERENCE_ANGLES: 'elbow_msgs/msg/ElbowAngles',
    Topics.DUTY_CYCLES: 'elbow_msgs/msg/DutyCycles',
    Topics.CONTROLLER_STATE: 'elbow_msgs/msg/ControllerState',
    Topics.JOINT_STATES: 'sensor_msgs/msg/JointState',
    Topics.MARKERS: 'visualization_msgs/msg/MarkerArray',
}


@dataclass(frozen=True)
class NodeSpec:
    """One node: its name, where its class lives, its role and topics (so tools can wait
    on the graph)."""

    name: str
    package: str
    executable: str
    role: str
    publishes: tuple[str, ...] = ()
    subscribes: tuple[str, ...] = ()


# name, package, executable, role, publishes, subscribes -- in start order
NODES = (
    NodeSpec('reference_node', 'elbow_control', 'reference_node', REFERENCE,
             (Topics.REFERENCE_ANGLES,), ()),
    NodeSpec('fk_node', 'elbow_fk', 'fk_node', FK, (Topics.MEASURED_ANGLES, Topics.JOINT_STATES),
             (Topics.PISTON_LENGTHS,)),
    NodeSpec('controller_node', 'elbow_control', 'controller_node', CONTROLLER,
             (Topics.DUTY_CYCLES, Topics.CONTROLLER_STATE),
             (Topics.REFERENCE_ANGLES, Topics.MEASURED_ANGLES)),
    NodeSpec('plant_sim_node', 'elbow_plant_sim', 'plant_sim_node', PLANT,
             (Topics.PISTON_LENGTHS,), (Topics.DUTY_CYCLES,)),
    NodeSpec('elbow_visualizer', 'elbow_description', 'elbow_visualizer', DISPLAY,
             (Topics.MARKERS,), (Topics.JOINT_STATES, Topics.CONTROLLER_STATE)),
)
NODE_NAMES = tuple(n.name for n in NODES)
LOOP_NODE_NAMES = tuple(n.name for n in NODES if n.role != DISPLAY)


@dataclass(frozen=True)
class ProcessSpec:
    """One process of the graph: an executable of a package holding ``nodes``.

    Its command line is what launch_ros builds: ``<exe> [arguments] --ros-args
    [-r __node:=<name>] [-r __ns:=<ns>] [-r from:=to ...] --params-file F ...``. A container
    takes the names of its nodes as ``arguments`` and gets no ``__node`` remap (it would
    rename every node in it). ``remaps`` are (from, to) pairs, e.g. to put a relay
    between two nodes.
    """

    name: str
    package: str
    executable: str
    nodes: tuple[NodeSpec, ...]
    arguments: tuple[str, ...] = ()
    params_files: tuple[str, ...] = ()
    namespace: str = ''
    remaps: tuple[tuple[str, str], ...] = ()
    parameters: dict = field(default_factory=dict, hash=False)  # node -> {param: value}

    @property
    def composed(self) -> bool:
        return self.executable == CONTAINER

    @property
    def roles(self) -> tuple[str, ...]:
        return tuple(n.role for n in self.nodes)

    @property
    def publishes(self) -> tuple[str, ...]:
        return tuple(t for n in self.nodes for t in n.publishes)

    @property
    def subscribes(self) -> tuple[str, ...]:
        return tuple(t for n in self.nodes for t in n.subscribes)

    def with_files(self, *paths: str) -> 'ProcessSpec':
        return replace(self, params_files=self.params_files + tuple(paths))

    def with_remaps(self, *pairs: tuple[str, str]) -> 'ProcessSpec':
        return replace(self, remaps=self.remaps + tuple(pairs))

    def ros_arguments(self) -> list[str]:
        args = [*self.arguments, '--ros-args']
        if not self.composed:
            args += ['-r', f'__node:={self.name}']
        if self.namespace:
            args += ['-r', f'__ns:={namespace_of(self.namespace)}']
        for source, target in self.remaps:
            args += ['-r', f'{source}:={target}']
        for path in self.params_files:
            args += ['--params-file', path]
        return args


def namespace_of(text: str) -> str:
    """'arm1' or '/arm1/' -> '/arm1'; '' -> ''."""
    text = text.strip().strip('/')
    return '/' + text if text else ''


def share_file(package: str, *parts: str) -> str:
    """Absolute path of ``share/<package>/<parts...>``; FileNotFoundError if absent."""
    path = os.path.join(get_package_share_directory(package), *parts)
    if not os.path.isfile(path):
        raise FileNotFoundError(f'{path} is missing (is {package} built and installed?)')
    return path


def realtime_file(deployment: str) -> str:
    """The scheduling file of a deployment (elbow_bringup/config)."""
    name = 'realtime.yaml' if deployment == 'processes' else f'realtime_{deployment}.yaml'
    return share_file('elbow_bringup', 'config', name)


def elbow_graph(use_sim: bool = True, profile: str = 'trapezoid',
                parameters: dict[str, dict] | None = None, realtime: bool = False,
                deployment: str = DEFAULT_DEPLOYMENT, namespace: str = '',
                params_files: tuple[str, ...] = (), visualize: bool = True) -> list[ProcessSpec]:
    """The processes of the elbow loop, in start order.

    ``use_sim=False`` leaves ``plant_sim_node`` out so a hardware driver (started
    separately) publishes ``piston_lengths`` and takes ``duty_cycles``. ``profile`` sets
    reference_node's profile; ``parameters`` maps node name (or ``elbow_container``, for the
    process parameters of a container) -> {parameter: value}, applied after
    ``params_files`` (naming a node that is not in this graph is a ValueError);
    ``realtime`` adds the deployment's scheduling file; ``namespace`` moves the whole graph;
    ``visualize=False`` leaves ``elbow_visualizer`` out.
    """
    if deployment not in DEPLOYMENTS:
        raise ValueError(f'deployment {deployment!r}: expected one of {", ".join(DEPLOYMENTS)}')
    if profile not in PROFILES:
        raise ValueError(f'profile {profile!r}: expected one of {", ".join(PROFILES)}')
    nodes = [n for n in NODES if (use_sim or n.role != PLANT) and (visualize or n.role != DISPLAY)]
    loop = [n for n in nodes if n.role != DISPLAY]
    if deployment == 'processes':
        groups = [(n,) for n in loop]
    elif deployment == 'container':
        groups = [tuple(n for n in loop if n.role != PLANT)] + [(n,) for n in loop if n.role == PLANT]
    else:
        groups = [tuple(loop)]
    groups += [(n,) for n in nodes if n.role == DISPLAY]
    composed = any(len(g) > 1 for g in groups)
    overrides = {n: dict(v) for n, v in (parameters or {}).items()}
    known = [n.name for n in nodes] + ([CONTAINER] if composed else [])
    unknown = sorted(set(overrides) - set(known))
    if unknown:
        raise ValueError(f'no node named {", ".join(unknown)} in this graph '
                         f'(nodes: {", ".join(known)})')
    if profile != 'trapezoid':
        overrides.setdefault('reference_node', {}).setdefault('profile', profile)
    files = tuple(params_files) + ((realtime_file(deployment),) if realtime else ())
    specs = []
    for group in groups:
        names = [n.name for n in group] + ([CONTAINER] if len(group) > 1 else [])
        mine = {name: overrides[name] for name in names if overrides.get(name)}
        if len(group) == 1:
            node = group[0]
            spec = ProcessSpec(node.name, node.package, node.executable, group, (), files,
                               namespace, parameters=mine)
        else:
            spec = ProcessSpec(CONTAINER, 'elbow_bringup', CONTAINER, group,
                               tuple(n.name for n in group), files, namespace, parameters=mine)
        specs.append(spec)
    return specs


def process_of(specs: list[ProcessSpec], node: str) -> str:
    """The name of the process of ``specs`` that holds ``node`` (itself, or a container)."""
    return next(s.name for s in specs if any(n.name == node for n in s.nodes))


def executor_and_qos(deployment: str, executor: str | None = None,
                     reliability: str | None = None) -> dict[str, dict]:
    """``parameters`` for ``elbow_graph`` that give every process ``executor`` (a process
    parameter: a node running alone declares it, a container holds it for its nodes) and
    every node with a 1 kHz topic the QoS ``reliability`` (reference_node's topic is always
    reliable); None leaves one alone."""
    out: dict[str, dict] = {}
    for node in NODES:
        if node.role == DISPLAY:  # outside the loop: its own defaults
            continue
        if reliability is not None and node.role != REFERENCE:
            out.setdefault(node.name, {})['qos_reliability'] = reliability
        composed = deployment == 'single_process' or (deployment == 'container' and node.role != PLANT)
        if executor is not None and not composed:
            out.setdefault(node.name, {})['executor'] = executor
    if executor is not None and deployment != 'processes':
        out[CONTAINER] = {'executor': executor}
    return out


def overrides_yaml(specs: list[ProcessSpec]) -> str:
    """One ROS parameters file holding the ``parameters`` of every process, a section per
    node (``/**/<node>``, so it applies in any namespace); '' if there are none."""
    sections = {}
    for spec in specs:
        for node, values in spec.parameters.items():
            sections[f'/**/{node}'] = {'ros__parameters': dict(values)}
    return yaml.safe_dump(sections, sort_keys=False) if sections else ''


def with_overrides_file(specs: list[ProcessSpec], path: str) -> list[ProcessSpec]:
    """``specs`` with the overrides file at ``path`` added last to every process."""
    return [spec.with_files(path) for spec in specs]

