<?xml version="1.0" encoding="UTF-8" ?>
<!--
  ctr-stent's Fast DDS participant profile on one host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) where the IPv6
  loopback does not work (else localhost_udp.xml, which says why that one is better: here rmw_fastrtps's UDPv4
  transport and this one both send every sample):
  every participant listens for data on UDPv4 127.0.0.1 only, so no participant opens a shared-memory
  port and every writer sends by UDP.  Why (ctr_common/dds.py): a 1 kHz loop that publishes into another
  process's shared-memory port takes that port's interprocess mutex, and a normal-priority thread of the
  other process that holds it while preempted stalls the loop for tens to hundreds of milliseconds (boost
  interprocess_mutex::lock in SharedMemManager::Port::try_push), for 1 s when its holder is killed.
  rmw_fastrtps still adds its own shared-memory transport under LOCALHOST; with no shared-memory locator
  announced by anyone it carries nothing.  Socket buffers of 4 MiB (the kernel's net.core.rmem_max here)
  hold several camera frames.  The 1 kHz streams' writers and those of the 50-100 Hz streams with several
  readers do not ask for positive acknowledgements (localhost_udp.xml says why).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>ctr_udp_loopback</transport_id>
      <type>UDPv4</type>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="ctr_stent_localhost_udp" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>ctr_udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <defaultUnicastLocatorList>
        <locator>
          <udpv4>
            <address>127.0.0.1</address>
          </udpv4>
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
</profiles>
