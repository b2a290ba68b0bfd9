/* quadgen_modes: see quadgen_modes.h. */
#include "quadgen_modes.h"

#include <math.h>

#define QG_PI 3.14159265358979323846f
#define QG_OFFBOARD_TAKEOFF_AGE_US 1000000u

float qg_modes_wrap_pi(float a)
{
    if (!isfinite(a)) {
        return a;
    }
    /* [-pi, pi), as PX4's matrix::wrap_pi */
    a = fmodf(a + QG_PI, 2.0f * QG_PI);
    if (a < 0.0f) {
        a += 2.0f * QG_PI;
    }
    return a - QG_PI;
}

void qg_modes_init(qg_modes_state_t *s)
{
    s->holding = 0;
    for (int i = 0; i < 4; i++) {
        s->hold[i] = NAN;
    }
    s->yaw_hold_valid = 0;
    s->yaw_hold = 0.0f;
    s->last_nav_state = -1;
    s->takeoff = QG_TAKEOFF_DISARMED;
    s->armed_since_us = 0u;
    s->ramp_progress = 0.0f;
}

void qg_modes_disarm(qg_modes_state_t *s)
{
    s->holding = 0;
    s->yaw_hold_valid = 0;
}

static void latch_hold(qg_modes_state_t *s, const float pos[3], float psi)
{
    s->hold[0] = pos[0];
    s->hold[1] = pos[1];
    s->hold[2] = pos[2];
    s->hold[3] = isfinite(psi) ? psi : NAN;
    s->holding = 1;
}

uint32_t qg_modes_reference(qg_modes_state_t *s, const qg_modes_input_t *in, const qg_setpoint_t *sp,
                            const float pos[3], float psi, qg_modes_ref_t *ref)
{
    uint32_t events = 0u;

    if (in->nav_state != s->last_nav_state) {
        s->last_nav_state = in->nav_state;
        if (!in->flown_mode && in->armed) {
            events |= QG_MODES_UNFLOWN_MODE;
        }
        s->holding = 0;
    }

    if (in->flown_mode && in->setpoint_fresh) {
        s->holding = 0;
        for (int i = 0; i < 3; i++) {
            ref->position[i] = sp->position[i];
            ref->velocity[i] = sp->velocity[i];
            ref->acceleration[i] = sp->acceleration[i];
        }
        if (isfinite(sp->yaw)) {
            ref->yaw = sp->yaw;
            s->yaw_hold_valid = 0;
        } else {
            /* NaN yaw: hold the heading of the moment it became NaN, turned by the yawspeed setpoint. */
            if (!s->yaw_hold_valid && isfinite(psi)) {
                s->yaw_hold = psi;
                s->yaw_hold_valid = 1;
            }
            if (s->yaw_hold_valid && isfinite(sp->yawspeed)) {
                s->yaw_hold = qg_modes_wrap_pi(s->yaw_hold + sp->yawspeed * in->dt);
            }
            ref->yaw = s->yaw_hold_valid ? s->yaw_hold : NAN;
        }
        return events;
    }

    /* A mode quadgen does not fly, or no fresh setpoint: hold the point where this began. */
    if (!s->holding) {
        latch_hold(s, pos, psi);
        if (in->flown_mode && in->armed) {
            events |= QG_MODES_SETPOINT_TIMEOUT;
        }
    }
    for (int i = 0; i < 3; i++) {
        ref->position[i] = s->hold[i];
        /* Hold = velocity zero where the position is unknown too. */
        ref->velocity[i] = isfinite(s->hold[i]) ? NAN : 0.0f;
        ref->acceleration[i] = NAN;
    }
    ref->yaw = s->hold[3];
    return events;
}

int32_t qg_modes_want_takeoff(const qg_modes_input_t *in, const qg_setpoint_t *sp, float z)
{
    if (!in->flown_mode || !in->setpoint_fresh) {
        return 0;
    }
    if (in->offboard) {
        /* mc_pos_control's rule for Offboard: an upward setpoint of position, velocity or acceleration. */
        const int recent = in->now_us < sp->timestamp_us + QG_OFFBOARD_TAKEOFF_AGE_US;
        return recent && ((isfinite(sp->position[2]) && isfinite(z) && sp->position[2] < z)
                          || (isfinite(sp->velocity[2]) && sp->velocity[2] < 0.0f)
                          || (isfinite(sp->acceleration[2]) && sp->acceleration[2] < 0.0f));
    }
    return in->task_want_takeoff != 0;
}

int32_t qg_modes_update_takeoff(qg_modes_state_t *s, const qg_modes_input_t *in, int32_t want, uint32_t *events)
{
    if (!in->armed) {
        s->takeoff = QG_TAKEOFF_DISARMED;
        return s->takeoff;
    }
    if (s->takeoff == QG_TAKEOFF_DISARMED) {
        s->armed_since_us = in->now_us;
        s->takeoff = QG_TAKEOFF_SPOOLUP;
    }
    if (s->takeoff == QG_TAKEOFF_SPOOLUP) {
        const float spool = in->spoolup_s > 0.0f ? in->spoolup_s : 0.0f;
        if (in->now_us < s->armed_since_us + (uint64_t)(spool * 1e6f)) {
            return s->takeoff;
        }
        s->takeoff = QG_TAKEOFF_READY;
    }
    if (s->takeoff == QG_TAKEOFF_READY) {
        if (!want) {
            return s->takeoff;
        }
        s->takeoff = QG_TAKEOFF_RAMPUP;
        s->ramp_progress = 0.0f;
        *events |= QG_MODES_RAMP_START;
    }
    if (s->takeoff == QG_TAKEOFF_RAMPUP) {
        const float r = in->ramp_s;
        s->ramp_progress = (r > in->dt) ? fminf(s->ramp_progress + in->dt / r, 1.0f) : 1.0f;
        if (s->ramp_progress < 1.0f) {
            return s->takeoff;
        }
        s->takeoff = QG_TAKEOFF_FLIGHT;
    }
    if (s->takeoff == QG_TAKEOFF_FLIGHT && in->landed) {
        s->takeoff = QG_TAKEOFF_READY;
    }
    return s->takeoff;
}

void qg_modes_shift(qg_modes_state_t *s, float dx, float dy, float dz, float dyaw)
{
    s->hold[0] += dx;
    s->hold[1] += dy;
    s->hold[2] += dz;
    s->hold[3] = qg_modes_wrap_pi(s->hold[3] + dyaw);
    s->yaw_hold = qg_modes_wrap_pi(s->yaw_hold + dyaw);
}
