"""Repeat the fault scenarios of the graph tests N times on the real graph and print a
markdown table: fault, detection time (median, max), what the valves did, whether any
out-of-bounds sample (duty outside [-1, 1] or not finite, non-finite length) reached a
topic, and the one figure that says the fault was handled. It prints figures; it asserts
nothing (the graph tests in tests/ assert the behaviour, tests/timing/ the times).

    source env.sh
    python -m elbow_integration_tests.fault_table -n 3 [--only controller,fk] [--json out.json]
        [--deployment processes|container|single_process]
    python -m elbow_integration_tests.fault_table --table-from out.json   # print it again

The run gets its own ROS domain and localhost discovery (``elbow_common.testing.isolate_dds``;
``ELBOW_TEST_DOMAIN_ID`` chooses the domain). ``--deployment`` is the graph every scenario
brings up; a scenario whose target shares a process with another node in that deployment
is left out (and listed). The ``controller_container`` row is always the container
deployment: the separate plant must close the valves when the control process dies.

Detection time, per fault (from header stamps, so the watcher's own lag is out, except
where an arrival is said):
  process holding the controller SIGKILL  last moving duty_cycles stamp -> first piston
                       sample of the held position
  fk SIGKILL / SIGSTOP, stall  last controller cycle's measurement stamp -> first f = 0 command
  plant SIGKILL        last controller cycle's measurement stamp -> first TIMEOUT state
  second commander / reference  rogue writer matched (seen by the watcher) -> the node's
                       report of the conflict (its arrival)
  second sensor        rogue writer matched -> the consumer's report naming both (its stamp)
  emergency stop       service call -> first piston sample of the held position
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Callable, Iterator

DEPLOYMENTS = ('processes', 'container', 'single_process')
ALL = frozenset(DEPLOYMENTS)
SEPARATE_PLANT = frozenset({'processes', 'container'})  # the plant in a process of its own
PROCESSES = frozenset({'processes'})  # fk and the controller in processes of their own


# --------------------------------------------------------------------------------------
# the scenarios: key -> (deployments it means something in, runner)
# A runner(graph, watch, deployment) yields (kind, result) for each fault it injected.
# --------------------------------------------------------------------------------------

def scenarios() -> dict[str, tuple[frozenset, Callable[..., Iterator[tuple[str, dict]]]]]:
    from elbow_msgs.msg import Topics

    from elbow_integration_tests import harness as fh

    def controller(g, w, d):
        yield 'controller_killed', fh.scenario_controller_killed(g, w, deployment=d)

    def controller_container(g, w, d):
        yield 'controller_killed', fh.scenario_controller_killed(g, w, deployment='container')

    def fk(how):
        def run(g, w, d):
            yield 'fk_lost', fh.scenario_fk_lost(g, w, how)
        return run

    def plant(g, w, d):
        yield 'plant_restart', fh.scenario_plant_restart(g, w, deployment=d)

    def lossy(delay_s):
        def run(g, w, d):
            yield 'lossy', fh.scenario_lossy(g, w, drop=0.3, delay_s=delay_s)
        return run

    def sources(g, w, d):
        specs = fh.bring_up(g, w, fh.sine_graph(d))
        yield 'second_commander', fh.scenario_second_commander(g, w, specs)
        yield 'second_reference', fh.scenario_second_reference(g, w, specs)

    def spoofed(g, w, d):
        # issue 15: a name equal to the checking node's own once got past the interlock
        specs = fh.bring_up(g, w, fh.sine_graph(d))
        yield 'second_commander', fh.scenario_second_commander(g, w, specs, rogue_name=fh.PLANT)
        yield 'second_commander', fh.scenario_second_commander(g, w, specs, rogue_name=fh.CONTROLLER)
        yield 'second_reference', fh.scenario_second_reference(g, w, specs, rogue_name=fh.CONTROLLER)

    def estop(g, w, d):
        specs = fh.bring_up(g, w, fh.sine_graph(d))
        yield 'estop', fh.scenario_estop(g, w, fh.CONTROLLER, specs)
        yield 'estop', fh.scenario_estop(g, w, fh.PLANT, specs)

    def rogue_sensor(topic, lead_s):
        def run(g, w, d):
            yield 'rogue_sensor', fh.scenario_rogue_sensor(g, w, topic, lead_s, deployment=d)
        return run

    def stall(target):
        def run(g, w, d):
            yield 'stall', fh.scenario_resume_after_stall(g, w, target, deployment=d)
        return run

    return {
        'controller': (ALL - {'single_process'}, controller),
        'controller_container': (ALL - {'container'}, controller_container),
        'fk': (PROCESSES, fk('kill')),
        'fk_hang': (PROCESSES, fk('hang')),
        'plant': (SEPARATE_PLANT, plant),
        'lossy': (PROCESSES, lossy(0.005)),
        'lossy10': (PROCESSES, lossy(0.01)),
        'lossy20': (PROCESSES, lossy(0.02)),
        'sources': (ALL, sources),
        'spoofed': (ALL, spoofed),
        'rogue_lengths': (ALL, rogue_sensor(Topics.PISTON_LENGTHS, 0.0)),
        'rogue_lengths_ahead': (ALL, rogue_sensor(Topics.PISTON_LENGTHS, 0.005)),
        'rogue_angles': (ALL, rogue_sensor(Topics.MEASURED_ANGLES, 0.0)),
        'rogue_angles_ahead': (ALL, rogue_sensor(Topics.MEASURED_ANGLES, 0.005)),
        'stall_plant': (SEPARATE_PLANT, stall('plant_sim_node')),
        'stall_fk': (PROCESSES, stall('fk_node')),
        'estop': (ALL, estop),
    }


# --------------------------------------------------------------------------------------
# formatting (pure: tests/test_fault_table.py)
# --------------------------------------------------------------------------------------

def _um(metres: float) -> str:
    return f'{metres * 1e6:.0f} um'


def _ms(seconds) -> str:
    return 'n/a' if seconds is None else f'{seconds * 1e3:.0f} ms'


def _mm_s(speed: float) -> str:
    return f'{speed * 1e3:.0f} mm/s'


def _modes(modes) -> str:
    """Controller modes by name: 'TIMEOUT/FAULT'."""
    from elbow_msgs.msg import ControllerState
    names = {getattr(ControllerState, n): n[len('MODE_'):] for n in dir(ControllerState)
             if n.startswith('MODE_')}
    return '/'.join(names.get(m, str(m)) for m in modes) or 'none'


def _note_controller_killed(r: dict) -> str:
    text = (f"plant closed after {_ms(r['plant_silence_s'])} without a command (timeout "
            f"{_ms(r['timeout_s'])}); arm held to {_um(r['residual_m'])}")
    if 'fresh_pid_mismatch' in r:
        first = (f"first cycle a fresh PID's (mismatch {r['fresh_pid_mismatch']:.0e})"
                 if r['first_mode_after_restart_waiting'] else 'first cycle not seen')
        replay = r['replay']
        text += (f"; new controller: {first}, {len(replay['unexplained'])}/{replay['checked']} "
                 f"cycles after it differ from a fresh PID's; plant follows it "
                 f"{r['plant_follows_after_kill_s']:.1f} s after the kill")
    return text


def _note_fk_lost(r: dict) -> str:
    return (f"held to {_um(r['hold_deviation_m'])}; error after resume "
            f"{r['error_after_resume_deg']:.2f} deg (before {r['error_before_deg']:.2f})")


def _note_plant_restart(r: dict) -> str:
    replay = r['replay']
    unexplained = len(replay['unexplained'])
    return (f"no integration while away (max i {r['max_abs_i_during']:.0f}); "
            f"{unexplained}/{replay['checked']} cycles after return differ from a fresh PID's "
            f"({replay['mismatches'] - unexplained} more where a state was lost on the way)")


def _note_lossy(r: dict) -> str:
    return (f"error p99 {r['lossy_p99_deg']:.2f} deg, RMS {r['lossy_rms_deg']:.2f} (clean link, "
            f"same run: {r['baseline_p99_deg']:.2f}, {r['baseline_rms_deg']:.2f}); "
            f"{r['running_fraction_lossy']:.1%} of cycles RUNNING (clean: {r['running_fraction_base']:.1%})")


def _note_second_commander(r: dict) -> str:
    return (f"arm held to {_um(r['hold_deviation_m'])} while the controller kept commanding "
            f"({r['commands_refused']} commands refused); still latched after the rogue left "
            f"({_um(r['latched_deviation_m'])}); following again {_ms(r['resumed_after_reset_s'])} "
            f"after ~/reset")


def _note_second_reference(r: dict) -> str:
    return (f"{_modes(r['modes_during'])} while both spoke (max |f| {r['max_abs_duty_during']:g}), "
            f"{_modes(r['modes_after_gone'])} after the rogue left; RUNNING "
            f"{_ms(r['resumed_after_reset_s'])} after ~/reset")


def _note_estop(r: dict) -> str:
    return (f"latched 1 s to {_um(r['latched_deviation_m'])}; reset: {r['reset'][0]}, second "
            f"reset refused: {not r['reset_again']}")


def _note_rogue_sensor(r: dict) -> str:
    before = f" ({r['drift_before_deg']:.2f} in the 0.5 s before it)" if 'drift_before_deg' in r else ''
    return (f"arm moved {r['max_drift_deg']:.2f} deg{before}; "
            f"{r['running_during']} RUNNING cycles meanwhile ({_modes(r['modes_during'])}); "
            f"RUNNING again {_ms(r['resumed_after_s'])} after the rogue left")


def _note_stall(r: dict) -> str:
    return (f"piston speed in the 0.5 s after the resume {_mm_s(r['resume_max_speed_m_s'])} "
            f"(the 2 s before: {_mm_s(r['normal_max_speed_m_s'])}); tracked reference at up to "
            f"{r['resume_max_reference_rate_rad_s']:.2f} rad/s (limit {r['resume_max_rate_rad_s']:g}), "
            f"error up to {r['resume_max_error_deg']:.1f} deg (before: {r['before_max_error_deg']:.1f})")


NOTES: dict[str, Callable[[dict], str]] = {
    'controller_killed': _note_controller_killed, 'fk_lost': _note_fk_lost,
    'plant_restart': _note_plant_restart, 'lossy': _note_lossy,
    'second_commander': _note_second_commander, 'second_reference': _note_second_reference,
    'estop': _note_estop, 'rogue_sensor': _note_rogue_sensor, 'stall': _note_stall,
}


def note(r: dict) -> str:
    """The one figure beyond detection that says whether the fault was handled."""
    return NOTES[r['kind']](r)


TABLE_HEAD = ('| fault | detection median | detection max | valves | out-of-bounds samples on a topic '
              '| also measured (last run) |', '|---|---|---|---|---|---|')


def table(results: dict[str, list[dict]]) -> list[str]:
    """The markdown table of ``results`` (fault -> one dict per run; a failed run is
    ``{'error': text}``), one row per fault, in order."""
    lines = list(TABLE_HEAD)
    for fault, runs in results.items():
        ok = [r for r in runs if 'error' not in r]
        failed = len(runs) - len(ok)
        if not ok:
            lines.append(f"| {fault} | - | - | - | - | {failed} of {len(runs)} runs failed: "
                         f"{_cell(runs[0]['error'])} |")
            continue
        det = [r['detection_s'] for r in ok if r.get('detection_s') is not None]
        bad = sum(len(r['out_of_bounds']) for r in ok)
        runs_text = f"{len(ok)} runs{f', {failed} failed' if failed else ''}"
        lines.append(f"| {fault} | {_ms(statistics.median(det)) if det else 'n/a'} | "
                     f"{_ms(max(det)) if det else 'n/a'} | {ok[-1]['valves']} | "
                     f"{'none' if not bad else bad} ({runs_text}) | {_cell(note(ok[-1]))} |")
    return lines


def _cell(text: str, limit: int = 300) -> str:
    """``text`` as one markdown table cell: one line, no column separators, bounded."""
    text = ' '.join(text.split()).replace('|', '/')
    return text if len(text) <= limit else text[:limit - 3] + '...'


def choose(keys: str, deployment: str, known: dict) -> tuple[list[str], list[str]]:
    """(scenario keys to run, keys left out because ``deployment`` has no such fault) for
    ``--only keys`` (comma-separated; empty: all). ValueError names an unknown key or a
    key asked for in a deployment where it means nothing."""
    wanted = [k for k in keys.split(',') if k] or list(known)
    unknown = [k for k in wanted if k not in known]
    if unknown:
        raise ValueError(f"unknown scenario(s) {', '.join(unknown)}; known: {', '.join(known)}")
    chosen = [k for k in wanted if deployment in known[k][0]]
    left_out = [k for k in wanted if k not in chosen]
    if keys and left_out:
        raise ValueError(f"{', '.join(left_out)}: not a fault of the {deployment} deployment "
                         '(the target shares a process with another node there)')
    return chosen, left_out


def _json_default(value):
    return float(value) if hasattr(value, '__float__') else str(value)


# --------------------------------------------------------------------------------------
# the run
# --------------------------------------------------------------------------------------

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='python -m elbow_integration_tests.fault_table',
                                 description=__doc__.splitlines()[0])
    ap.add_argument('-n', type=int, default=5, help='repetitions of each scenario (default 5)')
    ap.add_argument('--only', default='', help='comma-separated subset of the scenarios')
    ap.add_argument('--json', default='', help='also write every measurement to this file')
    ap.add_argument('--deployment', choices=DEPLOYMENTS, default='processes',
                    help='the graph each scenario brings up (default processes)')
    ap.add_argument('--table-from', metavar='JSON', default='',
                    help='run nothing: print the table of a run saved with --json')
    args = ap.parse_args(argv)
    if args.table_from:
        saved = json.loads(Path(args.table_from).read_text())
        print(f"\n{saved['summary']}\n")
        print('\n'.join(table(saved['results'])))
        return 0

    from elbow_common.testing import isolate_dds
    domain = isolate_dds()  # before anything here imports rclpy (the harness does)

    from elbow_tools.launcher import LaunchedGraph
    from elbow_tools.observer import Observer

    from elbow_integration_tests import harness as fh

    known = scenarios()
    try:
        chosen, left_out = choose(args.only, args.deployment, known)
    except ValueError as exc:
        ap.error(str(exc))
    load_before = os.getloadavg()
    started = time.time()
    results: dict[str, list[dict]] = {}
    with Observer('elbow_fault_table') as observer:
        watch = fh.Watch(observer)  # one for the whole run (see harness.Watch)
        for key in chosen:
            for i in range(args.n):
                graph = LaunchedGraph(echo=False)
                watch.reset(graph)
                try:
                    for kind, r in known[key][1](graph, watch, args.deployment):
                        r['kind'] = kind
                        results.setdefault(r['fault'], []).append(r)
                        print(f"[{time.time() - started:6.0f} s] {r['fault']} #{i + 1}: detection "
                              f"{_ms(r.get('detection_s'))}", file=sys.stderr, flush=True)
                except Exception as exc:  # a scenario's wait or check: recorded, the run goes on
                    results.setdefault(f'{key} (scenario failed)', []).append(
                        {'error': f'{type(exc).__name__}: {exc}'})
                    print(f'{key} #{i + 1} FAILED: {type(exc).__name__}: {exc}', file=sys.stderr, flush=True)
                finally:
                    graph.stop()
                    watch.reset()
    load_after = os.getloadavg()
    minutes = (time.time() - started) / 60

    head = (f'{args.n} runs of each scenario, deployment {args.deployment}, {os.cpu_count()} cores, '
            f'load average (1/5/15 min) {_load(load_before)} before, {_load(load_after)} after, '
            f'ROS_DOMAIN_ID={domain}, {minutes:.1f} min in all, '
            f'{time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(started))}')
    if left_out:
        head += f"; not in this deployment: {', '.join(left_out)}"
    if args.json:
        Path(args.json).write_text(json.dumps(
            {'argv': sys.argv[1:] if argv is None else list(argv), 'summary': head,
             'load_before': load_before, 'load_after': load_after, 'results': results},
            indent=1, default=_json_default))
    print(f'\n{head}\n')
    print('\n'.join(table(results)))
    return 0


def _load(load: tuple[float, float, float]) -> str:
    return '/'.join(f'{x:.1f}' for x in load)


if __name__ == '__main__':
    sys.exit(main())
