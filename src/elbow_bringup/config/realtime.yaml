# Real-time scheduling of the 1 kHz loop, one node per process (deployment processes):
# elbow launch --realtime, ros2 launch elbow_bringup elbow.launch.py realtime:=true, or
# --params-file this file. Sections use /**/<node> so they apply in any namespace.
# Measured on a 2-core machine in docs/performance.md; edit the CPU numbers for yours
# (taskset -c syntax, quoted: they are strings).
#
# - plant_sim_node (or the hardware driver) is the loop's clock: the highest priority,
#   so its 1 ms tick preempts everything else on its core.
# - fk_node alone on the second core: its caches stay warm (its callback is ~3x faster
#   than when it shares a core with other processes).
# - controller_node shares the plant's core; reference_node is not real-time at all
#   (the controller's first-order hold covers a late reference sample) and runs on the
#   fk core at normal priority, where any loop node preempts it.
# - cpu_dma_latency_us 0: CPUs poll when idle instead of sleeping, so a wake-up costs no
#   sleep-state exit and the caches stay warm (costs idle power: a dedicated board only).
# Every setting needs privileges (CAP_SYS_NICE / root, write access to
# /dev/cpu_dma_latency); without them the node refuses to start and says why.
/**/plant_sim_node:
  ros__parameters:
    realtime_priority: 60
    cpu_affinity: '0'
    cpu_dma_latency_us: 0
/**/fk_node:
  ros__parameters:
    realtime_priority: 50
    cpu_affinity: '1'
    cpu_dma_latency_us: 0
/**/controller_node:
  ros__parameters:
    realtime_priority: 50
    cpu_affinity: '0'
    cpu_dma_latency_us: 0
/**/reference_node:
  ros__parameters:
    realtime_priority: 0
    cpu_affinity: '1'
