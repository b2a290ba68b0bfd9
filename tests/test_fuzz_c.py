"""Fuzzing the flight C (controller + actor + autopilot) on the host under AddressSanitizer and
UndefinedBehaviorSanitizer.

A C driver (below) pushes 10^6 random and adversarial inputs through `quadgen_autopilot_step`, and the
same inputs through the bare `quadgen_controller_step`: random finite values, huge and denormal values,
NaN (quiet and signalling, random payloads) and Inf patterns, raw random bit patterns, theta = +-pi/2
(and its float neighbours), |phi| > 90 deg, references with an axis (or all of them) left without a
position, velocity or acceleration, corrupted controller and autopilot state (filters, held gains, held
e_eta, phase), corrupted parameter components and manual gains, invalid gain-law range a, the actor
switched on and off.  The actor weights are the fixed-seed random actor.  After every call the driver
asserts in C, with the rules written here from the Python sources (quadgen/model/envelope.py,
quadgen/model/params.py's validity, quadgen/model/plausibility.py's gain box), independent of the code
under test: finite motor thrusts in [0, Tmax], PWM in [1000, 2000], normalised commands in [0, 1]; the
bad-input flag exactly when an input was not valid (a measurement or filter state not finite or beyond
its bound, a reference finite-or-infinite beyond its bound, an axis with no reference at all; a NaN
reference element alone means "not controlled" and is not flagged); the configuration check's bits
naming exactly the unusable parts (parameters, gains, gain box, a) and the configuration-fallback flag
with them; held tuned gains outside k0 (1 +- a) replaced by the manual gains with the gain-law
fallback, and no actor bit changing otherwise between agent steps; the attitude-limit flag whenever
theta is near +-pi/2 or the vehicle is tilted beyond the envelope; after an agent step, either a finite
action in [-1, 1] with finite tuned gains, or the fallback (n = 0, manual gains) with its flag, and the
fallback whenever the actor's input was not finite; in the bare step, the bad-input, params-invalid and
gains-invalid flags exactly when those inputs were replaced.  Any finding (or a sanitizer report)
exits nonzero.

Before the random cases the driver flies the plausibility cases with asserted outputs: a 1e3 rad/s gyro
sample and 1e20 rad/s on all rates (flagged; exactly the output of the same step with those rates 0),
x = 1e29 m (flagged; the x position term dropped: the output of x unknown), an all-NaN reference
(flagged), NaN, negative and subnormal manual gains, gains outside the box, Tmax = 0 and NaN
(configuration fallback: exactly the output of the compiled-in defaults, the check's bit naming the
part; the bare step flags the same parameters and gains itself and never gives NaN PWM).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from quadgen.deploy import actor_export as ax
from quadgen.deploy import autopilot_export as apx
from quadgen.model import envelope, layout
from quadgen.model.params import DEPLOYED, load_controller, load_params
from quadgen.model.plausibility import INPUT_BOUNDS

N_CASES = 1_000_000
#: -fno-var-tracking keeps -g (lines, types) but skips variable locations, which on the actor's
#: 18,821 weights and unrolled layers costs 20 s of compile time.
SANITIZE = ("-fsanitize=address,undefined,float-cast-overflow", "-fno-sanitize-recover=all", "-g",
            "-fno-var-tracking", "-O1", "-fno-omit-frame-pointer")

DRIVER_TEMPLATE = r"""
/* quadgen fuzz driver (tests/test_fuzz_c.py): adversarial inputs through quadgen_autopilot_step. */
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "quadgen_autopilot.h"

typedef struct {
    uint64_t s;
} qg_rng;

static uint64_t qg_next(qg_rng *r)
{
    uint64_t z = (r->s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

static float qg_uniform(qg_rng *r, float lo, float hi)
{
    return lo + (hi - lo) * (float)(qg_next(r) >> 40) * (1.0f / 16777216.0f);
}

static float qg_bits(uint32_t b)
{
    float f;
    memcpy(&f, &b, sizeof f);
    return f;
}

/* One adversarial value: every class of float that can reach a flight controller. */
static float qg_adversarial(qg_rng *r)
{
    const uint32_t k = (uint32_t)(qg_next(r) % 16u);
    const uint32_t sign = (qg_next(r) & 1u) ? 0x80000000u : 0u;
    const uint32_t payload = (uint32_t)qg_next(r) & 0x003FFFFFu;
    switch (k) {
    case 0: return qg_uniform(r, -10.0f, 10.0f);
    case 1: return qg_uniform(r, -1.0e4f, 1.0e4f);
    case 2: return (sign ? -1.0f : 1.0f) * powf(10.0f, qg_uniform(r, 3.0f, 38.5f)); /* huge, maybe inf */
    case 3: return qg_bits(sign | ((uint32_t)qg_next(r) & 0x007FFFFFu));                  /* denormal */
    case 4: return qg_bits(sign | 0x7FC00000u | payload);                                  /* quiet NaN */
    case 5: return qg_bits(sign | 0x7F800000u | (payload | 1u));                           /* signalling NaN */
    case 6: return qg_bits(sign | 0x7F800000u);                                            /* +-Inf */
    case 7: return qg_bits(sign);                                                          /* +-0 */
    case 8: return qg_bits(sign | 0x7F7FFFFFu);                                            /* +-FLT_MAX */
    case 9: return qg_bits(sign | 0x00800000u);                                            /* +-FLT_MIN */
    case 10: return qg_bits((uint32_t)qg_next(r));                                         /* any pattern */
    case 11: return (sign ? -1.0f : 1.0f) * 1.57079637f;                                   /* +-pi/2 */
    case 12: return nextafterf((sign ? -1.0f : 1.0f) * 1.57079637f, 0.0f);
    case 13: return qg_uniform(r, -3.14159274f, 3.14159274f);
    case 14: return (sign ? -1.0f : 1.0f) * qg_uniform(r, 1.5708f, 3.14159274f);          /* |angle| > 90 deg */
    default: return (sign ? -1.0f : 1.0f) * 1.0e30f;                                       /* the threshold */
    }
}

/* A flight-like value of the given spread, or (with probability 1/p) an adversarial one. */
static float qg_value(qg_rng *r, float spread, uint32_t p)
{
    if (qg_next(r) % p == 0u) {
        return qg_adversarial(r);
    }
    return qg_uniform(r, -spread, spread);
}

static int qg_fail(long i, const char *what, double value)
{
    fprintf(stderr, "fuzz finding at case %ld: %s (%.9g)\n", i, what, value);
    return 1;
}

#define QG_QUADRATIC_PWM @QUADRATIC_PWM@
#define QG_FIRST_INTEGRAL @FIRST_INTEGRAL@

/* The envelope of quadgen/model/envelope.py, written here by the test (independent of the code under test). */
static const float qg_state_bound[QUADGEN_N_STATE] = { @STATE_BOUND@ };
static const float qg_ref_bound[QUADGEN_N_REF] = { @REF_BOUND@ };
#define QG_CTRL_BOUND @CTRL_BOUND@

static int qg_bad_meas(float v, float bound)
{
    return !(fabsf(v) <= bound);
}

/* A NaN reference element is "not controlled"; a finite or infinite one beyond its bound is bad. */
static int qg_bad_ref(float v, float bound)
{
    return !isnan(v) && !(fabsf(v) <= bound);
}

/* A reference that leaves axis i (x, y, z) with no valid position, velocity or acceleration is bad. */
static int qg_ref_axis_empty(const float *rf, int i)
{
    return !(fabsf(rf[i]) <= qg_ref_bound[i]) && !(fabsf(rf[4 + i]) <= qg_ref_bound[4 + i])
           && !(fabsf(rf[7 + i]) <= qg_ref_bound[7 + i]);
}

static int qg_bad_reference(const quadgen_reference_t *ref)
{
    const float *rf = &ref->x_r;
    int j, bad = 0;
    for (j = 0; j < QUADGEN_N_REF; ++j) {
        bad |= qg_bad_ref(rf[j], qg_ref_bound[j]);
    }
    for (j = 0; j < 3; ++j) {
        bad |= qg_ref_axis_empty(rf, j);
    }
    return bad;
}

/* A usable constant: finite by the model's rule (below 1e30), positive and a normal float. */
static int qg_positive(float v)
{
    return v >= FLT_MIN && v < 1e30f;
}

/* The vehicle and controller constants (quadgen/model/params.py's rules, written here). */
static int qg_bad_params(const quadgen_params_t *p)
{
    const float *v = &p->m;
    int j, bad = 0;
    for (j = 0; j < QUADGEN_N_PARAMS; ++j) {
        if (j != QG_QUADRATIC_PWM) {
            bad |= !qg_positive(v[j]);
        }
    }
    return bad || !(p->tilt_max < 1.57079637f) || !(p->quadratic_pwm == 0.0f || p->quadratic_pwm == 1.0f)
           || !(4.0f * p->Tmax > p->m * p->g);
}

/* Gains that are not finite, positive, normal floats (integral gains: zero or that). */
static int qg_bad_gains(const quadgen_gains_t *g)
{
    const float *v = &g->kP1_z;
    int j, bad = 0;
    for (j = 0; j < QUADGEN_N_GAINS; ++j) {
        bad |= !(qg_positive(v[j]) || (j >= QG_FIRST_INTEGRAL && v[j] == 0.0f));
    }
    return bad;
}

/* The plausible box of the manual gains (quadgen/model/plausibility.py, written here by the test). */
static const float qg_gain_low[QUADGEN_N_GAINS] = { @GAIN_LOW@ };
static const float qg_gain_high[QUADGEN_N_GAINS] = { @GAIN_HIGH@ };

static int qg_gains_out_of_box(const quadgen_gains_t *g)
{
    const float *v = &g->kP1_z;
    int j, out = 0;
    for (j = 0; j < QUADGEN_N_GAINS; ++j) {
        out |= !(v[j] >= qg_gain_low[j] && v[j] <= qg_gain_high[j]);
    }
    return out;
}

/* Held tuned gains outside the agent's box k0 (1 +- a) of eq (22) (a outside [0, 1) counts as 0). */
static int qg_held_out_of_box(const float k[QUADGEN_N_TUNED_GAINS], const quadgen_gains_t *manual, float a)
{
    const float *v = &manual->kP1_z;
    static const int tuned[QUADGEN_N_TUNED_GAINS] = { @TUNED_INDEX@ };
    const float a_used = (a >= 0.0f && a < 1.0f) ? a : 0.0f;
    int j, out = 0;
    for (j = 0; j < QUADGEN_N_TUNED_GAINS; ++j) {
        out |= !(k[j] >= v[tuned[j]] * (1.0f - a_used) && k[j] <= v[tuned[j]] * (1.0f + a_used));
    }
    return out;
}

static int qg_same_output(const quadgen_output_t *a, const quadgen_output_t *b)
{
    return memcmp(a->T, b->T, sizeof a->T) == 0 && memcmp(a->pwm, b->pwm, sizeof a->pwm) == 0;
}

static int qg_motors_ok(const quadgen_output_t *o, float tmax)
{
    int j;
    for (j = 0; j < QUADGEN_N_MOTORS; ++j) {
        if (!(isfinite(o->T[j]) && o->T[j] >= 0.0f && o->T[j] <= tmax)) {
            return 0;
        }
    }
    return 1;
}

/* One controller step from rest (filters zero, manual gains, actor off) at a hover-like input. */
static uint32_t qg_case(const quadgen_autopilot_config_t *cfg, const quadgen_measurement_t *meas,
                        const quadgen_reference_t *ref, quadgen_output_t *out)
{
    quadgen_autopilot_state_t s;
    quadgen_autopilot_init(cfg, &s);
    s.phase = 1u; /* no agent step: the controller alone */
    return quadgen_autopilot_step(cfg, &s, meas, ref, out);
}

/* The plausibility cases of the envelope and the configuration check, with asserted outputs. */
static int qg_plausibility_cases(void)
{
    quadgen_autopilot_config_t cfg, bad;
    quadgen_measurement_t hover, m;
    quadgen_reference_t ref;
    quadgen_output_t o, expect;
    uint32_t st;
    float *g;
    int j;

    quadgen_autopilot_config_default(&cfg);
    cfg.actor_enabled = 0u;
    memset(&hover, 0, sizeof hover);
    memset(&ref, 0, sizeof ref);
    hover.z = -2.0f;
    hover.p = 0.3f;
    hover.q = -0.2f;
    hover.r = 0.1f;
    ref.z_r = -2.0f;

    /* A 1e3 rad/s gyro glitch on p: flagged, and flown as p = 0 (the replacement), not banged. */
    m = hover;
    m.p = 1.0e3f;
    st = qg_case(&cfg, &m, &ref, &o);
    m.p = 0.0f;
    qg_case(&cfg, &m, &ref, &expect);
    if (!(st & QUADGEN_AUTOPILOT_BAD_INPUT) || !qg_same_output(&o, &expect) || !qg_motors_ok(&o, cfg.params.Tmax)) {
        return qg_fail(-1, "1e3 rad/s gyro sample not replaced and flagged", (double)o.T[0]);
    }
    /* 1e20 rad/s on all three rates. */
    m = hover;
    m.p = 1.0e20f;
    m.q = -1.0e20f;
    m.r = 1.0e20f;
    st = qg_case(&cfg, &m, &ref, &o);
    m.p = m.q = m.r = 0.0f;
    qg_case(&cfg, &m, &ref, &expect);
    if (!(st & QUADGEN_AUTOPILOT_BAD_INPUT) || !qg_same_output(&o, &expect) || !qg_motors_ok(&o, cfg.params.Tmax)
        || o.T[0] < 0.5f * expect.T[0]) {
        return qg_fail(-2, "1e20 rad/s rates not replaced and flagged", (double)o.T[0]);
    }
    /* x = 1e29 m: flagged; the x position loop is dropped, as for an unknown x (NaN). */
    m = hover;
    m.x = 1.0e29f;
    st = qg_case(&cfg, &m, &ref, &o);
    m.x = NAN;
    qg_case(&cfg, &m, &ref, &expect);
    if (!(st & QUADGEN_AUTOPILOT_BAD_INPUT) || !qg_same_output(&o, &expect) || !qg_motors_ok(&o, cfg.params.Tmax)
        || fabsf(o.phi_r) > 1e-6f || fabsf(o.theta_r) > 1e-6f) {
        return qg_fail(-3, "x = 1e29 m not dropped and flagged", (double)o.theta_r);
    }
    /* An all-NaN reference leaves every axis with nothing to control: bad input (the motors stay sane). */
    {
        quadgen_reference_t none;
        float *rf = &none.x_r;
        for (j = 0; j < QUADGEN_N_REF; ++j) {
            rf[j] = NAN;
        }
        st = qg_case(&cfg, &hover, &none, &o);
        if (!(st & QUADGEN_AUTOPILOT_BAD_INPUT) || !qg_motors_ok(&o, cfg.params.Tmax)) {
            return qg_fail(-4, "all-NaN reference not flagged", (double)st);
        }
    }
    /* Unusable configurations: the compiled-in defaults fly, with the configuration-fallback bit and
     * the check's bit naming the part. */
    qg_case(&cfg, &hover, &ref, &expect);
    for (j = 0; j < 7; ++j) {
        static const uint32_t part[7] = {
            QUADGEN_CONFIG_GAINS_INVALID, QUADGEN_CONFIG_GAINS_INVALID, QUADGEN_CONFIG_PARAMS_INVALID,
            QUADGEN_CONFIG_PARAMS_INVALID, QUADGEN_CONFIG_GAINS_INVALID, QUADGEN_CONFIG_GAINS_OUT_OF_BOX,
            QUADGEN_CONFIG_GAINS_OUT_OF_BOX};
        bad = cfg;
        g = &bad.manual.kP1_z;
        if (j == 0) {
            g[7] = NAN;                 /* a NaN manual gain (kP2_att) */
        } else if (j == 1) {
            g[0] = -8.9f;               /* a negative manual gain (kP1_z) */
        } else if (j == 2) {
            bad.params.Tmax = 0.0f;     /* Tmax = 0 */
        } else if (j == 3) {
            bad.params.Tmax = NAN;      /* Tmax unknown */
        } else if (j == 4) {
            g[5] = 1.0e-40f;            /* a subnormal gain (kP1_att): flies as zero where the FPU flushes */
        } else if (j == 5) {
            g[7] = 1.0e3f;              /* kP2_att 87x the nominal controller's */
        } else {
            g[0] = 0.5f;                /* kP1_z 0.056x the nominal controller's */
        }
        if (quadgen_autopilot_config_check(&bad) != part[j]) {
            return qg_fail(-10 - j, "unusable configuration not named by the configuration check", (double)j);
        }
        st = qg_case(&bad, &hover, &ref, &o);
        if (!(st & QUADGEN_AUTOPILOT_CONFIG_FALLBACK) || !qg_same_output(&o, &expect) || !qg_motors_ok(&o, 8.43f)) {
            return qg_fail(-10 - j, "unusable configuration flown without the default fallback", (double)o.T[0]);
        }
        /* The bare controller step refuses the same configuration itself (the box is the autopilot's). */
        {
            quadgen_ctrl_state_t cs = QUADGEN_CTRL_STATE_INIT;
            quadgen_output_t ob;
            int k;
            const uint32_t want = (part[j] == QUADGEN_CONFIG_PARAMS_INVALID) ? QUADGEN_STATUS_PARAMS_INVALID
                                  : (part[j] == QUADGEN_CONFIG_GAINS_INVALID) ? QUADGEN_STATUS_GAINS_INVALID : 0u;
            quadgen_controller_step(&bad.params, &bad.manual, &hover, &ref, &cs, &ob);
            if ((ob.status & (QUADGEN_STATUS_PARAMS_INVALID | QUADGEN_STATUS_GAINS_INVALID)) != want
                || !qg_motors_ok(&ob, bad.params.Tmax > 0.0f ? bad.params.Tmax : 8.43f)) {
                return qg_fail(-20 - j, "bare controller step on an unusable configuration", (double)ob.pwm[0]);
            }
            for (k = 0; k < QUADGEN_N_MOTORS; ++k) {
                if (!(ob.pwm[k] >= 1000.0f && ob.pwm[k] <= 2000.0f)) {
                    return qg_fail(-20 - j, "bare controller step PWM not finite", (double)ob.pwm[k]);
                }
            }
        }
    }
    if (quadgen_autopilot_config_check(&cfg) != 0u) {
        return qg_fail(-30, "the default configuration fails its check", 0.0);
    }
    printf("plausibility: ok\n");
    return 0;
}


int main(int argc, char **argv)
{
    const long n = argc > 1 ? atol(argv[1]) : 1000000L;
    const long inject = argc > 2 ? atol(argv[2]) : -1L; /* self-test: corrupt one output */
    qg_rng r = {0x5EEDF00Dull};
    quadgen_autopilot_config_t cfg;
    quadgen_autopilot_state_t s;
    quadgen_measurement_t meas;
    quadgen_reference_t ref;
    quadgen_output_t out;
    float manual_k[QUADGEN_N_TUNED_GAINS];
    long i, agent_steps = 0, fallbacks = 0, bad_inputs = 0, attitude = 0, saturated = 0, actor_ok = 0;
    long params_bad_n = 0, gains_bad_n = 0, box_bad_n = 0, held_replaced = 0, bare_bad_gains = 0;
    int j;

    if (qg_plausibility_cases() != 0) {
        return 1;
    }
    quadgen_autopilot_config_default(&cfg);
    quadgen_autopilot_init(&cfg, &s);
    for (i = 0; i < n; ++i) {
        float *m = &meas.x;
        float *rf = &ref.x_r;
        float obs[QUADGEN_AUTOPILOT_N_OBS];
        float u[QUADGEN_N_MOTORS];
        const uint32_t mode = (uint32_t)(qg_next(&r) % 8u);
        const uint32_t p = (mode == 0u) ? 1000000u : (mode < 4u ? 12u : 3u); /* mode 0: clean flight */
        int bad_in = 0, agent_due, obs_bad = 0, config_bad, params_bad, gains_bad, box_bad, a_bad, held_bad;
        int bare_bad_in = 0;
        uint32_t status, want_bits, prev_actor;
        float ct, cp;
        quadgen_ctrl_state_t ctrl_before;
        quadgen_gains_t bare_gains;
        quadgen_output_t bare;

        /* Configuration: mostly the defaults; sometimes the actor off, an invalid a, odd manual gains. */
        if (qg_next(&r) % 64u == 0u) {
            quadgen_autopilot_config_default(&cfg);
            cfg.actor_enabled = (qg_next(&r) % 4u) != 0u ? 1u : 0u;
            if (qg_next(&r) % 4u == 0u) {
                cfg.a = qg_next(&r) % 2u ? qg_adversarial(&r) : qg_uniform(&r, -0.5f, 1.5f);
            }
            if (qg_next(&r) % 8u == 0u) {
                float *g = &cfg.manual.kP1_z;
                g[qg_next(&r) % QUADGEN_N_GAINS] = qg_adversarial(&r);
            }
            if (qg_next(&r) % 8u == 0u) {
                float *pv = &cfg.params.m;
                const uint32_t k = (uint32_t)(qg_next(&r) % QUADGEN_N_PARAMS);
                pv[k] = qg_next(&r) % 2u ? qg_adversarial(&r) : pv[k] * qg_uniform(&r, 0.0f, 2.0f);
            }
            quadgen_autopilot_init(&cfg, &s);
        }
        /* State: a real sequence of calls, sometimes corrupted, sometimes an agent step forced. */
        if (qg_next(&r) % 16u == 0u) {
            s.phase = (uint32_t)(qg_next(&r) % 3u == 0u ? qg_next(&r) : 0u);
        }
        if (qg_next(&r) % 32u == 0u) {
            float *c = &s.ctrl.zf_x;
            c[qg_next(&r) % QUADGEN_N_CTRL_STATE] = qg_adversarial(&r);
            s.e_eta[qg_next(&r) % 3u] = qg_adversarial(&r);
            s.k[qg_next(&r) % QUADGEN_N_TUNED_GAINS] = qg_uniform(&r, 0.0f, 30.0f);
            s.has_e_eta = (uint32_t)(qg_next(&r) & 1u);
        }
        for (j = 0; j < QUADGEN_N_STATE; ++j) {
            m[j] = qg_value(&r, j < 3 ? 20.0f : (j < 6 ? 5.0f : (j < 9 ? 0.6f : 3.0f)), p);
        }
        for (j = 0; j < QUADGEN_N_REF; ++j) {
            rf[j] = qg_value(&r, j < 3 ? 20.0f : 3.2f, p);
        }
        if (mode == 1u) {
            meas.theta = (qg_next(&r) & 1u) ? 1.57079637f : -1.57079637f; /* gimbal lock */
        } else if (mode == 2u) {
            meas.phi = (qg_next(&r) & 1u ? 1.0f : -1.0f) * qg_uniform(&r, 1.5708f, 3.14159274f); /* > 90 deg */
        }
        for (j = 0; j < QUADGEN_N_STATE; ++j) {
            bad_in |= qg_bad_meas(m[j], qg_state_bound[j]);
        }
        if (mode == 3u) {
            /* An axis (or the whole reference) left with nothing to control. */
            const uint32_t axis = (uint32_t)(qg_next(&r) % 4u);
            for (j = 0; j < 3; ++j) {
                if (axis == 3u || (uint32_t)j == axis) {
                    rf[j] = NAN;
                    rf[4 + j] = NAN;
                    rf[7 + j] = NAN;
                }
            }
        }
        bad_in |= qg_bad_reference(&ref);
        /* The first step after init restarts the outer filters at rest for the measurement (always valid). */
        if (s.step != 0u) {
            bad_in |= qg_bad_meas(s.ctrl.zf_x, QG_CTRL_BOUND) | qg_bad_meas(s.ctrl.zf_y, QG_CTRL_BOUND);
        }
        bad_in |= qg_bad_meas(s.ctrl.zf_phi, QG_CTRL_BOUND) | qg_bad_meas(s.ctrl.zf_theta, QG_CTRL_BOUND);
        bad_in |= qg_bad_meas(s.ctrl.i_x, QG_CTRL_BOUND) | qg_bad_meas(s.ctrl.i_y, QG_CTRL_BOUND)
                  | qg_bad_meas(s.ctrl.i_z, QG_CTRL_BOUND);
        /* The bare step has no first-step rest: its outer filter states count as given. */
        bare_bad_in = bad_in | qg_bad_meas(s.ctrl.zf_x, QG_CTRL_BOUND) | qg_bad_meas(s.ctrl.zf_y, QG_CTRL_BOUND);
        /* The configuration as the test's own rules see it, part by part. */
        params_bad = qg_bad_params(&cfg.params);
        gains_bad = qg_bad_gains(&cfg.manual);
        box_bad = !gains_bad && qg_gains_out_of_box(&cfg.manual);
        a_bad = !(cfg.a >= 0.0f && cfg.a < 1.0f);
        want_bits = (params_bad ? QUADGEN_CONFIG_PARAMS_INVALID : 0u) | (gains_bad ? QUADGEN_CONFIG_GAINS_INVALID : 0u)
                    | (box_bad ? QUADGEN_CONFIG_GAINS_OUT_OF_BOX : 0u) | (a_bad ? QUADGEN_CONFIG_GAIN_LAW_INVALID : 0u);
        if (quadgen_autopilot_config_check(&cfg) != want_bits) {
            return qg_fail(i, "configuration check does not name the unusable parts",
                           (double)quadgen_autopilot_config_check(&cfg));
        }
        config_bad = want_bits != 0u;
        params_bad_n += params_bad;
        gains_bad_n += gains_bad;
        box_bad_n += box_bad;
        agent_due = quadgen_autopilot_agent_due(&s);
        /* Held tuned gains outside the box of cfg fly as the manual gains (no agent step to replace them). */
        held_bad = !agent_due && !gains_bad && !box_bad && qg_held_out_of_box(s.k, &cfg.manual, cfg.a);
        prev_actor = s.actor_status;
        ctrl_before = s.ctrl;
        bare_gains = cfg.manual;
        if (qg_next(&r) % 16u == 0u) {
            float *g = &bare_gains.kP1_z;
            g[qg_next(&r) % QUADGEN_N_GAINS] = qg_adversarial(&r);
        }
        if (agent_due) {
            quadgen_autopilot_observation(&s, &meas, &ref, obs);
            for (j = 0; j < QUADGEN_AUTOPILOT_N_OBS; ++j) {
                obs_bad |= !isfinite(obs[j]);
            }
        }
        {
            /* The gains a fallback holds: the manual ones, or the compiled-in defaults when unusable. */
            const quadgen_gains_t defaults = QUADGEN_GAINS_DEFAULT;
            const quadgen_gains_t *mg = (gains_bad || box_bad) ? &defaults : &cfg.manual;
            manual_k[0] = mg->kP1_att;
            manual_k[1] = mg->kP1_psi;
            manual_k[2] = mg->kP2_att;
            manual_k[3] = mg->kP2_psi;
            manual_k[4] = mg->kD_att;
        }

        status = quadgen_autopilot_step(&cfg, &s, &meas, &ref, &out);
        quadgen_autopilot_motor_commands(&out, u);
        if (i == inject) {
            out.T[2] = qg_bits(0x7FC00000u);
        }

        for (j = 0; j < QUADGEN_N_MOTORS; ++j) {
            if (!(isfinite(out.T[j]) && out.T[j] >= 0.0f && out.T[j] <= (params_bad ? 8.43f : cfg.params.Tmax))) {
                return qg_fail(i, "motor thrust not finite or outside [0, Tmax]", (double)out.T[j]);
            }
            if (!(isfinite(out.pwm[j]) && out.pwm[j] >= 1000.0f && out.pwm[j] <= 2000.0f)) {
                return qg_fail(i, "PWM not finite or outside [1000, 2000]", (double)out.pwm[j]);
            }
            if (!(u[j] >= 0.0f && u[j] <= 1.0f)) {
                return qg_fail(i, "normalised motor command outside [0, 1]", (double)u[j]);
            }
        }
        if (out.status != status || s.status != status) {
            return qg_fail(i, "status word differs between return, output and state", (double)status);
        }
        if (bad_in != ((status & QUADGEN_AUTOPILOT_BAD_INPUT) != 0u)) {
            return qg_fail(i, bad_in ? "invalid input without the bad-input flag" : "bad-input flag on a valid input",
                           (double)status);
        }
        if (config_bad != ((status & QUADGEN_AUTOPILOT_CONFIG_FALLBACK) != 0u)) {
            return qg_fail(i, "configuration-fallback flag does not match the configuration check", (double)status);
        }
        if ((status & (QUADGEN_STATUS_PARAMS_INVALID | QUADGEN_STATUS_GAINS_INVALID)) != 0u) {
            return qg_fail(i, "the autopilot passed an unusable part on to the controller step", (double)status);
        }
        if (held_bad) {
            ++held_replaced;
            if ((status & (QUADGEN_AUTOPILOT_ACTOR_FALLBACK | QUADGEN_AUTOPILOT_GAIN_LAW_INVALID)) !=
                (QUADGEN_AUTOPILOT_ACTOR_FALLBACK | QUADGEN_AUTOPILOT_GAIN_LAW_INVALID)) {
                return qg_fail(i, "held gains outside the box flown without the gain-law fallback", (double)status);
            }
            for (j = 0; j < QUADGEN_N_TUNED_GAINS; ++j) {
                if (s.n[j] != 0.0f || memcmp(&s.k[j], &manual_k[j], sizeof(float)) != 0) {
                    return qg_fail(i, "held gains outside the box not replaced by the manual gains", (double)s.k[j]);
                }
            }
        } else if (!agent_due
                   && (status & QUADGEN_AUTOPILOT_ACTOR_MASK) != (prev_actor & QUADGEN_AUTOPILOT_ACTOR_MASK)) {
            return qg_fail(i, "actor bits changed between agent steps on gains inside the box", (double)status);
        }
        /* The bare controller step on the same inputs (its state before the autopilot's step), its gains
         * sometimes corrupted: every replaced input flagged, the motors sane. */
        quadgen_controller_step(&cfg.params, &bare_gains, &meas, &ref, &ctrl_before, &bare);
        bare_bad_gains += qg_bad_gains(&bare_gains);
        if (bare_bad_in != ((bare.status & QUADGEN_STATUS_BAD_INPUT) != 0u)) {
            return qg_fail(i, "bare controller step: bad-input flag does not match the inputs", (double)bare.status);
        }
        if (params_bad != ((bare.status & QUADGEN_STATUS_PARAMS_INVALID) != 0u)) {
            return qg_fail(i, "bare controller step: params flag does not match the parameters", (double)bare.status);
        }
        if (qg_bad_gains(&bare_gains) != ((bare.status & QUADGEN_STATUS_GAINS_INVALID) != 0u)) {
            return qg_fail(i, "bare controller step: gains flag does not match the gains", (double)bare.status);
        }
        for (j = 0; j < QUADGEN_N_MOTORS; ++j) {
            if (!(isfinite(bare.T[j]) && bare.T[j] >= 0.0f && bare.T[j] <= (params_bad ? 8.43f : cfg.params.Tmax))
                || !(bare.pwm[j] >= 1000.0f && bare.pwm[j] <= 2000.0f)) {
                return qg_fail(i, "bare controller step: motor command not finite or out of range",
                               (double)bare.pwm[j]);
            }
        }
        ct = cosf(meas.theta);
        cp = cosf(meas.phi);
        if (!(fabsf(ct) >= QUADGEN_AUTOPILOT_COS_THETA_MIN && cp * ct >= QUADGEN_AUTOPILOT_TILT_COS_MIN) &&
            !(status & QUADGEN_AUTOPILOT_ATTITUDE_LIMIT)) {
            return qg_fail(i, "attitude outside the envelope without the attitude-limit flag", (double)meas.theta);
        }
        if (agent_due != ((status & QUADGEN_AUTOPILOT_AGENT_STEP) != 0u)) {
            return qg_fail(i, "agent step flag does not match the schedule", (double)status);
        }
        if (agent_due) {
            ++agent_steps;
            if (status & QUADGEN_AUTOPILOT_ACTOR_FALLBACK) {
                ++fallbacks;
                for (j = 0; j < QUADGEN_N_TUNED_GAINS; ++j) {
                    if (s.n[j] != 0.0f || memcmp(&s.k[j], &manual_k[j], sizeof(float)) != 0) {
                        return qg_fail(i, "fallback without n = 0 and the manual gains", (double)s.k[j]);
                    }
                }
            } else {
                ++actor_ok;
                for (j = 0; j < QUADGEN_N_TUNED_GAINS; ++j) {
                    if (!(s.n[j] >= -1.0f && s.n[j] <= 1.0f && isfinite(s.k[j]))) {
                        return qg_fail(i, "actor action outside [-1, 1] or tuned gain not finite", (double)s.n[j]);
                    }
                }
            }
            if (cfg.actor_enabled && obs_bad &&
                (status & (QUADGEN_AUTOPILOT_ACTOR_FALLBACK | QUADGEN_AUTOPILOT_ACTOR_BAD_INPUT)) !=
                    (QUADGEN_AUTOPILOT_ACTOR_FALLBACK | QUADGEN_AUTOPILOT_ACTOR_BAD_INPUT)) {
                return qg_fail(i, "non-finite observation without the actor fallback", (double)status);
            }
            if (!cfg.actor_enabled && !(status & QUADGEN_AUTOPILOT_ACTOR_DISABLED)) {
                return qg_fail(i, "actor off without the disabled flag", (double)status);
            }
        }
        bad_inputs += (status & QUADGEN_AUTOPILOT_BAD_INPUT) != 0u;
        attitude += (status & QUADGEN_AUTOPILOT_ATTITUDE_LIMIT) != 0u;
        saturated += (status & QUADGEN_AUTOPILOT_SATURATED) != 0u;
    }
    printf("fuzz: cases %ld agent_steps %ld actor_ok %ld fallbacks %ld bad_input %ld attitude_limit %ld "
           "saturated %ld params_bad %ld gains_bad %ld box_bad %ld held_replaced %ld bare_bad_gains %ld\n", n,
           agent_steps, actor_ok, fallbacks, bad_inputs, attitude, saturated, params_bad_n, gains_bad_n, box_bad_n,
           held_replaced, bare_bad_gains);
    return 0;
}
"""


def _driver_source() -> str:
    def floats(values) -> str:
        return ", ".join(f"{float(v):.9e}f" for v in values)

    low, high = _gain_box()
    first_integral = layout.GAINS.index(layout.INTEGRAL_GAINS[0])
    assert layout.GAINS[first_integral:] == layout.INTEGRAL_GAINS  # the driver's rule: the last ones
    return (DRIVER_TEMPLATE.replace("@STATE_BOUND@", floats(envelope.STATE_BOUND))
            .replace("@REF_BOUND@", floats(envelope.REF_BOUND))
            .replace("@CTRL_BOUND@", f"{envelope.CTRL_BOUND:.9e}f")
            .replace("@GAIN_LOW@", floats(low)).replace("@GAIN_HIGH@", floats(high))
            .replace("@TUNED_INDEX@", ", ".join(map(str, layout.TUNED_INDEX)))
            .replace("@QUADRATIC_PWM@", str(layout.PARAMS.index("quadratic_pwm")))
            .replace("@FIRST_INTEGRAL@", str(first_integral)))


def _gain_box() -> tuple[list[float], list[float]]:
    """The plausible manual gains of quadgen/model/plausibility.py (a parameter file's: a ratio window of
    the nominal controller's gain; an integral gain up to the ratio of the deployed one's where the
    nominal has none), computed here from the bounds, independent of the code generator."""
    nominal = load_params().gains.to_vector()
    deployed = load_controller(DEPLOYED).gains.to_vector()
    low, high = [], []
    for i, name in enumerate(layout.GAINS):
        integral = name in layout.INTEGRAL_GAINS
        bound = INPUT_BOUNDS["integral_gain" if integral else "gain"]
        ref = nominal[i] if nominal[i] > 0 else deployed[i]
        low.append(bound.low * ref)
        high.append(bound.high * ref)
    return low, high


@pytest.fixture(scope="module")
def driver(tmp_path_factory) -> Path:
    """The fuzz driver linked with the flight C under ASan + UBSan."""
    if shutil.which("gcc") is None:
        pytest.fail("host gcc not found (apt-get install gcc)")
    d = tmp_path_factory.mktemp("fuzz")
    paths = apx.stage_sources(d / "c", ax.random_actor_arrays(0), actor_source="random actor (seed 0)")
    (d / "fuzz_driver.c").write_text(_driver_source())
    exe = d / "fuzz"
    sources = [paths[n] for n in ("quadgen_controller.c", "quadgen_actor.c", "quadgen_autopilot.c")]
    cmd = ["gcc", "-std=c99", *SANITIZE, "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion",
           f"-I{d / 'c'}", *map(str, sources), str(d / "fuzz_driver.c"), "-lm", "-o", str(exe)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, f"fuzz driver build failed:\n{proc.stderr}"
    return exe


def _run(exe: Path, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=0:abort_on_error=0",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")
    return subprocess.run([str(exe), *args], capture_output=True, text=True, env=env, timeout=120)


def test_fuzz_million_cases(driver):
    start = time.perf_counter()
    proc = _run(driver, str(N_CASES))
    wall = time.perf_counter() - start
    assert proc.returncode == 0, f"fuzz finding (exit {proc.returncode}):\n{proc.stderr[-4000:]}{proc.stdout}"
    assert "runtime error" not in proc.stderr and "Sanitizer" not in proc.stderr, proc.stderr[-4000:]
    m = re.search(r"fuzz: cases (\d+) agent_steps (\d+) actor_ok (\d+) fallbacks (\d+) bad_input (\d+) "
                  r"attitude_limit (\d+) saturated (\d+) params_bad (\d+) gains_bad (\d+) box_bad (\d+) "
                  r"held_replaced (\d+) bare_bad_gains (\d+)", proc.stdout)
    assert m, proc.stdout
    assert "plausibility: ok" in proc.stdout
    cases, agent, ok, fallbacks, bad, att, sat, params_bad, gains_bad, box_bad, held, bare_gains = map(int, m.groups())
    print(f"\nfuzz: {cases} cases in {wall:.1f} s (ASan+UBSan, -O1): {agent} agent steps "
          f"({ok} actor, {fallbacks} fallback), bad_input {bad}, attitude_limit {att}, saturated {sat}, "
          f"params_bad {params_bad}, gains_bad {gains_bad}, box_bad {box_bad}, held gains replaced {held}, "
          f"bare step with bad gains {bare_gains}")
    assert cases == N_CASES
    # Every path was exercised many times over.
    assert agent > 50_000 and ok > 10_000 and fallbacks > 10_000
    assert bad > 100_000 and att > 10_000 and sat > 100_000
    assert params_bad > 10_000 and gains_bad > 10_000 and box_bad > 10_000 and held > 1_000 and bare_gains > 10_000
    assert wall < 60.0


def test_fuzz_driver_catches_a_bad_output(driver):
    """Negative control: one corrupted motor command makes the driver exit nonzero, naming it."""
    proc = _run(driver, "5000", "1234")
    assert proc.returncode != 0
    assert "fuzz finding at case 1234" in proc.stderr and "motor thrust" in proc.stderr
