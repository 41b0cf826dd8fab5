# Real-time scheduling of the 1 kHz loop for deployment container: reference, fk and
# controller in elbow_container, the plant (or the hardware driver) in its own process.
# elbow launch --deployment container --realtime, or ros2 launch elbow_bringup
# elbow.launch.py deployment:=container realtime:=true. Sections use /**/<node>.
#
# - plant_sim_node (or the driver) is the loop's clock: the highest priority, on core 0.
# - The container's nodes share one executor thread: it runs on core 1 alone (its caches
#   stay warm), just below the plant's priority.
# - cpu_dma_latency_us 0: CPUs poll when idle instead of sleeping (a dedicated board only).
# Every setting needs privileges (CAP_SYS_NICE / root, write access to
# /dev/cpu_dma_latency); without them the process refuses to start and says why.
/**/plant_sim_node:
  ros__parameters:
    realtime_priority: 60
    cpu_affinity: '0'
    cpu_dma_latency_us: 0
/**/elbow_container:
  ros__parameters:
    realtime_priority: 50
    cpu_affinity: '1'
    cpu_dma_latency_us: 0
