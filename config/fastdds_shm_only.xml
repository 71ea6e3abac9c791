<?xml version="1.0" encoding="UTF-8" ?>
<!-- Shared-memory-only Fast DDS participant: no UDP socket, no multicast. Used by tests, benchmarks,
     CI and the demo (FASTRTPS_DEFAULT_PROFILES_FILE). All processes must run on one host. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_only</transport_id>
      <type>SHM</type>
      <segment_size>67108864</segment_size>
      <maxMessageSize>16777216</maxMessageSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="shm_only_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_only</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
