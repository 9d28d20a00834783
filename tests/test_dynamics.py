"""Closed-chain dynamics (fivebar_sim.dynamics) and the plant (fivebar_sim.plant): conservation through a
Type 2 crossing, agreement of the two formulations, bounded accelerations on the locus, actuator and sensor
behaviour."""
import dataclasses
import math

import numpy as np
import pytest

from fivebar_control.scenario import scenario_from_mapping
from fivebar_sim.backends import BACKEND_NAMES, DEFAULT_BACKEND
from fivebar_sim.command import CommandError
from fivebar_sim.dynamics import BACKENDS, FiveBarDynamicsBase, PinocchioFiveBar, RedundantKKTFiveBar, make_dynamics, rk4_step
from fivebar_sim.kinematics import assembly_mode, smallest_singular_direction
from fivebar_sim.parameters import FiveBarParameters, ParameterError, load_parameters
from fivebar_sim.plant import FiveBarPlant

PARAMS = load_parameters()
FRICTIONLESS = PARAMS.without_friction()
A_DIST, L = PARAMS.actuated_joint_distance_m, PARAMS.link_length_m
#: Type 2 locus on the symmetry axis x = 0 (elbows and platform collinear): y = sqrt(a l - a^2/4)
Y_LOCUS = math.sqrt(A_DIST * L - A_DIST ** 2 / 4)
BACKEND_NAMES = ("pinocchio", "kkt")
H = 1e-4


def platform_and_actuated(dyn, y, tau=(0.0, 0.0)):
    """(x, y, xd, yd), (q11, q21, qd11, qd21), q13, and the platform and actuated accelerations."""
    ydd = dyn.acceleration(y, tau)
    pos, vel, x, xd, xdd = dyn.joints(y, ydd)
    if isinstance(dyn, PinocchioFiveBar):
        qdd = (ydd[0], ydd[2])
    else:
        qdd = (ydd[0], ydd[1])
    return np.array([*x, *xd]), np.array([pos[0], pos[1], vel[0], vel[1]]), pos[4], np.array(xdd), np.array(qdd)


def free_motion(dyn, start=(0.0, 0.095), velocity=(0.0, -0.5), tau=(0.0, 0.0), duration=0.1):
    y = dyn.state_from_platform(*start, *velocity)
    e0 = dyn.kinetic_energy(y)
    modes = [assembly_mode(dyn.joints(y, (0.0,) * 4)[0][4])]
    drift = closure = 0.0
    for _ in range(int(round(duration / H))):
        y = dyn.project(rk4_step(dyn, y, tau, H))
        drift = max(drift, abs(dyn.kinetic_energy(y) - e0) / e0)
        closure = max(closure, dyn.loop_closure_error(y))
        modes.append(assembly_mode(dyn.joints(y, (0.0,) * 4)[0][4]))
    return y, drift, closure, modes


@pytest.fixture(scope="module")
def free_runs():
    out = {}
    for name in BACKEND_NAMES:
        dyn = make_dynamics(FRICTIONLESS, name)
        out[name] = (dyn, *free_motion(dyn))
    return out


# ---- conservation through a crossing -----------------------------------------------------------
@pytest.mark.parametrize("backend", BACKEND_NAMES)
def test_free_motion_through_type2_conserves_energy_and_closure(free_runs, backend):
    dyn, y, drift, closure, modes = free_runs[backend]
    assert drift <= 1e-9
    assert closure <= 1e-12
    # the platform started above the locus moving along t_s and crossed it: the assembly mode changed
    assert modes[0] == 1 and modes[-1] == -1
    assert int(np.count_nonzero(np.diff(modes))) == 1


def test_the_backend_names_a_scenario_may_give_are_the_dynamics_formulations():
    assert tuple(BACKENDS) == BACKEND_NAMES and DEFAULT_BACKEND in BACKENDS
    assert make_dynamics(PARAMS).name == DEFAULT_BACKEND


def test_kinetic_energy_matches_the_identified_model_form():
    """T = 1/2 (ZZ1 qd11^2 + ZZ2 qd21^2 + m |xd|^2) in both formulations for the same motion."""
    P, K = PinocchioFiveBar(PARAMS), RedundantKKTFiveBar(PARAMS)
    for x, y, vx, vy in ((0.01, 0.12, 0.3, -0.2), (0.0, Y_LOCUS, 0.0, 0.4), (-0.02, 0.05, -0.1, 0.3)):
        yp, yk = P.state_from_platform(x, y, vx, vy), K.state_from_platform(x, y, vx, vy)
        zz1, zz2 = PARAMS.actuated_link_inertia_kgm2
        expected = 0.5 * (zz1 * yk[4] ** 2 + zz2 * yk[5] ** 2 + PARAMS.platform_mass_kg * (vx * vx + vy * vy))
        assert P.kinetic_energy(yp) == pytest.approx(expected, rel=1e-12)
        assert K.kinetic_energy(yk) == pytest.approx(expected, rel=1e-12)


# ---- the two formulations agree ----------------------------------------------------------------
STATES = [(0.0, Y_LOCUS, 0.0, 0.0), (0.0, Y_LOCUS, 0.1, -0.3), (0.0, Y_LOCUS + 1e-6, 0.2, 0.1),
          (0.01, 0.0848, -0.2, 0.2), (0.02, 0.13, 0.3, 0.1), (-0.03, 0.05, -0.2, 0.4)]


@pytest.mark.parametrize("state", STATES)
@pytest.mark.parametrize("tau", [(0.1, -0.05), (0.3, 0.2), (0.0, 0.0)])
def test_pinocchio_and_kkt_accelerations_agree(state, tau):
    P, K = PinocchioFiveBar(PARAMS), RedundantKKTFiveBar(PARAMS)
    sp, ap, q13p, xddp, qddp = platform_and_actuated(P, P.state_from_platform(*state), tau)
    sk, ak, q13k, xddk, qddk = platform_and_actuated(K, K.state_from_platform(*state), tau)
    assert np.max(np.abs(sp - sk)) < 1e-12 and np.max(np.abs(ap - ak)) < 1e-12
    scale_x, scale_q = 1.0 + np.max(np.abs(xddk)), 1.0 + np.max(np.abs(qddk))
    assert np.max(np.abs(xddp - xddk)) < 1e-12 * scale_x
    assert np.max(np.abs(qddp - qddk)) < 1e-12 * scale_q


def test_integrated_trajectories_agree_through_a_crossing(free_runs):
    (P, yp, *_), (K, yk, *_) = free_runs["pinocchio"], free_runs["kkt"]
    sp, ap, q13p, *_ = platform_and_actuated(P, yp)
    sk, ak, q13k, *_ = platform_and_actuated(K, yk)
    assert np.max(np.abs(ap[:2] - ak[:2])) <= 1e-7 and abs(wrap(q13p - q13k)) <= 1e-7
    assert np.max(np.abs(sp[:2] - sk[:2])) <= 1e-8


def test_driven_trajectories_agree_through_a_crossing_with_friction():
    ends = {}
    for name in BACKEND_NAMES:
        dyn = make_dynamics(PARAMS, name)
        y, _, closure, modes = free_motion(dyn, tau=(0.02, -0.02), velocity=(0.0, -0.6))
        assert closure <= 1e-12 and modes[0] != modes[-1]
        ends[name] = platform_and_actuated(dyn, y)
    sp, ap, *_ = ends["pinocchio"]
    sk, ak, *_ = ends["kkt"]
    assert np.max(np.abs(ap[:2] - ak[:2])) <= 1e-7 and np.max(np.abs(sp[:2] - sk[:2])) <= 1e-8


def wrap(a):
    return math.atan2(math.sin(a), math.cos(a))


# ---- on the locus ------------------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKEND_NAMES)
def test_accelerations_bounded_and_free_direction_unactuated_on_the_locus(backend):
    dyn = make_dynamics(FRICTIONLESS, backend)
    zz = np.array(PARAMS.actuated_link_inertia_kgm2)
    m = PARAMS.platform_mass_kg
    for tau in ((0.1, -0.05), (0.5, 0.5), (-1.0, 0.3)):
        # at rest: Gauss's principle, the constrained acceleration is the M-projection of M^-1 F onto
        # the constraint's tangent space, so its kinetic metric cannot exceed that of M^-1 F
        s, a, q13, xdd, qdd = platform_and_actuated(dyn, dyn.state_from_platform(0.0, Y_LOCUS), tau)
        assert abs(math.sin(q13)) < 1e-12
        assert np.all(np.isfinite(xdd)) and np.all(np.isfinite(qdd))
        metric = float(zz @ qdd ** 2 + m * xdd @ xdd)
        assert metric <= float(np.sum(np.array(tau) ** 2 / zz)) * (1 + 1e-9)
        assert metric > 0.0
        # eq. 44: no torque accelerates the platform along t_s = (0, 1) on the locus, at rest or moving
        assert abs(xdd[1]) < 1e-12 * (1 + np.max(np.abs(qdd)) * L)
        for v in ((0.0, 0.4), (0.2, -0.3)):
            s, a, q13, xdd, qdd = platform_and_actuated(dyn, dyn.state_from_platform(0.0, Y_LOCUS, *v), tau)
            A = np.array([[s[0] - (-A_DIST / 2 + L * math.cos(a[0])), s[1] - L * math.sin(a[0])],
                          [s[0] - (A_DIST / 2 + L * math.cos(a[1])), s[1] - L * math.sin(a[1])]])
            t_s = smallest_singular_direction(A)
            assert abs(t_s @ xdd) < 1e-12 * (1 + np.max(np.abs(qdd)) * L)
            # and the accelerations are continuous across the locus (the model does not degenerate)
            _, _, _, xdd_n, qdd_n = platform_and_actuated(dyn, dyn.state_from_platform(0.0, Y_LOCUS + 1e-7, *v), tau)
            assert np.max(np.abs(qdd_n - qdd)) < 1e-3 * (1 + np.max(np.abs(qdd)))
            assert np.max(np.abs(xdd_n - xdd)) < 1e-3 * (1 + np.max(np.abs(xdd)))


# ---- the plant: commands and actuators ----------------------------------------------------------
def plant_snapshot(plant):
    return (tuple(plant.y), plant.step_count, plant.applied, plant.saturated_steps)


@pytest.mark.parametrize("command", [(math.nan, 0.0), (0.0, math.inf), [-math.inf, 1.0], (1.0,), (1.0, 2.0, 3.0),
                                     [], np.zeros((2, 2)), "ab", ("a", 1.0), None, {"tau": 1.0}, (1.0, None),
                                     ("1.0", "2.0"), (True, False), np.array([1.0, 2.0], dtype=object)])
def test_plant_refuses_bad_commands_and_keeps_its_state(command):
    plant = FiveBarPlant(PARAMS, (0.01, 0.12))
    plant.step((0.01, -0.01))
    before = plant_snapshot(plant)
    meas_before = plant.measure()[0]
    with pytest.raises(CommandError):
        plant.step(command)
    assert plant_snapshot(plant) == before
    meas_after = plant.measure()[0]
    assert np.array_equal(meas_after.position, meas_before.position)
    assert np.array_equal(meas_after.effort, meas_before.effort)


def test_plant_accepts_numeric_sequences():
    a, b = FiveBarPlant(PARAMS, (0.01, 0.12)), FiveBarPlant(PARAMS, (0.01, 0.12))
    a.step((0.05, -0.02))
    b.step(np.array([0.05, -0.02]))
    assert a.y == b.y
    a.step([1, -1])                                  # integers are torques in N m too
    b.step(np.array([1.0, -1.0], dtype=np.float32))
    assert a.y == b.y and a.applied == (1.0, -1.0)


def test_saturation_clips_at_the_torque_limit():
    lim = PARAMS.torque_limit_Nm
    sat, ref = FiveBarPlant(PARAMS, (0.01, 0.12)), FiveBarPlant(PARAMS, (0.01, 0.12))
    sat.step((10.0 * lim[0], -3.0 * lim[1]))
    ref.step((lim[0], -lim[1]))
    assert sat.applied == (lim[0], -lim[1])
    assert sat.saturated_steps == 1 and ref.saturated_steps == 0
    assert sat.y == ref.y                       # the same motion as the limit torque itself
    assert np.array_equal(sat.measure()[0].effort, np.array([lim[0], -lim[1]]))
    inside = FiveBarPlant(PARAMS, (0.01, 0.12))
    inside.step((0.5 * lim[0], -0.5 * lim[1]))
    assert inside.applied == (0.5 * lim[0], -0.5 * lim[1]) and inside.saturated_steps == 0


def test_friction_dissipates_kinetic_energy_at_the_rate_of_its_power():
    params = PARAMS.ideal_sensors()
    plant = FiveBarPlant(params, (0.0, 0.13), control_period_s=1e-4, substeps=1, start_velocity_mps=(0.3, -0.2))
    dyn = plant.dyn
    energies, powers = [dyn.kinetic_energy(plant.y)], []

    def friction_power():
        vel = plant.truth().joint_velocity
        f1, f2 = params.friction_torque(vel[0], vel[1])
        return f1 * vel[0] + f2 * vel[1]

    powers.append(friction_power())
    for _ in range(300):
        plant.step((0.0, 0.0))
        energies.append(dyn.kinetic_energy(plant.y))
        powers.append(friction_power())
    energies, powers = np.array(energies), np.array(powers)
    assert np.all(np.diff(energies) < 0.0)
    assert dyn.loop_closure_error(plant.y) <= 1e-12      # the plant projects onto the loop constraints
    assert energies[-1] < energies[0]
    # dT/dt = -f(qd) . qd (no other non-conservative force): trapezoidal integral of the power
    dissipated = energies[0] - energies[-1]
    integral = float(np.sum(0.5 * (powers[1:] + powers[:-1])) * plant.dt)
    assert dissipated == pytest.approx(integral, rel=1e-4)
    # without friction the same run keeps its energy
    loss_free = FiveBarPlant(params.without_friction(), (0.0, 0.13), control_period_s=1e-4, substeps=1,
                             start_velocity_mps=(0.3, -0.2))
    e0 = loss_free.dyn.kinetic_energy(loss_free.y)
    for _ in range(300):
        loss_free.step((0.0, 0.0))
    assert abs(loss_free.dyn.kinetic_energy(loss_free.y) - e0) < 1e-9 * e0


@pytest.mark.parametrize("backend", BACKEND_NAMES)
def test_plant_stays_on_the_loop_constraints(backend):
    """Default period and substeps, a driven motion for 1 s: positions and velocities stay on the constraint
    manifold (the plant projects after each period; RK4 alone drifts off it)."""
    plant = FiveBarPlant(PARAMS, (0.0, 0.13), backend=backend, start_velocity_mps=(0.3, -0.2))
    worst_pos = worst_vel = 0.0
    for _ in range(1000):
        plant.step((0.05, -0.08))
        G = np.array(plant.dyn.constraint_jacobian(plant.y[:4]))
        worst_pos = max(worst_pos, plant.dyn.loop_closure_error(plant.y))
        worst_vel = max(worst_vel, float(np.max(np.abs(G @ np.array(plant.y[4:])))))
    assert worst_pos <= 1e-12
    assert worst_vel <= 1e-12
    assert plant.time_s == pytest.approx(1.0)


# ---- sensors ---------------------------------------------------------------------------------
def test_encoders_are_quantised_to_their_resolution():
    plant = FiveBarPlant(PARAMS, (0.01, 0.12), start_velocity_mps=(0.2, 0.1))
    res, vres = PARAMS.encoder_resolution_rad, PARAMS.velocity_resolution_rad_s
    for _ in range(20):
        plant.step((0.03, -0.02))
        joints, _ = plant.measure()
        truth = plant.truth()
        counts = joints.position / res
        assert np.max(np.abs(counts - np.round(counts))) < 1e-6
        assert np.max(np.abs(joints.position - np.array(truth.joint_position))) <= 0.5 * res * (1 + 1e-9)
        vcounts = joints.velocity / vres
        assert np.max(np.abs(vcounts - np.round(vcounts))) < 1e-6
        assert np.max(np.abs(joints.velocity - np.array(truth.joint_velocity))) <= 0.5 * vres * (1 + 1e-9)
    assert np.any(joints.velocity != 0.0)


def test_imu_reads_the_true_platform_acceleration_and_gravity():
    params = PARAMS.ideal_sensors()
    dt = 1e-4
    plant = FiveBarPlant(params, (0.0, 0.13), control_period_s=dt, substeps=1, start_velocity_mps=(0.3, -0.2))
    tau = (0.05, -0.08)
    plant.step(tau)
    prev = plant.truth()
    plant.step(tau)
    checked = 0
    for _ in range(50):
        cur, (_, imu) = plant.truth(), plant.measure()
        plant.step(tau)
        nxt = plant.truth()
        true_acc = np.array(cur.platform_acceleration)
        # the truth is the platform's acceleration: central difference of its velocity
        fd = (np.array(nxt.platform_velocity) - np.array(prev.platform_velocity)) / (2 * dt)
        assert np.linalg.norm(fd - true_acc) < 1e-5 * np.linalg.norm(true_acc)
        # specific force in the rotating IMU frame: same horizontal magnitude, z reads gravity
        assert math.hypot(*imu.linear_acceleration[:2]) == pytest.approx(np.linalg.norm(true_acc), rel=1e-12)
        assert imu.linear_acceleration[2] == params.gravity_mps2
        # the gyro is the rate of the distal link of chain 1 carrying the IMU
        th = lambda t: t.joint_position[0] + t.joint_position[2]
        assert imu.angular_velocity[2] == pytest.approx(wrap(th(nxt) - th(prev)) / (2 * dt), rel=1e-5)
        prev = cur
        checked += 1
    assert checked == 50 and np.linalg.norm(true_acc) > 0.1


def test_sensor_noise_is_reproducible_for_a_seed():
    noisy = dataclasses.replace(PARAMS, joint_position_noise_std_rad=1e-4, joint_velocity_noise_std_rad_s=1e-2)

    def readings(params, n=30):
        plant = FiveBarPlant(params, (0.01, 0.12))
        out = []
        for _ in range(n):
            joints, imu = plant.measure()
            out.append(np.concatenate([joints.position, joints.velocity, imu.linear_acceleration,
                                       imu.angular_velocity]))
            plant.step((0.02, -0.01))
        return np.array(out)

    a, b = readings(noisy), readings(noisy)
    assert np.array_equal(a, b)
    c = readings(dataclasses.replace(noisy, seed=noisy.seed + 1))
    assert not np.array_equal(a, c)
    # the noise is there, of the configured size, and does not move the mechanism (same truth)
    clean = readings(PARAMS.ideal_sensors())
    err = (a - clean)[:, :5]
    assert 0.5 * noisy.joint_position_noise_std_rad < np.std(err) < 2.0 * noisy.joint_position_noise_std_rad


def test_kkt_projection_is_the_generic_min_norm_projection():
    """RedundantKKTFiveBar.project (written for the sparsity of [B A]) equals the base class's."""
    K = RedundantKKTFiveBar(PARAMS)
    rng = np.random.default_rng(5)
    for state in STATES:
        y = np.array(K.state_from_platform(*state)) + rng.normal(scale=[1e-7] * 4 + [1e-3] * 4)
        fast, generic = np.array(K.project(tuple(y))), np.array(FiveBarDynamicsBase.project(K, tuple(y)))
        assert np.max(np.abs(fast - generic)) < 1e-15 * (1 + np.max(np.abs(generic)))
        assert K.loop_closure_error(tuple(fast)) < 1e-12      # one Gauss-Newton step from 1e-7 off


# ---- plant options a controller does not know (issue 10) ----------------------------------------
def test_plant_options_default_to_todays_plant_and_reach_it_through_a_scenario():
    assert (PARAMS.velocity_measurement, PARAMS.torque_noise_std_Nm) == ("direct", (0.0, 0.0))
    assert PARAMS.unmodelled_viscous_friction_Nms_per_rad == PARAMS.unmodelled_coulomb_friction_Nm == (0.0, 0.0)
    assert PARAMS.plant_friction() == PARAMS
    # a parameter file written before the options existed still loads, with the defaults
    old = PARAMS.to_mapping()
    for sec, key in (("dynamics", "unmodelled_viscous_friction_Nms_per_rad"), ("dynamics", "unmodelled_coulomb_friction_Nm"),
                     ("actuators", "torque_noise_std_Nm"), ("sensors", "velocity_measurement")):
        del old[sec][key]
    assert FiveBarParameters.from_mapping(old) == PARAMS
    scenario = scenario_from_mapping({
        "waypoints": [[0.0, 0.15], [0.0, 0.12]], "segment_duration_s": 0.4, "controller": "multi",
        "plant": {"dynamics": {"unmodelled_viscous_friction_Nms_per_rad": [1e-3, 2e-3]},
                  "actuators": {"torque_noise_std_Nm": 0.01}, "sensors": {"velocity_measurement": "encoder_difference"}}})
    plant = scenario.plant_params
    assert plant.unmodelled_viscous_friction_Nms_per_rad == (1e-3, 2e-3) and plant.torque_noise_std_Nm == (0.01, 0.01)
    assert plant.velocity_measurement == "encoder_difference"
    assert FiveBarParameters.from_mapping(plant.to_mapping()) == plant
    with pytest.raises(ParameterError, match="sensors.velocity_measurement"):
        load_parameters(overrides={"sensors": {"velocity_measurement": "tachometer"}})
    with pytest.raises(ParameterError, match="actuators.torque_noise_std_Nm"):
        load_parameters(overrides={"actuators": {"torque_noise_std_Nm": -1.0}})


def test_encoder_difference_velocity_is_the_quantised_position_difference_over_the_period():
    params = dataclasses.replace(PARAMS, velocity_measurement="encoder_difference", joint_position_noise_std_rad=2e-5)
    plant = FiveBarPlant(params, (0.01, 0.12), start_velocity_mps=(0.2, 0.1))
    first, _ = plant.measure()
    assert np.array_equal(first.velocity, np.zeros(5))          # no earlier reading yet
    previous = first.position
    for _ in range(30):
        plant.step((0.03, -0.02))
        joints, _ = plant.measure()
        expected = (joints.position - previous) / plant.dt
        assert np.max(np.abs(joints.velocity - expected)) <= 1e-12 * np.max(np.abs(expected))
        again, _ = plant.measure()                                  # a second reading of the same sample
        assert np.max(np.abs(again.velocity - (again.position - previous) / plant.dt)) <= 1e-12 * np.max(np.abs(expected))
        previous = again.position
        # the difference of readings quantised to 2^20 counts and noisy: close to the true rates, not equal
        truth = np.array(plant.truth().joint_velocity)
        assert np.max(np.abs(joints.velocity - truth)) < 0.5
    # across the +-pi cut of q13 the difference is of the wrapped angle
    assert abs(plant._encoder_difference([0.0, 0.0, 0.0, 0.0, -math.pi + 1e-4])[4]) < 1.0 / plant.dt


def test_drive_torque_noise_has_the_configured_std_and_zero_mean():
    std = (0.02, 0.05)
    plant = FiveBarPlant(dataclasses.replace(PARAMS, torque_noise_std_Nm=std), (0.0, 0.13), substeps=1)
    quiet = FiveBarPlant(PARAMS, (0.0, 0.13), substeps=1)
    command = (0.05, -0.04)
    noise = []
    for _ in range(4000):
        plant.step(command)
        quiet.step(command)
        noise.append(np.array(plant.applied) - command)
        assert quiet.applied == command
    noise = np.array(noise)
    for i in range(2):
        assert np.std(noise[:, i]) == pytest.approx(std[i], rel=0.05)
        assert abs(np.mean(noise[:, i])) < 4 * std[i] / math.sqrt(len(noise))
    assert abs(np.corrcoef(noise.T)[0, 1]) < 0.1
    joints, imu = plant.measure()
    assert np.array_equal(joints.effort, np.array(plant.applied))   # the drives report what they applied
    # the sensors' noise stream is not disturbed by the drive's (the IMU's z reads gravity + the same noise)
    assert imu.linear_acceleration[2] == quiet.measure()[1].linear_acceleration[2]


@pytest.mark.parametrize("backend", BACKEND_NAMES)
def test_unmodelled_friction_opposes_the_plant_by_its_torque_and_the_model_never_sees_it(backend):
    from fivebar_control.model import ControlModel
    uv, uc = (3e-3, 1e-3), (5e-3, 2e-3)
    params = dataclasses.replace(PARAMS, unmodelled_viscous_friction_Nms_per_rad=uv, unmodelled_coulomb_friction_Nm=uc)
    rough, nominal = make_dynamics(params, backend), make_dynamics(PARAMS, backend)
    y = rough.state_from_platform(0.01, 0.11, 0.3, -0.25)
    qd1, qd2 = rough.joints(y, (0.0,) * 4)[1][:2]
    vs = PARAMS.coulomb_velocity_scale_rad_s
    extra = (uv[0] * qd1 + uc[0] * math.tanh(qd1 / vs), uv[1] * qd2 + uc[1] * math.tanh(qd2 / vs))
    assert min(map(abs, extra)) > 1e-4
    tau = (0.1, -0.05)
    # the plant with unmodelled friction moves as the nominal plant driven by tau minus that friction
    a = rough.acceleration(y, tau)
    b = nominal.acceleration(y, (tau[0] - extra[0], tau[1] - extra[1]))
    assert np.max(np.abs(np.array(a) - b)) < 1e-12 * (1 + np.max(np.abs(b)))
    assert np.max(np.abs(np.array(a) - nominal.acceleration(y, tau))) > 1e-3
    # a controller built from the same parameter set models only the identified friction of eq. 37
    model = ControlModel(params)
    assert model.params.friction_torque(qd1, qd2) == PARAMS.friction_torque(qd1, qd2)
