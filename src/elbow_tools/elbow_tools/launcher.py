"""Start, watch and stop the elbow graph as subprocesses (the pip-stack stand-in for
``ros2 run`` / ``ros2 launch``; no launch/launch_ros needed).

    with LaunchedGraph() as graph:              # stop() on exit
        graph.start(elbow_graph(use_sim=True))
        graph.start_process('driver', ['my_driver', '--port', '/dev/ttyUSB0'])
        graph.start(specs, prefix=['ip', 'netns', 'exec', 'arm'])  # each under a command
        graph.wait_for_log('controller_node', r'running', timeout=10)
        ...
        codes = graph.stop()                    # {name: returncode}

Each child runs in its own process group (so a Ctrl-C typed in the terminal reaches
only the launcher, which then stops the children in order), with
``PYTHONUNBUFFERED=1`` so its lines arrive as they are written. Its stdout and stderr
are read line by line on threads, kept (``logs(name)``) and, if ``echo``, printed to
our stdout/stderr with a ``[name]`` prefix (coloured when that stream is a tty).

Stopping is launch's sequence: SIGINT to every child at once, up to
``sigint_timeout`` (5 s) for them to exit, then SIGTERM, ``sigterm_timeout`` (3 s),
then SIGKILL. Signals go to the child's pid only (never to a name), or, for a process
started with ``group=True`` (a wrapper script, ``ros2 run``, a driver that forks), to
the process group it leads: the group we created for it. Its leader is then left
unreaped (a zombie) until the group is empty, so the group's id cannot be reused by
any process we did not start while we may still signal it.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import IO, Iterable, Sequence

from elbow_bringup.graph import ProcessSpec, overrides_yaml, with_overrides_file

CLEAN_STOP_CODES = (0, -signal.SIGINT)  # exit status of a child that obeyed our SIGINT
_ENDING_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL, signal.SIGQUIT, signal.SIGHUP)
_COLOURS = (36, 33, 35, 32, 34, 91, 96, 93, 95, 92)


class ExecutableNotFound(LookupError):
    """``<prefix>/lib/<package>/<executable>`` does not exist (message lists what does)."""


def package_executables(package: str) -> list[str]:
    """Executables in ``<prefix>/lib/<package>`` (what ``ros2 pkg executables`` lists)."""
    from ament_index_python.packages import get_package_prefix
    libdir = os.path.join(get_package_prefix(package), 'lib', package)
    if not os.path.isdir(libdir):
        return []
    return sorted(f for f in os.listdir(libdir)
                  if os.path.isfile(os.path.join(libdir, f)) and os.access(os.path.join(libdir, f), os.X_OK))


def find_executable(package: str, executable: str) -> str:
    """Absolute path of ``executable`` of ``package`` (the ``ros2 run`` lookup)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    try:
        prefix = get_package_prefix(package)
    except (PackageNotFoundError, ValueError):
        raise ExecutableNotFound(f"package '{package}' not found (is the workspace sourced? "
                                 f"AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH', '')})") from None
    path = os.path.join(prefix, 'lib', package, executable)
    if os.path.isfile(path) and os.access(path, os.X_OK):
        return path
    available = package_executables(package)
    raise ExecutableNotFound(
        f"no executable '{executable}' in package '{package}' ({os.path.dirname(path)}); "
        + (f"available: {', '.join(available)}" if available else 'it has no executables'))


def _processes_in_group(pgid: int) -> list[int]:
    """Pids of the live (not zombie) processes whose process group is ``pgid`` (/proc)."""
    out = []
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat') as f:
                fields = f.read().rsplit(')', 1)[1].split()
        except OSError:  # ended meanwhile
            continue
        if int(fields[2]) == pgid and fields[0] not in ('Z', 'X'):
            out.append(int(entry))
    return out


def spec_command(spec: ProcessSpec) -> list[str]:
    """The command line that starts ``spec``: its executable and its ROS arguments."""
    return [find_executable(spec.package, spec.executable), *spec.ros_arguments()]


def describe_returncode(code: int | None) -> str:
    if code is None:
        return 'still running'
    if code < 0:
        try:
            return f'killed by {signal.Signals(-code).name}'
        except ValueError:
            return f'killed by signal {-code}'
    return f'exit code {code}'


class _Printer:
    """Serialises prefixed lines from every child onto our stdout/stderr."""

    def __init__(self, stdout: IO | None, stderr: IO | None, colour: bool | None):
        self.streams = {'stdout': stdout, 'stderr': stderr}
        self.lock = threading.Lock()
        self.colour = {}
        for key, stream in self.streams.items():
            tty = stream is not None and hasattr(stream, 'isatty') and stream.isatty()
            self.colour[key] = (tty and 'NO_COLOR' not in os.environ) if colour is None else colour

    def write(self, stream: str, prefix: str, colour_code: int, line: str):
        out = self.streams[stream]
        if out is None:
            return
        tag = f'\033[{colour_code}m[{prefix}]\033[0m' if self.colour[stream] else f'[{prefix}]'
        with self.lock:
            try:
                out.write(f'{tag} {line}\n')
                out.flush()
            except (ValueError, OSError):  # closed/broken stream: keep the log only
                pass


class ManagedProcess:
    """One child process with its output threads and exit watcher."""

    def __init__(self, name: str, argv: Sequence[str], printer: _Printer, colour_code: int,
                 env: dict | None, cwd: str | None, on_exit, group: bool = False):
        self.name = name
        self.argv = [os.fspath(a) for a in argv]
        self.group = group  # signal the process group it leads, not only its pid
        self.lines: list[str] = []
        self.stopping = False  # set when we ask it to go (stop/kill/restart)
        self._code: int | None = None  # exit status of the (leader) process once it exited
        self._reaped = True
        self._printer = printer
        self.colour = colour_code
        self._env = env
        self._cwd = cwd
        self._on_exit = on_exit
        self._cond = threading.Condition()
        self._threads: list[threading.Thread] = []
        self.popen: subprocess.Popen | None = None
        self.exited = threading.Event()
        self.started_at = 0.0

    def start(self):
        env = dict(os.environ if self._env is None else self._env)
        env.setdefault('PYTHONUNBUFFERED', '1')
        if self._printer.colour['stderr']:
            env.setdefault('RCUTILS_COLORIZED_OUTPUT', '1')  # the child's stderr is a pipe
        self.stopping = False
        self.exited.clear()
        self._code = None
        self._reaped = False
        self.popen = subprocess.Popen(self.argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, env=env, cwd=self._cwd,
                                      process_group=0, text=True, errors='replace', bufsize=1)
        self.started_at = time.monotonic()
        popen = self.popen
        self._threads = [threading.Thread(target=self._read, args=(popen.stdout, 'stdout'),
                                          name=f'{self.name}-stdout', daemon=True),
                         threading.Thread(target=self._read, args=(popen.stderr, 'stderr'),
                                          name=f'{self.name}-stderr', daemon=True),
                         threading.Thread(target=self._watch, args=(popen,),
                                          name=f'{self.name}-wait', daemon=True)]
        for t in self._threads:
            t.start()

    def _read(self, pipe, stream: str):
        try:
            for line in pipe:
                line = line.rstrip('\r\n')
                with self._cond:
                    self.lines.append(line)
                    self._cond.notify_all()
                self._printer.write(stream, self.name, self.colour, line)
        except (ValueError, OSError):
            pass
        finally:
            pipe.close()

    def last_line(self, timeout: float = 1.0) -> str | None:
        """The last non-blank line of output, once the output threads have read all there
        is (at most ``timeout`` s after the process ended); None if it printed nothing."""
        for thread in self._threads[:2]:
            thread.join(timeout)
        with self._cond:
            return next((line for line in reversed(self.lines) if line.strip()), None)

    def _watch(self, popen: subprocess.Popen):
        if self.group:
            # wait without reaping: the zombie leader keeps the group id ours (see module doc)
            info = os.waitid(os.P_PID, popen.pid, os.WEXITED | os.WNOWAIT)
            code = info.si_status if info.si_code == os.CLD_EXITED else -info.si_status
        else:
            code = popen.wait()
        if popen is self.popen:
            self._code = code
            self.exited.set()
            with self._cond:
                self._cond.notify_all()
            self._on_exit(self)

    @property
    def pid(self) -> int | None:
        return self.popen.pid if self.popen else None

    @property
    def returncode(self) -> int | None:
        """Exit status of the process (of the group's leader), None while it runs."""
        if self.popen is None:
            return None
        if not self.group:
            return self.popen.poll()
        return self._code if self.exited.is_set() else None

    def running(self) -> bool:
        """The process runs (with ``group``: the leader or anything left in its group)."""
        if self.popen is None:
            return False
        if not self.group:
            return self.popen.poll() is None
        return not self.exited.is_set() or bool(self.group_members())

    def group_members(self) -> list[int]:
        """Live processes of the group (``group`` only; the zombie leader not counted)."""
        if not self.group or self._reaped:
            return []
        return [pid for pid in _processes_in_group(self.popen.pid) if pid != self.popen.pid]

    def send_signal(self, sig: int):
        if not self.running():
            return
        try:
            if self.group:
                os.killpg(self.popen.pid, sig)  # only while unreaped: the group is ours
            else:
                self.popen.send_signal(sig)
        except ProcessLookupError:
            pass

    def reap(self):
        """Collect the exited leader of a group once nothing is left to signal in it."""
        if self.group and not self._reaped and self.exited.is_set():
            self.popen.wait()
            self._reaped = True

    def wait(self, timeout: float | None) -> int | None:
        """Up to ``timeout`` s for the process (the leader) to exit; its status or None."""
        if not self.group:
            try:
                return self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                return None
        return self._code if self.exited.wait(timeout) else None

    def join_output(self, timeout: float = 2.0):
        """Wait for the reader threads to drain the pipes (after the process exited)."""
        deadline = time.monotonic() + timeout
        for t in self._threads[:2]:
            t.join(max(0.0, deadline - time.monotonic()))

    def wait_for_line(self, pattern: str | re.Pattern, timeout: float, start: int = 0) -> str:
        regex = re.compile(pattern) if isinstance(pattern, str) else pattern
        deadline = time.monotonic() + timeout
        seen = start
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    if regex.search(line):
                        return line
                seen = len(self.lines)
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError(f'{self.name}: no output line matched {regex.pattern!r} '
                                       f'within {timeout} s ({describe_returncode(self.returncode)}); '
                                       f'last lines: {self.lines[-5:]}')
                if self.exited.is_set() and all(not t.is_alive() for t in self._threads[:2]):
                    raise TimeoutError(f'{self.name} ended ({describe_returncode(self.returncode)}) '
                                       f'without printing a line matching {regex.pattern!r}; '
                                       f'last lines: {self.lines[-5:]}')
                self._cond.wait(min(remaining, 0.2))


class LaunchedGraph:
    """A set of named child processes (nodes), started, watched and stopped together.

    ``echo``: print children's lines with a ``[name]`` prefix (to ``stdout``/``stderr``,
    default ours); lines are always kept for ``logs(name)``. ``env``: environment of
    the children (default: ours). Usable as a context manager (``stop()`` on exit).
    """

    def __init__(self, *, echo: bool = True, stdout: IO | None = None, stderr: IO | None = None,
                 colour: bool | None = None, env: dict | None = None, cwd: str | None = None,
                 sigint_timeout: float = 5.0, sigterm_timeout: float = 3.0,
                 status: IO | None = None):
        self._printer = _Printer((stdout or sys.stdout) if echo else None,
                                 (stderr or sys.stderr) if echo else None, colour)
        self._env = env
        self._cwd = cwd
        self.sigint_timeout = sigint_timeout
        self.sigterm_timeout = sigterm_timeout
        self._status = status  # where to report escalations; default: stderr if echo
        self._echo = echo
        self._procs: dict[str, ManagedProcess] = {}
        self._lock = threading.Lock()
        self.changed = threading.Event()  # set whenever a child exits
        self._exit_cond = threading.Condition()
        self._hurry = 0
        self.early_exits: dict[str, int] = {}  # children that exited without being asked to
        self._overrides_dir: str | None = None

    # ---- starting ------------------------------------------------------------------
    def start(self, specs: Iterable[ProcessSpec], prefix: Sequence[str] = ()) -> 'LaunchedGraph':
        """Start every spec (``<exe> [nodes] --ros-args [-r __node:=<name>] --params-file ...``),
        their parameter overrides in one generated file (removed at ``stop``).

        ``prefix``: a command each one runs under (launch_ros's ``prefix``), e.g.
        ``['ip', 'netns', 'exec', 'arm']`` to start it in a network namespace. Signals go
        to the process started, so a prefix should exec the command, as that one does
        (one that forks would need ``start_process(..., group=True)``)."""
        specs = list(specs)
        text = overrides_yaml(specs)
        if text:
            if self._overrides_dir is None:
                self._overrides_dir = tempfile.mkdtemp(prefix='elbow_launch_')
            path = os.path.join(self._overrides_dir, f'overrides_{len(os.listdir(self._overrides_dir))}.yaml')
            with open(path, 'w', encoding='utf-8') as f:
                f.write(text)
            specs = with_overrides_file(specs, path)
        commands = [(spec.name, [*prefix, *spec_command(spec)]) for spec in specs]  # every lookup first
        for name, argv in commands:
            self.start_process(name, argv)
        return self

    def start_process(self, name: str, argv: Sequence[str], env: dict | None = None, *,
                      group: bool = False) -> subprocess.Popen:
        """Start one external process under ``name`` (e.g. a hardware driver). ``group``:
        signals (stop, kill) go to its whole process group, so the children of a wrapper
        script stop with it (see the module docstring)."""
        with self._lock:
            old = self._procs.get(name)
            if old is not None and old.running():
                raise ValueError(f'a process named {name!r} is already running (pid {old.pid})')
            colour = _COLOURS[len(self._procs) % len(_COLOURS)] if old is None else old.colour
            proc = ManagedProcess(name, argv, self._printer, colour, env or self._env, self._cwd,
                                  self._on_child_exit, group=group)
            self._procs[name] = proc
        proc.start()
        self._report(f'started {name} (pid {proc.pid}): {" ".join(proc.argv)}')
        return proc.popen

    def _on_child_exit(self, proc: ManagedProcess):
        if not proc.stopping:
            self.early_exits[proc.name] = proc.returncode
        self.changed.set()
        with self._exit_cond:
            self._exit_cond.notify_all()

    # ---- inspecting ----------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        return list(self._procs)

    def _get(self, name: str) -> ManagedProcess:
        try:
            return self._procs[name]
        except KeyError:
            raise KeyError(f'no process named {name!r} (have: {", ".join(self._procs)})') from None

    def process(self, name: str) -> subprocess.Popen:
        """The current ``Popen`` of ``name``."""
        return self._get(name).popen

    def logs(self, name: str) -> list[str]:
        """Every stdout/stderr line of ``name`` so far (across restarts), in arrival order."""
        proc = self._get(name)
        with proc._cond:
            return list(proc.lines)

    def wait_for_log(self, name: str, pattern: str | re.Pattern, timeout: float = 10.0,
                     since: int = 0) -> str:
        """The first line of ``name`` (from index ``since``) matching ``pattern``; TimeoutError
        if none within ``timeout`` s or if the process ended without one."""
        return self._get(name).wait_for_line(pattern, timeout, since)

    def describe_early_exits(self) -> str:
        """Each child that exited without being asked to, with its exit status and its last
        line of output, where a node that refused to start says why (for error messages of
        callers that do not echo the children's output)."""
        parts = []
        for name, code in list(self.early_exits.items()):
            last = self._get(name).last_line()
            parts.append(f'{name} ({describe_returncode(code)}'
                         + (f'; last line: {last.strip()}' if last else '') + ')')
        return ', '.join(parts)

    def running(self) -> list[str]:
        return [n for n, p in self._procs.items() if p.running()]

    def returncodes(self) -> dict[str, int | None]:
        return {n: p.returncode for n, p in self._procs.items()}

    def wait_exit(self, name: str, timeout: float) -> int | None:
        """Wait up to ``timeout`` s for ``name`` to exit; its return code or None."""
        return self._get(name).wait(timeout)

    # ---- controlling ---------------------------------------------------------------
    def kill(self, name: str, sig: int = signal.SIGTERM):
        """Send ``sig`` to ``name``. If ``sig`` normally ends a process (INT, TERM, KILL, QUIT,
        HUP), the exit that follows counts as asked for, not as an early death."""
        proc = self._get(name)
        if sig in _ENDING_SIGNALS:
            proc.stopping = True
        proc.send_signal(sig)

    def restart(self, name: str) -> subprocess.Popen:
        """Stop ``name`` (SIGINT/SIGTERM/SIGKILL sequence) and start it again, same command."""
        proc = self._get(name)
        self._stop_all([proc])
        proc.join_output()
        self.early_exits.pop(name, None)
        proc.start()
        self._report(f'restarted {name} (pid {proc.pid})')
        return proc.popen

    def stop(self) -> dict[str, int | None]:
        """Stop every child; {name: returncode} of all processes ever started."""
        self._stop_all([p for p in self._procs.values() if p.running()])
        for p in self._procs.values():
            p.reap()
            p.join_output()
        if self._overrides_dir is not None:
            shutil.rmtree(self._overrides_dir, ignore_errors=True)
            self._overrides_dir = None
        return self.returncodes()

    def hurry(self):
        """Skip the current grace period of a running stop (a second/third Ctrl-C)."""
        self._hurry += 1

    def _stop_all(self, procs: list[ManagedProcess]):
        for p in procs:
            p.stopping = True
        steps = ((signal.SIGINT, self.sigint_timeout), (signal.SIGTERM, self.sigterm_timeout),
                 (signal.SIGKILL, 5.0))
        start_hurry = self._hurry
        for step, (sig, timeout) in enumerate(steps):
            alive = [p for p in procs if p.running()]
            if not alive:
                break
            if sig != signal.SIGINT:
                self._report(f'{", ".join(p.name for p in alive)} still running: sending {sig.name}')
            for p in alive:
                p.send_signal(sig)
            deadline = time.monotonic() + timeout
            while (any(p.running() for p in alive) and time.monotonic() < deadline
                   and self._hurry - start_hurry <= step):
                with self._exit_cond:
                    self._exit_cond.wait(0.05)
        for p in procs:
            p.reap()

    def _report(self, text: str):
        out = self._status if self._status is not None else (sys.stderr if self._echo else None)
        if out is None:
            return
        with self._printer.lock:
            try:
                out.write(f'[elbow launch] {text}\n')
                out.flush()
            except (ValueError, OSError):
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def run_graph(specs: Sequence[ProcessSpec], *, run_time: float = 0.0, keep_going: bool = False,
              extra: Sequence[tuple[str, Sequence[str]]] = (), graph: LaunchedGraph | None = None) -> int:
    """``elbow launch``: start ``specs`` (and ``extra`` (name, argv) processes), run until
    Ctrl-C/SIGTERM/SIGHUP or ``run_time`` s (> 0), then stop everything.

    A child exiting before that is reported and, unless ``keep_going``, shuts the rest
    down (launch's ``on_exit=Shutdown``). Returns 0 if nothing exited early and every
    child stopped cleanly on SIGINT (status 0 or killed by that SIGINT), else 1.
    A second Ctrl-C skips the SIGINT grace period (SIGTERM at once); a third SIGKILLs.
    """
    from elbow_common.node_main import StopSignals
    graph = graph or LaunchedGraph()
    # a second Ctrl-C skips the current grace period (LaunchedGraph.hurry)
    presses = StopSignals((signal.SIGINT, signal.SIGTERM, signal.SIGHUP),
                          on_signal=lambda count: graph.hurry() if count > 1 else None)
    reason = ''
    with presses:
        try:
            graph.start(specs)
            for name, argv in extra:  # any command (a driver, a wrapper): its whole group
                graph.start_process(name, argv, group=True)
        except (OSError, LookupError, ValueError) as exc:
            graph._report(f'error: {exc}')
            graph.stop()
            return 1
        graph._report(f'running {", ".join(graph.names)}'
                      + (f' for {run_time:g} s' if run_time > 0 else ' (Ctrl-C to stop)'))
        deadline = time.monotonic() + run_time if run_time > 0 else None
        reported: set[str] = set()
        while True:
            graph.changed.clear()
            for name, code in list(graph.early_exits.items()):
                if name not in reported:
                    reported.add(name)
                    graph._report(f'{name} exited early ({describe_returncode(code)})'
                                  + ('' if keep_going else '; shutting the others down '
                                     '(--keep-going to keep them running)'))
            if presses:
                reason = 'signal'
                break
            if graph.early_exits and not keep_going:
                reason = 'early exit'
                break
            if not graph.running():
                reason = 'all exited'
                break
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0:
                reason = 'run time'
                graph._report(f'run time of {run_time:g} s over: shutting down')
                break
            graph.changed.wait(0.1 if remaining is None else min(remaining, 0.1))
        codes = graph.stop()
    failures = []
    for name, code in codes.items():
        if name in graph.early_exits:
            failures.append(f'{name} (exited early, {describe_returncode(graph.early_exits[name])})')
        elif code not in CLEAN_STOP_CODES:
            failures.append(f'{name} ({describe_returncode(code)})')
            graph._report(f'{name} did not stop cleanly ({describe_returncode(code)})')
    if failures:
        graph._report(f'failed: {", ".join(failures)}')
    else:
        graph._report(f'all stopped cleanly ({reason})')
    return 1 if failures else 0
