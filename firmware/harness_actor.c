/* quadgen firmware harness adapter: quadgen_actor_infer (12 observations -> 5 gain actions). */
#include "harness.h"
#include "quadgen_actor.h"

const qg_harness_desc qg_harness = {
    "quadgen_actor_infer", QUADGEN_ACTOR_NUM_OBS, QUADGEN_ACTOR_NUM_ACTIONS,
};

int32_t qg_harness_call(const float *in, float *out)
{
    return (int32_t)quadgen_actor_infer(in, out);
}
