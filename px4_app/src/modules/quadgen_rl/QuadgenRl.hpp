/****************************************************************************
 *
 * quadgen_rl: the quadgen cascaded controller with online, actor-tuned gains, as a PX4 module.
 *
 * Thin uORB glue around generated C (quadgen_autopilot.h: controller step, baked actor, gain law).
 * Every control decision, every limit and every fallback lives in the generated code; this file
 * only moves data between uORB and the generated structs.
 *
 * - Rate loop: a ScheduledWorkItem on px4::wq_configurations::rate_ctrl, run on every
 *   vehicle_angular_velocity update (400 Hz, IMU_GYRO_RATEMAX).  Reads vehicle_attitude,
 *   vehicle_local_position and trajectory_setpoint, runs quadgen_autopilot_control() and writes
 *   actuator_motors through the generated mixer (normalised thrusts, Quad-X order).
 * - Agent: a second ScheduledWorkItem (nav_and_controllers queue), triggered by the rate loop every
 *   QUADGEN_STEPS_PER_AGENT steps (20 Hz): runs quadgen_autopilot_tune() (the actor: about 36,000
 *   instructions on the Cortex-M4F) on the observation the rate loop took, and hands the tuned gains
 *   back.
 *
 ****************************************************************************/

#pragma once

#include <drivers/drv_hrt.h>
#include <lib/matrix/matrix/math.hpp>
#include <lib/perf/perf_counter.h>
#include <px4_platform_common/atomic.h>
#include <px4_platform_common/defines.h>
#include <px4_platform_common/module.h>
#include <px4_platform_common/module_params.h>
#include <px4_platform_common/px4_work_queue/ScheduledWorkItem.hpp>
#include <uORB/Publication.hpp>
#include <uORB/Subscription.hpp>
#include <uORB/SubscriptionCallback.hpp>
#include <uORB/topics/actuator_motors.h>
#include <uORB/topics/parameter_update.h>
#include <uORB/topics/trajectory_setpoint.h>
#include <uORB/topics/vehicle_angular_velocity.h>
#include <uORB/topics/vehicle_attitude.h>
#include <uORB/topics/vehicle_control_mode.h>
#include <uORB/topics/vehicle_local_position.h>

#include "quadgen_autopilot.h"

using namespace time_literals;

class QuadgenRl;

/** The actor at the agent rate, in its own work item so the rate loop never waits for it. */
class QuadgenRlAgent : public px4::ScheduledWorkItem
{
public:
	explicit QuadgenRlAgent(QuadgenRl &owner);
	~QuadgenRlAgent() override = default;

private:
	void Run() override;

	QuadgenRl &_owner;
};

class QuadgenRl : public ModuleBase<QuadgenRl>, public ModuleParams, public px4::ScheduledWorkItem
{
public:
	QuadgenRl();
	~QuadgenRl() override;

	/** @see ModuleBase */
	static int task_spawn(int argc, char *argv[]);

	/** @see ModuleBase */
	static int custom_command(int argc, char *argv[]);

	/** @see ModuleBase */
	static int print_usage(const char *reason = nullptr);

	/** @see ModuleBase::print_status() */
	int print_status() override;

	bool init();

	/** The agent work item's job: tune on the pending observation, post the result. */
	void agent_step();

	/** `quadgen_rl bench`: time the generated actor and controller step on this CPU. */
	static int bench(int iterations);

private:
	void Run() override;

	void parameters_updated();

	/** Measurement and reference in the generated layouts (NED, FRD, ZYX Euler). */
	void read_inputs(const vehicle_angular_velocity_s &rates, quadgen_measurement_t &meas,
			 quadgen_reference_t &ref);

	void publish_motors(const float u[QUADGEN_N_MOTORS], hrt_abstime timestamp_sample);

	QuadgenRlAgent _agent{*this};

	quadgen_autopilot_config_t _cfg{};	///< vehicle constants (generated) + parameters
	quadgen_autopilot_state_t _state{};	///< everything the generated autopilot remembers

	// Single-producer single-consumer hand-off with the agent work item.  The rate loop writes
	// _obs/_obs_cfg only while _obs_pending is false; the agent writes _tuned only while
	// _tuned_ready is false.  Each flag is set by the writer after the data and cleared by the reader.
	float _obs[QUADGEN_AUTOPILOT_N_OBS] {};
	quadgen_autopilot_config_t _obs_cfg{};
	px4::atomic<bool> _obs_pending{false};
	float _tuned_n[QUADGEN_AUTOPILOT_N_ACTIONS] {};
	float _tuned_k[QUADGEN_N_TUNED_GAINS] {};
	uint32_t _tuned_status{0};
	px4::atomic<bool> _tuned_ready{false};

	uORB::SubscriptionCallbackWorkItem _vehicle_angular_velocity_sub{this, ORB_ID(vehicle_angular_velocity)};
	uORB::Subscription _vehicle_attitude_sub{ORB_ID(vehicle_attitude)};
	uORB::Subscription _vehicle_local_position_sub{ORB_ID(vehicle_local_position)};
	uORB::Subscription _trajectory_setpoint_sub{ORB_ID(trajectory_setpoint)};
	uORB::Subscription _vehicle_control_mode_sub{ORB_ID(vehicle_control_mode)};
	uORB::SubscriptionInterval _parameter_update_sub{ORB_ID(parameter_update), 1_s};

	uORB::Publication<actuator_motors_s> _actuator_motors_pub{ORB_ID(actuator_motors)};

	vehicle_attitude_s _attitude{};
	vehicle_local_position_s _local_position{};
	trajectory_setpoint_s _setpoint{};
	vehicle_control_mode_s _control_mode{};

	hrt_abstime _last_run{0};
	float _dt_avg{0.f};
	uint32_t _status{0};		///< status word of the last step (QUADGEN_AUTOPILOT_* bits)
	uint32_t _fallback_steps{0};	///< agent steps that fell back to the manual gains
	uint32_t _agent_overruns{0};	///< agent steps skipped because the actor was still busy

	perf_counter_t _loop_perf{perf_alloc(PC_ELAPSED, MODULE_NAME": cycle")};
	perf_counter_t _loop_interval_perf{perf_alloc(PC_INTERVAL, MODULE_NAME": interval")};
	perf_counter_t _agent_perf{perf_alloc(PC_ELAPSED, MODULE_NAME": actor")};

	DEFINE_PARAMETERS(
		(ParamFloat<px4::params::QG_KP1_Z>) _param_qg_kp1_z,
		(ParamFloat<px4::params::QG_KP2_Z>) _param_qg_kp2_z,
		(ParamFloat<px4::params::QG_KP1_XY>) _param_qg_kp1_xy,
		(ParamFloat<px4::params::QG_KP2_XY>) _param_qg_kp2_xy,
		(ParamFloat<px4::params::QG_KD_XY>) _param_qg_kd_xy,
		(ParamFloat<px4::params::QG_KP1_ATT>) _param_qg_kp1_att,
		(ParamFloat<px4::params::QG_KP1_PSI>) _param_qg_kp1_psi,
		(ParamFloat<px4::params::QG_KP2_ATT>) _param_qg_kp2_att,
		(ParamFloat<px4::params::QG_KP2_PSI>) _param_qg_kp2_psi,
		(ParamFloat<px4::params::QG_KD_ATT>) _param_qg_kd_att,
		(ParamFloat<px4::params::QG_GAIN_A>) _param_qg_gain_a,
		(ParamBool<px4::params::QG_ACTOR_EN>) _param_qg_actor_en
	)
};
