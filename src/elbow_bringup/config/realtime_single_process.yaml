# Real-time scheduling for deployment single_process (simulation only): the four nodes in
# elbow_container, one executor thread. elbow launch --deployment single_process --realtime,
# or ros2 launch elbow_bringup elbow.launch.py deployment:=single_process realtime:=true.
# Needs privileges (CAP_SYS_NICE / root, write access to /dev/cpu_dma_latency).
/**/elbow_container:
  ros__parameters:
    realtime_priority: 60
    cpu_affinity: '1'
    cpu_dma_latency_us: 0
