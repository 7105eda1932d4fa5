/*
 * fmi2_shim.c -- FMI 2.0 co-simulation binary for pythonfmu slaves.
 *
 * Part of fogcompass (fogcompass.fmu.shim); written from scratch in C99.
 * The Python side is pythonfmu's Fmi2Slave protocol: the FMU's resources/
 * directory holds the slave module (named in slavemodule.txt), a copy of the
 * pythonfmu package and whatever the slave imports.
 *
 * What this binary does differently from pythonfmu's stock export library:
 *   - a Python exception makes the FMI function return fmi2Error (never
 *     fmi2Fatal) and is logged as "<ExceptionType>: <message>" through the
 *     host's fmi2CallbackLogger; nothing is printed to stderr;
 *   - in a host without Python it loads libpython itself (RTLD_GLOBAL, so that
 *     extension modules such as numpy's resolve the C API) and initialises an
 *     interpreter whose home and module search path were baked in at build
 *     time (fogcompass_shim_config.h), so no LD_PRELOAD / PYTHONPATH /
 *     PYTHONHOME is needed;
 *   - it never finalises the interpreter: Py_Finalize after numpy was imported
 *     corrupts the heap when a C host exits.
 *
 * Build: see fogcompass.fmu.shim.build_shim (compiled with -fvisibility=hidden;
 * only the fmi2* functions, marked by FMI2_Export in fmi2Functions.h, are
 * exported).
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h> /* first: pyconfig.h sets the feature-test macros */

#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fogcompass_shim_config.h"

#if !defined(FOGCOMPASS_LIBPYTHON) || !defined(FOGCOMPASS_PYTHONHOME) ||       \
    !defined(FOGCOMPASS_EXECUTABLE) || !defined(FOGCOMPASS_SEARCH_PATHS) ||    \
    !defined(FOGCOMPASS_SITE_DIRS) || !defined(FOGCOMPASS_PY_MAJOR) ||         \
    !defined(FOGCOMPASS_PY_MINOR)
#error "fogcompass_shim_config.h must define the baked-in Python configuration"
#endif

#if PY_MAJOR_VERSION != FOGCOMPASS_PY_MAJOR || PY_MINOR_VERSION != FOGCOMPASS_PY_MINOR
#error "Python.h does not match the Python version recorded in fogcompass_shim_config.h"
#endif

#define SHIM_INSTANCE_MAGIC 0x464f4753u /* "FOGS" */
#define SHIM_STATE_MAGIC 0x464f4754u    /* "FOGT" */

static const char CAT_ERROR[] = "logStatusError";
static const char CAT_WARNING[] = "logStatusWarning";
static const char CAT_FATAL[] = "logStatusFatal";
static const char CAT_ALL[] = "logAll";

typedef struct {
    unsigned magic;
    PyObject *obj; /* whatever _get_fmu_state / _fmu_state_from_bytes returned */
} ShimState;

typedef struct {
    unsigned magic;
    char *instance_name;
    char *resources; /* filesystem path decoded from fmuResourceLocation */
    fmi2CallbackFunctions callbacks;
    int logging_on;
    int visible;
    int path_acquired; /* resources is on sys.path on behalf of this instance */
    PyObject *cls;     /* the slave class */
    PyObject *inst;    /* the slave instance; NULL if fmi2Reset failed */
    char **strings;    /* fmi2GetString results, valid until the next call */
    size_t n_strings;
    double last_successful_time;
    int wants_to_terminate;
} Shim;

/* ------------------------------------------------------------------------- */
/* Small C helpers                                                           */
/* ------------------------------------------------------------------------- */

static char *dup_cstr(const char *s)
{
    size_t n;
    char *d;
    if (s == NULL) s = "";
    n = strlen(s);
    d = (char *)malloc(n + 1);
    if (d != NULL) memcpy(d, s, n + 1);
    return d;
}

static void free_strings(Shim *s)
{
    size_t i;
    if (s->strings == NULL) return;
    for (i = 0; i < s->n_strings; i++) free(s->strings[i]);
    free(s->strings);
    s->strings = NULL;
    s->n_strings = 0;
}

static Shim *as_shim(fmi2Component c)
{
    Shim *s = (Shim *)c;
    if (s == NULL || s->magic != SHIM_INSTANCE_MAGIC) return NULL;
    return s;
}

/* ------------------------------------------------------------------------- */
/* Logging                                                                   */
/* ------------------------------------------------------------------------- */

/* Forward one message to the host.  FMI 2.0 treats the message as a printf
 * format, so every '%' is doubled. */
static void shim_log(const Shim *s, fmi2Status status, const char *category, const char *msg)
{
    size_t n, extra = 0, i, j;
    char *escaped;
    if (s == NULL || s->callbacks.logger == NULL) return;
    if (!s->logging_on && status < fmi2Warning) return;
    if (msg == NULL) msg = "";
    if (category == NULL) category = CAT_ALL;
    n = strlen(msg);
    for (i = 0; i < n; i++)
        if (msg[i] == '%') extra++;
    escaped = (char *)malloc(n + extra + 1);
    if (escaped == NULL) {
        s->callbacks.logger(s->callbacks.componentEnvironment, s->instance_name, status,
                            category, "(out of memory while logging)");
        return;
    }
    for (i = 0, j = 0; i < n; i++) {
        escaped[j++] = msg[i];
        if (msg[i] == '%') escaped[j++] = '%';
    }
    escaped[j] = '\0';
    s->callbacks.logger(s->callbacks.componentEnvironment, s->instance_name, status, category,
                        escaped);
    free(escaped);
}

static void shim_logf(const Shim *s, fmi2Status status, const char *category, const char *fmt,
                      ...)
{
    char buf[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    shim_log(s, status, category, buf);
}

/* ------------------------------------------------------------------------- */
/* Python helpers (all called with the GIL held)                             */
/* ------------------------------------------------------------------------- */

/* UTF-8 copy (malloc) of str(obj); NULL with the Python error cleared on failure. */
static char *py_str_copy(PyObject *obj)
{
    PyObject *text, *bytes;
    char *out = NULL;
    if (obj == NULL) return NULL;
    text = PyUnicode_Check(obj) ? (Py_INCREF(obj), obj) : PyObject_Str(obj);
    if (text == NULL) {
        PyErr_Clear();
        return NULL;
    }
    bytes = PyUnicode_AsEncodedString(text, "utf-8", "backslashreplace");
    Py_DECREF(text);
    if (bytes == NULL) {
        PyErr_Clear();
        return NULL;
    }
    out = dup_cstr(PyBytes_AS_STRING(bytes));
    Py_DECREF(bytes);
    return out;
}

/* Take the pending exception and return "<ExceptionType>: <str(exception)>"
 * (malloc).  The error indicator is cleared; nothing is printed. */
static char *take_exception_message(void)
{
    PyObject *type = NULL, *value = NULL, *tb = NULL, *name;
    char *tname = NULL, *text = NULL, *out;
    size_t n;

#if PY_VERSION_HEX >= 0x030C0000
    value = PyErr_GetRaisedException();
    if (value == NULL) return dup_cstr("unknown error (no Python exception was set)");
    type = (PyObject *)Py_TYPE(value);
    Py_INCREF(type);
#else
    PyErr_Fetch(&type, &value, &tb);
    if (type == NULL) return dup_cstr("unknown error (no Python exception was set)");
    PyErr_NormalizeException(&type, &value, &tb);
#endif

    name = PyObject_GetAttrString(type, "__name__");
    if (name != NULL) {
        tname = py_str_copy(name);
        Py_DECREF(name);
    } else {
        PyErr_Clear();
    }
    if (value != NULL) text = py_str_copy(value);

    if (tname == NULL) tname = dup_cstr("Exception");
    if (text == NULL) text = dup_cstr("");
    n = (tname ? strlen(tname) : 0) + (text ? strlen(text) : 0) + 3;
    out = (char *)malloc(n);
    if (out != NULL) {
        if (text != NULL && text[0] != '\0')
            snprintf(out, n, "%s: %s", tname ? tname : "", text);
        else
            snprintf(out, n, "%s", tname ? tname : "");
    }
    free(tname);
    free(text);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
    PyErr_Clear();
    return out != NULL ? out : dup_cstr("(out of memory while formatting a Python exception)");
}

static fmi2Status status_from_py(PyObject *obj)
{
    long v;
    if (obj == NULL) return fmi2OK;
    v = PyLong_AsLong(obj);
    if (v == -1 && PyErr_Occurred()) {
        PyObject *value;
        PyErr_Clear();
        value = PyObject_GetAttrString(obj, "value"); /* a plain Enum */
        if (value == NULL) {
            PyErr_Clear();
            return fmi2OK;
        }
        v = PyLong_AsLong(value);
        Py_DECREF(value);
        if (v == -1 && PyErr_Occurred()) {
            PyErr_Clear();
            return fmi2OK;
        }
    }
    if (v < (long)fmi2OK) return fmi2OK;
    if (v > (long)fmi2Fatal) return fmi2Fatal;
    return (fmi2Status)v;
}

/* Forward and empty the slave's log_queue.  Must not be called with an
 * exception pending. */
static void drain_log_queue(Shim *s)
{
    PyObject *queue, *items;
    Py_ssize_t n, i;
    if (s->inst == NULL) return;
    queue = PyObject_GetAttrString(s->inst, "log_queue");
    if (queue == NULL) {
        PyErr_Clear();
        return;
    }
    if (!PyList_Check(queue)) {
        Py_DECREF(queue);
        return;
    }
    n = PyList_GET_SIZE(queue);
    if (n == 0) {
        Py_DECREF(queue);
        return;
    }
    items = PyList_GetSlice(queue, 0, n);
    if (items == NULL || PyList_SetSlice(queue, 0, n, NULL) != 0) PyErr_Clear();
    Py_DECREF(queue);
    if (items == NULL) return;

    for (i = 0; i < PyList_GET_SIZE(items); i++) {
        PyObject *item = PyList_GET_ITEM(items, i);
        PyObject *attr;
        fmi2Status status = fmi2OK;
        char *category = NULL, *msg = NULL;

        attr = PyObject_GetAttrString(item, "status");
        if (attr != NULL) {
            status = status_from_py(attr);
            Py_DECREF(attr);
        } else {
            PyErr_Clear();
        }
        attr = PyObject_GetAttrString(item, "category");
        if (attr != NULL) {
            if (attr != Py_None) category = py_str_copy(attr);
            Py_DECREF(attr);
        } else {
            PyErr_Clear();
        }
        attr = PyObject_GetAttrString(item, "msg");
        if (attr != NULL) {
            msg = py_str_copy(attr);
            Py_DECREF(attr);
        } else {
            PyErr_Clear();
            msg = py_str_copy(item);
        }
        shim_log(s, status, category != NULL ? category : CAT_ALL, msg != NULL ? msg : "");
        free(category);
        free(msg);
    }
    Py_DECREF(items);
}

/* A Python call succeeded: forward the slave's messages, return status. */
static fmi2Status py_done(Shim *s, fmi2Status status)
{
    drain_log_queue(s);
    return status;
}

/* A Python call failed: take the exception, forward the slave's messages
 * (logged before it raised), then log the exception.  fmi2Error. */
static fmi2Status py_failed(Shim *s)
{
    char *msg = take_exception_message();
    drain_log_queue(s);
    shim_log(s, fmi2Error, CAT_ERROR, msg);
    free(msg);
    return fmi2Error;
}

/* ------------------------------------------------------------------------- */
/* The loader: a little Python module kept by this binary (not in sys.modules) */
/* ------------------------------------------------------------------------- */

static const char LOADER_SOURCE[] =
    "import importlib.util\n"
    "import inspect\n"
    "import os\n"
    "import sys\n"
    "import threading\n"
    "\n"
    "_lock = threading.RLock()  # instances may be created from several threads\n"
    "_path_users = {}\n"
    "\n"
    "def acquire_path(path):\n"
    "    with _lock:\n"
    "        entry = _path_users.get(path)\n"
    "        if entry is None:\n"
    "            inserted = path not in sys.path\n"
    "            if inserted:\n"
    "                sys.path.insert(0, path)\n"
    "            _path_users[path] = [1, inserted]\n"
    "        else:\n"
    "            entry[0] += 1\n"
    "\n"
    "def release_path(path):\n"
    "    with _lock:\n"
    "        entry = _path_users.get(path)\n"
    "        if entry is None:\n"
    "            return\n"
    "        entry[0] -= 1\n"
    "        if entry[0] <= 0:\n"
    "            del _path_users[path]\n"
    "            if entry[1] and path in sys.path:\n"
    "                sys.path.remove(path)\n"
    "\n"
    "def _first_line(path):\n"
    "    with open(path, encoding='utf-8') as f:\n"
    "        return f.readline().strip()\n"
    "\n"
    "def _same_file(a, b):\n"
    "    try:\n"
    "        return os.path.samefile(a, b)\n"
    "    except (OSError, TypeError, ValueError):\n"
    "        return False\n"
    "\n"
    "def _is_slave_class(obj):\n"
    "    return isinstance(obj, type) and any(\n"
    "        base.__name__ == 'Fmi2Slave'\n"
    "        and str(getattr(base, '__module__', '')).split('.')[0] == 'pythonfmu'\n"
    "        for base in obj.__mro__[1:])\n"
    "\n"
    "def _import_slave_module(resources):\n"
    "    listing = os.path.join(resources, 'slavemodule.txt')\n"
    "    if not os.path.isfile(listing):\n"
    "        raise FileNotFoundError(f'{listing} does not exist; the FMU resources must '\n"
    "                                'name the slave module in slavemodule.txt')\n"
    "    name = _first_line(listing)\n"
    "    if not name:\n"
    "        raise ValueError(f'{listing} is empty; expected the slave module name')\n"
    "    path = os.path.join(resources, name + '.py')\n"
    "    module = sys.modules.get(name)\n"
    "    if module is not None and _same_file(getattr(module, '__file__', None), path):\n"
    "        return module\n"
    "    if not os.path.isfile(path):\n"
    "        raise FileNotFoundError(f'slave module {path} (named in slavemodule.txt) '\n"
    "                                'does not exist')\n"
    "    spec = importlib.util.spec_from_file_location(name, path)\n"
    "    module = importlib.util.module_from_spec(spec)\n"
    "    previous = sys.modules.get(name)\n"
    "    sys.modules[name] = module\n"
    "    try:\n"
    "        spec.loader.exec_module(module)\n"
    "    except BaseException:\n"
    "        if previous is None:\n"
    "            sys.modules.pop(name, None)\n"
    "        else:\n"
    "            sys.modules[name] = previous\n"
    "        raise\n"
    "    return module\n"
    "\n"
    "def load_class(resources):\n"
    "    with _lock:\n"
    "        return _load_class(resources)\n"
    "\n"
    "def _load_class(resources):\n"
    "    module = _import_slave_module(resources)\n"
    "    listing = os.path.join(resources, 'slaveclass.txt')\n"
    "    if os.path.isfile(listing):\n"
    "        name = _first_line(listing)\n"
    "        cls = getattr(module, name, None)\n"
    "        if not isinstance(cls, type):\n"
    "            raise LookupError(f'slave class {name!r} (named in slaveclass.txt) is '\n"
    "                              f'not a class of module {module.__name__!r}')\n"
    "        return cls\n"
    "    found = [obj for obj in vars(module).values()\n"
    "             if _is_slave_class(obj) and obj.__module__ == module.__name__]\n"
    "    if len(found) > 1:\n"
    "        concrete = [c for c in found if not inspect.isabstract(c)]\n"
    "        found = concrete or found\n"
    "    if len(found) > 1:\n"
    "        depth = max(len(c.__mro__) for c in found)\n"
    "        found = [c for c in found if len(c.__mro__) == depth]\n"
    "    if not found:\n"
    "        raise LookupError(f'module {module.__name__!r} defines no subclass of '\n"
    "                          'pythonfmu.Fmi2Slave')\n"
    "    if len(found) > 1:\n"
    "        names = ', '.join(sorted(c.__name__ for c in found))\n"
    "        raise LookupError(f'module {module.__name__!r} defines several Fmi2Slave '\n"
    "                          f'subclasses ({names}); name one in slaveclass.txt')\n"
    "    return found[0]\n";

static PyObject *g_loader = NULL; /* the loader module; guarded by the GIL */
static const char LOADER_NAME[] = "_fogcompass_fmi2_shim_loader";

/* The loader module is kept in sys.modules, not only in this library's static: a host that unloads
 * the binary after fmi2FreeInstance (fmpy does) and loads it again finds the one made before, so
 * a load/instantiate/free/unload cycle leaves nothing behind in the interpreter. */
static PyObject *get_loader(void)
{
    PyObject *module, *dict, *code, *result, *modules;
    if (g_loader != NULL) return g_loader;
    modules = PyImport_GetModuleDict(); /* borrowed */
    module = PyDict_GetItemString(modules, LOADER_NAME); /* borrowed */
    if (module != NULL && PyModule_Check(module)) {
        Py_INCREF(module);
        g_loader = module;
        return g_loader;
    }
    module = PyModule_New(LOADER_NAME);
    if (module == NULL) return NULL;
    dict = PyModule_GetDict(module); /* borrowed */
    if (PyDict_GetItemString(dict, "__builtins__") == NULL &&
        PyDict_SetItemString(dict, "__builtins__", PyEval_GetBuiltins()) != 0) {
        Py_DECREF(module);
        return NULL;
    }
    code = Py_CompileString(LOADER_SOURCE, "<fogcompass fmi2 shim loader>", Py_file_input);
    if (code == NULL) {
        Py_DECREF(module);
        return NULL;
    }
    result = PyEval_EvalCode(code, dict, dict);
    Py_DECREF(code);
    if (result == NULL) {
        Py_DECREF(module);
        return NULL;
    }
    Py_DECREF(result);
    if (g_loader == NULL) { /* another thread may have won while the code ran */
        if (PyDict_SetItemString(modules, LOADER_NAME, module) != 0) {
            Py_DECREF(module);
            return NULL;
        }
        g_loader = module;
    } else {
        Py_DECREF(module);
    }
    return g_loader;
}

/* ------------------------------------------------------------------------- */
/* Interpreter start-up (non-Python hosts)                                   */
/* ------------------------------------------------------------------------- */

static pthread_mutex_t g_init_lock = PTHREAD_MUTEX_INITIALIZER;
static const char *const g_search_paths[] = FOGCOMPASS_SEARCH_PATHS;
static const char *const g_site_dirs[] = FOGCOMPASS_SITE_DIRS;

static int status_failed(const Shim *s, PyStatus st, const char *what)
{
    if (!PyStatus_Exception(st)) return 0;
    shim_logf(s, fmi2Fatal, CAT_FATAL, "cannot start the Python interpreter (%s): %s%s%s", what,
              st.func != NULL ? st.func : "", st.func != NULL ? ": " : "",
              st.err_msg != NULL ? st.err_msg : "unknown error");
    return 1;
}

/* Called with g_init_lock held and Python not initialised. */
static int start_python(const Shim *s)
{
    PyPreConfig preconfig;
    PyConfig config;
    PyStatus st;
    size_t i;
    void *handle;

    /* The host loaded this binary (and libpython with it) RTLD_LOCAL;
     * numpy's extension modules need the C API in the global scope. */
    handle = dlopen(FOGCOMPASS_LIBPYTHON, RTLD_NOW | RTLD_GLOBAL);
    if (handle == NULL) {
        const char *err = dlerror();
        shim_logf(s, fmi2Fatal, CAT_FATAL, "cannot load %s: %s", FOGCOMPASS_LIBPYTHON,
                  err != NULL ? err : "unknown dlopen error");
        return -1;
    }
    /* The handle is kept open on purpose: libpython stays for the process. */

    PyPreConfig_InitIsolatedConfig(&preconfig);
    preconfig.utf8_mode = 1;
    st = Py_PreInitialize(&preconfig);
    if (status_failed(s, st, "pre-initialisation")) return -1;

    PyConfig_InitIsolatedConfig(&config);
    config.site_import = 1;
    config.install_signal_handlers = 0;
    config.parse_argv = 0;
    st = PyConfig_SetBytesString(&config, &config.home, FOGCOMPASS_PYTHONHOME);
    if (status_failed(s, st, "home")) goto fail;
    st = PyConfig_SetBytesString(&config, &config.executable, FOGCOMPASS_EXECUTABLE);
    if (status_failed(s, st, "executable")) goto fail;
    st = PyConfig_SetBytesString(&config, &config.program_name, FOGCOMPASS_EXECUTABLE);
    if (status_failed(s, st, "program name")) goto fail;
    config.module_search_paths_set = 1;
    for (i = 0; g_search_paths[i] != NULL; i++) {
        wchar_t *w = Py_DecodeLocale(g_search_paths[i], NULL);
        if (w == NULL) {
            shim_logf(s, fmi2Fatal, CAT_FATAL, "cannot decode module search path %s",
                      g_search_paths[i]);
            goto fail;
        }
        st = PyWideStringList_Append(&config.module_search_paths, w);
        PyMem_RawFree(w);
        if (status_failed(s, st, "module search path")) goto fail;
    }
    st = Py_InitializeFromConfig(&config);
    PyConfig_Clear(&config);
    if (status_failed(s, st, "initialisation")) return -1;

    /* Process the .pth files of the baked site directories (a venv's
     * site-packages is not found by site.main() from the base home). */
    {
        PyObject *site = PyImport_ImportModule("site");
        if (site == NULL) {
            PyErr_Clear();
        } else {
            for (i = 0; g_site_dirs[i] != NULL; i++) {
                PyObject *r = PyObject_CallMethod(site, "addsitedir", "s", g_site_dirs[i]);
                if (r == NULL)
                    PyErr_Clear();
                else
                    Py_DECREF(r);
            }
            Py_DECREF(site);
        }
    }
    /* Release the GIL; every entry point takes it with PyGILState_Ensure.
     * The interpreter is never finalised (see the file comment). */
    (void)PyEval_SaveThread();
    return 0;

fail:
    PyConfig_Clear(&config);
    return -1;
}

/* A host interpreter of another minor version would be called with this
 * version's ABI: refuse it. */
static int running_version_matches(const Shim *s)
{
    char expected[32];
    const char *running = Py_GetVersion();
    size_t n;
    snprintf(expected, sizeof expected, "%d.%d", FOGCOMPASS_PY_MAJOR, FOGCOMPASS_PY_MINOR);
    n = strlen(expected);
    if (running != NULL && strncmp(running, expected, n) == 0 &&
        !(running[n] >= '0' && running[n] <= '9'))
        return 1;
    shim_logf(s, fmi2Fatal, CAT_FATAL,
              "this FMU's binary was built for Python %s, but the host runs Python %s", expected,
              running != NULL ? running : "(unknown)");
    return 0;
}

static int ensure_python(const Shim *s)
{
    int rc = 0;
    if (!Py_IsInitialized()) {
        pthread_mutex_lock(&g_init_lock);
        if (!Py_IsInitialized()) rc = start_python(s);
        pthread_mutex_unlock(&g_init_lock);
    }
    if (rc == 0 && !running_version_matches(s)) rc = -1;
    return rc;
}

/* ------------------------------------------------------------------------- */
/* Resource URI                                                              */
/* ------------------------------------------------------------------------- */

static int hex_value(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

static int starts_with_ci(const char *s, const char *prefix)
{
    for (; *prefix != '\0'; s++, prefix++) {
        char a = *s, b = *prefix;
        if (a >= 'A' && a <= 'Z') a = (char)(a - 'A' + 'a');
        if (a != b) return 0;
    }
    return 1;
}

/* Decode file:///p, file://localhost/p, file:/p (and a bare path) into a
 * malloc'd filesystem path.  NULL and *why set on failure. */
static char *path_from_uri(const char *uri, const char **why)
{
    const char *p = uri;
    char *out, *q;
    size_t n;

    if (uri == NULL || uri[0] == '\0') {
        *why = "fmuResourceLocation is empty";
        return NULL;
    }
    if (starts_with_ci(p, "file:")) {
        p += 5;
        if (p[0] == '/' && p[1] == '/') {
            const char *host = p + 2, *slash = strchr(host, '/');
            size_t hn;
            if (slash == NULL) {
                *why = "fmuResourceLocation has no path after the host";
                return NULL;
            }
            hn = (size_t)(slash - host);
            if (hn != 0 && !(hn == 9 && starts_with_ci(host, "localhost"))) {
                *why = "fmuResourceLocation names a remote host; only local file URIs are supported";
                return NULL;
            }
            p = slash;
        }
    } else if (strstr(p, "://") != NULL) {
        *why = "fmuResourceLocation is not a file:// URI";
        return NULL;
    }
    n = strlen(p);
    out = (char *)malloc(n + 1);
    if (out == NULL) {
        *why = "out of memory";
        return NULL;
    }
    for (q = out; *p != '\0'; p++) {
        int hi, lo;
        if (*p == '%' && (hi = hex_value(p[1])) >= 0 && (lo = hex_value(p[2])) >= 0) {
            *q++ = (char)(hi * 16 + lo);
            p += 2;
        } else {
            *q++ = *p;
        }
    }
    *q = '\0';
#ifdef _WIN32
    if (out[0] == '/' && out[1] != '\0' && out[2] == ':') memmove(out, out + 1, strlen(out));
#endif
    n = strlen(out);
    while (n > 1 && out[n - 1] == '/') out[--n] = '\0';
    if (n == 0) {
        free(out);
        *why = "fmuResourceLocation has an empty path";
        return NULL;
    }
    return out;
}

/* ------------------------------------------------------------------------- */
/* Instance creation                                                         */
/* ------------------------------------------------------------------------- */

/* cls(instance_name=..., resources=..., visible=...) -> s->inst.  GIL held.
 * Returns 0, or -1 with a Python exception set. */
static int create_instance(Shim *s)
{
    PyObject *args, *kwargs, *name, *res, *inst;
    int rc = -1;
    args = PyTuple_New(0);
    kwargs = PyDict_New();
    name = PyUnicode_FromString(s->instance_name);
    res = PyUnicode_DecodeFSDefault(s->resources);
    if (args && kwargs && name && res && PyDict_SetItemString(kwargs, "instance_name", name) == 0 &&
        PyDict_SetItemString(kwargs, "resources", res) == 0 &&
        PyDict_SetItemString(kwargs, "visible", s->visible ? Py_True : Py_False) == 0) {
        inst = PyObject_Call(s->cls, args, kwargs);
        if (inst != NULL) {
            Py_XDECREF(s->inst);
            s->inst = inst;
            rc = 0;
        }
    }
    Py_XDECREF(args);
    Py_XDECREF(kwargs);
    Py_XDECREF(name);
    Py_XDECREF(res);
    return rc;
}

static void release_resources_path(Shim *s)
{
    PyObject *loader, *r;
    if (!s->path_acquired) return;
    s->path_acquired = 0;
    loader = get_loader();
    if (loader == NULL) {
        PyErr_Clear();
        return;
    }
    r = PyObject_CallMethod(loader, "release_path", "s", s->resources);
    if (r == NULL)
        PyErr_Clear();
    else
        Py_DECREF(r);
}

static void destroy_shim(Shim *s)
{
    if (s == NULL) return;
    free_strings(s);
    free(s->instance_name);
    free(s->resources);
    s->magic = 0;
    free(s);
}

/* ------------------------------------------------------------------------- */
/* Entry guard                                                               */
/* ------------------------------------------------------------------------- */

/* Validate c; NULL if unusable (logged when possible). */
static Shim *begin(fmi2Component c, const char *fname)
{
    Shim *s = as_shim(c);
    if (s == NULL) return NULL;
    if (s->inst == NULL) {
        shim_logf(s, fmi2Error, CAT_ERROR,
                  "%s: the Python slave instance does not exist (a previous fmi2Reset failed)",
                  fname);
        return NULL;
    }
    return s;
}

/* ========================================================================= */
/* FMI 2.0 API                                                               */
/* ========================================================================= */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    Shim *s = as_shim(c);
    (void)nCategories;
    (void)categories;
    if (s == NULL) return fmi2Error;
    s->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    Shim *s;
    const char *why = NULL;
    PyGILState_STATE gil;
    PyObject *loader, *r;
    (void)fmuGUID;

    s = (Shim *)calloc(1, sizeof *s);
    if (s == NULL) return NULL;
    s->magic = SHIM_INSTANCE_MAGIC;
    s->instance_name = dup_cstr(instanceName);
    if (functions != NULL) s->callbacks = *functions;
    s->logging_on = loggingOn ? 1 : 0;
    s->visible = visible ? 1 : 0;
    if (s->instance_name == NULL) {
        destroy_shim(s);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        shim_logf(s, fmi2Error, CAT_ERROR,
                  "fmi2Instantiate: this FMU supports co-simulation only (fmuType=%d, expected "
                  "fmi2CoSimulation=%d)",
                  (int)fmuType, (int)fmi2CoSimulation);
        destroy_shim(s);
        return NULL;
    }
    s->resources = path_from_uri(fmuResourceLocation, &why);
    if (s->resources == NULL) {
        shim_logf(s, fmi2Error, CAT_ERROR, "fmi2Instantiate: %s (fmuResourceLocation=%s)", why,
                  fmuResourceLocation != NULL ? fmuResourceLocation : "NULL");
        destroy_shim(s);
        return NULL;
    }
    if (ensure_python(s) != 0) {
        destroy_shim(s);
        return NULL;
    }

    gil = PyGILState_Ensure();
    loader = get_loader();
    if (loader == NULL) goto py_fail;
    r = PyObject_CallMethod(loader, "acquire_path", "s", s->resources);
    if (r == NULL) goto py_fail;
    Py_DECREF(r);
    s->path_acquired = 1;
    s->cls = PyObject_CallMethod(loader, "load_class", "s", s->resources);
    if (s->cls == NULL) goto py_fail;
    if (create_instance(s) != 0) goto py_fail;
    drain_log_queue(s);
    PyGILState_Release(gil);
    return s;

py_fail : {
    char *msg = take_exception_message();
    drain_log_queue(s);
    shim_log(s, fmi2Error, CAT_ERROR, msg);
    free(msg);
    Py_CLEAR(s->inst);
    Py_CLEAR(s->cls);
    release_resources_path(s);
    PyGILState_Release(gil);
    destroy_shim(s);
    return NULL;
}
}

void fmi2FreeInstance(fmi2Component c)
{
    Shim *s = as_shim(c);
    PyGILState_STATE gil;
    if (s == NULL) return;
    gil = PyGILState_Ensure();
    drain_log_queue(s);
    Py_CLEAR(s->inst);
    Py_CLEAR(s->cls);
    release_resources_path(s);
    if (PyErr_Occurred()) PyErr_Clear();
    PyGILState_Release(gil);
    destroy_shim(s);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Shim *s = begin(c, "fmi2SetupExperiment");
    PyGILState_STATE gil;
    PyObject *stop, *tol, *r = NULL;
    fmi2Status st;
    if (s == NULL) return fmi2Error;
    gil = PyGILState_Ensure();
    stop = stopTimeDefined ? PyFloat_FromDouble(stopTime) : (Py_INCREF(Py_None), Py_None);
    tol = toleranceDefined ? PyFloat_FromDouble(tolerance) : (Py_INCREF(Py_None), Py_None);
    if (stop != NULL && tol != NULL)
        r = PyObject_CallMethod(s->inst, "setup_experiment", "dOO", (double)startTime, stop, tol);
    Py_XDECREF(stop);
    Py_XDECREF(tol);
    st = r != NULL ? py_done(s, fmi2OK) : py_failed(s);
    Py_XDECREF(r);
    if (st == fmi2OK) s->last_successful_time = startTime;
    PyGILState_Release(gil);
    return st;
}

static fmi2Status call_simple(fmi2Component c, const char *fname, const char *method)
{
    Shim *s = begin(c, fname);
    PyGILState_STATE gil;
    PyObject *r;
    fmi2Status st;
    if (s == NULL) return fmi2Error;
    gil = PyGILState_Ensure();
    r = PyObject_CallMethod(s->inst, method, NULL);
    st = r != NULL ? py_done(s, fmi2OK) : py_failed(s);
    Py_XDECREF(r);
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    return call_simple(c, "fmi2EnterInitializationMode", "enter_initialization_mode");
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    return call_simple(c, "fmi2ExitInitializationMode", "exit_initialization_mode");
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    return call_simple(c, "fmi2Terminate", "terminate");
}

fmi2Status fmi2Reset(fmi2Component c)
{
    Shim *s = as_shim(c);
    PyGILState_STATE gil;
    fmi2Status st;
    if (s == NULL) return fmi2Error;
    gil = PyGILState_Ensure();
    drain_log_queue(s);
    Py_CLEAR(s->inst);
    free_strings(s);
    s->last_successful_time = 0.0;
    s->wants_to_terminate = 0;
    if (create_instance(s) == 0) {
        st = py_done(s, fmi2OK);
    } else {
        st = py_failed(s);
    }
    PyGILState_Release(gil);
    return st;
}

/* ------------------------------------------------------------------------- */
/* Getters and setters                                                       */
/* ------------------------------------------------------------------------- */

static PyObject *vr_list(const fmi2ValueReference vr[], size_t nvr)
{
    size_t i;
    PyObject *list = PyList_New((Py_ssize_t)nvr);
    if (list == NULL) return NULL;
    for (i = 0; i < nvr; i++) {
        PyObject *v = PyLong_FromUnsignedLong((unsigned long)vr[i]);
        if (v == NULL) {
            Py_DECREF(list);
            return NULL;
        }
        PyList_SET_ITEM(list, (Py_ssize_t)i, v);
    }
    return list;
}

/* Store item as values[i]; 0, or -1 with a Python exception set. */
typedef int (*OutConverter)(Shim *s, PyObject *item, void *values, size_t i,
                            fmi2ValueReference vr);
/* values[i] as a new Python object, or NULL with an exception set. */
typedef PyObject *(*InConverter)(const void *values, size_t i);

static int out_real(Shim *s, PyObject *item, void *values, size_t i, fmi2ValueReference vr)
{
    double v = PyFloat_AsDouble(item);
    (void)s;
    (void)vr;
    if (v == -1.0 && PyErr_Occurred()) return -1;
    ((fmi2Real *)values)[i] = v;
    return 0;
}

static int out_integer(Shim *s, PyObject *item, void *values, size_t i, fmi2ValueReference vr)
{
    long v = PyLong_AsLong(item);
    (void)s;
    if (v == -1 && PyErr_Occurred()) return -1;
    if (v < INT_MIN || v > INT_MAX) {
        PyErr_Format(PyExc_OverflowError,
                     "value %ld of value reference %u does not fit a 32-bit fmi2Integer", v,
                     (unsigned)vr);
        return -1;
    }
    ((fmi2Integer *)values)[i] = (fmi2Integer)v;
    return 0;
}

static int out_boolean(Shim *s, PyObject *item, void *values, size_t i, fmi2ValueReference vr)
{
    int v = PyObject_IsTrue(item);
    (void)s;
    (void)vr;
    if (v < 0) return -1;
    ((fmi2Boolean *)values)[i] = v ? fmi2True : fmi2False;
    return 0;
}

static int out_string(Shim *s, PyObject *item, void *values, size_t i, fmi2ValueReference vr)
{
    PyObject *text, *bytes;
    (void)vr;
    text = PyUnicode_Check(item) ? (Py_INCREF(item), item) : PyObject_Str(item);
    if (text == NULL) return -1;
    bytes = PyUnicode_AsUTF8String(text);
    Py_DECREF(text);
    if (bytes == NULL) return -1;
    s->strings[i] = dup_cstr(PyBytes_AS_STRING(bytes));
    Py_DECREF(bytes);
    if (s->strings[i] == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    ((fmi2String *)values)[i] = s->strings[i];
    return 0;
}

static PyObject *in_real(const void *values, size_t i)
{
    return PyFloat_FromDouble(((const fmi2Real *)values)[i]);
}

static PyObject *in_integer(const void *values, size_t i)
{
    return PyLong_FromLong((long)((const fmi2Integer *)values)[i]);
}

static PyObject *in_boolean(const void *values, size_t i)
{
    return PyBool_FromLong(((const fmi2Boolean *)values)[i] != fmi2False);
}

static PyObject *in_string(const void *values, size_t i)
{
    const char *v = ((const fmi2String *)values)[i];
    if (v == NULL) v = "";
    return PyUnicode_DecodeUTF8(v, (Py_ssize_t)strlen(v), "strict");
}

static fmi2Status get_values(fmi2Component c, const char *fname, const char *method,
                             const fmi2ValueReference vr[], size_t nvr, void *values,
                             OutConverter convert, int is_string)
{
    Shim *s = begin(c, fname);
    PyGILState_STATE gil;
    PyObject *vrs, *result = NULL, *seq = NULL;
    fmi2Status st;
    size_t i;
    if (s == NULL) return fmi2Error;
    if (is_string) {
        free_strings(s);
    }
    if (nvr == 0) return fmi2OK;
    if (vr == NULL || values == NULL) {
        shim_logf(s, fmi2Error, CAT_ERROR, "%s: vr or value is NULL with nvr=%lu", fname,
                  (unsigned long)nvr);
        return fmi2Error;
    }
    if (is_string) {
        s->strings = (char **)calloc(nvr, sizeof(char *));
        if (s->strings == NULL) {
            shim_logf(s, fmi2Error, CAT_ERROR, "%s: out of memory", fname);
            return fmi2Error;
        }
        s->n_strings = nvr;
    }
    gil = PyGILState_Ensure();
    vrs = vr_list(vr, nvr);
    if (vrs != NULL) {
        result = PyObject_CallMethod(s->inst, method, "O", vrs);
        Py_DECREF(vrs);
    }
    if (result != NULL) {
        seq = PySequence_Fast(result, "the slave's getter must return a sequence");
        if (seq != NULL && (size_t)PySequence_Fast_GET_SIZE(seq) != nvr) {
            PyErr_Format(PyExc_ValueError, "%s returned %zd values for %zu value references",
                         method, PySequence_Fast_GET_SIZE(seq), nvr);
            Py_CLEAR(seq);
        }
    }
    if (seq != NULL) {
        for (i = 0; i < nvr; i++) {
            if (convert(s, PySequence_Fast_GET_ITEM(seq, (Py_ssize_t)i), values, i, vr[i]) != 0)
                break;
        }
        if (i < nvr) Py_CLEAR(seq);
    }
    st = seq != NULL ? py_done(s, fmi2OK) : py_failed(s);
    Py_XDECREF(seq);
    Py_XDECREF(result);
    PyGILState_Release(gil);
    return st;
}

static fmi2Status set_values(fmi2Component c, const char *fname, const char *method,
                             const fmi2ValueReference vr[], size_t nvr, const void *values,
                             InConverter convert)
{
    Shim *s = begin(c, fname);
    PyGILState_STATE gil;
    PyObject *vrs = NULL, *vals = NULL, *r = NULL;
    fmi2Status st;
    size_t i;
    if (s == NULL) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (vr == NULL || values == NULL) {
        shim_logf(s, fmi2Error, CAT_ERROR, "%s: vr or value is NULL with nvr=%lu", fname,
                  (unsigned long)nvr);
        return fmi2Error;
    }
    gil = PyGILState_Ensure();
    vrs = vr_list(vr, nvr);
    vals = vrs != NULL ? PyList_New((Py_ssize_t)nvr) : NULL;
    if (vals != NULL) {
        for (i = 0; i < nvr; i++) {
            PyObject *v = convert(values, i);
            if (v == NULL) {
                Py_CLEAR(vals);
                break;
            }
            PyList_SET_ITEM(vals, (Py_ssize_t)i, v);
        }
    }
    if (vals != NULL) r = PyObject_CallMethod(s->inst, method, "OO", vrs, vals);
    Py_XDECREF(vrs);
    Py_XDECREF(vals);
    st = r != NULL ? py_done(s, fmi2OK) : py_failed(s);
    Py_XDECREF(r);
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    return get_values(c, "fmi2GetReal", "get_real", vr, nvr, value, out_real, 0);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    return get_values(c, "fmi2GetInteger", "get_integer", vr, nvr, value, out_integer, 0);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    return get_values(c, "fmi2GetBoolean", "get_boolean", vr, nvr, value, out_boolean, 0);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    return get_values(c, "fmi2GetString", "get_string", vr, nvr, (void *)value, out_string, 1);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    return set_values(c, "fmi2SetReal", "set_real", vr, nvr, value, in_real);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    return set_values(c, "fmi2SetInteger", "set_integer", vr, nvr, value, in_integer);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    return set_values(c, "fmi2SetBoolean", "set_boolean", vr, nvr, value, in_boolean);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    return set_values(c, "fmi2SetString", "set_string", vr, nvr, (const void *)value,
                      in_string);
}

/* ------------------------------------------------------------------------- */
/* FMU state                                                                 */
/* ------------------------------------------------------------------------- */

static ShimState *as_state(fmi2FMUstate state)
{
    ShimState *ss = (ShimState *)state;
    if (ss == NULL || ss->magic != SHIM_STATE_MAGIC) return NULL;
    return ss;
}

/* Put obj (a new reference, stolen) into *state, reusing an existing state. */
static int store_state(Shim *s, const char *fname, fmi2FMUstate *state, PyObject *obj)
{
    ShimState *ss;
    if (*state != NULL) {
        ss = as_state(*state);
        if (ss == NULL) {
            Py_DECREF(obj);
            shim_logf(s, fmi2Error, CAT_ERROR, "%s: *FMUstate is not a state of this FMU", fname);
            return -1;
        }
        Py_XDECREF(ss->obj);
        ss->obj = obj;
        return 0;
    }
    ss = (ShimState *)calloc(1, sizeof *ss);
    if (ss == NULL) {
        Py_DECREF(obj);
        shim_logf(s, fmi2Error, CAT_ERROR, "%s: out of memory", fname);
        return -1;
    }
    ss->magic = SHIM_STATE_MAGIC;
    ss->obj = obj;
    *state = ss;
    return 0;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    Shim *s = begin(c, "fmi2GetFMUstate");
    PyGILState_STATE gil;
    PyObject *obj;
    fmi2Status st;
    if (s == NULL) return fmi2Error;
    if (FMUstate == NULL) {
        shim_log(s, fmi2Error, CAT_ERROR, "fmi2GetFMUstate: FMUstate is NULL");
        return fmi2Error;
    }
    gil = PyGILState_Ensure();
    obj = PyObject_CallMethod(s->inst, "_get_fmu_state", NULL);
    if (obj == NULL) {
        st = py_failed(s);
    } else {
        st = py_done(s, fmi2OK);
        if (store_state(s, "fmi2GetFMUstate", FMUstate, obj) != 0) st = fmi2Error;
    }
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    Shim *s = begin(c, "fmi2SetFMUstate");
    ShimState *ss = as_state(FMUstate);
    PyGILState_STATE gil;
    PyObject *r;
    fmi2Status st;
    if (s == NULL) return fmi2Error;
    if (ss == NULL) {
        shim_log(s, fmi2Error, CAT_ERROR, "fmi2SetFMUstate: FMUstate is not a state of this FMU");
        return fmi2Error;
    }
    gil = PyGILState_Ensure();
    r = PyObject_CallMethod(s->inst, "_set_fmu_state", "O", ss->obj);
    st = r != NULL ? py_done(s, fmi2OK) : py_failed(s);
    Py_XDECREF(r);
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    Shim *s = as_shim(c);
    ShimState *ss;
    PyGILState_STATE gil;
    if (s == NULL) return fmi2Error;
    if (FMUstate == NULL || *FMUstate == NULL) return fmi2OK;
    ss = as_state(*FMUstate);
    if (ss == NULL) {
        shim_log(s, fmi2Error, CAT_ERROR, "fmi2FreeFMUstate: FMUstate is not a state of this FMU");
        return fmi2Error;
    }
    gil = PyGILState_Ensure();
    Py_CLEAR(ss->obj);
    PyGILState_Release(gil);
    ss->magic = 0;
    free(ss);
    *FMUstate = NULL;
    return fmi2OK;
}

/* cls._fmu_state_to_bytes(state) as a bytes object; NULL with an exception set. */
static PyObject *state_bytes(Shim *s, ShimState *ss)
{
    PyObject *r, *b;
    r = PyObject_CallMethod(s->cls, "_fmu_state_to_bytes", "O", ss->obj);
    if (r == NULL) return NULL;
    if (PyBytes_Check(r)) return r;
    b = PyBytes_FromObject(r);
    Py_DECREF(r);
    return b;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    Shim *s = begin(c, "fmi2SerializedFMUstateSize");
    ShimState *ss = as_state(FMUstate);
    PyGILState_STATE gil;
    PyObject *b;
    fmi2Status st;
    if (s == NULL) return fmi2Error;
    if (ss == NULL || size == NULL) {
        shim_log(s, fmi2Error, CAT_ERROR,
                 "fmi2SerializedFMUstateSize: FMUstate is not a state of this FMU or size is NULL");
        return fmi2Error;
    }
    gil = PyGILState_Ensure();
    b = state_bytes(s, ss);
    if (b != NULL) {
        *size = (size_t)PyBytes_GET_SIZE(b);
        st = py_done(s, fmi2OK);
        Py_DECREF(b);
    } else {
        st = py_failed(s);
    }
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size)
{
    Shim *s = begin(c, "fmi2SerializeFMUstate");
    ShimState *ss = as_state(FMUstate);
    PyGILState_STATE gil;
    PyObject *b;
    fmi2Status st;
    if (s == NULL) return fmi2Error;
    if (ss == NULL || (serializedState == NULL && size > 0)) {
        shim_log(s, fmi2Error, CAT_ERROR,
                 "fmi2SerializeFMUstate: FMUstate is not a state of this FMU or the buffer is NULL");
        return fmi2Error;
    }
    gil = PyGILState_Ensure();
    b = state_bytes(s, ss);
    if (b != NULL && (size_t)PyBytes_GET_SIZE(b) > size) {
        PyErr_Format(PyExc_ValueError,
                     "the serialized FMU state has %zd bytes but the buffer holds only %zu",
                     PyBytes_GET_SIZE(b), size);
        Py_CLEAR(b);
    }
    if (b != NULL) {
        memcpy(serializedState, PyBytes_AS_STRING(b), (size_t)PyBytes_GET_SIZE(b));
        st = py_done(s, fmi2OK);
        Py_DECREF(b);
    } else {
        st = py_failed(s);
    }
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    Shim *s = begin(c, "fmi2DeSerializeFMUstate");
    PyGILState_STATE gil;
    PyObject *b, *obj = NULL;
    fmi2Status st;
    if (s == NULL) return fmi2Error;
    if (FMUstate == NULL || (serializedState == NULL && size > 0)) {
        shim_log(s, fmi2Error, CAT_ERROR,
                 "fmi2DeSerializeFMUstate: FMUstate or serializedState is NULL");
        return fmi2Error;
    }
    gil = PyGILState_Ensure();
    b = PyBytes_FromStringAndSize(serializedState, (Py_ssize_t)size);
    if (b != NULL) {
        obj = PyObject_CallMethod(s->cls, "_fmu_state_from_bytes", "O", b);
        Py_DECREF(b);
    }
    if (obj == NULL) {
        st = py_failed(s);
    } else {
        st = py_done(s, fmi2OK);
        if (store_state(s, "fmi2DeSerializeFMUstate", FMUstate, obj) != 0) st = fmi2Error;
    }
    PyGILState_Release(gil);
    return st;
}

/* ------------------------------------------------------------------------- */
/* Unsupported                                                               */
/* ------------------------------------------------------------------------- */

static fmi2Status unsupported(fmi2Component c, const char *fname)
{
    Shim *s = as_shim(c);
    shim_logf(s, fmi2Error, CAT_ERROR, "%s is not supported by this FMU", fname);
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    return unsupported(c, "fmi2CancelStep (fmi2DoStep never returns fmi2Pending)");
}

/* ------------------------------------------------------------------------- */
/* Stepping and status                                                       */
/* ------------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Shim *s = begin(c, "fmi2DoStep");
    PyGILState_STATE gil;
    PyObject *r;
    fmi2Status st;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (s == NULL) return fmi2Error;
    gil = PyGILState_Ensure();
    r = PyObject_CallMethod(s->inst, "do_step", "dd", (double)currentCommunicationPoint,
                            (double)communicationStepSize);
    if (r == NULL) {
        st = py_failed(s);
    } else {
        int accepted = r == Py_None ? 0 : PyObject_IsTrue(r);
        if (accepted < 0) {
            st = py_failed(s);
        } else if (accepted) {
            s->last_successful_time = currentCommunicationPoint + communicationStepSize;
            st = py_done(s, fmi2OK);
        } else {
            s->last_successful_time = currentCommunicationPoint;
            s->wants_to_terminate = 1;
            st = py_done(s, fmi2Discard);
            if (r == Py_None)
                shim_log(s, fmi2Warning, CAT_WARNING,
                         "fmi2DoStep: do_step returned None; it must return True to accept the "
                         "step (treated as False: fmi2Discard)");
        }
        Py_DECREF(r);
    }
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    Shim *sh = as_shim(c);
    (void)value;
    shim_logf(sh, fmi2Discard, CAT_ALL,
              "fmi2GetStatus(kind=%d): no asynchronous step is ever pending", (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Shim *sh = as_shim(c);
    if (sh == NULL) return fmi2Error;
    if (s == fmi2LastSuccessfulTime && value != NULL) {
        *value = sh->last_successful_time;
        return fmi2OK;
    }
    shim_logf(sh, fmi2Discard, CAT_ALL, "fmi2GetRealStatus: status kind %d is not provided",
              (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    Shim *sh = as_shim(c);
    (void)value;
    shim_logf(sh, fmi2Discard, CAT_ALL, "fmi2GetIntegerStatus: status kind %d is not provided",
              (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    Shim *sh = as_shim(c);
    if (sh == NULL) return fmi2Error;
    if (s == fmi2Terminated && value != NULL) {
        *value = sh->wants_to_terminate ? fmi2True : fmi2False;
        return fmi2OK;
    }
    shim_logf(sh, fmi2Discard, CAT_ALL, "fmi2GetBooleanStatus: status kind %d is not provided",
              (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    Shim *sh = as_shim(c);
    (void)value;
    shim_logf(sh, fmi2Discard, CAT_ALL, "fmi2GetStringStatus: status kind %d is not provided",
              (int)s);
    return fmi2Discard;
}
