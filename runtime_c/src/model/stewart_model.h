/* The model functions the board program and the C loop call: the legs'
 * kinematics, the drive's inverse model, the plant and its sensors, over the
 * generated model (CasADi's header stewart.h stays private to
 * stewart_model.c). Each returns 0, or nonzero if the generated function
 * failed; its work memory is its own (on the stack, sized for that function). */
#ifndef STEWART_MODEL_H
#define STEWART_MODEL_H

#include <stewart/stewart_params.h>

/* The leg lengths s at the pose q. */
int stewart_model_leg_lengths(const double q[STEWART_NQ], double s[STEWART_NLEG]);

/* The duties that deliver the leg forces `force` at the leg speeds s_dot and
 * accelerations s_ddot (the drive's inverse model). */
int stewart_model_duty_for_force(const double force[STEWART_NLEG], const double s_dot[STEWART_NLEG],
                                 const double s_ddot[STEWART_NLEG], double duty[STEWART_NLEG]);

/* The readings y of the state xi, before noise; theta: the plant's
 * STEWART_PLANT_PARAMETERS parameters, or NULL for the generated ones. */
int stewart_model_measurement(const double xi[STEWART_NX], const double *theta,
                              double y[STEWART_NY]);

/* The plant's state one sample after xi under u: the leg forces, or with
 * `driven` the duties of P16 legs on their bridges; theta as above. */
int stewart_model_plant_step(const double xi[STEWART_NX], const double u[STEWART_NLEG], int driven,
                             const double *theta, double xi_next[STEWART_NX]);

#endif /* STEWART_MODEL_H */
