/*
 * chain_host: a minimal FMI 2.0 co-simulation master in C, for the fogcompass tests and benchmarks.
 *
 * Loads every FMU binary with dlopen/dlsym (the host links only libdl: no libpython; on Windows
 * LoadLibrary/GetProcAddress, linked with KERNEL32, msvcrt and psapi only),
 * runs them Gauss-Seidel along the order given (the same order and semantics as
 * fogcompass.fmu.cosim), checks every status, prints the requested outputs at the end,
 * frees every instance, dlcloses every library and exits 0.
 *
 * usage: chain_host SCRIPT
 * SCRIPT lines (FMUs listed in execution order):
 *   fmu LIB RESOURCE_URI INSTANCE_NAME GUID
 *   real|int|bool FMU_INDEX VR VALUE          start value / parameter, set before initialisation
 *   string FMU_INDEX VR VALUE
 *   connect SRC_INDEX SRC_VR DST_INDEX DST_VR  Real output -> Real input
 *   iconnect SRC_INDEX SRC_VR DST_INDEX DST_VR Integer output -> Integer input
 *   print FMU_INDEX VR LABEL                   Real output printed at the end
 *   printbool FMU_INDEX VR LABEL
 *   step H
 *   stop T
 *   timing                                     measure the wall time of the step loop
 *   timing_fmu                                 also the wall time of each FMU's doStep calls (two
 *                                              clock reads per call, ~40 ns, counted in the loop)
 *   rss T                                      print "RSS T KB WALL_S" (resident set size, wall
 *                                              time since the loop began) once the simulated
 *                                              time reaches T (repeatable)
 *   trace                                      print "TRACE t v..." (the print variables, Real
 *                                              ones only) after initialisation and every step
 * With timing it prints "TIMING loop_s N_STEPS", with timing_fmu also "TIMING_FMU INSTANCE SECONDS" lines.
 */
#ifdef _WIN32
#include <windows.h>
#include <psapi.h>
typedef HMODULE lib_handle;
#else
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <time.h>
#include <unistd.h>
typedef void *lib_handle;
#endif
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2FunctionTypes.h"

#define MAX_FMUS 8
#define MAX_ITEMS 256

typedef struct {
    lib_handle lib;
    fmi2Component c;
    char name[128];
    double step_seconds;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2GetIntegerTYPE *get_integer;
    fmi2SetBooleanTYPE *set_boolean;
    fmi2GetBooleanTYPE *get_boolean;
    fmi2SetStringTYPE *set_string;
    fmi2DoStepTYPE *do_step;
    fmi2TerminateTYPE *terminate;
} Fmu;

typedef struct { int kind, fmu; fmi2ValueReference vr; double real; int integer; char text[256]; } Setting;
typedef struct { int src, dst, is_int; fmi2ValueReference src_vr, dst_vr; double value; fmi2Integer ivalue; } Link;
typedef struct { int fmu, is_bool; fmi2ValueReference vr; char label[64]; } Print;

static Fmu fmus[MAX_FMUS];
static int n_fmus;
static Setting settings[MAX_ITEMS];
static int n_settings;
static Link links[MAX_ITEMS];
static int n_links;
static Print prints[MAX_ITEMS];
static int n_prints;
static int timing, timing_fmu, trace;
static double rss_times[MAX_ITEMS];
static int n_rss;

#ifdef _WIN32
static long rss_kb(void)
{
    PROCESS_MEMORY_COUNTERS pmc;
    if (!GetProcessMemoryInfo(GetCurrentProcess(), &pmc, sizeof pmc))
        return -1;
    return (long)(pmc.WorkingSetSize / 1024);
}

static double now_s(void)
{
    LARGE_INTEGER f, c;
    QueryPerformanceFrequency(&f);
    QueryPerformanceCounter(&c);
    return (double)c.QuadPart / (double)f.QuadPart;
}

static lib_handle lib_open(const char *path) { return LoadLibraryA(path); }
static void *lib_sym(lib_handle lib, const char *name) { return (void *)(size_t)GetProcAddress(lib, name); }
static int lib_close(lib_handle lib) { return FreeLibrary(lib) ? 0 : -1; }
static const char *lib_error(void)
{
    static char buf[64];
    snprintf(buf, sizeof buf, "Windows error %lu", (unsigned long)GetLastError());
    return buf;
}
#else
static long rss_kb(void)
{
    long pages = 0, resident = -1;
    FILE *f = fopen("/proc/self/statm", "r");
    if (!f)
        return -1;
    if (fscanf(f, "%ld %ld", &pages, &resident) != 2)
        resident = -1;
    fclose(f);
    return resident * (sysconf(_SC_PAGESIZE) / 1024);
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static lib_handle lib_open(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *lib_sym(lib_handle lib, const char *name) { return dlsym(lib, name); }
static int lib_close(lib_handle lib) { return dlclose(lib); }
static const char *lib_error(void) { const char *e = dlerror(); return e ? e : "unknown error"; }
#endif

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    va_list ap;
    (void)env;
    fprintf(stdout, "LOG %d %s %s: ", (int)status, name ? name : "", category ? category : "");
    va_start(ap, message);
    vfprintf(stdout, message, ap);
    va_end(ap);
    fprintf(stdout, "\n");
}

#define CHECK(call) do { fmi2Status st_ = (call); if (st_ != fmi2OK) { \
    fprintf(stderr, "%s returned status %d\n", #call, (int)st_); return 3; } } while (0)

static void *sym(lib_handle lib, const char *name)
{
    void *p = lib_sym(lib, name);
    if (!p) { fprintf(stderr, "missing symbol %s\n", name); exit(2); }
    return p;
}

/* the connections of each FMU as value-reference arrays: one get/set call per FMU, type and step */
typedef struct {
    int n_in_r, n_in_i, n_out_r, n_out_i;
    fmi2ValueReference in_r[MAX_ITEMS], in_i[MAX_ITEMS], out_r[MAX_ITEMS], out_i[MAX_ITEMS];
    int in_r_link[MAX_ITEMS], in_i_link[MAX_ITEMS], out_r_link[MAX_ITEMS], out_i_link[MAX_ITEMS];
    double rbuf[MAX_ITEMS];
    fmi2Integer ibuf[MAX_ITEMS];
} Ports;

static Ports ports[MAX_FMUS];

static void index_links(void)
{
    for (int i = 0; i < n_links; i++) {
        Ports *d = &ports[links[i].dst], *s = &ports[links[i].src];
        if (links[i].is_int) {
            d->in_i[d->n_in_i] = links[i].dst_vr;
            d->in_i_link[d->n_in_i++] = i;
            s->out_i[s->n_out_i] = links[i].src_vr;
            s->out_i_link[s->n_out_i++] = i;
        } else {
            d->in_r[d->n_in_r] = links[i].dst_vr;
            d->in_r_link[d->n_in_r++] = i;
            s->out_r[s->n_out_r] = links[i].src_vr;
            s->out_r_link[s->n_out_r++] = i;
        }
    }
}

static int push(int k)
{
    Ports *p = &ports[k];
    if (p->n_in_r) {
        for (int j = 0; j < p->n_in_r; j++)
            p->rbuf[j] = links[p->in_r_link[j]].value;
        CHECK(fmus[k].set_real(fmus[k].c, p->in_r, (size_t)p->n_in_r, p->rbuf));
    }
    if (p->n_in_i) {
        for (int j = 0; j < p->n_in_i; j++)
            p->ibuf[j] = links[p->in_i_link[j]].ivalue;
        CHECK(fmus[k].set_integer(fmus[k].c, p->in_i, (size_t)p->n_in_i, p->ibuf));
    }
    return 0;
}

static int fetch(int k)
{
    Ports *p = &ports[k];
    if (p->n_out_r) {
        CHECK(fmus[k].get_real(fmus[k].c, p->out_r, (size_t)p->n_out_r, p->rbuf));
        for (int j = 0; j < p->n_out_r; j++)
            links[p->out_r_link[j]].value = p->rbuf[j];
    }
    if (p->n_out_i) {
        CHECK(fmus[k].get_integer(fmus[k].c, p->out_i, (size_t)p->n_out_i, p->ibuf));
        for (int j = 0; j < p->n_out_i; j++)
            links[p->out_i_link[j]].ivalue = p->ibuf[j];
    }
    return 0;
}

/* one TRACE line: the time and every Real print variable */
static int print_trace(double t)
{
    printf("TRACE %.17g", t);
    for (int i = 0; i < n_prints; i++) {
        Print *p = &prints[i];
        double v;
        if (p->is_bool) continue;
        CHECK(fmus[p->fmu].get_real(fmus[p->fmu].c, &p->vr, 1, &v));
        printf(" %.17g", v);
    }
    printf("\n");
    return 0;
}

int main(int argc, char **argv)
{
    char line[1024];
    double h = 1.0, stop = 1.0;
    FILE *f;
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    if (argc != 2) { fprintf(stderr, "usage: chain_host SCRIPT\n"); return 1; }
    f = fopen(argv[1], "r");
    if (!f) { perror(argv[1]); return 1; }
    while (fgets(line, sizeof line, f)) {
        char a[512], b[512], c[128], g[128], word[32];
        int i1, i2;
        unsigned v1, v2;
        if (sscanf(line, "%31s", word) != 1 || word[0] == '#') continue;
        if (!strcmp(word, "fmu") && sscanf(line, "fmu %511s %511s %127s %127s", a, b, c, g) == 4) {
            Fmu *m = &fmus[n_fmus];
            m->lib = lib_open(a);
            if (!m->lib) { fprintf(stderr, "cannot load %s: %s\n", a, lib_error()); return 2; }
            m->instantiate = sym(m->lib, "fmi2Instantiate");
            m->free_instance = sym(m->lib, "fmi2FreeInstance");
            m->setup = sym(m->lib, "fmi2SetupExperiment");
            m->enter_init = sym(m->lib, "fmi2EnterInitializationMode");
            m->exit_init = sym(m->lib, "fmi2ExitInitializationMode");
            m->set_real = sym(m->lib, "fmi2SetReal");
            m->get_real = sym(m->lib, "fmi2GetReal");
            m->set_integer = sym(m->lib, "fmi2SetInteger");
            m->get_integer = sym(m->lib, "fmi2GetInteger");
            m->set_boolean = sym(m->lib, "fmi2SetBoolean");
            m->get_boolean = sym(m->lib, "fmi2GetBoolean");
            m->set_string = sym(m->lib, "fmi2SetString");
            m->do_step = sym(m->lib, "fmi2DoStep");
            m->terminate = sym(m->lib, "fmi2Terminate");
            snprintf(m->name, sizeof m->name, "%s", c);
            m->c = m->instantiate(m->name, fmi2CoSimulation, g, b, &cb, fmi2False, fmi2False);
            if (!m->c) { fprintf(stderr, "fmi2Instantiate(%s) returned NULL\n", c); return 5; }
            n_fmus++;
        } else if ((!strcmp(word, "real") || !strcmp(word, "int") || !strcmp(word, "bool") || !strcmp(word, "string"))
                   && sscanf(line, "%*s %d %u %255[^\n]", &i1, &v1, settings[n_settings].text) == 3) {
            Setting *s = &settings[n_settings++];
            s->kind = word[0];
            s->fmu = i1;
            s->vr = v1;
            s->real = strtod(s->text, NULL);
            s->integer = atoi(s->text);
        } else if ((!strcmp(word, "connect") || !strcmp(word, "iconnect"))
                   && sscanf(line, "%*s %d %u %d %u", &i1, &v1, &i2, &v2) == 4) {
            links[n_links++] = (Link){i1, i2, word[0] == 'i', v1, v2, 0.0, 0};
        } else if ((!strcmp(word, "print") || !strcmp(word, "printbool"))
                   && sscanf(line, "%*s %d %u %63s", &i1, &v1, prints[n_prints].label) == 3) {
            prints[n_prints].fmu = i1;
            prints[n_prints].vr = v1;
            prints[n_prints].is_bool = !strcmp(word, "printbool");
            n_prints++;
        } else if (!strcmp(word, "step")) {
            h = strtod(line + 4, NULL);
        } else if (!strcmp(word, "stop")) {
            stop = strtod(line + 4, NULL);
        } else if (!strcmp(word, "timing_fmu")) {
            timing = timing_fmu = 1;
        } else if (!strcmp(word, "timing")) {
            timing = 1;
        } else if (!strcmp(word, "trace")) {
            trace = 1;
        } else if (!strcmp(word, "rss") && n_rss < MAX_ITEMS) {
            rss_times[n_rss++] = strtod(line + 3, NULL);
        } else {
            fprintf(stderr, "bad script line: %s", line);
            return 1;
        }
    }
    fclose(f);
    index_links();
    for (int k = 0; k < n_fmus; k++) {
        CHECK(fmus[k].setup(fmus[k].c, fmi2False, 0.0, 0.0, fmi2True, stop));
        for (int i = 0; i < n_settings; i++) {
            Setting *s = &settings[i];
            if (s->fmu != k) continue;
            if (s->kind == 'r') CHECK(fmus[k].set_real(fmus[k].c, &s->vr, 1, &s->real));
            else if (s->kind == 'i') CHECK(fmus[k].set_integer(fmus[k].c, &s->vr, 1, &s->integer));
            else if (s->kind == 'b') { fmi2Boolean bv = s->integer ? fmi2True : fmi2False;
                CHECK(fmus[k].set_boolean(fmus[k].c, &s->vr, 1, &bv)); }
            else { fmi2String sv = s->text; CHECK(fmus[k].set_string(fmus[k].c, &s->vr, 1, &sv)); }
        }
        CHECK(fmus[k].enter_init(fmus[k].c));
    }
    for (int k = 0; k < n_fmus; k++) {
        if (push(k)) return 3;
        CHECK(fmus[k].exit_init(fmus[k].c));
        if (fetch(k)) return 3;
    }
    long n_steps = (long)(stop / h + 0.5);
    if (trace && print_trace(0.0)) return 3;
    double loop0 = now_s();
    for (long s = 0; s < n_steps; s++) {
        double t = s * h;
        for (int k = 0; k < n_fmus; k++) {
            if (push(k)) return 3;
            if (timing_fmu) {
                double t0 = now_s();
                fmi2Status st = fmus[k].do_step(fmus[k].c, t, h, fmi2True);
                fmus[k].step_seconds += now_s() - t0;
                if (st != fmi2OK) { fprintf(stderr, "doStep returned status %d\n", (int)st); return 3; }
            } else {
                CHECK(fmus[k].do_step(fmus[k].c, t, h, fmi2True));
            }
            if (fetch(k)) return 3;
        }
        if (trace && print_trace((s + 1) * h)) return 3;
        for (int r = 0; r < n_rss; r++)
            if (rss_times[r] > t && rss_times[r] <= t + h + 1e-9)
                printf("RSS %.17g %ld %.9f\n", rss_times[r], rss_kb(), now_s() - loop0);
    }
    if (timing) {
        printf("TIMING %.9f %ld\n", now_s() - loop0, n_steps);
        for (int k = 0; k < n_fmus && timing_fmu; k++)
            printf("TIMING_FMU %s %.9f\n", fmus[k].name, fmus[k].step_seconds);
    }
    for (int i = 0; i < n_prints; i++) {
        Print *p = &prints[i];
        if (p->is_bool) {
            fmi2Boolean v;
            CHECK(fmus[p->fmu].get_boolean(fmus[p->fmu].c, &p->vr, 1, &v));
            printf("RESULT %s %d\n", p->label, (int)v);
        } else {
            double v;
            CHECK(fmus[p->fmu].get_real(fmus[p->fmu].c, &p->vr, 1, &v));
            printf("RESULT %s %.17g\n", p->label, v);
        }
    }
    for (int k = 0; k < n_fmus; k++) {
        CHECK(fmus[k].terminate(fmus[k].c));
        fmus[k].free_instance(fmus[k].c);
    }
    for (int k = 0; k < n_fmus; k++)
        if (lib_close(fmus[k].lib) != 0) { fprintf(stderr, "unloading library %d: %s\n", k, lib_error()); return 6; }
    fflush(stdout);
    return 0;
}
