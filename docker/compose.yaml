# The five-bar cell, one container per node. From the repository root:
#   docker compose -f docker/compose.yaml up --build
#   FIVEBAR_MODE=realtime FIVEBAR_USE_SIM_TIME=false docker compose -f docker/compose.yaml up
# Node parameters: /opt/fivebar_ws/params/<scenario>-<mode>.yaml, written at image build time by
# docker/cell_params.py (the image has paper-lockstep and paper-realtime). The recorder writes
# /bags/cell.mcap into the named volume "bags".
name: fivebar-cell

# A control node that dies is restarted (Docker backs off, doubling from 100 ms); meanwhile the plant's
# watchdog zeroes the torque. Plant and recorder are not restarted: a new plant would restart the physics,
# a new recorder would refuse the existing bag. Unlike `fivebar cell --processes`, nothing here sends a
# killed node's DDS dispose for it (fivebar_msgs_py/dds/dispose.py), so its peers keep it for Fast DDS's
# 20 s participant lease, and every write to it meanwhile re-creates its shared-memory port (docs/realtime.md).
x-restart: &restart
  restart: on-failure:5

x-cell: &cell
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: fivebar-cell:jazzy
  # Host networking: every container shares the host's loopback, so DDS discovery limited to
  # LOCALHOST still finds the other containers (and never leaves the machine).
  network_mode: host
  # Host IPC: Fast DDS shared-memory transport between containers (same uid 1000 in all of them).
  ipc: host
  # tini as PID 1 passes SIGINT on to `ros2 run`, which forwards it to the node.
  init: true
  stop_signal: SIGINT
  stop_grace_period: 10s
  # Real time (FIVEBAR_MODE=realtime): each node sets SCHED_FIFO for itself before rclpy starts, at its
  # `realtime_priority` from the parameter file (40 for the whole control path, the recorder 30, the
  # drawing normal; fivebar_control.cell.realtime_parameters); these grant it. A node
  # that is refused runs on with one warning. No node is pinned to a CPU; `fivebar cell --processes
  # --cpu-split` splits them over two halves of the CPUs (cell.cpu_split), which a service does with
  # `cpuset: "0"` (plant, ctc_controller, supervisor) or `cpuset: "1"` (the others).
  cap_add: [SYS_NICE]
  ulimits:
    rtprio: 49          # fivebar_msgs_py.realtime.MAX_PRIORITY
    memlock: -1         # for realtime_lock_memory (mlockall)
  environment:
    ROS_DOMAIN_ID: ${ROS_DOMAIN_ID:-65}
    ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST
    # Fast DDS transports on loopback and shared memory only (the source tree is in the image)
    FASTRTPS_DEFAULT_PROFILES_FILE: /opt/fivebar_ws/src/fivebar_msgs_py/fivebar_msgs_py/dds/loopback.xml
    PYTHONUNBUFFERED: "1"
    # publish from the calling thread: one hop less of thread hand-over on the control path
    RMW_FASTRTPS_PUBLICATION_MODE: SYNCHRONOUS

services:
  plant:
    <<: *cell
    command: ["ros2", "run", "fivebar_sim", "plant",
              "--ros-args", "-r", "__node:=plant", "--params-file", "/opt/fivebar_ws/params/${FIVEBAR_SCENARIO:-paper}-${FIVEBAR_MODE:-lockstep}.yaml"]

  trajectory_generator:
    <<: [*cell, *restart]
    command: ["ros2", "run", "fivebar_control", "trajectory_generator",
              "--ros-args", "-r", "__node:=trajectory_generator", "--params-file", "/opt/fivebar_ws/params/${FIVEBAR_SCENARIO:-paper}-${FIVEBAR_MODE:-lockstep}.yaml",
              "-p", "use_sim_time:=${FIVEBAR_USE_SIM_TIME:-true}"]

  supervisor:
    <<: [*cell, *restart]
    command: ["ros2", "run", "fivebar_control", "supervisor",
              "--ros-args", "-r", "__node:=supervisor", "--params-file", "/opt/fivebar_ws/params/${FIVEBAR_SCENARIO:-paper}-${FIVEBAR_MODE:-lockstep}.yaml",
              "-p", "use_sim_time:=${FIVEBAR_USE_SIM_TIME:-true}"]

  ctc_controller:
    <<: [*cell, *restart]
    command: ["ros2", "run", "fivebar_control", "ctc_controller",
              "--ros-args", "-r", "__node:=ctc_controller", "--params-file", "/opt/fivebar_ws/params/${FIVEBAR_SCENARIO:-paper}-${FIVEBAR_MODE:-lockstep}.yaml",
              "-p", "use_sim_time:=${FIVEBAR_USE_SIM_TIME:-true}"]

  vc_controller:
    <<: [*cell, *restart]
    command: ["ros2", "run", "fivebar_control", "vc_controller",
              "--ros-args", "-r", "__node:=vc_controller", "--params-file", "/opt/fivebar_ws/params/${FIVEBAR_SCENARIO:-paper}-${FIVEBAR_MODE:-lockstep}.yaml",
              "-p", "use_sim_time:=${FIVEBAR_USE_SIM_TIME:-true}"]

  # draws the mechanism on `mechanism` (MarkerArray); it only listens, at normal priority
  mechanism_publisher:
    <<: [*cell, *restart]
    command: ["ros2", "run", "fivebar_control", "mechanism_publisher",
              "--ros-args", "-r", "__node:=mechanism_publisher", "--params-file", "/opt/fivebar_ws/params/${FIVEBAR_SCENARIO:-paper}-${FIVEBAR_MODE:-lockstep}.yaml",
              "-p", "use_sim_time:=${FIVEBAR_USE_SIM_TIME:-true}"]

  recorder:
    <<: *cell
    command: ["ros2", "run", "fivebar_control", "recorder",
              "--ros-args", "-r", "__node:=recorder", "--params-file", "/opt/fivebar_ws/params/${FIVEBAR_SCENARIO:-paper}-${FIVEBAR_MODE:-lockstep}.yaml",
              "-p", "use_sim_time:=${FIVEBAR_USE_SIM_TIME:-true}",
              "-p", "path:=/bags/cell.mcap"]
    # the recorder closes the MCAP file (summary, index) on SIGINT: give it time
    stop_grace_period: 30s
    volumes:
      - bags:/bags

volumes:
  bags:
