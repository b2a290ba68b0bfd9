/*
 * quadgen firmware harness adapter: quadgen_controller_step, the generated controller step (float).
 *
 * in  (36): ctrl_state (4), x_meas (12), ref (10), gains (10), each in the layout of
 *           quadgen/model/layout.py; the model constants are QUADGEN_PARAMS_DEFAULT.
 * out (11): T (4, motor thrusts after saturation, N), e_eta (3, rad), ctrl_state_next (4).
 * status  : quadgen_output_t.status (QUADGEN_STATUS_* bits).
 */
#include "harness.h"
#include "quadgen_controller.h"

const qg_harness_desc qg_harness = {
    "quadgen_controller_step",
    QUADGEN_N_CTRL_STATE + QUADGEN_N_STATE + QUADGEN_N_REF + QUADGEN_N_GAINS,
    QUADGEN_N_MOTORS + 3 + QUADGEN_N_CTRL_STATE,
};

int32_t qg_harness_call(const float *in, float *out)
{
    static const quadgen_params_t params = QUADGEN_PARAMS_DEFAULT;
    quadgen_ctrl_state_t state;
    quadgen_measurement_t meas;
    quadgen_reference_t ref;
    quadgen_gains_t gains;
    quadgen_output_t o;

    state.zf_x = in[0];
    state.zf_y = in[1];
    state.zf_phi = in[2];
    state.zf_theta = in[3];
    meas.x = in[4];
    meas.y = in[5];
    meas.z = in[6];
    meas.vx = in[7];
    meas.vy = in[8];
    meas.vz = in[9];
    meas.phi = in[10];
    meas.theta = in[11];
    meas.psi = in[12];
    meas.p = in[13];
    meas.q = in[14];
    meas.r = in[15];
    ref.x_r = in[16];
    ref.y_r = in[17];
    ref.z_r = in[18];
    ref.psi_r = in[19];
    ref.vx_r = in[20];
    ref.vy_r = in[21];
    ref.vz_r = in[22];
    ref.ax_r = in[23];
    ref.ay_r = in[24];
    ref.az_r = in[25];
    gains.kP1_z = in[26];
    gains.kP2_z = in[27];
    gains.kP1_xy = in[28];
    gains.kP2_xy = in[29];
    gains.kD_xy = in[30];
    gains.kP1_att = in[31];
    gains.kP1_psi = in[32];
    gains.kP2_att = in[33];
    gains.kP2_psi = in[34];
    gains.kD_att = in[35];

    quadgen_controller_step(&params, &gains, &meas, &ref, &state, &o);

    out[0] = o.T[0];
    out[1] = o.T[1];
    out[2] = o.T[2];
    out[3] = o.T[3];
    out[4] = o.e_phi;
    out[5] = o.e_theta;
    out[6] = o.e_psi;
    out[7] = state.zf_x;
    out[8] = state.zf_y;
    out[9] = state.zf_phi;
    out[10] = state.zf_theta;
    return (int32_t)o.status;
}
