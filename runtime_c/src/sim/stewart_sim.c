/* The closed loop in C: see stewart_sim.h. */
#include "stewart_sim.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#include "stewart_model.h"
#include "stewart_sensors.h"

/* The memory of one run: the controller. */
typedef struct sim_work {
    stewart_controller ctrl;
} sim_work;

int32_t stewart_sim_api_version(int32_t *version)
{
    if (!version) return STEWART_SIM_ERR_NULL_POINTER;
    *version = STEWART_SIM_API_VERSION;
    return STEWART_SIM_OK;
}

int32_t stewart_sim_work_size(int32_t *bytes)
{
    if (!bytes) return STEWART_SIM_ERR_NULL_POINTER;
    *bytes = (int32_t)sizeof(sim_work);
    return STEWART_SIM_OK;
}

int32_t stewart_sim_plant_parameters(int32_t *count)
{
    if (!count) return STEWART_SIM_ERR_NULL_POINTER;
    *count = STEWART_PLANT_PARAMETERS;
    return STEWART_SIM_OK;
}

/* y = measurement(xi) of the plant */
static int measure(sim_work *w, const double *xi, const double *theta, double y[12])
{
    (void)w;
    return stewart_model_measurement(xi, theta, y);
}

/* xi_next = the plant's sample under u (forces, or duties on P16 legs) */
static int advance(sim_work *w, int driven, const double *xi, const double u[6],
                   const double *theta, double xi_next[12])
{
    (void)w;
    return stewart_model_plant_step(xi, u, driven, theta, xi_next);
}

static int stage_of(int32_t kind)
{
    switch (kind) {
    case STEWART_SIM_FAULT_SCALE: return 0;
    case STEWART_SIM_FAULT_DELAY: return 2;
    case STEWART_SIM_FAULT_FORCE_GAIN: return 3;
    default: return 1;
    }
}

/* runtime_py.faults.FaultSchedule.sensors: y (12) at sample k in place */
static void sensor_faults(const stewart_sim_config *cfg, const stewart_sim_inputs *in, int32_t k,
                          double y[12], const double y_true[12])
{
    for (int32_t i = 0; i < cfg->n_faults; ++i) {
        const stewart_sim_fault *f = &in->faults[i];
        if (f->kind != STEWART_SIM_FAULT_SCALE || k < f->k0 || k >= f->k1) continue;
        for (int32_t c = 0; c < f->n_channels; ++c) {
            const int32_t ch = f->channels[c];
            y[ch] = y_true[ch] + f->value * (y[ch] - y_true[ch]);
        }
    }
    for (int32_t i = 0; i < cfg->n_faults; ++i) {
        stewart_sim_fault *f = &in->faults[i];
        if (stage_of(f->kind) != 1 || k < f->k0 || k >= f->k1) continue;
        for (int32_t c = 0; c < f->n_channels; ++c) {
            const int32_t ch = f->channels[c];
            switch (f->kind) {
            case STEWART_SIM_FAULT_NAN: y[ch] = NAN; break;
            case STEWART_SIM_FAULT_STUCK:
                if (k == f->k0) f->held[c] = y[ch];
                y[ch] = f->held[c];
                break;
            case STEWART_SIM_FAULT_SET: y[ch] = f->value; break;
            case STEWART_SIM_FAULT_DRIFT: y[ch] += f->value * (double)(k - f->k0); break;
            default: y[ch] += f->value; break;          /* ADD */
            }
        }
    }
    if (!in->history) return;
    memcpy(in->history + (size_t)k * 12, y, 12 * sizeof(double));
    for (int32_t i = 0; i < cfg->n_faults; ++i) {
        const stewart_sim_fault *f = &in->faults[i];
        if (f->kind != STEWART_SIM_FAULT_DELAY || k < f->k0 || k >= f->k1) continue;
        const int32_t from = k - (int32_t)f->value;      /* before it: no reading yet (NaN) */
        const double *past = from >= 0 ? in->history + (size_t)from * 12 : NULL;
        for (int32_t c = 0; c < f->n_channels; ++c)
            y[f->channels[c]] = past ? past[f->channels[c]] : NAN;
    }
}

/* runtime_py.faults.FaultSchedule.ages: the true age in samples of the legs'
 * (ages[0]) and the IMU's (ages[1]) readings at sample k: the active delay's
 * value on a fault whose channels hold the whole group */
static void reading_ages(const stewart_sim_config *cfg, const stewart_sim_inputs *in, int32_t k,
                         int32_t ages[2])
{
    ages[0] = ages[1] = 0;
    for (int32_t i = 0; i < cfg->n_faults; ++i) {
        const stewart_sim_fault *f = &in->faults[i];
        if (f->kind != STEWART_SIM_FAULT_DELAY || k < f->k0 || k >= f->k1) continue;
        const int32_t age = (int32_t)f->value;
        for (int g = 0; g < 2; ++g) {
            int held = 0;                           /* channels of group g the fault holds */
            for (int32_t c = 0; c < f->n_channels; ++c)
                held += f->channels[c] >= 6 * g && f->channels[c] < 6 * g + 6;
            if (held == 6) ages[g] = age;
        }
    }
}

/* runtime_py.faults.FaultSchedule.actuators: u (6) at sample k in place, the
 * forces (ideal legs) or the duties (P16 legs: the gain acts on the duty's effect) */
static void actuator_faults(const stewart_sim_config *cfg, const stewart_sim_inputs *in,
                            int32_t k, double u[6])
{
    for (int32_t i = 0; i < cfg->n_faults; ++i) {
        const stewart_sim_fault *f = &in->faults[i];
        if (f->kind == STEWART_SIM_FAULT_FORCE_GAIN && k >= f->k0 && k < f->k1)
            u[f->leg] *= f->value;
    }
}

static int32_t check(const stewart_sim_config *cfg, const stewart_sim_inputs *in,
                     const stewart_sim_outputs *out, const void *work, int32_t work_bytes)
{
    if (!cfg || !in || !out || !work || !in->xi0 || !in->q_des || !in->qd_des || !in->qdd_des
        || !in->noise || !out->xi || !out->xi_hat || !out->y || !out->forces || !out->status
        || (cfg->n_faults > 0 && !in->faults) || (cfg->parametric && !in->theta)
        || (cfg->drive != STEWART_DRIVE_STAGE_NONE && !out->duty))
        return STEWART_SIM_ERR_NULL_POINTER;
    if (work_bytes < (int32_t)sizeof(sim_work) || (uintptr_t)work % sizeof(double) != 0)
        return STEWART_SIM_ERR_MEMORY;
    if (cfg->n_samples < 1 || cfg->n_faults < 0 || (cfg->parametric != 0 && cfg->parametric != 1)
        || cfg->drive < STEWART_DRIVE_STAGE_NONE || cfg->drive > STEWART_DRIVE_STAGE_SERVO
        || !(cfg->leg_min < cfg->leg_max) || !(cfg->leg_length_std > 0)
        || !(cfg->leg_length_quantum >= 0))
        return STEWART_SIM_ERR_ARGUMENT;
    for (int32_t i = 0; i < cfg->n_faults; ++i) {
        const stewart_sim_fault *f = &in->faults[i];
        if (f->kind < STEWART_SIM_FAULT_SCALE || f->kind > STEWART_SIM_FAULT_DRIFT
            || f->n_channels < 0 || f->n_channels > 12 || f->k0 < 0 || f->k1 < f->k0
            || (f->kind == STEWART_SIM_FAULT_FORCE_GAIN && (f->leg < 0 || f->leg > 5))
            || (f->kind == STEWART_SIM_FAULT_DELAY && (!in->history || !(f->value >= 0))))
            return STEWART_SIM_ERR_ARGUMENT;
        for (int32_t c = 0; c < f->n_channels; ++c)
            if (f->channels[c] < 0 || f->channels[c] > 11) return STEWART_SIM_ERR_ARGUMENT;
    }
    return STEWART_SIM_OK;
}

static int32_t controller_setup(stewart_controller *ctrl, const stewart_sim_config *cfg)
{
    if (stewart_controller_init(ctrl, (int32_t)sizeof *ctrl, cfg->mode) != STEWART_OK
        || stewart_controller_set_feedforward(ctrl, cfg->feedforward) != STEWART_OK
        || (cfg->drive != STEWART_DRIVE_STAGE_NONE
            && stewart_controller_set_drive(ctrl, cfg->drive) != STEWART_OK))
        return STEWART_SIM_ERR_CONTROLLER;
    return STEWART_SIM_OK;
}

/* The sensors of sample k: y from the noise-free y_true (12) */
static void sense(const stewart_sim_config *cfg, const stewart_sim_inputs *in, int32_t k,
                  const double y_true[12], double y[12])
{
    const double *noise = in->noise + (size_t)k * 12;
    for (int i = 0; i < 12; ++i) y[i] = y_true[i] + noise[i];
    if (cfg->drive != STEWART_DRIVE_STAGE_NONE) {           /* potentiometers, ADC */
        for (int i = 0; i < 6; ++i)       /* noise[i] / leg_length_std: a standard normal */
            y[i] = stewart_potentiometer_length(y_true[i], noise[i] / cfg->leg_length_std * STEWART_POT_NOISE_STD);
    } else if (cfg->leg_length_quantum > 0) {
        for (int i = 0; i < 6; ++i)
            y[i] = nearbyint(y[i] / cfg->leg_length_quantum) * cfg->leg_length_quantum;
    }
    sensor_faults(cfg, in, k, y, y_true);
}

/* The leg out of [leg_min, leg_max] farthest (the first of equals), or -1 */
static int leg_out_of_range(const stewart_sim_config *cfg, const double s[6])
{
    int worst = -1;
    double lo = s[0], hi = s[0];
    for (int i = 1; i < 6; ++i) {
        if (s[i] < lo) lo = s[i];
        if (s[i] > hi) hi = s[i];
    }
    if (!(lo < cfg->leg_min || hi > cfg->leg_max)) return -1;
    double most = 0.0;
    for (int i = 0; i < 6; ++i) {
        const double below = cfg->leg_min - s[i], above = s[i] - cfg->leg_max;
        const double v = below > above ? below : above;
        if (worst < 0 || v > most) { worst = i; most = v; }
    }
    return worst;
}

int32_t stewart_sim_run(const stewart_sim_config *cfg, const stewart_sim_inputs *in,
                        stewart_sim_outputs *out, void *work, int32_t work_bytes)
{
    int32_t st = check(cfg, in, out, work, work_bytes);
    if (st != STEWART_SIM_OK) return st;
    sim_work *w = work;
    if ((st = controller_setup(&w->ctrl, cfg)) != STEWART_SIM_OK) return st;
    const int driven = cfg->drive != STEWART_DRIVE_STAGE_NONE;
    const double *theta = cfg->parametric ? in->theta : NULL;
    double xi[12], xi_next[12], y_true[12], y[12], forces[6] = {0}, duty[6] = {0}, applied[6],
           duty_applied[6];
    memcpy(xi, in->xi0, sizeof xi);
    out->samples = 0;
    out->stop = STEWART_SIM_COMPLETED;
    out->stop_sample = -1;
    out->stop_leg = -1;
    out->stop_length = 0.0;
    for (int32_t k = 0; k < cfg->n_samples; ++k) {
        const size_t r6 = (size_t)k * 6, r12 = (size_t)k * 12;
        if (measure(w, xi, theta, y_true)) return STEWART_SIM_ERR_PLANT;
        const int leg = leg_out_of_range(cfg, y_true);
        if (leg >= 0) {
            out->stop = STEWART_SIM_STOP_LEG_LIMIT;
            out->stop_sample = k;
            out->stop_leg = leg;
            out->stop_length = y_true[leg];
            return STEWART_SIM_OK;
        }
        sense(cfg, in, k, y_true, y);
        int32_t ages[2];
        reading_ages(cfg, in, k, ages);
        if (stewart_controller_set_measurement_ages(&w->ctrl, ages[0], ages[1]) != STEWART_OK)
            return STEWART_SIM_ERR_CONTROLLER;
        const int32_t status = driven
            ? stewart_controller_step_duty(&w->ctrl, y, in->q_des + r6, in->qd_des + r6,
                                           in->qdd_des + r6, forces, duty)
            : stewart_controller_step(&w->ctrl, y, in->q_des + r6, in->qd_des + r6,
                                      in->qdd_des + r6, forces);
        for (int i = 0; i < 6; ++i) {
            applied[i] = in->force_noise ? forces[i] + in->force_noise[r6 + i] : forces[i];
            duty_applied[i] = duty[i];
        }
        if (driven) actuator_faults(cfg, in, k, duty_applied);
        else actuator_faults(cfg, in, k, applied);
        out->status[k] = status;
        if (out->conditions &&
            stewart_controller_conditions(&w->ctrl, out->conditions + k) != STEWART_OK)
            return STEWART_SIM_ERR_CONTROLLER;
        memcpy(out->xi + r12, xi, sizeof xi);
        if (stewart_controller_estimate(&w->ctrl, out->xi_hat + r12) != STEWART_OK)
            return STEWART_SIM_ERR_CONTROLLER;
        memcpy(out->y + r12, y, sizeof y);
        memcpy(out->forces + r6, forces, sizeof forces);
        if (driven) memcpy(out->duty + r6, duty, sizeof duty);
        out->samples = k + 1;
        if (advance(w, driven, xi, driven ? duty_applied : applied, theta, xi_next))
            return STEWART_SIM_ERR_PLANT;
        memcpy(xi, xi_next, sizeof xi);
        for (int i = 0; i < 12; ++i)
            if (!isfinite(xi[i])) {
                out->stop = STEWART_SIM_STOP_NONFINITE;
                out->stop_sample = k;
                return STEWART_SIM_OK;
            }
    }
    return STEWART_SIM_OK;
}
