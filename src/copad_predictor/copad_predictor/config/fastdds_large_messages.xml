<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS participant profile of the copad_predictor node (copad_predictor/dds_profile.py):
     Fast DDS's own transports (shared memory + UDPv4) with a larger shared-memory segment.
     A prediction of 64 agents is ~0.9 MB (6 modes x 50 points x position and scale), 128 agents
     ~1.8 MB; the default segment (512 KiB) cannot hold one, so each frame went out as 64 KB UDP
     fragments. The writer's segment decides, so subscribers need no change.
     Measured on localhost (docs/benchmarking.md, "Transport of the predictions"). -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>copad_shm_large</transport_id>
        <type>SHM</type>
        <segment_size>33554432</segment_size>
        <maxMessageSize>16777216</maxMessageSize>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>copad_udpv4</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="copad_predictor_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>copad_shm_large</transport_id>
          <transport_id>copad_udpv4</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
