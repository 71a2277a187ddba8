<?xml version="1.0" encoding="UTF-8" ?>
<!-- wmr-cosim's Fast DDS profile: discovery and traffic confined to this machine.
     The built-in transports (UDPv4 on every interface, multicast discovery) are disabled; only
     shared memory and UDPv4 on 127.0.0.1 are declared; discovery is unicast to 127.0.0.1 only
     (no multicast locator, localhost the only initial peer); the data between two processes
     goes through shared memory. RemotePlant (transport = "ros2")
     and `wmr-cosim emulate-hardware` (transport ros2) load it unless ros_profile names another;
     docs/hil.md says how to widen it for a robot on the LAN. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>wmr_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>wmr_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="wmr_cosim_loopback" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>wmr_shm</transport_id>
          <transport_id>wmr_udp_loopback</transport_id>
        </userTransports>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
