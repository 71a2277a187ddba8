/* A minimal native FMI 3.0 co-simulation host: host.c's FMI 2.0 run, with several FMUs (and
 * several instances of each) in one process, as fmusim, a C++ master or a tool's FMI 3.0
 * importer loads them (dlopen, no Python of its own).
 *
 *   host3 [-n INSTANCES] [-r ROUNDS] [-i K:VR=X]... STEP N_STEPS  DIR MODEL TOKEN VRS  [DIR MODEL TOKEN VRS]...
 *
 * For every FMU K (0, 1, ... in the order given) it dlopen()s DIR/binaries/x86_64-linux/MODEL.so
 * and looks up the calls with the types of the standard's fmi3FunctionTypes.h (fmi3/, copied from
 * the Reference FMUs 0.0.39). Then, ROUNDS times: INSTANCES instances of every FMU
 * (fmi3InstantiateCoSimulation with TOKEN and the resource path DIR/resources/), the -i values
 * set (fmi3SetFloat64, before initialisation and before every step), fmi3EnterInitializationMode
 * (start time 0) / fmi3ExitInitializationMode, N_STEPS fmi3DoStep of STEP seconds (time k * STEP,
 * all instances of all FMUs in turn), each followed by fmi3GetFloat64 of the value references VRS
 * (comma-separated, e.g. 1,2,5), fmi3Terminate, fmi3FreeInstance. It prints the last values read
 * as "ROUND FMU INSTANCE VR VALUE" lines (%.17g), dlclose()s the libraries, prints "freed" and
 * returns from main: the process then exits through the C library's exit handlers, where
 * pythonfmu's and pythonfmu3's export libraries release their static std::shared_ptr<PyState>
 * a second time unless the slave script's exit fix ran (docs/interop.md, "Aborts at exit").
 * A pythonfmu3 FMU also needs the environment of `wmr-cosim host-env`.
 *
 * Optional probe (tests only): HOST_PROBE_PYSTATE=OFF0,OFF1,... (hex, one per FMU, 0 for none:
 * the address of `(anonymous namespace)::pyState` in that FMU's library, from `nm -C`). An exit
 * handler registered before the first dlopen, so it runs after the libraries' static destructors
 * and before their destructor functions, prints for each FMU K "pyState at exit: empty (K)" or
 * "pyState at exit: released once, still set (K)" (host.c's probe, per library).
 *
 * Exit status: 0 after a complete run; 1 if an FMI call failed (reported on stderr); 2 usage;
 * 3 a library or a call missing.
 *
 * Build: gcc -O1 -Wall -Werror -Ifmi3 -o host3 host3.c -ldl
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <link.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"

#define MAX_FMUS 16
#define MAX_VRS 64
#define MAX_INPUTS 64

typedef struct {
    const char *dir, *model, *token;
    char resources[4096];
    void *lib;
    fmi3InstantiateCoSimulationTYPE *instantiate;
    fmi3EnterInitializationModeTYPE *enter_init;
    fmi3ExitInitializationModeTYPE *exit_init;
    fmi3DoStepTYPE *do_step;
    fmi3GetFloat64TYPE *get;
    fmi3SetFloat64TYPE *set;
    fmi3TerminateTYPE *terminate;
    fmi3FreeInstanceTYPE *free_instance;
    fmi3ValueReference vr[MAX_VRS], in_vr[MAX_INPUTS];
    fmi3Float64 in_value[MAX_INPUTS];
    size_t nvr, nin;
    void **probe_at; /* the two words of the library's std::shared_ptr<PyState>, or NULL */
} Fmu;

typedef struct {
    fmi3Instance c;
    char name[64];
    fmi3Float64 value[MAX_VRS];
} Instance;

static Fmu fmus[MAX_FMUS];
static int n_fmus;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message) {
    fprintf(stderr, "[%s] status %d %s: %s\n", (const char *)env, (int)status,
            category ? category : "", message ? message : "");
}

static void *get(Fmu *f, const char *name) {
    void *p = dlsym(f->lib, name);
    if (!p) { fprintf(stderr, "host3: %s: missing %s\n", f->model, name); exit(3); }
    return p;
}

static void probe(void) {
    for (int k = 0; k < n_fmus; k++) {
        void **at = fmus[k].probe_at;
        if (at == NULL) continue;
        if (at[0] == NULL && at[1] == NULL)
            fprintf(stderr, "pyState at exit: empty (%d)\n", k);
        else
            fprintf(stderr, "pyState at exit: released once, still set (%d)\n", k);
    }
}

static void load(Fmu *f) {
    char path[4096];
    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", f->dir, f->model);
    snprintf(f->resources, sizeof f->resources, "%s/resources/", f->dir);
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) { fprintf(stderr, "host3: %s\n", dlerror()); exit(3); }
    f->instantiate = get(f, "fmi3InstantiateCoSimulation");
    f->enter_init = get(f, "fmi3EnterInitializationMode");
    f->exit_init = get(f, "fmi3ExitInitializationMode");
    f->do_step = get(f, "fmi3DoStep");
    f->get = get(f, "fmi3GetFloat64");
    f->set = get(f, "fmi3SetFloat64");
    f->terminate = get(f, "fmi3Terminate");
    f->free_instance = get(f, "fmi3FreeInstance");
}

static int check(const Fmu *f, const Instance *x, const char *what, fmi3Status s) {
    if (s == fmi3OK) return 0;
    fprintf(stderr, "host3: %s %s: %s returned %d\n", f->model, x->name, what, (int)s);
    return 1;
}

#define CALL(f, x, call) do { if (check((f), (x), #call, (call))) return 1; } while (0)

static int start(Fmu *f, Instance *x) {
    x->c = f->instantiate(x->name, f->token, f->resources, fmi3False, fmi3True, fmi3False,
                          fmi3False, NULL, 0, (fmi3InstanceEnvironment)x->name, logger, NULL);
    if (!x->c) { fprintf(stderr, "host3: %s %s: fmi3InstantiateCoSimulation returned NULL\n", f->model, x->name); return 1; }
    if (f->nin) CALL(f, x, f->set(x->c, f->in_vr, f->nin, f->in_value, f->nin));
    CALL(f, x, f->enter_init(x->c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    CALL(f, x, f->exit_init(x->c));
    if (f->nvr) CALL(f, x, f->get(x->c, f->vr, f->nvr, x->value, f->nvr));
    return 0;
}

static int step(Fmu *f, Instance *x, double t, double h) {
    fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
    fmi3Float64 last = 0.0;
    if (f->nin) CALL(f, x, f->set(x->c, f->in_vr, f->nin, f->in_value, f->nin));
    CALL(f, x, f->do_step(x->c, t, h, fmi3True, &event, &terminate, &early, &last));
    if (terminate) { fprintf(stderr, "host3: %s %s: terminateSimulation at t = %g\n", f->model, x->name, t); return 1; }
    if (f->nvr) CALL(f, x, f->get(x->c, f->vr, f->nvr, x->value, f->nvr));
    return 0;
}

static int finish(Fmu *f, Instance *x) {
    CALL(f, x, f->terminate(x->c));
    f->free_instance(x->c);
    x->c = NULL;
    return 0;
}

static size_t parse_vrs(const char *s, fmi3ValueReference *vr) {
    size_t n = 0;
    char *end;
    while (*s && n < MAX_VRS) {
        vr[n++] = (fmi3ValueReference)strtoul(s, &end, 10);
        s = *end == ',' ? end + 1 : end;
        if (end == s && *s) break;
    }
    return n;
}

static int add_input(const char *spec) {
    int k;
    unsigned vr;
    double x;
    if (sscanf(spec, "%d:%u=%lf", &k, &vr, &x) != 3 || k < 0 || k >= MAX_FMUS ||
        fmus[k].nin >= MAX_INPUTS) return 1;
    fmus[k].in_vr[fmus[k].nin] = vr;
    fmus[k].in_value[fmus[k].nin++] = x;
    return 0;
}

static int run_round(int round, Instance *inst, int n_inst, double h, int n_steps) {
    for (int k = 0; k < n_fmus; k++)
        for (int j = 0; j < n_inst; j++) {
            Instance *x = &inst[k * n_inst + j];
            snprintf(x->name, sizeof x->name, "%s_%d_%d", fmus[k].model, round, j);
            if (start(&fmus[k], x)) return 1;
        }
    for (int s = 0; s < n_steps; s++)
        for (int k = 0; k < n_fmus; k++)
            for (int j = 0; j < n_inst; j++)
                if (step(&fmus[k], &inst[k * n_inst + j], s * h, h)) return 1;
    for (int k = 0; k < n_fmus; k++)
        for (int j = 0; j < n_inst; j++) {
            Instance *x = &inst[k * n_inst + j];
            for (size_t v = 0; v < fmus[k].nvr; v++)
                printf("%d %d %d %u %.17g\n", round, k, j, (unsigned)fmus[k].vr[v], x->value[v]);
            if (finish(&fmus[k], x)) return 1;
        }
    return 0;
}

static void set_probes(void) {
    const char *spec = getenv("HOST_PROBE_PYSTATE");
    for (int k = 0; spec && *spec && k < n_fmus; k++) {
        char *end;
        unsigned long offset = strtoul(spec, &end, 16);
        struct link_map *map;
        if (offset && dlinfo(fmus[k].lib, RTLD_DI_LINKMAP, &map) == 0)
            fmus[k].probe_at = (void **)(map->l_addr + offset);
        spec = *end == ',' ? end + 1 : end;
    }
}

int main(int argc, char **argv) {
    int n_inst = 1, rounds = 1, a = 1;
    for (; a < argc && argv[a][0] == '-' && argv[a][1]; a++) {
        const char *opt = argv[a];
        const char *val = opt[2] ? opt + 2 : (a + 1 < argc ? argv[++a] : "");
        if (opt[1] == 'n') n_inst = atoi(val);
        else if (opt[1] == 'r') rounds = atoi(val);
        else if (opt[1] != 'i' || add_input(val)) { fprintf(stderr, "host3: bad option %s\n", opt); return 2; }
    }
    if (argc - a < 6 || (argc - a - 2) % 4 || n_inst < 1 || rounds < 1 || (argc - a - 2) / 4 > MAX_FMUS) {
        fprintf(stderr, "usage: host3 [-n INSTANCES] [-r ROUNDS] [-i K:VR=X]... STEP N_STEPS DIR MODEL TOKEN VRS...\n");
        return 2;
    }
    double h = atof(argv[a]);
    int n_steps = atoi(argv[a + 1]);
    n_fmus = (argc - a - 2) / 4;
    atexit(probe); /* before dlopen: runs after the libraries' static destructors */
    for (int k = 0; k < n_fmus; k++) {
        Fmu *f = &fmus[k];
        f->dir = argv[a + 2 + 4 * k];
        f->model = argv[a + 3 + 4 * k];
        f->token = argv[a + 4 + 4 * k];
        f->nvr = parse_vrs(argv[a + 5 + 4 * k], f->vr);
        load(f);
    }
    set_probes();
    Instance *inst = calloc((size_t)(n_fmus * n_inst), sizeof *inst);
    int failed = 0;
    for (int r = 0; r < rounds && !failed; r++) failed = run_round(r, inst, n_inst, h, n_steps);
    free(inst);
    if (failed) { fflush(stdout); return 1; }
    for (int k = 0; k < n_fmus; k++) dlclose(fmus[k].lib);
    printf("freed\n");
    fflush(stdout);
    return 0; /* exit() runs the exit handlers */
}
