"""The elbow graph: which nodes run, from which executables, with which parameter files.

This is the one description of the graph. ``launch/elbow.launch.py`` turns it into
launch_ros ``Node`` actions for ``ros2 launch`` on a ROS 2 distribution install;
``elbow launch`` (``elbow_control.launcher``) starts the same specs as subprocesses on
the pip-installed stack; the main job and the tests start it through
``elbow_control.launcher.LaunchedGraph``.

Pure Python: no rclpy, no launch. Only ament_index_python, to find the installed
parameter files (``share/<pkg>/config/<file>.yaml``, ``<node_name>: ros__parameters:``).

    reference_node --reference_angles--> controller_node --duty_cycles--> plant_sim_node
                                              ^                                 |
                                              +---elbow_angles-- fk_node <--piston_lengths
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace

from ament_index_python.packages import get_package_share_directory
from elbow_msgs.msg import Topics

# Roles: what a node does in the loop (a hardware driver takes the 'plant' role).
REFERENCE, FK, CONTROLLER, PLANT = 'reference', 'fk', 'controller', 'plant'

# Every topic of the graph and its type, as 'pkg/msg/Type' (the form the ROS graph reports).
TOPIC_TYPES: dict[str, str] = {
    Topics.PISTON_LENGTHS: 'elbow_msgs/msg/PistonLengths',
    Topics.MEASURED_ANGLES: 'elbow_msgs/msg/ElbowAngles',
    Topics.REFERENCE_ANGLES: 'elbow_msgs/msg/ElbowAngles',
    Topics.DUTY_CYCLES: 'elbow_msgs/msg/DutyCycles',
    Topics.CONTROLLER_STATE: 'elbow_msgs/msg/ControllerState',
}


@dataclass(frozen=True)
class NodeSpec:
    """One node of the graph.

    ``params_files`` are absolute paths, loaded in order (later files win);
    ``parameters`` are overrides applied after every file (``-p name:=value``).
    ``publishes``/``subscribes`` are the node's topics, so tools can wait on the graph.
    ``remaps`` are (from, to) name remappings (``-r from:=to``), e.g. to put a relay
    between two nodes; the topic lists above keep the un-remapped names.
    """

    name: str
    package: str
    executable: str
    params_files: tuple[str, ...] = ()
    parameters: dict = field(default_factory=dict, hash=False)
    role: str = ''
    publishes: tuple[str, ...] = ()
    subscribes: tuple[str, ...] = ()
    remaps: tuple[tuple[str, str], ...] = ()

    def with_parameters(self, overrides: dict) -> 'NodeSpec':
        """A copy with ``overrides`` merged over this spec's parameters."""
        return replace(self, parameters={**self.parameters, **overrides})

    def ros_arguments(self) -> list[str]:
        """The node's command-line ROS arguments, exactly what launch_ros passes:
        ``--ros-args -r __node:=<name> [-r from:=to ...] --params-file F ... -p k:=v ...``."""
        args = ['--ros-args', '-r', f'__node:={self.name}']
        for source, target in self.remaps:
            args += ['-r', f'{source}:={target}']
        for path in self.params_files:
            args += ['--params-file', path]
        for key, value in self.parameters.items():
            args += ['-p', f'{key}:={format_parameter_value(value)}']
        return args


# name, package, executable, parameter file (in share/<package>/config), role, pubs, subs
NODE_TABLE = (
    ('reference_node', 'elbow_control', 'reference_node', 'reference.yaml', REFERENCE,
     (Topics.REFERENCE_ANGLES,), ()),
    ('fk_node', 'elbow_fk', 'fk_node', 'fk.yaml', FK,
     (Topics.MEASURED_ANGLES,), (Topics.PISTON_LENGTHS,)),
    ('controller_node', 'elbow_control', 'controller_node', 'controller.yaml', CONTROLLER,
     (Topics.DUTY_CYCLES, Topics.CONTROLLER_STATE), (Topics.REFERENCE_ANGLES, Topics.MEASURED_ANGLES)),
    ('plant_sim_node', 'elbow_plant_sim', 'plant_sim_node', 'plant.yaml', PLANT,
     (Topics.PISTON_LENGTHS,), (Topics.DUTY_CYCLES,)),
)

NODE_NAMES = tuple(n[0] for n in NODE_TABLE)


def config_file(package: str, filename: str) -> str:
    """Absolute path of ``share/<package>/config/<filename>``; FileNotFoundError if absent."""
    path = os.path.join(get_package_share_directory(package), 'config', filename)
    if not os.path.isfile(path):
        raise FileNotFoundError(f'parameter file {path} is missing (is {package} built and installed?)')
    return path


REALTIME_FILE = 'realtime.yaml'  # elbow_control's real-time scheduling layer


def elbow_graph(use_sim: bool = True, profile: str = 'trapezoid',
                extra_parameters: dict[str, dict] | None = None,
                realtime: bool = False) -> list[NodeSpec]:
    """The node specs of the elbow loop, in start order.

    ``use_sim=False`` leaves ``plant_sim_node`` out so a hardware driver (started
    separately) can publish ``piston_lengths`` and take ``duty_cycles``.
    ``profile`` sets reference_node's ``profile`` parameter.
    ``realtime`` adds elbow_control's realtime.yaml after each node's own file
    (SCHED_FIFO priorities, CPU affinities, CPU wake-up latency; the file says why).
    ``extra_parameters`` maps node name -> {parameter: value}, applied last; naming a
    node that is not in this graph is a ValueError.
    """
    specs = []
    for name, package, executable, filename, role, pubs, subs in NODE_TABLE:
        if role == PLANT and not use_sim:
            continue
        params = {'profile': profile} if role == REFERENCE else {}
        files = (config_file(package, filename),)
        if realtime:
            files += (config_file('elbow_control', REALTIME_FILE),)
        specs.append(NodeSpec(name=name, package=package, executable=executable,
                              params_files=files, parameters=params,
                              role=role, publishes=pubs, subscribes=subs))
    extra = dict(extra_parameters or {})
    unknown = sorted(set(extra) - {s.name for s in specs})
    if unknown:
        raise ValueError(f'no node named {", ".join(unknown)} in this graph '
                         f'(nodes: {", ".join(s.name for s in specs)})')
    return [s.with_parameters(extra[s.name]) if s.name in extra else s for s in specs]


def format_parameter_value(value) -> str:
    """``value`` as the YAML text of a ``-p name:=value`` argument, typed as rcl reads it:
    bools as true/false, floats always with a decimal point (so they stay doubles),
    strings quoted when they would otherwise read as another type, lists in flow style."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        text = repr(value)
        if text in ('inf', '-inf', 'nan'):
            return {'inf': '.inf', '-inf': '-.inf', 'nan': '.nan'}[text]
        if '.' not in text:
            mantissa, _, exponent = text.partition('e')
            text = mantissa + '.0' + ('e' + exponent if exponent else '')
        return text
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(format_parameter_value(v) for v in value) + ']'
    if isinstance(value, str):
        if (value == '' or not isinstance(parse_parameter_value(value), str)
                or any(c in value for c in ",[]{}#'\"") or value != value.strip()):
            return "'" + value.replace("'", "''") + "'"
        return value
    raise TypeError(f'parameter value {value!r} has unsupported type {type(value).__name__}')


def parse_parameter_value(text: str):
    """The typed value of the text after ``:=`` (as rcl would read it): numbers (also
    ``1e-4``, which PyYAML's YAML 1.1 would leave a string), then YAML scalars/lists."""
    import yaml
    stripped = text.strip()
    for kind in (int, float):
        try:
            return kind(stripped)
        except ValueError:
            pass
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    return text if value is None and stripped not in ('null', '~') else value
