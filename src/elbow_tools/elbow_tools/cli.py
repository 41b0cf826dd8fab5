"""``elbow``: the command-line tools of the pip-installed stack (no ros2cli here).

    elbow run <package> <executable> [args...]
    elbow launch [--no-sim] [--no-visualize] [--realtime] [--profile NAME] [--run-time S] [--set node.param=value ...]
                 [--keep-going] [--extra NAME='command ...'] [--no-color]
    elbow topic list [--wait S]
    elbow topic echo <topic> [--once] [--count N] [--timeout S] [--type pkg/msg/Type]
    elbow topic hz <topic> [--window N] [--duration S] [--timeout S]
    elbow record <out.mcap> [topics...] [--all] [--duration S]
    elbow job [args...]                   (elbow_tools.main_job)
    elbow bench [args...]                 (elbow_tools.benchmarks; = make bench)
    elbow conformance [options] -- <driver command...>   (elbow_tools.conformance)

``run`` and ``launch`` follow ``ros2 run`` / ``ros2 launch elbow_bringup elbow.launch.py``
(both describe the graph through ``elbow_bringup.graph``). ``topic`` and ``record``
subscribe with a QoS adapted to the publishers, like ``ros2 topic`` and rosbag2.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import re
import shlex
import sys
import time
from functools import lru_cache

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == 'job':
        return _job(argv[1:])
    if argv and argv[0] == 'bench':
        return _bench(argv[1:])
    if argv and argv[0] == 'run':
        return _run(argv[1:])
    if argv and argv[0] == 'conformance':
        return _conformance(argv[1:])
    parser = _parser()
    args = parser.parse_args(argv)
    if not getattr(args, 'func', None):
        parser.print_help()
        return EXIT_USAGE
    try:
        return args.func(args)
    except KeyboardInterrupt:
        return EXIT_OK


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='elbow', description='The elbow tools for the pip-installed '
                                'ROS 2 stack (stand-ins for ros2 run/launch/topic/bag record).')
    sub = p.add_subparsers(metavar='command')
    sub.add_parser('run', help='run an executable of a package (like ros2 run)',
                   usage='elbow run <package> <executable> [args...]')
    sub.add_parser('job', help='the main job (elbow_tools.main_job)', usage='elbow job [args...]')
    sub.add_parser('conformance', help='check a hardware driver against docs/hardware_driver.md',
                   usage='elbow conformance [options] -- <driver command...>')
    sub.add_parser('bench', help='the 1 kHz loop benchmark (elbow_tools.benchmarks)',
                   usage='elbow bench [--duration S] [--json PATH] [args...]')

    la = sub.add_parser('launch', help='start the elbow graph (like ros2 launch elbow_bringup '
                        'elbow.launch.py)')
    la.add_argument('--no-sim', action='store_true',
                    help='leave plant_sim_node out (a hardware driver takes its place)')
    la.add_argument('--no-visualize', action='store_true',
                    help='leave elbow_visualizer out (no elbow_markers for RViz / Foxglove)')
    la.add_argument('--deployment',  # checked by elbow_graph (importing it here slows every command)
                    default=None, help='processes: one per node; container: reference, fk and controller '
                    'in one process, the plant in its own; single_process (the default): all four')
    la.add_argument('--realtime', action='store_true',
                    help="add the deployment's real-time file to every process (SCHED_FIFO, pinned "
                         'CPUs; needs root or CAP_SYS_NICE), as realtime:=true of the launch file')
    la.add_argument('--profile', default='trapezoid',
                    help='reference profile: trapezoid (default), step, sine, csv, constant '
                         '(checked by elbow_graph)')
    la.add_argument('--csv-file', default='', metavar='PATH', help='waypoint file for --profile csv')
    la.add_argument('--namespace', default='', help='ROS namespace of the whole graph')
    la.add_argument('--params-file', default='', metavar='PATH',
                    help='a parameters file of your own, given to every process')
    la.add_argument('--run-time', type=float, default=0.0, metavar='S',
                    help='stop everything after S seconds (default 0: until Ctrl-C)')
    la.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                    help='parameter override, YAML-typed value (repeatable)')
    la.add_argument('--keep-going', action='store_true',
                    help='keep the other nodes running when one exits early')
    la.add_argument('--extra', action='append', default=[], metavar="NAME='COMMAND'",
                    help='also start this command under NAME (e.g. a hardware driver; repeatable)')
    la.add_argument('--no-color', action='store_true', help='no colours in the [node] prefixes')
    la.add_argument('--sigint-timeout', type=float, default=5.0, metavar='S',
                    help='grace period after SIGINT before SIGTERM (default 5)')
    la.set_defaults(func=_launch)

    tp = sub.add_parser('topic', help='inspect topics (list, echo, hz)')
    tsub = tp.add_subparsers(metavar='verb')
    tl = tsub.add_parser('list', help='topics with their types and publisher/subscriber counts')
    tl.add_argument('--wait', type=float, default=2.0, metavar='S',
                    help='discovery time before listing (default 2)')
    tl.set_defaults(func=_topic_list)
    te = tsub.add_parser('echo', help='print the messages of a topic')
    te.add_argument('topic')
    te.add_argument('--once', action='store_true', help='print one message and exit')
    te.add_argument('--count', type=int, default=0, metavar='N', help='exit after N messages')
    te.add_argument('--timeout', type=float, default=0.0, metavar='S',
                    help='give up (status 1) after S seconds without the messages asked for')
    te.add_argument('--type', default=None, metavar='pkg/msg/Type',
                    help="the topic's type (default: discovered from the graph)")
    te.add_argument('--no-units', action='store_true', help='SI values only (no deg/mm)')
    te.set_defaults(func=_topic_echo)
    th = tsub.add_parser('hz', help='publishing rate of a topic')
    th.add_argument('topic')
    th.add_argument('--window', type=int, default=10000, metavar='N',
                    help='periods in the statistics window (default 10000)')
    th.add_argument('--duration', type=float, default=0.0, metavar='S', help='exit after S seconds')
    th.add_argument('--timeout', type=float, default=0.0, metavar='S',
                    help='give up (status 1) if the topic does not appear within S seconds')
    th.set_defaults(func=_topic_hz)
    tp.set_defaults(func=lambda a: (tp.print_help(), EXIT_USAGE)[1])

    rec = sub.add_parser('record', help='record topics to an MCAP file (rosbag2 layout)')
    rec.add_argument('output', help='the .mcap file to write')
    rec.add_argument('topics', nargs='*',
                     help='topics to record (default: the elbow graph topics)')
    rec.add_argument('-a', '--all', action='store_true', help='record every topic that appears')
    rec.add_argument('--duration', type=float, default=0.0, metavar='S',
                     help='stop S seconds after starting, discovery included (default: until Ctrl-C)')
    rec.set_defaults(func=_record)
    return p


def _error(text: str) -> int:
    print(f'elbow: error: {text}', file=sys.stderr)
    return EXIT_FAILED


# --------------------------------------------------------------------------------------
# job, run, launch
# --------------------------------------------------------------------------------------

def _job(argv: list[str]) -> int:
    try:
        main_job = importlib.import_module('elbow_tools.main_job')
    except ModuleNotFoundError as exc:
        if exc.name == 'elbow_tools.main_job':
            return _error('the main job (elbow_tools.main_job) is not installed')
        raise
    code = main_job.main(argv)
    return 0 if code is None else int(code)


def _bench(argv: list[str]) -> int:
    from elbow_tools import benchmarks  # lazily: it pulls in rclpy, numpy, onnxruntime
    code = benchmarks.main(argv)
    return 0 if code is None else int(code)


def _conformance(argv: list[str]) -> int:
    from elbow_tools import conformance  # lazily: it pulls in rclpy and numpy
    return int(conformance.main(argv) or 0)


def _run(argv: list[str]) -> int:
    from elbow_tools.launcher import ExecutableNotFound, find_executable, package_executables
    if not argv or argv[0] in ('-h', '--help'):
        print('usage: elbow run <package> <executable> [args...]\n\n'
              'Runs <prefix>/lib/<package>/<executable> (like ros2 run); with only <package>,\n'
              'lists its executables.')
        return EXIT_OK if argv else EXIT_USAGE
    package = argv[0]
    if len(argv) == 1:
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix
        try:
            get_package_prefix(package)
        except (PackageNotFoundError, ValueError):
            return _error(f"package '{package}' not found")
        print('\n'.join(f'{package} {n}' for n in package_executables(package)))
        return EXIT_OK
    executable, rest = argv[1], argv[2:]
    try:
        path = find_executable(package, executable)
    except ExecutableNotFound as exc:
        return _error(str(exc))
    sys.stdout.flush()
    sys.stderr.flush()
    os.execv(path, [path, *rest])
    return EXIT_FAILED  # not reached


def parse_set_options(items: list[str]) -> dict[str, dict]:
    """['controller_node.kp=2.0', ...] -> {'controller_node': {'kp': 2.0}} (YAML-typed)."""
    from elbow_common.parameter_files import parse_parameter_value
    out: dict[str, dict] = {}
    for item in items:
        key, sep, value = item.partition('=')
        node, dot, param = key.strip().partition('.')
        if not sep or not dot or not node or not param:
            raise ValueError(f'--set {item!r}: expected NODE.PARAM=VALUE')
        out.setdefault(node, {})[param] = parse_parameter_value(value)
    return out


def _launch(args) -> int:
    from elbow_bringup.graph import elbow_graph
    from elbow_tools.launcher import LaunchedGraph, run_graph
    try:
        if not args.run_time >= 0:
            raise ValueError(f'--run-time {args.run_time:g}: must be >= 0 (0 = until Ctrl-C)')
        extra_params = parse_set_options(args.set)
        if args.csv_file:
            extra_params.setdefault('reference_node', {})['csv_file'] = os.path.abspath(args.csv_file)
        specs = elbow_graph(use_sim=not args.no_sim, visualize=not args.no_visualize,
                            profile=args.profile,
                            parameters=extra_params, realtime=args.realtime,
                            namespace=args.namespace,
                            **({'deployment': args.deployment} if args.deployment else {}),
                            params_files=(os.path.abspath(args.params_file),) if args.params_file else ())
        extra = []
        for item in args.extra:
            name, sep, command = item.partition('=')
            if not sep or not name.strip() or not command.strip():
                raise ValueError(f"--extra {item!r}: expected NAME='COMMAND ...'")
            extra.append((name.strip(), shlex.split(command)))
    except (ValueError, FileNotFoundError, LookupError) as exc:
        print(f'elbow launch: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    graph = LaunchedGraph(colour=False if args.no_color else None, sigint_timeout=args.sigint_timeout)
    return run_graph(specs, run_time=args.run_time, keep_going=args.keep_going, extra=extra,
                     graph=graph)


# --------------------------------------------------------------------------------------
# ROS side of topic/record
# --------------------------------------------------------------------------------------

class _Session:
    """An ``Observer`` for one command, stopped by Ctrl-C/SIGTERM (``StopSignals``)."""

    def __init__(self, role: str):
        from elbow_common.node_main import StopSignals
        from elbow_tools.observer import Observer
        self.observer = Observer(f'_elbow_{role}', diagnostics=False, rosout=False)
        self.node = self.observer.node
        self._signals = StopSignals().__enter__()

    @property
    def stop(self) -> bool:
        return bool(self._signals)

    def spin_until(self, done, deadline: float | None, step: float = 0.05) -> bool:
        """Until ``done()`` (True), a signal or ``deadline`` (monotonic; False)."""
        while not self.stop:
            if done():
                return True
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0:
                return False
            time.sleep(step if remaining is None else min(step, remaining))
        return done()

    def topic_types(self, topic: str) -> list[str]:
        return dict(self.node.get_topic_names_and_types()).get(topic, [])

    def wait_for_type(self, topic: str, deadline: float | None) -> str | None:
        announced = [False]
        start = time.monotonic()

        def found():
            if not announced[0] and time.monotonic() - start > 2.0:
                announced[0] = True
                print(f'waiting for {topic} to appear...', file=sys.stderr)
            return bool(self.topic_types(topic))
        if not self.spin_until(found, deadline):
            return None
        types = self.topic_types(topic)
        if len(types) > 1:
            raise LookupError(f'{topic} has more than one type: {", ".join(types)}; use --type')
        return types[0]

    def close(self):
        self._signals.__exit__()
        self.observer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _topic_list(args) -> int:
    with _Session('topic_list') as s:
        s.spin_until(lambda: False, time.monotonic() + max(0.0, args.wait))
        rows = []
        for name, types in sorted(s.node.get_topic_names_and_types()):
            pubs = len([i for i in s.node.get_publishers_info_by_topic(name)
                        if i.node_name != s.node.get_name()])
            subs = len([i for i in s.node.get_subscriptions_info_by_topic(name)
                        if i.node_name != s.node.get_name()])
            if pubs or subs:  # not only our own endpoints
                rows.append((name, ', '.join(types), pubs, subs))
    width = max((len(r[0]) for r in rows), default=0)
    for name, types, pubs, subs in rows:
        print(f'{name:<{width}}  [{types}]  {pubs} pub, {subs} sub')
    return EXIT_OK


def _topic_echo(args) -> int:
    from elbow_tools.recorder import adapted_qos, import_message_type
    count = 1 if args.once else max(0, args.count)
    with _Session('topic_echo') as s:
        topic = s.node.resolve_topic_name(args.topic)
        deadline = time.monotonic() + args.timeout if args.timeout > 0 else None
        try:
            type_name = args.type or s.wait_for_type(topic, deadline)
        except LookupError as exc:
            return _error(str(exc))
        if type_name is None:
            if s.stop:
                return EXIT_OK
            return _error(f'{topic} did not appear within {args.timeout:g} s')
        try:
            msg_class = import_message_type(type_name)
        except (LookupError, ValueError) as exc:
            return _error(str(exc))
        received = [0]
        with_units = not args.no_units

        def on_message(msg):
            if count and received[0] >= count:
                return
            received[0] += 1
            sys.stdout.write(format_message(msg, units=with_units) + '---\n')
            sys.stdout.flush()
        s.node.create_subscription(msg_class, topic, on_message,
                                   adapted_qos(s.node.get_publishers_info_by_topic(topic), 10))
        done = s.spin_until(lambda: bool(count) and received[0] >= count, deadline)
        if count and not done and not s.stop:
            return _error(f'{received[0]} of {count} message(s) on {topic} within {args.timeout:g} s')
    return EXIT_OK


def _topic_hz(args) -> int:
    from collections import deque

    from elbow_tools.recorder import adapted_qos, import_message_type
    with _Session('topic_hz') as s:
        topic = s.node.resolve_topic_name(args.topic)
        start = time.monotonic()
        discover_deadline = start + args.timeout if args.timeout > 0 else None
        try:
            type_name = s.wait_for_type(topic, discover_deadline)
        except LookupError as exc:
            return _error(str(exc))
        if type_name is None:
            return EXIT_OK if s.stop else _error(f'{topic} did not appear within {args.timeout:g} s')
        stamps: deque[float] = deque(maxlen=max(2, args.window + 1))
        total = [0, 0]  # messages received, and at the last print

        def on_message(_raw):
            stamps.append(time.monotonic())
            total[0] += 1
        s.node.create_subscription(import_message_type(type_name), topic, on_message,
                                   adapted_qos(s.node.get_publishers_info_by_topic(topic), 100),
                                   raw=True)
        end = time.monotonic() + args.duration if args.duration > 0 else None
        next_print = time.monotonic() + 1.0
        while not s.stop and (end is None or time.monotonic() < end):
            s.spin_until(lambda: time.monotonic() >= next_print,
                         next_print if end is None else min(next_print, end), step=0.05)
            next_print = time.monotonic() + 1.0
            stats = rate_statistics(list(stamps))
            fresh, total[1] = total[0] > total[1], total[0]
            if stats is None or not fresh:
                print('no new messages')
            else:
                print(f'average rate: {stats["rate"]:.3f}\n\tmin: {stats["min"]:.6f}s '
                      f'max: {stats["max"]:.6f}s std dev: {stats["std"]:.6f}s window: {stats["n"]}')
            sys.stdout.flush()
    return EXIT_OK


def rate_statistics(stamps: list[float]) -> dict | None:
    """Rate [Hz] and min/max/std [s] of the periods between consecutive ``stamps``."""
    if len(stamps) < 2:
        return None
    periods = [b - a for a, b in zip(stamps, stamps[1:])]
    mean = sum(periods) / len(periods)
    std = math.sqrt(sum((p - mean) ** 2 for p in periods) / len(periods))
    return {'rate': 1.0 / mean if mean > 0 else math.inf, 'min': min(periods), 'max': max(periods),
            'std': std, 'n': len(periods)}


def _record(args) -> int:
    from elbow_bringup.graph import TOPIC_TYPES
    from elbow_tools.recorder import McapRecorder
    with _Session('record') as s:
        topics = None if args.all else (args.topics or dict(TOPIC_TYPES))
        try:
            recorder = McapRecorder(s.node, topics, args.output)
        except OSError as exc:
            return _error(str(exc))
        what = 'every topic' if topics is None else ', '.join(s.node.resolve_topic_name(t) for t in topics)
        print(f'recording {what} to {args.output}' + (f' for {args.duration:g} s' if args.duration > 0
                                                       else ' (Ctrl-C to stop)'), file=sys.stderr)
        deadline = time.monotonic() + args.duration if args.duration > 0 else None
        try:
            s.spin_until(lambda: recorder.failed, deadline)  # a write error ends it at once
        finally:
            recorder.close()
        for topic, n in sorted(recorder.kept_counts.items()):
            print(f'{topic}: {n} message(s)', file=sys.stderr)
        if recorder.pending:
            print(f'never appeared: {", ".join(recorder.pending)}', file=sys.stderr)
    if recorder.error:
        return _error(f'recording failed: {recorder.error}')
    return EXIT_OK


# --------------------------------------------------------------------------------------
# message text
# --------------------------------------------------------------------------------------

_UNIT_RE = re.compile(r'\[(rad|m)\]')
_FIELD_RE = re.compile(r'^\s*([A-Za-z0-9_/]+(?:\[[^\]]*\])?(?:<=\d+)?)\s+([a-z][a-z0-9_]*)\s*(?:#(.*))?$')


@lru_cache(maxsize=None)
def field_units(type_name: str) -> dict[str, str]:
    """{field: 'rad' | 'm'} from the ``[unit]`` in each field's comment in the installed
    ``.msg`` of an elbow_* message type (SI units are documented there); {} otherwise."""
    from elbow_tools.recorder import msg_file, split_type
    pkg, sub, name = split_type(type_name)
    if not pkg.startswith('elbow_'):
        return {}
    path = msg_file(pkg, sub, name)
    if path is None:
        return {}
    units = {}
    with open(path, encoding='utf-8') as f:
        for line in f:
            match = _FIELD_RE.match(line)
            if match and match.group(3):
                unit = _UNIT_RE.search(match.group(3))
                if unit:
                    units[match.group(2)] = unit.group(1)
    return units


def _constants_for(msg_class, field: str, value) -> str | None:
    prefix = field.upper() + '_'
    names = [k for k in dir(msg_class) if k.startswith(prefix) and k.isupper()
             and getattr(msg_class, k) == value]
    return names[0] if len(names) == 1 else None


def _scalar(value) -> str:
    if hasattr(value, 'item') and type(value).__module__ == 'numpy':  # numpy scalar
        value = value.item()
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (bytes, bytearray)):  # byte fields: one bytes object each
        return str(value[0]) if len(value) == 1 else '[' + ', '.join(str(b) for b in value) + ']'
    if isinstance(value, float):
        return repr(float(value))
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    return str(value)


def _with_unit(values: list[float], unit: str) -> str:
    if unit == 'rad':
        si, fmt_si, scale, shown, fmt_shown = 'rad', '{:.4f}', 180.0 / math.pi, 'deg', '{:.2f}'
    else:
        si, fmt_si, scale, shown, fmt_shown = 'm', '{:.6f}', 1000.0, 'mm', '{:.3f}'

    def text(fmt, vs):
        parts = [fmt.format(v) for v in vs]
        return parts[0] if len(vs) == 1 else '[' + ', '.join(parts) + ']'
    return f'{text(fmt_si, values)} {si}  ({text(fmt_shown, [v * scale for v in values])} {shown})'


def format_message(msg, units: bool = True, indent: int = 0) -> str:
    """A readable YAML-like text of ``msg``: nested messages indented, arrays in flow
    style, and for elbow_msgs degrees/mm beside rad/m values
    (``theta: 0.6981 rad  (40.00 deg)``); constants named (``mode: 1  (MODE_RUNNING)``)."""
    from elbow_tools.recorder import type_name_of
    pad = ' ' * indent
    cls = type(msg)
    unit_of = field_units(type_name_of(cls)) if units else {}
    out = []
    for field in cls.get_fields_and_field_types():
        value = getattr(msg, field)
        if hasattr(value, 'get_fields_and_field_types'):
            out.append(f'{pad}{field}:\n' + format_message(value, units, indent + 2))
            continue
        if isinstance(value, (list, tuple)) and value and hasattr(value[0], 'get_fields_and_field_types'):
            out.append(f'{pad}{field}:\n')
            for item in value:
                body = format_message(item, units, indent + 4)
                out.append(f'{pad}  - ' + body[indent + 4:])
            continue
        is_array = not isinstance(value, (str, bytes)) and hasattr(value, '__len__')
        unit = unit_of.get(field)
        if unit and is_array and all(isinstance(v, float) or hasattr(v, 'item') for v in value) and len(value):
            text = _with_unit([float(v) for v in value], unit)
        elif unit and isinstance(value, float):
            text = _with_unit([value], unit)
        elif is_array:
            text = '[' + ', '.join(_scalar(v) for v in value) + ']'
        else:
            text = _scalar(value)
            name = _constants_for(cls, field, value) if isinstance(value, int) else None
            if name:
                text += f'  ({name})'
        out.append(f'{pad}{field}: {text}\n')
    return ''.join(out)


if __name__ == '__main__':
    sys.exit(main())
