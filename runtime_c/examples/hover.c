/* The smallest use of the controller from C: hold the platform at its home
 * pose. It needs only the public header (the installed package's consumer
 * test builds this very file): the measurement of the platform at rest at the
 * home pose is computed here from the joint positions of stewart_params.h; on
 * the platform it is the encoder and IMU readings of each sample, and
 * `forces` goes to the actuators. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include <stewart/stewart_controller.h>

/* y at rest at pose q: leg lengths |t + R(phi, theta, psi) p_i - b_i| (ZYX),
 * the Euler angles, zero body rates */
static void measurement_at_rest(const double q[6], double y[12])
{
    const double cx = cos(q[3]), sx = sin(q[3]), cy = cos(q[4]), sy = sin(q[4]);
    const double cz = cos(q[5]), sz = sin(q[5]);
    const double r[9] = {cz * cy, sz * cy, -sy,                              /* column 0 */
                         cz * sy * sx - sz * cx, sz * sy * sx + cz * cx, cy * sx,
                         cz * sy * cx + sz * sx, sz * sy * cx - cz * sx, cy * cx};
    for (int i = 0; i < 6; ++i) {
        const double *p = STEWART_PLATFORM_JOINTS + 3 * i, *b = STEWART_BASE_JOINTS + 3 * i;
        double n2 = 0.0;
        for (int k = 0; k < 3; ++k) {
            const double d = q[k] + r[k] * p[0] + r[k + 3] * p[1] + r[k + 6] * p[2] - b[k];
            n2 += d * d;
        }
        y[i] = sqrt(n2);
    }
    for (int k = 0; k < 3; ++k) {
        y[6 + k] = q[3 + k];
        y[9 + k] = 0.0;
    }
}

int main(void)
{
    char sha[65];
    int32_t version = 0;
    if (stewart_controller_api_version(&version) != STEWART_OK ||
        version != STEWART_CONTROLLER_API_VERSION ||
        stewart_controller_params_sha256(sha, (int32_t)sizeof sha) != STEWART_OK) {
        fprintf(stderr, "the library is not the one this program was compiled against\n");
        return 1;
    }
    static stewart_controller ctrl;           /* caller memory: static, stack or a pool */
    int32_t st = stewart_controller_init(&ctrl, (int32_t)sizeof ctrl, STEWART_MODE_DEFAULT);
    if (st != STEWART_OK) {
        fprintf(stderr, "init: %s\n", stewart_status_message(st));
        return 1;
    }
    const double zero[6] = {0, 0, 0, 0, 0, 0};
    double y[12], forces[6];
    measurement_at_rest(STEWART_HOME_POSE, y);

    for (int k = 0; k < 100; ++k) {            /* one iteration per sample (10 ms) */
        st = stewart_controller_step(&ctrl, y, STEWART_HOME_POSE, zero, zero, forces);
        if (st != STEWART_OK)                  /* forces are still finite: the fallback */
            fprintf(stderr, "sample %d: %s\n", k, stewart_status_message(st));
    }
    printf("holding forces (N):");
    for (int i = 0; i < 6; ++i) printf(" %.6f", forces[i]);
    printf("\nparameters sha256 %s\n", sha);
    return st == STEWART_OK ? 0 : 1;
}
