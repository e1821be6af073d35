/* A minimal FMI 2.0 co-simulation host with no Python in it that passes the resource location
 * in the form a host chooses, for the unpack-folder tests (tests/test_host_defects.py).
 *
 *   c_host_uri FORM DIR1 ID1 GUID1 [DIR2 ID2 GUID2 ...]
 *
 * FORM is how fmuResourceLocation is written:
 *   rfc   file:///<path> with every byte outside [A-Za-z0-9-._~/] percent-encoded (RFC 8089, as
 *         fmpy, FMI Library and most tools write it)
 *   raw   file://<path> with the path as it is (what many small C hosts do)
 *   path  <path> with no scheme at all
 * Every FMU (DIR: an extracted FMU, ID: its modelIdentifier) is instantiated with loggingOn =
 * fmi2False, initialized, stepped 10 times by 1 ms, read (value reference 0), terminated and
 * freed.  One line per FMU on stdout, "ok <value> <DIR>" or "failed <call> <DIR>"; what the FMUs
 * log goes to stderr.  Exit status 0 only if every FMU is ok.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#include "host_logger.h"

static char *location(const char *form, const char *dir)
{
    static const char hex[] = "0123456789ABCDEF";
    size_t n = strlen(dir);
    char *out = malloc(3 * n + 32), *p = out;
    if (strcmp(form, "path") == 0) {
        sprintf(out, "%s/resources", dir);
    } else if (strcmp(form, "raw") == 0) {
        sprintf(out, "file://%s/resources", dir);
    } else {
        p += sprintf(p, "file://");
        for (const unsigned char *s = (const unsigned char *)dir; *s; ++s) {
            if ((*s >= 'A' && *s <= 'Z') || (*s >= 'a' && *s <= 'z') || (*s >= '0' && *s <= '9')
                || strchr("-._~/", *s)) {
                *p++ = (char)*s;
            } else {
                *p++ = '%';
                *p++ = hex[*s >> 4];
                *p++ = hex[*s & 15];
            }
        }
        strcpy(p, "/resources");
    }
    return out;
}

static const char *run(void *lib, const char *id, const char *guid, const char *uri,
                       double *value)
{
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
#define SYM(name) name##TYPE *name = (name##TYPE *)dlsym(lib, #name)
    SYM(fmi2Instantiate);
    SYM(fmi2SetupExperiment);
    SYM(fmi2EnterInitializationMode);
    SYM(fmi2ExitInitializationMode);
    SYM(fmi2DoStep);
    SYM(fmi2GetReal);
    SYM(fmi2Terminate);
    SYM(fmi2FreeInstance);
    fmi2Component c = fmi2Instantiate(id, fmi2CoSimulation, guid, uri, &callbacks, fmi2False,
                                      fmi2False);
    if (!c) return "fmi2Instantiate";
    const char *failed = NULL;
    if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK)
        failed = "fmi2SetupExperiment";
    else if (fmi2EnterInitializationMode(c) != fmi2OK) failed = "fmi2EnterInitializationMode";
    else if (fmi2ExitInitializationMode(c) != fmi2OK) failed = "fmi2ExitInitializationMode";
    for (int i = 0; !failed && i < 10; ++i)
        if (fmi2DoStep(c, i * 1e-3, 1e-3, fmi2True) != fmi2OK) failed = "fmi2DoStep";
    fmi2ValueReference vr[1] = {0};
    if (!failed && fmi2GetReal(c, vr, 1, value) != fmi2OK) failed = "fmi2GetReal";
    if (!failed && fmi2Terminate(c) != fmi2OK) failed = "fmi2Terminate";
    fmi2FreeInstance(c);
    return failed;
}

int main(int argc, char **argv)
{
    if (argc < 5 || (argc - 2) % 3 != 0) {
        fprintf(stderr, "usage: c_host_uri rfc|raw|path DIR ID GUID [DIR ID GUID ...]\n");
        return 2;
    }
    int bad = 0;
    for (int k = 2; k + 2 < argc; k += 3) {
        const char *dir = argv[k], *id = argv[k + 1], *guid = argv[k + 2];
        size_t n = strlen(dir) + strlen(id) + 32;
        char *so = malloc(n);
        snprintf(so, n, "%s/binaries/linux64/%s.so", dir, id);
        void *lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
        free(so);
        double value = 0.0;
        const char *failed = "dlopen";
        if (lib) {
            char *uri = location(argv[1], dir);
            failed = run(lib, id, guid, uri, &value);
            free(uri);
        } else {
            fprintf(stderr, "c_host_uri: dlopen: %s\n", dlerror());
        }
        if (failed) {
            printf("failed %s %s\n", failed, dir);
            bad = 1;
        } else {
            printf("ok %.17g %s\n", value, dir);
        }
        fflush(stdout);
    }
    return bad;
}
