<?xml version="1.0" encoding="UTF-8" ?>
<!--
  ctr-stent's Fast DDS participant profile on one host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), where the IPv6
  loopback works (ctr_common.dds checks; else localhost_udp4.xml).

  Data by UDPv6 on ::1, discovery by UDPv4 on 127.0.0.1:
  - No shared memory.  Every participant announces UDPv6 ::1 as its only unicast data locator, so no participant
    sends data through a shared-memory port.  A 1 kHz loop that publishes into another process's shared-memory
    port takes that port's interprocess mutex, and a normal-priority thread of the other process that holds it
    while preempted stalled the loop 10-330 ms (boost interprocess_mutex::lock in SharedMemManager::Port::try_push),
    up to 1 s when its holder was killed (ctr_common/dds.py).
  - One copy of every sample.  Under LOCALHOST rmw_fastrtps adds a shared-memory and a UDPv4 transport of its own,
    whatever the XML says.  Fast DDS sends a sample through every transport that supports the reader's locator, so
    a UDPv4 transport of ours beside rmw's would send each sample twice (localhost_udp4.xml does, measured with a
    packet capture on lo: two datagrams per servo_jv sample, one per transport).  Data on UDPv6 goes through this
    transport alone; rmw's UDPv4 transport carries discovery, and the data of the readers listed below.
  - Socket buffers of 4 MiB (net.core.rmem_max here) hold several camera frames.
  - The 1 kHz streams' writers do not ask for positive acknowledgements (disablePositiveAcks): the QoS stays
    RELIABLE (a reader still asks again for what it missed), but no reader answers every heartbeat with an
    ACKNACK (about 167 a second per 1 kHz stream before).  A writer keeps a sample 1 s for a late NACK.  The
    same for the streams at 50-100 Hz with several readers each (controller/state, sim/ground_truth,
    sim/stent_depth, sim/wire_depth): with a keep-last history every write carries a heartbeat, and each reader
    answered it.
    Not for estop: a latched command whose last sample must reach a reader that joins later.
  - /joy's readers also listen on UDPv4 127.0.0.1, so that a joystick driver started outside the project
    (ROS's joy_node, without this profile) reaches teleop; every other reader expects its writers to use this
    profile (README, "Network: loopback only, unless you opt in").
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>ctr_udp6_loopback</transport_id>
      <type>UDPv6</type>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
      <interfaceWhiteList>
        <address>::1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="ctr_stent_localhost_udp" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>ctr_udp6_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <defaultUnicastLocatorList>
        <locator>
          <udpv6>
            <address>::1</address>
          </udpv6>
        </locator>
      </defaultUnicastLocatorList>
    </rtps>
  </participant>
  <data_writer profile_name="/servo_jv">
    <qos>
      <disablePositiveAcks><enabled>true</enabled><duration><sec>1</sec></duration></disablePositiveAcks>
    </qos>
  </data_writer>
  <data_writer profile_name="/measured_js">
    <qos>
      <disablePositiveAcks><enabled>true</enabled><duration><sec>1</sec></duration></disablePositiveAcks>
    </qos>
  </data_writer>
  <data_writer profile_name="/measured_js/throttled">
    <qos>
      <disablePositiveAcks><enabled>true</enabled><duration><sec>1</sec></duration></disablePositiveAcks>
    </qos>
  </data_writer>
  <data_writer profile_name="/sim/true_js">
    <qos>
      <disablePositiveAcks><enabled>true</enabled><duration><sec>1</sec></duration></disablePositiveAcks>
    </qos>
  </data_writer>
  <data_writer profile_name="/controller/state">
    <qos>
      <disablePositiveAcks><enabled>true</enabled><duration><sec>1</sec></duration></disablePositiveAcks>
    </qos>
  </data_writer>
  <data_writer profile_name="/sim/ground_truth">
    <qos>
      <disablePositiveAcks><enabled>true</enabled><duration><sec>1</sec></duration></disablePositiveAcks>
    </qos>
  </data_writer>
  <data_writer profile_name="/sim/stent_depth">
    <qos>
      <disablePositiveAcks><enabled>true</enabled><duration><sec>1</sec></duration></disablePositiveAcks>
    </qos>
  </data_writer>
  <data_writer profile_name="/sim/wire_depth">
    <qos>
      <disablePositiveAcks><enabled>true</enabled><duration><sec>1</sec></duration></disablePositiveAcks>
    </qos>
  </data_writer>
  <data_reader profile_name="/joy">
    <unicastLocatorList>
      <locator>
        <udpv4>
          <address>127.0.0.1</address>
        </udpv4>
      </locator>
    </unicastLocatorList>
  </data_reader>
</profiles>
