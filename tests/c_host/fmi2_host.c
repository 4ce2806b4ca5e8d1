/* A minimal FMI 2.0 co-simulation host in C (no Python in the process): loads the FMU's binary
 * from an unzipped FMU folder, runs instantiate, setup, initialisation, n steps of h and prints
 * the status of each call and the value of one Real output.  Used by tests/test_fmu_boundary.py
 * to check that a C host needs no LD_PRELOAD, PYTHONHOME or PYTHONPATH.
 *
 *     fmi2_host UNZIPPED_DIR MODEL_IDENTIFIER GUID OUTPUT_VR STEPS STEP_SIZE
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

typedef void* fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef struct {
    void (*logger)(void*, const char*, int, const char*, const char*, ...);
    void* (*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void*);
    void* stepFinished;
    void* componentEnvironment;
} fmi2CallbackFunctions;

static void logger(void* env, const char* name, int status, const char* category, const char* message, ...)
{
    (void)env; (void)name; (void)category;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[status %d] ", status);
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
}

typedef fmi2Component (*Instantiate)(const char*, int, const char*, const char*, const fmi2CallbackFunctions*,
                                     int, int);
typedef int (*SetupExperiment)(fmi2Component, int, double, double, int, double);
typedef int (*Call)(fmi2Component);
typedef int (*DoStep)(fmi2Component, double, double, int);
typedef int (*GetReal)(fmi2Component, const fmi2ValueReference*, size_t, double*);
typedef void (*FreeInstance)(fmi2Component);

#define LOAD(type, name) type name = (type)dlsym(lib, #name); if (!name) { printf("missing %s\n", #name); return 2; }

int main(int argc, char** argv)
{
    if (argc != 7) {
        fprintf(stderr, "usage: %s UNZIPPED_DIR MODEL_IDENTIFIER GUID OUTPUT_VR STEPS STEP_SIZE\n", argv[0]);
        return 2;
    }
    char path[4096], resources[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    snprintf(resources, sizeof resources, "file://%s/resources", argv[1]);
    void* lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        printf("dlopen failed: %s\n", dlerror());
        return 2;
    }
    LOAD(Instantiate, fmi2Instantiate)
    LOAD(SetupExperiment, fmi2SetupExperiment)
    LOAD(Call, fmi2EnterInitializationMode)
    LOAD(Call, fmi2ExitInitializationMode)
    LOAD(DoStep, fmi2DoStep)
    LOAD(GetReal, fmi2GetReal)
    LOAD(Call, fmi2Terminate)
    LOAD(FreeInstance, fmi2FreeInstance)
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("c_host", 1 /* fmi2CoSimulation */, argv[3], resources, &callbacks, 0, 1);
    if (!c) {
        printf("instantiate failed\n");
        return 1;
    }
    fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[4]);
    int steps = atoi(argv[5]);
    double h = atof(argv[6]), value = 0.0;
    printf("setup %d\n", fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0));
    printf("enter %d\n", fmi2EnterInitializationMode(c));
    printf("exit %d\n", fmi2ExitInitializationMode(c));
    for (int k = 0; k < steps; k++) {
        printf("step %d\n", fmi2DoStep(c, k * h, h, 1));
    }
    printf("get %d\n", fmi2GetReal(c, &vr, 1, &value));
    printf("value %.17g\n", value);
    printf("terminate %d\n", fmi2Terminate(c));
    fmi2FreeInstance(c);
    return 0;
}
