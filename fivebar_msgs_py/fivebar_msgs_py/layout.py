"""Names and array layouts of the cell's interface (pure Python: no ROS import).

Every node, the recorder and the bag tools take topic names, joint names and the field order of
``std_msgs/Float64MultiArray`` payloads from here. Stamps that travel inside arrays are integer
nanoseconds of sim (or wall) time stored in a float64: exact below 2**53 ns (about 104 days of sim
time), rounded to a multiple of 256 ns for wall-clock stamps. Whoever matches an array stamp with a
header stamp compares ``array_stamp(header_ns)``.
"""
from __future__ import annotations

#: Joints in every sensor_msgs/JointState of the cell: actuated first, then the passive ones (eq. 40).
JOINT_NAMES = ("q11", "q21", "q12", "q22", "q13")
IMU_FRAME = "platform_imu"      # at A13, on chain 1's distal link, z up
WORLD_FRAME = "base"            # origin midway between A11 and A21, x towards A21, z up

# ---- topics (relative names: a namespace can hold several cells) -------------------------------
CLOCK = "/clock"                       # rosgraph_msgs/Clock, lock-step mode only
JOINT_STATES = "joint_states"          # sensor_msgs/JointState, JOINT_NAMES; effort = applied torque
IMU = "imu"                            # sensor_msgs/Imu
COMMAND = "command"                    # std_msgs/Float64MultiArray, COMMAND_FIELDS: torque to the plant
CTC_COMMAND = "ctc/command"            # std_msgs/Float64MultiArray, COMMAND_FIELDS: CTC candidate
VC_COMMAND = "vc/command"              # std_msgs/Float64MultiArray, COMMAND_FIELDS: VC candidate
DESIRED_MOTION = "desired_motion"      # std_msgs/Float64MultiArray, DESIRED_FIELDS
SUPERVISOR_STATUS = "supervisor/status"  # std_msgs/Float64MultiArray, SUPERVISOR_FIELDS
PLANNED_PATH = "planned_path"          # geometry_msgs/PoseArray (latched): waypoints of the plan
GOAL = "goal"                          # geometry_msgs/PointStamped: a new goal point at run time
DIAGNOSTICS = "diagnostics"            # diagnostic_msgs/DiagnosticArray: plant loop statistics, faults
MECHANISM = "mechanism"                # visualization_msgs/MarkerArray in WORLD_FRAME: the drawing (mechanism_publisher)

MESSAGE_TYPES = {
    CLOCK: "rosgraph_msgs/msg/Clock",
    JOINT_STATES: "sensor_msgs/msg/JointState",
    IMU: "sensor_msgs/msg/Imu",
    COMMAND: "std_msgs/msg/Float64MultiArray",
    CTC_COMMAND: "std_msgs/msg/Float64MultiArray",
    VC_COMMAND: "std_msgs/msg/Float64MultiArray",
    DESIRED_MOTION: "std_msgs/msg/Float64MultiArray",
    SUPERVISOR_STATUS: "std_msgs/msg/Float64MultiArray",
    PLANNED_PATH: "geometry_msgs/msg/PoseArray",
    GOAL: "geometry_msgs/msg/PointStamped",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
    MECHANISM: "visualization_msgs/msg/MarkerArray",
}

# ---- Float64MultiArray layouts (one dimension labelled with the comma-separated field names) -------
#: A torque command: the two actuator torques and the stamp of the joint_states sample it answers.
#: A 2-value array (tau_q11, tau_q21) without a stamp is accepted too (e.g. from `ros2 topic pub`).
COMMAND_FIELDS = ("tau_q11_Nm", "tau_q21_Nm", "state_stamp_ns")
#: Desired platform motion at stamp_ns, and the straight path segment it lies on.
DESIRED_FIELDS = ("x_m", "y_m", "vx_mps", "vy_mps", "ax_mps2", "ay_mps2",
                  "path_x_m", "path_y_m", "tangent_x", "tangent_y", "segment_index", "stamp_ns")
#: Supervisor output for one state sample.
SUPERVISOR_FIELDS = ("inverse_condition", "sigma", "state_stamp_ns")

# ---- actuated-only sensing (sensors.sensing: actuated_only) -------------------------------------
#: Joints of the plant's JointState when only the actuated encoders exist (a DexTAR).
ACTUATED_JOINT_NAMES = JOINT_NAMES[:2]
#: sensor_msgs/JointState, JOINT_NAMES, from the state_estimator: the estimated joints (what the
#: controllers take instead of joint_states when the estimator runs); effort = the applied torque.
ESTIMATED_JOINT_STATES = "estimator/joint_states"
#: std_msgs/Float64MultiArray, ESTIMATOR_FIELDS: the estimated platform state, its covariance and the
#: tracked assembly mode, stamped with the joint_states sample it estimates.
ESTIMATOR_STATE = "estimator/state"
#: std_msgs/Float64MultiArray, TRUTH_FIELDS: the plant's noise-free state, FOR ANALYSIS ONLY (summaries,
#: estimation error): no controller, supervisor or estimator may subscribe to it.
PLANT_TRUTH = "plant/truth"
ESTIMATION_MESSAGE_TYPES = {
    ESTIMATED_JOINT_STATES: "sensor_msgs/msg/JointState",
    ESTIMATOR_STATE: "std_msgs/msg/Float64MultiArray",
    PLANT_TRUTH: "std_msgs/msg/Float64MultiArray",
}
#: Every topic of the cell's interface: what a recorder may record and a bag reader may find.
ALL_MESSAGE_TYPES = {**MESSAGE_TYPES, **ESTIMATION_MESSAGE_TYPES}
#: covariance of (x, y, xd, yd) row-major; assembly mode +1 / -1; ambiguous 1 when a stop in the band
#: leaves the side of the Type 2 locus unknown; signed distance to the locus d = det A / |A22 - A12|.
ESTIMATOR_FIELDS = ("x_m", "y_m", "vx_mps", "vy_mps",
                    *(f"cov_{a}_{b}" for a in ("x", "y", "vx", "vy") for b in ("x", "y", "vx", "vy")),
                    "assembly_mode", "ambiguous", "locus_distance_m", "locus_distance_std_m", "state_stamp_ns")
TRUTH_FIELDS = ("q11_rad", "q21_rad", "x_m", "y_m", "qd11_radps", "qd21_radps", "vx_mps", "vy_mps",
                "assembly_mode", "stamp_ns")


def array_stamp(stamp_ns: int) -> int:
    """A stamp [ns] as it survives a float64 array field (exact for sim time)."""
    return int(float(stamp_ns))


def field_index(fields: tuple[str, ...]) -> dict[str, int]:
    return {name: i for i, name in enumerate(fields)}

#: The plant's DiagnosticStatus (watchdog, loop statistics) on `diagnostics`.
PLANT_STATUS = "fivebar plant"
#: The state estimator's DiagnosticStatus (tracked mode, ambiguity, its counters) on `diagnostics`.
ESTIMATOR_STATUS = "fivebar state_estimator"
#: The DiagnosticStatus in which the recorder reports its matched publishers per topic (key: topic as in
#: MESSAGE_TYPES, value: count); the plant's first sample waits for it (fivebar_sim.plant_node).
RECORDER_MATCH_STATUS = "fivebar recorder matches"
