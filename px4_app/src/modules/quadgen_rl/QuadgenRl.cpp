/****************************************************************************
 *
 * quadgen_rl: see QuadgenRl.hpp and px4_app/README.md.
 *
 ****************************************************************************/

#include "QuadgenRl.hpp"

#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include <lib/mathlib/mathlib.h>
#include <px4_platform_common/getopt.h>
#include <px4_platform_common/log.h>
#include <px4_platform_common/posix.h>
#include <systemlib/mavlink_log.h>

#include "quadgen_actor.h"

namespace
{
// An attitude older than this is not used (the controller then flags bad input and levels).
constexpr hrt_abstime ATTITUDE_TIMEOUT = 100_ms;
// A local position older than this is not used (each axis then drops the loops that need it).
constexpr hrt_abstime POSITION_TIMEOUT = 500_ms;
// After `start`, nothing is published until no other module has published the actuator topics for
// this long (the stock chain must be stopped).
constexpr hrt_abstime STARTUP_CHECK = 1_s;
// Sqrt(2)/2: the Quad-X arm projection of eq (5).
constexpr float SQRT2_2 = 0.70710678f;
// The parameters of the generated table (quadgen_px4_params.h), in its order, from PX4's generated enum
// of this build's parameters: a name missing from the build (the module's MODULE_CONFIG,
// generated/px4/module.yaml, from another quadgen version) does not compile, and no name is a string.
#define QUADGEN_PX4_ENUM(name) px4::params::name,
constexpr px4::params QUADGEN_PARAMS[] = {QUADGEN_PX4_PARAM_NAMES(QUADGEN_PX4_ENUM)};
#undef QUADGEN_PX4_ENUM
static_assert(sizeof(QUADGEN_PARAMS) / sizeof(QUADGEN_PARAMS[0]) == QUADGEN_PX4_N_PARAMS,
	      "one PX4 parameter per entry of the generated table");
}

QuadgenRlAgent::QuadgenRlAgent(QuadgenRl &owner) :
	ScheduledWorkItem("quadgen_rl_agent", px4::wq_configurations::nav_and_controllers),
	_owner(owner)
{
}

void QuadgenRlAgent::Run()
{
	_owner.agent_step();
}

QuadgenRl::QuadgenRl() :
	ModuleParams(nullptr),
	ScheduledWorkItem(MODULE_NAME, px4::wq_configurations::rate_ctrl)
{
	qg_modes_init(&_modes);
	_takeoff_status_pub.advertise();
}

QuadgenRl::~QuadgenRl()
{
	_exiting.store(true);
	_agent.ScheduleClear();

	// Never free the object under a running actor (lifecycle race): wait until the agent work item
	// has left agent_step(), then a grace period in which it must stay out.
	for (int i = 0; i < 200; i++) {
		if (!_agent_busy.load()) {
			px4_usleep(1000);

			if (!_agent_busy.load()) {
				break;
			}
		}

		px4_usleep(1000);
	}

	perf_free(_loop_perf);
	perf_free(_loop_interval_perf);
	perf_free(_agent_perf);
}

void QuadgenRl::read_quadgen_params(quadgen_autopilot_config_t &cfg)
{
	// The generated table: each parameter's value type and the offset of the field it fills (a float,
	// an int32_t, or a uint32_t of 0 or 1 for a boolean); a parameter that cannot be read keeps its field.
	for (int i = 0; i < QUADGEN_PX4_N_PARAMS; i++) {
		const quadgen_px4_param_t &p = QUADGEN_PX4_PARAMS[i];
		unsigned char *base = (p.target == QUADGEN_PX4_TARGET_CONFIG) ? reinterpret_cast<unsigned char *>(&cfg)
				      : reinterpret_cast<unsigned char *>(&_own);
		unsigned char *field = base + p.offset;
		float f = 0.f;
		int32_t n = 0;

		if (p.type == QUADGEN_PX4_TYPE_FLOAT) {
			if (param_get(param_handle(QUADGEN_PARAMS[i]), &f) == PX4_OK) {
				memcpy(field, &f, sizeof(f));
			}

		} else if (param_get(param_handle(QUADGEN_PARAMS[i]), &n) == PX4_OK) {
			const uint32_t flag = (n != 0) ? 1u : 0u;

			if (p.type == QUADGEN_PX4_TYPE_BOOLEAN) {
				memcpy(field, &flag, sizeof(flag));

			} else {
				memcpy(field, &n, sizeof(n));
			}
		}
	}
}

uint32_t QuadgenRl::build_config(quadgen_autopilot_config_t &cfg)
{
	// Vehicle and controller constants as generated (QUADGEN_PARAMS_DEFAULT), then quadgen's parameters
	// (the gains, the controller constants a user tunes per vehicle, the vehicle the controller is told,
	// a and the switches: quadgen_px4_params.h) and PX4's own limits of a position controller
	// (mc_pos_control's parameters).  The module's own parameters take effect at once (no check applies).
	quadgen_autopilot_config_default(&cfg);
	read_quadgen_params(cfg);
	cfg.params.vel_max_xy = _param_mpc_xy_vel_max.get();
	cfg.params.vel_max_up = _param_mpc_z_vel_max_up.get();
	cfg.params.vel_max_down = _param_mpc_z_vel_max_dn.get();
	cfg.params.tilt_max = math::radians(_param_mpc_tiltmax_air.get());
	return quadgen_autopilot_config_check(&cfg);
}

void QuadgenRl::parameters_updated()
{
	quadgen_autopilot_config_t cfg;
	const uint32_t bits = build_config(cfg);

	if (bits != 0u) {
		// Keep flying the last good configuration; say why the new one was refused.
		_config_rejected++;
		mavlink_log_critical(&_mavlink_log_pub, "quadgen_rl: parameters refused: %s\t",
				     quadgen_autopilot_config_reason(bits));
		PX4_ERR("parameters refused: %s", quadgen_autopilot_config_reason(bits));
		return;
	}

	_cfg = cfg;
}

bool QuadgenRl::init()
{
	quadgen_autopilot_config_t cfg;
	const uint32_t bits = build_config(cfg);

	if (bits != 0u) {
		PX4_ERR("not started: %s", quadgen_autopilot_config_reason(bits));
		return false;
	}

	_cfg = cfg;
	quadgen_autopilot_init(&_cfg, &_state);

	// The controller was generated for one rate; the gyro must come at least that fast.
	int32_t gyro_rate = 0;
	const param_t gyro_rate_param = param_find("IMU_GYRO_RATEMAX");

	if (gyro_rate_param != PARAM_INVALID && param_get(gyro_rate_param, &gyro_rate) == PX4_OK
	    && (float)gyro_rate < 0.99f * QUADGEN_AUTOPILOT_RATE_HZ) {
		PX4_ERR("not started: IMU_GYRO_RATEMAX = %d Hz is below the controller rate %.0f Hz the code was "
			"generated for; set IMU_GYRO_RATEMAX >= %.0f (or regenerate for this rate)", (int)gyro_rate,
			(double)QUADGEN_AUTOPILOT_RATE_HZ, (double)QUADGEN_AUTOPILOT_RATE_HZ);
		return false;
	}

	if (!_vehicle_angular_velocity_sub.registerCallback()) {
		PX4_ERR("callback registration failed");
		return false;
	}

	_started = hrt_absolute_time();
	return true;
}

bool QuadgenRl::foreign_publisher(hrt_abstime since)
{
	actuator_motors_s motors;
	vehicle_torque_setpoint_s torque;
	vehicle_rates_setpoint_s rates;

	return (_actuator_motors_sub.copy(&motors) && motors.timestamp > since)
	       || (_vehicle_torque_setpoint_sub.copy(&torque) && torque.timestamp > since)
	       || (_vehicle_rates_setpoint_sub.copy(&rates) && rates.timestamp > since);
}

void QuadgenRl::update_inputs(hrt_abstime now)
{
	_vehicle_attitude_sub.update(&_attitude);
	_vehicle_control_mode_sub.update(&_control_mode);
	_vehicle_status_sub.update(&_vehicle_status);
	_vehicle_land_detected_sub.update(&_land_detected);
	_vehicle_constraints_sub.update(&_constraints);
	_trajectory_setpoint_sub.update(&_setpoint);

	if (_vehicle_local_position_sub.update(&_local_position)) {
		const vehicle_local_position_s &lp = _local_position;

		if (!_reset_counters_known) {
			// The first estimate: its counters are where we start, not a reset.
			_xy_reset_counter = lp.xy_reset_counter;
			_z_reset_counter = lp.z_reset_counter;
			_vxy_reset_counter = lp.vxy_reset_counter;
			_heading_reset_counter = lp.heading_reset_counter;
			_reset_counters_known = true;
		}

		const bool any_reset = lp.xy_reset_counter != _xy_reset_counter || lp.z_reset_counter != _z_reset_counter
				       || lp.vxy_reset_counter != _vxy_reset_counter
				       || lp.heading_reset_counter != _heading_reset_counter;
		// Estimator resets (EKF2): shift what we hold by the same step, as mc_pos_control does, so the
		// vehicle does not jump to follow the estimate's discontinuity.
		const bool setpoint_older = _setpoint.timestamp != 0 && _setpoint.timestamp < lp.timestamp;

		if (lp.xy_reset_counter != _xy_reset_counter) {
			if (setpoint_older) {
				_setpoint.position[0] += lp.delta_xy[0];
				_setpoint.position[1] += lp.delta_xy[1];
			}

			qg_modes_shift(&_modes, lp.delta_xy[0], lp.delta_xy[1], 0.f, 0.f);
			_reset_pending = true;
		}

		if (lp.z_reset_counter != _z_reset_counter) {
			if (setpoint_older) {
				_setpoint.position[2] += lp.delta_z;
			}

			qg_modes_shift(&_modes, 0.f, 0.f, lp.delta_z, 0.f);
		}

		if (lp.vxy_reset_counter != _vxy_reset_counter) {
			if (setpoint_older) {
				_setpoint.velocity[0] += lp.delta_vxy[0];
				_setpoint.velocity[1] += lp.delta_vxy[1];
			}

			_reset_pending = true;
		}

		if (lp.heading_reset_counter != _heading_reset_counter) {
			if (setpoint_older && PX4_ISFINITE(_setpoint.yaw)) {
				_setpoint.yaw = matrix::wrap_pi(_setpoint.yaw + lp.delta_heading);
			}

			qg_modes_shift(&_modes, 0.f, 0.f, 0.f, lp.delta_heading);
		}

		if (any_reset) {
			_resets_absorbed++;
		}

		_xy_reset_counter = lp.xy_reset_counter;
		_z_reset_counter = lp.z_reset_counter;
		_vxy_reset_counter = lp.vxy_reset_counter;
		_heading_reset_counter = lp.heading_reset_counter;
	}

	// A quaternion reset of the attitude estimate moves the heading we hold with it.
	if (_attitude.quat_reset_counter != _quat_reset_counter) {
		const float delta_yaw = matrix::Eulerf(matrix::Quatf(_attitude.delta_q_reset)).psi();

		if (PX4_ISFINITE(delta_yaw) && _quat_counter_known) {
			qg_modes_shift(&_modes, 0.f, 0.f, 0.f, delta_yaw);
		}

		_quat_reset_counter = _attitude.quat_reset_counter;
		_quat_counter_known = _attitude.timestamp != 0;
	}

	_attitude_fresh = _attitude.timestamp != 0 && now < _attitude.timestamp_sample + ATTITUDE_TIMEOUT;
	_position_fresh = _local_position.timestamp != 0 && now < _local_position.timestamp_sample + POSITION_TIMEOUT;
	const hrt_abstime sp_timeout = (hrt_abstime)(math::max(_own.sp_timeout, 0.1f) * 1e6f);
	_setpoint_fresh = _setpoint.timestamp != 0 && now < _setpoint.timestamp + sp_timeout;
}

void QuadgenRl::measurement(const vehicle_angular_velocity_s &rates, quadgen_measurement_t &meas) const
{
	// vehicle_attitude.q: Hamilton w-x-y-z, rotation FRD body -> NED; ZYX Euler (phi, theta, psi).
	const matrix::Eulerf euler{matrix::Quatf{_attitude.q}};
	const vehicle_local_position_s &lp = _local_position;
	const bool pos = _position_fresh;

	// An estimate PX4 marks invalid, or one that is stale, is passed as NaN: the generated controller
	// replaces it, flags bad input and drops the loops that need it.
	meas.x = (pos && lp.xy_valid) ? lp.x : NAN;
	meas.y = (pos && lp.xy_valid) ? lp.y : NAN;
	meas.z = (pos && lp.z_valid) ? lp.z : NAN;
	meas.vx = (pos && lp.v_xy_valid) ? lp.vx : NAN;
	meas.vy = (pos && lp.v_xy_valid) ? lp.vy : NAN;
	meas.vz = (pos && lp.v_z_valid) ? lp.vz : NAN;
	meas.phi = _attitude_fresh ? euler.phi() : NAN;
	meas.theta = _attitude_fresh ? euler.theta() : NAN;
	meas.psi = _attitude_fresh ? euler.psi() : NAN;
	meas.p = rates.xyz[0];
	meas.q = rates.xyz[1];
	meas.r = rates.xyz[2];
}

static_assert(QG_TAKEOFF_DISARMED == takeoff_status_s::TAKEOFF_STATE_DISARMED
	      && QG_TAKEOFF_SPOOLUP == takeoff_status_s::TAKEOFF_STATE_SPOOLUP
	      && QG_TAKEOFF_READY == takeoff_status_s::TAKEOFF_STATE_READY_FOR_TAKEOFF
	      && QG_TAKEOFF_RAMPUP == takeoff_status_s::TAKEOFF_STATE_RAMPUP
	      && QG_TAKEOFF_FLIGHT == takeoff_status_s::TAKEOFF_STATE_FLIGHT, "quadgen_modes numbers takeoff_status");

qg_modes_input_t QuadgenRl::modes_input(hrt_abstime now, float dt) const
{
	qg_modes_input_t in{};
	in.flown_mode = _control_mode.flag_multicopter_position_control_enabled;
	in.offboard = _control_mode.flag_control_offboard_enabled;
	in.armed = _control_mode.flag_armed;
	in.nav_state = _vehicle_status.nav_state;
	in.setpoint_fresh = _setpoint_fresh;
	in.task_want_takeoff = _constraints.want_takeoff;
	in.landed = _land_detected.landed;
	in.now_us = now;
	in.dt = dt;
	in.spoolup_s = _param_com_spoolup_time.get();
	in.ramp_s = _param_mpc_tko_ramp_t.get();
	return in;
}

qg_setpoint_t QuadgenRl::modes_setpoint() const
{
	qg_setpoint_t sp{};

	for (int i = 0; i < 3; i++) {
		sp.position[i] = _setpoint.position[i];
		sp.velocity[i] = _setpoint.velocity[i];
		sp.acceleration[i] = _setpoint.acceleration[i];
	}

	sp.yaw = _setpoint.yaw;
	sp.yawspeed = _setpoint.yawspeed;
	sp.timestamp_us = _setpoint.timestamp;
	return sp;
}

void QuadgenRl::reference(const quadgen_measurement_t &meas, float dt, quadgen_reference_t &ref)
{
	const qg_modes_input_t in = modes_input(_last_step, dt);
	const qg_setpoint_t sp = modes_setpoint();
	const float pos[3] {meas.x, meas.y, meas.z};
	qg_modes_ref_t r{};
	const uint32_t events = qg_modes_reference(&_modes, &in, &sp, pos, meas.psi, &r);

	if (events & QG_MODES_UNFLOWN_MODE) {
		mavlink_log_critical(&_mavlink_log_pub, "quadgen_rl: mode %d is not flown by quadgen (attitude, rate "
				     "or manual); holding position\t", (int)_vehicle_status.nav_state);
	}

	if (events & QG_MODES_SETPOINT_TIMEOUT) {
		_setpoint_timeouts++;
		mavlink_log_critical(&_mavlink_log_pub, "quadgen_rl: no trajectory_setpoint for %.1f s; holding position\t",
				     (double)_own.sp_timeout);
	}

	ref.x_r = r.position[0];
	ref.y_r = r.position[1];
	ref.z_r = r.position[2];
	ref.vx_r = r.velocity[0];
	ref.vy_r = r.velocity[1];
	ref.vz_r = r.velocity[2];
	ref.ax_r = r.acceleration[0];
	ref.ay_r = r.acceleration[1];
	ref.az_r = r.acceleration[2];
	ref.psi_r = r.yaw;
}

bool QuadgenRl::want_takeoff(const quadgen_measurement_t &meas, hrt_abstime now) const
{
	const qg_modes_input_t in = modes_input(now, 0.f);
	const qg_setpoint_t sp = modes_setpoint();
	return qg_modes_want_takeoff(&in, &sp, meas.z) != 0;
}

QuadgenRl::Takeoff QuadgenRl::update_takeoff(bool armed, bool want, hrt_abstime now, float dt)
{
	qg_modes_input_t in = modes_input(now, dt);
	in.armed = armed;
	uint32_t events = 0u;
	qg_modes_update_takeoff(&_modes, &in, want, &events);

	if (events & QG_MODES_RAMP_START) {
		quadgen_autopilot_init(&_cfg, &_state);	// filters at rest at the start of the climb
	}

	return takeoff_state();
}

void QuadgenRl::publish_motors_stopped(hrt_abstime timestamp_sample)
{
	actuator_motors_s motors{};
	motors.timestamp_sample = timestamp_sample;

	for (int i = 0; i < actuator_motors_s::NUM_CONTROLS; i++) {
		motors.control[i] = NAN;	// disarmed: PX4's output drivers hold the disarmed value
	}

	motors.timestamp = hrt_absolute_time();
	_actuator_motors_pub.publish(motors);
	_last_motor_publish = motors.timestamp;
}

void QuadgenRl::publish(const quadgen_output_t *out, const quadgen_reference_t &ref, hrt_abstime timestamp_sample)
{
	const quadgen_params_t &p = _cfg.params;
	float u[QUADGEN_N_MOTORS] {};
	float collective = 0.f;
	float torque[3] {};

	if (out != nullptr) {
		quadgen_autopilot_motor_commands(out, u);
		// PX4 normalisation: collective thrust in [0, 1] of 4 Tmax; torques in [-1, 1] of the largest the
		// Quad-X can produce about each axis (eq 5: sqrt(2) l Tmax for roll and pitch, 2 cD/cL Tmax for yaw).
		collective = math::constrain(out->T_total / (4.f * p.Tmax), 0.f, 1.f);
		torque[0] = math::constrain(out->M_p / (2.f * SQRT2_2 * p.l * p.Tmax), -1.f, 1.f);
		torque[1] = math::constrain(out->M_q / (2.f * SQRT2_2 * p.l * p.Tmax), -1.f, 1.f);
		torque[2] = math::constrain(out->M_r / (2.f * p.cD_cL * p.Tmax), -1.f, 1.f);
	}

	// Motors 1-4 in PX4 Quad-X order (the generated mixer's order); 0 is ground idle when armed.
	actuator_motors_s motors{};
	motors.timestamp_sample = timestamp_sample;

	for (int i = 0; i < actuator_motors_s::NUM_CONTROLS; i++) {
		motors.control[i] = (i < QUADGEN_N_MOTORS) ? u[i] : NAN;
	}

	motors.timestamp = hrt_absolute_time();
	_actuator_motors_pub.publish(motors);
	_last_motor_publish = motors.timestamp;

	vehicle_thrust_setpoint_s thrust{};
	thrust.timestamp_sample = timestamp_sample;
	thrust.xyz[0] = 0.f;
	thrust.xyz[1] = 0.f;
	thrust.xyz[2] = -collective;
	thrust.timestamp = motors.timestamp;
	_vehicle_thrust_setpoint_pub.publish(thrust);

	vehicle_torque_setpoint_s torque_sp{};
	torque_sp.timestamp_sample = timestamp_sample;
	torque_sp.xyz[0] = torque[0];
	torque_sp.xyz[1] = torque[1];
	torque_sp.xyz[2] = torque[2];
	torque_sp.timestamp = motors.timestamp;
	_vehicle_torque_setpoint_pub.publish(torque_sp);

	// The attitude reference the inner loop tracked (phi_r, theta_r of eq 10, the yaw reference) and
	// the position reference: what the logger and log analysis (quadgen log) compare against.
	vehicle_attitude_setpoint_s att_sp{};
	const float phi_r = (out != nullptr) ? out->phi_r : 0.f;
	const float theta_r = (out != nullptr) ? out->theta_r : 0.f;
	att_sp.roll_body = phi_r;
	att_sp.pitch_body = theta_r;
	att_sp.yaw_body = PX4_ISFINITE(ref.psi_r) ? ref.psi_r : (PX4_ISFINITE(_attitude.q[0])
			  ? matrix::Eulerf(matrix::Quatf(_attitude.q)).psi() : 0.f);
	const matrix::Quatf q_d{matrix::Eulerf{att_sp.roll_body, att_sp.pitch_body, att_sp.yaw_body}};
	q_d.copyTo(att_sp.q_d);
	att_sp.thrust_body[0] = 0.f;
	att_sp.thrust_body[1] = 0.f;
	att_sp.thrust_body[2] = -collective;
	att_sp.yaw_sp_move_rate = PX4_ISFINITE(_setpoint.yawspeed) ? _setpoint.yawspeed : 0.f;
	att_sp.timestamp = motors.timestamp;
	_vehicle_attitude_setpoint_pub.publish(att_sp);

	vehicle_local_position_setpoint_s lp_sp{};
	lp_sp.x = ref.x_r;
	lp_sp.y = ref.y_r;
	lp_sp.z = ref.z_r;
	lp_sp.vx = ref.vx_r;
	lp_sp.vy = ref.vy_r;
	lp_sp.vz = ref.vz_r;
	lp_sp.acceleration[0] = ref.ax_r;
	lp_sp.acceleration[1] = ref.ay_r;
	lp_sp.acceleration[2] = ref.az_r;
	lp_sp.thrust[0] = 0.f;
	lp_sp.thrust[1] = 0.f;
	lp_sp.thrust[2] = -collective;	// the hover-thrust estimator fuses this against the measured acceleration
	lp_sp.yaw = ref.psi_r;
	lp_sp.yawspeed = PX4_ISFINITE(_setpoint.yawspeed) ? _setpoint.yawspeed : NAN;
	lp_sp.timestamp = motors.timestamp;
	_local_pos_sp_pub.publish(lp_sp);
}

void QuadgenRl::publish_takeoff_status()
{
	const uint8_t state = static_cast<uint8_t>(takeoff_state());
	const float tilt = (takeoff_state() < Takeoff::flight) ? math::radians(_param_mpc_tiltmax_lnd.get()) : _cfg.params.tilt_max;

	if (state != _takeoff_status_pub.get().takeoff_state || fabsf(tilt - _takeoff_status_pub.get().tilt_limit) > FLT_EPSILON) {
		_takeoff_status_pub.get().takeoff_state = state;
		_takeoff_status_pub.get().tilt_limit = tilt;
		_takeoff_status_pub.get().timestamp = hrt_absolute_time();
		_takeoff_status_pub.update();
	}
}

void QuadgenRl::Run()
{
	if (should_exit()) {
		_vehicle_angular_velocity_sub.unregisterCallback();
		exit_and_cleanup();	// the destructor waits for a running actor
		return;
	}

	vehicle_angular_velocity_s rates;

	if (!_vehicle_angular_velocity_sub.update(&rates)) {
		return;
	}

	const hrt_abstime now = rates.timestamp_sample;
	const hrt_abstime step_us = (hrt_abstime)(1e6f / QUADGEN_AUTOPILOT_RATE_HZ + 0.5f);

	// Decimate the gyro to the generated controller rate: a step when the next one is due (a quarter
	// period early at most); resynchronise after a gap.
	if (_next_step != 0 && now + step_us / 4 < _next_step) {
		return;
	}

	_next_step = (_next_step == 0 || now > _next_step + step_us) ? now + step_us : _next_step + step_us;
	const float dt = (_last_step != 0) ? math::constrain((now - _last_step) * 1e-6f, 0.0005f, 0.02f) : 1.f / QUADGEN_AUTOPILOT_RATE_HZ;
	_last_step = now;

	perf_begin(_loop_perf);
	perf_count(_loop_interval_perf);

	// The rate the controller really runs at, over one-second windows.
	_rate_window_steps++;

	if (now >= _rate_window_start + 1_s) {
		if (_rate_window_start != 0) {
			_rate_hz = (float)_rate_window_steps * 1e6f / (float)(now - _rate_window_start);

			if (_control_mode.flag_armed && _rate_hz < 0.9f * QUADGEN_AUTOPILOT_RATE_HZ && !_rate_warned) {
				mavlink_log_critical(&_mavlink_log_pub, "quadgen_rl: controller at %.0f Hz, generated for %.0f Hz\t",
						     (double)_rate_hz, (double)QUADGEN_AUTOPILOT_RATE_HZ);
				_rate_warned = true;
			}
		}

		_rate_window_start = now;
		_rate_window_steps = 0;
	}

	if (_parameter_update_sub.updated()) {
		parameter_update_s param_update;
		_parameter_update_sub.copy(&param_update);
		updateParams();
		parameters_updated();
	}

	update_inputs(now);

	// Start-up check: while another module publishes the actuator topics, publish nothing; stop.
	if (!_operational) {
		if (foreign_publisher(_started)) {
			PX4_ERR("not started: another module publishes actuator_motors, vehicle_torque_setpoint or "
				"vehicle_rates_setpoint (stop mc_rate_control, mc_att_control, mc_pos_control and "
				"control_allocator first: init/extras.txt)");
			request_stop();
			perf_end(_loop_perf);
			return;
		}

		if (hrt_absolute_time() < _started + STARTUP_CHECK) {
			perf_end(_loop_perf);
			return;
		}

		_operational = true;
		PX4_INFO("running: controller at %.0f Hz, actor %s", (double)QUADGEN_AUTOPILOT_RATE_HZ,
			 _cfg.actor_enabled ? "on" : "off");
	}

	// While running: count actuator_motors messages that are not ours.
	actuator_motors_s last_motors;

	if (_actuator_motors_sub.update(&last_motors) && last_motors.timestamp != _last_motor_publish
	    && _last_motor_publish != 0) {
		if (_foreign_motor_messages++ == 0) {
			mavlink_log_critical(&_mavlink_log_pub, "quadgen_rl: another module publishes actuator_motors\t");
			PX4_ERR("another module publishes actuator_motors (control_allocator running?)");
		}
	}

	const bool armed = _control_mode.flag_armed;

	if (!armed) {
		// Disarmed: filters at rest, manual gains, no gain result from before survives (new epoch).
		if (takeoff_state() != Takeoff::disarmed) {
			_epoch++;
		}

		update_takeoff(false, false, now, dt);
		quadgen_autopilot_init(&_cfg, &_state);
		_tuned_ready.store(false);
		qg_modes_disarm(&_modes);
		_reset_pending = false;
		publish_motors_stopped(now);
		publish_takeoff_status();
		perf_end(_loop_perf);
		return;
	}

	quadgen_measurement_t meas{};
	quadgen_reference_t ref{};
	measurement(rates, meas);
	reference(meas, dt, ref);

	const Takeoff takeoff = update_takeoff(true, want_takeoff(meas, now), now, dt);
	publish_takeoff_status();

	// On the ground before take-off (spool-up, ready), or flying with ground contact while landing:
	// ground idle, filters at rest (no wind-up against the ground), as mc_pos_control does.
	if (takeoff < Takeoff::rampup || (takeoff == Takeoff::flight && _land_detected.ground_contact
					  && (!PX4_ISFINITE(ref.vz_r) || ref.vz_r > 0.f))) {
		quadgen_autopilot_init(&_cfg, &_state);
		publish(nullptr, ref, now);
		perf_end(_loop_perf);
		return;
	}

	// The climb ramp: the upward speed limit grows from almost zero to MPC_Z_VEL_MAX_UP.
	quadgen_autopilot_config_t cfg = _cfg;

	if (takeoff == Takeoff::rampup) {
		cfg.params.vel_max_up = math::max(_cfg.params.vel_max_up * _modes.ramp_progress, 0.05f);
		cfg.params.tilt_max = math::radians(math::constrain(_param_mpc_tiltmax_lnd.get(), 1.f, 89.f));
	}

	if (_reset_pending) {
		quadgen_autopilot_absorb_reset(&cfg, &_state, &meas);
		_reset_pending = false;
	}

	// Tuned gains from the agent work item take effect from this controller step on.
	if (_tuned_ready.load()) {
		if (_tuned_epoch == _epoch) {
			// The run-time guard on the observation this result came from (the agent only read _obs).
			(void)quadgen_autopilot_guard(&cfg, &_state, _obs, _tuned_n, _tuned_k, _tuned_status);
			quadgen_autopilot_hold(&_state, _tuned_n, _tuned_k, _tuned_status);

			if (_tuned_status & QUADGEN_AUTOPILOT_ACTOR_FALLBACK) {
				_fallback_steps++;
			}

		} else {
			_stale_results++;
		}

		_tuned_ready.store(false);
	}

	// Agent step due (the generated schedule): hand the observation to the agent work item.
	if (quadgen_autopilot_agent_due(&_state)) {
		if (!_obs_pending.load()) {
			quadgen_autopilot_observation(&_state, &meas, &ref, _obs);
			_obs_cfg = cfg;
			_obs_epoch = _epoch;
			_obs_pending.store(true);
			_agent.ScheduleNow();

		} else {
			_agent_overruns++;
		}
	}

	quadgen_output_t out;
	_status = quadgen_autopilot_control(&cfg, &_state, &meas, &ref, &out);
	publish(&out, ref, now);

	perf_end(_loop_perf);
}

void QuadgenRl::agent_step()
{
	_agent_busy.store(true);

	if (_exiting.load() || !_obs_pending.load()) {
		_agent_busy.store(false);
		return;
	}

	if (_tuned_ready.load()) {
		// The rate loop has not taken the previous result yet (it does at its next step).
		_agent.ScheduleDelayed(1_ms);
		_agent_busy.store(false);
		return;
	}

	perf_begin(_agent_perf);
	_tuned_status = quadgen_autopilot_tune(&_obs_cfg, _obs, _tuned_n, _tuned_k);
	perf_end(_agent_perf);
	_tuned_epoch = _obs_epoch;

	_tuned_ready.store(true);
	_obs_pending.store(false);
	_agent_busy.store(false);
}

int QuadgenRl::bench(int iterations)
{
	quadgen_autopilot_config_t cfg;
	quadgen_autopilot_state_t state;
	quadgen_autopilot_config_default(&cfg);
	quadgen_autopilot_init(&cfg, &state);

	quadgen_measurement_t meas{};
	meas.z = -2.f;
	quadgen_reference_t ref{};
	ref.z_r = -2.f;
	quadgen_output_t out{};
	float obs[QUADGEN_AUTOPILOT_N_OBS];
	float n[QUADGEN_AUTOPILOT_N_ACTIONS];
	float k[QUADGEN_N_TUNED_GAINS];
	quadgen_autopilot_observation(&state, &meas, &ref, obs);

	uint32_t sink = 0;
	const hrt_abstime t0 = hrt_absolute_time();

	for (int i = 0; i < iterations; i++) {
		obs[0] = 0.001f * (float)(i & 63);	// a different input each time
		sink ^= quadgen_autopilot_tune(&cfg, obs, n, k);
	}

	const hrt_abstime t1 = hrt_absolute_time();

	for (int i = 0; i < iterations; i++) {
		meas.x = 0.001f * (float)(i & 63);
		sink ^= quadgen_autopilot_control(&cfg, &state, &meas, &ref, &out);
	}

	const hrt_abstime t2 = hrt_absolute_time();

	const float actor_us = (float)(t1 - t0) / (float)iterations;
	const float control_us = (float)(t2 - t1) / (float)iterations;
	PX4_INFO("actor (%d parameters) + gain law: %.1f us per inference, %.0f inferences/s",
		 QUADGEN_ACTOR_NUM_PARAMS, (double)actor_us, (double)(1e6f / actor_us));
	PX4_INFO("controller step: %.2f us per step, %.0f steps/s (budget at %.0f Hz: %.0f us)",
		 (double)control_us, (double)(1e6f / control_us), (double)QUADGEN_AUTOPILOT_RATE_HZ,
		 (double)(1e6f / QUADGEN_AUTOPILOT_RATE_HZ));
	PX4_INFO("CPU load at %d Hz control + %.0f Hz actor: %.1f %% (status word 0x%x)",
		 (int)QUADGEN_AUTOPILOT_RATE_HZ, (double)(1.f / QUADGEN_AUTOPILOT_AGENT_PERIOD_S),
		 (double)((control_us * QUADGEN_AUTOPILOT_RATE_HZ + actor_us / QUADGEN_AUTOPILOT_AGENT_PERIOD_S) * 1e-4f),
		 (unsigned)sink);
	return 0;
}

int QuadgenRl::print_status()
{
	static const char *const takeoff_names[] = {"uninitialized", "disarmed", "spoolup", "ready_for_takeoff", "rampup", "flight"};
	const unsigned t = static_cast<unsigned>(_modes.takeoff);
	PX4_INFO("%s: controller at %.0f Hz (generated for %.0f Hz), actor %s, a = %.2f",
		 _operational ? "running" : "start-up check", (double)_rate_hz, (double)QUADGEN_AUTOPILOT_RATE_HZ,
		 _cfg.actor_enabled ? "on" : "off", (double)_cfg.a);
	PX4_INFO("takeoff state %s, nav_state %d, %s", t < 6 ? takeoff_names[t] : "?", (int)_vehicle_status.nav_state,
		 _modes.holding ? "holding (mode not flown or setpoint timeout)" : "flying trajectory_setpoint");
	PX4_INFO("status 0x%05x: saturated %d, bad input %d, attitude limit %d, actor fallback %d, config fallback %d, "
		 "guard %d (agent weight %.2f)", (unsigned)_status, (_status & QUADGEN_AUTOPILOT_SATURATED) != 0,
		 (_status & QUADGEN_AUTOPILOT_BAD_INPUT) != 0, (_status & QUADGEN_AUTOPILOT_ATTITUDE_LIMIT) != 0,
		 (_status & QUADGEN_AUTOPILOT_ACTOR_FALLBACK) != 0, (_status & QUADGEN_AUTOPILOT_CONFIG_FALLBACK) != 0,
		 (_status & QUADGEN_AUTOPILOT_GUARD) != 0, (double)_state.guard[2]);
	PX4_INFO("tuned gains k_P1,att %.3f k_P1,psi %.3f k_P2,att %.3f k_P2,psi %.3f k_D,att %.4f",
		 (double)_state.k[0], (double)_state.k[1], (double)_state.k[2], (double)_state.k[3], (double)_state.k[4]);
	PX4_INFO("agent steps with fallback %u, skipped (actor busy) %u, dropped after disarm %u",
		 (unsigned)_fallback_steps, (unsigned)_agent_overruns, (unsigned)_stale_results);
	PX4_INFO("inputs: attitude %s, position %s, setpoint %s; setpoint timeouts %u, estimator resets absorbed %u",
		 _attitude_fresh ? "ok" : "stale", _position_fresh ? "ok" : "stale", _setpoint_fresh ? "ok" : "stale",
		 (unsigned)_setpoint_timeouts, (unsigned)_resets_absorbed);
	PX4_INFO("foreign actuator_motors messages %u, parameter updates refused %u", (unsigned)_foreign_motor_messages,
		 (unsigned)_config_rejected);
	perf_print_counter(_loop_perf);
	perf_print_counter(_loop_interval_perf);
	perf_print_counter(_agent_perf);
	return 0;
}

int QuadgenRl::task_spawn(int argc, char *argv[])
{
	QuadgenRl *instance = new QuadgenRl();

	if (instance) {
		_object.store(instance);
		_task_id = task_id_is_work_queue;

		if (instance->init()) {
			return PX4_OK;
		}

	} else {
		PX4_ERR("alloc failed");
	}

	delete instance;
	_object.store(nullptr);
	_task_id = -1;

	return PX4_ERROR;
}

int QuadgenRl::custom_command(int argc, char *argv[])
{
	if (argc > 0 && strcmp(argv[0], "bench") == 0) {
		int iterations = 1000;
		int myoptind = 1;
		int ch;
		const char *myoptarg = nullptr;

		while ((ch = px4_getopt(argc, argv, "n:", &myoptind, &myoptarg)) != EOF) {
			if (ch == 'n') {
				iterations = (int)strtol(myoptarg, nullptr, 10);

			} else {
				return print_usage("unknown option");
			}
		}

		if (iterations < 1) {
			return print_usage("-n must be positive");
		}

		return bench(iterations);
	}

	return print_usage("unknown command");
}

int QuadgenRl::print_usage(const char *reason)
{
	if (reason) {
		PX4_WARN("%s\n", reason);
	}

	PRINT_MODULE_DESCRIPTION(
		R"DESCR_STR(
### Description
The quadgen cascaded controller (position with velocity/acceleration feed-forward, attitude with
feedback linearisation, Quad-X mixer with attitude priority) with five inner-loop gains tuned online
by a baked reinforcement-learning actor (generated C).

Replaces mc_pos_control, mc_att_control, mc_rate_control and control_allocator (stop them first:
init/extras.txt). Flies trajectory_setpoint in every mode with multicopter position control
(Position, Hold, Takeoff, Land, Mission, RTL, Offboard position/velocity/acceleration, Altitude);
holds position in the others. Publishes actuator_motors, vehicle_thrust_setpoint,
vehicle_torque_setpoint, vehicle_attitude_setpoint, vehicle_local_position_setpoint and takeoff_status.

### Examples
Time the generated code on this board (disarmed):
$ quadgen_rl bench -n 2000
)DESCR_STR");

	PRINT_MODULE_USAGE_NAME("quadgen_rl", "controller");
	PRINT_MODULE_USAGE_COMMAND("start");
	PRINT_MODULE_USAGE_COMMAND_DESCR("bench", "Time actor inference and controller step");
	PRINT_MODULE_USAGE_PARAM_INT('n', 1000, 1, 100000, "Iterations", true);
	PRINT_MODULE_USAGE_DEFAULT_COMMANDS();

	return 0;
}

extern "C" __EXPORT int quadgen_rl_main(int argc, char *argv[])
{
	return QuadgenRl::main(argc, argv);
}
