<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile of every elbow node (elbow_common.dds.use_dds_profile sets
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

  2. User data over UDPv4 only, never shared memory. A shared-memory port is guarded by
     a mutex in the shared segment. With fk_node stopped (SIGSTOP) while its listener
     held that mutex, plant_sim_node's publish() of piston_lengths waited on it in
     SharedMemManager::Port::try_push for 1.00 s, and again on the next publish, until
     fk_node's lease ran out: the plant's whole 1 kHz loop, command timeout included,
     ran once a second (3 of 20 runs). The ~1 s plant freezes seen in about 1 of 10-30
     controller SIGKILLs are gone with the same change (0 of 20). rmw_fastrtps adds
     its own shared-memory transport in ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST mode
     whatever this file lists, so the transport list alone does not keep it out: the
     default unicast locator below (UDPv4, any address = every interface, well-known
     port) is what each participant announces for user data, so no writer is given a
     shared-memory locator to send to. Cost at 1 kHz (docs/performance.md): about
     +25 us median sensor-to-command latency and a few % of a core per node. Sends
     never block (non_blocking_send): a full socket buffer drops the datagram, as best
     effort does, and reliable topics resend.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>elbow_udp</transport_id>
        <type>UDPv4</type>
        <non_blocking_send>true</non_blocking_send>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="elbow_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>elbow_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <defaultUnicastLocatorList>
          <locator><udpv4/></locator>
        </defaultUnicastLocatorList>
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
