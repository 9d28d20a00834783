# NOMINAL DexTAR-like parameters of the five-bar cell.
#
# These are NOT identified values: Mecademic's identified DexTAR parameters are not public.
# They are the nominal values of the project's issue tracker, in the identified-model form of the
# paper's eqs. 37-38 (actuated-link inertias ZZ, platform point mass m, actuator friction).
# Every other value in the project derives from this one file. SI units throughout.
label: nominal
geometry:
  actuated_joint_distance_m: 0.118   # a, between A11 and A21
  link_length_m: 0.09                # l, all four links
  working_mode: elbows_out           # leg branches of the inverse kinematics
dynamics:
  actuated_link_inertia_kgm2: [6.5e-3, 6.5e-3]   # ZZ1, ZZ2 about the actuator axes
  platform_mass_kg: 0.15                          # m, lumped at A13
  viscous_friction_Nms_per_rad: [2.0e-4, 2.0e-4]  # f = fv*qd + fc*tanh(qd/vc)
  coulomb_friction_Nm: [2.0e-3, 2.0e-3]
  coulomb_velocity_scale_rad_s: 0.01
  gravity_mps2: 9.81                              # along -z; the mechanism moves in the horizontal plane
  # plant only, unknown to every controller model: friction added to f above in the plant truth
  unmodelled_viscous_friction_Nms_per_rad: [0.0, 0.0]
  unmodelled_coulomb_friction_Nm: [0.0, 0.0]
actuators:
  torque_limit_Nm: [2.0, 2.0]
  torque_noise_std_Nm: [0.0, 0.0]   # drive noise: white, zero mean, added to each period's torque
sensors:
  encoder_resolution_rad: 5.992e-6        # 2**20 counts per revolution
  velocity_resolution_rad_s: 1.0e-4
  joint_position_noise_std_rad: 0.0
  joint_velocity_noise_std_rad_s: 0.0
  velocity_measurement: direct            # or encoder_difference: (position_k - position_k-1) / period
  sensing: all_joints                     # or actuated_only: q11, q21 only (a DexTAR; the state_estimator does the rest)
  imu_accel_noise_std_mps2: 0.02
  imu_gyro_noise_std_rad_s: 1.0e-3
  imu_gyro_bias_rad_s: 0.0                # constant bias of the gyro's z rate
  imu_accel_bias_mps2: 0.0                # constant bias of each accelerometer axis
  imu_bandwidth_hz: 0.0                   # first-order low-pass of the IMU before its noise; 0: none
  seed: 0
