/* Native threads that call a function pointer, for tests/interop/thread_states_harness.py.
 *
 * The function pointer is a ctypes callback: every call is wrapped in PyGILState_Ensure() /
 * PyGILState_Release() by ctypes, exactly as pythonfmu 0.7.0 wraps every FMI call, so a thread
 * made here behaves towards Python as a native FMI host's thread does, without an FMU.
 *
 *   run_threads(cb, threads, calls, sync): `threads` threads at once, each calling cb(thread, k)
 *       for k = 0 .. calls - 1, then ending; with sync, all of them have made their first call
 *       before any makes its second (so that they are alive at the same time); joined.
 *   run_here(cb, calls): the calls on the calling thread.
 *
 * Build: gcc -O1 -shared -fPIC -pthread -o calls.so calls.c
 */
#include <pthread.h>
#include <stdlib.h>

typedef void (*callback)(int thread, int call);

static pthread_barrier_t barrier;

struct job {
    callback cb;
    int thread, calls, sync;
};

static void *run(void *p) {
    struct job *j = p;
    for (int k = 0; k < j->calls; k++) {
        j->cb(j->thread, k);
        if (k == 0 && j->sync) pthread_barrier_wait(&barrier);
    }
    if (j->calls == 0 && j->sync) pthread_barrier_wait(&barrier);
    return NULL;
}

int run_threads(callback cb, int threads, int calls, int sync) {
    pthread_t *th = calloc((size_t)threads, sizeof *th);
    struct job *jobs = calloc((size_t)threads, sizeof *jobs);
    int started = 0;
    if (sync) pthread_barrier_init(&barrier, NULL, (unsigned)threads);
    for (int i = 0; i < threads; i++) {
        jobs[i] = (struct job){cb, i, calls, sync};
        if (pthread_create(&th[i], NULL, run, &jobs[i]) != 0) break;
        started++;
    }
    for (int i = 0; i < started; i++) pthread_join(th[i], NULL);
    if (sync) pthread_barrier_destroy(&barrier);
    free(th);
    free(jobs);
    return started;
}

void run_here(callback cb, int calls) {
    for (int k = 0; k < calls; k++) cb(-1, k);
}
