/*
 * quadgen_modes: the flight-mode logic of the quadgen_rl module without PX4 (no uORB, no PX4
 * headers; C99, float), so that it is tested on the host (tests/test_px4_modes.py) and the module's
 * glue only moves topics in and out:
 *
 *  - the reference of a step (PX4 semantics): in a mode quadgen flies (position control enabled)
 *    with a fresh trajectory_setpoint, the setpoint; a NaN yaw holds the heading of the moment it
 *    became NaN, turned by the yawspeed setpoint; otherwise (a mode quadgen does not fly, or no fresh
 *    setpoint) the hold point latched when that began: position, and velocity 0 where the position
 *    is unknown;
 *  - mc_pos_control's take-off state machine (takeoff_status: disarmed, spool-up for
 *    COM_SPOOLUP_TIME, ready, the climb ramp over MPC_TKO_RAMP_T, flight; back to ready when landed);
 *  - mc_pos_control's Offboard take-off rule (an upward position, velocity or acceleration setpoint
 *    less than 1 s old); other modes: the flight task's want_takeoff.
 */
#ifndef QUADGEN_MODES_H
#define QUADGEN_MODES_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Take-off states, numbered as PX4's takeoff_status.takeoff_state. */
#define QG_TAKEOFF_DISARMED 1
#define QG_TAKEOFF_SPOOLUP 2
#define QG_TAKEOFF_READY 3
#define QG_TAKEOFF_RAMPUP 4
#define QG_TAKEOFF_FLIGHT 5

/* Events of a step (bits), for the glue's messages and resets. */
#define QG_MODES_UNFLOWN_MODE 1u      /* the navigation state changed to one quadgen does not fly, armed */
#define QG_MODES_SETPOINT_TIMEOUT 2u  /* a flown mode without a fresh setpoint: holding (once per hold) */
#define QG_MODES_RAMP_START 4u        /* the climb begins: the glue puts the filters at rest */

/* trajectory_setpoint (NED; NaN: not set). */
typedef struct {
    float position[3];
    float velocity[3];
    float acceleration[3];
    float yaw;
    float yawspeed;
    uint64_t timestamp_us;
} qg_setpoint_t;

/* What PX4 says this step. */
typedef struct {
    int32_t flown_mode;        /* vehicle_control_mode.flag_multicopter_position_control_enabled */
    int32_t offboard;          /* vehicle_control_mode.flag_control_offboard_enabled */
    int32_t armed;             /* vehicle_control_mode.flag_armed */
    int32_t nav_state;         /* vehicle_status.nav_state */
    int32_t setpoint_fresh;    /* a trajectory_setpoint within QG_SP_TIMEOUT */
    int32_t task_want_takeoff; /* vehicle_constraints.want_takeoff */
    int32_t landed;            /* vehicle_land_detected.landed */
    uint64_t now_us;
    float dt;                  /* s since the last step */
    float spoolup_s;           /* COM_SPOOLUP_TIME */
    float ramp_s;              /* MPC_TKO_RAMP_T */
} qg_modes_input_t;

/* The reference of a step (NED; NaN: not controlled). */
typedef struct {
    float position[3];
    float velocity[3];
    float acceleration[3];
    float yaw;
} qg_modes_ref_t;

typedef struct {
    int32_t holding;
    float hold[4];             /* x, y, z, yaw of the hold point */
    int32_t yaw_hold_valid;
    float yaw_hold;
    int32_t last_nav_state;
    int32_t takeoff;           /* QG_TAKEOFF_* */
    uint64_t armed_since_us;
    float ramp_progress;       /* 0..1 over the climb ramp */
} qg_modes_state_t;

void qg_modes_init(qg_modes_state_t *s);

/* The reference of this step from the measured position (x, y, z NED) and heading (NaN: unknown). */
uint32_t qg_modes_reference(qg_modes_state_t *s, const qg_modes_input_t *in, const qg_setpoint_t *sp,
                            const float pos[3], float psi, qg_modes_ref_t *ref);

/* mc_pos_control's take-off wish: Offboard by the setpoint (z: the measured height, NED), else the task's. */
int32_t qg_modes_want_takeoff(const qg_modes_input_t *in, const qg_setpoint_t *sp, float z);

/* The take-off state after this step (QG_TAKEOFF_*); *events gets QG_MODES_RAMP_START at the climb. */
int32_t qg_modes_update_takeoff(qg_modes_state_t *s, const qg_modes_input_t *in, int32_t want, uint32_t *events);

/* An estimator reset moved the local frame: move the hold point and the held heading with it. */
void qg_modes_shift(qg_modes_state_t *s, float dx, float dy, float dz, float dyaw);

/* Disarmed: no hold, no held heading (the next arming starts afresh). */
void qg_modes_disarm(qg_modes_state_t *s);

float qg_modes_wrap_pi(float a);

#ifdef __cplusplus
}
#endif

#endif /* QUADGEN_MODES_H */
