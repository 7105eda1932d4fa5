/* An FMI 2.0 co-simulation binary that misbehaves on purpose, for the supervisor tests (tests/test_supervisor.py):
 * BAD_FMU_MODE = "instantiate" (segfault in fmi2Instantiate), "step" (segfault in the third fmi2DoStep),
 * "hang" (every fmi2DoStep after the first runs for 60 s, ignoring signals it could see), anything else: behave.
 * Every other function returns fmi2OK and reads 0. */
#include <signal.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef void *fmi2Component;
typedef int fmi2Status;
#define EXPORT __attribute__((visibility("default")))

static const char *mode(void) {
    const char *m = getenv("BAD_FMU_MODE");
    return m ? m : "";
}

static void crash(void) {
    volatile int *p = NULL;
    signal(SIGSEGV, SIG_DFL);
    *p = 1;
}

static int steps;
static int token;

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, int on, size_t n, const char *cats[]) { return 0; }
EXPORT fmi2Component fmi2Instantiate(const char *name, int type, const char *guid, const char *res,
                                     const void *callbacks, int visible, int logging) {
    if (strcmp(mode(), "instantiate") == 0) crash();
    return &token;
}
EXPORT void fmi2FreeInstance(fmi2Component c) {}
EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, int tolDef, double tol, double t0, int stopDef, double t1) {
    return 0;
}
EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return 0; }
EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return 0; }
EXPORT fmi2Status fmi2Terminate(fmi2Component c) { return 0; }
EXPORT fmi2Status fmi2Reset(fmi2Component c) { return 0; }

static fmi2Status zeros(void *v, size_t n, size_t size) {
    memset(v, 0, n * size);
    return 0;
}
EXPORT fmi2Status fmi2GetReal(fmi2Component c, const unsigned *vr, size_t n, double v[]) { return zeros(v, n, sizeof(double)); }
EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const unsigned *vr, size_t n, int v[]) { return zeros(v, n, sizeof(int)); }
EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const unsigned *vr, size_t n, int v[]) { return zeros(v, n, sizeof(int)); }
EXPORT fmi2Status fmi2GetString(fmi2Component c, const unsigned *vr, size_t n, const char *v[]) {
    for (size_t i = 0; i < n; i++) v[i] = "";
    return 0;
}
EXPORT fmi2Status fmi2SetReal(fmi2Component c, const unsigned *vr, size_t n, const double v[]) { return 0; }
EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const unsigned *vr, size_t n, const int v[]) { return 0; }
EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const unsigned *vr, size_t n, const int v[]) { return 0; }
EXPORT fmi2Status fmi2SetString(fmi2Component c, const unsigned *vr, size_t n, const char *v[]) { return 0; }
EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, void **s) { return 3; }
EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, void *s) { return 3; }
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, void **s) { return 3; }
EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, void *s, size_t *n) { return 3; }
EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, void *s, char b[], size_t n) { return 3; }
EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const char b[], size_t n, void **s) { return 3; }
EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const unsigned *a, size_t na, const unsigned *b,
                                               size_t nb, const double dv[], double df[]) { return 3; }
EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const unsigned *vr, size_t n, const int o[],
                                              const double v[]) { return 3; }
EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const unsigned *vr, size_t n, const int o[],
                                               double v[]) { return 3; }
EXPORT fmi2Status fmi2DoStep(fmi2Component c, double t, double h, int noSetPrior) {
    steps++;
    if (strcmp(mode(), "step") == 0 && steps == 3) crash();
    if (strcmp(mode(), "hang") == 0 && steps > 1) {
        struct timespec end, now;
        clock_gettime(CLOCK_MONOTONIC, &end);
        end.tv_sec += 60;
        do { clock_gettime(CLOCK_MONOTONIC, &now); } while (now.tv_sec < end.tv_sec);
    }
    return 0;
}
EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { return 0; }
EXPORT fmi2Status fmi2GetStatus(fmi2Component c, int k, int *v) { return 3; }
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, int k, double *v) { return 3; }
EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, int k, int *v) { return 3; }
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, int k, int *v) { return 3; }
EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, int k, const char **v) { return 3; }
