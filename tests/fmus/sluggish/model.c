/* SluggishChute (test FMU): UnicycleChute whose commands pass through a minimum forward speed
 * and a first-order lag before the unicycle model applies them:
 *
 *   v* = clip(v_cmd, v_min, v_max),  omega* = clip(omega_cmd, -omega_max, omega_max)
 *   over a communication step h:  u_lag <- u* + (u_lag - u*) exp(-h / tau_cmd)
 *
 * The unicycle model.c compiles unchanged under other function names and is wrapped (as
 * VendorChute wraps it): the lagged commands replace the inputs for the step, and the inputs
 * are restored afterwards. The actuator noise of the unicycle model then acts on the lagged
 * commands (so the speed may dip below v_min by the noise).
 */
#include <math.h>

#include "model.h"

#define model_initialize unicycle_model_initialize
#define model_do_step unicycle_model_do_step
#include "unicycle/model.c"
#undef model_initialize
#undef model_do_step

void model_initialize(ModelInstance *inst, ModelData *m) {
    unicycle_model_initialize(inst, m);
    m->s.v_lag = V(v_min);
    m->s.omega_lag = 0.0;
}

int model_do_step(ModelInstance *inst, ModelData *m, double h) {
    const double v_in = V(v_cmd), omega_in = V(omega_cmd);
    const double keep = V(tau_cmd) > 0.0 ? exp(-h / V(tau_cmd)) : 0.0;
    const double v_target = chute_clip(v_in, V(v_min), V(v_max));
    const double omega_target = chute_clip(omega_in, -V(omega_max), V(omega_max));
    int rc;
    m->s.v_lag = v_target + (m->s.v_lag - v_target) * keep;
    m->s.omega_lag = omega_target + (m->s.omega_lag - omega_target) * keep;
    V(v_cmd) = m->s.v_lag;
    V(omega_cmd) = m->s.omega_lag;
    rc = unicycle_model_do_step(inst, m, h);
    V(v_cmd) = v_in;
    V(omega_cmd) = omega_in;
    return rc;
}
