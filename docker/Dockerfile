# The five-bar cell on ROS 2 Jazzy (Ubuntu 24.04, Python 3.12). Build from the repository root:
#   docker compose -f docker/compose.yaml build        (or: docker build -f docker/Dockerfile .)
FROM ros:jazzy-ros-base

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive

# The packages' manifests first: rosdep installs from apt what their package.xml files declare
# (Pinocchio, the message and launch packages, numpy/yaml/matplotlib); this layer is rebuilt only
# when a package.xml changes. pip and colcon are the image's own tools.
WORKDIR /opt/fivebar_ws
COPY fivebar_msgs_py/package.xml src/fivebar_msgs_py/package.xml
COPY fivebar_sim/package.xml src/fivebar_sim/package.xml
COPY fivebar_control/package.xml src/fivebar_control/package.xml
RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-pip python3-colcon-common-extensions \
    && rosdep update --rosdistro jazzy \
    && rosdep install --from-paths src --ignore-src --rosdistro jazzy -y \
    && rm -rf /var/lib/apt/lists/* /root/.ros/rosdep

# Python packages that have no rosdep key (the MCAP writer and readers), pinned as in
# requirements.txt: ros2_ws/pip-requirements.txt. The constraints keep pip from replacing the apt
# numpy that Pinocchio and rclpy were built against, or lifting setuptools past 80.
COPY ros2_ws/pip-requirements.txt /tmp/pip-requirements.txt
RUN python3 -c 'import numpy; print(f"numpy=={numpy.__version__}")' > /tmp/constraints.txt \
    && echo 'setuptools<80' >> /tmp/constraints.txt \
    && pip3 install --no-cache-dir --break-system-packages -c /tmp/constraints.txt \
        -r /tmp/pip-requirements.txt \
    && rm /tmp/constraints.txt /tmp/pip-requirements.txt

# The workspace: the three ament_python packages, built by colcon (a normal install: the image
# does not need to follow source edits).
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
