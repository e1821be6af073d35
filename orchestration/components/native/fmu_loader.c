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
 * At every fmi2Instantiate it also does what pythonfmu 0.7.0 gets wrong on the host's side
 * (docs/fmus.md, "How an FMU finds its interpreter"):
 *   4. the interpreter must be CPython >= 3.9 that imports numpy and scipy, checked before the
 *      first instance (also a Python host's own interpreter);
 *   5. the resource location is read as a file URI (percent-decoded; a plain path or an
 *      unencoded file:// URI too), checked to hold the FMU's script, and passed on as a path
 *      pythonfmu reads back unchanged (it decodes only "%20" and makes a str of UTF-8 bytes):
 *      the path itself, or /proc/self/fd/N of the FMU's folder when the path could not survive;
 *   6. the sys.path entry pythonfmu inserts for an instance is taken back when it is freed;
 *   7. the host's GUID must be the FMU's (resources/fmu_guid.txt, written by the build).
 * And after it (issue 26: pythonfmu takes whatever it is given):
 *   8. a call on an instance it did not return or freed already (a second fmi2FreeInstance
 *      included) is refused with a logged reason, never passed on (see "live instances");
 *   9. a serialized state is sealed with its length and a checksum, checked when it is
 *      deserialized (see "sealed serialized states").
 * When the FMU cannot run, fmi2Instantiate returns NULL after logging one line (category
 * logStatusError, whatever loggingOn) that says what to install or set.  Only libc and libdl
 * are used; the FMI types come from the standard headers.
 *
 * Everything up to the exported FMI 2.0 functions is shared with the FMI 3.0 loader
 * (fmu3_loader.c, for pythonfmu3's binary), which defines PZA_FMI3, its FMI_FUNCTIONS and
 * IMPLEMENTATION_NAME and includes this file; without PZA_FMI3 this file is the FMI 2.0 loader,
 * compiled as it was before the FMI 3.0 one existed.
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

#ifndef PZA_FMI3
#include "fmi2Functions.h"
#endif

#ifndef PZA_BUILD_PYTHON
#define PZA_BUILD_PYTHON ""
#endif

#define EXPORT __attribute__((visibility("default")))
#define IMPLEMENTATION "libpythonfmu-export.so"
#ifndef PZA_FMI3
#define IMPLEMENTATION_NAME "pythonfmu" /* in messages */
#define FMI_NAME "FMI 2.0"
#define IMPLEMENTATION_FLAGS 0 /* dlopen flags of pythonfmu's binary beyond RTLD_NOW|LOCAL */
#define INSTANTIATE_CALL "fmi2Instantiate"
#define FREE_CALL "fmi2FreeInstance"
#define GUID_ATTRIBUTE "guid" /* of the modelDescription */
#define GUID_NAME "fmuGUID"   /* the argument of fmi2Instantiate, in messages */
#define LOCATION_NAME "fmuResourceLocation" /* its argument naming the resources folder */
#define LOCATION_WANTED "the file:// URI of the resources folder of the unpacked FMU"
#endif
#define OVERRIDE_VARIABLE "PZA_FMU_PYTHON"
/* the oldest Python the FMUs' sources run on (docs/fmus.md) */
#define MIN_MAJOR 3
#define MIN_MINOR 9

extern char **environ;

static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static void *implementation = NULL;
static char problem[4096];

/* ------------------------------------------------------------------ FMI functions of pythonfmu */
#ifndef PZA_FMI3
#define FMI_MISSING (!p_fmi2Instantiate || !p_fmi2FreeInstance || !p_fmi2DoStep)
#define FMI_FUNCTIONS(X) \
    X(fmi2SetDebugLogging) X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetupExperiment) \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2Reset) \
    X(fmi2GetReal) X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetReal) \
    X(fmi2SetInteger) X(fmi2SetBoolean) X(fmi2SetString) X(fmi2GetFMUstate) X(fmi2SetFMUstate) \
    X(fmi2FreeFMUstate) X(fmi2SerializedFMUstateSize) X(fmi2SerializeFMUstate) \
    X(fmi2DeSerializeFMUstate) X(fmi2GetDirectionalDerivative) X(fmi2SetRealInputDerivatives) \
    X(fmi2GetRealOutputDerivatives) X(fmi2DoStep) X(fmi2CancelStep) X(fmi2GetStatus) \
    X(fmi2GetRealStatus) X(fmi2GetIntegerStatus) X(fmi2GetBooleanStatus) X(fmi2GetStringStatus)
#endif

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

/* What the FMUs need of an interpreter, as Python that leaves in `missing` the modules it cannot
 * give them and in `why` one line per module saying why: numpy, and scipy with scipy.linalg
 * (found, not imported: 0.5 s and 29 MB; the FMUs that need it import it).  Part of QUERY (an
 * interpreter to start) and of CHECK (the one this process runs in). */
#define NEEDED_MODULES \
    "missing, why = [], []\n" \
    "for name in ('numpy', 'scipy'):\n" \
    "    try:\n" \
    "        __import__(name)\n" \
    "        if name == 'scipy':\n" \
    "            import importlib.util\n" \
    "            if importlib.util.find_spec('scipy.linalg') is None:\n" \
    "                raise ImportError('scipy has no scipy.linalg')\n" \
    "    except Exception as e:\n" \
    "        missing.append(name)\n" \
    "        why.append(('%s: %s' % (type(e).__name__, e)).replace('\\n', ' '))\n"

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
    NEEDED_MODULES
    "if missing:\n"
    "    print('PZA:missing ' + ' '.join(missing) + '|' + '; '.join(why))\n"
    "else:\n"
    "    print('PZA:ok')\n";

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
    else if (strncmp(line, "PZA:ok", 6) == 0 && (line[6] == '\0' || line[6] == ' ')) it->ok = 1;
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

/* Python's own UTF-8 mode (PEP 540) for an interpreter this loader starts: its filesystem
 * encoding is then UTF-8 under any locale (under LANG=C it was ASCII, and a non-ASCII FMU folder
 * failed with a UnicodeEncodeError), as `python3` itself does under the C locale.  Py_InitializeEx
 * ignores PYTHONUTF8; the global flag is read by it in 3.7-3.13. */
static void utf8_mode(void *lib)
{
    int *flag = (int *)dlsym(lib, "Py_UTF8Mode");
    if (flag && *flag == 0) *flag = 1;
}

/* "3.11" -> 1 when at least MIN_MAJOR.MIN_MINOR (an unreadable version counts as too old) */
static int recent_enough(const char *version)
{
    int major = 0, minor = 0;
    if (sscanf(version, "%d.%d", &major, &minor) != 2) return 0;
    return major > MIN_MAJOR || (major == MIN_MAJOR && minor >= MIN_MINOR);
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
    utf8_mode(lib);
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
            utf8_mode(RTLD_DEFAULT);
            initialize(0);
            save_thread();
        }
        return 1;
    }
    const char *override = getenv(OVERRIDE_VARIABLE);
    char found[PATH_MAX], named[PATH_MAX];
    const char *candidates[3];
    const char *sources[3];
    int n = 0;
    if (override && *override) {
        if (!strchr(override, '/')) { /* a bare name: looked up on PATH, as a shell would */
            if (!find_on_path(override, named, sizeof named)) {
                fail("%s=%s: '%s' is not found on PATH (%s); set %s to the full path of a "
                     "python3 executable (3.9 or newer, with numpy and scipy), for example "
                     "/usr/bin/python3", OVERRIDE_VARIABLE, override, override,
                     getenv("PATH") ? getenv("PATH") : "not set", OVERRIDE_VARIABLE);
                return 0;
            }
            candidates[n] = named;
        } else {
            candidates[n] = override;
        }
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
    char tried[3072] = "";
    for (int i = 0; i < n; ++i) {
        struct interpreter it;
        size_t used = strlen(tried);
        char *why = NULL;
        if (!ask(candidates[i], &it)) {
            snprintf(tried + used, sizeof tried - used, "; %s (%s) does not run%s",
                     candidates[i], sources[i],
                     is_executable(candidates[i]) ? "" : ": no such executable file");
        } else if (!recent_enough(it.version)) {
            snprintf(tried + used, sizeof tried - used,
                     "; %s (%s) is Python %s, older than the FMUs support (Python %d.%d or "
                     "newer)", candidates[i], sources[i], it.version, MIN_MAJOR, MIN_MINOR);
        } else if (!it.ok) {
            /* it.missing: "numpy scipy|ModuleNotFoundError: ..." */
            why = strchr(it.missing, '|');
            if (why) *why++ = '\0';
            snprintf(tried + used, sizeof tried - used,
                     "; %s (%s, Python %s) cannot import %s (%s): pip install %s",
                     candidates[i], sources[i], it.version,
                     strcmp(it.missing, "numpy scipy") == 0 ? "numpy and scipy" : it.missing,
                     why ? why : "no reason given", it.missing);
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
        fail("no usable Python interpreter%s; set %s to a python3 (3.9 or newer) with numpy "
             "and scipy and a shared libpython", tried, OVERRIDE_VARIABLE);
    return 0;
}

static void release_pythonfmu(void)
{
    /* Registered after pythonfmu's binary was loaded, so it runs before that binary's C++ exit
     * handlers: finalizePythonInterpreter() releases the PyState while the shared_ptr is still
     * alive.  Runs at the host's exit, or when the host unloads this library with no instance
     * alive (then pythonfmu's binary, loaded for this FMU only, is unloaded with it: a host
     * that loads an FMU many times does not accumulate copies; see hold_self). */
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
    void *handle = dlopen(path, RTLD_NOW | RTLD_LOCAL | IMPLEMENTATION_FLAGS);
    if (!handle) {
        fail("cannot load the FMU's implementation %s: %s", path, dlerror());
        return 0;
    }
#define RESOLVE(name) p_##name = (name##TYPE *)dlsym(handle, #name);
    FMI_FUNCTIONS(RESOLVE)
    if (FMI_MISSING) {
        fail("%s lacks the " FMI_NAME " functions", path);
        return 0;
    }
    implementation = handle;
    atexit(release_pythonfmu);
    return 1;
}

/* ------------------------------------------------------------------ Python, once it runs */
/* The few C API functions used below, found in the process (the host's Python or the libpython
 * loaded above with RTLD_GLOBAL); every one is in CPython 3.3-3.13. */
typedef void *pyobj;
static struct {
    int ready;
    int (*IsInitialized)(void);
    int (*IsFinalizing)(void);
    int (*GILState_Ensure)(void);
    void (*GILState_Release)(int);
    pyobj (*Dict_New)(void);
    int (*Dict_SetItemString)(pyobj, const char *, pyobj);
    pyobj (*Dict_GetItemString)(pyobj, const char *);
    void (*Dict_Clear)(pyobj);
    pyobj (*Unicode_FromString)(const char *);
    const char *(*Unicode_AsUTF8)(pyobj);
    pyobj (*Run_StringFlags)(const char *, int, pyobj, pyobj, void *);
    pyobj (*Eval_GetBuiltins)(void);
    void (*DecRef)(pyobj);
    void (*Err_Clear)(void);
} py;

#define PY_FILE_INPUT 257 /* Py_file_input */

static int resolve_python_api(void)
{
    if (py.ready) return 1;
#define PYSYM(field, name) *(void **)&py.field = dlsym(RTLD_DEFAULT, name)
    PYSYM(IsInitialized, "Py_IsInitialized");
    PYSYM(IsFinalizing, "Py_IsFinalizing");
    if (!py.IsFinalizing) PYSYM(IsFinalizing, "_Py_IsFinalizing");
    PYSYM(GILState_Ensure, "PyGILState_Ensure");
    PYSYM(GILState_Release, "PyGILState_Release");
    PYSYM(Dict_New, "PyDict_New");
    PYSYM(Dict_SetItemString, "PyDict_SetItemString");
    PYSYM(Dict_GetItemString, "PyDict_GetItemString");
    PYSYM(Dict_Clear, "PyDict_Clear");
    PYSYM(Unicode_FromString, "PyUnicode_FromString");
    PYSYM(Unicode_AsUTF8, "PyUnicode_AsUTF8");
    PYSYM(Run_StringFlags, "PyRun_StringFlags");
    PYSYM(Eval_GetBuiltins, "PyEval_GetBuiltins");
    PYSYM(DecRef, "Py_DecRef");
    PYSYM(Err_Clear, "PyErr_Clear");
#undef PYSYM
    py.ready = py.IsInitialized && py.GILState_Ensure && py.GILState_Release && py.Dict_New &&
               py.Dict_SetItemString && py.Dict_GetItemString && py.Dict_Clear &&
               py.Unicode_FromString && py.Unicode_AsUTF8 && py.Run_StringFlags &&
               py.Eval_GetBuiltins && py.DecRef && py.Err_Clear;
    return py.ready;
}

static int python_alive(void)
{
    return py.ready && py.IsInitialized() && !(py.IsFinalizing && py.IsFinalizing());
}

/* Run `code` (statements) with the str `arg` bound to `arg`; the str it binds to `result`
 * into out.  The caller holds the GIL.  0 when the code raised (out says so). */
static int run_python(const char *code, const char *arg, char *out, size_t size)
{
    pyobj globals = py.Dict_New();
    int ok = 0;
    snprintf(out, size, "the loader's own check raised an exception");
    if (!globals) { py.Err_Clear(); return 0; }
    py.Dict_SetItemString(globals, "__builtins__", py.Eval_GetBuiltins());
    pyobj value = arg ? py.Unicode_FromString(arg) : NULL;
    if (arg && !value) py.Err_Clear();
    if (value) { py.Dict_SetItemString(globals, "arg", value); py.DecRef(value); }
    pyobj rc = py.Run_StringFlags(code, PY_FILE_INPUT, globals, globals, NULL);
    if (rc) {
        py.DecRef(rc);
        pyobj result = py.Dict_GetItemString(globals, "result"); /* borrowed */
        const char *text = result ? py.Unicode_AsUTF8(result) : NULL;
        if (text) { snprintf(out, size, "%s", text); ok = 1; }
    }
    py.Err_Clear();
    py.Dict_Clear(globals);
    py.DecRef(globals);
    return ok;
}

/* ------------------------------------------------------------------ the interpreter, checked */
/* What the FMUs need of the interpreter they run in, asked of it (a Python host's own too):
 * fields separated by \x1f: filesystem encoding, version, executable, missing modules, why
 * (NEEDED_MODULES). */
static const char CHECK[] =
    "import sys\n"
    NEEDED_MODULES
    "enc = sys.getfilesystemencoding().lower().replace('-', '').replace('_', '')\n"
    "result = '\\x1f'.join([enc, '%d.%d.%d' % sys.version_info[:3], sys.executable or 'python',\n"
    "                       ' '.join(missing), '; '.join(why)])\n";

static int python_checked = 0; /* the interpreter of this process passed CHECK */
static int fs_utf8 = 0;        /* and its filesystem encoding is UTF-8 */

/* The version of the Python this process runs ("3.11.7"; "?" when it has no Py_GetVersion). */
static void own_version(char out[32])
{
    const char *(*get_version)(void) = (const char *(*)(void))dlsym(RTLD_DEFAULT,
                                                                     "Py_GetVersion");
    strcpy(out, "?");
    if (get_version) sscanf(get_version(), "%31s", out);
}

/* Whether the interpreter of this process can run the FMUs; message in why when not.  Called
 * with the GIL held. */
static int check_python(char *why, size_t size)
{
    if (python_checked) return 1;
    char version[32];
    own_version(version);
    if (!recent_enough(version)) {
        snprintf(why, size, "the Python of this process is Python %s, older than the FMUs "
                 "support (Python %d.%d or newer with numpy and scipy)", version, MIN_MAJOR,
                 MIN_MINOR);
        return 0;
    }
    char out[2048];
    if (!run_python(CHECK, NULL, out, sizeof out)) {
        snprintf(why, size, "the Python of this process (Python %s) could not be checked: %s",
                 version, out);
        return 0;
    }
    char *field[5] = {out, "", "", "", ""};
    for (int i = 1; i < 5 && field[i - 1]; ++i) {
        char *sep = strchr(field[i - 1], '\x1f');
        if (!sep) break;
        *sep = '\0';
        field[i] = sep + 1;
    }
    if (field[3][0]) {
        snprintf(why, size, "the Python of this process (Python %s, %s) cannot import %s (%s): "
                 "pip install %s (%s -m pip install %s)", field[1], field[2],
                 strcmp(field[3], "numpy scipy") == 0 ? "numpy and scipy" : field[3], field[4],
                 field[3], field[2], field[3]);
        return 0;
    }
    fs_utf8 = strcmp(field[0], "utf8") == 0;
    python_checked = 1;
    return 1;
}

/* ------------------------------------------------------------------ the resource location */
static int hexval(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* The local path a resource location names (malloc'ed), percent-decoded when `decode`:
 * file:///p, file://localhost/p, file:/p or a plain /p.  NULL when it names none. */
static char *location_path(const char *uri, int decode)
{
    const char *rest = NULL;
    if (strncasecmp(uri, "file:", 5) == 0) {
        rest = uri + 5;
        if (rest[0] == '/' && rest[1] == '/') {
            const char *slash = strchr(rest + 2, '/');
            size_t host = slash ? (size_t)(slash - rest - 2) : strlen(rest + 2);
            if (!slash || (host && !(host == 9 && strncasecmp(rest + 2, "localhost", 9) == 0)))
                return NULL; /* another machine's file */
            rest = slash;
        }
    } else if (uri[0] == '/') {
        rest = uri;
    }
    if (!rest || rest[0] != '/') return NULL;
    char *out = malloc(strlen(rest) + 1), *o = out;
    for (const char *p = rest; *p; ++p) {
        int hi, lo;
        if (decode && p[0] == '%' && (hi = hexval(p[1])) >= 0 && (lo = hexval(p[2])) >= 0) {
            if (hi == 0 && lo == 0) { free(out); return NULL; }
            *o++ = (char)(hi * 16 + lo);
            p += 2;
        } else {
            *o++ = *p;
        }
    }
    while (o > out + 1 && o[-1] == '/') --o;
    *o = '\0';
    return out;
}

static char *join(const char *a, const char *b)
{
    char *out = malloc(strlen(a) + strlen(b) + 2);
    sprintf(out, "%s/%s", a, b);
    return out;
}

/* The module name in <resources>/slavemodule.txt when <resources>/<module>.py exists too */
static int holds_script(const char *resources, char *module, size_t size)
{
    char *txt = join(resources, "slavemodule.txt");
    FILE *f = fopen(txt, "r");
    free(txt);
    if (!f) return 0;
    int ok = fgets(module, (int)size, f) != NULL;
    fclose(f);
    if (!ok) return 0;
    module[strcspn(module, "\r\n")] = '\0';
    char *name = malloc(strlen(module) + 4);
    sprintf(name, "%s.py", module);
    char *script = join(resources, name);
    free(name);
    ok = module[0] && access(script, R_OK) == 0;
    free(script);
    return ok;
}

static int valid_utf8(const unsigned char *s)
{
    while (*s) {
        int n = *s < 0x80 ? 0 : (*s & 0xE0) == 0xC0 ? 1 : (*s & 0xF0) == 0xE0 ? 2
              : (*s & 0xF8) == 0xF0 ? 3 : -1;
        if (n < 0) return 0;
        for (++s; n > 0; --n, ++s)
            if ((*s & 0xC0) != 0x80) return 0;
    }
    return 1;
}

/* Whether pythonfmu 0.7.0 reads `path` back as the same folder: it turns every "%20" into a
 * space, makes a str of the bytes as UTF-8 (strictly), and Python encodes that str with its
 * filesystem encoding; the files under it must stay within PATH_MAX. */
static int survives_pythonfmu(const char *path)
{
    if (strstr(path, "%20") || strlen(path) + 256 > PATH_MAX) return 0;
#ifdef PZA_FMI3
    if (strstr(path, "file://")) return 0; /* pythonfmu3 0.3.4 removes it wherever it is */
#endif
    for (const unsigned char *p = (const unsigned char *)path; *p; ++p)
        if (*p >= 0x80) return fs_utf8 && valid_utf8((const unsigned char *)path);
    return 1;
}

/* ------------------------------------------------------------------ sys.path entries */
/* pythonfmu 0.7.0 inserts the resources folder at sys.path[0] at every instantiation and never
 * removes it.  Each entry string has a record: instances alive with it, and entries of freed
 * instances not yet taken back ("owed").  When no instance of an entry is alive, the owed ones
 * still in sys.path are removed; while some are alive, removal waits (a host such as
 * pza-cosim's master removes its instance's entry itself after fmi2FreeInstance, and must not
 * find another live instance's entry gone), and at most count - alive are removed.  Every
 * record is touched with the GIL held. */
struct entry {
    char *key;  /* the resources folder as the host named it */
    char *path; /* what pythonfmu puts on sys.path */
    int fd;     /* the FMU folder behind /proc/self/fd/N, or -1 */
    int live, owed;
    struct entry *next;
};
static struct entry *entries = NULL;

static const char TAKE_BACK[] =
    "import sys\n"
    "live, owed, p = arg.split('\\x1f', 2)\n"
    "k = min(max(sys.path.count(p) - int(live), 0), int(owed))\n"
    "for _ in range(k):\n"
    "    sys.path.remove(p)\n"
    "if p not in sys.path:\n"
    "    sys.path_importer_cache.pop(p, None)\n"
    "result = str(k)\n";

/* take back what is owed of `e`; drop the record when nothing of it is left (GIL held) */
static void settle(struct entry *e)
{
    if (e->owed > 0) {
        char *arg = malloc(strlen(e->path) + 48), out[64];
        sprintf(arg, "%d\x1f%d\x1f%s", e->live, e->owed, e->path);
        run_python(TAKE_BACK, arg, out, sizeof out);
        free(arg);
        e->owed = 0;
    }
    if (e->live > 0) return;
    for (struct entry **p = &entries; *p; p = &(*p)->next) {
        if (*p == e) { *p = e->next; break; }
    }
    if (e->fd >= 0) close(e->fd);
    free(e->key);
    free(e->path);
    free(e);
}

/* The record of the resources folder `resources` (created when new; GIL held); NULL with a
 * reason in why when pythonfmu cannot be given a path to it. */
static struct entry *entry_for(const char *resources, char *why, size_t size)
{
    for (struct entry *e = entries; e; e = e->next)
        if (strcmp(e->key, resources) == 0) return e;
    struct entry *e = calloc(1, sizeof *e);
    e->key = strdup(resources);
    e->fd = -1;
    if (survives_pythonfmu(resources)) {
        e->path = strdup(resources);
    } else {
        /* the folder by a name pythonfmu cannot get wrong: /proc/self/fd/N/resources, N open
         * on the FMU's folder (its modelDescription.xml is where the FMU looks for it) while
         * an instance of it lives */
        char *folder = strdup(resources), *slash = strrchr(folder, '/');
        if (slash && slash != folder) *slash = '\0';
        e->fd = open(folder, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
        free(folder);
        char alias[64], module[256];
        snprintf(alias, sizeof alias, "/proc/self/fd/%d/resources", e->fd);
        if (e->fd < 0 || !holds_script(alias, module, sizeof module)) {
            snprintf(why, size, "the FMU's folder cannot be passed to " IMPLEMENTATION_NAME
                     " as it is (its "
                     "name has '%%20', bytes that are not UTF-8 or not in the interpreter's "
                     "filesystem encoding, or is too long) and /proc/self/fd cannot stand in "
                     "for it (%s): unpack the FMU into another folder",
                     e->fd < 0 ? strerror(errno) : "/proc not mounted?");
            if (e->fd >= 0) close(e->fd);
            free(e->key);
            free(e);
            return NULL;
        }
        e->path = strdup(alias);
    }
    e->next = entries;
    entries = e;
    return e;
}

/* ------------------------------------------------------------------ live instances
 * pythonfmu 0.7.0 (and pythonfmu3 0.3.4) take any pointer a host passes as an instance: a
 * second fmi2FreeInstance deletes its C++ object twice (glibc aborts: "double free detected"),
 * a call on a freed instance reads freed memory (SIGSEGV).  The loader keeps the instances its
 * fmi2Instantiate returned, and the last FREED_KEPT it freed (with the host's logger, to say
 * why a call on one of them is refused); a call with any other pointer is refused before
 * pythonfmu sees it.  The table has its own lock, never held while taking the GIL. */
struct instance {
    void *component; /* the fmi2Component (fmi3Instance) */
    struct entry *entry;
    char *name;      /* the instance name the host gave */
    void *env;       /* the host's componentEnvironment (instanceEnvironment) */
    void *logger;    /* its fmi2CallbackLogger (fmi3LogMessageCallback), or NULL */
    struct instance *next;
};
#define FREED_KEPT 64
static pthread_mutex_t table_lock = PTHREAD_MUTEX_INITIALIZER;
static struct instance *instances = NULL;
static struct instance freed[FREED_KEPT]; /* a ring of the last instances freed */
static unsigned n_freed = 0;
/* A reference of this library to itself while an instance lives: ecos 0.7.2 unloads an FMU's
 * binary after instantiating one component of it and loads it again for the next, then calls
 * the first instance through the new copy, whose table would be empty (every call refused;
 * before the table, pythonfmu's instance happened to survive the unload).  With the reference
 * the host's unload leaves this copy, and its table, in place until the last instance is
 * freed; a process that loads FMUs from many folders one after the other (each freed) keeps
 * no copy of them (a RTLD_NODELETE pin kept 370 kB of pythonfmu's binary per folder:
 * +102 MB over the 100 failing runs of tests/reliability/test_reliability.py). */
static void *self_ref = NULL;

static void hold_self(void) /* table_lock held */
{
    Dl_info info;
    if (!self_ref && dladdr((void *)hold_self, &info) && info.dli_fname)
        self_ref = dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD);
}

/* The reference to give back when the table is empty (table_lock held), else NULL; the caller
 * dlcloses it after every use of the table (the host holds its own handle while it calls) */
static void *release_self(void)
{
    void *ref = NULL;
    if (!instances) { ref = self_ref; self_ref = NULL; }
    return ref;
}

/* the host's logger, defined with the FMI version's types below */
static void say(void *logger, void *env, const char *name, const char *why);

/* The file name of this FMU's binary, for a message that has no instance to log through */
static const char *own_name(void)
{
    Dl_info info;
    if (dladdr((void *)own_name, &info) && info.dli_fname) return info.dli_fname;
    return "a pza-cosim FMU";
}

static void remember(void *c, struct entry *e, const char *name, void *env, void *logger)
{
    struct instance *inst = calloc(1, sizeof *inst);
    inst->component = c;
    inst->entry = e;
    inst->name = strdup(name ? name : "");
    inst->env = env;
    inst->logger = logger;
    pthread_mutex_lock(&table_lock);
    for (unsigned k = 0; k < FREED_KEPT; ++k) /* the address is an instance again */
        if (freed[k].component == c) freed[k].component = NULL;
    inst->next = instances;
    instances = inst;
    hold_self();
    pthread_mutex_unlock(&table_lock);
}

/* The live instance c, taken out of the table (NULL when c is none) */
static struct instance *unlink_live(void *c)
{
    struct instance *found = NULL;
    pthread_mutex_lock(&table_lock);
    for (struct instance **p = &instances; *p; p = &(*p)->next) {
        if ((*p)->component != c) continue;
        found = *p;
        *p = found->next;
        break;
    }
    pthread_mutex_unlock(&table_lock);
    return found;
}

/* `inst` (unlinked, its pythonfmu instance freed) into the ring of freed ones; returns the
 * library's reference to itself when no instance is left (see release_self) */
static void *bury(struct instance *inst)
{
    pthread_mutex_lock(&table_lock);
    struct instance *slot = &freed[n_freed++ % FREED_KEPT];
    free(slot->name);
    *slot = *inst;
    slot->next = NULL;
    slot->entry = NULL;
    void *ref = release_self();
    pthread_mutex_unlock(&table_lock);
    free(inst);
    return ref;
}

/* Whether c is a live instance; with a copy of its record in *out (its name stays valid
 * while it lives) */
static int lookup(void *c, struct instance *out)
{
    int found = 0;
    pthread_mutex_lock(&table_lock);
    for (struct instance *i = instances; i; i = i->next) {
        if (i->component != c) continue;
        if (out) *out = *i;
        found = 1;
        break;
    }
    pthread_mutex_unlock(&table_lock);
    return found;
}

/* Refuse `call` on c, which is no live instance: logged through the host's logger when c is
 * an instance freed lately, else on stderr (a pointer this FMU never returned has no logger) */
static void refuse_stale(const char *call, void *c)
{
    char why[1024], *name = NULL;
    void *logger = NULL, *env = NULL;
    pthread_mutex_lock(&table_lock);
    for (unsigned k = 0; c && k < FREED_KEPT; ++k) {
        if (freed[k].component != c) continue;
        name = strdup(freed[k].name);
        logger = freed[k].logger;
        env = freed[k].env;
        break;
    }
    pthread_mutex_unlock(&table_lock);
    if (name) {
        snprintf(why, sizeof why, "%s: the instance '%s' was freed already (its "
                 FREE_CALL " was called before): the call is refused", call, name);
        if (logger) say(logger, env, name, why);
        else fprintf(stderr, "%s: %s\n", own_name(), why);
        free(name);
    } else {
        fprintf(stderr, "%s: %s(%p): not an instance of this FMU (never returned by its "
                INSTANTIATE_CALL "): the call is refused\n", own_name(), call, c);
    }
}

/* A call with the record of a live instance: its reason logged through the host's logger */
static void log_error(const struct instance *inst, const char *why)
{
    if (inst->logger) say(inst->logger, inst->env, inst->name, why);
    else fprintf(stderr, "%s: %s: %s\n", own_name(), inst->name, why);
}

/* ------------------------------------------------------------------ the GUID */
/* pythonfmu 0.7.0 and pythonfmu3 0.3.4 never look at the GUID a host passes: a host that read
 * another FMU's modelDescription (or an older build's) instantiated this one.  The build writes
 * the GUID (FMI 3.0: instantiationToken) into <resources>/fmu_guid.txt (build.GUID_RESOURCE):
 * it is derived from the archive's content, this loader's bytes included, so it cannot be
 * compiled in, and a host may unpack no modelDescription.xml (fmpy's simulate_fmu unpacks only
 * the binaries and the resources).  Without that file (an FMU repacked by another tool) the
 * root element's GUID_ATTRIBUTE in a modelDescription.xml beside the resources folder is used;
 * without either nothing is checked.  The GUID (malloc'ed), or NULL. */
static char *model_guid(const char *resources, char *where, size_t size)
{
    char *path = join(resources, "fmu_guid.txt");
    FILE *f = fopen(path, "rb");
    if (f) {
        char guid[256];
        size_t n = fread(guid, 1, sizeof guid - 1, f);
        fclose(f);
        guid[n] = '\0';
        guid[strcspn(guid, "\r\n")] = '\0';
        snprintf(where, size, "%s", path);
        free(path);
        return strdup(guid);
    }
    free(path);
    char *folder = strdup(resources), *slash = strrchr(folder, '/');
    if (slash && slash != folder) *slash = '\0';
    path = join(folder, "modelDescription.xml");
    free(folder);
    f = fopen(path, "rb");
    if (!f) { free(path); return NULL; }
    static const size_t cap = 1 << 16; /* the root element's attributes come first */
    char *text = malloc(cap + 1);
    size_t n = fread(text, 1, cap, f);
    fclose(f);
    text[n] = '\0';
    char *guid = NULL, *root = strstr(text, "<fmiModelDescription");
    char *end = root ? strchr(root, '>') : NULL;
    if (end) {
        *end = '\0';
        for (char *a = strstr(root, GUID_ATTRIBUTE "=\""); a;
             a = strstr(a + 1, GUID_ATTRIBUTE "=\"")) {
            if (a[-1] != ' ' && a[-1] != '\t' && a[-1] != '\n' && a[-1] != '\r') continue;
            char *value = a + strlen(GUID_ATTRIBUTE) + 2, *close = strchr(value, '"');
            if (close) guid = strndup(value, (size_t)(close - value));
            break;
        }
    }
    snprintf(where, size, "%s", path);
    free(text);
    free(path);
    return guid;
}

/* 1 when the host's GUID is the FMU's (or the FMU has none to compare); else 0 with the reason
 * in why */
static int same_guid(const char *resources, const char *given, char *why, size_t size)
{
    char where[PATH_MAX + 64];
    char *mine = model_guid(resources, where, sizeof where);
    if (!mine) return 1;
    int same = given && strcmp(given, mine) == 0;
    if (!same)
        snprintf(why, size, GUID_NAME " %s%s%s is not this FMU's (%s, in %s): the host read "
                 "another FMU's modelDescription or an older build's; pass the "
                 GUID_ATTRIBUTE " of this FMU's modelDescription.xml",
                 given ? "'" : "", given ? given : "(null)", given ? "'" : "", mine, where);
    free(mine);
    return same;
}

/* ------------------------------------------------------------------ sealed serialized states
 * pythonfmu's serialized state is this project's JSON (pza_fmu_src/slave.py): a flipped bit in
 * a digit is another number, and the state was set as if it were the one saved.  The loader
 * seals what pythonfmu serializes: SEAL_MAGIC (8 bytes), the length of pythonfmu's bytes and
 * their 64-bit FNV-1a hash (8 bytes each, little-endian), then the bytes; a state whose seal
 * does not match is refused at deserialization.  FNV-1a by hand: the loader links only libc
 * and libdl (no zlib for a CRC); each of its steps (xor a byte, multiply by an odd number mod
 * 2^64) is a bijection of the hash, so a change of any one byte always changes the hash. */
#define SEAL_MAGIC "PZASTAT1"
#define SEAL_SIZE 24

static unsigned long long fnv1a64(const unsigned char *b, size_t n)
{
    unsigned long long h = 14695981039346656037ULL;
    for (size_t k = 0; k < n; ++k) {
        h ^= b[k];
        h *= 1099511628211ULL;
    }
    return h;
}

static void put64(unsigned char *out, unsigned long long v)
{
    for (int k = 0; k < 8; ++k) out[k] = (unsigned char)(v >> (8 * k));
}

static unsigned long long get64(const unsigned char *in)
{
    unsigned long long v = 0;
    for (int k = 7; k >= 0; --k) v = (v << 8) | in[k];
    return v;
}

/* write the seal of the n - SEAL_SIZE bytes after it into b[0 .. SEAL_SIZE) */
static void seal(unsigned char *b, size_t n)
{
    memcpy(b, SEAL_MAGIC, 8);
    put64(b + 8, (unsigned long long)(n - SEAL_SIZE));
    put64(b + 16, fnv1a64(b + SEAL_SIZE, n - SEAL_SIZE));
}

/* 1 when b[0 .. n) is a sealed state whose seal matches; else 0 with the reason in why */
static int sealed(const unsigned char *b, size_t n, char *why, size_t size)
{
    if (!b || n < SEAL_SIZE || memcmp(b, SEAL_MAGIC, 8) != 0) {
        snprintf(why, size, "the %zu bytes are not a serialized FMU state of pza-cosim (no "
                 "'" SEAL_MAGIC "' seal at their start)", n);
        return 0;
    }
    unsigned long long length = get64(b + 8), hash = get64(b + 16);
    if (length != (unsigned long long)(n - SEAL_SIZE)) {
        snprintf(why, size, "the serialized state is damaged: its seal says %llu bytes, %zu "
                 "came", length, n - SEAL_SIZE);
        return 0;
    }
    unsigned long long actual = fnv1a64(b + SEAL_SIZE, n - SEAL_SIZE);
    if (actual != hash) {
        snprintf(why, size, "the serialized state is damaged: the checksum (FNV-1a) of its %zu "
                 "bytes is %016llx, its seal says %016llx", n - SEAL_SIZE, actual, hash);
        return 0;
    }
    return 1;
}

/* ------------------------------------------------------------------ exported FMI 2.0 functions */
#ifndef PZA_FMI3
EXPORT const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
EXPORT const char *fmi2GetVersion(void) { return fmi2Version; }

/* Log `why` through an fmi2CallbackLogger.  The message is the format itself, without
 * arguments, as pythonfmu logs: a Python host's logger (ctypes has no varargs) shows the
 * format as it is, so a "%s" with an argument reached fmpy and pza-cosim's master as "%s".
 * A '%' in it (a path) is doubled, which a host that formats prints as one. */
static void say(void *logger, void *env, const char *name, const char *why)
{
    char *format = malloc(2 * strlen(why) + 1), *o = format;
    for (const char *p = why; *p; ++p) {
        if (*p == '%') *o++ = '%';
        *o++ = *p;
    }
    *o = '\0';
    ((fmi2CallbackLogger)logger)(env, name, fmi2Error, "logStatusError", format);
    free(format);
}

static void refuse(const fmi2CallbackFunctions *functions, fmi2String name, const char *why)
{
    if (functions && functions->logger)
        say((void *)functions->logger, functions->componentEnvironment, name, why);
}
#endif

/* The resources folder the host's location names, checked to hold the FMU's script */
static char *resources_folder(const char *location, char *why, size_t size)
{
    char module[256];
    if (!location || !*location) {
        snprintf(why, size, "no " LOCATION_NAME " given: pass " LOCATION_WANTED);
        return NULL;
    }
    /* the URI decoded first (RFC 8089, as fmpy writes it), then as the bytes of a path (as
     * many small hosts write it) */
    for (int decode = 1; decode >= 0; --decode) {
        char *path = location_path(location, decode);
        if (path && holds_script(path, module, sizeof module)) return path;
        free(path);
    }
    snprintf(why, size, LOCATION_NAME " '%s' names no resources folder of this FMU (a "
             "folder with slavemodule.txt and the script it names): pass " LOCATION_WANTED,
             location);
    return NULL;
}

/* ------------------------------------------------------------ instantiate and free (fmi2, fmi3) */
/* The implementation loaded and the C API of the Python it runs in resolved (under the lock);
 * 0 with the reason in why when not. */
static int load_checked(char *why, size_t size)
{
    pthread_mutex_lock(&lock);
    int loaded = load();
    if (loaded && !resolve_python_api()) {
        char version[32];
        own_version(version);
        fail("the Python of this process (Python %s) lacks functions of the C API the FMUs "
             "use: they need CPython %d.%d or newer", version, MIN_MAJOR, MIN_MINOR);
        loaded = 0;
    }
    snprintf(why, size, "%s", problem);
    pthread_mutex_unlock(&lock);
    return loaded;
}

/* One instance of e's FMU less (freed, or failed after the implementation inserted the entry):
 * the entry owes one take-back, settled once none of its instances is alive.  GIL held. */
static void let_go(struct entry *e)
{
    e->live--;
    e->owed++;
    if (e->live == 0) settle(e);
}

/* After the implementation freed inst's instance: its record buried, its entry let go (when
 * Python still runs), this binary's own reference dropped with the last instance. */
static void forget(struct instance *inst)
{
    struct entry *e = inst->entry;
    void *ref = bury(inst);
    if (python_alive()) {
        int gil = py.GILState_Ensure();
        let_go(e);
        py.GILState_Release(gil);
    }
    if (ref) dlclose(ref);
}

#ifndef PZA_FMI3
EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                                     fmi2String fmuGUID, fmi2String fmuResourceLocation,
                                     const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                     fmi2Boolean loggingOn)
{
    char why[4096];
    int loaded = load_checked(why, sizeof why);
    if (!loaded) { refuse(functions, instanceName, why); return NULL; }

    char *resources = resources_folder(fmuResourceLocation, why, sizeof why);
    if (!resources) { refuse(functions, instanceName, why); return NULL; }
    if (!same_guid(resources, fmuGUID, why, sizeof why)) {
        free(resources);
        refuse(functions, instanceName, why);
        return NULL;
    }
    int gil = py.GILState_Ensure();
    struct entry *e = check_python(why, sizeof why) ? entry_for(resources, why, sizeof why)
                                                     : NULL;
    char *location = NULL;
    if (e) {
        /* entries of freed instances beyond those still alive (a record with nothing alive
         * is settled and dropped when its last instance goes, so e stays) */
        if (e->owed > 0) settle(e);
        e->live++; /* held while pythonfmu instantiates */
        location = malloc(strlen(e->path) + 8);
        sprintf(location, "file://%s", e->path);
    }
    py.GILState_Release(gil);
    free(resources);
    if (!e) { refuse(functions, instanceName, why); return NULL; }

    fmi2Component c = p_fmi2Instantiate(instanceName, fmuType, fmuGUID, location, functions,
                                        visible, loggingOn);
    free(location);
    gil = py.GILState_Ensure();
    if (c) {
        remember(c, e, instanceName, functions ? functions->componentEnvironment : NULL,
                 functions ? (void *)functions->logger : NULL);
    } else {
        let_go(e); /* pythonfmu inserted the entry before it failed */
    }
    py.GILState_Release(gil);
    if (!c && !loggingOn)
        refuse(functions, instanceName, "pythonfmu could not instantiate the model; its reason "
               "is logged with loggingOn = fmi2True");
    return c;
}

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    if (!c) return;
    if (!p_fmi2FreeInstance) { refuse_stale("fmi2FreeInstance", c); return; } /* no instance yet */
    struct instance *inst = unlink_live(c);
    if (!inst) { refuse_stale("fmi2FreeInstance", c); return; }
    p_fmi2FreeInstance(c);
    forget(inst);
}

/* every other function takes the component that fmi2Instantiate returned: refused when it is
 * no live instance (see "live instances") */
#define FORWARD(name, params, args) \
    EXPORT fmi2Status name params { \
        if (!p_##name) return fmi2Error; \
        if (!lookup(c, NULL)) { refuse_stale(#name, c); return fmi2Error; } \
        return p_##name args; \
    }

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

/* the serialized state, sealed (see "sealed serialized states") */
EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n)
{
    if (!p_fmi2SerializedFMUstateSize) return fmi2Error;
    if (!lookup(c, NULL)) { refuse_stale("fmi2SerializedFMUstateSize", c); return fmi2Error; }
    fmi2Status status = p_fmi2SerializedFMUstateSize(c, s, n);
    if (status <= fmi2Warning && n) *n += SEAL_SIZE;
    return status;
}

EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{
    struct instance inst;
    char why[256];
    if (!p_fmi2SerializeFMUstate) return fmi2Error;
    if (!lookup(c, &inst)) { refuse_stale("fmi2SerializeFMUstate", c); return fmi2Error; }
    if (!b || n < SEAL_SIZE) {
        snprintf(why, sizeof why, "fmi2SerializeFMUstate: a buffer of %zu bytes cannot hold "
                 "a state (pass the size fmi2SerializedFMUstateSize returned)", n);
        log_error(&inst, why);
        return fmi2Error;
    }
    fmi2Status status = p_fmi2SerializeFMUstate(c, s, b + SEAL_SIZE, n - SEAL_SIZE);
    if (status <= fmi2Warning) seal((unsigned char *)b, n);
    return status;
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                          fmi2FMUstate *s)
{
    struct instance inst;
    char why[512], msg[600];
    if (!p_fmi2DeSerializeFMUstate) return fmi2Error;
    if (!lookup(c, &inst)) { refuse_stale("fmi2DeSerializeFMUstate", c); return fmi2Error; }
    if (!sealed((const unsigned char *)b, n, why, sizeof why)) {
        snprintf(msg, sizeof msg, "fmi2DeSerializeFMUstate: %s: the state is refused", why);
        log_error(&inst, msg);
        return fmi2Error;
    }
    return p_fmi2DeSerializeFMUstate(c, b + SEAL_SIZE, n - SEAL_SIZE, s);
}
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
#endif /* PZA_FMI3 */
