<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS on loopback only: discovery by unicast to localhost, no
     multicast, no traffic on any other interface. The tests, benchmarks and the
     demo use it (CYCLONEDDS_URI); a deployment uses its own network config. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="lo"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>120</MaxAutoParticipantIndex>
      <Peers>
        <Peer address="127.0.0.1"/>
      </Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
