/* The native entry point of every pza-cosim FMU on Linux: binaries/linux64/<modelIdentifier>.so.
 *
 * pythonfmu 0.7.0's binary (packed beside this one as libpythonfmu-export.so) is the FMU's real
 * implementation, but on its own it
 *   - does not link libpython, so a host without Python in it fails at dlopen
 *     ("undefined symbol: _Py_NoneStruct", PythonFMU issue #202), and
 *   - corrupts the heap at process exit: its static std::shared_ptr<PyState> is destroyed by the
 *     C++ exit handlers first, then its ELF destructor (onLibraryUnload) assigns nullptr to the
 *     destroyed pointer and releases the freed control block a second time.
 * This loader, written for that reason (docs/pythonfmu-workarounds.md), exports the FMI 2.0
 * functions and, at the first fmi2Instantiate:
 *   1. uses the Python already in the process (a Python host, or libpython preloaded); otherwise
 *      finds an interpreter (PZA_FMU_PYTHON, else the one the FMU was built with, else python3 on
 *      PATH), asks it for its shared libpython, home and sys.path, loads libpython with
 *      RTLD_GLOBAL and initializes it (no signal handlers; never finalized, so no interpreter
 *      teardown can run at the host's exit);
 *   2. loads pythonfmu's binary from its own folder and forwards every FMI call to it;
 *   3. registers an exit handler that runs before pythonfmu's C++ exit handlers and releases its
 *      PyState while the pointer is alive, so that the late ELF destructor finds it empty.
 * When no usable interpreter is found, fmi2Instantiate returns NULL after logging what to
 * install or set.  Only libc and libdl are used; the FMI types come from the standard headers.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <pthread.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "fmi2Functions.h"

#ifndef PZA_BUILD_PYTHON
#define PZA_BUILD_PYTHON ""
#endif

#define EXPORT __attribute__((visibility("default")))
#define IMPLEMENTATION "libpythonfmu-export.so"
#define OVERRIDE_VARIABLE "PZA_FMU_PYTHON"

extern char **environ;

static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static void *implementation = NULL;
static char problem[4096];

/* ------------------------------------------------------------------ FMI functions of pythonfmu */
#define FMI_FUNCTIONS(X) \
    X(fmi2SetDebugLogging) X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetupExperiment) \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2Reset) \
    X(fmi2GetReal) X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetReal) \
    X(fmi2SetInteger) X(fmi2SetBoolean) X(fmi2SetString) X(fmi2GetFMUstate) X(fmi2SetFMUstate) \
    X(fmi2FreeFMUstate) X(fmi2SerializedFMUstateSize) X(fmi2SerializeFMUstate) \
    X(fmi2DeSerializeFMUstate) X(fmi2GetDirectionalDerivative) X(fmi2SetRealInputDerivatives) \
    X(fmi2GetRealOutputDerivatives) X(fmi2DoStep) X(fmi2CancelStep) X(fmi2GetStatus) \
    X(fmi2GetRealStatus) X(fmi2GetIntegerStatus) X(fmi2GetBooleanStatus) X(fmi2GetStringStatus)

#define DECLARE(name) static name##TYPE *p_##name = NULL;
FMI_FUNCTIONS(DECLARE)

/* ------------------------------------------------------------------ the Python C API we call */
typedef int py_is_initialized_t(void);
typedef void py_initialize_ex_t(int);
typedef int py_run_simple_string_flags_t(const char *, void *);
typedef void *py_eval_save_thread_t(void);

static void fail(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(problem, sizeof problem, fmt, ap);
    va_end(ap);
}

static int is_executable(const char *path)
{
    struct stat st;
    return path && *path && stat(path, &st) == 0 && S_ISREG(st.st_mode) && access(path, X_OK) == 0;
}

/* the first python3 on PATH, into out */
static int find_on_path(const char *name, char *out, size_t size)
{
    const char *path = getenv("PATH");
    if (!path) return 0;
    while (*path) {
        const char *end = strchr(path, ':');
        size_t len = end ? (size_t)(end - path) : strlen(path);
        if (len > 0 && len + strlen(name) + 2 < size) {
            memcpy(out, path, len);
            out[len] = '/';
            strcpy(out + len + 1, name);
            if (is_executable(out)) return 1;
        }
        if (!end) break;
        path = end + 1;
    }
    return 0;
}

/* What an interpreter says of itself: one "PZA:key value" line per fact. */
static const char QUERY[] =
    "import os, sys, sysconfig\n"
    "v = sysconfig.get_config_var\n"
    "print('PZA:version %d.%d' % sys.version_info[:2])\n"
    "libdir = v('LIBDIR') or ''\n"
    "lib = ''\n"
    "for name in (v('INSTSONAME'), v('LDLIBRARY'), 'libpython%d.%d.so' % sys.version_info[:2]):\n"
    "    for folder in (libdir, os.path.join(libdir, v('MULTIARCH') or '')):\n"
    "        if name and '.so' in name and os.path.isfile(os.path.join(folder, name)):\n"
    "            lib = lib or os.path.join(folder, name)\n"
    "print('PZA:lib ' + lib)\n"
    "home = sys.base_prefix\n"
    "if sys.base_exec_prefix != sys.base_prefix: home += ':' + sys.base_exec_prefix\n"
    "print('PZA:home ' + home)\n"
    "print('PZA:path ' + repr([p for p in sys.path if p]))\n"
    "print('PZA:executable ' + repr(sys.executable))\n"
    "try:\n"
    "    import numpy, scipy\n"
    "    print('PZA:ok numpy %s scipy %s' % (numpy.__version__, scipy.__version__))\n"
    "except Exception as e:\n"
    "    print('PZA:missing %r' % (e,))\n";

struct interpreter {
    char version[32], lib[PATH_MAX], home[2 * PATH_MAX + 2], executable[PATH_MAX + 16];
    char *path; /* repr of sys.path, malloc'ed */
    char missing[512];
    int ok;
};

static void take(struct interpreter *it, char *line)
{
    char *nl = strchr(line, '\n');
    if (nl) *nl = '\0';
#define FIELD(key, dest) \
    if (strncmp(line, "PZA:" key " ", strlen(key) + 5) == 0) { \
        snprintf(dest, sizeof dest, "%s", line + strlen(key) + 5); return; }
    FIELD("version", it->version)
    FIELD("lib", it->lib)
    FIELD("home", it->home)
    FIELD("executable", it->executable)
    FIELD("missing", it->missing)
#undef FIELD
    if (strncmp(line, "PZA:path ", 9) == 0) { free(it->path); it->path = strdup(line + 9); }
    else if (strncmp(line, "PZA:ok ", 7) == 0) it->ok = 1;
}

/* Run `python -c QUERY` (no shell) and parse what it prints. */
static int ask(const char *python, struct interpreter *it)
{
    int fds[2];
    pid_t pid;
    posix_spawn_file_actions_t actions;
    char *argv[] = {(char *)python, "-c", (char *)QUERY, NULL};
    memset(it, 0, sizeof *it);
    if (pipe(fds) != 0) return 0;
    fcntl(fds[0], F_SETFD, FD_CLOEXEC);
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_adddup2(&actions, fds[1], 1);
    posix_spawn_file_actions_addopen(&actions, 2, "/dev/null", O_WRONLY, 0);
    posix_spawn_file_actions_addclose(&actions, fds[1]);
    int rc = posix_spawn(&pid, python, &actions, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&actions);
    close(fds[1]);
    if (rc != 0) { close(fds[0]); return 0; }
    FILE *out = fdopen(fds[0], "r");
    char *line = NULL;
    size_t cap = 0;
    while (out && getline(&line, &cap, out) > 0) take(it, line);
    free(line);
    if (out) fclose(out); else close(fds[0]);
    int status = 0;
    while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {}
    return it->version[0] != '\0';
}

/* Load and start the interpreter `it` describes, in this process. */
static int start(const char *python, struct interpreter *it)
{
    void *lib = dlopen(it->lib, RTLD_NOW | RTLD_GLOBAL);
    if (!lib) {
        fail("cannot load %s (the shared library of the Python at %s): %s", it->lib, python,
             dlerror());
        return 0;
    }
    py_is_initialized_t *is_initialized = (py_is_initialized_t *)dlsym(lib, "Py_IsInitialized");
    py_initialize_ex_t *initialize = (py_initialize_ex_t *)dlsym(lib, "Py_InitializeEx");
    py_run_simple_string_flags_t *run =
        (py_run_simple_string_flags_t *)dlsym(lib, "PyRun_SimpleStringFlags");
    py_eval_save_thread_t *save_thread = (py_eval_save_thread_t *)dlsym(lib, "PyEval_SaveThread");
    if (!is_initialized || !initialize || !run || !save_thread) {
        fail("%s is not a Python 3 runtime library (Py_InitializeEx missing)", it->lib);
        return 0;
    }
    if (is_initialized()) return 1;
    /* The interpreter's own home, for the initialization only: the host's environment is left
     * as it was. */
    const char *old = getenv("PYTHONHOME");
    char *saved = old ? strdup(old) : NULL;
    setenv("PYTHONHOME", it->home, 1);
    initialize(0); /* 0: leave the host's signal handlers alone */
    if (saved) { setenv("PYTHONHOME", saved, 1); free(saved); } else unsetenv("PYTHONHOME");
    size_t size = strlen(it->path) + strlen(it->executable) + 64;
    char *code = malloc(size);
    /* it->executable is already a Python literal (repr); the path list too */
    snprintf(code, size, "import sys\nsys.path[:] = %s\nsys.executable = %s\n", it->path,
             it->executable);
    int rc = run(code, NULL);
    free(code);
    save_thread(); /* let every thread take the GIL as pythonfmu does (PyGILState_Ensure) */
    if (rc != 0) {
        fail("the Python at %s started, but setting its sys.path failed", python);
        return 0;
    }
    return 1;
}

static int ensure_python(void)
{
    py_is_initialized_t *in_process = (py_is_initialized_t *)dlsym(RTLD_DEFAULT,
                                                                   "Py_IsInitialized");
    if (in_process) { /* a Python host, or a libpython preloaded by the user */
        if (!in_process()) {
            /* preloaded, not started: start it here (as pythonfmu would, but without signal
             * handlers and never finalized), configured by the user's PYTHONHOME/PYTHONPATH */
            py_initialize_ex_t *initialize =
                (py_initialize_ex_t *)dlsym(RTLD_DEFAULT, "Py_InitializeEx");
            py_eval_save_thread_t *save_thread =
                (py_eval_save_thread_t *)dlsym(RTLD_DEFAULT, "PyEval_SaveThread");
            if (!initialize || !save_thread) {
                fail("the libpython in this process lacks Py_InitializeEx");
                return 0;
            }
            initialize(0);
            save_thread();
        }
        return 1;
    }
    const char *override = getenv(OVERRIDE_VARIABLE);
    char found[PATH_MAX];
    const char *candidates[3];
    const char *sources[3];
    int n = 0;
    if (override && *override) {
        candidates[n] = override;
        sources[n++] = OVERRIDE_VARIABLE;
    } else {
        if (is_executable(PZA_BUILD_PYTHON)) {
            candidates[n] = PZA_BUILD_PYTHON;
            sources[n++] = "the interpreter the FMU was built with";
        }
        if (find_on_path("python3", found, sizeof found)) {
            candidates[n] = found;
            sources[n++] = "python3 on PATH";
        }
    }
    char tried[2048] = "";
    for (int i = 0; i < n; ++i) {
        struct interpreter it;
        size_t used = strlen(tried);
        if (!ask(candidates[i], &it)) {
            snprintf(tried + used, sizeof tried - used, "; %s (%s) does not run", candidates[i],
                     sources[i]);
        } else if (!it.ok) {
            snprintf(tried + used, sizeof tried - used,
                     "; %s (%s, Python %s) cannot import numpy and scipy (%s): pip install numpy "
                     "scipy", candidates[i], sources[i], it.version, it.missing);
        } else if (!it.lib[0]) {
            snprintf(tried + used, sizeof tried - used,
                     "; %s (%s, Python %s) has no shared libpython (built without "
                     "--enable-shared; on Debian/Ubuntu: apt-get install libpython%s)",
                     candidates[i], sources[i], it.version, it.version);
        } else {
            int started = start(candidates[i], &it);
            free(it.path);
            if (started) return 1;
            snprintf(tried + used, sizeof tried - used, "; %s", problem);
            continue;
        }
        free(it.path);
    }
    if (n == 0)
        fail("no Python interpreter found: this FMU runs its model in Python 3 (3.9-3.13) with "
             "numpy and scipy; install python3 with numpy and scipy on PATH, or set %s to the "
             "python executable to use", OVERRIDE_VARIABLE);
    else
        fail("no usable Python interpreter%s; set %s to a python3 with numpy and scipy and a "
             "shared libpython", tried, OVERRIDE_VARIABLE);
    return 0;
}

static void release_pythonfmu(void)
{
    /* Registered after pythonfmu's binary was loaded, so it runs before that binary's C++ exit
     * handlers: finalizePythonInterpreter() releases the PyState while the shared_ptr is still
     * alive.  Runs at the host's exit, or when the host unloads this library (then pythonfmu's
     * binary, loaded for this FMU only, is unloaded with it: a host that loads an FMU many
     * times does not accumulate copies). */
    if (!implementation) return;
    void (*finalize)(void) = (void (*)(void))dlsym(implementation, "finalizePythonInterpreter");
    if (finalize) finalize();
    dlclose(implementation);
    implementation = NULL;
}

static int load(void)
{
    if (implementation) return 1;
    if (!ensure_python()) return 0;
    Dl_info info;
    if (!dladdr((void *)&load, &info) || !info.dli_fname) {
        fail("cannot tell where this FMU's binary lies (dladdr failed)");
        return 0;
    }
    char path[PATH_MAX];
    snprintf(path, sizeof path, "%s", info.dli_fname);
    char *slash = strrchr(path, '/');
    if (slash) slash[1] = '\0'; else path[0] = '\0';
    strncat(path, IMPLEMENTATION, sizeof path - strlen(path) - 1);
    void *handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!handle) {
        fail("cannot load the FMU's implementation %s: %s", path, dlerror());
        return 0;
    }
#define RESOLVE(name) p_##name = (name##TYPE *)dlsym(handle, #name);
    FMI_FUNCTIONS(RESOLVE)
    if (!p_fmi2Instantiate || !p_fmi2FreeInstance || !p_fmi2DoStep) {
        fail("%s lacks the FMI 2.0 functions", path);
        return 0;
    }
    implementation = handle;
    atexit(release_pythonfmu);
    return 1;
}

/* ------------------------------------------------------------------ exported FMI 2.0 functions */
EXPORT const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
EXPORT const char *fmi2GetVersion(void) { return fmi2Version; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                                     fmi2String fmuGUID, fmi2String fmuResourceLocation,
                                     const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                     fmi2Boolean loggingOn)
{
    pthread_mutex_lock(&lock);
    int loaded = load();
    pthread_mutex_unlock(&lock);
    if (!loaded) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError", "%s", problem);
        return NULL;
    }
    return p_fmi2Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, functions,
                             visible, loggingOn);
}

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    if (p_fmi2FreeInstance) p_fmi2FreeInstance(c);
}

/* every other function takes the component that fmi2Instantiate returned */
#define FORWARD(name, params, args) \
    EXPORT fmi2Status name params { return p_##name ? p_##name args : fmi2Error; }

FORWARD(fmi2SetDebugLogging, (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]),
        (c, on, n, cat))
FORWARD(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,
                              fmi2Boolean stopDef, fmi2Real stop),
        (c, tolDef, tol, start, stopDef, stop))
FORWARD(fmi2EnterInitializationMode, (fmi2Component c), (c))
FORWARD(fmi2ExitInitializationMode, (fmi2Component c), (c))
FORWARD(fmi2Terminate, (fmi2Component c), (c))
FORWARD(fmi2Reset, (fmi2Component c), (c))
FORWARD(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]),
        (c, vr, n, v))
FORWARD(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2Integer v[]), (c, vr, n, v))
FORWARD(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2Boolean v[]), (c, vr, n, v))
FORWARD(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                        fmi2String v[]), (c, vr, n, v))
FORWARD(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                      const fmi2Real v[]), (c, vr, n, v))
FORWARD(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2Integer v[]), (c, vr, n, v))
FORWARD(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2Boolean v[]), (c, vr, n, v))
FORWARD(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                        const fmi2String v[]), (c, vr, n, v))
FORWARD(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
FORWARD(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (c, s))
FORWARD(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
FORWARD(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *n), (c, s, n))
FORWARD(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n),
        (c, s, b, n))
FORWARD(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t n,
                                  fmi2FMUstate *s), (c, b, n, s))
FORWARD(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                       const fmi2ValueReference z[], size_t nz,
                                       const fmi2Real dv[], fmi2Real dz[]),
        (c, u, nu, z, nz, dv, dz))
FORWARD(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Integer order[], const fmi2Real v[]),
        (c, vr, n, order, v))
FORWARD(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], fmi2Real v[]),
        (c, vr, n, order, v))
FORWARD(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior),
        (c, t, h, noSetPrior))
FORWARD(fmi2CancelStep, (fmi2Component c), (c))
FORWARD(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (c, k, v))
FORWARD(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (c, k, v))
FORWARD(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v),
        (c, k, v))
FORWARD(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v),
        (c, k, v))
FORWARD(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v),
        (c, k, v))
