/*
 * fc_fmi: the FMI 2.0 co-simulation glue shared by the four native fogcompass FMUs.
 *
 * fmi2_fogcompass.c implements the FMI functions (instantiation, get/set with the causality,
 * variability and call-order rules, logging, FMU state and its serialised form) on the
 * variable table of the FMU being built (fc_vars.h, generated from fogcompass.fmu.contract);
 * the model file (model_*.c) provides the physics through the functions declared below.
 */
#ifndef FC_FMI_H
#define FC_FMI_H

#include <stddef.h>
#include <stdint.h>

#include "fmi2Functions.h"

enum { FC_REAL = 0, FC_INTEGER = 1, FC_BOOLEAN = 2, FC_STRING = 3 };
enum { FC_PARAMETER = 0, FC_INPUT = 1, FC_OUTPUT = 2 };
enum { FC_INSTANTIATED = 0, FC_INIT_MODE = 1, FC_STEP_MODE = 2, FC_TERMINATED = 3, FC_ERROR = 4 };

typedef struct {
    const char *name;
    int type, causality, initial_exact;
    double start_real;
    int start_int;
    const char *start_string;
    int has_min, has_max;
    double min, max;
    const char *const *choices; /* NULL-terminated, or NULL */
    int sets;                   /* a Real whose setting also sets this value reference, or -1 */
} fc_var;

typedef struct fc_inst fc_inst;

/* serialisation buffers of the FMU state (fmi2_fogcompass.c) */
typedef struct {
    unsigned char *data;
    size_t size, cap;
    int failed;
    const fmi2CallbackFunctions *cb;
} fc_writer;

typedef struct {
    const unsigned char *data;
    size_t size, pos;
    int failed;
    char why[160];
} fc_reader;

void fc_w_u64(fc_writer *w, uint64_t v);
void fc_w_i64(fc_writer *w, int64_t v);
void fc_w_f64(fc_writer *w, double v);
void fc_w_f64s(fc_writer *w, const double *v, size_t n);
uint64_t fc_r_u64(fc_reader *r);
int64_t fc_r_i64(fc_reader *r);
/* an integer checked against lo..hi (else the reader fails naming `what`) */
int64_t fc_r_i64_range(fc_reader *r, int64_t lo, int64_t hi, const char *what);
double fc_r_f64(fc_reader *r);
void fc_r_f64s(fc_reader *r, double *v, size_t n);
void fc_r_fail(fc_reader *r, const char *what);

struct fc_inst {
    fmi2CallbackFunctions cb;
    char *name;
    int logging;
    int phase;
    double t0, time;
    double *r;  /* Real values, by value reference */
    int *iv;    /* Integer and Boolean values */
    char **s;   /* String values */
    void *model;
    char msg[1024];
};

/* memory through the host's callbacks */
void *fc_alloc(fc_inst *in, size_t bytes);
void fc_free(fc_inst *in, void *p);
/* free the old model state, allocate a zeroed one of this size as in->model; NULL (logged) if out of memory */
void *fc_model_new(fc_inst *in, size_t bytes);
/* log with the instance name; status fmi2Error/Warning/OK; printf-style */
void fc_log(fc_inst *in, fmi2Status status, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;
/* 1 when every parameter keeps its declared range and allowed strings (nothing logged), else 0 */
int fc_declared_ok(fc_inst *in);
/* a parameter value as the messages print it: %g, %d, 'text' */
const char *fc_fmt_value(const fc_inst *in, int vr, char *buf, size_t len);

/* --- provided by the model file ------------------------------------------------------------ */
/* validate the parameters (after the generic range/choice checks), build the model state in
   in->model and compute the initial outputs; on error log and return fmi2Error */
fmi2Status fc_model_exit_init(fc_inst *in);
fmi2Status fc_model_do_step(fc_inst *in, double t, double h);
/* in initialisation mode, before every get: the outputs that follow from the parameters set so far (nothing
   when they are not valid yet: fc_model_exit_init reports that); most models have none to compute */
void fc_model_init_outputs(fc_inst *in);
void fc_model_free(fc_inst *in);
/* rebuild in->model from the parameters (as fc_model_exit_init, without touching the outputs)
   and read its dynamic state; 0 or -1 (r->why says why) */
int fc_model_read_state(fc_inst *in, fc_reader *r);
void fc_model_write_state(fc_inst *in, fc_writer *w);

#endif
