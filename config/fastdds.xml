<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The Fast DDS profile of the processes cfc-run and cfc-bag replay start (they set
  FASTRTPS_DEFAULT_PROFILES_FILE to this file unless the environment already names a
  profile of its own). ROS QoS (reliability, history, depth, durability) still comes from
  the nodes: with RMW_FASTRTPS_USE_QOS_FROM_XML unset, rmw_fastrtps takes from here only
  what ROS QoS does not cover.

  heartbeatPeriod: how often a reliable writer asks its readers to acknowledge what it has
  sent while some of it is unacknowledged (Fast DDS's default: 3 s). A node that stops
  waits for its readers' acknowledgements (cfc_common.node_main.flush, 2 s at most), and an
  acknowledgement answers a heartbeat: with 3 s, each group of nodes a run stops in turn
  waited out the 2 s (a run's stop took 7-10 s; 1.8 s with 0.2 s, measured in
  docs/PERFORMANCE.md). A lost sample (over UDP between hosts) is repaired as soon.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="cfc_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>200000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
