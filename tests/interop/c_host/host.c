/* A minimal native FMI 2.0 co-simulation host: the smallest program that loads an FMU the way
 * fmusim, the FMU compliance checker or a C++ master does (dlopen, no Python of its own).
 *
 *   host UNPACKED_FMU_DIR MODEL_IDENTIFIER GUID STEP N_STEPS VR...
 *
 * dlopen()s UNPACKED_FMU_DIR/binaries/linux64/MODEL_IDENTIFIER.so, instantiates it (resource
 * location file://UNPACKED_FMU_DIR/resources), setupExperiment(0), enter/exit initialization,
 * N_STEPS doStep calls of STEP seconds, getReal of the value references VR..., prints them as
 * "vr value" lines, terminate, freeInstance, dlclose, prints "freed" and whether the library is
 * still loaded, and returns from main: the process then exits through the C library's exit
 * handlers, which is where pythonfmu 0.7.0's export library can corrupt the heap
 * (docs/interop.md).  A pythonfmu FMU also needs the
 * environment of `wmr-cosim host-env` (LD_PRELOAD of libpython, PYTHONHOME, PYTHONPATH).
 *
 * Optional probe (tests only): with HOST_PROBE_PYSTATE=OFFSET (hex, the address of pythonfmu's
 * `(anonymous namespace)::pyState` in the library, from `nm -C`), an exit handler registered
 * before dlopen, so it runs after the library's static destructors and before its destructor
 * function, prints whether that std::shared_ptr is empty ("pyState at exit: empty") or still
 * points at the control block its static destructor freed ("pyState at exit: released once,
 * still set"), in which case onLibraryUnload() releases it a second time.
 *
 * Build: gcc -O1 -o host host.c -ldl
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <link.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef int fmi2Status; /* fmi2OK = 0 */
typedef struct {
    void (*logger)(void *, const char *, fmi2Status, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, fmi2Status);
    void *componentEnvironment;
} fmi2CallbackFunctions;

static void logger(void *env, const char *name, fmi2Status status, const char *category,
                   const char *message, ...) {
    va_list ap;
    (void)env;
    fprintf(stderr, "[%s] status %d %s: ", name, status, category ? category : "");
    va_start(ap, message);
    vfprintf(stderr, message, ap);
    va_end(ap);
    fputc('\n', stderr);
}

static void *get(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) { fprintf(stderr, "host: missing %s\n", name); exit(3); }
    return f;
}

static void **probe_at; /* the two words of the std::shared_ptr: object, control block */

static void probe(void) {
    if (probe_at == NULL) return;
    if (probe_at[0] == NULL && probe_at[1] == NULL)
        fprintf(stderr, "pyState at exit: empty\n");
    else
        fprintf(stderr, "pyState at exit: released once, still set (control block %p)\n", probe_at[1]);
}

#define CHECK(call) do { fmi2Status s_ = (call); \
    if (s_ != 0) { fprintf(stderr, "host: %s returned %d\n", #call, s_); return 4; } } while (0)

int main(int argc, char **argv) {
    char path[4096], resources[4096];
    if (argc < 6) {
        fprintf(stderr, "usage: %s UNPACKED_FMU_DIR MODEL_IDENTIFIER GUID STEP N_STEPS VR...\n", argv[0]);
        return 2;
    }
    const char *dir = argv[1], *model = argv[2], *guid = argv[3];
    double h = atof(argv[4]);
    int n = atoi(argv[5]), nvr = argc - 6;
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);

    const char *offset = getenv("HOST_PROBE_PYSTATE");
    if (offset) atexit(probe); /* before dlopen: runs after the library's static destructors */
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "host: %s\n", dlerror()); return 3; }
    if (offset) {
        struct link_map *map;
        if (dlinfo(lib, RTLD_DI_LINKMAP, &map) != 0) { fprintf(stderr, "host: dlinfo failed\n"); return 3; }
        probe_at = (void **)(map->l_addr + strtoul(offset, NULL, 16));
    }
    fmi2Component (*instantiate)(const char *, int, const char *, const char *,
                                 const fmi2CallbackFunctions *, int, int) = get(lib, "fmi2Instantiate");
    fmi2Status (*setup)(fmi2Component, int, double, double, int, double) = get(lib, "fmi2SetupExperiment");
    fmi2Status (*enter_init)(fmi2Component) = get(lib, "fmi2EnterInitializationMode");
    fmi2Status (*exit_init)(fmi2Component) = get(lib, "fmi2ExitInitializationMode");
    fmi2Status (*do_step)(fmi2Component, double, double, int) = get(lib, "fmi2DoStep");
    fmi2Status (*get_real)(fmi2Component, const unsigned *, size_t, double *) = get(lib, "fmi2GetReal");
    fmi2Status (*terminate)(fmi2Component) = get(lib, "fmi2Terminate");
    void (*free_instance)(fmi2Component) = get(lib, "fmi2FreeInstance");

    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate(model, 1 /* fmi2CoSimulation */, guid, resources, &cb, 0, 0);
    if (!c) { fprintf(stderr, "host: fmi2Instantiate failed\n"); return 4; }
    CHECK(setup(c, 0, 0.0, 0, 0, 0.0));
    CHECK(enter_init(c));
    CHECK(exit_init(c));
    for (int k = 0; k < n; k++) CHECK(do_step(c, k * h, h, 1));

    unsigned *vr = calloc(nvr ? nvr : 1, sizeof *vr);
    double *value = calloc(nvr ? nvr : 1, sizeof *value);
    for (int i = 0; i < nvr; i++) vr[i] = (unsigned)strtoul(argv[6 + i], NULL, 10);
    CHECK(get_real(c, vr, (size_t)nvr, value));
    for (int i = 0; i < nvr; i++) printf("%u %.17g\n", vr[i], value[i]);
    CHECK(terminate(c));
    free_instance(c);
    free(vr);
    free(value);
    dlclose(lib);
    /* pythonfmu's library has STB_GNU_UNIQUE symbols, so glibc never unloads it (NODELETE). */
    printf("freed; still loaded after dlclose: %s\n", dlopen(path, RTLD_NOW | RTLD_NOLOAD) ? "yes" : "no");
    fflush(stdout);
    return 0; /* exit() runs the exit handlers */
}
