/****************************************************************************
 *
 * quadgen_rl: the quadgen cascaded controller with online, actor-tuned gains, as a PX4 multicopter
 * position + attitude controller (PX4 v1.14).
 *
 * The control law, its limits, its input validity rule, the mixer and every fallback are generated C
 * (quadgen_autopilot.h).  This module is the PX4 side of it (px4_app/README.md, "What the module
 * does"):
 *
 * - Rate loop: a ScheduledWorkItem on the rate_ctrl queue, woken by vehicle_angular_velocity and
 *   decimated to the generated controller rate (QUADGEN_AUTOPILOT_RATE_HZ) whatever the gyro rate;
 *   it refuses to start when IMU_GYRO_RATEMAX is below that rate.
 * - References from trajectory_setpoint with PX4's semantics (position, velocity and acceleration
 *   feed-forward, NaN = not controlled, NaN yaw = hold yaw, yawspeed), in every mode with
 *   flag_multicopter_position_control_enabled (Position, Hold, Takeoff, Land, Mission, RTL, Offboard
 *   position/velocity/acceleration, Altitude).  Other modes (Manual/Stabilized, Acro, Offboard
 *   attitude or rates) hold the position and heading of the moment they were entered, and say so.
 * - Takeoff handling as mc_pos_control's (takeoff_status: spool-up for COM_SPOOLUP_TIME at ground
 *   idle, ready for takeoff, climb-rate ramp over MPC_TKO_RAMP_T, flight), idle on the ground
 *   after landing.
 * - Publishes what PX4 expects of a position/attitude controller: actuator_motors,
 *   vehicle_thrust_setpoint, vehicle_torque_setpoint, vehicle_attitude_setpoint,
 *   vehicle_local_position_setpoint, takeoff_status (land detector, hover-thrust estimator, logger).
 * - Stale inputs time out into a defined failsafe; estimator resets are absorbed; another publisher
 *   of the actuator topics stops the start (or is reported while running).
 * - Agent: a second ScheduledWorkItem (nav_and_controllers queue) runs the actor at the agent rate.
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
#include <uORB/topics/takeoff_status.h>
#include <uORB/topics/trajectory_setpoint.h>
#include <uORB/topics/vehicle_angular_velocity.h>
#include <uORB/topics/vehicle_attitude.h>
#include <uORB/topics/vehicle_attitude_setpoint.h>
#include <uORB/topics/vehicle_constraints.h>
#include <uORB/topics/vehicle_control_mode.h>
#include <uORB/topics/vehicle_land_detected.h>
#include <uORB/topics/vehicle_local_position.h>
#include <uORB/topics/vehicle_local_position_setpoint.h>
#include <uORB/topics/vehicle_rates_setpoint.h>
#include <uORB/topics/vehicle_status.h>
#include <uORB/topics/vehicle_thrust_setpoint.h>
#include <uORB/topics/vehicle_torque_setpoint.h>

#include "quadgen_autopilot.h"
#include "quadgen_modes.h"
#include "quadgen_px4_params.h"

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

	/** Parameters, configuration check, gyro-rate check, callback registration; false: refuse to start. */
	bool init();

	/** The agent work item's job: tune on the pending observation, post the result. */
	void agent_step();

	/** `quadgen_rl bench`: time the generated actor and controller step on this CPU. */
	static int bench(int iterations);

	/** Takeoff states, as takeoff_status (mc_pos_control's TakeoffHandling). */
	enum class Takeoff : uint8_t {
		disarmed = takeoff_status_s::TAKEOFF_STATE_DISARMED,
		spoolup = takeoff_status_s::TAKEOFF_STATE_SPOOLUP,
		ready_for_takeoff = takeoff_status_s::TAKEOFF_STATE_READY_FOR_TAKEOFF,
		rampup = takeoff_status_s::TAKEOFF_STATE_RAMPUP,
		flight = takeoff_status_s::TAKEOFF_STATE_FLIGHT,
	};

private:
	void Run() override;

	/** Every parameter of the generated table into its field: of cfg, or of the module's own (_own). */
	void read_quadgen_params(quadgen_autopilot_config_t &cfg);

	/** Read quadgen's and PX4's limit parameters into cfg; returns quadgen_autopilot_config_check(cfg). */
	uint32_t build_config(quadgen_autopilot_config_t &cfg);

	void parameters_updated();

	/** Freshness of attitude, position and setpoint; estimator resets applied to held setpoints. */
	void update_inputs(hrt_abstime now);

	/** Measurement in the generated layout (NED, FRD, ZYX Euler); invalid or stale estimates NaN. */
	void measurement(const vehicle_angular_velocity_s &rates, quadgen_measurement_t &meas) const;

	/** The reference of this step (trajectory_setpoint or the latched hold), PX4 semantics. */
	void reference(const quadgen_measurement_t &meas, float dt, quadgen_reference_t &ref);

	/** What PX4 says this step, for quadgen_modes (at ``now``, ``dt`` since the last step). */
	qg_modes_input_t modes_input(hrt_abstime now, float dt) const;

	/** trajectory_setpoint for quadgen_modes. */
	qg_setpoint_t modes_setpoint() const;

	Takeoff takeoff_state() const { return static_cast<Takeoff>(_modes.takeoff); }

	/** mc_pos_control's takeoff state machine; returns the state after this step. */
	Takeoff update_takeoff(bool armed, bool want_takeoff, hrt_abstime now, float dt);

	bool want_takeoff(const quadgen_measurement_t &meas, hrt_abstime now) const;

	/** Motors and the setpoint topics for one step (out == nullptr: idle on the ground). */
	void publish(const quadgen_output_t *out, const quadgen_reference_t &ref, hrt_abstime timestamp_sample);

	void publish_motors_stopped(hrt_abstime timestamp_sample);

	void publish_takeoff_status();

	/** Foreign publishers of the actuator topics (another controller or control_allocator running). */
	bool foreign_publisher(hrt_abstime since);

	QuadgenRlAgent _agent{*this};

	quadgen_autopilot_config_t _cfg{};	///< vehicle constants (generated) + parameters
	quadgen_px4_module_params_t _own{};	///< the module's own parameters (generated table)
	quadgen_autopilot_state_t _state{};	///< everything the generated autopilot remembers

	// Single-producer single-consumer hand-off with the agent work item.  The rate loop writes
	// _obs/_obs_cfg/_obs_epoch only while _obs_pending is false; the agent writes _tuned_* only while
	// _tuned_ready is false.  Each flag is set by the writer after the data and cleared by the reader.
	// A result whose epoch is not the current one (a disarm in between) is dropped.
	float _obs[QUADGEN_AUTOPILOT_N_OBS] {};
	quadgen_autopilot_config_t _obs_cfg{};
	uint32_t _obs_epoch{0};
	px4::atomic<bool> _obs_pending{false};
	float _tuned_n[QUADGEN_AUTOPILOT_N_ACTIONS] {};
	float _tuned_k[QUADGEN_N_TUNED_GAINS] {};
	uint32_t _tuned_status{0};
	uint32_t _tuned_epoch{0};
	px4::atomic<bool> _tuned_ready{false};
	uint32_t _epoch{1};			///< incremented on every disarm
	px4::atomic<bool> _exiting{false};
	px4::atomic<bool> _agent_busy{false};

	uORB::SubscriptionCallbackWorkItem _vehicle_angular_velocity_sub{this, ORB_ID(vehicle_angular_velocity)};
	uORB::Subscription _vehicle_attitude_sub{ORB_ID(vehicle_attitude)};
	uORB::Subscription _vehicle_local_position_sub{ORB_ID(vehicle_local_position)};
	uORB::Subscription _trajectory_setpoint_sub{ORB_ID(trajectory_setpoint)};
	uORB::Subscription _vehicle_control_mode_sub{ORB_ID(vehicle_control_mode)};
	uORB::Subscription _vehicle_status_sub{ORB_ID(vehicle_status)};
	uORB::Subscription _vehicle_land_detected_sub{ORB_ID(vehicle_land_detected)};
	uORB::Subscription _vehicle_constraints_sub{ORB_ID(vehicle_constraints)};
	uORB::SubscriptionInterval _parameter_update_sub{ORB_ID(parameter_update), 1_s};

	// Topics another controller would publish (checked at start-up and while running).
	uORB::Subscription _actuator_motors_sub{ORB_ID(actuator_motors)};
	uORB::Subscription _vehicle_torque_setpoint_sub{ORB_ID(vehicle_torque_setpoint)};
	uORB::Subscription _vehicle_rates_setpoint_sub{ORB_ID(vehicle_rates_setpoint)};

	uORB::Publication<actuator_motors_s> _actuator_motors_pub{ORB_ID(actuator_motors)};
	uORB::Publication<vehicle_thrust_setpoint_s> _vehicle_thrust_setpoint_pub{ORB_ID(vehicle_thrust_setpoint)};
	uORB::Publication<vehicle_torque_setpoint_s> _vehicle_torque_setpoint_pub{ORB_ID(vehicle_torque_setpoint)};
	uORB::Publication<vehicle_attitude_setpoint_s> _vehicle_attitude_setpoint_pub{ORB_ID(vehicle_attitude_setpoint)};
	uORB::Publication<vehicle_local_position_setpoint_s> _local_pos_sp_pub{ORB_ID(vehicle_local_position_setpoint)};
	uORB::PublicationData<takeoff_status_s> _takeoff_status_pub{ORB_ID(takeoff_status)};

	vehicle_attitude_s _attitude{};
	vehicle_local_position_s _local_position{};
	trajectory_setpoint_s _setpoint{};
	vehicle_control_mode_s _control_mode{};
	vehicle_status_s _vehicle_status{};
	vehicle_land_detected_s _land_detected{};
	vehicle_constraints_s _constraints{};

	// Freshness (rate-loop time) and estimator reset counters.
	bool _attitude_fresh{false};
	bool _position_fresh{false};
	bool _setpoint_fresh{false};
	uint8_t _xy_reset_counter{0};
	uint8_t _z_reset_counter{0};
	uint8_t _vxy_reset_counter{0};
	uint8_t _heading_reset_counter{0};
	uint8_t _quat_reset_counter{0};
	bool _reset_counters_known{false};
	bool _quat_counter_known{false};
	bool _reset_pending{false};		///< a position/velocity reset to absorb at this step
	uint32_t _resets_absorbed{0};

	// The flight-mode logic (quadgen_modes.c, no uORB): the hold point (modes not flown, setpoint
	// timeout), the held yaw of a NaN yaw setpoint, and the take-off state machine.
	qg_modes_state_t _modes{};
	uint32_t _setpoint_timeouts{0};

	// Rate loop timing: steps run at the generated rate, decimated from the gyro.
	hrt_abstime _started{0};
	hrt_abstime _next_step{0};
	hrt_abstime _last_step{0};
	hrt_abstime _rate_window_start{0};
	uint32_t _rate_window_steps{0};
	float _rate_hz{0.f};
	bool _rate_warned{false};
	bool _operational{false};		///< false during the start-up check of other publishers

	hrt_abstime _last_motor_publish{0};
	uint32_t _foreign_motor_messages{0};

	uint32_t _status{0};		///< status word of the last step (QUADGEN_AUTOPILOT_* bits)
	uint32_t _fallback_steps{0};	///< agent steps that fell back to the manual gains
	uint32_t _agent_overruns{0};	///< agent steps skipped because the actor was still busy
	uint32_t _stale_results{0};	///< agent results dropped because a disarm came in between
	uint32_t _config_rejected{0};	///< parameter updates refused by the configuration check

	orb_advert_t _mavlink_log_pub{nullptr};

	perf_counter_t _loop_perf{perf_alloc(PC_ELAPSED, MODULE_NAME": cycle")};
	perf_counter_t _loop_interval_perf{perf_alloc(PC_INTERVAL, MODULE_NAME": interval")};
	perf_counter_t _agent_perf{perf_alloc(PC_ELAPSED, MODULE_NAME": actor")};

	// PX4's own parameters the module reads (quadgen's own are the generated table's, quadgen_px4_params.h).
	DEFINE_PARAMETERS(
		(ParamFloat<px4::params::MPC_XY_VEL_MAX>) _param_mpc_xy_vel_max,
		(ParamFloat<px4::params::MPC_Z_VEL_MAX_UP>) _param_mpc_z_vel_max_up,
		(ParamFloat<px4::params::MPC_Z_VEL_MAX_DN>) _param_mpc_z_vel_max_dn,
		(ParamFloat<px4::params::MPC_TILTMAX_AIR>) _param_mpc_tiltmax_air,
		(ParamFloat<px4::params::MPC_TILTMAX_LND>) _param_mpc_tiltmax_lnd,
		(ParamFloat<px4::params::MPC_TKO_RAMP_T>) _param_mpc_tko_ramp_t,
		(ParamFloat<px4::params::COM_SPOOLUP_TIME>) _param_com_spoolup_time
	)
};
