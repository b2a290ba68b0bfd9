/*
 * quadgen firmware harness adapter: quadgen_autopilot_step (controller + actor + gain law, float).
 *
 * Each vector is one call on a state rebuilt from the vector (configuration: the defaults of
 * quadgen_autopilot_config_default with actor_enabled from the vector):
 * in  (37): meas (12), ref (10), ctrl_state (4), held tuned gains k (5), e_eta of the previous
 *           controller step (3), phase (0 = the agent step runs in this call), actor_enabled (0/1),
 *           has_e_eta (0/1).
 * out (17): T (4, N), n (5, action held after the call), k (5, tuned gains held), e_eta (3).
 * status  : the autopilot status word (QUADGEN_AUTOPILOT_* bits).
 */
#include "harness.h"
#include "quadgen_autopilot.h"

const qg_harness_desc qg_harness = {
    "quadgen_autopilot_step",
    QUADGEN_N_STATE + QUADGEN_N_REF + QUADGEN_N_CTRL_STATE + QUADGEN_N_TUNED_GAINS + 3 + 3,
    QUADGEN_N_MOTORS + QUADGEN_AUTOPILOT_N_ACTIONS + QUADGEN_N_TUNED_GAINS + 3,
};

int32_t qg_harness_call(const float *in, float *out)
{
    quadgen_autopilot_config_t cfg;
    quadgen_autopilot_state_t s;
    quadgen_measurement_t meas;
    quadgen_reference_t ref;
    quadgen_output_t o;
    uint32_t status;
    int i;

    quadgen_autopilot_config_default(&cfg);
    cfg.actor_enabled = in[35] != 0.0f ? 1u : 0u;
    quadgen_autopilot_init(&cfg, &s);
    meas.x = in[0];
    meas.y = in[1];
    meas.z = in[2];
    meas.vx = in[3];
    meas.vy = in[4];
    meas.vz = in[5];
    meas.phi = in[6];
    meas.theta = in[7];
    meas.psi = in[8];
    meas.p = in[9];
    meas.q = in[10];
    meas.r = in[11];
    ref.x_r = in[12];
    ref.y_r = in[13];
    ref.z_r = in[14];
    ref.psi_r = in[15];
    ref.vx_r = in[16];
    ref.vy_r = in[17];
    ref.vz_r = in[18];
    ref.ax_r = in[19];
    ref.ay_r = in[20];
    ref.az_r = in[21];
    s.ctrl.zf_x = in[22];
    s.ctrl.zf_y = in[23];
    s.ctrl.zf_phi = in[24];
    s.ctrl.zf_theta = in[25];
    for (i = 0; i < QUADGEN_N_TUNED_GAINS; ++i) {
        s.k[i] = in[26 + i];
    }
    s.e_eta[0] = in[31];
    s.e_eta[1] = in[32];
    s.e_eta[2] = in[33];
    s.phase = (uint32_t)in[34];
    s.has_e_eta = in[36] != 0.0f ? 1u : 0u;

    status = quadgen_autopilot_step(&cfg, &s, &meas, &ref, &o);

    for (i = 0; i < QUADGEN_N_MOTORS; ++i) {
        out[i] = o.T[i];
    }
    for (i = 0; i < QUADGEN_AUTOPILOT_N_ACTIONS; ++i) {
        out[4 + i] = s.n[i];
        out[9 + i] = s.k[i];
    }
    out[14] = s.e_eta[0];
    out[15] = s.e_eta[1];
    out[16] = s.e_eta[2];
    return (int32_t)status;
}
