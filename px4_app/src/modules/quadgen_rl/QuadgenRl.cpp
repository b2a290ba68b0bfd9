/****************************************************************************
 *
 * quadgen_rl: see QuadgenRl.hpp.
 *
 ****************************************************************************/

#include "QuadgenRl.hpp"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include <lib/mathlib/mathlib.h>
#include <px4_platform_common/getopt.h>
#include <px4_platform_common/log.h>

#include "quadgen_actor.h"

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
	// Vehicle and controller constants as generated (QUADGEN_PARAMS_DEFAULT), then the parameters.
	quadgen_autopilot_config_default(&_cfg);
	parameters_updated();
	quadgen_autopilot_init(&_cfg, &_state);
}

QuadgenRl::~QuadgenRl()
{
	_agent.ScheduleClear();
	perf_free(_loop_perf);
	perf_free(_loop_interval_perf);
	perf_free(_agent_perf);
}

bool QuadgenRl::init()
{
	if (!_vehicle_angular_velocity_sub.registerCallback()) {
		PX4_ERR("callback registration failed");
		return false;
	}

	return true;
}

void QuadgenRl::parameters_updated()
{
	_cfg.manual.kP1_z = _param_qg_kp1_z.get();
	_cfg.manual.kP2_z = _param_qg_kp2_z.get();
	_cfg.manual.kP1_xy = _param_qg_kp1_xy.get();
	_cfg.manual.kP2_xy = _param_qg_kp2_xy.get();
	_cfg.manual.kD_xy = _param_qg_kd_xy.get();
	_cfg.manual.kP1_att = _param_qg_kp1_att.get();
	_cfg.manual.kP1_psi = _param_qg_kp1_psi.get();
	_cfg.manual.kP2_att = _param_qg_kp2_att.get();
	_cfg.manual.kP2_psi = _param_qg_kp2_psi.get();
	_cfg.manual.kD_att = _param_qg_kd_att.get();
	_cfg.a = _param_qg_gain_a.get();
	_cfg.actor_enabled = _param_qg_actor_en.get() ? 1u : 0u;
}

void QuadgenRl::read_inputs(const vehicle_angular_velocity_s &rates, quadgen_measurement_t &meas,
			    quadgen_reference_t &ref)
{
	// vehicle_attitude.q: Hamilton w-x-y-z, rotation FRD body -> NED; ZYX Euler (phi, theta, psi).
	const matrix::Eulerf euler{matrix::Quatf{_attitude.q}};
	const bool attitude_ok = _attitude.timestamp != 0;
	const bool setpoint_ok = _setpoint.timestamp != 0;

	// An estimate PX4 marks invalid (or never published) is passed as NaN: the generated controller
	// replaces it and reports it (status bit bad input).
	meas.x = _local_position.xy_valid ? _local_position.x : NAN;
	meas.y = _local_position.xy_valid ? _local_position.y : NAN;
	meas.z = _local_position.z_valid ? _local_position.z : NAN;
	meas.vx = _local_position.v_xy_valid ? _local_position.vx : NAN;
	meas.vy = _local_position.v_xy_valid ? _local_position.vy : NAN;
	meas.vz = _local_position.v_z_valid ? _local_position.vz : NAN;
	meas.phi = attitude_ok ? euler.phi() : NAN;
	meas.theta = attitude_ok ? euler.theta() : NAN;
	meas.psi = attitude_ok ? euler.psi() : NAN;
	meas.p = rates.xyz[0];
	meas.q = rates.xyz[1];
	meas.r = rates.xyz[2];

	// The generated controller replaces a non-finite measurement by 0: without a position estimate the
	// position reference is withheld too (NaN: hold), so no axis flies towards a setpoint blind.
	ref.x_r = (setpoint_ok && _local_position.xy_valid) ? _setpoint.position[0] : NAN;
	ref.y_r = (setpoint_ok && _local_position.xy_valid) ? _setpoint.position[1] : NAN;
	ref.z_r = (setpoint_ok && _local_position.z_valid) ? _setpoint.position[2] : NAN;
	ref.psi_r = (setpoint_ok && attitude_ok) ? _setpoint.yaw : NAN;
}

void QuadgenRl::publish_motors(const float u[QUADGEN_N_MOTORS], hrt_abstime timestamp_sample)
{
	actuator_motors_s motors{};
	motors.timestamp_sample = timestamp_sample;
	motors.reversible_flags = 0;

	for (int i = 0; i < actuator_motors_s::NUM_CONTROLS; i++) {
		// Motors 1-4 in PX4 Quad-X order (the generated mixer's order); NaN: not driven.
		motors.control[i] = (u != nullptr && i < QUADGEN_N_MOTORS) ? u[i] : NAN;
	}

	motors.timestamp = hrt_absolute_time();
	_actuator_motors_pub.publish(motors);
}

void QuadgenRl::Run()
{
	if (should_exit()) {
		_vehicle_angular_velocity_sub.unregisterCallback();
		_agent.ScheduleClear();
		exit_and_cleanup();
		return;
	}

	perf_begin(_loop_perf);
	perf_count(_loop_interval_perf);

	if (_parameter_update_sub.updated()) {
		parameter_update_s param_update;
		_parameter_update_sub.copy(&param_update);
		updateParams();
		parameters_updated();
	}

	vehicle_angular_velocity_s rates;

	if (_vehicle_angular_velocity_sub.update(&rates)) {
		const hrt_abstime now = rates.timestamp_sample;
		const float dt = math::constrain((now - _last_run) * 1e-6f, 0.000125f, 0.02f);
		_last_run = now;
		_dt_avg = 0.99f * _dt_avg + 0.01f * dt;

		_vehicle_attitude_sub.update(&_attitude);
		_vehicle_local_position_sub.update(&_local_position);
		_trajectory_setpoint_sub.update(&_setpoint);
		_vehicle_control_mode_sub.update(&_control_mode);

		if (!_control_mode.flag_armed) {
			// Disarmed: filters at rest, manual gains, agent step due at the first armed step.
			quadgen_autopilot_init(&_cfg, &_state);
			_tuned_ready.store(false);
			publish_motors(nullptr, now);
			perf_end(_loop_perf);
			return;
		}

		quadgen_measurement_t meas{};
		quadgen_reference_t ref{};
		read_inputs(rates, meas, ref);

		// Tuned gains from the agent work item take effect from this controller step on.
		if (_tuned_ready.load()) {
			quadgen_autopilot_hold(&_state, _tuned_n, _tuned_k, _tuned_status);

			if (_tuned_status & QUADGEN_AUTOPILOT_ACTOR_FALLBACK) {
				_fallback_steps++;
			}

			_tuned_ready.store(false);
		}

		// Agent step due (the generated schedule): hand the observation to the agent work item.
		if (quadgen_autopilot_agent_due(&_state)) {
			if (!_obs_pending.load()) {
				quadgen_autopilot_observation(&_state, &meas, &ref, _obs);
				_obs_cfg = _cfg;
				_obs_pending.store(true);
				_agent.ScheduleNow();

			} else {
				_agent_overruns++;
			}
		}

		quadgen_output_t out;
		_status = quadgen_autopilot_control(&_cfg, &_state, &meas, &ref, &out);

		float u[QUADGEN_N_MOTORS];
		quadgen_autopilot_motor_commands(&out, u);
		publish_motors(u, now);
	}

	perf_end(_loop_perf);
}

void QuadgenRl::agent_step()
{
	if (!_obs_pending.load()) {
		return;
	}

	if (_tuned_ready.load()) {
		// The rate loop has not taken the previous result yet (it does at its next step).
		_agent.ScheduleDelayed(1_ms);
		return;
	}

	perf_begin(_agent_perf);
	_tuned_status = quadgen_autopilot_tune(&_obs_cfg, _obs, _tuned_n, _tuned_k);
	perf_end(_agent_perf);

	_tuned_ready.store(true);
	_obs_pending.store(false);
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
	PX4_INFO("running: controller at %.0f Hz (generated for %.0f Hz), actor %s, a = %.2f",
		 (double)(_dt_avg > 0.f ? 1.f / _dt_avg : 0.f), (double)QUADGEN_AUTOPILOT_RATE_HZ,
		 _cfg.actor_enabled ? "on" : "off", (double)_cfg.a);
	PX4_INFO("status 0x%04x: saturated %d, bad input %d, attitude limit %d, actor fallback %d",
		 (unsigned)_status, (_status & QUADGEN_AUTOPILOT_SATURATED) != 0, (_status & QUADGEN_AUTOPILOT_BAD_INPUT) != 0,
		 (_status & QUADGEN_AUTOPILOT_ATTITUDE_LIMIT) != 0, (_status & QUADGEN_AUTOPILOT_ACTOR_FALLBACK) != 0);
	PX4_INFO("tuned gains k_P1,att %.3f k_P1,psi %.3f k_P2,att %.3f k_P2,psi %.3f k_D,att %.4f",
		 (double)_state.k[0], (double)_state.k[1], (double)_state.k[2], (double)_state.k[3], (double)_state.k[4]);
	PX4_INFO("agent steps with fallback %u, skipped (actor busy) %u", (unsigned)_fallback_steps,
		 (unsigned)_agent_overruns);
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
The quadgen cascaded controller (position, attitude with feedback linearisation, Quad-X mixer) with
five inner-loop gains tuned online by a baked reinforcement-learning actor (generated C).

Replaces mc_pos_control, mc_att_control, mc_rate_control and control_allocator: it runs on every
vehicle_angular_velocity update, flies trajectory_setpoint (position, yaw) and publishes
actuator_motors. The actor runs every QUADGEN_STEPS_PER_AGENT controller steps in a second work item.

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
