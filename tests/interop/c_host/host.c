/* A minimal native FMI 2.0 co-simulation host: the smallest program that loads an FMU the way
 * fmusim, the FMU compliance checker or a C++ master does (dlopen, no Python of its own).
 *
 *   host [OPTIONS] UNPACKED_FMU_DIR MODEL_IDENTIFIER GUID STEP N_STEPS VR...
 *
 * dlopen()s UNPACKED_FMU_DIR/binaries/linux64/MODEL_IDENTIFIER.so, instantiates it (resource
 * location file://UNPACKED_FMU_DIR/resources), setupExperiment(0), enter/exit initialization,
 * N_STEPS doStep calls of STEP seconds (each followed by getReal of the value references VR...;
 * also once after initialisation), prints the last values read as "vr value" lines, terminate, freeInstance, dlclose, prints "freed" and whether the library is
 * still loaded, and returns from main: the process then exits through the C library's exit
 * handlers, which is where pythonfmu 0.7.0's export library can corrupt the heap
 * (docs/interop.md).  A pythonfmu FMU also needs the
 * environment of `wmr-cosim host-env` (LD_PRELOAD of libpython, PYTHONHOME, PYTHONPATH).
 *
 * Options (how other native hosts call an FMU; docs/interop.md, "What a native host pays per call"):
 *   -m MODE    which threads make the FMI calls:
 *                single   the main thread does everything (default; the output above);
 *                threads  -j K threads, each with its own instance for the whole life cycle,
 *                         all at once (a host with one thread per FMU);
 *                pool     -j K persistent worker threads and -n INSTANCES instances; every FMI
 *                         call of every instance (instantiate ... free) is a task that whichever
 *                         worker is free runs, one step of all instances at a time (as libcosim's
 *                         and ecos' thread pools do): an instance moves between threads;
 *                churn    as pool, but every task runs on a thread created for it, which then
 *                         exits (a host that starts threads per step: thousands of dead threads).
 *   -j K       threads (threads, pool, churn; default 2)
 *   -n N       instances (pool, churn; default 1; threads mode: one per thread)
 *   -r ROUNDS  free and re-instantiate: the whole life cycle ROUNDS times (default 1)
 *   -i VR=X    fmi2SetReal of this value before initialisation and before every doStep (repeatable)
 *   -t         time the stepping loop and print "timing: S steps of I instances, U us per
 *              set+doStep+get" (set of the -i values, doStep, getReal of VR..., per instance step)
 *   -c         print "thread states: N" after each round: the Python thread states of every
 *              interpreter in the process (PyInterpreterState_ThreadHead / PyThreadState_Next,
 *              walked under the GIL while no FMI call runs; not counting one made for the walk)
 * In every mode but single, the values are printed as "ROUND INSTANCE VR VALUE" lines.
 *
 * Optional probe (tests only): with HOST_PROBE_PYSTATE=OFFSET (hex, the address of pythonfmu's
 * `(anonymous namespace)::pyState` in the library, from `nm -C`), an exit handler registered
 * before dlopen, so it runs after the library's static destructors and before its destructor
 * function, prints whether that std::shared_ptr is empty ("pyState at exit: empty") or still
 * points at the control block its static destructor freed ("pyState at exit: released once,
 * still set"), in which case onLibraryUnload() releases it a second time.
 *
 * Build: gcc -O1 -pthread -o host host.c -ldl
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <link.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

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

/* ------------------------------------------------------------------ the FMU and the run */

static struct {
    fmi2Component (*instantiate)(const char *, int, const char *, const char *,
                                 const fmi2CallbackFunctions *, int, int);
    fmi2Status (*setup)(fmi2Component, int, double, double, int, double);
    fmi2Status (*enter_init)(fmi2Component);
    fmi2Status (*exit_init)(fmi2Component);
    fmi2Status (*do_step)(fmi2Component, double, double, int);
    fmi2Status (*get_real)(fmi2Component, const unsigned *, size_t, double *);
    fmi2Status (*set_real)(fmi2Component, const unsigned *, size_t, const double *);
    fmi2Status (*terminate)(fmi2Component);
    void (*free_instance)(fmi2Component);
} fmi;

static const char *model, *guid;
static char resources[4096];
static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
static double h;
static int n_steps, nvr, nin;
static unsigned *vr, *in_vr;
static double *in_value;

typedef struct {
    fmi2Component c;
    char name[64];
    double *value;  /* the nvr outputs read after every step */
    int failed;     /* 1 once a call failed (reported on stderr) */
    const char *what;
    double seconds; /* threads mode: this thread's stepping loop */
} Instance;

static int fail(Instance *x, const char *what, fmi2Status s) {
    if (!x->failed) {
        x->failed = 1;
        x->what = what;
        fprintf(stderr, "host: %s: %s returned %d\n", x->name, what, s);
    }
    return 1;
}

#define CALL(x, call) do { fmi2Status s_ = (call); if (s_ != 0) return fail((x), #call, s_); } while (0)

/* Phases of an instance's life cycle; a task is (instance, phase[, step]). */
enum { INSTANTIATE, INITIALIZE, STEP, FINISH };

static int set_get_step(Instance *x, int k) {
    if (nin) CALL(x, fmi.set_real(x->c, in_vr, (size_t)nin, in_value));
    CALL(x, fmi.do_step(x->c, k * h, h, 1));
    if (nvr) CALL(x, fmi.get_real(x->c, vr, (size_t)nvr, x->value));
    return 0;
}

static int run_phase(Instance *x, int phase, int k) {
    if (x->failed) return 1;
    switch (phase) {
    case INSTANTIATE:
        x->c = fmi.instantiate(x->name, 1 /* fmi2CoSimulation */, guid, resources, &callbacks, 0, 0);
        if (!x->c) return fail(x, "fmi2Instantiate", -1);
        return 0;
    case INITIALIZE:
        if (nin) CALL(x, fmi.set_real(x->c, in_vr, (size_t)nin, in_value));
        CALL(x, fmi.setup(x->c, 0, 0.0, 0, 0, 0.0));
        CALL(x, fmi.enter_init(x->c));
        CALL(x, fmi.exit_init(x->c));
        if (nvr) CALL(x, fmi.get_real(x->c, vr, (size_t)nvr, x->value)); /* the values at t = 0 */
        return 0;
    case STEP:
        return set_get_step(x, k);
    default:
        CALL(x, fmi.terminate(x->c));
        fmi.free_instance(x->c);
        x->c = NULL;
        return 0;
    }
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

/* ------------------------------------------------------------------ Python thread states */

static int count_thread_states(void) {
    /* libpython is in the process (LD_PRELOAD): look its C API up there, not in the FMU */
    void *(*ensure)(void) = dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    void (*release)(void *) = dlsym(RTLD_DEFAULT, "PyGILState_Release");
    void *(*this_thread)(void) = dlsym(RTLD_DEFAULT, "PyGILState_GetThisThreadState");
    void *(*interp_head)(void) = dlsym(RTLD_DEFAULT, "PyInterpreterState_Head");
    void *(*interp_next)(void *) = dlsym(RTLD_DEFAULT, "PyInterpreterState_Next");
    void *(*thread_head)(void *) = dlsym(RTLD_DEFAULT, "PyInterpreterState_ThreadHead");
    void *(*thread_next)(void *) = dlsym(RTLD_DEFAULT, "PyThreadState_Next");
    int (*initialized)(void) = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (!ensure || !release || !this_thread || !interp_head || !interp_next || !thread_head
        || !thread_next || !initialized)
        return -1;
    if (!initialized()) return 0;
    int own = this_thread() == NULL; /* Ensure makes a thread state for the walk */
    void *g = ensure();
    int count = 0;
    for (void *i = interp_head(); i; i = interp_next(i))
        for (void *t = thread_head(i); t; t = thread_next(t)) count++;
    release(g);
    return count - own;
}

/* ------------------------------------------------------------------ threads */

typedef struct {
    Instance *x;
    int phase, k;
} Task;

/* A fixed pool: the main thread posts one batch of tasks and waits until all are done. */
static struct {
    pthread_mutex_t lock;
    pthread_cond_t work, done;
    Task *tasks;
    int n_tasks, next, finished, stop;
} pool = {PTHREAD_MUTEX_INITIALIZER, PTHREAD_COND_INITIALIZER, PTHREAD_COND_INITIALIZER,
          NULL, 0, 0, 0, 0};

static void *pool_worker(void *arg) {
    (void)arg;
    pthread_mutex_lock(&pool.lock);
    for (;;) {
        while (!pool.stop && pool.next >= pool.n_tasks) pthread_cond_wait(&pool.work, &pool.lock);
        if (pool.stop) break;
        Task t = pool.tasks[pool.next++];
        pthread_mutex_unlock(&pool.lock);
        run_phase(t.x, t.phase, t.k);
        pthread_mutex_lock(&pool.lock);
        if (++pool.finished == pool.n_tasks) pthread_cond_signal(&pool.done);
    }
    pthread_mutex_unlock(&pool.lock);
    return NULL;
}

static void pool_run(Task *tasks, int n) {
    pthread_mutex_lock(&pool.lock);
    pool.tasks = tasks;
    pool.n_tasks = n;
    pool.next = pool.finished = 0;
    pthread_cond_broadcast(&pool.work);
    while (pool.finished < n) pthread_cond_wait(&pool.done, &pool.lock);
    pool.n_tasks = 0;
    pthread_mutex_unlock(&pool.lock);
}

static void *task_thread(void *arg) {
    Task *t = arg;
    run_phase(t->x, t->phase, t->k);
    return NULL;
}

static void churn_run(Task *tasks, int n) { /* a new thread per task, all at once, joined */
    pthread_t *th = calloc((size_t)n, sizeof *th);
    for (int i = 0; i < n; i++)
        if (pthread_create(&th[i], NULL, task_thread, &tasks[i]) != 0) { perror("pthread_create"); exit(5); }
    for (int i = 0; i < n; i++) pthread_join(th[i], NULL);
    free(th);
}

static void *whole_life(void *arg) { /* threads mode: one instance, all its calls, one thread */
    Instance *x = arg;
    if (run_phase(x, INSTANTIATE, 0) || run_phase(x, INITIALIZE, 0)) return NULL;
    double t0 = now();
    for (int k = 0; k < n_steps; k++)
        if (run_phase(x, STEP, k)) return NULL;
    x->seconds = now() - t0;
    run_phase(x, FINISH, 0);
    return NULL;
}

/* ------------------------------------------------------------------ main */

static void usage(const char *prog) {
    fprintf(stderr, "usage: %s [-m single|threads|pool|churn] [-j THREADS] [-n INSTANCES] [-r ROUNDS] "
                    "[-i VR=VALUE]... [-t] [-c] UNPACKED_FMU_DIR MODEL_IDENTIFIER GUID STEP N_STEPS VR...\n", prog);
}

int main(int argc, char **argv) {
    char path[4096];
    const char *mode = "single";
    int threads = 2, n_inst = 1, rounds = 1, timing = 0, count = 0, opt;
    in_vr = calloc((size_t)argc, sizeof *in_vr);
    in_value = calloc((size_t)argc, sizeof *in_value);
    while ((opt = getopt(argc, argv, "+m:j:n:r:i:tc")) != -1) {
        switch (opt) {
        case 'm': mode = optarg; break;
        case 'j': threads = atoi(optarg); break;
        case 'n': n_inst = atoi(optarg); break;
        case 'r': rounds = atoi(optarg); break;
        case 'i': {
            char *eq = strchr(optarg, '=');
            if (!eq) { usage(argv[0]); return 2; }
            in_vr[nin] = (unsigned)strtoul(optarg, NULL, 10);
            in_value[nin++] = strtod(eq + 1, NULL);
            break;
        }
        case 't': timing = 1; break;
        case 'c': count = 1; break;
        default: usage(argv[0]); return 2;
        }
    }
    int single = strcmp(mode, "single") == 0, by_thread = strcmp(mode, "threads") == 0;
    int by_pool = strcmp(mode, "pool") == 0, by_churn = strcmp(mode, "churn") == 0;
    if (argc - optind < 5 || !(single || by_thread || by_pool || by_churn) || threads < 1
        || n_inst < 1 || rounds < 1) {
        usage(argv[0]);
        return 2;
    }
    argv += optind;
    argc -= optind;
    const char *dir = argv[0];
    model = argv[1];
    guid = argv[2];
    h = atof(argv[3]);
    n_steps = atoi(argv[4]);
    nvr = argc - 5;
    if (single) n_inst = 1;
    if (by_thread) n_inst = threads;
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
    fmi.instantiate = get(lib, "fmi2Instantiate");
    fmi.setup = get(lib, "fmi2SetupExperiment");
    fmi.enter_init = get(lib, "fmi2EnterInitializationMode");
    fmi.exit_init = get(lib, "fmi2ExitInitializationMode");
    fmi.do_step = get(lib, "fmi2DoStep");
    fmi.get_real = get(lib, "fmi2GetReal");
    fmi.set_real = get(lib, "fmi2SetReal");
    fmi.terminate = get(lib, "fmi2Terminate");
    fmi.free_instance = get(lib, "fmi2FreeInstance");

    vr = calloc(nvr ? nvr : 1, sizeof *vr);
    for (int i = 0; i < nvr; i++) vr[i] = (unsigned)strtoul(argv[5 + i], NULL, 10);
    Instance *inst = calloc((size_t)n_inst, sizeof *inst);
    for (int j = 0; j < n_inst; j++) {
        inst[j].value = calloc(nvr ? nvr : 1, sizeof(double));
        snprintf(inst[j].name, sizeof inst[j].name, n_inst == 1 ? "%s" : "%s_%d", model, j);
    }
    Task *tasks = calloc((size_t)n_inst, sizeof *tasks);
    pthread_t *th = calloc((size_t)threads, sizeof *th);
    if (by_pool)
        for (int i = 0; i < threads; i++)
            if (pthread_create(&th[i], NULL, pool_worker, NULL) != 0) { perror("pthread_create"); return 5; }

    double stepping = 0.0; /* seconds in the stepping loops, all rounds */
    for (int r = 0; r < rounds; r++) {
        if (single) {
            Instance *x = &inst[0];
            if (run_phase(x, INSTANTIATE, 0) || run_phase(x, INITIALIZE, 0)) return 4;
            double t0 = now();
            for (int k = 0; k < n_steps; k++)
                if (run_phase(x, STEP, k)) return 4;
            stepping += now() - t0;
            for (int i = 0; i < nvr; i++) printf("%u %.17g\n", vr[i], x->value[i]);
            if (run_phase(x, FINISH, 0)) return 4;
        } else if (by_thread) {
            double longest = 0.0; /* the threads step side by side: the slowest one's loop */
            for (int i = 0; i < threads; i++)
                if (pthread_create(&th[i], NULL, whole_life, &inst[i]) != 0) { perror("pthread_create"); return 5; }
            for (int i = 0; i < threads; i++) {
                pthread_join(th[i], NULL);
                if (inst[i].seconds > longest) longest = inst[i].seconds;
            }
            stepping += longest;
        } else {
            void (*run)(Task *, int) = by_pool ? pool_run : churn_run;
            for (int phase = INSTANTIATE; phase <= FINISH; phase++) {
                int steps = phase == STEP ? n_steps : 1;
                double t0 = now();
                for (int k = 0; k < steps; k++) {
                    for (int j = 0; j < n_inst; j++) tasks[j] = (Task){&inst[j], phase, k};
                    run(tasks, n_inst);
                }
                if (phase == STEP) stepping += now() - t0;
            }
        }
        for (int j = 0; j < n_inst; j++)
            if (inst[j].failed) return 4;
        if (!single)
            for (int j = 0; j < n_inst; j++)
                for (int i = 0; i < nvr; i++) printf("%d %d %u %.17g\n", r, j, vr[i], inst[j].value[i]);
        if (count) printf("thread states: %d\n", count_thread_states());
    }
    if (by_pool) {
        pthread_mutex_lock(&pool.lock);
        pool.stop = 1;
        pthread_cond_broadcast(&pool.work);
        pthread_mutex_unlock(&pool.lock);
        for (int i = 0; i < threads; i++) pthread_join(th[i], NULL);
        if (count) printf("thread states after the pool's threads ended: %d\n", count_thread_states());
    }
    if (timing) {
        long calls = (long)rounds * n_steps * n_inst;
        printf("timing: %d steps of %d instances, %.3f us per set+doStep+get (%s, %d threads)\n",
               rounds * n_steps, n_inst, calls ? 1e6 * stepping / calls : 0.0, mode,
               single ? 1 : threads);
    }
    for (int j = 0; j < n_inst; j++) free(inst[j].value);
    free(inst);
    free(tasks);
    free(th);
    free(vr);
    free(in_vr);
    free(in_value);
    dlclose(lib);
    /* pythonfmu's library has STB_GNU_UNIQUE symbols, so glibc never unloads it (NODELETE). */
    printf("freed; still loaded after dlclose: %s\n", dlopen(path, RTLD_NOW | RTLD_NOLOAD) ? "yes" : "no");
    fflush(stdout);
    return 0; /* exit() runs the exit handlers */
}
