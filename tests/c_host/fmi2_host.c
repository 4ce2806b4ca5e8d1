/* A minimal FMI 2.0 co-simulation host in C (no Python in the process): loads the FMU's binary
 * from an unzipped FMU folder, runs instantiate, setup, initialisation, n steps of h and prints
 * the status of each call and the value of one Real output.  Used by tests/test_fmu_boundary.py
 * to check that a C host needs no LD_PRELOAD, PYTHONHOME or PYTHONPATH, and by
 * benchmarks/fmu.py hosts.
 *
 *     fmi2_host UNZIPPED_DIR MODEL_IDENTIFIER GUID OUTPUT_VR STEPS STEP_SIZE [VR=VALUE ...]
 *
 * Each VR=VALUE is an fmi2SetReal in initialisation mode (a parameter or an input).  With any of
 * them, the instance is freed whatever its calls returned (also after a failed initialisation)
 * and a second instance runs the same steps without them: its lines start with "second ".
 * The steps stop at the first status that is not OK.
 *
 *     fmi2_host UNZIPPED_DIR MODEL_IDENTIFIER GUID OUTPUT_VR[,VR...] STEPS STEP_SIZE --input CSV VR[,VR...]
 *
 * drives the FMU by an input file as fmpy's simulate_fmu and fmusim do for a cross-check
 * (`<Model>_in.csv`: a header line, then rows "t, u_1, ..., u_m" at the communication points
 * t_k = k h; column i is set to the i-th input VR): the row at t_0 in initialisation mode, the
 * row at t_k before the step from t_k, and after initialisation and after every step a line
 * "row t y_1 ... y_p" with the outputs.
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

/* Comma-separated unsigned integers of `text` into `vrs` (at most `max`); returns the count. */
static int parse_vrs(const char* text, fmi2ValueReference* vrs, int max)
{
    int n = 0;
    for (const char* s = text; *s && n < max; s = strchr(s, ',') ? strchr(s, ',') + 1 : s + strlen(s)) {
        vrs[n++] = (fmi2ValueReference)strtoul(s, NULL, 10);
    }
    return n;
}

#define MAX_VRS 64
#define MAX_LINE 65536

/* Reads the next row of the input file and sets its values to the input VRs; the row must be at time t.
 * Returns the fmi2SetReal status, or 3 if the file ends or the row is at another time. */
static int set_input_row(const Fmi2* fmi, fmi2Component c, FILE* file, const fmi2ValueReference* vrs, int n,
                         double t)
{
    static char line[MAX_LINE];
    double u[MAX_VRS];
    if (!fgets(line, sizeof line, file)) {
        printf("input file ends before t = %.17g\n", t);
        return 3;
    }
    char* s = line;
    double row_time = strtod(s, &s);
    if (row_time - t > 1e-12 * (1.0 + t) || t - row_time > 1e-12 * (1.0 + t)) {
        printf("input row at t = %.17g, expected %.17g\n", row_time, t);
        return 3;
    }
    for (int i = 0; i < n; i++) {
        u[i] = strtod(s + 1, &s);                      /* s + 1 skips the comma */
    }
    int status = fmi->setReal(c, vrs, (size_t)n, u);
    if (status != 0) {
        printf("set %d\n", status);
    }
    return status;
}

/* The input-file run: see the header.  Returns 0, or 3 if the input file does not fit the steps. */
static int run_with_input(const Fmi2* fmi, const char* guid, const char* resources, const char* outputs,
                          int steps, double h, const char* csv, const char* inputs)
{
    fmi2ValueReference out_vr[MAX_VRS], in_vr[MAX_VRS];
    int n_out = parse_vrs(outputs, out_vr, MAX_VRS), n_in = parse_vrs(inputs, in_vr, MAX_VRS);
    static char header[MAX_LINE];
    FILE* file = fopen(csv, "r");
    if (!file || !fgets(header, sizeof header, file)) {
        printf("cannot read %s\n", csv);
        return 2;
    }
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi->instantiate("c_host", 1 /* fmi2CoSimulation */, guid, resources, &callbacks, 0, 1);
    if (!c) {
        printf("instantiate failed\n");
        fclose(file);
        return 1;
    }
    double y[MAX_VRS];
    printf("setup %d\n", fmi->setup(c, 0, 0.0, 0.0, 0, 0.0));
    printf("enter %d\n", fmi->enter(c));
    int status = set_input_row(fmi, c, file, in_vr, n_in, 0.0);
    if (status == 0) {
        status = fmi->exit(c);
        printf("exit %d\n", status);
    }
    for (int k = 0; status == 0; k++) {                /* after the step to t_k (k = 0: initialisation) */
        if ((status = fmi->getReal(c, out_vr, (size_t)n_out, y)) != 0) {
            printf("get %d\n", status);
            break;
        }
        printf("row %.17g", k * h);
        for (int i = 0; i < n_out; i++) {
            printf(" %.17g", y[i]);
        }
        printf("\n");
        if (k == steps) {
            break;
        }
        if (k > 0 && (status = set_input_row(fmi, c, file, in_vr, n_in, k * h)) != 0) {
            break;                                     /* (the row at t_0 was set in initialisation mode) */
        }
        if ((status = fmi->doStep(c, k * h, h, 1)) != 0) {
            printf("step %d\n", status);
        }
    }
    fclose(file);
    if (status == 0) {
        printf("terminate %d\n", fmi->terminate(c));
    }
    fmi->freeInstance(c);
    printf("freed 0\n");
    return status == 3 ? 3 : 0;
}

#define LOAD(field, name) fmi.field = (void*)dlsym(lib, #name); if (!fmi.field) { printf("missing %s\n", #name); return 2; }

int main(int argc, char** argv)
{
    if (argc < 7) {
        fprintf(stderr, "usage: %s UNZIPPED_DIR MODEL_IDENTIFIER GUID OUTPUT_VR STEPS STEP_SIZE [VR=VALUE ...]\n"
                        "   or: %s UNZIPPED_DIR MODEL_IDENTIFIER GUID OUTPUT_VR[,VR...] STEPS STEP_SIZE --input CSV VR[,VR...]\n",
                argv[0], argv[0]);
        return 2;
    }
    int input_mode = argc == 10 && strcmp(argv[7], "--input") == 0;
    for (int k = 7; k < argc && !input_mode; k++) {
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
    if (input_mode) {
        return run_with_input(&fmi, argv[3], resources, argv[4], steps, h, argv[8], argv[9]);
    }
    if (run(&fmi, argv[3], resources, vr, steps, h, argc - 7, argv + 7, "")) {
        return 1;
    }
    if (argc > 7 && run(&fmi, argv[3], resources, vr, steps, h, 0, NULL, "second ")) {
        return 1;
    }
    return 0;
}
