/* The Stewart platform's closed loop as an FMI 2.0 co-simulation slave: the
 * plant and the C controller (runtime_c/src/controller/, compiled in).
 *
 * One sample time (FMU_SAMPLE_TIME, s) at a time, as the C loop
 * (runtime_c/src/sim/stewart_sim.c) runs it without noise, faults or drive:
 *   y = stewart_measurement(xi)          (the noise-free sensors; quantized
 *                                         to FMU_LEG_QUANTUM if it is > 0)
 *   refuse if a leg of y is outside [STEWART_MIN_LEG_LENGTH, STEWART_MAX_LEG_LENGTH]
 *   status = stewart_controller_step(y, q_des, qd_des, qdd_des) -> F
 *   xi = stewart_plant_step(xi, F)       (F held over the sample)
 *   refuse if xi is not finite
 * A communication step is a whole number of sample times, the inputs (the
 * reference q_des, qd_des, qdd_des) held over it. Outputs after a step: the
 * state xi at the step's end, and the estimate xi_hat, the forces F of the
 * last sample it ran (those applied over it) and the most severe status of
 * its samples (the lowest nonzero stewart_status, 0 if all were STEWART_OK).
 * Before the first step xi_hat, F and status are 0. Parameters: the initial
 * state (q0, qd0), set before initialization.
 *
 * The value references, names, units and start values are in fmu_config.h and
 * modelDescription.xml, both rendered by modelgen/fmu_closed_loop.py from one
 * list. Memory: one allocation per instance (the callbacks' allocateMemory),
 * which holds the controller; none while stepping. Not thread-safe per
 * instance (FMI 2.0 requires none).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include <stewart/stewart_controller.h>

#include "fmi2Functions.h"
#include "stewart.h"
#include "fmu_config.h"

#define NX 12
#define NF 6
#define NY 12
#define NQ 6

#define MAX2(a, b) ((a) > (b) ? (a) : (b))
#define SZ_ARG MAX2(stewart_plant_step_SZ_ARG, stewart_measurement_SZ_ARG)
#define SZ_RES MAX2(stewart_plant_step_SZ_RES, stewart_measurement_SZ_RES)
#define SZ_IW MAX2(MAX2(stewart_plant_step_SZ_IW, stewart_measurement_SZ_IW), 1)
#define SZ_W MAX2(stewart_plant_step_SZ_W, stewart_measurement_SZ_W)

/* the instance's phase: what the FMI 2.0 state machine allows next */
typedef enum { INSTANTIATED, INITIALIZING, STEPPING, TERMINATED, FAILED } phase;

typedef struct {
    stewart_controller ctrl;            /* first: aligned as the allocation is */
    fmi2CallbackFunctions cb;
    char name[128];
    int logging;
    phase phase;
    double start_time;                  /* s, fmi2SetupExperiment's */
    long long steps;                    /* sample times stepped since the start */
    double time;                        /* s, start_time + steps * FMU_SAMPLE_TIME */
    double real[FMU_N_REAL];            /* every Real variable, by value reference */
    fmi2Integer status;                 /* the Integer output */
    double xi[NX];
    const casadi_real *arg[SZ_ARG];
    casadi_real *res[SZ_RES];
    casadi_int iw[SZ_IW];
    casadi_real w[SZ_W];
} loop;

static const double START[FMU_N_REAL] = FMU_START_VALUES;

static void say(loop *p, fmi2Status status, const char *category, const char *fmt, ...)
{
    char msg[512];
    va_list ap;
    if (!p || !p->cb.logger || (status == fmi2OK && !p->logging)) return;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    p->cb.logger(p->cb.componentEnvironment, p->name, status, category, "%s", msg);
}

static fmi2Status fail(loop *p, const char *fmt, const char *detail)
{
    say(p, fmi2Error, "logStatusError", fmt, detail);
    return fmi2Error;
}

static void initial_state(const loop *p, double xi[NX])
{
    for (int i = 0; i < NX; ++i) xi[i] = p->real[FMU_VR_XI0 + i];
}

/* the outputs before the first step: the state, no estimate, force or status yet */
static void initial_outputs(loop *p, const double xi[NX])
{
    for (int i = 0; i < NX; ++i) {
        p->real[FMU_VR_Q + i] = xi[i];
        p->real[FMU_VR_XI_HAT + i] = 0.0;
    }
    for (int i = 0; i < NF; ++i) p->real[FMU_VR_F + i] = 0.0;
    p->status = 0;
}

/* a new controller in the instance's memory: the default mode, feed-forward on */
static int controller_start(loop *p)
{
    return stewart_controller_init(&p->ctrl, (int32_t)sizeof p->ctrl, STEWART_MODE_DEFAULT)
               == STEWART_OK
           && stewart_controller_set_feedforward(&p->ctrl, 1) == STEWART_OK;
}

static void start_values(loop *p)
{
    memcpy(p->real, START, sizeof p->real);
    p->start_time = 0.0;
    p->steps = 0;
    p->time = 0.0;
    p->phase = INSTANTIATED;
    initial_state(p, p->xi);
    initial_outputs(p, p->xi);
}

/* ---- inquiry -------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    (void)nCategories;
    (void)categories;
    if (!c) return fmi2Error;
    ((loop *)c)->logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

/* ---- creation and destruction ----------------------------------------------- */

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    const char *name = instanceName ? instanceName : "";
    const char *why = NULL;
    if (fmuType != fmi2CoSimulation)
        why = "this FMU is for co-simulation only (fmuType must be fmi2CoSimulation)";
    else if (!fmuGUID || strcmp(fmuGUID, FMU_GUID) != 0)
        why = "the GUID is not this FMU's: its modelDescription.xml and binary differ";
    if (why) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, name, fmi2Error,
                              "logStatusError", "%s", why);
        return NULL;
    }
    loop *p = functions->allocateMemory(1, sizeof *p);
    if (!p) return NULL;
    memset(p, 0, sizeof *p);
    p->cb = *functions;
    snprintf(p->name, sizeof p->name, "%s", name);
    p->logging = loggingOn ? 1 : 0;
    start_values(p);
    return p;
}

void fmi2FreeInstance(fmi2Component c)
{
    loop *p = c;
    if (p) p->cb.freeMemory(p);
}

/* ---- initialization, termination, reset ------------------------------------- */

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    loop *p = c;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!p) return fmi2Error;
    if (p->phase != INSTANTIATED) return fail(p, "%s", "fmi2SetupExperiment after initialization");
    if (!isfinite(startTime)) return fail(p, "%s", "the start time is not finite");
    p->start_time = startTime;
    p->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    loop *p = c;
    if (!p) return fmi2Error;
    if (p->phase != INSTANTIATED) return fail(p, "%s", "fmi2EnterInitializationMode twice");
    p->phase = INITIALIZING;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    loop *p = c;
    if (!p) return fmi2Error;
    if (p->phase != INITIALIZING)
        return fail(p, "%s", "fmi2ExitInitializationMode outside initialization mode");
    if (!controller_start(p)) {
        p->phase = FAILED;
        return fail(p, "%s", "the controller refused its set-up");
    }
    initial_state(p, p->xi);
    initial_outputs(p, p->xi);
    p->phase = STEPPING;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    loop *p = c;
    if (!p) return fmi2Error;
    p->phase = TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    loop *p = c;
    if (!p) return fmi2Error;
    start_values(p);
    return fmi2OK;
}

/* ---- variables ---------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    loop *p = c;
    if (!p || (nvr && (!vr || !value))) return fmi2Error;
    if (p->phase == INITIALIZING) {              /* the outputs of the parameters set so far */
        double xi[NX];
        initial_state(p, xi);
        initial_outputs(p, xi);
    }
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] >= FMU_N_REAL) return fail(p, "%s", "no Real variable has this value reference");
        value[i] = p->real[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    loop *p = c;
    if (!p || (nvr && (!vr || !value))) return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) {
        const fmi2ValueReference r = vr[i];
        if (r >= FMU_N_REAL) return fail(p, "%s", "no Real variable has this value reference");
        if (!isfinite(value[i])) return fail(p, "%s", "a value set is not finite (NaN or inf)");
        const long at = (long)r;
        const int is_input = at >= FMU_VR_REF && at < FMU_VR_REF + 3 * NQ;
        const int is_parameter = at >= FMU_VR_XI0 && at < FMU_VR_XI0 + NX;
        if (is_parameter && p->phase != INSTANTIATED && p->phase != INITIALIZING)
            return fail(p, "%s", "the initial state (q0, qd0) is set before initialization only");
        if (!is_input && !is_parameter) return fail(p, "%s", "an output cannot be set");
        p->real[r] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    loop *p = c;
    if (!p || (nvr && (!vr || !value))) return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] != FMU_VR_STATUS)
            return fail(p, "%s", "no Integer variable has this value reference");
        value[i] = p->status;
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    (void)vr; (void)value;
    return nvr == 0 ? fmi2OK : fail(c, "%s", "this FMU has no Boolean variable");
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    (void)vr; (void)value;
    return nvr == 0 ? fmi2OK : fail(c, "%s", "this FMU has no String variable");
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    (void)vr; (void)value;
    return nvr == 0 ? fmi2OK : fail(c, "%s", "the status is an output: it cannot be set");
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    (void)vr; (void)value;
    return nvr == 0 ? fmi2OK : fail(c, "%s", "this FMU has no Boolean variable");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    (void)vr; (void)value;
    return nvr == 0 ? fmi2OK : fail(c, "%s", "this FMU has no String variable");
}

/* ---- what this FMU does not do (canGetAndSetFMUstate, providesDirectionalDerivative:
 * false in its model description) ---------------------------------------------- */

static fmi2Status unsupported(fmi2Component c, const char *what)
{
    return c ? fail(c, "%s is not supported by this FMU", what) : fmi2Error;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s)
{ (void)s; return unsupported(c, "fmi2GetFMUstate"); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s)
{ (void)s; return unsupported(c, "fmi2SetFMUstate"); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s)
{ (void)s; return unsupported(c, "fmi2FreeFMUstate"); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size)
{ (void)s; (void)size; return unsupported(c, "fmi2SerializedFMUstateSize"); }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size)
{ (void)s; (void)b; (void)size; return unsupported(c, "fmi2SerializeFMUstate"); }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size,
                                   fmi2FMUstate *s)
{ (void)b; (void)size; (void)s; return unsupported(c, "fmi2DeSerializeFMUstate"); }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                        size_t nu, const fmi2ValueReference k[], size_t nk,
                                        const fmi2Real dk[], fmi2Real du[])
{
    (void)u; (void)nu; (void)k; (void)nk; (void)dk; (void)du;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives (the forces are held over a step)");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}
fmi2Status fmi2CancelStep(fmi2Component c)
{ return unsupported(c, "fmi2CancelStep (fmi2DoStep never returns fmi2Pending)"); }

/* ---- stepping ------------------------------------------------------------------ */

/* One sample of the closed loop (see the top of this file); 0, or -1 with the
 * phase FAILED and the reason logged. *worst: the most severe status so far. */
static int sample(loop *p, fmi2Integer *worst)
{
    const double *ref = p->real + FMU_VR_REF;            /* q_des, qd_des, qdd_des */
    double y[NY], forces[NF], next[NX];
    p->arg[0] = p->xi;
    p->res[0] = y;
    if (stewart_measurement(p->arg, p->res, p->iw, p->w, 0) != 0) {
        p->phase = FAILED;
        say(p, fmi2Error, "logStatusError", "the sensors failed at t = %.17g s", p->time);
        return -1;
    }
    for (int i = 0; i < NF; ++i) {
        if (y[i] < STEWART_MIN_LEG_LENGTH || y[i] > STEWART_MAX_LEG_LENGTH) {
            p->phase = FAILED;
            say(p, fmi2Error, "logStatusError",
                "leg %d is %.5f m long at t = %.17g s, outside [%g, %g] m", i + 1, y[i],
                p->time, STEWART_MIN_LEG_LENGTH, STEWART_MAX_LEG_LENGTH);
            return -1;
        }
    }
    if (FMU_LEG_QUANTUM > 0)
        for (int i = 0; i < NF; ++i) y[i] = nearbyint(y[i] / FMU_LEG_QUANTUM) * FMU_LEG_QUANTUM;
    if (stewart_controller_set_measurement_ages(&p->ctrl, 0, 0) != STEWART_OK) {
        p->phase = FAILED;
        say(p, fmi2Error, "logStatusError", "the controller refused the readings' ages");
        return -1;
    }
    const stewart_status status = stewart_controller_step(&p->ctrl, y, ref, ref + NQ,
                                                          ref + 2 * NQ, forces);
    if (status != STEWART_OK && (*worst == 0 || (fmi2Integer)status < *worst))
        *worst = (fmi2Integer)status;
    if (stewart_controller_estimate(&p->ctrl, p->real + FMU_VR_XI_HAT) != STEWART_OK) {
        p->phase = FAILED;
        say(p, fmi2Error, "logStatusError", "the controller's estimate cannot be read");
        return -1;
    }
    for (int i = 0; i < NF; ++i) p->real[FMU_VR_F + i] = forces[i];
    p->arg[0] = p->xi;
    p->arg[1] = forces;
    p->res[0] = next;
    int ok = stewart_plant_step(p->arg, p->res, p->iw, p->w, 0) == 0;
    for (int i = 0; ok && i < NX; ++i) ok = isfinite(next[i]);
    if (!ok) {
        p->phase = FAILED;
        say(p, fmi2Error, "logStatusError",
            "the plant's state is not finite after t = %.17g s", p->time);
        return -1;
    }
    memcpy(p->xi, next, sizeof next);
    /* the clock counts samples (no running sum of dt to drift) */
    p->steps += 1;
    p->time = p->start_time + (double)p->steps * FMU_SAMPLE_TIME;
    return 0;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    loop *p = c;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!p) return fmi2Error;
    if (p->phase != STEPPING)
        return fail(p, "%s", p->phase == FAILED ? "the closed loop failed in an earlier step"
                                                  : "fmi2DoStep outside the stepping phase");
    const double dt = FMU_SAMPLE_TIME;
    const double h = communicationStepSize;
    const double n_real = h / dt;
    const double n = floor(n_real + 0.5);
    if (!(n >= 1.0) || fabs(n_real - n) > 1e-6 || n > 1e9) {
        say(p, fmi2Error, "logStatusError",
            "the communication step %.17g s is not a whole number (>= 1) of the "
            "controller's sample time %.17g s", h, dt);
        return fmi2Error;
    }
    if (fabs(currentCommunicationPoint - p->time) > 1e-6 * dt + 1e-9 * fabs(p->time)) {
        say(p, fmi2Error, "logStatusError",
            "the communication point %.17g s is not the FMU's time %.17g s",
            currentCommunicationPoint, p->time);
        return fmi2Error;
    }
    fmi2Integer worst = 0;
    for (long k = 0; k < (long)n; ++k)
        if (sample(p, &worst) != 0) return fmi2Error;
    for (int i = 0; i < NX; ++i) p->real[FMU_VR_Q + i] = p->xi[i];
    p->status = worst;
    return fmi2OK;
}

/* ---- status ------------------------------------------------------------------ */

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{ (void)s; (void)value; return unsupported(c, "fmi2GetStatus"); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    loop *p = c;
    if (!p || !value) return fmi2Error;
    if (s != fmi2LastSuccessfulTime) return unsupported(c, "this fmi2GetRealStatus kind");
    *value = p->time;
    return fmi2OK;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{ (void)s; (void)value; return unsupported(c, "fmi2GetIntegerStatus"); }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{ (void)s; (void)value; return unsupported(c, "fmi2GetBooleanStatus"); }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{ (void)s; (void)value; return unsupported(c, "fmi2GetStringStatus"); }
