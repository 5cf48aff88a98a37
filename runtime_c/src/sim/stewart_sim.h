/* The closed loop in C: plant, sensors, faults and the C controller, a whole run
 * in one call (libstewart_sim; runtime_py.c_loop calls it through ctypes).
 *
 * Per sample k, operation for operation as runtime_py.sim.simulate with the C
 * controller (--controller c):
 *   y_true = measurement(xi)            (the plant's, noise-free)
 *   stop if a leg of y_true is outside [leg_min, leg_max]
 *   y = y_true + noise[k]               (P16 legs: the leg lengths through the
 *                                        potentiometers and the ADC instead;
 *                                        ideal legs: quantized if quantum > 0)
 *   the sensor faults: scale, then the others in order, then delay
 *   forces (and duties) = stewart_controller_step(_duty)(y, reference[k])
 *   applied = forces + force_noise[k], then the actuator faults
 *                                       (P16 legs: the faults act on the duties)
 *   record xi, xi_hat, y, forces, duties (commanded), status, conditions
 *   xi = plant_step(xi, applied)        (P16 legs: plant_step_driven(xi, faulted duties))
 *   stop if xi is not finite
 * The plant is the generated one (plant_step, plant_step_driven, measurement)
 * or, with `parametric`, the platform whose physical parameters are theta
 * (the generated *_param functions; modelgen.plant.plant_parameters).
 *
 * Arrays are row-major, row k = sample k (numpy's C order). The memory of a
 * run is the caller's: `work` (stewart_sim_work_size bytes, aligned for
 * double) holds the controller (the generated plant functions' work arrays
 * are on the stack: src/model/stewart_model.h), and the delay faults'
 * history is an input array. Nothing allocates; nothing is
 * global, so runs in different threads may overlap. Every function returns a
 * stewart_sim_status.
 */
#ifndef STEWART_SIM_H
#define STEWART_SIM_H

#include <stdint.h>

#include <stewart/stewart_controller.h>

#ifdef __cplusplus
extern "C" {
#endif

/* 2: the controller's conditions per sample (outputs.conditions) */
#define STEWART_SIM_API_VERSION 2

typedef enum stewart_sim_status {
    STEWART_SIM_OK = 0,              /* the run completed or stopped (see stop) */
    STEWART_SIM_ERR_NULL_POINTER = 1,
    STEWART_SIM_ERR_ARGUMENT = 2,    /* a configuration value out of range */
    STEWART_SIM_ERR_MEMORY = 3,      /* work too small or not aligned for double */
    STEWART_SIM_ERR_CONTROLLER = 4,  /* the controller refused its set-up */
    STEWART_SIM_ERR_PLANT = 5        /* a generated plant function failed */
} stewart_sim_status;

/* How a run ended (stewart_sim_outputs.stop). */
typedef enum stewart_sim_stop {
    STEWART_SIM_COMPLETED = 0,
    STEWART_SIM_STOP_LEG_LIMIT = 1,  /* a leg outside [leg_min, leg_max] at stop_sample */
    STEWART_SIM_STOP_NONFINITE = 2   /* the plant state non-finite after stop_sample */
} stewart_sim_stop;

/* What a fault does (runtime_py/faults.py), on samples k0 <= k < k1. */
typedef enum stewart_sim_fault_kind {
    STEWART_SIM_FAULT_SCALE = 1,     /* y = y_true + value (y - y_true) on its channels (first) */
    STEWART_SIM_FAULT_NAN = 2,       /* its channels NaN (dropouts) */
    STEWART_SIM_FAULT_STUCK = 3,     /* its channels frozen at their reading at k0 */
    STEWART_SIM_FAULT_SET = 4,       /* its channels read value */
    STEWART_SIM_FAULT_ADD = 5,       /* value added to its channels (spike, bias) */
    STEWART_SIM_FAULT_DELAY = 6,     /* its channels of value samples earlier (last) */
    STEWART_SIM_FAULT_FORCE_GAIN = 7, /* the plant gets value times the force of leg
                                        (P16 legs: value times its duty) */
    STEWART_SIM_FAULT_DRIFT = 8      /* value (k - k0) added to its channels: value is the
                                        drift per sample (runtime_py.faults' rate times dt) */
} stewart_sim_fault_kind;

typedef struct stewart_sim_fault {
    int32_t kind;                    /* stewart_sim_fault_kind */
    int32_t k0, k1;                  /* its samples */
    int32_t leg;                     /* 0..5, FORCE_GAIN */
    int32_t n_channels;              /* 0..12 */
    int32_t channels[12];            /* y indices */
    double value;                    /* DELAY: a whole number of samples >= 0 */
    double held[12];                 /* scratch: a STUCK fault's frozen readings */
} stewart_sim_fault;

typedef struct stewart_sim_config {
    int32_t n_samples;               /* >= 1 */
    int32_t mode;                    /* stewart_mode */
    int32_t feedforward;             /* 0 or 1 (stewart_controller_set_feedforward) */
    int32_t drive;                   /* stewart_drive_stage: NONE = ideal legs, else P16 legs */
    int32_t parametric;              /* 1: the plant of theta (the *_param functions) */
    int32_t n_faults;                /* >= 0 */
    double leg_min, leg_max;         /* m: the plant's leg limits (the run stops outside) */
    double leg_length_std;           /* m: the sensor sigma the leg noise was drawn with */
    double leg_length_quantum;       /* m: 0, or the encoders' quantum (ideal legs) */
} stewart_sim_config;

typedef struct stewart_sim_inputs {
    const double *xi0;               /* 12: the plant's start state */
    const double *q_des;             /* n x 6: the reference the law tracks */
    const double *qd_des;            /* n x 6 */
    const double *qdd_des;           /* n x 6 */
    const double *noise;             /* n x 12: additive sensor noise (sigma x normals) */
    const double *force_noise;       /* n x 6, or NULL: none */
    const double *theta;             /* the plant's parameters (parametric), else NULL */
    stewart_sim_fault *faults;       /* n_faults (held[] is written) */
    double *history;                 /* n x 12 scratch for DELAY faults, NULL without */
} stewart_sim_inputs;

typedef struct stewart_sim_outputs {
    double *xi;                      /* n x 12: the true state at sample k */
    double *xi_hat;                  /* n x 12: the estimate after step k */
    double *y;                       /* n x 12: what the controller got */
    double *forces;                  /* n x 6: the commanded forces, N */
    double *duty;                    /* n x 6 (P16 legs), else NULL */
    int32_t *status;                 /* n: the controller's status */
    uint32_t *conditions;            /* n: its conditions (stewart_controller_conditions),
                                        or NULL: not recorded */
    int32_t samples;                 /* rows written */
    int32_t stop;                    /* stewart_sim_stop */
    int32_t stop_sample;             /* the sample of the stop */
    int32_t stop_leg;                /* 0..5: the leg out of range (LEG_LIMIT) */
    double stop_length;              /* m: its length */
} stewart_sim_outputs;

STEWART_API int32_t stewart_sim_api_version(int32_t *version);

/* The work memory stewart_sim_run needs, in bytes. */
STEWART_API int32_t stewart_sim_work_size(int32_t *bytes);

/* The length of theta the parametric plant takes (STEWART_PLANT_PARAMETERS). */
STEWART_API int32_t stewart_sim_plant_parameters(int32_t *count);

/* One run; see the top of this file. Returns STEWART_SIM_OK when the run
 * completed or stopped (outputs.stop says which, outputs.samples how many
 * rows were written); an error before the first sample otherwise. */
STEWART_API int32_t stewart_sim_run(const stewart_sim_config *config,
                                    const stewart_sim_inputs *inputs,
                                    stewart_sim_outputs *outputs, void *work,
                                    int32_t work_bytes);

#ifdef __cplusplus
}
#endif

#endif /* STEWART_SIM_H */
