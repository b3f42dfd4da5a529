<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS (rmw_fastrtps_cpp, Fast DDS 2.14) profile of trussbot for modules on several hosts,
  or several network namespaces of one host: the writer settings of fastdds_admm.xml (which says
  why), and UDPv4 as the only transport.

  Fast DDS' built-in transports are UDPv4 and shared memory; two participants that find each
  other "on the same host" (by their GUID prefix) talk over shared memory, which network
  namespaces do not separate (/dev/shm is shared). With this profile every sample goes over UDP
  through the network interfaces, so a namespace's link, its packet filter and its loss apply to
  all of its DDS traffic. Between real hosts it changes nothing but the missing shared-memory
  shortcut for nodes that share a host. Use it with
    FASTRTPS_DEFAULT_PROFILES_FILE=<share>/truss_util/config/fastdds_udp.xml
    ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
  (docs/multihost.md).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>trussbot_udpv4</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="trussbot_udp_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>trussbot_udpv4</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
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
