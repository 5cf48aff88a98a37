/* The model API over the generated functions: see stewart_model.h. */
#include "stewart_model.h"

#include <stddef.h>

#include "stewart.h"

/* The generated function f on inputs a0..a2 (unused: NULL) into r0, with
 * work arrays sized by its own stewart_*_SZ_* macros. */
#define CALL(f, a0, a1, a2, r0)                                                   \
    do {                                                                          \
        const casadi_real *arg_[f##_SZ_ARG] = {0};                                \
        casadi_real *res_[f##_SZ_RES] = {0};                                      \
        casadi_int iw_[f##_SZ_IW > 0 ? f##_SZ_IW : 1];                            \
        casadi_real w_[f##_SZ_W > 0 ? f##_SZ_W : 1];                              \
        const casadi_real *in_[3] = {(a0), (a1), (a2)};                           \
        for (int i_ = 0; i_ < 3 && i_ < f##_SZ_ARG; ++i_) arg_[i_] = in_[i_];     \
        res_[0] = (r0);                                                           \
        return f(arg_, res_, iw_, w_, 0);                                         \
    } while (0)

int stewart_model_leg_lengths(const double q[STEWART_NQ], double s[STEWART_NLEG])
{
    CALL(stewart_leg_lengths, q, NULL, NULL, s);
}

int stewart_model_duty_for_force(const double force[STEWART_NLEG], const double s_dot[STEWART_NLEG],
                                 const double s_ddot[STEWART_NLEG], double duty[STEWART_NLEG])
{
    CALL(stewart_duty_for_force, force, s_dot, s_ddot, duty);
}

int stewart_model_measurement(const double xi[STEWART_NX], const double *theta,
                              double y[STEWART_NY])
{
    if (theta) CALL(stewart_measurement_param, xi, theta, NULL, y);
    CALL(stewart_measurement, xi, NULL, NULL, y);
}

int stewart_model_plant_step(const double xi[STEWART_NX], const double u[STEWART_NLEG], int driven,
                             const double *theta, double xi_next[STEWART_NX])
{
    if (theta && driven) CALL(stewart_plant_step_driven_param, xi, u, theta, xi_next);
    if (theta) CALL(stewart_plant_step_param, xi, u, theta, xi_next);
    if (driven) CALL(stewart_plant_step_driven, xi, u, NULL, xi_next);
    CALL(stewart_plant_step, xi, u, NULL, xi_next);
}
