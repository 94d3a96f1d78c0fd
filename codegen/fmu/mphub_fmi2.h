/* mphub_fmi2.h: the FMI 2.0 types and the co-simulation functions this FMU defines (part of the
   FMU's sources, written by mphub-sym's codegen.fmu).

   A source FMU should build with the system compiler alone, so this file declares the FMI 2.0
   interface itself, following the standard's C calling interface (types fmi2Real = double,
   fmi2Integer = fmi2Boolean = int, fmi2ValueReference = unsigned int, opaque pointers for the
   component, its environment and a saved state). Where the standard headers are on the include
   path (an importing tool that compiles source FMUs, e.g. FMPy, puts them there), they are used
   instead, so the compiler checks every definition of this FMU against them. */
#ifndef MPHUB_FMI2_H
#define MPHUB_FMI2_H

#if defined(__has_include)
#if __has_include("fmi2Functions.h")
#define MPHUB_STANDARD_FMI2_HEADERS 1
#endif
#endif

#if defined(MPHUB_REQUIRE_STANDARD_FMI2_HEADERS) && !defined(MPHUB_STANDARD_FMI2_HEADERS)
#error "MPHUB_REQUIRE_STANDARD_FMI2_HEADERS: fmi2Functions.h is not on the include path"
#endif

#ifdef MPHUB_STANDARD_FMI2_HEADERS
#include "fmi2Functions.h"
#else

#include <stddef.h>

#if defined(_WIN32) || defined(__CYGWIN__)
#define MPHUB_FMI2_EXPORT __declspec(dllexport)
#elif defined(__GNUC__) && __GNUC__ >= 4
#define MPHUB_FMI2_EXPORT __attribute__((visibility("default")))
#else
#define MPHUB_FMI2_EXPORT
#endif

#ifdef __cplusplus
extern "C" {
#endif

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;

#define fmi2True 1
#define fmi2False 0

typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);

typedef struct {
  fmi2CallbackLogger logger;
  fmi2CallbackAllocateMemory allocateMemory;
  fmi2CallbackFreeMemory freeMemory;
  fmi2StepFinished stepFinished;
  fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define MPHUB_FMI2_API(ret) MPHUB_FMI2_EXPORT ret

/* common functions */
MPHUB_FMI2_API(const char *) fmi2GetTypesPlatform(void);
MPHUB_FMI2_API(const char *) fmi2GetVersion(void);
MPHUB_FMI2_API(fmi2Status) fmi2SetDebugLogging(fmi2Component, fmi2Boolean, size_t, const fmi2String[]);
MPHUB_FMI2_API(fmi2Component) fmi2Instantiate(fmi2String, fmi2Type, fmi2String, fmi2String,
                                              const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
MPHUB_FMI2_API(void) fmi2FreeInstance(fmi2Component);
MPHUB_FMI2_API(fmi2Status) fmi2SetupExperiment(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
MPHUB_FMI2_API(fmi2Status) fmi2EnterInitializationMode(fmi2Component);
MPHUB_FMI2_API(fmi2Status) fmi2ExitInitializationMode(fmi2Component);
MPHUB_FMI2_API(fmi2Status) fmi2Terminate(fmi2Component);
MPHUB_FMI2_API(fmi2Status) fmi2Reset(fmi2Component);
MPHUB_FMI2_API(fmi2Status) fmi2GetReal(fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[]);
MPHUB_FMI2_API(fmi2Status) fmi2GetInteger(fmi2Component, const fmi2ValueReference[], size_t, fmi2Integer[]);
MPHUB_FMI2_API(fmi2Status) fmi2GetBoolean(fmi2Component, const fmi2ValueReference[], size_t, fmi2Boolean[]);
MPHUB_FMI2_API(fmi2Status) fmi2GetString(fmi2Component, const fmi2ValueReference[], size_t, fmi2String[]);
MPHUB_FMI2_API(fmi2Status) fmi2SetReal(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Real[]);
MPHUB_FMI2_API(fmi2Status) fmi2SetInteger(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Integer[]);
MPHUB_FMI2_API(fmi2Status) fmi2SetBoolean(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Boolean[]);
MPHUB_FMI2_API(fmi2Status) fmi2SetString(fmi2Component, const fmi2ValueReference[], size_t, const fmi2String[]);
MPHUB_FMI2_API(fmi2Status) fmi2GetFMUstate(fmi2Component, fmi2FMUstate *);
MPHUB_FMI2_API(fmi2Status) fmi2SetFMUstate(fmi2Component, fmi2FMUstate);
MPHUB_FMI2_API(fmi2Status) fmi2FreeFMUstate(fmi2Component, fmi2FMUstate *);
MPHUB_FMI2_API(fmi2Status) fmi2SerializedFMUstateSize(fmi2Component, fmi2FMUstate, size_t *);
MPHUB_FMI2_API(fmi2Status) fmi2SerializeFMUstate(fmi2Component, fmi2FMUstate, fmi2Byte[], size_t);
MPHUB_FMI2_API(fmi2Status) fmi2DeSerializeFMUstate(fmi2Component, const fmi2Byte[], size_t, fmi2FMUstate *);
MPHUB_FMI2_API(fmi2Status) fmi2GetDirectionalDerivative(fmi2Component, const fmi2ValueReference[], size_t,
                                                        const fmi2ValueReference[], size_t, const fmi2Real[],
                                                        fmi2Real[]);
/* co-simulation functions */
MPHUB_FMI2_API(fmi2Status) fmi2SetRealInputDerivatives(fmi2Component, const fmi2ValueReference[], size_t,
                                                       const fmi2Integer[], const fmi2Real[]);
MPHUB_FMI2_API(fmi2Status) fmi2GetRealOutputDerivatives(fmi2Component, const fmi2ValueReference[], size_t,
                                                        const fmi2Integer[], fmi2Real[]);
MPHUB_FMI2_API(fmi2Status) fmi2DoStep(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
MPHUB_FMI2_API(fmi2Status) fmi2CancelStep(fmi2Component);
MPHUB_FMI2_API(fmi2Status) fmi2GetStatus(fmi2Component, const fmi2StatusKind, fmi2Status *);
MPHUB_FMI2_API(fmi2Status) fmi2GetRealStatus(fmi2Component, const fmi2StatusKind, fmi2Real *);
MPHUB_FMI2_API(fmi2Status) fmi2GetIntegerStatus(fmi2Component, const fmi2StatusKind, fmi2Integer *);
MPHUB_FMI2_API(fmi2Status) fmi2GetBooleanStatus(fmi2Component, const fmi2StatusKind, fmi2Boolean *);
MPHUB_FMI2_API(fmi2Status) fmi2GetStringStatus(fmi2Component, const fmi2StatusKind, fmi2String *);

#ifdef __cplusplus
}
#endif

#endif /* MPHUB_STANDARD_FMI2_HEADERS */
#endif /* MPHUB_FMI2_H */
