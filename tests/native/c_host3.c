/* A minimal FMI 3.0 co-simulation host with no Python in it, for the portability tests of the
 * FMI 3.0 set (tests/fmus/test_fmi3_native.py); the fmi3 twin of c_host.c.
 *
 *   c_host3 STEPS DIR1 ID1 TOKEN1 [DIR2 ID2 TOKEN2 ...]
 *
 * Loads every FMU (DIR: an extracted FMU, ID: its modelIdentifier, TOKEN: its
 * instantiationToken), instantiates each once with FMI 3.0's resourcePath (DIR/resources/, a
 * native path), initializes, makes STEPS steps of 1 ms, reads value reference 0 as a Float64,
 * terminates and frees every instance, and returns 0 only if every call returned fmi3OK.  The
 * libraries stay loaded until the process exits, as in most hosts.  What the FMUs log is
 * printed on stderr.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

#include "host_logger.h"

#define CHECK(call)                                                                  \
    do {                                                                             \
        fmi3Status s_ = (call);                                                      \
        if (s_ != fmi3OK) {                                                          \
            fprintf(stderr, "c_host3: %s returned %d for %s\n", #call, (int)s_, id); \
            return 1;                                                                \
        }                                                                            \
    } while (0)

#define SYM(name) name##TYPE *name = (name##TYPE *)dlsym(lib[k], #name)

int main(int argc, char **argv)
{
    if (argc < 5 || (argc - 2) % 3 != 0) {
        fprintf(stderr, "usage: c_host3 STEPS DIR ID TOKEN [DIR ID TOKEN ...]\n");
        return 2;
    }
    int steps = atoi(argv[1]);
    int n = (argc - 2) / 3;
    void *lib[16];
    fmi3Instance inst[16];
    for (int k = 0; k < n && k < 16; ++k) {
        const char *dir = argv[2 + 3 * k], *id = argv[3 + 3 * k], *token = argv[4 + 3 * k];
        char path[4096], resources[4096];
        snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", dir, id);
        snprintf(resources, sizeof resources, "%s/resources/", dir);
        lib[k] = dlopen(path, RTLD_NOW | RTLD_LOCAL);
        if (!lib[k]) {
            fprintf(stderr, "c_host3: dlopen %s: %s\n", path, dlerror());
            return 1;
        }
        SYM(fmi3GetVersion);
        SYM(fmi3InstantiateCoSimulation);
        SYM(fmi3EnterInitializationMode);
        SYM(fmi3ExitInitializationMode);
        if (!fmi3GetVersion || strcmp(fmi3GetVersion(), "3.0") != 0) {
            fprintf(stderr, "c_host3: %s is not an FMI 3.0 binary\n", path);
            return 1;
        }
        inst[k] = fmi3InstantiateCoSimulation(id, token, resources, fmi3False, fmi3False,
                                              fmi3False, fmi3False, NULL, 0, (void *)id,
                                              logger, NULL);
        if (!inst[k]) {
            fprintf(stderr, "c_host3: fmi3InstantiateCoSimulation failed for %s\n", id);
            return 1;
        }
        CHECK(fmi3EnterInitializationMode(inst[k], fmi3False, 0.0, 0.0, fmi3False, 0.0));
        CHECK(fmi3ExitInitializationMode(inst[k]));
    }
    for (int i = 0; i < steps; ++i) {
        for (int k = 0; k < n; ++k) {
            const char *id = argv[3 + 3 * k];
            SYM(fmi3DoStep);
            fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
            fmi3Float64 reached = 0.0;
            CHECK(fmi3DoStep(inst[k], i * 1e-3, 1e-3, fmi3True, &event, &terminate, &early,
                             &reached));
        }
    }
    for (int k = 0; k < n; ++k) {
        const char *id = argv[3 + 3 * k];
        SYM(fmi3GetFloat64);
        SYM(fmi3Terminate);
        SYM(fmi3FreeInstance);
        fmi3ValueReference vr[1] = {0};
        fmi3Float64 value = 0.0;
        CHECK(fmi3GetFloat64(inst[k], vr, 1, &value, 1));
        printf("%s vr0 %.17g\n", id, value);
        CHECK(fmi3Terminate(inst[k]));
        fmi3FreeInstance(inst[k]);
    }
    printf("c_host3: %d FMUs, %d steps, ok\n", n, steps);
    fflush(stdout);
    return 0;
}
