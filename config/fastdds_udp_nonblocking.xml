<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for a graph spread over several hosts (rmw_fastrtps_cpp):
  UDPv4 only (no shared-memory transport, so local and remote readers take the same path) and
  non-blocking sends. Without non_blocking_send, a publisher whose network link loses its carrier
  blocks inside publish() until the link returns (measured here: 1.7 s of a 2 s outage), and with it
  the node's timers: a controller could not even command zero torque. With it, samples that do not
  fit the socket buffer are dropped instead (a RELIABLE reader gets them repaired if the writer still
  holds them).

  Use:  export FASTRTPS_DEFAULT_PROFILES_FILE=<prefix>/share/rukf_ros/config/fastdds_udp_nonblocking.xml
  (Fast DDS 2.x, as shipped with Jazzy, reads FASTRTPS_DEFAULT_PROFILES_FILE.)
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>rukf_udpv4_nonblocking</transport_id>
      <type>UDPv4</type>
      <non_blocking_send>true</non_blocking_send>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="rukf_udpv4_nonblocking" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>rukf_udpv4_nonblocking</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
