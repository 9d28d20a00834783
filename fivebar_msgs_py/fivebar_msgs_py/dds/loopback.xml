<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile of the cell: DDS never leaves the machine.
     Transports: shared memory, and UDPv4 bound to the loopback interface only (interfaceWhiteList);
     the built-in transports (UDPv4 on every interface) are off. Used through
     FASTRTPS_DEFAULT_PROFILES_FILE / FASTDDS_DEFAULT_PROFILES_FILE by the Makefile, the tests, the cell
     (fivebar_control.cell.ros_environment) and docker/compose.yaml.
     The sender thread of the built-in flow controllers (dds.asyn.*: asynchronous publication, re-sends,
     samples a synchronous write could not deliver) runs SCHED_OTHER, whatever the node's scheduling: it
     busy-waits (it retries a writer's try_lock and an undelivered sample at once, and spins while a writer
     waits to remove a sample), which at the node's SCHED_FIFO priority can hold a core from the very thread
     it waits for. Seen here: a real-time run across processes hung with the dds.asyn threads of the plant
     and of the supervisor at 92 % of a CPU each, both cores held at SCHED_FIFO 40 (docs/realtime.md).
     The participant lease is 2 s (announced every 0.4 s; Fast DDS's default: 20 s, every 3 s): a node
     killed with SIGKILL never says goodbye, and its readers stay matched to every writer until its lease
     runs out. Meanwhile the writers keep serving them: after a killed controller the per-node real-time
     cell's plant published 1 to 980 of its 1000 samples a second for the 20 s of the default lease, 0 to
     810 of them answered on time (2 runs; with 2 s: 920 to 998 published) (tests/test_dds_participant.py: unmatched after 2.0 s here, 20.0 s
     with the default). -->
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
        <builtin>
          <discovery_config>
            <leaseDuration><sec>2</sec></leaseDuration>
            <leaseAnnouncement><sec>0</sec><nanosec>400000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
        <userTransports>
          <transport_id>fivebar_shm</transport_id>
          <transport_id>fivebar_loopback_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin_controllers_sender_thread>
          <scheduling_policy>0</scheduling_policy>   <!-- SCHED_OTHER -->
          <priority>0</priority>                     <!-- nice 0 -->
        </builtin_controllers_sender_thread>
      </rtps>
    </participant>
  </profiles>
</dds>
