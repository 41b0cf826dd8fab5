<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile of every elbow node (node_tools.run sets
  FASTDDS_DEFAULT_PROFILES_FILE to this file unless the environment already names one).
  Two changes from Fast DDS's defaults, both about how the graph fails (measured in
  tests/test_faults.py and docs/safety.md, "Faults"):

  1. Discovery lease 2 s (default 20 s). A node that dies without saying goodbye
     (SIGKILL, crash, power loss of its board) stays in every other participant's graph
     until the lease it announced runs out. The plant counts the publishers of
     duty_cycles and refuses to move while there are two, so a crashed controller's
     ghost kept its restarted successor from commanding for ~18 s. With 2 s (announced
     every 0.5 s by Fast DDS's own thread, so a busy Python callback does not delay it)
     the ghost is gone about when a node has restarted; a live node would have to miss
     four announcements in a row to be dropped.

  2. Shared-memory transport with a 20 ms port health check (default 1000 ms). When a
     reader hangs (SIGSTOP, deadlock) its shared-memory port fills, and the writer's
     send then waits for the port's health check: with the default, plant_sim_node's
     publish() of piston_lengths blocked for 1.0 s at a time (2 of 5 runs with fk_node
     stopped; 0 of 8 with 20 ms) -- its whole 1 kHz loop, command timeout included,
     frozen. UDPv4 (loopback) stays as the second transport, as in the default set.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>elbow_shm</transport_id>
        <type>SHM</type>
        <healthy_check_timeout_ms>20</healthy_check_timeout_ms>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>elbow_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="elbow_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>elbow_shm</transport_id>
          <transport_id>elbow_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>2</sec><nanosec>0</nanosec></leaseDuration>
            <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
