"""The 1 kHz benchmark's arithmetic (elbow_tools.benchmarks): how late and missed cycles,
latency windows and repeats are counted. The timings themselves are not tested (they
belong in the benchmark's printout); what is tested is that a known sequence of stamps and
counters gives the figures it must. (How the driver counts its cycles is CommandGuard's,
tested in elbow_driver.)"""

import math

import pytest

from elbow_tools import benchmarks as bm

MS = 1_000_000  # ns


def test_loop_cycles_are_the_plants_missed_cycles_with_their_parts():
    first = {'cycles': 1000, 'late_cycles': 5, 'commands': 990, 'late_commands': 3, 'missed_cycles': 8}
    last = {'cycles': 11000, 'late_cycles': 15, 'commands': 10980, 'late_commands': 23,
            'missed_cycles': 43}
    stats = bm.loop_cycle_stats(first, last)
    assert stats['loop_late_or_missed'] == 35  # counted once per cycle by the plant
    assert stats['loop_late_or_missed_fraction'] == pytest.approx(35 / 10000)
    assert stats['late_tick_fraction'] == pytest.approx(10 / 10000)
    assert stats['late_command_fraction'] == pytest.approx(20 / 10000)
    assert stats['no_command_fraction'] == pytest.approx(10 / 10000)


def test_extra_commands_do_not_hide_missing_ones():
    # a second commander's duty cycles would make commands > cycles: nothing negative
    zero = dict.fromkeys(('cycles', 'late_cycles', 'commands', 'late_commands', 'missed_cycles'), 0)
    stats = bm.loop_cycle_stats(zero, {**zero, 'cycles': 100, 'commands': 150})
    assert stats['no_command_fraction'] == 0 and stats['loop_late_or_missed'] == 0


def test_latency_windows_are_read_whole_and_non_overlapping():
    size = bm.latency_window_size()
    reports = [(float(k), {'latency_samples': str(n), 'latency_median_ms': str(m),
                           'latency_p99_ms': str(p), 'latency_max_ms': str(p + 1)})
               for k, (n, m, p) in enumerate([(size // 2, 9.0, 9.0),  # before the start: ignored
                                              (size + 10, 0.4, 0.8), (size + 500, 7.0, 7.0),  # overlaps
                                              (2 * size + 20, 0.5, 1.2), (3 * size + 30, 0.3, 0.9)])]
    out = bm.windowed(reports, 'latency', start_samples=0)
    assert out['windows'] == 3
    assert out['median_ms'] == pytest.approx(0.4)  # median of 0.4, 0.5, 0.3
    assert out['p99_ms'] == pytest.approx(1.2)  # the worst window


def test_a_run_shorter_than_a_window_reports_its_last_figures_flagged():
    out = bm.windowed([(0.0, {'latency_samples': '10', 'latency_median_ms': '0.5',
                              'latency_p99_ms': '0.9', 'latency_max_ms': '1.0'})], 'latency', 0)
    assert out == {'median_ms': 0.5, 'p99_ms': 0.9, 'max_ms': 1.0, 'windows': 0}
    assert bm.windowed([], 'latency', 0) == {}


def test_repeats_are_summarised_by_their_median():
    runs = [{'config': 'events/best_effort', 'sensor_rate_hz': r, 'latency': {'median_ms': m}}
            for r, m in ((990.0, 0.4), (995.0, 0.9), (999.0, 0.5))]
    out = bm.aggregate(runs)
    assert out['sensor_rate_hz'] == 995.0 and out['latency']['median_ms'] == 0.5
    assert out['config'] == 'events/best_effort' and out['repeats'] == 3


@pytest.mark.parametrize('variant, realtime', [('rt', True), ('rt_diag', True), ('', False),
                                               ('udp', False), ('rtx', False)])
def test_realtime_variants_are_rt_and_rt_underscore(variant, realtime):
    assert bm.is_realtime(variant) is realtime


def test_table_rows_carry_the_loop_counts_and_the_cpu_of_every_process():
    report = {'graph': {'container:events/best_effort@rt': {
        'sensor_rate_hz': 998.0, 'loop_late_or_missed_fraction': 0.004,
        'plant_late_fraction': 0.001, 'latency': {'median_ms': 0.4, 'p99_ms': 0.7},
        'fk_processing': {'median_ms': 0.07, 'p99_ms': 0.2}, 'fk_compute': {'median_ms': 0.05, 'p99_ms': 0.1},
        'cpu_percent': {'elbow_container': 25.0, 'plant_sim_node': 10.0},
        'cpu_us_per_cycle_loop_total': 350.7, 'load_average': [0.5, 0.6]}},
        'pingpong': {'events/best_effort@rt': {'rtt_median_ms': 0.1, 'rtt_p99_ms': 0.2}}}
    row = bm.table(report).splitlines()[2]
    assert row.startswith('| container:events/best_effort@rt | 998.0 | 0.400 | 0.100 | 0.400 / 0.700 | '
                          '70.0 / 200.0 (50.0 / 100.0) | elbow_container 25, plant_sim_node 10 | 351 | '
                          '0.100 / 0.200 |')
    assert math.isclose(float(row.split('|')[-2]), 0.5)


def test_table_rows_carry_the_host_floor_before_them_and_the_steal_in_their_window():
    report = {'graph': {'single_process:events/best_effort': {
        'sensor_rate_hz': 996.0, 'load_average': [0.5, 0.6],
        'host_floor': {'rate_hz': 997.25, 'late_tick_fraction': 0.0011},
        'steal_percent': {'cpu0': 0.3, 'cpu1': 0.0}}, 'processes:events/best_effort': {
        'sensor_rate_hz': 990.0, 'load_average': [0.5, 0.6]}}}
    with_floor, without = bm.table(report).splitlines()[2:4]
    assert '| 997.2, 0.110 | cpu0 0.30, cpu1 0.00 | 0.5 |' in with_floor
    assert '| n/a, n/a |  | 0.5 |' in without  # --host-floor-duration 0, an older report


@pytest.mark.parametrize('deployment, plant_process, priority, cpus', [
    ('single_process', 'elbow_container', '60', '1'), ('processes', 'plant_sim_node', None, None)])
def test_the_host_floor_runs_on_the_sensor_rate_with_the_plants_real_time_scheduling(
        deployment, plant_process, priority, cpus):
    from elbow_bringup.graph import elbow_graph, process_of, realtime_file
    from elbow_common.parameter_files import load_ros_parameters
    specs = elbow_graph(realtime=True, deployment=deployment)
    assert process_of(specs, 'plant_sim_node') == plant_process
    expected = load_ros_parameters(realtime_file(deployment), plant_process)
    if priority is not None:  # the shipped single_process file, as docs/performance.md quotes it
        assert (str(expected['realtime_priority']), expected['cpu_affinity']) == (priority, cpus)
    args = bm.parse_args(['--host-floor-duration', '7', '--rate', '500'])
    rt = bm.host_floor_command(args, deployment, 'rt', specs)
    assert rt[rt.index('--duration') + 1] == '7.0' and rt[rt.index('--rate') + 1] == '500.0'
    assert rt[rt.index('--realtime-priority') + 1] == str(expected['realtime_priority'])
    assert rt[rt.index('--cpu-affinity') + 1] == str(expected['cpu_affinity'])
    assert rt[rt.index('--cpu-dma-latency-us') + 1] == str(expected['cpu_dma_latency_us'])
    plain = bm.host_floor_command(bm.parse_args([]), deployment, '', specs)
    assert '--realtime-priority' not in plain
    assert float(plain[plain.index('--rate') + 1]) == bm.sensor_rate_hz(bm.parse_args([])) == 1000.0


def test_configs_name_their_deployment():
    args = bm.parse_args(['--configs', 'events/best_effort,single_process:events/reliable@rt'])
    assert args.config_list == [('single_process', 'events', 'best_effort', ''),
                                ('single_process', 'events', 'reliable', 'rt')]
    assert bm.config_name(*args.config_list[1]) == 'single_process:events/reliable@rt'
    with pytest.raises(SystemExit):
        bm.parse_args(['--configs', 'cloud:events/best_effort'])


def test_the_json_path_is_checked_before_the_run_not_after_it(tmp_path, capsys):
    target = tmp_path / 'runs' / 'bench.json'
    assert bm.parse_args(['--json', str(target)]).json == str(target)
    assert target.parent.is_dir() and not target.exists()  # the folder made, nothing written
    for unwritable in (tmp_path, tmp_path / 'runs' / 'bench.json' / 'x'):
        target.write_text('')  # a file where the second wants a folder
        with pytest.raises(SystemExit):
            bm.parse_args(['--json', str(unwritable)])
        assert '--json:' in capsys.readouterr().err


def test_the_benchmark_reads_the_host_floor_from_a_process_of_its_own():
    from elbow_bringup.graph import elbow_graph
    args = bm.parse_args(['--host-floor-duration', '0.1'])
    lines = []
    floor = bm.run_host_floor(args, 'single_process', '', elbow_graph(), lines.append)
    assert floor['period_s'] == pytest.approx(1e-3) and floor['scheduling'] == {}
    assert floor['ticks'] >= 1 and floor['ticks'] + floor['skipped_periods'] >= 100
    assert lines and lines[0].startswith('  host floor: ')
