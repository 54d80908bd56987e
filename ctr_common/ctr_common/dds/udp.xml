<?xml version="1.0" encoding="UTF-8" ?>
<!--
  ctr-stent's Fast DDS participant profile across hosts (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET or
  SYSTEM_DEFAULT): UDPv4 on every interface and no shared-memory transport, for the reason given in
  localhost_udp.xml (a 1 kHz loop must not wait on another process's shared-memory port mutex).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>ctr_udp</transport_id>
      <type>UDPv4</type>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="ctr_stent_udp" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>ctr_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
