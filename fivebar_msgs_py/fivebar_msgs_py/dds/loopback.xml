<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile of the cell: DDS never leaves the machine.
     Transports: shared memory, and UDPv4 bound to the loopback interface only (interfaceWhiteList);
     the built-in transports (UDPv4 on every interface) are off. Used through
     FASTRTPS_DEFAULT_PROFILES_FILE / FASTDDS_DEFAULT_PROFILES_FILE by the Makefile, the tests, the cell
     (fivebar_control.cell.ros_environment) and docker/compose.yaml. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>fivebar_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>fivebar_loopback_udp</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
        <!-- localhost discovery probes this many participant ports: one per process of a cell and then
             some (a restarted node gets a new participant id); rmw_fastrtps uses 32 for LOCALHOST -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="fivebar_loopback" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>fivebar_shm</transport_id>
          <transport_id>fivebar_loopback_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
