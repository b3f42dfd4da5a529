<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS (rmw_fastrtps_cpp, Fast DDS 2.14) profile of trussbot, set by scripts/env.sh through
  FASTRTPS_DEFAULT_PROFILES_FILE / FASTDDS_DEFAULT_PROFILES_FILE.

  Only settings that ROS QoS does not control are changed: rmw_fastrtps applies the ROS QoS of
  each endpoint (reliability, history/depth, durability, liveliness, deadline) on top of these
  default profiles, so every topic keeps the QoS of truss_util.qos.

  The consensus-ADMM exchange sends a small message per agent and round to each neighbour, and
  every round needs every message (reliable). With the default piggybacked HEARTBEAT on every
  DATA, each reader answers each message with an ACKNACK: twice the RTPS traffic, and a wake-up of
  the writer's receive thread per message and reader. Here a writer announces its state with a
  periodic HEARTBEAT only (every 50 ms), so a lost sample (rare over shared memory: a full port
  queue) is repaired within about 50 ms instead of costing an ACKNACK per message.

  nackSupressionDuration (default 0): a reliable writer restarts its NACK-suppression timer on
  every sample it sends, and with a zero duration the timer fires at once, so every publish wakes
  the writer's event thread (dds.ev) and contends for the writer's mutex. With 20 ms the timer is
  still pending at the next publish of a 100+ Hz round loop: in a 1-writer/3-reader test here the
  writer's CPU per publish fell from 117-123 us to 85-87 us and the event thread's from 18-20 us
  to 1-2 us. The cost: a retransmission request that arrives within 20 ms of a sample is served
  after the 20 ms.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="trussbot_default_writer" is_default_profile="true">
    <qos>
      <disable_heartbeat_piggyback>true</disable_heartbeat_piggyback>
    </qos>
    <times>
      <nackSupressionDuration>
        <sec>0</sec>
        <nanosec>20000000</nanosec>
      </nackSupressionDuration>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
  <publisher profile_name="trussbot_default_publisher" is_default_profile="true">
    <qos>
      <disable_heartbeat_piggyback>true</disable_heartbeat_piggyback>
    </qos>
    <times>
      <nackSupressionDuration>
        <sec>0</sec>
        <nanosec>20000000</nanosec>
      </nackSupressionDuration>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </publisher>
</profiles>
