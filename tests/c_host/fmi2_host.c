/* A minimal FMI 2.0 co-simulation host in C (no Python in the process): loads the FMU's binary
 * from an unzipped FMU folder, runs instantiate, setup, initialisation, n steps of h and prints
 * the status of each call and the value of one Real output.  Used by tests/test_fmu_boundary.py
 * to check that a C host needs no LD_PRELOAD, PYTHONHOME or PYTHONPATH, and by
 * benchmarks/host_matrix.py.
 *
 *     fmi2_host UNZIPPED_DIR MODEL_IDENTIFIER GUID OUTPUT_VR STEPS STEP_SIZE [VR=VALUE ...]
 *
 * Each VR=VALUE is an fmi2SetReal in initialisation mode (a parameter or an input).  With any of
 * them, the instance is freed whatever its calls returned (also after a failed initialisation)
 * and a second instance runs the same steps without them: its lines start with "second ".
 * The steps stop at the first status that is not OK.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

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
typedef int (*SetReal)(fmi2Component, const fmi2ValueReference*, size_t, const double*);
typedef void (*FreeInstance)(fmi2Component);

typedef struct {
    Instantiate instantiate;
    SetupExperiment setup;
    Call enter, exit, terminate;
    DoStep doStep;
    GetReal getReal;
    SetReal setReal;
    FreeInstance freeInstance;
} Fmi2;

/* One instance: instantiate, setup, enter, the settings, exit, steps, get, terminate, free; the status of each
 * call on a line "<prefix><call> <status>".  Returns 1 if instantiate failed, else 0. */
static int run(const Fmi2* fmi, const char* guid, const char* resources, fmi2ValueReference vr, int steps, double h,
               int nset, char** set, const char* prefix)
{
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi->instantiate("c_host", 1 /* fmi2CoSimulation */, guid, resources, &callbacks, 0, 1);
    if (!c) {
        printf("%sinstantiate failed\n", prefix);
        return 1;
    }
    double value = 0.0;
    printf("%ssetup %d\n", prefix, fmi->setup(c, 0, 0.0, 0.0, 0, 0.0));
    printf("%senter %d\n", prefix, fmi->enter(c));
    for (int k = 0; k < nset; k++) {
        fmi2ValueReference set_vr = (fmi2ValueReference)strtoul(set[k], NULL, 10);
        double set_value = strtod(strchr(set[k], '=') + 1, NULL);
        printf("%sset %s %d\n", prefix, set[k], fmi->setReal(c, &set_vr, 1, &set_value));
    }
    int status = fmi->exit(c);
    printf("%sexit %d\n", prefix, status);
    for (int k = 0; k < steps && status == 0; k++) {
        status = fmi->doStep(c, k * h, h, 1);
        printf("%sstep %d\n", prefix, status);
    }
    if (status == 0) {
        printf("%sget %d\n", prefix, fmi->getReal(c, &vr, 1, &value));
        printf("%svalue %.17g\n", prefix, value);
        printf("%sterminate %d\n", prefix, fmi->terminate(c));
    }
    fmi->freeInstance(c);
    printf("%sfreed 0\n", prefix);
    return 0;
}

#define LOAD(field, name) fmi.field = (void*)dlsym(lib, #name); if (!fmi.field) { printf("missing %s\n", #name); return 2; }

int main(int argc, char** argv)
{
    if (argc < 7) {
        fprintf(stderr, "usage: %s UNZIPPED_DIR MODEL_IDENTIFIER GUID OUTPUT_VR STEPS STEP_SIZE [VR=VALUE ...]\n",
                argv[0]);
        return 2;
    }
    for (int k = 7; k < argc; k++) {
        if (!strchr(argv[k], '=')) {
            fprintf(stderr, "not VR=VALUE: %s\n", argv[k]);
            return 2;
        }
    }
    char path[4096], resources[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    snprintf(resources, sizeof resources, "file://%s/resources", argv[1]);
    void* lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        printf("dlopen failed: %s\n", dlerror());
        return 2;
    }
    Fmi2 fmi;
    LOAD(instantiate, fmi2Instantiate)
    LOAD(setup, fmi2SetupExperiment)
    LOAD(enter, fmi2EnterInitializationMode)
    LOAD(exit, fmi2ExitInitializationMode)
    LOAD(doStep, fmi2DoStep)
    LOAD(getReal, fmi2GetReal)
    LOAD(setReal, fmi2SetReal)
    LOAD(terminate, fmi2Terminate)
    LOAD(freeInstance, fmi2FreeInstance)
    fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[4]);
    int steps = atoi(argv[5]);
    double h = atof(argv[6]);
    if (run(&fmi, argv[3], resources, vr, steps, h, argc - 7, argv + 7, "")) {
        return 1;
    }
    if (argc > 7 && run(&fmi, argv[3], resources, vr, steps, h, 0, NULL, "second ")) {
        return 1;
    }
    return 0;
}
