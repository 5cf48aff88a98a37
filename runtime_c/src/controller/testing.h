/* Hooks for the library's own tests and benchmark: not part of the API, not
 * exported from the shared library (the static library has them). */
#ifndef STEWART_CONTROLLER_TESTING_H
#define STEWART_CONTROLLER_TESTING_H

#include <stewart/stewart_controller.h>

/* A controller in the default mode (just initialized by stewart_controller_init)
 * switched to the default tuning with the disturbance estimate off: the
 * 12-state instantiation of the EKF kernels (d stays 0, and so does its
 * covariance), for comparing the two filters' cost (stewart_bench
 * --no-disturbance). STEWART_ERR_BAD_MODE if c is not in the default mode. */
stewart_status stewart_controller_testing_no_disturbance(stewart_controller *c);

#endif /* STEWART_CONTROLLER_TESTING_H */
