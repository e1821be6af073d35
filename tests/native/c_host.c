/* A minimal FMI 2.0 co-simulation host with no Python in it, for the portability tests.
 *
 *   c_host STEPS DIR1 ID1 GUID1 [DIR2 ID2 GUID2 ...]
 *
 * Loads every FMU (DIR: an extracted FMU, ID: its modelIdentifier), instantiates each once,
 * initializes, makes STEPS steps of 1 ms, reads value reference 0..3 as reals (whatever they
 * are), terminates and frees every instance, and returns 0 only if every call returned fmi2OK.
 * The libraries stay loaded until the process exits, as in most hosts.  What the FMUs log is
 * printed on stderr.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#include "host_logger.h"

#define CHECK(call)                                                                  \
    do {                                                                             \
        fmi2Status s_ = (call);                                                      \
        if (s_ != fmi2OK) {                                                          \
            fprintf(stderr, "c_host: %s returned %d for %s\n", #call, (int)s_, id);  \
            return 1;                                                                \
        }                                                                            \
    } while (0)

#define SYM(name) name##TYPE *name = (name##TYPE *)dlsym(lib[k], #name)

int main(int argc, char **argv)
{
    if (argc < 5 || (argc - 2) % 3 != 0) {
        fprintf(stderr, "usage: c_host STEPS DIR ID GUID [DIR ID GUID ...]\n");
        return 2;
    }
    int steps = atoi(argv[1]);
    int n = (argc - 2) / 3;
    void *lib[16];
    fmi2Component comp[16];
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    for (int k = 0; k < n && k < 16; ++k) {
        const char *dir = argv[2 + 3 * k], *id = argv[3 + 3 * k], *guid = argv[4 + 3 * k];
        char path[4096], resources[4096];
        snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
        snprintf(resources, sizeof resources, "file://%s/resources", dir);
        lib[k] = dlopen(path, RTLD_NOW | RTLD_LOCAL);
        if (!lib[k]) {
            fprintf(stderr, "c_host: dlopen %s: %s\n", path, dlerror());
            return 1;
        }
        SYM(fmi2Instantiate);
        SYM(fmi2SetupExperiment);
        SYM(fmi2EnterInitializationMode);
        SYM(fmi2ExitInitializationMode);
        comp[k] = fmi2Instantiate(id, fmi2CoSimulation, guid, resources, &callbacks, fmi2False,
                                  fmi2False);
        if (!comp[k]) {
            fprintf(stderr, "c_host: fmi2Instantiate failed for %s\n", id);
            return 1;
        }
        CHECK(fmi2SetupExperiment(comp[k], fmi2False, 0.0, 0.0, fmi2False, 0.0));
        CHECK(fmi2EnterInitializationMode(comp[k]));
        CHECK(fmi2ExitInitializationMode(comp[k]));
    }
    for (int i = 0; i < steps; ++i) {
        for (int k = 0; k < n; ++k) {
            const char *id = argv[3 + 3 * k];
            SYM(fmi2DoStep);
            CHECK(fmi2DoStep(comp[k], i * 1e-3, 1e-3, fmi2True));
        }
    }
    for (int k = 0; k < n; ++k) {
        const char *id = argv[3 + 3 * k];
        SYM(fmi2GetReal);
        SYM(fmi2Terminate);
        SYM(fmi2FreeInstance);
        fmi2ValueReference vr[1] = {0};
        fmi2Real value = 0.0;
        CHECK(fmi2GetReal(comp[k], vr, 1, &value));
        printf("%s vr0 %.17g\n", id, value);
        CHECK(fmi2Terminate(comp[k]));
        fmi2FreeInstance(comp[k]);
    }
    printf("c_host: %d FMUs, %d steps, ok\n", n, steps);
    fflush(stdout);
    return 0;
}
