/*
 * A minimal FMI 2.0 co-simulation host in C, with no Python in its process.
 *
 *   host run PLANT_DIR [CONTROLLER_DIR]
 *       Loads the unzipped native FMU(s) with dlopen and runs 5 s at 5 ms:
 *       with a controller (20 ms, its default parameters: the proposed method)
 *       the closed loop, controller first (measurements to the controller,
 *       U[k mod 4 + 1] to the plant: no added delay), else the plant alone with one
 *       5 ms pulse of 2.7e-4 kg/s at 0.1 s. Sensor noise on (seed 3). Prints
 *       CSV: time,u,z,dz,p_a,p_b,z_meas,dz_meas,p_a_meas,p_b_meas,u_act.
 *   host mpc CLOSED_LOOP_DIR
 *       The closed loop as one FMU (PneumaticIsolationTableMPC): the same run as
 *       "host run PLANT_DIR CONTROLLER_DIR" (5 s at 5 ms, default parameters, sensor
 *       noise on, seed 3), the same CSV, u being the FMU's output u (the command over
 *       the next 5 ms; at 5 s the one after the end, where "run" prints 0).
 *   host abuse FMU_DIR
 *       A fixed sequence of legal and illegal calls on several instances;
 *       checks every status and that every allocation is freed.
 *   host states FMU_DIR OTHER_FMU_DIR
 *       Saved states that are not the instance's: every call that takes one (set, size,
 *       serialize, get, deserialize, free) with a state the instance freed, one of
 *       another instance of the FMU, one of another FMU (OTHER_FMU_DIR) and a pointer
 *       to no state must return fmi2Error and change nothing (a step after each gives
 *       the outputs of an instance that never saw it); then states left live at
 *       fmi2FreeInstance, which frees them.
 *   host step FMU_DIR H
 *       One fmi2DoStep of H seconds from 0 after the default initialization (stop
 *       time 5 s); prints its status and the FMU's last log message.
 *
 * One source for Linux and Windows: the platform layer below opens
 * binaries/linux64/<id>.so with dlopen, or binaries/win64/<id>.dll with LoadLibrary
 * (built with mingw-w64, it runs under wine too). FMU folders are absolute paths
 * (C:\... or Z:\... under wine on Windows).
 *
 * Exit status: 0 OK, 1 usage or load error, 2 an unexpected status (step: a status
 * other than fmi2OK), 3 libpython is mapped into the process (checked after loading and
 * again after the run), 4 a leak (allocations not freed).
 */
#include <ctype.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

/* -- the platform: open a library, find a symbol, close it, the error's text; paths ---- */

#ifdef _WIN32
#include <windows.h>
#include <tlhelp32.h>

#define PLATFORM "win64"
#define LIBRARY_SUFFIX ".dll"
#define SEP "\\"
typedef HMODULE Library;

static Library library_open(const char *path) {
    SetErrorMode(SEM_FAILCRITICALERRORS | SEM_NOOPENFILEERRORBOX);   /* no dialog boxes */
    return LoadLibraryA(path);
}

static void *library_symbol(Library lib, const char *name) {
    FARPROC proc = GetProcAddress(lib, name);
    void *p;
    memcpy(&p, &proc, sizeof p);                  /* a function pointer, as dlsym's */
    return p;
}

static void library_close(Library lib) { FreeLibrary(lib); }

/* The text of the last failed library_open / library_symbol. */
static const char *library_error(char *text, size_t size) {
    DWORD code = GetLastError();
    size_t n = (size_t)snprintf(text, size, "error %lu: ", (unsigned long)code);
    if (n < size && FormatMessageA(FORMAT_MESSAGE_FROM_SYSTEM | FORMAT_MESSAGE_IGNORE_INSERTS,
                                   NULL, code, 0, text + n, (DWORD)(size - n), NULL) == 0)
        snprintf(text + n, size - n, "(no system message)");
    for (n = strlen(text); n > 0 && isspace((unsigned char)text[n - 1]); n--) text[n - 1] = '\0';
    return text;
}

static int is_absolute(const char *path) {
    int drive = isalpha((unsigned char)path[0]) && path[1] == ':';
    return (drive && (path[2] == '\\' || path[2] == '/')) || (path[0] == '\\' && path[1] == '\\');
}

/* file:///C:/dir/resources: the drive's path with forward slashes. */
static void resources_uri(const char *dir, char *uri, size_t size) {
    size_t n = (size_t)snprintf(uri, size, "file:///%s/resources", dir);
    for (size_t i = 0; i < n && i < size; i++)
        if (uri[i] == '\\') uri[i] = '/';
}

static int python_is_mapped(void) {
    MODULEENTRY32 module;
    int found = 0;
    HANDLE snapshot = CreateToolhelp32Snapshot(TH32CS_SNAPMODULE, 0);
    if (snapshot == INVALID_HANDLE_VALUE) return 0;
    module.dwSize = sizeof module;
    for (BOOL ok = Module32First(snapshot, &module); ok; ok = Module32Next(snapshot, &module)) {
        char name[sizeof module.szModule];
        size_t i;
        for (i = 0; module.szModule[i] && i + 1 < sizeof name; i++)
            name[i] = (char)tolower((unsigned char)module.szModule[i]);
        name[i] = '\0';
        if (strstr(name, "python")) found = 1;
    }
    CloseHandle(snapshot);
    return found;
}
#else
#include <dlfcn.h>

#define PLATFORM "linux64"
#define LIBRARY_SUFFIX ".so"
#define SEP "/"
typedef void *Library;

static Library library_open(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }

static void *library_symbol(Library lib, const char *name) { return dlsym(lib, name); }

static void library_close(Library lib) { dlclose(lib); }

static const char *library_error(char *text, size_t size) {
    const char *why = dlerror();
    snprintf(text, size, "%s", why ? why : "(no dlerror)");
    return text;
}

static int is_absolute(const char *path) { return path[0] == '/'; }

static void resources_uri(const char *dir, char *uri, size_t size) {
    snprintf(uri, size, "file://%s/resources", dir);
}

static int python_is_mapped(void) {
    char line[4096];
    int found = 0;
    FILE *fp = fopen("/proc/self/maps", "r");
    if (!fp) return 0;
    while (fgets(line, sizeof line, fp))
        if (strstr(line, "libpython")) found = 1;
    fclose(fp);
    return found;
}
#endif

/* -- the host ---------------------------------------------------------------------------- */

typedef struct {
    Library lib;
    char guid[128];
    char dir[4096];
    char resources[4200];         /* file: URI of the FMU's resources folder */
    char xml[1 << 17];
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2ResetTYPE *reset;
    fmi2GetRealTYPE *get_real;
    fmi2SetRealTYPE *set_real;
    fmi2GetIntegerTYPE *get_integer;
    fmi2SetIntegerTYPE *set_integer;
    fmi2SetBooleanTYPE *set_boolean;
    fmi2GetBooleanTYPE *get_boolean;
    fmi2DoStepTYPE *do_step;
    fmi2SetDebugLoggingTYPE *set_debug_logging;
    fmi2GetFMUstateTYPE *get_state;
    fmi2SetFMUstateTYPE *set_state;
    fmi2FreeFMUstateTYPE *free_state;
    fmi2SerializedFMUstateSizeTYPE *serialized_size;
    fmi2SerializeFMUstateTYPE *serialize;
    fmi2DeSerializeFMUstateTYPE *deserialize;
    fmi2GetStringTYPE *get_string;
} Fmu;

static long live_allocations;     /* the host's own bookkeeping (a test program) */
static long messages;
static char last_message[2048];   /* the FMUs' last log message, printed with a failure */

static void *allocate(size_t n, size_t size) {
    void *p = calloc(n, size);
    if (p) live_allocations++;
    return p;
}

static void release(void *p) {
    if (p) live_allocations--;
    free(p);
}

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list args;
    (void)env;
    messages++;
    va_start(args, message);
    vsnprintf(last_message, sizeof last_message, message, args);
    va_end(args);
    if (getenv("HOST_VERBOSE"))
        fprintf(stderr, "[%s|%d|%s] %s\n", name, (int)status, category, last_message);
}

static const char *status_name(int status) {
    static const char *const NAMES[] = {"fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error",
                                        "fmi2Fatal", "fmi2Pending"};
    return status >= 0 && status <= 5 ? NAMES[status] : "(not an fmi2Status)";
}

static const fmi2CallbackFunctions CALLBACKS = {logger, allocate, release, NULL, NULL};

static int load(Fmu *f, const char *dir) {
    char path[8192], why[1024], *p, *name, id[256];
    FILE *fp;
    size_t n;
    if (!is_absolute(dir)) {
        fprintf(stderr, "%s: give the FMU folder as an absolute path\n", dir);
        return 1;
    }
    snprintf(f->dir, sizeof f->dir, "%s", dir);
    resources_uri(dir, f->resources, sizeof f->resources);
    snprintf(path, sizeof path, "%s" SEP "modelDescription.xml", dir);
    fp = fopen(path, "rb");
    if (!fp) { fprintf(stderr, "cannot open %s\n", path); return 1; }
    n = fread(f->xml, 1, sizeof f->xml - 1, fp);
    fclose(fp);
    f->xml[n] = '\0';
    p = strstr(f->xml, " guid=\"");
    name = strstr(f->xml, "modelIdentifier=\"");
    if (!p || !name) { fprintf(stderr, "no guid or modelIdentifier in %s\n", path); return 1; }
    sscanf(p + 7, "%127[^\"]", f->guid);
    sscanf(name + 17, "%255[^\"]", id);
    snprintf(path, sizeof path, "%s" SEP "binaries" SEP PLATFORM SEP "%s" LIBRARY_SUFFIX, dir, id);
    fp = fopen(path, "rb");
    if (!fp) {
        fprintf(stderr, "%s: no such file: the FMU has no " PLATFORM " binary (build it from its "
                "sources/)\n", path);
        return 1;
    }
    fclose(fp);
    f->lib = library_open(path);
    if (!f->lib) {
        fprintf(stderr, "cannot load %s (not a " PLATFORM " library?): %s\n", path,
                library_error(why, sizeof why));
        return 1;
    }
#define SYM(field, fname) \
    *(void **)(&f->field) = library_symbol(f->lib, fname); \
    if (!f->field) { fprintf(stderr, "%s exports no %s\n", path, fname); return 1; }
    SYM(instantiate, "fmi2Instantiate") SYM(free_instance, "fmi2FreeInstance")
    SYM(setup, "fmi2SetupExperiment") SYM(enter, "fmi2EnterInitializationMode")
    SYM(exit_init, "fmi2ExitInitializationMode") SYM(terminate, "fmi2Terminate")
    SYM(reset, "fmi2Reset") SYM(get_real, "fmi2GetReal") SYM(set_real, "fmi2SetReal")
    SYM(get_integer, "fmi2GetInteger") SYM(set_integer, "fmi2SetInteger")
    SYM(set_boolean, "fmi2SetBoolean") SYM(get_boolean, "fmi2GetBoolean")
    SYM(do_step, "fmi2DoStep") SYM(set_debug_logging, "fmi2SetDebugLogging")
    SYM(get_state, "fmi2GetFMUstate") SYM(set_state, "fmi2SetFMUstate")
    SYM(free_state, "fmi2FreeFMUstate") SYM(serialized_size, "fmi2SerializedFMUstateSize")
    SYM(serialize, "fmi2SerializeFMUstate") SYM(deserialize, "fmi2DeSerializeFMUstate")
    SYM(get_string, "fmi2GetString")
#undef SYM
    return 0;
}

/* The value reference of a variable, from modelDescription.xml. */
static fmi2ValueReference vr_of(const Fmu *f, const char *name) {
    char key[256];
    const char *p;
    snprintf(key, sizeof key, "name=\"%s\"", name);
    p = strstr(f->xml, key);
    if (!p) { fprintf(stderr, "no variable %s\n", name); exit(1); }
    p = strstr(p, "valueReference=\"");
    return (fmi2ValueReference)strtoul(p + 16, NULL, 10);
}

#define EXPECT(call, want) \
    do { \
        int got_ = (int)(call); \
        if (got_ != (int)(want)) { \
            fprintf(stderr, "line %d: %s returned %s, expected %s (the FMU's last message: " \
                    "%s)\n", __LINE__, #call, status_name(got_), status_name((int)(want)), \
                    messages ? last_message : "none"); \
            return 2; \
        } \
    } while (0)

static const char *OUT_NAMES[] = {"z", "dz", "p_a", "p_b", "z_meas", "dz_meas", "p_a_meas",
                                  "p_b_meas", "u_act"};

static int start(Fmu *f, fmi2Component c, double stop) {
    EXPECT(f->setup(c, fmi2False, 0.0, 0.0, fmi2True, stop), fmi2OK);
    EXPECT(f->enter(c), fmi2OK);
    return 0;
}

static int run(Fmu *plant, Fmu *ctrl) {
    const double h = 0.005, stop = 5.0;
    fmi2ValueReference out[9], vr_u = vr_of(plant, "u"), vr_noise = vr_of(plant, "sensor_noise");
    fmi2ValueReference vr_seed = vr_of(plant, "seed"), meas_in[4], U[4];
    fmi2Component p, c = NULL;
    fmi2Boolean on = fmi2True;
    fmi2Integer seed = 3;
    double y[9], Uv[4] = {0, 0, 0, 0};
    for (int i = 0; i < 9; i++) out[i] = vr_of(plant, OUT_NAMES[i]);
    p = plant->instantiate("plant", fmi2CoSimulation, plant->guid, plant->resources, &CALLBACKS,
                           fmi2False, fmi2False);
    if (!p) return 2;
    if (start(plant, p, stop)) return 2;
    EXPECT(plant->set_boolean(p, &vr_noise, 1, &on), fmi2OK);
    EXPECT(plant->set_integer(p, &vr_seed, 1, &seed), fmi2OK);
    EXPECT(plant->exit_init(p), fmi2OK);
    if (ctrl) {
        for (int i = 0; i < 4; i++) {
            char name[16];
            meas_in[i] = vr_of(ctrl, OUT_NAMES[4 + i]);
            snprintf(name, sizeof name, "U[%d]", i + 1);
            U[i] = vr_of(ctrl, name);
        }
        c = ctrl->instantiate("controller", fmi2CoSimulation, ctrl->guid, ctrl->resources, &CALLBACKS,
                              fmi2False, fmi2False);
        if (!c) return 2;
        if (start(ctrl, c, stop)) return 2;
        EXPECT(ctrl->exit_init(c), fmi2OK);
    }
    EXPECT(plant->get_real(p, out, 9, y), fmi2OK);
    printf("time,u,z,dz,p_a,p_b,z_meas,dz_meas,p_a_meas,p_b_meas,u_act\n");
    for (long k = 0; k < (long)llround(stop / h); k++) {
        double t = k * h, u;
        if (ctrl) {
            if (k % 4 == 0) {
                double meas[4] = {y[4], y[5], y[6], y[7]};
                EXPECT(ctrl->set_real(c, meas_in, 4, meas), fmi2OK);
                EXPECT(ctrl->do_step(c, t, 4 * h, fmi2True), fmi2OK);
                EXPECT(ctrl->get_real(c, U, 4, Uv), fmi2OK);
            }
            u = Uv[k % 4];
        } else {
            u = (t >= 0.1 - 1e-12 && t < 0.105 - 1e-12) ? 2.7e-4 : 0.0;
        }
        printf("%.17g,%.17g", t, u);
        for (int i = 0; i < 9; i++) printf(",%.17g", y[i]);
        printf("\n");
        EXPECT(plant->set_real(p, &vr_u, 1, &u), fmi2OK);
        EXPECT(plant->do_step(p, t, h, fmi2True), fmi2OK);
        EXPECT(plant->get_real(p, out, 9, y), fmi2OK);
    }
    printf("%.17g,%.17g", 5.0, 0.0);
    for (int i = 0; i < 9; i++) printf(",%.17g", y[i]);
    printf("\n");
    EXPECT(plant->terminate(p), fmi2OK);
    plant->free_instance(p);
    if (ctrl) {
        EXPECT(ctrl->terminate(c), fmi2OK);
        ctrl->free_instance(c);
    }
    return 0;
}

/* The closed-loop FMU alone: its outputs at every 5 ms communication point. */
static int mpc(Fmu *f) {
    const double h = 0.005, stop = 5.0;
    fmi2ValueReference out[10], vr_noise = vr_of(f, "sensor_noise"), vr_seed = vr_of(f, "seed");
    fmi2Component c;
    fmi2Boolean on = fmi2True;
    fmi2Integer seed = 3;
    double y[10];
    out[0] = vr_of(f, "u");
    for (int i = 0; i < 9; i++) out[1 + i] = vr_of(f, OUT_NAMES[i]);
    c = f->instantiate("mpc", fmi2CoSimulation, f->guid, f->resources, &CALLBACKS, fmi2False,
                       fmi2False);
    if (!c) return 2;
    if (start(f, c, stop)) return 2;
    EXPECT(f->set_boolean(c, &vr_noise, 1, &on), fmi2OK);
    EXPECT(f->set_integer(c, &vr_seed, 1, &seed), fmi2OK);
    EXPECT(f->exit_init(c), fmi2OK);
    printf("time,u,z,dz,p_a,p_b,z_meas,dz_meas,p_a_meas,p_b_meas,u_act\n");
    for (long k = 0; k <= (long)llround(stop / h); k++) {
        if (k > 0) EXPECT(f->do_step(c, (k - 1) * h, h, fmi2True), fmi2OK);
        EXPECT(f->get_real(c, out, 10, y), fmi2OK);
        printf("%.17g", k * h);
        for (int i = 0; i < 10; i++) printf(",%.17g", y[i]);
        printf("\n");
    }
    EXPECT(f->terminate(c), fmi2OK);
    f->free_instance(c);
    return 0;
}

/* Legal and illegal calls; every status as FMI 2.0 and the project's policy say. */
static int abuse(Fmu *f) {
    fmi2CallbackFunctions no_logger = CALLBACKS;
    fmi2Component c[3];
    fmi2FMUstate s = NULL, s2 = NULL;
    fmi2ValueReference vr0 = 0, bad_vr = 1000000;
    double x = 0.0, nan = NAN;
    size_t size = 0;
    fmi2Byte *buf;
    const char *cats[2] = {"logEvents", "noSuchCategory"};
    no_logger.logger = NULL;
    /* Refused instantiations */
    if (f->instantiate("x", fmi2CoSimulation, f->guid, NULL, NULL, 0, 0)) return 2;
    if (f->instantiate("x", fmi2CoSimulation, f->guid, NULL, &no_logger, 0, 0)) return 2;
    if (f->instantiate("x", fmi2CoSimulation, "{wrong}", NULL, &CALLBACKS, 0, 0)) return 2;
    if (f->instantiate("x", fmi2CoSimulation, NULL, NULL, &CALLBACKS, 0, 0)) return 2;
    if (f->instantiate("x", fmi2ModelExchange, f->guid, NULL, &CALLBACKS, 0, 0)) return 2;
    if (f->instantiate(NULL, fmi2CoSimulation, f->guid, f->resources, &CALLBACKS, 0, 0)) return 2;
    if (f->instantiate("x", fmi2CoSimulation, f->guid, NULL, &CALLBACKS, 0, 0)) return 2;
    if (f->instantiate("x", fmi2CoSimulation, f->guid, "file:///nonexistent", &CALLBACKS, 0, 0))
        return 2;                                             /* not this FMU's resources */
    for (int i = 0; i < 3; i++) {
        c[i] = f->instantiate("abuse", fmi2CoSimulation, f->guid, f->resources, &CALLBACKS, 0, 1);
        if (!c[i]) return 2;
    }
    /* NULL component and NULL arguments */
    EXPECT(f->setup(NULL, 0, 0, 0, 0, 0), fmi2Error);
    EXPECT(f->get_real(c[0], &vr0, 1, &x), fmi2Error);          /* before initialization */
    EXPECT(f->do_step(c[0], 0.0, 0.005, fmi2True), fmi2Error);  /* wrong state */
    EXPECT(f->set_debug_logging(c[0], fmi2True, 2, cats), fmi2Error);
    EXPECT(f->set_debug_logging(c[0], fmi2True, 1, NULL), fmi2Error);
    EXPECT(f->set_debug_logging(c[0], fmi2True, 1, cats), fmi2OK);
    EXPECT(f->set_real(c[0], NULL, 1, &x), fmi2Error);
    EXPECT(f->set_real(c[0], &vr0, 1, NULL), fmi2Error);
    EXPECT(f->set_real(c[0], &bad_vr, 1, &x), fmi2Error);
    EXPECT(f->set_real(c[0], &vr0, 1, &nan), fmi2Error);
    EXPECT(f->get_state(c[0], NULL), fmi2Error);
    EXPECT(f->free_state(c[0], NULL), fmi2Error);
    EXPECT(f->set_state(c[0], NULL), fmi2Error);
    EXPECT(f->get_string(c[0], &vr0, 1, NULL), fmi2Error);
    for (int i = 0; i < 3; i++) {
        if (start(f, c[i], 10.0)) return 2;
        EXPECT(f->get_real(c[i], &vr0, 1, &x), fmi2OK);          /* valid in init mode */
        EXPECT(f->get_real(c[i], &vr0, 1, NULL), fmi2Error);
        EXPECT(f->get_real(c[i], &bad_vr, 1, &x), fmi2Error);
        EXPECT(f->exit_init(c[i]), fmi2OK);
        EXPECT(f->exit_init(c[i]), fmi2Error);
    }
    EXPECT(f->do_step(c[0], 0.0, -1.0, fmi2True), fmi2Discard);
    EXPECT(f->do_step(c[0], 0.0, nan, fmi2True), fmi2Discard);
    EXPECT(f->do_step(c[0], 3.0, 0.005, fmi2True), fmi2Discard);   /* not the expected point */
    EXPECT(f->do_step(c[0], 0.0, 20.0, fmi2True), fmi2Error);      /* past the stop time */
    EXPECT(f->do_step(c[0], 0.0, 0.005, fmi2True), fmi2OK);
    /* Saved states: reuse, free, serialization with wrong sizes and corrupt bytes */
    EXPECT(f->get_state(c[0], &s), fmi2OK);
    EXPECT(f->get_state(c[0], &s), fmi2OK);                        /* reuses s */
    EXPECT(f->serialized_size(c[0], s, NULL), fmi2Error);
    EXPECT(f->serialized_size(c[0], s, &size), fmi2OK);
    buf = (fmi2Byte *)malloc(size);
    EXPECT(f->serialize(c[0], s, buf, size - 1), fmi2Error);
    EXPECT(f->serialize(c[0], s, buf, size), fmi2OK);
    EXPECT(f->deserialize(c[1], buf, size - 1, &s2), fmi2Error);
    buf[size / 2] ^= 0x5a;
    EXPECT(f->deserialize(c[1], buf, size, &s2), fmi2Error);
    buf[size / 2] ^= 0x5a;
    EXPECT(f->deserialize(c[1], buf, size, &s2), fmi2OK);
    EXPECT(f->set_state(c[1], s2), fmi2OK);
    EXPECT(f->do_step(c[1], 0.005, 0.005, fmi2True), fmi2OK);
    EXPECT(f->free_state(c[1], &s2), fmi2OK);
    if (s2 != NULL) return 2;                                       /* set to NULL */
    EXPECT(f->free_state(c[1], &s2), fmi2OK);                       /* NULL: nothing to do */
    free(buf);
    EXPECT(f->terminate(c[0]), fmi2OK);
    EXPECT(f->do_step(c[0], 0.005, 0.005, fmi2True), fmi2Error);
    EXPECT(f->set_state(c[0], s), fmi2OK);                          /* back to step mode */
    EXPECT(f->do_step(c[0], 0.005, 0.005, fmi2True), fmi2OK);
    EXPECT(f->free_state(c[0], &s), fmi2OK);
    EXPECT(f->reset(c[2]), fmi2OK);
    EXPECT(f->get_real(c[2], &vr0, 1, &x), fmi2Error);              /* instantiated again */
    for (int i = 0; i < 3; i++) f->free_instance(c[i]);
    f->free_instance(NULL);
    return 0;
}

/* The default experiment's step size, from modelDescription.xml. */
static double step_size_of(const Fmu *f) {
    const char *p = strstr(f->xml, "stepSize=\"");
    if (!p) { fprintf(stderr, "no stepSize in %s\n", f->dir); exit(1); }
    return strtod(p + 10, NULL);
}

/* The value references of the Real variables of a causality, from modelDescription.xml. */
static size_t reals_of(const Fmu *f, const char *causality, fmi2ValueReference *vr, size_t max) {
    char key[64];
    size_t n = 0;
    const char *p = f->xml, *end;
    snprintf(key, sizeof key, "causality=\"%s\"", causality);
    while (n < max && (p = strstr(p, "<ScalarVariable")) != NULL) {
        const char *ref, *cause, *real;
        end = strstr(p, "</ScalarVariable>");
        if (!end) break;
        ref = strstr(p, "valueReference=\"");
        cause = strstr(p, key);
        real = strstr(p, "<Real");
        if (ref && ref < end && cause && cause < end && real && real < end)
            vr[n++] = (fmi2ValueReference)strtoul(ref + 16, NULL, 10);
        p = end;
    }
    return n;
}

/* An input's amplitude by its name: the loop moves, the values stay legal. */
static double amplitude_of(const Fmu *f, fmi2ValueReference vr) {
    static const struct { const char *name; double amplitude; } TABLE[] = {
        {"u", 2.7e-4}, {"U[1]", 2.7e-4}, {"U[2]", 2.7e-4}, {"U[3]", 2.7e-4}, {"U[4]", 2.7e-4},
        {"f_d", 5.0}, {"z_meas", 1e-4}, {"dz_meas", 1e-3}, {"p_a_meas", 200.0},
        {"p_b_meas", 150.0}};
    for (size_t i = 0; i < sizeof TABLE / sizeof TABLE[0]; i++) {
        char key[64];
        const char *p;
        snprintf(key, sizeof key, "name=\"%s\"", TABLE[i].name);
        p = strstr(f->xml, key);
        if (p && (fmi2ValueReference)strtoul(strstr(p, "valueReference=\"") + 16, NULL, 10) == vr)
            return TABLE[i].amplitude;
    }
    fprintf(stderr, "no amplitude for input valueReference %u\n", vr);
    exit(1);
}

#define MAX_REALS 64

typedef struct {
    Fmu *f;
    fmi2Component c;
    long k;
    double h;
    size_t n_in, n_out;
    fmi2ValueReference in[MAX_REALS], out[MAX_REALS];
    double amplitude[MAX_REALS];
    double y[MAX_REALS];
} Stepper;

static int stepper_start(Stepper *s, Fmu *f, const char *name) {
    memset(s, 0, sizeof *s);
    s->f = f;
    s->h = step_size_of(f);
    s->n_in = reals_of(f, "input", s->in, MAX_REALS);
    s->n_out = reals_of(f, "output", s->out, MAX_REALS);
    for (size_t i = 0; i < s->n_in; i++) s->amplitude[i] = amplitude_of(f, s->in[i]);
    s->c = f->instantiate(name, fmi2CoSimulation, f->guid, f->resources, &CALLBACKS, fmi2False,
                          fmi2True);
    if (!s->c || s->n_out == 0) return 2;
    EXPECT(f->setup(s->c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
    EXPECT(f->enter(s->c), fmi2OK);
    EXPECT(f->exit_init(s->c), fmi2OK);
    return 0;
}

/* The inputs of step k, one step, the outputs into s->y. */
static int stepper_step(Stepper *s) {
    double u[MAX_REALS];
    for (size_t i = 0; i < s->n_in; i++) u[i] = s->amplitude[i] * sin(0.9 * (double)s->k + (double)i);
    if (s->n_in) EXPECT(s->f->set_real(s->c, s->in, s->n_in, u), fmi2OK);
    EXPECT(s->f->do_step(s->c, (double)s->k * s->h, s->h, fmi2True), fmi2OK);
    EXPECT(s->f->get_real(s->c, s->out, s->n_out, s->y), fmi2OK);
    s->k++;
    return 0;
}

/* One step of a and of ref; 0 if their outputs are bit-identical. */
static int same_step(Stepper *a, Stepper *ref, const char *after) {
    if (stepper_step(a) || stepper_step(ref)) return 2;
    if (memcmp(a->y, ref->y, a->n_out * sizeof a->y[0]) != 0) {
        fprintf(stderr, "after %s the instance steps otherwise than the reference\n", after);
        return 2;
    }
    return 0;
}

/* Every call that takes a saved state, on a with the pointer p: fmi2Error, one message
 * naming the call, nothing written for the host; then a step as the reference's. */
static int misuse(Stepper *a, Stepper *ref, fmi2FMUstate p, const fmi2Byte *good, size_t n,
                  const char *what) {
    Fmu *f = a->f;
    fmi2FMUstate given;
    size_t size = 12345;
    fmi2Byte *buf = (fmi2Byte *)malloc(n);
    long before;
    char label[128];
    static const char *const CALLS[] = {"fmi2SetFMUstate", "fmi2SerializedFMUstateSize",
                                        "fmi2SerializeFMUstate", "fmi2GetFMUstate",
                                        "fmi2DeSerializeFMUstate", "fmi2FreeFMUstate"};
    if (!buf) return 1;
    for (int call = 0; call < 6; call++) {
        int kept = 1;
        before = messages;
        given = p;
        switch (call) {
        case 0: EXPECT(f->set_state(a->c, p), fmi2Error); break;
        case 1: EXPECT(f->serialized_size(a->c, p, &size), fmi2Error); kept = size == 12345; break;
        case 2:
            memset(buf, 0x5a, n);
            EXPECT(f->serialize(a->c, p, buf, n), fmi2Error);
            for (size_t i = 0; i < n; i++) kept &= buf[i] == 0x5a;
            break;
        case 3: EXPECT(f->get_state(a->c, &given), fmi2Error); kept = given == p; break;
        case 4: EXPECT(f->deserialize(a->c, good, n, &given), fmi2Error); kept = given == p; break;
        default: EXPECT(f->free_state(a->c, &given), fmi2Error); kept = given == p; break;
        }
        if (messages != before + 1 || strncmp(last_message, CALLS[call], strlen(CALLS[call])) != 0
            || !strstr(last_message, "is not a state of this instance") || !kept) {
            fprintf(stderr, "%s with a state %s: %ld messages, the last '%s', %s\n", CALLS[call],
                    what, messages - before, last_message, kept ? "nothing written" : "WRITTEN");
            free(buf);
            return 2;
        }
        snprintf(label, sizeof label, "%s with a state %s", CALLS[call], what);
        if (same_step(a, ref, label)) { free(buf); return 2; }
    }
    free(buf);
    return 0;
}

static int states(Fmu *f, Fmu *other_fmu) {
    Stepper a, b, ref, other;
    fmi2FMUstate kept = NULL, dead = NULL, of_b = NULL, of_other = NULL, extra[3] = {NULL};
    double not_a_state[64];
    size_t n = 0;
    fmi2Byte *good;
    int rc;
    if (stepper_start(&a, f, "a") || stepper_start(&b, f, "b") || stepper_start(&ref, f, "ref")
        || stepper_start(&other, other_fmu, "other"))
        return 2;
    for (int k = 0; k < 3; k++)
        if (same_step(&a, &ref, "the start") || stepper_step(&b) || stepper_step(&other))
            return 2;
    EXPECT(f->get_state(a.c, &kept), fmi2OK);
    EXPECT(f->serialized_size(a.c, kept, &n), fmi2OK);
    good = (fmi2Byte *)malloc(n);
    if (!good) return 1;
    EXPECT(f->serialize(a.c, kept, good, n), fmi2OK);
    EXPECT(f->get_state(b.c, &of_b), fmi2OK);
    EXPECT(other_fmu->get_state(other.c, &of_other), fmi2OK);
    EXPECT(f->get_state(a.c, &dead), fmi2OK);           /* last: no later state takes its place */
    {
        fmi2FMUstate freed = dead;
        EXPECT(f->free_state(a.c, &dead), fmi2OK);
        if (dead != NULL) return 2;
        EXPECT(f->free_state(a.c, &freed), fmi2Error);     /* the double free */
        if (!strstr(last_message, "already freed")) {
            fprintf(stderr, "a double free was refused without 'already freed': %s\n",
                    last_message);
            return 2;
        }
        if ((rc = misuse(&a, &ref, freed, good, n, "freed before"))) return rc;
    }
    memset(not_a_state, 0xff, sizeof not_a_state);
    if ((rc = misuse(&a, &ref, of_b, good, n, "of another instance"))
        || (rc = misuse(&a, &ref, of_other, good, n, "of another FMU"))
        || (rc = misuse(&a, &ref, (fmi2FMUstate)not_a_state, good, n, "that is none")))
        return rc;
    /* The owners keep their states; a keeps its own. */
    EXPECT(f->set_state(b.c, of_b), fmi2OK);
    EXPECT(other_fmu->set_state(other.c, of_other), fmi2OK);
    EXPECT(f->set_state(a.c, kept), fmi2OK);
    EXPECT(f->free_state(b.c, &of_b), fmi2OK);
    /* Left live at fmi2FreeInstance (other's too): freed with the instance. */
    EXPECT(f->get_state(a.c, &extra[0]), fmi2OK);
    EXPECT(f->get_state(a.c, &extra[1]), fmi2OK);
    EXPECT(f->deserialize(a.c, good, n, &extra[2]), fmi2OK);
    free(good);
    f->free_instance(a.c);
    f->free_instance(b.c);
    f->free_instance(ref.c);
    other_fmu->free_instance(other.c);
    return 0;
}

/* One step of h seconds from 0 after the default initialization; its status printed with
 * the FMU's last message. 0 if the FMU returned fmi2OK, 2 if not. */
static int one_step(Fmu *f, double h) {
    fmi2Component c = f->instantiate("step", fmi2CoSimulation, f->guid, f->resources, &CALLBACKS,
                                     fmi2False, fmi2True);
    int status;
    if (!c) {
        fprintf(stderr, "fmi2Instantiate returned NULL: %s\n", messages ? last_message : "");
        return 2;
    }
    if (start(f, c, 5.0)) return 2;
    EXPECT(f->exit_init(c), fmi2OK);
    last_message[0] = '\0';
    status = f->do_step(c, 0.0, h, fmi2True);
    printf("fmi2DoStep(0, %.17g) returned %s%s%s\n", h, status_name(status),
           last_message[0] ? ": " : "", last_message);
    f->free_instance(c);
    return status == fmi2OK ? 0 : 2;
}

int main(int argc, char **argv) {
    static Fmu plant, ctrl;
    int rc, closed_loop = argc > 3 && (strcmp(argv[1], "run") == 0
                                       || strcmp(argv[1], "states") == 0);
    if (argc < 3 || ((strcmp(argv[1], "step") == 0 || strcmp(argv[1], "states") == 0)
                     && argc != 4)) {
        fprintf(stderr, "usage: host run PLANT_DIR [CONTROLLER_DIR] | host mpc CLOSED_LOOP_DIR | "
                "host abuse FMU_DIR | host states FMU_DIR OTHER_FMU_DIR | host step FMU_DIR H\n");
        return 1;
    }
    if (load(&plant, argv[2])) return 1;
    if (closed_loop && load(&ctrl, argv[3])) return 1;
    if (python_is_mapped()) {
        fprintf(stderr, "libpython is mapped into the host process\n");
        return 3;
    }
    if (strcmp(argv[1], "run") == 0) rc = run(&plant, closed_loop ? &ctrl : NULL);
    else if (strcmp(argv[1], "mpc") == 0) rc = mpc(&plant);
    else if (strcmp(argv[1], "abuse") == 0) rc = abuse(&plant);
    else if (strcmp(argv[1], "states") == 0) rc = states(&plant, &ctrl);
    else if (strcmp(argv[1], "step") == 0) rc = one_step(&plant, strtod(argv[3], NULL));
    else return 1;
    if (rc) return rc;
    if (python_is_mapped()) {       /* and nothing the FMUs did brought it in */
        fprintf(stderr, "libpython was mapped into the host process while it ran\n");
        return 3;
    }
    if (live_allocations != 0) {
        fprintf(stderr, "%ld allocations were not freed\n", live_allocations);
        return 4;
    }
    library_close(plant.lib);
    if (closed_loop) library_close(ctrl.lib);
    fprintf(stderr, "OK, %ld log messages\n", messages);
    return 0;
}
