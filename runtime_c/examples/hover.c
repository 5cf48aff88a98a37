/* The smallest use of the controller from C: hold the platform at its home
 * pose. The measurements here come from the model itself (stewart_measurement
 * of a state that does not move); on the platform they are the encoder and
 * IMU readings of each sample, and `forces` goes to the actuators. */
#include <stdio.h>
#include <string.h>

#include "stewart_controller.h"

int main(void)
{
    static stewart_controller ctrl;           /* caller memory: static, stack or a pool */
    int32_t st = stewart_controller_init(&ctrl, (int32_t)sizeof ctrl, STEWART_MODE_DEFAULT);
    if (st != STEWART_OK) {
        fprintf(stderr, "init: %s\n", stewart_status_message(st));
        return 1;
    }
    const double zero[6] = {0, 0, 0, 0, 0, 0};
    double xi[12] = {0}, y[12], forces[6];
    memcpy(xi, STEWART_HOME_POSE, sizeof(double) * 6);

    double w[stewart_measurement_SZ_W];       /* sensor stand-in: y = measurement(xi) */
    const casadi_real *arg[stewart_measurement_SZ_ARG] = {xi};
    casadi_real *res[stewart_measurement_SZ_RES] = {y};
    casadi_int iw[1];

    for (int k = 0; k < 100; ++k) {            /* one iteration per sample (10 ms) */
        stewart_measurement(arg, res, iw, w, 0);
        st = stewart_controller_step(&ctrl, y, STEWART_HOME_POSE, zero, zero, forces);
        if (st != STEWART_OK)                  /* forces are still finite: the fallback */
            fprintf(stderr, "sample %d: %s\n", k, stewart_status_message(st));
    }
    printf("holding forces (N):");
    for (int i = 0; i < 6; ++i) printf(" %.6f", forces[i]);
    printf("\n");
    return st == STEWART_OK ? 0 : 1;
}
