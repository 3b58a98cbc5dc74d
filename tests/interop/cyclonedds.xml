<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS for the interop tests: loopback only, no multicast, peer 127.0.0.1. The
     receive buffer is raised as the ROS 2 docs advise for large messages (a surfel map is
     a few MB; Linux's default of 208 KiB drops its fragments faster than repair refills
     them). The kernel caps it at net.core.rmem_max. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain id="any">
    <General>
      <Interfaces><NetworkInterface name="lo"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Internal>
      <SocketReceiveBufferSize min="default" max="4MB"/>
    </Internal>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>32</MaxAutoParticipantIndex>
      <Peers><Peer address="127.0.0.1"/></Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
