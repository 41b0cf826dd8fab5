<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile of every elbow node (node_tools.run sets
  FASTDDS_DEFAULT_PROFILES_FILE to this file unless the environment already names one).

  Only the discovery lease is changed. A node that dies without saying goodbye
  (SIGKILL, crash, power loss of its board) stays in every other participant's graph
  until the lease it announced runs out: 20 s by Fast DDS default. The plant counts
  the publishers of duty_cycles and refuses to move while there are two, so a crashed
  controller's ghost kept its restarted successor from commanding for ~18 s (measured).
  With a 2 s lease (announced every 0.5 s, by Fast DDS's own thread, so a busy Python
  callback does not delay it) the ghost is gone within 2 s, about the time a node takes
  to restart. A live node would have to miss four announcements in a row to be dropped.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <participant profile_name="elbow_participant" is_default_profile="true">
      <rtps>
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
