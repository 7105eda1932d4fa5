/*
 * fmi_harness: a C host for the native FMU tests that fmpy cannot do well.
 *
 *   fmi_harness LIB GUID cycles N [RESOURCE_URI]
 *       N times: instantiate, setup, enter/exit initialisation, 10 doSteps of 0.01 s, terminate, free;
 *       prints "RSS_KB <after 100 cycles> <after N cycles>" (resident set size from /proc/self/statm)
 *   fmi_harness LIB GUID threads K STEPS SEED_VR OUT_VR
 *       K instances (Integer SEED_VR = 1..K) stepped STEPS x 0.01 s, first one per thread (all at once),
 *       then one after the other; prints "THREAD k <value of Real OUT_VR as hex>" for both runs and
 *       "MATCH" when every threaded run equals its sequential run bit for bit
 */
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2FunctionTypes.h"

static fmi2InstantiateTYPE *instantiate;
static fmi2FreeInstanceTYPE *free_instance;
static fmi2SetupExperimentTYPE *setup;
static fmi2EnterInitializationModeTYPE *enter_init;
static fmi2ExitInitializationModeTYPE *exit_init;
static fmi2DoStepTYPE *do_step;
static fmi2TerminateTYPE *terminate;
static fmi2SetIntegerTYPE *set_integer;
static fmi2GetRealTYPE *get_real;
static const char *guid;
static const char *resources = ""; /* fmuResourceLocation (an optional last argument) */

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env;
    (void)category;
    fprintf(stderr, "LOG %s %d %s\n", name, (int)status, message);
}

static const fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};

static long rss_kb(void)
{
    long pages = 0, resident = 0;
    FILE *f = fopen("/proc/self/statm", "r");
    if (!f)
        return -1;
    if (fscanf(f, "%ld %ld", &pages, &resident) != 2)
        resident = -1;
    fclose(f);
    return resident * (sysconf(_SC_PAGESIZE) / 1024);
}

static int run_once(int seed, fmi2ValueReference seed_vr, int steps, fmi2ValueReference out_vr, double *out)
{
    fmi2Component c = instantiate("h", fmi2CoSimulation, guid, resources, &cb, fmi2False, fmi2False);
    int k;
    if (!c)
        return 1;
    if (setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK || enter_init(c) != fmi2OK)
        return 2;
    if (seed >= 0 && set_integer(c, &seed_vr, 1, &seed) != fmi2OK)
        return 3;
    if (exit_init(c) != fmi2OK)
        return 4;
    for (k = 0; k < steps; ++k)
        if (do_step(c, 0.01 * k, 0.01, fmi2True) != fmi2OK)
            return 5;
    if (out && get_real(c, &out_vr, 1, out) != fmi2OK)
        return 6;
    if (terminate(c) != fmi2OK)
        return 7;
    free_instance(c);
    return 0;
}

typedef struct {
    int seed, steps, rc;
    fmi2ValueReference seed_vr, out_vr;
    double out;
} job;

static void *worker(void *arg)
{
    job *j = (job *)arg;
    j->rc = run_once(j->seed, j->seed_vr, j->steps, j->out_vr, &j->out);
    return NULL;
}

int main(int argc, char **argv)
{
    void *lib;
    if (argc < 4) {
        fprintf(stderr, "usage: fmi_harness LIB GUID cycles N [RESOURCE_URI] | threads K STEPS SEED_VR OUT_VR\n");
        return 1;
    }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        return 1;
    }
    guid = argv[2];
    instantiate = (fmi2InstantiateTYPE *)dlsym(lib, "fmi2Instantiate");
    free_instance = (fmi2FreeInstanceTYPE *)dlsym(lib, "fmi2FreeInstance");
    setup = (fmi2SetupExperimentTYPE *)dlsym(lib, "fmi2SetupExperiment");
    enter_init = (fmi2EnterInitializationModeTYPE *)dlsym(lib, "fmi2EnterInitializationMode");
    exit_init = (fmi2ExitInitializationModeTYPE *)dlsym(lib, "fmi2ExitInitializationMode");
    do_step = (fmi2DoStepTYPE *)dlsym(lib, "fmi2DoStep");
    terminate = (fmi2TerminateTYPE *)dlsym(lib, "fmi2Terminate");
    set_integer = (fmi2SetIntegerTYPE *)dlsym(lib, "fmi2SetInteger");
    get_real = (fmi2GetRealTYPE *)dlsym(lib, "fmi2GetReal");
    if (!strcmp(argv[3], "cycles") && (argc == 5 || argc == 6)) {
        if (argc == 6)
            resources = argv[5];
        long n = atol(argv[4]), i, after100 = 0;
        for (i = 0; i < n; ++i) {
            int rc = run_once(-1, 0, 10, 0, NULL);
            if (rc) {
                fprintf(stderr, "cycle %ld failed at stage %d\n", i, rc);
                return 2;
            }
            if (i == 99)
                after100 = rss_kb();
        }
        printf("RSS_KB %ld %ld\n", after100, rss_kb());
        return 0;
    }
    if (!strcmp(argv[3], "threads") && argc == 8) {
        int k = atoi(argv[4]), steps = atoi(argv[5]), i, match = 1;
        job *jobs = (job *)calloc((size_t)k, sizeof(job)), *seq = (job *)calloc((size_t)k, sizeof(job));
        pthread_t *th = (pthread_t *)calloc((size_t)k, sizeof(pthread_t));
        for (i = 0; i < k; ++i) {
            jobs[i].seed = seq[i].seed = i + 1;
            jobs[i].steps = seq[i].steps = steps;
            jobs[i].seed_vr = seq[i].seed_vr = (fmi2ValueReference)atoi(argv[6]);
            jobs[i].out_vr = seq[i].out_vr = (fmi2ValueReference)atoi(argv[7]);
            pthread_create(&th[i], NULL, worker, &jobs[i]);
        }
        for (i = 0; i < k; ++i)
            pthread_join(th[i], NULL);
        for (i = 0; i < k; ++i)
            worker(&seq[i]);
        for (i = 0; i < k; ++i) {
            printf("THREAD %d %a %a rc %d %d\n", i, jobs[i].out, seq[i].out, jobs[i].rc, seq[i].rc);
            if (jobs[i].rc || seq[i].rc || memcmp(&jobs[i].out, &seq[i].out, sizeof(double)) != 0)
                match = 0;
        }
        if (match)
            printf("MATCH\n");
        return match ? 0 : 3;
    }
    fprintf(stderr, "bad arguments\n");
    return 1;
}
