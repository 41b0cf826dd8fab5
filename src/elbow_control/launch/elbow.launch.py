"""The elbow loop: reference, forward kinematics, dual-PID controller and (by default)
the hydraulic plant simulator.

    ros2 launch elbow_control elbow.launch.py
    ros2 launch elbow_control elbow.launch.py use_sim:=false      # a hardware driver takes the plant's place
    ros2 launch elbow_control elbow.launch.py profile:=sine run_time:=30
    ros2 launch elbow_control elbow.launch.py realtime:=true     # SCHED_FIFO, pinned CPUs (config/realtime.yaml)

The nodes, executables and parameter files come from ``elbow_control.graph`` (the
same description ``elbow launch`` uses on the pip-installed stack). The graph is built
in an OpaqueFunction so the arguments are resolved at launch time. Any node exiting
shuts the whole launch down (``on_exit=Shutdown``): the loop is useless without one
of its nodes, and a controller must not keep commanding a plant nobody measures.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown, TimerAction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

_TRUE, _FALSE = ('true', '1', 'yes', 'on'), ('false', '0', 'no', 'off')


def _flag(context, name: str) -> bool:
    text = LaunchConfiguration(name).perform(context).strip().lower()
    if text not in _TRUE + _FALSE:
        raise ValueError(f"launch argument {name}:={text!r} is not a boolean (true/false)")
    return text in _TRUE


def _run_time(context) -> float:
    text = LaunchConfiguration('run_time').perform(context).strip()
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f'launch argument run_time:={text!r} is not a number of seconds') from None
    if value < 0 or value != value:
        raise ValueError(f'launch argument run_time:={text!r} must be >= 0')
    return value


def _launch_setup(context, *args, **kwargs):
    from elbow_control.graph import elbow_graph

    specs = elbow_graph(use_sim=_flag(context, 'use_sim'),
                        profile=LaunchConfiguration('profile').perform(context),
                        realtime=_flag(context, 'realtime'))
    actions = [
        Node(package=spec.package, executable=spec.executable, name=spec.name,
             parameters=[*spec.params_files, *([dict(spec.parameters)] if spec.parameters else [])],
             remappings=list(spec.remaps) or None,
             output='screen',
             on_exit=Shutdown(reason=f'{spec.name} exited'))
        for spec in specs
    ]
    run_time = _run_time(context)
    if run_time > 0:
        actions.append(TimerAction(period=run_time,
                                   actions=[Shutdown(reason=f'run_time of {run_time:g} s elapsed')]))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('use_sim', default_value='true', choices=['true', 'false'],
                              description="run plant_sim_node; 'false' leaves it out so a hardware "
                                          'driver can publish piston_lengths and take duty_cycles'),
        DeclareLaunchArgument('profile', default_value='trapezoid',
                              description='reference profile of reference_node: trapezoid, step, '
                                          'sine, csv or constant (elbow_control.references)'),
        DeclareLaunchArgument('realtime', default_value='false', choices=['true', 'false'],
                              description='add config/realtime.yaml to every node: SCHED_FIFO '
                                          'priorities, CPU affinities, CPU wake-up latency 0 '
                                          '(needs CAP_SYS_NICE / root; docs/performance.md)'),
        DeclareLaunchArgument('run_time', default_value='0',
                              description='seconds to run before shutting down; 0 = until Ctrl-C'),
        OpaqueFunction(function=_launch_setup),
    ])
