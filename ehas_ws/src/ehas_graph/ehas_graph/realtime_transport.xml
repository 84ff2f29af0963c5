<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of the realtime graph's nodes (ehas_graph.ros_domain.realtime_transport):
     UDP on the loopback interface only and no shared-memory transport. Fast DDS's shared-memory
     transport checks a newly joined participant's port and can sleep 333 ms inside a node's
     publish while it does (docs/interfaces.md, "The 0.33 s stall"); a 1 kHz loop must not.
     Discovery is unicast to 127.0.0.1, as under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, and
     every socket is bound to 127.0.0.1. A rig whose driver runs on another host lists that
     host's interface in interfaceWhiteList and its address in initialPeersList. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>ehas_loopback_udp</transport_id>
        <type>UDPv4</type>
        <!-- An initial peer without a port means participant indices 0 .. this - 1 (default 4):
             two nodes whose indices are beyond each other's range never meet (seen when a test
             session's earlier participants held the low indices), so every index a domain's
             port block has room for (ehas_graph.ros_domain). -->
        <maxInitialPeersRange>120</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="ehas_realtime_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>ehas_loopback_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <!-- A unicast metatraffic locator and no multicast one: discovery by initial peers. -->
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
