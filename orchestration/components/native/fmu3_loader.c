/* The native entry point of every pza-cosim FMI 3.0 FMU on Linux:
 * binaries/x86_64-linux/<modelIdentifier>.so.
 *
 * pythonfmu3 0.3.4's binary (packed beside this one as libpythonfmu-export.so) has the two
 * defects of pythonfmu 0.7.0's that fmu_loader.c works around: it does not link libpython (a
 * host without Python fails at dlopen: "undefined symbol: _Py_NoneStruct"), and it keeps its
 * interpreter state in a static pointer that its ELF destructor releases after the C++ exit
 * handlers destroyed it.  This loader is fmu_loader.c (included below: finding and starting the
 * interpreter, checking it, the resource path, the sys.path take-back, the exit handler) with
 * the fmi3 API in place of the fmi2 one:
 *   - fmi3InstantiateCoSimulation does what fmi2Instantiate does there, with FMI 3.0's
 *     resourcePath (a native path, "/" at its end; a file:// URI is taken too).  pythonfmu3
 *     0.3.4 turns every "%20" into a space and strips the first "file://" it finds anywhere
 *     in that string, so a path it cannot read back unchanged (those substrings, bytes that are
 *     not UTF-8 or not in the interpreter's filesystem encoding, a path near PATH_MAX) is
 *     passed as /proc/self/fd/N/resources, as for FMI 2.0;
 *   - the loader imports the FMU's module before pythonfmu3 does and refuses one that fails
 *     with its exception, in one line: pythonfmu3 0.3.4 then crashes the host (a NULL module
 *     after PyErr_Print) or hangs it (an exception thrown with the GIL held), and logs
 *     nothing for a failed instantiation (its catch blocks do not log);
 *   - fmi3InstantiateModelExchange and fmi3InstantiateScheduledExecution return NULL with a
 *     logged line (pythonfmu3 throws a C++ exception out of them, which ends the host);
 *   - the instantiationToken is checked, calls on an instance it did not return or freed
 *     already are refused, serialized states are sealed, as fmu_loader.c does for FMI 2.0;
 *   - every other fmi3 function pythonfmu3 exports is forwarded as it is;
 *   - pythonfmu3's binary is loaded with RTLD_NODELETE (below).
 */
#define _GNU_SOURCE
#include "fmi3Functions.h"

#define PZA_FMI3 1
#define IMPLEMENTATION_NAME "pythonfmu3" /* in messages */
#define FMI_NAME "FMI 3.0"
#define INSTANTIATE_CALL "fmi3InstantiateCoSimulation"
#define FREE_CALL "fmi3FreeInstance"
#define GUID_ATTRIBUTE "instantiationToken" /* of the modelDescription */
#define GUID_NAME "instantiationToken"      /* the argument, in messages */
#define LOCATION_NAME "resourcePath"
#define LOCATION_WANTED "the path of the resources folder of the unpacked FMU (with a '/' at " \
    "its end)"
/* pythonfmu3's binary stays mapped after the host unloads the FMU: ecos 0.7.2, which unloads
 * each simulation's FMUs and loads the next one's, died of a segmentation fault in a thread
 * running code at an address no longer mapped in 5 of 20 processes that created three
 * simulations one after the other (1 of 10 with pythonfmu3's binary alone), in 0 of 20 with
 * RTLD_NODELETE (docs/ssp.md).  Its cost: one copy (370 kB) per FMU folder a process loads. */
#define IMPLEMENTATION_FLAGS RTLD_NODELETE
#define FMI_MISSING \
    (!p_fmi3InstantiateCoSimulation || !p_fmi3FreeInstance || !p_fmi3DoStep)
/* the fmi3 functions of pythonfmu3 0.3.4's binary (all it exports but fmi3GetVersion and the
 * two instantiation kinds it does not support), each forwarded below */
#define FMI_FUNCTIONS(X) \
    X(fmi3InstantiateCoSimulation) X(fmi3FreeInstance) X(fmi3SetDebugLogging) \
    X(fmi3EnterInitializationMode) X(fmi3ExitInitializationMode) X(fmi3EnterEventMode) \
    X(fmi3Terminate) X(fmi3Reset) X(fmi3GetFloat32) X(fmi3GetFloat64) X(fmi3GetInt8) \
    X(fmi3GetUInt8) X(fmi3GetInt16) X(fmi3GetUInt16) X(fmi3GetInt32) X(fmi3GetUInt32) \
    X(fmi3GetInt64) X(fmi3GetUInt64) X(fmi3GetBoolean) X(fmi3GetString) X(fmi3GetBinary) \
    X(fmi3GetClock) X(fmi3SetFloat32) X(fmi3SetFloat64) X(fmi3SetInt8) X(fmi3SetUInt8) \
    X(fmi3SetInt16) X(fmi3SetUInt16) X(fmi3SetInt32) X(fmi3SetUInt32) X(fmi3SetInt64) \
    X(fmi3SetUInt64) X(fmi3SetBoolean) X(fmi3SetString) X(fmi3SetBinary) X(fmi3SetClock) \
    X(fmi3GetNumberOfVariableDependencies) X(fmi3GetVariableDependencies) X(fmi3GetFMUState) \
    X(fmi3SetFMUState) X(fmi3FreeFMUState) X(fmi3SerializedFMUStateSize) \
    X(fmi3SerializeFMUState) X(fmi3DeserializeFMUState) X(fmi3GetDirectionalDerivative) \
    X(fmi3GetAdjointDerivative) X(fmi3EnterConfigurationMode) X(fmi3ExitConfigurationMode) \
    X(fmi3GetIntervalDecimal) X(fmi3GetIntervalFraction) X(fmi3GetShiftDecimal) \
    X(fmi3GetShiftFraction) X(fmi3SetIntervalDecimal) X(fmi3SetIntervalFraction) \
    X(fmi3SetShiftDecimal) X(fmi3SetShiftFraction) X(fmi3EvaluateDiscreteStates) \
    X(fmi3UpdateDiscreteStates) X(fmi3EnterContinuousTimeMode) X(fmi3CompletedIntegratorStep) \
    X(fmi3SetTime) X(fmi3SetContinuousStates) X(fmi3GetContinuousStateDerivatives) \
    X(fmi3GetEventIndicators) X(fmi3GetContinuousStates) X(fmi3GetNominalsOfContinuousStates) \
    X(fmi3GetNumberOfEventIndicators) X(fmi3GetNumberOfContinuousStates) X(fmi3EnterStepMode) \
    X(fmi3GetOutputDerivatives) X(fmi3DoStep) X(fmi3ActivateModelPartition)

#include "fmu_loader.c"

/* ------------------------------------------------------------------ exported FMI 3.0 functions */
EXPORT const char *fmi3GetVersion(void) { return fmi3Version; }

static void refuse3(fmi3InstanceEnvironment env, fmi3LogMessageCallback log, const char *why)
{
    if (log) log(env, fmi3Error, "logStatusError", why);
}

static void say(void *logger, void *env, const char *name, const char *why)
{
    (void)name; /* FMI 3.0's logger has no instance name: the host knows it by env */
    ((fmi3LogMessageCallback)logger)(env, fmi3Error, "logStatusError", why);
}

/* The FMU's module imported before pythonfmu3 imports it (GIL held): pythonfmu3 0.3.4 calls
 * PyErr_Print when that import fails, which clears the error its check then looks for, and
 * goes on with a NULL module (a segmentation fault in PyObject_GetAttr), or, when no module
 * name could be read, throws with the GIL still held (the host hangs at its next Python call).
 * Imported here first, a failing module is refused with its exception in one line; a module
 * that imports is in sys.modules, where pythonfmu3's import finds it. */
static const char IMPORT[] =
    "import importlib, sys\n"
    "folder, module = arg.split('\x1f', 1)\n"
    "sys.path.insert(0, folder)\n"
    "try:\n"
    "    importlib.import_module(module)\n"
    "    result = ''\n"
    "except BaseException as e:\n"
    "    result = ('importing its module %s raised %s: %s' % (module, type(e).__name__, e))"
    ".replace('\\n', ' ')\n"
    "finally:\n"
    "    sys.path.remove(folder)\n";

static int imports(const char *path, char *why, size_t size)
{
    char module[256], out[2048];
    if (!holds_script(path, module, sizeof module)) {
        snprintf(why, size, "%s holds no slavemodule.txt and the script it names", path);
        return 0;
    }
    char *arg = malloc(strlen(path) + strlen(module) + 2);
    sprintf(arg, "%s\x1f%s", path, module);
    int ran = run_python(IMPORT, arg, out, sizeof out);
    free(arg);
    if (ran && !out[0]) return 1;
    snprintf(why, size, "the FMU's model cannot be loaded: %s", out);
    return 0;
}

EXPORT fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate)
{
    char why[4096];
    int loaded = load_checked(why, sizeof why);
    if (!loaded) { refuse3(instanceEnvironment, logMessage, why); return NULL; }

    char *resources = resources_folder(resourcePath, why, sizeof why);
    if (!resources) { refuse3(instanceEnvironment, logMessage, why); return NULL; }
    if (!same_guid(resources, instantiationToken, why, sizeof why)) {
        free(resources);
        refuse3(instanceEnvironment, logMessage, why);
        return NULL;
    }
    int gil = py.GILState_Ensure();
    struct entry *e = check_python(why, sizeof why) ? entry_for(resources, why, sizeof why)
                                                     : NULL;
    if (e && !imports(e->path, why, sizeof why)) {
        if (e->live == 0 && e->owed == 0) settle(e); /* a new record: dropped */
        e = NULL;
    }
    char *path = NULL;
    if (e) {
        if (e->owed > 0) settle(e);
        e->live++; /* held while pythonfmu3 instantiates */
        path = strdup(e->path); /* pythonfmu3 appends "/slavemodule.txt" itself */
    }
    py.GILState_Release(gil);
    free(resources);
    if (!e) { refuse3(instanceEnvironment, logMessage, why); return NULL; }

    fmi3Instance c = p_fmi3InstantiateCoSimulation(
        instanceName, instantiationToken, path, visible, loggingOn, eventModeUsed,
        earlyReturnAllowed, requiredIntermediateVariables, nRequiredIntermediateVariables,
        instanceEnvironment, logMessage, intermediateUpdate);
    gil = py.GILState_Ensure();
    if (c) {
        remember(c, e, instanceName, instanceEnvironment, (void *)logMessage);
    } else {
        let_go(e); /* pythonfmu3 inserted the entry before it failed */
        snprintf(why, sizeof why, IMPLEMENTATION_NAME " could not instantiate the model: its "
                 "module imports, its class failed (" IMPLEMENTATION_NAME " 0.3.4 logs no "
                 "reason for a failed instantiation)");
    }
    py.GILState_Release(gil);
    free(path);
    if (!c) refuse3(instanceEnvironment, logMessage, why);
    return c;
}

static fmi3Instance unsupported(fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                const char *kind)
{
    char why[256];
    snprintf(why, sizeof why, "this FMU is a co-simulation FMU only: %s is not supported "
             "(use fmi3InstantiateCoSimulation)", kind);
    refuse3(env, log, why);
    return NULL;
}

EXPORT fmi3Instance fmi3InstantiateModelExchange(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage)
{
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible;
    (void)loggingOn;
    return unsupported(instanceEnvironment, logMessage, "model exchange");
}

EXPORT fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible;
    (void)loggingOn; (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    return unsupported(instanceEnvironment, logMessage, "scheduled execution");
}

EXPORT void fmi3FreeInstance(fmi3Instance c)
{
    if (!c) return;
    if (!p_fmi3FreeInstance) { refuse_stale("fmi3FreeInstance", c); return; } /* no instance yet */ /* FMI 3.0: a NULL instance is ignored */
    struct instance *inst = unlink_live(c);
    if (!inst) { refuse_stale("fmi3FreeInstance", c); return; }
    p_fmi3FreeInstance(c);
    forget(inst);
}

/* the serialized state, sealed (fmu_loader.c, "sealed serialized states") */
EXPORT fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState,
                                             size_t *size)
{
    if (!p_fmi3SerializedFMUStateSize) return fmi3Error;
    if (!lookup(instance, NULL)) {
        refuse_stale("fmi3SerializedFMUStateSize", instance);
        return fmi3Error;
    }
    fmi3Status status = p_fmi3SerializedFMUStateSize(instance, FMUState, size);
    if (status <= fmi3Warning && size) *size += SEAL_SIZE;
    return status;
}

EXPORT fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                        fmi3Byte serializedState[], size_t size)
{
    struct instance inst;
    char why[256];
    if (!p_fmi3SerializeFMUState) return fmi3Error;
    if (!lookup(instance, &inst)) {
        refuse_stale("fmi3SerializeFMUState", instance);
        return fmi3Error;
    }
    if (!serializedState || size < SEAL_SIZE) {
        snprintf(why, sizeof why, "fmi3SerializeFMUState: a buffer of %zu bytes cannot hold "
                 "a state (pass the size fmi3SerializedFMUStateSize returned)", size);
        log_error(&inst, why);
        return fmi3Error;
    }
    fmi3Status status = p_fmi3SerializeFMUState(instance, FMUState,
                                                serializedState + SEAL_SIZE, size - SEAL_SIZE);
    if (status <= fmi3Warning) seal((unsigned char *)serializedState, size);
    return status;
}

EXPORT fmi3Status fmi3DeserializeFMUState(fmi3Instance instance,
                                          const fmi3Byte serializedState[], size_t size,
                                          fmi3FMUState *FMUState)
{
    struct instance inst;
    char why[512], msg[600];
    if (!p_fmi3DeserializeFMUState) return fmi3Error;
    if (!lookup(instance, &inst)) {
        refuse_stale("fmi3DeserializeFMUState", instance);
        return fmi3Error;
    }
    if (!sealed((const unsigned char *)serializedState, size, why, sizeof why)) {
        snprintf(msg, sizeof msg, "fmi3DeserializeFMUState: %s: the state is refused", why);
        log_error(&inst, msg);
        return fmi3Error;
    }
    return p_fmi3DeserializeFMUState(instance, serializedState + SEAL_SIZE, size - SEAL_SIZE,
                                     FMUState);
}

/* every other function takes the instance that fmi3InstantiateCoSimulation returned: refused
 * when it is no live instance (fmu_loader.c, "live instances"); generated from fmpy's
 * fmi3FunctionTypes.h, the standard's header */
#define FORWARD(name, params, args) \
    EXPORT fmi3Status name params { \
        if (!p_##name) return fmi3Error; \
        if (!lookup(instance, NULL)) { refuse_stale(#name, instance); return fmi3Error; } \
        return p_##name args; \
    }

FORWARD(fmi3SetDebugLogging, (fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories, const fmi3String categories[]),
        (instance, loggingOn, nCategories, categories))
FORWARD(fmi3EnterInitializationMode, (fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance, fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime),
        (instance, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime))
FORWARD(fmi3ExitInitializationMode, (fmi3Instance instance),
        (instance))
FORWARD(fmi3EnterEventMode, (fmi3Instance instance),
        (instance))
FORWARD(fmi3Terminate, (fmi3Instance instance),
        (instance))
FORWARD(fmi3Reset, (fmi3Instance instance),
        (instance))
FORWARD(fmi3GetFloat32, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float32 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3GetFloat64, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3GetInt8, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int8 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3GetUInt8, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt8 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3GetInt16, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int16 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3GetUInt16, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt16 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3GetInt32, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int32 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3GetUInt32, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt32 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3GetInt64, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int64 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3GetUInt64, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3GetBoolean, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Boolean values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3GetString, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3String values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3GetBinary, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, size_t valueSizes[], fmi3Binary values[], size_t nValues),
        (instance, valueReferences, nValueReferences, valueSizes, values, nValues))
FORWARD(fmi3GetClock, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Clock values[]),
        (instance, valueReferences, nValueReferences, values))
FORWARD(fmi3SetFloat32, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float32 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3SetFloat64, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3SetInt8, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int8 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3SetUInt8, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt8 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3SetInt16, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int16 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3SetUInt16, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt16 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3SetInt32, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int32 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3SetUInt32, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt32 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3SetInt64, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int64 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3SetUInt64, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3SetBoolean, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Boolean values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3SetString, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3String values[], size_t nValues),
        (instance, valueReferences, nValueReferences, values, nValues))
FORWARD(fmi3SetBinary, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const size_t valueSizes[], const fmi3Binary values[], size_t nValues),
        (instance, valueReferences, nValueReferences, valueSizes, values, nValues))
FORWARD(fmi3SetClock, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Clock values[]),
        (instance, valueReferences, nValueReferences, values))
FORWARD(fmi3GetNumberOfVariableDependencies, (fmi3Instance instance, fmi3ValueReference valueReference, size_t* nDependencies),
        (instance, valueReference, nDependencies))
FORWARD(fmi3GetVariableDependencies, (fmi3Instance instance, fmi3ValueReference dependent, size_t elementIndicesOfDependent[], fmi3ValueReference independents[], size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[], size_t nDependencies),
        (instance, dependent, elementIndicesOfDependent, independents, elementIndicesOfIndependents, dependencyKinds, nDependencies))
FORWARD(fmi3GetFMUState, (fmi3Instance instance, fmi3FMUState* FMUState),
        (instance, FMUState))
FORWARD(fmi3SetFMUState, (fmi3Instance instance, fmi3FMUState FMUState),
        (instance, FMUState))
FORWARD(fmi3FreeFMUState, (fmi3Instance instance, fmi3FMUState* FMUState),
        (instance, FMUState))
FORWARD(fmi3GetDirectionalDerivative, (fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity),
        (instance, unknowns, nUnknowns, knowns, nKnowns, seed, nSeed, sensitivity, nSensitivity))
FORWARD(fmi3GetAdjointDerivative, (fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity),
        (instance, unknowns, nUnknowns, knowns, nKnowns, seed, nSeed, sensitivity, nSensitivity))
FORWARD(fmi3EnterConfigurationMode, (fmi3Instance instance),
        (instance))
FORWARD(fmi3ExitConfigurationMode, (fmi3Instance instance),
        (instance))
FORWARD(fmi3GetIntervalDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]),
        (instance, valueReferences, nValueReferences, intervals, qualifiers))
FORWARD(fmi3GetIntervalFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]),
        (instance, valueReferences, nValueReferences, counters, resolutions, qualifiers))
FORWARD(fmi3GetShiftDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 shifts[]),
        (instance, valueReferences, nValueReferences, shifts))
FORWARD(fmi3GetShiftFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]),
        (instance, valueReferences, nValueReferences, counters, resolutions))
FORWARD(fmi3SetIntervalDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 intervals[]),
        (instance, valueReferences, nValueReferences, intervals))
FORWARD(fmi3SetIntervalFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]),
        (instance, valueReferences, nValueReferences, counters, resolutions))
FORWARD(fmi3SetShiftDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 shifts[]),
        (instance, valueReferences, nValueReferences, shifts))
FORWARD(fmi3SetShiftFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]),
        (instance, valueReferences, nValueReferences, counters, resolutions))
FORWARD(fmi3EvaluateDiscreteStates, (fmi3Instance instance),
        (instance))
FORWARD(fmi3UpdateDiscreteStates, (fmi3Instance instance, fmi3Boolean* discreteStatesNeedUpdate, fmi3Boolean* terminateSimulation, fmi3Boolean* nominalsOfContinuousStatesChanged, fmi3Boolean* valuesOfContinuousStatesChanged, fmi3Boolean* nextEventTimeDefined, fmi3Float64* nextEventTime),
        (instance, discreteStatesNeedUpdate, terminateSimulation, nominalsOfContinuousStatesChanged, valuesOfContinuousStatesChanged, nextEventTimeDefined, nextEventTime))
FORWARD(fmi3EnterContinuousTimeMode, (fmi3Instance instance),
        (instance))
FORWARD(fmi3CompletedIntegratorStep, (fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean* enterEventMode, fmi3Boolean* terminateSimulation),
        (instance, noSetFMUStatePriorToCurrentPoint, enterEventMode, terminateSimulation))
FORWARD(fmi3SetTime, (fmi3Instance instance, fmi3Float64 time),
        (instance, time))
FORWARD(fmi3SetContinuousStates, (fmi3Instance instance, const fmi3Float64 continuousStates[], size_t nContinuousStates),
        (instance, continuousStates, nContinuousStates))
FORWARD(fmi3GetContinuousStateDerivatives, (fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates),
        (instance, derivatives, nContinuousStates))
FORWARD(fmi3GetEventIndicators, (fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators),
        (instance, eventIndicators, nEventIndicators))
FORWARD(fmi3GetContinuousStates, (fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates),
        (instance, continuousStates, nContinuousStates))
FORWARD(fmi3GetNominalsOfContinuousStates, (fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates),
        (instance, nominals, nContinuousStates))
FORWARD(fmi3GetNumberOfEventIndicators, (fmi3Instance instance, size_t* nEventIndicators),
        (instance, nEventIndicators))
FORWARD(fmi3GetNumberOfContinuousStates, (fmi3Instance instance, size_t* nContinuousStates),
        (instance, nContinuousStates))
FORWARD(fmi3EnterStepMode, (fmi3Instance instance),
        (instance))
FORWARD(fmi3GetOutputDerivatives, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues),
        (instance, valueReferences, nValueReferences, orders, values, nValues))
FORWARD(fmi3DoStep, (fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean* eventHandlingNeeded, fmi3Boolean* terminateSimulation, fmi3Boolean* earlyReturn, fmi3Float64* lastSuccessfulTime),
        (instance, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint, eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime))
FORWARD(fmi3ActivateModelPartition, (fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 activationTime),
        (instance, clockReference, activationTime))
