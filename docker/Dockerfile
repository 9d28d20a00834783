# The five-bar cell on ROS 2 Jazzy (Ubuntu 24.04, Python 3.12). Build from the repository root:
#   docker compose -f docker/compose.yaml build        (or: docker build -f docker/Dockerfile .)
FROM ros:jazzy-ros-base

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive

# ROS-side run-time dependencies from apt: Pinocchio (built against the system numpy), the message
# packages the cell uses, numpy/scipy/yaml, colcon for the workspace build.
RUN apt-get update && apt-get install -y --no-install-recommends \
        ros-jazzy-pinocchio \
        ros-jazzy-sensor-msgs ros-jazzy-std-msgs ros-jazzy-geometry-msgs ros-jazzy-trajectory-msgs \
        ros-jazzy-rosgraph-msgs ros-jazzy-diagnostic-msgs \
        python3-numpy python3-scipy python3-yaml python3-pip \
        python3-colcon-common-extensions \
    && rm -rf /var/lib/apt/lists/*

# Python packages that ROS apt does not have (the MCAP writer and readers), pinned as in
# requirements.txt. The constraints keep pip from replacing the apt numpy that Pinocchio and rclpy
# were built against, or lifting setuptools past 80.
RUN python3 -c 'import numpy; print(f"numpy=={numpy.__version__}")' > /tmp/constraints.txt \
    && echo 'setuptools<80' >> /tmp/constraints.txt \
    && pip3 install --no-cache-dir --break-system-packages -c /tmp/constraints.txt \
        mcap==1.6.0 mcap-ros2-support==0.6.0 rosbags==0.11.9 \
    && rm /tmp/constraints.txt

# The workspace: the three ament_python packages, built by colcon (a normal install: the image
# does not need to follow source edits).
WORKDIR /opt/fivebar_ws
COPY fivebar_msgs_py src/fivebar_msgs_py
COPY fivebar_sim src/fivebar_sim
COPY fivebar_control src/fivebar_control
RUN source /opt/ros/jazzy/setup.bash \
    && colcon build --event-handlers console_direct+ \
    && rm -rf build log

# Parameter files of the built-in scenario, one per mode: what `fivebar cell` gives each node
# (plant truth, start pose, stop time, ...). compose passes them with --params-file.
COPY docker/cell_params.py /opt/fivebar_ws/cell_params.py
RUN source /opt/ros/jazzy/setup.bash && source install/setup.bash \
    && for mode in lockstep realtime; do \
         python3 cell_params.py --scenario paper --mode "$mode" --bag /bags/cell.mcap \
             -o "params/paper-$mode.yaml" || exit 1; \
       done

# Run as the unprivileged user that Ubuntu 24.04 images already have (uid 1000 'ubuntu'). Every
# container of the cell runs as the same uid, so Fast DDS shared-memory segments in the shared
# /dev/shm (ipc: host) are usable by all of them. /bags is the recorder's volume mount point; a
# new named volume takes this directory's owner.
RUN mkdir -p /bags && chown ubuntu:ubuntu /bags
USER ubuntu
WORKDIR /home/ubuntu

# DDS stays on the host (with network_mode: host, "localhost" is the host's loopback for every
# container); override ROS_DOMAIN_ID to run several cells side by side.
ENV ROS_DOMAIN_ID=65 \
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
    PYTHONUNBUFFERED=1

ENTRYPOINT ["/bin/bash", "-c", "source /opt/ros/jazzy/setup.bash && source /opt/fivebar_ws/install/setup.bash && exec \"$@\"", "--"]
CMD ["ros2", "launch", "fivebar_control", "cell.launch.py"]
