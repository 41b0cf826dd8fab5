"""The elbow loop: reference, forward kinematics, dual-PID controller and (by default) the
hydraulic plant simulator.

    ros2 launch elbow_bringup elbow.launch.py
    ros2 launch elbow_bringup elbow.launch.py use_sim:=false        # a hardware driver takes the plant's place
    ros2 launch elbow_bringup elbow.launch.py deployment:=processes # one process per node (default: single_process)
    ros2 launch elbow_bringup elbow.launch.py profile:=csv csv_file:=/path/waypoints.csv
    ros2 launch elbow_bringup elbow.launch.py namespace:=arm1 run_time:=30
    ros2 launch elbow_bringup elbow.launch.py realtime:=true         # SCHED_FIFO, pinned CPUs (needs root)

The processes, executables and files come from ``elbow_bringup.graph`` (the same
description ``elbow launch`` uses on the pip-installed stack); the graph is built in an
OpaqueFunction so the arguments are resolved at launch time. Any process exiting shuts the
whole launch down: the loop is useless without one of its nodes, and a controller must not
keep commanding a plant nobody measures. A node that refuses its configuration prints one
line naming itself and the reason, and `ros2 launch` ends with status 1: launch itself never
looks at the exit status of a process (launch 3.4-3.8: LaunchService.run returns 1 only when
a handler raises), so ``_fail_on_error`` raises for any process that ends with an error
before the launch was shut down.
"""

import os
import tempfile

from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, OpaqueFunction, RegisterEventHandler, Shutdown,
                            TimerAction)
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

_BOOLEAN = ['true', 'false']


def _flag(context, name: str) -> bool:
    return LaunchConfiguration(name).perform(context) == 'true'


def _run_time(context) -> float:
    text = LaunchConfiguration('run_time').perform(context).strip()
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f'launch argument run_time:={text!r} is not a number of seconds') from None
    if not value >= 0:
        raise ValueError(f'launch argument run_time:={text!r} must be >= 0')
    return value


class ProcessFailed(RuntimeError):
    """A process of the graph ended with an error while the launch was running."""


def _fail_on_error(event, context):
    if event.returncode != 0 and not context.is_shutdown:  # not the processes we stop
        raise ProcessFailed(f'{event.action.name} exited with status {event.returncode}')


def _launch_setup(context, *args, **kwargs):
    from elbow_bringup.graph import (REFERENCE_START_DEFAULT, elbow_graph, overrides_yaml,
                                     with_overrides_file)

    csv_file = LaunchConfiguration('csv_file').perform(context)
    params_file = LaunchConfiguration('params_file').perform(context)
    reference = {}
    start = LaunchConfiguration('reference_start').perform(context)
    if start != REFERENCE_START_DEFAULT:  # the node's declared default stays the one default
        reference['start'] = start
    if csv_file:
        reference['csv_file'] = os.path.abspath(csv_file)
    parameters = {'reference_node': reference} if reference else {}
    specs = elbow_graph(use_sim=_flag(context, 'use_sim'), visualize=_flag(context, 'visualize'),
                        profile=LaunchConfiguration('profile').perform(context),
                        parameters=parameters, realtime=_flag(context, 'realtime'),
                        deployment=LaunchConfiguration('deployment').perform(context),
                        namespace=LaunchConfiguration('namespace').perform(context),
                        params_files=(os.path.abspath(params_file),) if params_file else ())
    text = overrides_yaml(specs)
    if text:
        with tempfile.NamedTemporaryFile('w', prefix='elbow_overrides_', suffix='.yaml',
                                         delete=False) as f:
            f.write(text)
        specs = with_overrides_file(specs, f.name)
    actions = [
        Node(package=spec.package, executable=spec.executable,
             name=None if spec.composed else spec.name,
             namespace=spec.namespace or None, arguments=list(spec.arguments),
             parameters=list(spec.params_files), remappings=list(spec.remaps) or None,
             output='screen', emulate_tty=True,
             on_exit=Shutdown(reason=f'{spec.name} exited'))
        for spec in specs
    ]
    run_time = _run_time(context)
    if run_time > 0:
        actions.append(TimerAction(period=run_time,
                                   actions=[Shutdown(reason=f'run_time of {run_time:g} s elapsed')]))
    return actions


def generate_launch_description():
    from elbow_bringup.graph import DEFAULT_DEPLOYMENT, DEPLOYMENTS, PROFILES, REFERENCE_START_DEFAULT, REFERENCE_STARTS

    return LaunchDescription([
        RegisterEventHandler(OnProcessExit(on_exit=_fail_on_error)),
        DeclareLaunchArgument('use_sim', default_value='true', choices=_BOOLEAN,
                              description="run plant_sim_node; 'false' leaves it out so a hardware "
                                          'driver can publish piston_lengths and take duty_cycles'),
        DeclareLaunchArgument('visualize', default_value='true', choices=_BOOLEAN,
                              description='run elbow_visualizer (its own process, outside the '
                                          'loop): the arm as elbow_markers for RViz / Foxglove'),
        DeclareLaunchArgument('deployment', default_value=DEFAULT_DEPLOYMENT, choices=list(DEPLOYMENTS),
                              description='processes: one process per node; container: reference, '
                                          'fk and controller in one process (elbow_container), the '
                                          'plant or driver in its own; single_process: all four in '
                                          'one (with use_sim:=false the same as container: the driver '
                                          'is never in the graph\'s process)'),
        DeclareLaunchArgument('profile', default_value='trapezoid', choices=list(PROFILES),
                              description='reference profile of reference_node (profile csv needs '
                                          'csv_file)'),
        DeclareLaunchArgument('reference_start', default_value=REFERENCE_START_DEFAULT,
                              choices=list(REFERENCE_STARTS),
                              description='when the reference profile starts: when the controller '
                                          'subscribes, at once, or on /reference_node/start'),
        DeclareLaunchArgument('csv_file', default_value='',
                              description='waypoint file (columns t_s, theta_rad, phi_rad) for '
                                          'profile:=csv'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='ROS namespace of the whole graph (topics, nodes, '
                                          'services move with it)'),
        DeclareLaunchArgument('params_file', default_value='',
                              description='a parameters file of your own (a section per node, '
                                          '/**/<node>: ros__parameters: ...) given to every process'),
        DeclareLaunchArgument('realtime', default_value='false', choices=_BOOLEAN,
                              description="add the deployment's real-time scheduling file "
                                          '(config/realtime*.yaml: SCHED_FIFO priorities, CPU '
                                          'affinities, CPU wake-up latency; needs CAP_SYS_NICE / root)'),
        DeclareLaunchArgument('run_time', default_value='0',
                              description='seconds to run before shutting down; 0 = until Ctrl-C'),
        OpaqueFunction(function=_launch_setup),
    ])
