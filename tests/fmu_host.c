/* A minimal FMI 2.0 co-simulation host that is not Python, as Simulink, OpenModelica and
 * Dymola are not: it loads an extracted FMU's binary, sets real variables, takes equal
 * communication steps and prints the requested outputs, one per line.
 *
 *   fmu_host BINARY UNZIPPED_DIR GUID STOP_TIME STEP OUT_VR,OUT_VR,... [VR=VALUE ...]
 *
 * Used by tests/test_fmu.py; built with the FMI headers that fmpy ships (fmpy/c-code).
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list args;
    (void)env;
    (void)name;
    va_start(args, message);
    fprintf(stderr, "[%d %s] ", (int)status, category ? category : "");
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

#define LOAD(T, name)                                    \
    T *name = (T *)dlsym(lib, #name);                    \
    if (!name) {                                         \
        fprintf(stderr, "missing symbol %s\n", #name);   \
        return 3;                                        \
    }

int main(int argc, char **argv) {
    if (argc < 7) {
        fprintf(stderr, "usage: %s BINARY DIR GUID STOP STEP OUT_VRS [VR=VALUE ...]\n", argv[0]);
        return 2;
    }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        return 3;
    }
    LOAD(fmi2InstantiateTYPE, fmi2Instantiate)
    LOAD(fmi2SetupExperimentTYPE, fmi2SetupExperiment)
    LOAD(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
    LOAD(fmi2SetRealTYPE, fmi2SetReal)
    LOAD(fmi2GetRealTYPE, fmi2GetReal)
    LOAD(fmi2DoStepTYPE, fmi2DoStep)
    LOAD(fmi2TerminateTYPE, fmi2Terminate)
    LOAD(fmi2FreeInstanceTYPE, fmi2FreeInstance)

    char uri[4096];
    snprintf(uri, sizeof uri, "file://%s/resources", argv[2]);
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c =
        fmi2Instantiate("host", fmi2CoSimulation, argv[3], uri, &callbacks, fmi2False, fmi2True);
    if (!c) {
        fprintf(stderr, "fmi2Instantiate failed\n");
        return 4;
    }
    double stop = atof(argv[4]), step = atof(argv[5]);
    fmi2ValueReference out[64];
    size_t n_out = 0;
    for (char *tok = strtok(argv[6], ","); tok && n_out < 64; tok = strtok(NULL, ","))
        out[n_out++] = (fmi2ValueReference)atoi(tok);

    if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2True, stop) > fmi2Warning) return 5;
    if (fmi2EnterInitializationMode(c) > fmi2Warning) return 5;
    for (int i = 7; i < argc; i++) {
        const char *eq = strchr(argv[i], '=');
        if (!eq) return 2;
        fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[i]);
        double value = atof(eq + 1);
        if (fmi2SetReal(c, &vr, 1, &value) > fmi2Warning) return 6;
    }
    if (fmi2ExitInitializationMode(c) > fmi2Warning) return 5;
    long n = (long)(stop / step + 0.5);
    for (long k = 0; k < n; k++) {
        if (fmi2DoStep(c, k * step, step, fmi2True) > fmi2Warning) {
            fprintf(stderr, "fmi2DoStep failed at t = %g\n", k * step);
            return 7;
        }
    }
    double values[64];
    if (fmi2GetReal(c, out, n_out, values) > fmi2Warning) return 8;
    for (size_t i = 0; i < n_out; i++) printf("%.17g\n", values[i]);
    fflush(stdout);
    fmi2Terminate(c);
    fmi2FreeInstance(c);
    dlclose(lib);
    return 0;
}
