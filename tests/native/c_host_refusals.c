/* A small FMI host with no Python in it that makes the calls the native loader must refuse
 * (issue 26 item 6), for tests/fmus/test_loader_refusals.py.  Compiled as it is for FMI 2.0,
 * with -DFMI3 for FMI 3.0 (the same cases on the fmi3 API).
 *
 *   c_host_refusals CASE DIR ID GUID
 *
 * DIR: an extracted FMU, ID: its modelIdentifier, GUID: what the host passes as the GUID
 * (FMI 3.0: instantiationToken).  CASE:
 *   ok            instantiate, initialize, 3 steps, get/serialize/deserialize/set the state,
 *                 step, free: every call must succeed;
 *   double-free   instantiate, free, free again;
 *   stray-free    instantiate, free a pointer the FMU never returned, free the instance;
 *   freed-step    instantiate, free, then doStep on the freed instance;
 *   instantiate   instantiate only (the test gives a wrong GUID or a DIR without resources/);
 *   flip          serialize the state after 3 steps, then for every bit of it: flip it,
 *                 deserialize and set the state, flip it back; prints how many of the flipped
 *                 states were accepted.
 * Exit status: 0 when the loader did what the case needs (the call refused, the host alive),
 * 3 when a call that should have been refused was accepted, 1 on any other failure; a crash
 * is a signal.  What the FMU logs is printed on stderr as "[category] name (status): message".
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef FMI3
#include "fmi3Functions.h"
#define PLATFORM "x86_64-linux"
#define OK fmi3OK
typedef fmi3Instance instance_t;
typedef fmi3FMUState state_t;
typedef fmi3Status status_t;
#include "host_logger.h"
#else
#include "fmi2Functions.h"
#define PLATFORM "linux64"
#define OK fmi2OK
typedef fmi2Component instance_t;
typedef fmi2FMUstate state_t;
typedef fmi2Status status_t;
#include "host_logger.h"
static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
#endif

static void *lib;
static const char *id;

static void *sym(const char *name)
{
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "c_host_refusals: %s not exported by %s\n", name, id);
        exit(1);
    }
    return f;
}

#define CHECK(call)                                                                     \
    do {                                                                                \
        status_t s_ = (call);                                                           \
        if (s_ != OK) {                                                                 \
            fprintf(stderr, "c_host_refusals: %s returned %d\n", #call, (int)s_);       \
            exit(1);                                                                    \
        }                                                                               \
    } while (0)

/* ------------------------------------------------------------------ the calls, per version */
#ifdef FMI3
static instance_t instantiate(const char *dir, const char *guid)
{
    char resources[4096];
    snprintf(resources, sizeof resources, "%s/resources/", dir);
    fmi3InstantiateCoSimulationTYPE *f = sym("fmi3InstantiateCoSimulation");
    return f(id, guid, resources, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0,
             (fmi3InstanceEnvironment)id, logger, NULL);
}
static void initialize(instance_t c)
{
    CHECK(((fmi3EnterInitializationModeTYPE *)sym("fmi3EnterInitializationMode"))(
        c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    CHECK(((fmi3ExitInitializationModeTYPE *)sym("fmi3ExitInitializationMode"))(c));
}
static status_t step(instance_t c, double t)
{
    fmi3Boolean event, terminate, early;
    fmi3Float64 last;
    return ((fmi3DoStepTYPE *)sym("fmi3DoStep"))(c, t, 1e-3, fmi3True, &event, &terminate,
                                                  &early, &last);
}
static void free_instance(instance_t c) { ((fmi3FreeInstanceTYPE *)sym("fmi3FreeInstance"))(c); }
#define GET_STATE "fmi3GetFMUState"
#define SET_STATE "fmi3SetFMUState"
#define FREE_STATE "fmi3FreeFMUState"
#define STATE_SIZE "fmi3SerializedFMUStateSize"
#define SERIALIZE "fmi3SerializeFMUState"
#define DESERIALIZE "fmi3DeserializeFMUState"
typedef fmi3GetFMUStateTYPE get_state_t;
typedef fmi3SetFMUStateTYPE set_state_t;
typedef fmi3FreeFMUStateTYPE free_state_t;
typedef fmi3SerializedFMUStateSizeTYPE state_size_t;
typedef fmi3SerializeFMUStateTYPE serialize_t;
typedef fmi3DeserializeFMUStateTYPE deserialize_t;
#else
static instance_t instantiate(const char *dir, const char *guid)
{
    char resources[4096];
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    fmi2InstantiateTYPE *f = sym("fmi2Instantiate");
    return f(id, fmi2CoSimulation, guid, resources, &callbacks, fmi2False, fmi2False);
}
static void initialize(instance_t c)
{
    CHECK(((fmi2SetupExperimentTYPE *)sym("fmi2SetupExperiment"))(c, fmi2False, 0.0, 0.0,
                                                                  fmi2False, 0.0));
    CHECK(((fmi2EnterInitializationModeTYPE *)sym("fmi2EnterInitializationMode"))(c));
    CHECK(((fmi2ExitInitializationModeTYPE *)sym("fmi2ExitInitializationMode"))(c));
}
static status_t step(instance_t c, double t)
{
    return ((fmi2DoStepTYPE *)sym("fmi2DoStep"))(c, t, 1e-3, fmi2True);
}
static void free_instance(instance_t c) { ((fmi2FreeInstanceTYPE *)sym("fmi2FreeInstance"))(c); }
#define GET_STATE "fmi2GetFMUstate"
#define SET_STATE "fmi2SetFMUstate"
#define FREE_STATE "fmi2FreeFMUstate"
#define STATE_SIZE "fmi2SerializedFMUstateSize"
#define SERIALIZE "fmi2SerializeFMUstate"
#define DESERIALIZE "fmi2DeSerializeFMUstate"
typedef fmi2GetFMUstateTYPE get_state_t;
typedef fmi2SetFMUstateTYPE set_state_t;
typedef fmi2FreeFMUstateTYPE free_state_t;
typedef fmi2SerializedFMUstateSizeTYPE state_size_t;
typedef fmi2SerializeFMUstateTYPE serialize_t;
typedef fmi2DeSerializeFMUstateTYPE deserialize_t;
#endif

/* the state after 3 steps, serialized (malloc'ed, *n bytes) */
static unsigned char *serialized(instance_t c, size_t *n)
{
    state_t s = NULL;
    for (int i = 0; i < 3; ++i) CHECK(step(c, i * 1e-3));
    CHECK(((get_state_t *)sym(GET_STATE))(c, &s));
    CHECK(((state_size_t *)sym(STATE_SIZE))(c, s, n));
    unsigned char *bytes = malloc(*n);
    CHECK(((serialize_t *)sym(SERIALIZE))(c, s, (void *)bytes, *n));
    CHECK(((free_state_t *)sym(FREE_STATE))(c, &s));
    return bytes;
}

int main(int argc, char **argv)
{
    if (argc != 5) {
        fprintf(stderr, "usage: c_host_refusals CASE DIR ID GUID\n");
        return 2;
    }
    const char *kase = argv[1], *dir = argv[2], *guid = argv[4];
    char path[4096];
    id = argv[3];
    snprintf(path, sizeof path, "%s/binaries/" PLATFORM "/%s.so", dir, id);
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "c_host_refusals: dlopen %s: %s\n", path, dlerror());
        return 1;
    }
    instance_t c = instantiate(dir, guid);
    if (strcmp(kase, "instantiate") == 0) {
        printf("c_host_refusals: instantiate %s\n", c ? "accepted" : "refused");
        if (c) free_instance(c);
        return c ? 3 : 0;
    }
    if (!c) {
        fprintf(stderr, "c_host_refusals: instantiation failed\n");
        return 1;
    }
    if (strcmp(kase, "stray-free") == 0) {
        /* a pointer to memory the host owns, as a host that mixes up its instances passes
         * (with an instance alive, so that the FMU's implementation is loaded) */
        static char not_an_instance[4096];
        memset(not_an_instance, 0x5a, sizeof not_an_instance);
        free_instance((instance_t)not_an_instance);
        free_instance(c);
        printf("c_host_refusals: stray-free survived\n");
        return 0;
    }
    if (strcmp(kase, "double-free") == 0) {
        free_instance(c);
        free_instance(c);
        printf("c_host_refusals: double-free survived\n");
        return 0;
    }
    if (strcmp(kase, "freed-step") == 0) {
        free_instance(c);
        status_t s = step(c, 0.0);
        printf("c_host_refusals: freed-step returned %d\n", (int)s);
        return s == OK ? 3 : 0;
    }
    initialize(c);
    size_t n = 0;
    unsigned char *bytes = serialized(c, &n);
    if (strcmp(kase, "ok") == 0) {
        state_t s = NULL;
        CHECK(((deserialize_t *)sym(DESERIALIZE))(c, (void *)bytes, n, &s));
        CHECK(((set_state_t *)sym(SET_STATE))(c, s));
        CHECK(((free_state_t *)sym(FREE_STATE))(c, &s));
        CHECK(step(c, 3e-3));
        free_instance(c);
        free(bytes);
        printf("c_host_refusals: ok, %zu bytes of state\n", n);
        return 0;
    }
    if (strcmp(kase, "flip") == 0) {
        size_t accepted = 0, deserialized = 0;
        for (size_t bit = 0; bit < 8 * n; ++bit) {
            state_t s = NULL;
            bytes[bit / 8] ^= (unsigned char)(1u << (bit % 8));
            if (((deserialize_t *)sym(DESERIALIZE))(c, (void *)bytes, n, &s) == OK) {
                ++deserialized;
                if (((set_state_t *)sym(SET_STATE))(c, s) == OK) ++accepted;
                ((free_state_t *)sym(FREE_STATE))(c, &s);
            }
            bytes[bit / 8] ^= (unsigned char)(1u << (bit % 8));
        }
        free_instance(c);
        free(bytes);
        printf("c_host_refusals: flip: %zu of %zu flipped bits deserialized, %zu set\n",
               deserialized, 8 * n, accepted);
        return accepted ? 3 : 0;
    }
    fprintf(stderr, "c_host_refusals: unknown case %s\n", kase);
    return 2;
}
