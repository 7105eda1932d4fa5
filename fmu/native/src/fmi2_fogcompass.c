/*
 * fmi2_fogcompass: FMI 2.0 co-simulation functions of a native fogcompass FMU.
 *
 * Everything here is independent of the physics: the variable table (fc_vars.h, generated from
 * fogcompass.fmu.contract), the call-order state machine, get/set with the rules of the
 * causality and variability of each variable, the declared ranges and allowed strings checked at
 * fmi2ExitInitializationMode, logging through the host's callback (errors and warnings always,
 * the rest when debug logging is on), and the FMU state: a versioned, length- and CRC-checked
 * binary image (no pointers), so fmi2DeSerializeFMUstate of any byte string either restores a
 * state this FMU wrote or returns fmi2Error naming the problem.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fc_fmi.h"
#include "fc_tables.h"
#include "fc_vars.h"

#define FC_STATE_MAGIC "FCST"
/* 2: the Gyrocompass carries its forward covariances (no gain history); 3: and the indexed filter's state */
#define FC_STATE_VERSION 5u /* 4: the platform inputs gained the IMU acceleration; 5: the increments (FogImu) and the swaying/auto methods */
#define FC_MAX_STRING 4096

static const char *const phase_names[] = {"instantiated", "initialization mode", "step mode", "terminated", "error"};

/* --- memory and logging -------------------------------------------------------------------- */
void *fc_alloc(fc_inst *in, size_t bytes)
{
    if (bytes == 0)
        bytes = 1;
    return in->cb.allocateMemory ? in->cb.allocateMemory(1, bytes) : calloc(1, bytes);
}

void *fc_model_new(fc_inst *in, size_t bytes)
{
    fc_model_free(in);
    in->model = fc_alloc(in, bytes);
    if (!in->model) {
        fc_log(in, fmi2Error, "out of memory for the model state (%lu bytes)", (unsigned long)bytes);
        return NULL;
    }
    memset(in->model, 0, bytes); /* allocateMemory is calloc-like; a host that is not gets zeroes too */
    return in->model;
}

void fc_free(fc_inst *in, void *p)
{
    if (!p)
        return;
    if (in->cb.freeMemory)
        in->cb.freeMemory(p);
    else
        free(p);
}

void fc_log(fc_inst *in, fmi2Status status, const char *fmt, ...)
{
    va_list ap;
    const char *category = status == fmi2Error ? "logStatusError"
                         : status == fmi2Warning ? "logStatusWarning"
                         : status == fmi2Fatal ? "logStatusFatal" : "logAll";
    char escaped[4 * sizeof(in->msg)];
    size_t i, j;
    if (status == fmi2OK && !in->logging)
        return;
    va_start(ap, fmt);
    vsnprintf(in->msg, sizeof(in->msg), fmt, ap);
    va_end(ap);
    /* the message goes out as the format string itself (hosts such as fmpy do not apply printf),
       with every '%' doubled for the hosts that do, and every byte outside printable ASCII (a string
       from a damaged state, say) written as \xNN, so the host always gets valid text */
    for (i = 0, j = 0; in->msg[i] && j + 5 < sizeof(escaped); ++i) {
        unsigned char ch = (unsigned char)in->msg[i];
        if (ch < 0x20 || ch > 0x7e) {
            static const char hex[] = "0123456789abcdef";
            escaped[j++] = '\\';
            escaped[j++] = 'x';
            escaped[j++] = hex[ch >> 4];
            escaped[j++] = hex[ch & 15];
            continue;
        }
        escaped[j++] = (char)ch;
        if (ch == '%')
            escaped[j++] = '%';
    }
    escaped[j] = 0;
    if (in->cb.logger)
        in->cb.logger(in->cb.componentEnvironment, in->name, status, category, escaped);
}

const char *fc_fmt_value(const fc_inst *in, int vr, char *buf, size_t len)
{
    const fc_var *v = &fc_vars[vr];
    if (v->type == FC_REAL) {
        double x = in->r[vr];
        if (isnan(x))
            snprintf(buf, len, "nan");
        else
            snprintf(buf, len, "%g", x);
    } else if (v->type == FC_INTEGER) {
        snprintf(buf, len, "%d", in->iv[vr]);
    } else if (v->type == FC_BOOLEAN) {
        snprintf(buf, len, "%s", in->iv[vr] ? "true" : "false");
    } else {
        snprintf(buf, len, "'%s'", in->s[vr] ? in->s[vr] : "");
    }
    return buf;
}

static char *dup_string(fc_inst *in, const char *s)
{
    size_t n = strlen(s);
    char *p = (char *)fc_alloc(in, n + 1);
    if (p)
        memcpy(p, s, n + 1);
    return p;
}

static void set_start_values(fc_inst *in)
{
    int vr;
    for (vr = 0; vr < FC_NVARS; ++vr) {
        const fc_var *v = &fc_vars[vr];
        if (v->type == FC_REAL)
            in->r[vr] = v->start_real;
        else if (v->type == FC_STRING) {
            fc_free(in, in->s[vr]);
            in->s[vr] = dup_string(in, v->start_string);
        } else
            in->iv[vr] = v->start_int;
    }
}

/* --- instantiation ------------------------------------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    fc_inst tmp, *in;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->logger)
        return NULL;
    memset(&tmp, 0, sizeof(tmp));
    tmp.cb = *functions;
    tmp.name = (char *)(instanceName ? instanceName : "");
    if (!instanceName || !instanceName[0]) {
        fc_log(&tmp, fmi2Error, "fmi2Instantiate: the instance name is empty");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        fc_log(&tmp, fmi2Error, "fmi2Instantiate: %s supports co-simulation only", FC_MODEL_IDENTIFIER);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, FC_GUID) != 0) {
        fc_log(&tmp, fmi2Error, "fmi2Instantiate: GUID %s does not match this binary's %s (rebuild the FMU)",
               fmuGUID ? fmuGUID : "(null)", FC_GUID);
        return NULL;
    }
    in = (fc_inst *)fc_alloc(&tmp, sizeof(fc_inst));
    if (!in)
        return NULL;
    memset(in, 0, sizeof(*in));
    in->cb = *functions;
    in->name = dup_string(in, instanceName);
    in->r = (double *)fc_alloc(in, sizeof(double) * FC_NVARS);
    in->iv = (int *)fc_alloc(in, sizeof(int) * FC_NVARS);
    in->s = (char **)fc_alloc(in, sizeof(char *) * FC_NVARS);
    if (!in->name || !in->r || !in->iv || !in->s) {
        fc_log(&tmp, fmi2Error, "fmi2Instantiate: out of memory");
        fc_free(in, in->name);
        fc_free(in, in->r);
        fc_free(in, in->iv);
        fc_free(in, in->s);
        fc_free(in, in);
        return NULL;
    }
    memset(in->s, 0, sizeof(char *) * FC_NVARS);
    in->logging = loggingOn ? 1 : 0;
    in->phase = FC_INSTANTIATED;
    set_start_values(in);
    return in;
}

void fmi2FreeInstance(fmi2Component c)
{
    fc_inst *in = (fc_inst *)c;
    int vr;
    if (!in)
        return;
    fc_model_free(in);
    for (vr = 0; vr < FC_NVARS; ++vr)
        fc_free(in, in->s[vr]);
    fc_free(in, in->s);
    fc_free(in, in->r);
    fc_free(in, in->iv);
    fc_free(in, in->name);
    fc_free(in, in);
}

static int in_phase(fc_inst *in, const char *fn, int mask)
{
    if (!in)
        return 0;
    if (mask & (1 << in->phase))
        return 1;
    fc_log(in, fmi2Error, "%s is not allowed in %s", fn, phase_names[in->phase]);
    return 0;
}

#define P(x) (1 << (x))

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    fc_inst *in = (fc_inst *)c;
    (void)nCategories;
    (void)categories;
    if (!in)
        return fmi2Error;
    in->logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    fc_inst *in = (fc_inst *)c;
    (void)toleranceDefined;
    (void)tolerance;
    if (!in_phase(in, "fmi2SetupExperiment", P(FC_INSTANTIATED)))
        return fmi2Error;
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        fc_log(in, fmi2Error, "fmi2SetupExperiment: start time %g / stop time %g are not a valid interval",
               startTime, stopTime);
        return fmi2Error;
    }
    in->t0 = startTime;
    in->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    fc_inst *in = (fc_inst *)c;
    if (!in_phase(in, "fmi2EnterInitializationMode", P(FC_INSTANTIATED)))
        return fmi2Error;
    in->phase = FC_INIT_MODE;
    return fmi2OK;
}

/* the declared ranges and allowed strings of fogcompass.fmu.contract.check_parameters */
static int declared_check(fc_inst *in, int log)
{
    int vr;
    char buf[FC_MAX_STRING + 8], lo[40], hi[40];
    for (vr = 0; vr < FC_NVARS; ++vr) {
        const fc_var *v = &fc_vars[vr];
        if (v->causality != FC_PARAMETER)
            continue;
        if (v->type == FC_REAL && !isfinite(in->r[vr])) {
            if (log)
                fc_log(in, fmi2Error, "%s = %s is not finite", v->name, fc_fmt_value(in, vr, buf, sizeof(buf)));
            return 0;
        }
        if ((v->type == FC_REAL || v->type == FC_INTEGER) && (v->has_min || v->has_max)) {
            double x = v->type == FC_REAL ? in->r[vr] : (double)in->iv[vr];
            if ((v->has_min && x < v->min) || (v->has_max && x > v->max)) {
                if (v->has_min)
                    snprintf(lo, sizeof(lo), v->type == FC_INTEGER ? "%.0f" : "%g", v->min);
                else
                    snprintf(lo, sizeof(lo), "-inf");
                if (v->has_max)
                    snprintf(hi, sizeof(hi), v->type == FC_INTEGER ? "%.0f" : "%g", v->max);
                else
                    snprintf(hi, sizeof(hi), "inf");
                if (log)
                    fc_log(in, fmi2Error, "%s = %s is outside %s..%s", v->name,
                           fc_fmt_value(in, vr, buf, sizeof(buf)), lo, hi);
                return 0;
            }
        }
        if (v->type == FC_STRING && v->choices) {
            const char *const *ch;
            size_t used;
            int found = 0;
            for (ch = v->choices; *ch; ++ch)
                if (strcmp(*ch, in->s[vr]) == 0)
                    found = 1;
            if (!found) {
                char list[512];
                list[0] = 0;
                used = 0;
                for (ch = v->choices; *ch; ++ch) {
                    int k = snprintf(list + used, sizeof(list) - used, "%s%s", ch == v->choices ? "" : ", ", *ch);
                    if (k < 0 || (size_t)k >= sizeof(list) - used)
                        break;
                    used += (size_t)k;
                }
                if (log)
                    fc_log(in, fmi2Error, "%s = %s is not one of %s", v->name,
                           fc_fmt_value(in, vr, buf, sizeof(buf)), list);
                return 0;
            }
        }
    }
    return 1;
}

static int check_declared(fc_inst *in) { return declared_check(in, 1); }

int fc_declared_ok(fc_inst *in) { return declared_check(in, 0); }

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    fc_inst *in = (fc_inst *)c;
    fmi2Status st;
    if (!in_phase(in, "fmi2ExitInitializationMode", P(FC_INIT_MODE)))
        return fmi2Error;
    if (!check_declared(in)) {
        in->phase = FC_ERROR;
        return fmi2Error;
    }
    st = fc_model_exit_init(in);
    if (st > fmi2Warning) {
        in->phase = FC_ERROR;
        return st;
    }
    in->phase = FC_STEP_MODE;
    return st;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    fc_inst *in = (fc_inst *)c;
    if (!in_phase(in, "fmi2Terminate", P(FC_STEP_MODE) | P(FC_INIT_MODE)))
        return fmi2Error;
    in->phase = FC_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    fc_inst *in = (fc_inst *)c;
    if (!in)
        return fmi2Error;
    fc_model_free(in);
    set_start_values(in);
    in->phase = FC_INSTANTIATED;
    in->t0 = in->time = 0.0;
    return fmi2OK;
}

/* --- get / set ------------------------------------------------------------------------------ */
static int check_vr(fc_inst *in, const char *fn, fmi2ValueReference vr, int type)
{
    if (vr >= FC_NVARS || fc_vars[vr].type != type) {
        fc_log(in, fmi2Error, "%s: value reference %u is not a variable of this type", fn, (unsigned)vr);
        return 0;
    }
    return 1;
}

static int settable(fc_inst *in, const char *fn, fmi2ValueReference vr)
{
    const fc_var *v = &fc_vars[vr];
    if (v->causality == FC_INPUT)
        return 1;
    if (in->phase == FC_INSTANTIATED || in->phase == FC_INIT_MODE) {
        if (v->causality == FC_PARAMETER || v->initial_exact)
            return 1;
        fc_log(in, fmi2Error, "%s: %s is an output computed by the FMU and cannot be set", fn, v->name);
        return 0;
    }
    fc_log(in, fmi2Error, "%s: %s is a fixed %s and cannot be set after initialisation (in %s)", fn, v->name,
           v->causality == FC_PARAMETER ? "parameter" : "start value", phase_names[in->phase]);
    return 0;
}

#define GET_ALLOWED (P(FC_INSTANTIATED) | P(FC_INIT_MODE) | P(FC_STEP_MODE) | P(FC_TERMINATED) | P(FC_ERROR))
#define SET_ALLOWED (P(FC_INSTANTIATED) | P(FC_INIT_MODE) | P(FC_STEP_MODE))

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    fc_inst *in = (fc_inst *)c;
    size_t i;
    if (!in_phase(in, "fmi2GetReal", GET_ALLOWED))
        return fmi2Error;
    if (in->phase == FC_INIT_MODE)
        fc_model_init_outputs(in);
    for (i = 0; i < nvr; ++i) {
        if (!check_vr(in, "fmi2GetReal", vr[i], FC_REAL))
            return fmi2Error;
        value[i] = in->r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    fc_inst *in = (fc_inst *)c;
    size_t i;
    if (!in_phase(in, "fmi2GetInteger", GET_ALLOWED))
        return fmi2Error;
    if (in->phase == FC_INIT_MODE)
        fc_model_init_outputs(in);
    for (i = 0; i < nvr; ++i) {
        if (!check_vr(in, "fmi2GetInteger", vr[i], FC_INTEGER))
            return fmi2Error;
        value[i] = in->iv[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    fc_inst *in = (fc_inst *)c;
    size_t i;
    if (!in_phase(in, "fmi2GetBoolean", GET_ALLOWED))
        return fmi2Error;
    if (in->phase == FC_INIT_MODE)
        fc_model_init_outputs(in);
    for (i = 0; i < nvr; ++i) {
        if (!check_vr(in, "fmi2GetBoolean", vr[i], FC_BOOLEAN))
            return fmi2Error;
        value[i] = in->iv[vr[i]] ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    fc_inst *in = (fc_inst *)c;
    size_t i;
    if (!in_phase(in, "fmi2GetString", GET_ALLOWED))
        return fmi2Error;
    if (in->phase == FC_INIT_MODE)
        fc_model_init_outputs(in);
    for (i = 0; i < nvr; ++i) {
        if (!check_vr(in, "fmi2GetString", vr[i], FC_STRING))
            return fmi2Error;
        value[i] = in->s[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    fc_inst *in = (fc_inst *)c;
    size_t i;
    if (!in_phase(in, "fmi2SetReal", SET_ALLOWED))
        return fmi2Error;
    for (i = 0; i < nvr; ++i)
        if (!check_vr(in, "fmi2SetReal", vr[i], FC_REAL) || !settable(in, "fmi2SetReal", vr[i]))
            return fmi2Error;
    for (i = 0; i < nvr; ++i) {
        in->r[vr[i]] = value[i];
        if (fc_vars[vr[i]].sets >= 0) /* e.g. the Platform's heading0_deg: the start value of heading_deg */
            in->r[fc_vars[vr[i]].sets] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    fc_inst *in = (fc_inst *)c;
    size_t i;
    if (!in_phase(in, "fmi2SetInteger", SET_ALLOWED))
        return fmi2Error;
    for (i = 0; i < nvr; ++i)
        if (!check_vr(in, "fmi2SetInteger", vr[i], FC_INTEGER) || !settable(in, "fmi2SetInteger", vr[i]))
            return fmi2Error;
    for (i = 0; i < nvr; ++i)
        in->iv[vr[i]] = value[i];
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    fc_inst *in = (fc_inst *)c;
    size_t i;
    if (!in_phase(in, "fmi2SetBoolean", SET_ALLOWED))
        return fmi2Error;
    for (i = 0; i < nvr; ++i)
        if (!check_vr(in, "fmi2SetBoolean", vr[i], FC_BOOLEAN) || !settable(in, "fmi2SetBoolean", vr[i]))
            return fmi2Error;
    for (i = 0; i < nvr; ++i)
        in->iv[vr[i]] = value[i] ? 1 : 0;
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    fc_inst *in = (fc_inst *)c;
    size_t i;
    if (!in_phase(in, "fmi2SetString", SET_ALLOWED))
        return fmi2Error;
    for (i = 0; i < nvr; ++i) {
        if (!check_vr(in, "fmi2SetString", vr[i], FC_STRING) || !settable(in, "fmi2SetString", vr[i]))
            return fmi2Error;
        if (!value[i] || strlen(value[i]) > FC_MAX_STRING) {
            fc_log(in, fmi2Error, "fmi2SetString: %s must be a string of at most %d bytes", fc_vars[vr[i]].name,
                   FC_MAX_STRING);
            return fmi2Error;
        }
    }
    for (i = 0; i < nvr; ++i) {
        char *copy = dup_string(in, value[i]);
        if (!copy) {
            fc_log(in, fmi2Error, "fmi2SetString: out of memory");
            return fmi2Error;
        }
        fc_free(in, in->s[vr[i]]);
        in->s[vr[i]] = copy;
    }
    return fmi2OK;
}

/* --- stepping -------------------------------------------------------------------------------- */
/* the declared ranges of the inputs (samples_in_step >= 0), as SlaveBase.do_step checks them */
static int check_inputs(fc_inst *in, double t)
{
    int vr;
    char buf[FC_MAX_STRING + 8];
    for (vr = 0; vr < FC_NVARS; ++vr) {
        const fc_var *v = &fc_vars[vr];
        double x;
        if (v->causality != FC_INPUT || !(v->type == FC_REAL || v->type == FC_INTEGER) || !(v->has_min || v->has_max))
            continue;
        x = v->type == FC_REAL ? in->r[vr] : (double)in->iv[vr];
        if ((v->has_min && x < v->min) || (v->has_max && x > v->max)) {
            fc_log(in, fmi2Error, "input %s = %s at t = %g s is outside %.17g..%.17g", v->name,
                   fc_fmt_value(in, vr, buf, sizeof(buf)), t, v->has_min ? v->min : -HUGE_VAL,
                   v->has_max ? v->max : HUGE_VAL);
            return 0;
        }
    }
    return 1;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    fc_inst *in = (fc_inst *)c;
    fmi2Status st;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!in)
        return fmi2Error;
    if (in->phase != FC_STEP_MODE) {
        fc_log(in, fmi2Error, "fmi2DoStep is not allowed in %s%s", phase_names[in->phase],
               in->phase < FC_STEP_MODE ? ": call fmi2EnterInitializationMode and fmi2ExitInitializationMode first"
                                         : "");
        return fmi2Error;
    }
    if (!(communicationStepSize >= 0) || !isfinite(communicationStepSize) || !isfinite(currentCommunicationPoint)) {
        fc_log(in, fmi2Error, "fmi2DoStep: communication step %g s at t = %g s must be finite and >= 0",
               communicationStepSize, currentCommunicationPoint);
        return fmi2Error;
    }
    if (!check_inputs(in, currentCommunicationPoint))
        return fmi2Error;
    st = fc_model_do_step(in, currentCommunicationPoint, communicationStepSize);
    if (st <= fmi2Warning)
        in->time = currentCommunicationPoint + communicationStepSize;
    return st;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    fc_inst *in = (fc_inst *)c;
    if (in)
        fc_log(in, fmi2Error, "fmi2CancelStep: steps are never asynchronous here");
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    fc_inst *in = (fc_inst *)c;
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    if (in)
        fc_log(in, fmi2Error, "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs = false)");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    fc_inst *in = (fc_inst *)c;
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    if (in)
        fc_log(in, fmi2Error, "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder = 0)");
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    fc_inst *in = (fc_inst *)c;
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    if (in)
        fc_log(in, fmi2Error, "fmi2GetDirectionalDerivative: not supported (providesDirectionalDerivative = false)");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    fc_inst *in = (fc_inst *)c;
    (void)s;
    (void)value;
    if (in)
        fc_log(in, fmi2Error, "fmi2GetStatus: no asynchronous steps, nothing to report");
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    fc_inst *in = (fc_inst *)c;
    if (!in)
        return fmi2Error;
    if (s == fmi2LastSuccessfulTime) {
        *value = in->time;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)c;
    (void)s;
    (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    fc_inst *in = (fc_inst *)c;
    if (!in)
        return fmi2Error;
    if (s == fmi2Terminated) {
        *value = fmi2False;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)c;
    (void)s;
    (void)value;
    return fmi2Discard;
}

/* --- FMU state: a serialised image ----------------------------------------------------------- */
static void w_bytes(fc_writer *w, const void *p, size_t n)
{
    if (w->failed)
        return;
    if (w->size + n > w->cap) {
        size_t cap = w->cap ? w->cap : 4096;
        unsigned char *d;
        while (cap < w->size + n)
            cap *= 2;
        d = (unsigned char *)(w->cb->allocateMemory ? w->cb->allocateMemory(1, cap) : calloc(1, cap));
        if (!d) {
            w->failed = 1;
            return;
        }
        if (w->data) {
            memcpy(d, w->data, w->size);
            if (w->cb->freeMemory)
                w->cb->freeMemory(w->data);
            else
                free(w->data);
        }
        w->data = d;
        w->cap = cap;
    }
    memcpy(w->data + w->size, p, n);
    w->size += n;
}

void fc_w_u64(fc_writer *w, uint64_t v)
{
    unsigned char b[8];
    int i;
    for (i = 0; i < 8; ++i)
        b[i] = (unsigned char)(v >> (8 * i));
    w_bytes(w, b, 8);
}

void fc_w_i64(fc_writer *w, int64_t v) { fc_w_u64(w, (uint64_t)v); }

void fc_w_f64(fc_writer *w, double v)
{
    uint64_t u;
    memcpy(&u, &v, 8);
    fc_w_u64(w, u);
}

void fc_w_f64s(fc_writer *w, const double *v, size_t n)
{
    size_t i;
    for (i = 0; i < n; ++i)
        fc_w_f64(w, v[i]);
}

void fc_r_fail(fc_reader *r, const char *what)
{
    if (!r->failed) {
        r->failed = 1;
        snprintf(r->why, sizeof(r->why), "%s", what);
    }
}

uint64_t fc_r_u64(fc_reader *r)
{
    uint64_t v = 0;
    int i;
    if (r->failed)
        return 0;
    if (r->size - r->pos < 8) {
        fc_r_fail(r, "the image ends early");
        return 0;
    }
    for (i = 0; i < 8; ++i)
        v |= (uint64_t)r->data[r->pos + i] << (8 * i);
    r->pos += 8;
    return v;
}

int64_t fc_r_i64(fc_reader *r) { return (int64_t)fc_r_u64(r); }

int64_t fc_r_i64_range(fc_reader *r, int64_t lo, int64_t hi, const char *what)
{
    int64_t v = fc_r_i64(r);
    if (!r->failed && (v < lo || v > hi)) {
        char buf[160];
        snprintf(buf, sizeof(buf), "%s = %lld is outside %lld..%lld", what, (long long)v, (long long)lo,
                 (long long)hi);
        fc_r_fail(r, buf);
        return lo;
    }
    return v;
}

double fc_r_f64(fc_reader *r)
{
    uint64_t u = fc_r_u64(r);
    double v;
    memcpy(&v, &u, 8);
    return v;
}

void fc_r_f64s(fc_reader *r, double *v, size_t n)
{
    size_t i;
    if (r->failed || (r->size - r->pos) / 8 < n) {
        fc_r_fail(r, "the image ends early");
        return;
    }
    for (i = 0; i < n; ++i)
        v[i] = fc_r_f64(r);
}

static uint32_t crc32_of(const unsigned char *p, size_t n)
{
    uint32_t c = 0xFFFFFFFFu;
    size_t i;
    for (i = 0; i < n; ++i)
        c = fc_crc32_table[(c ^ p[i]) & 0xFFu] ^ (c >> 8);
    return c ^ 0xFFFFFFFFu;
}

/* an FMU state; tag (not a canonical address, so never a pointer's value) marks a live one of ours */
#define FC_BLOB_TAG UINT64_C(0xFC57A7E0B10B5EED)
typedef struct {
    uint64_t tag;
    size_t size;
    unsigned char *data;
} fc_blob;

/* p as one of our states, or NULL (p NULL or something else) */
static fc_blob *as_blob(const void *p)
{
    fc_blob *b = (fc_blob *)p;
    return b && b->tag == FC_BLOB_TAG ? b : NULL;
}

static void free_blob(fc_inst *in, fc_blob *b)
{
    b->tag = 0;
    fc_free(in, b->data);
    fc_free(in, b);
}

/* image: magic, version, identifier, length, variables, phase, times, model section, CRC-32 */
static int serialize(fc_inst *in, fc_writer *w)
{
    int vr;
    uint32_t crc;
    size_t n_id = strlen(FC_MODEL_IDENTIFIER);
    unsigned char b4[4];
    w_bytes(w, FC_STATE_MAGIC, 4);
    fc_w_u64(w, FC_STATE_VERSION);
    fc_w_u64(w, (uint64_t)n_id);
    w_bytes(w, FC_MODEL_IDENTIFIER, n_id);
    fc_w_u64(w, 0); /* total length, patched below */
    fc_w_u64(w, FC_NVARS);
    for (vr = 0; vr < FC_NVARS; ++vr) {
        const fc_var *v = &fc_vars[vr];
        if (v->type == FC_REAL)
            fc_w_f64(w, in->r[vr]);
        else if (v->type == FC_STRING) {
            size_t n = strlen(in->s[vr]);
            fc_w_u64(w, (uint64_t)n);
            w_bytes(w, in->s[vr], n);
        } else
            fc_w_i64(w, in->iv[vr]);
    }
    fc_w_u64(w, (uint64_t)in->phase);
    fc_w_f64(w, in->t0);
    fc_w_f64(w, in->time);
    if (in->phase == FC_STEP_MODE || in->phase == FC_TERMINATED)
        fc_model_write_state(in, w);
    if (w->failed)
        return -1;
    {
        size_t pos = 4 + 8 + 8 + n_id, total = w->size + 4;
        int i;
        for (i = 0; i < 8; ++i)
            w->data[pos + i] = (unsigned char)((uint64_t)total >> (8 * i));
    }
    crc = crc32_of(w->data, w->size);
    b4[0] = (unsigned char)crc;
    b4[1] = (unsigned char)(crc >> 8);
    b4[2] = (unsigned char)(crc >> 16);
    b4[3] = (unsigned char)(crc >> 24);
    w_bytes(w, b4, 4);
    return w->failed ? -1 : 0;
}

static fmi2Status deserialize(fc_inst *in, const unsigned char *data, size_t size, const char *fn)
{
    fc_reader rd;
    uint64_t version, n_id, total, nvars, phase;
    uint32_t crc;
    int vr;
    char **strings;
    memset(&rd, 0, sizeof(rd));
    rd.data = data;
    rd.size = size;
    if (!data || size < 4 + 8 * 4 + 4 || memcmp(data, FC_STATE_MAGIC, 4) != 0) {
        fc_log(in, fmi2Error, "%s: not a fogcompass FMU state (%lu bytes, no 'FCST' header)", fn, (unsigned long)size);
        return fmi2Error;
    }
    rd.pos = 4;
    version = fc_r_u64(&rd);
    if (version != FC_STATE_VERSION) {
        fc_log(in, fmi2Error, "%s: FMU state format version %llu, this FMU reads version %u", fn,
               (unsigned long long)version, FC_STATE_VERSION);
        return fmi2Error;
    }
    n_id = fc_r_u64(&rd);
    if (n_id != strlen(FC_MODEL_IDENTIFIER) || rd.size - rd.pos < n_id ||
        memcmp(data + rd.pos, FC_MODEL_IDENTIFIER, (size_t)n_id) != 0) {
        fc_log(in, fmi2Error, "%s: the state was not written by a %s FMU", fn, FC_MODEL_IDENTIFIER);
        return fmi2Error;
    }
    rd.pos += (size_t)n_id;
    total = fc_r_u64(&rd);
    if (total != size) {
        fc_log(in, fmi2Error, "%s: the state says %llu bytes, %lu were given (cut or padded)", fn,
               (unsigned long long)total, (unsigned long)size);
        return fmi2Error;
    }
    crc = (uint32_t)data[size - 4] | ((uint32_t)data[size - 3] << 8) | ((uint32_t)data[size - 2] << 16) |
          ((uint32_t)data[size - 1] << 24);
    if (crc != crc32_of(data, size - 4)) {
        fc_log(in, fmi2Error, "%s: the state's CRC-32 does not match (corrupted bytes)", fn);
        return fmi2Error;
    }
    rd.size = size - 4;
    nvars = fc_r_u64(&rd);
    if (nvars != FC_NVARS) {
        fc_log(in, fmi2Error, "%s: the state has %llu variables, this FMU %d", fn, (unsigned long long)nvars, FC_NVARS);
        return fmi2Error;
    }
    /* parse into scratch copies first: the instance changes only when the whole image is valid */
    strings = (char **)fc_alloc(in, sizeof(char *) * FC_NVARS);
    if (!strings) {
        fc_log(in, fmi2Error, "%s: out of memory", fn);
        return fmi2Error;
    }
    memset(strings, 0, sizeof(char *) * FC_NVARS);
    {
        double *r_new = (double *)fc_alloc(in, sizeof(double) * FC_NVARS);
        int *i_new = (int *)fc_alloc(in, sizeof(int) * FC_NVARS);
        double *r_old = in->r;
        int *i_old = in->iv;
        char **s_old = in->s;
        void *model_old = in->model;
        int phase_old = in->phase;
        double t0_old = in->t0, time_old = in->time;
        if (!r_new || !i_new) {
            fc_free(in, r_new);
            fc_free(in, i_new);
            fc_free(in, strings);
            fc_log(in, fmi2Error, "%s: out of memory", fn);
            return fmi2Error;
        }
        for (vr = 0; vr < FC_NVARS && !rd.failed; ++vr) {
            const fc_var *v = &fc_vars[vr];
            if (v->type == FC_REAL)
                r_new[vr] = fc_r_f64(&rd);
            else if (v->type == FC_STRING) {
                uint64_t n = fc_r_u64(&rd);
                if (rd.failed || n > FC_MAX_STRING || rd.size - rd.pos < n) {
                    fc_r_fail(&rd, "a string of the state is too long or cut");
                    break;
                }
                strings[vr] = (char *)fc_alloc(in, (size_t)n + 1);
                if (!strings[vr]) {
                    fc_r_fail(&rd, "out of memory");
                    break;
                }
                memcpy(strings[vr], data + rd.pos, (size_t)n);
                strings[vr][n] = 0;
                rd.pos += (size_t)n;
            } else {
                int64_t x = fc_r_i64(&rd);
                if (x < -2147483647 - 1 || x > 2147483647)
                    fc_r_fail(&rd, "an integer variable of the state is out of range");
                i_new[vr] = (int)x;
            }
        }
        phase = fc_r_u64(&rd);
        if (!rd.failed && phase > FC_ERROR)
            fc_r_fail(&rd, "the state's phase is not a phase of this FMU");
        if (!rd.failed) {
            double t0 = fc_r_f64(&rd), t = fc_r_f64(&rd);
            /* swap the new values in and rebuild the model from them */
            in->r = r_new;
            in->iv = i_new;
            in->s = strings;
            in->model = NULL;
            in->phase = (int)phase;
            in->t0 = t0;
            in->time = t;
            if (!rd.failed && (phase == FC_STEP_MODE || phase == FC_TERMINATED)) {
                if (!check_declared(in))
                    fc_r_fail(&rd, "the state's parameters break their declared ranges");
                else if (fc_model_read_state(in, &rd) != 0 && !rd.failed)
                    fc_r_fail(&rd, "the model state does not fit the parameters");
            }
            if (!rd.failed && rd.pos != rd.size)
                fc_r_fail(&rd, "bytes are left over after the state");
            if (rd.failed) {
                fc_model_free(in);
                in->r = r_old;
                in->iv = i_old;
                in->s = s_old;
                in->model = model_old;
                in->phase = phase_old;
                in->t0 = t0_old;
                in->time = time_old;
            } else {
                void *model_new = in->model;
                in->model = model_old;
                fc_model_free(in);
                in->model = model_new;
                for (vr = 0; vr < FC_NVARS; ++vr)
                    fc_free(in, s_old[vr]);
                fc_free(in, s_old);
                fc_free(in, r_old);
                fc_free(in, i_old);
                return fmi2OK;
            }
        }
        for (vr = 0; vr < FC_NVARS; ++vr)
            fc_free(in, strings[vr]);
        fc_free(in, strings);
        fc_free(in, r_new);
        fc_free(in, i_new);
    }
    fc_log(in, fmi2Error, "%s: invalid FMU state: %s", fn, rd.why);
    return fmi2Error;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    fc_inst *in = (fc_inst *)c;
    fc_writer w;
    fc_blob *blob;
    if (!in_phase(in, "fmi2GetFMUstate", GET_ALLOWED & ~P(FC_ERROR)))
        return fmi2Error;
    memset(&w, 0, sizeof(w));
    w.cb = &in->cb;
    if (serialize(in, &w) != 0) {
        fc_free(in, w.data);
        fc_log(in, fmi2Error, "fmi2GetFMUstate: out of memory");
        return fmi2Error;
    }
    if (*FMUstate && !as_blob(*FMUstate)) {
        fc_free(in, w.data);
        fc_log(in, fmi2Error, "fmi2GetFMUstate: *FMUstate is neither NULL nor a state of this FMU");
        return fmi2Error;
    }
    blob = *FMUstate ? (fc_blob *)*FMUstate : (fc_blob *)fc_alloc(in, sizeof(fc_blob));
    if (!blob) {
        fc_free(in, w.data);
        fc_log(in, fmi2Error, "fmi2GetFMUstate: out of memory");
        return fmi2Error;
    }
    if (*FMUstate)
        fc_free(in, blob->data);
    blob->tag = FC_BLOB_TAG;
    blob->data = w.data;
    blob->size = w.size;
    *FMUstate = blob;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    fc_inst *in = (fc_inst *)c;
    fc_blob *blob = as_blob(FMUstate);
    if (!in)
        return fmi2Error;
    if (!blob) {
        fc_log(in, fmi2Error, "fmi2SetFMUstate: the state is NULL or not a state of this FMU");
        return fmi2Error;
    }
    return deserialize(in, blob->data, blob->size, "fmi2SetFMUstate");
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    fc_inst *in = (fc_inst *)c;
    fc_blob *blob;
    if (!in || !FMUstate)
        return fmi2Error;
    blob = as_blob(FMUstate);
    if (blob) {
        /* the state itself instead of a pointer to it (fmusim 0.0.39 does this): free it, nothing to clear */
        free_blob(in, blob);
        fc_log(in, fmi2OK, "fmi2FreeFMUstate: given the state instead of a pointer to it; freed it");
        return fmi2OK;
    }
    if (*FMUstate && !as_blob(*FMUstate)) {
        fc_log(in, fmi2Error, "fmi2FreeFMUstate: *FMUstate is not a state of this FMU");
        return fmi2Error;
    }
    if (*FMUstate)
        free_blob(in, (fc_blob *)*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    fc_blob *blob = as_blob(FMUstate);
    if (!c || !blob || !size)
        return fmi2Error;
    *size = blob->size;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    fc_inst *in = (fc_inst *)c;
    fc_blob *blob = as_blob(FMUstate);
    if (!in || !blob)
        return fmi2Error;
    if (size < blob->size) {
        fc_log(in, fmi2Error, "fmi2SerializeFMUstate: buffer of %lu bytes, the state needs %lu", (unsigned long)size,
               (unsigned long)blob->size);
        return fmi2Error;
    }
    memcpy(serializedState, blob->data, blob->size);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    fc_inst *in = (fc_inst *)c;
    fc_blob *blob;
    fmi2Status st;
    fc_writer check;
    if (!in || !FMUstate)
        return fmi2Error;
    /* validate by restoring into this instance and taking the state back out; then put the old one back */
    memset(&check, 0, sizeof(check));
    check.cb = &in->cb;
    if (serialize(in, &check) != 0) {
        fc_free(in, check.data);
        fc_log(in, fmi2Error, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    st = deserialize(in, (const unsigned char *)serializedState, size, "fmi2DeSerializeFMUstate");
    if (st != fmi2OK) {
        fc_free(in, check.data);
        return st;
    }
    if (deserialize(in, check.data, check.size, "fmi2DeSerializeFMUstate") != fmi2OK) {
        fc_free(in, check.data);
        return fmi2Error;
    }
    fc_free(in, check.data);
    blob = (fc_blob *)fc_alloc(in, sizeof(fc_blob));
    if (!blob) {
        fc_log(in, fmi2Error, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    blob->data = (unsigned char *)fc_alloc(in, size);
    if (!blob->data) {
        fc_free(in, blob);
        fc_log(in, fmi2Error, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    memcpy(blob->data, serializedState, size);
    blob->tag = FC_BLOB_TAG;
    blob->size = size;
    *FMUstate = blob;
    return fmi2OK;
}
