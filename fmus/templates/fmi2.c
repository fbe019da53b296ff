/* fmi2.c - FMI 2.0 Co-Simulation glue around fmu_core.h.
 *
 * Built as one translation unit: fmu_defs.h, the generated model_gen.c, fmu_core.h, this file.
 * Model Exchange, FMU state and derivative functions exist (fmpy binds every symbol) and
 * return fmi2Error; the modelDescription.xml does not claim them.
 */
#include <stdlib.h>

#include "fmu_defs.h"
#include "model_gen.c"
#include "fmi2Functions.h"
#include "fmu_core.h"

typedef struct {
    Core core;
    fmi2CallbackFunctions cb;
    char name[128];
    int logging;
} Instance2;

static void fmi2_log_to_master(void *owner, int status, const char *category, const char *message) {
    Instance2 *inst = (Instance2 *)owner;
    if (inst->cb.logger)
        inst->cb.logger(inst->cb.componentEnvironment, inst->name, (fmi2Status)status, category, "%s", message);
}

#define INST ((Instance2 *)c)
#define CHECK_INSTANCE(fn) \
    if (!c) return fmi2Error;

static fmi2Status unsupported(fmi2Component c, const char *fn) {
    if (c) core_log(&INST->core, CORE_ERROR, "logStatusError", "%s is not supported by this FMU", fn);
    return fmi2Error;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories; (void)categories;
    CHECK_INSTANCE(fmi2SetDebugLogging);
    INST->core.debug = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance2 *inst;
    (void)fmuResourceLocation; (void)visible;
    if (!functions) return NULL;
    if (fmuType != fmi2CoSimulation || !fmuGUID || strcmp(fmuGUID, MODEL_TOKEN) != 0) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName ? instanceName : "?", fmi2Error,
                              "logStatusError", "%s",
                              fmuType != fmi2CoSimulation ? "only Co-Simulation is supported"
                                                          : "GUID does not match this binary");
        return NULL;
    }
    inst = functions->allocateMemory ? (Instance2 *)functions->allocateMemory(1, sizeof(Instance2))
                                     : (Instance2 *)calloc(1, sizeof(Instance2));
    if (!inst) return NULL;
    memset(inst, 0, sizeof *inst);
    inst->cb = *functions;
    snprintf(inst->name, sizeof inst->name, "%s", instanceName ? instanceName : MODEL_IDENTIFIER_STR);
    core_defaults(&inst->core);
    inst->core.log = fmi2_log_to_master;
    inst->core.owner = inst;
    inst->core.debug = loggingOn ? 1 : 0;
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!c) return;
    if (INST->cb.freeMemory) INST->cb.freeMemory(c);
    else free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    /* the integration tolerance is the parameter solver.rtol, not the master's tolerance */
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    CHECK_INSTANCE(fmi2SetupExperiment);
    if (INST->core.mode != MODE_INSTANTIATED) return unsupported(c, "fmi2SetupExperiment after initialization");
    INST->core.t = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    CHECK_INSTANCE(fmi2EnterInitializationMode);
    return (fmi2Status)core_enter_init(&INST->core, INST->core.t);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    CHECK_INSTANCE(fmi2ExitInitializationMode);
    return (fmi2Status)core_exit_init(&INST->core);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    CHECK_INSTANCE(fmi2Terminate);
    INST->core.mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    CHECK_INSTANCE(fmi2Reset);
    core_defaults(&INST->core);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    size_t i;
    CHECK_INSTANCE(fmi2GetReal);
    for (i = 0; i < nvr; ++i)
        if (core_get_real(&INST->core, vr[i], &value[i]) != CORE_OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    size_t i;
    CHECK_INSTANCE(fmi2GetInteger);
    for (i = 0; i < nvr; ++i) {
        int v;
        if (core_get_int(&INST->core, vr[i], &v) != CORE_OK) return fmi2Error;
        value[i] = v;
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    (void)vr; (void)value;
    return nvr ? unsupported(c, "fmi2GetBoolean (no Boolean variables)") : fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)vr; (void)value;
    return nvr ? unsupported(c, "fmi2GetString (no String variables)") : fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    size_t i;
    CHECK_INSTANCE(fmi2SetReal);
    for (i = 0; i < nvr; ++i)
        if (core_set_real(&INST->core, vr[i], value[i]) != CORE_OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    size_t i;
    CHECK_INSTANCE(fmi2SetInteger);
    for (i = 0; i < nvr; ++i)
        if (core_set_int(&INST->core, vr[i], value[i]) != CORE_OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    (void)vr; (void)value;
    return nvr ? unsupported(c, "fmi2SetBoolean (no Boolean variables)") : fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)vr; (void)value;
    return nvr ? unsupported(c, "fmi2SetString (no String variables)") : fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    (void)FMUstate; return unsupported(c, "fmi2GetFMUstate");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    (void)FMUstate; return unsupported(c, "fmi2SetFMUstate");
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    (void)FMUstate; return unsupported(c, "fmi2FreeFMUstate");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)FMUstate; (void)size; return unsupported(c, "fmi2SerializedFMUstateSize");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    (void)FMUstate; (void)serializedState; (void)size; return unsupported(c, "fmi2SerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    (void)serializedState; (void)size; (void)FMUstate; return unsupported(c, "fmi2DeSerializeFMUstate");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

/* ---- Model Exchange: not provided ------------------------------------------------------------ */
fmi2Status fmi2EnterEventMode(fmi2Component c) { return unsupported(c, "fmi2EnterEventMode"); }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    (void)eventInfo; return unsupported(c, "fmi2NewDiscreteStates");
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { return unsupported(c, "fmi2EnterContinuousTimeMode"); }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    return unsupported(c, "fmi2CompletedIntegratorStep");
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) { (void)time; return unsupported(c, "fmi2SetTime"); }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    (void)x; (void)nx; return unsupported(c, "fmi2SetContinuousStates");
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    (void)derivatives; (void)nx; return unsupported(c, "fmi2GetDerivatives");
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators; (void)ni; return unsupported(c, "fmi2GetEventIndicators");
}
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)x; (void)nx; return unsupported(c, "fmi2GetContinuousStates");
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    (void)x_nominal; (void)nx; return unsupported(c, "fmi2GetNominalsOfContinuousStates");
}

/* ---- Co-Simulation ------------------------------------------------------------------------------ */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    return nvr ? unsupported(c, "fmi2SetRealInputDerivatives (inputs are held constant)") : fmi2OK;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    return nvr ? unsupported(c, "fmi2GetRealOutputDerivatives") : fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(fmi2DoStep);
    return (fmi2Status)core_do_step(&INST->core, currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep (doStep never returns pending)"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    CHECK_INSTANCE(fmi2GetStatus);
    if (s == fmi2DoStepStatus) {
        *value = INST->core.mode == MODE_FAILED ? fmi2Error : fmi2OK;
        return fmi2OK;
    }
    return fmi2Discard;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    CHECK_INSTANCE(fmi2GetRealStatus);
    if (s == fmi2LastSuccessfulTime) {
        *value = INST->core.t;
        return fmi2OK;
    }
    return fmi2Discard;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value; CHECK_INSTANCE(fmi2GetIntegerStatus); return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    CHECK_INSTANCE(fmi2GetBooleanStatus);
    if (s == fmi2Terminated) {
        *value = fmi2False;
        return fmi2OK;
    }
    return fmi2Discard;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value; CHECK_INSTANCE(fmi2GetStringStatus); return fmi2Discard;
}
