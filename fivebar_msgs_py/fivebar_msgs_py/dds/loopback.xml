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
     The participant lease stays Fast DDS's default (20 s). A node killed with SIGKILL stays matched that
     long, and the per-node plant lagged for those 20 s after a killed controller; a 2 s lease ended that,
     but every process then checks each peer's lease ten times as often, and Fast DDS 2.14 deadlocks when
     that check meets a receive thread removing a leaving peer's endpoints (eProsima/Fast-DDS#6502, open):
     a cell's monitor hung so at the end of a run, 1 in about 13 per-node runs (docs/realtime.md). The
     cell's supervisor ends it instead: it sends a dead node's SPDP dispose on its behalf, and the peers
     drop it at once (fivebar_msgs_py/dds/dispose.py). -->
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
        <builtin_controllers_sender_thread>
          <scheduling_policy>0</scheduling_policy>   <!-- SCHED_OTHER -->
          <priority>0</priority>                     <!-- nice 0 -->
        </builtin_controllers_sender_thread>
      </rtps>
    </participant>
  </profiles>
</dds>
