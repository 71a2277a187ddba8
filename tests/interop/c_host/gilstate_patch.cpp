// pythonfmu 0.7.0's py_safe_run() (PySlaveInstance.cpp) on native threads, without an FMU, and the
// same with the change proposed in docs/interop.md ("What is left to pythonfmu", -DKEEP):
//
//   g++ -O1 -pthread [-DKEEP] -o gilstate gilstate_patch.cpp -I<python include> -L<libdir> -lpython3.X
//   ./gilstate THREADS CALLS
//
// The interpreter runs as in a native host: initialised on a thread of its own (pythonfmu's
// PyState), which then releases the GIL. THREADS native threads call py_safe_run(f) CALLS times
// each (f calls a small Python function), twice over (the second batch are new threads); then a
// thread that ends only after Py_Finalize. Prints "us per call", the number of Python thread states
// after each batch has ended (1: the interpreter's own), and "finalized"; the exit status is 0.
//
// Without KEEP every call creates and deletes a thread state (slow, never left over). With KEEP a
// thread's state is made on its first call and deleted when the thread ends (its thread_local
// destructor), so nothing is left over either; a thread ending after Py_Finalize does nothing.
#include <Python.h>

#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

#ifdef KEEP
namespace
{
int python_finalizing()
{
#    if PY_VERSION_HEX >= 0x030D0000
    return Py_IsFinalizing();
#    else
    return _Py_IsFinalizing();
#    endif
}

// The proposed change: a thread whose first FMI call had to create a thread state keeps it (one
// PyGILState_Ensure of its own) until the thread ends.
struct ThreadStateKeeper
{
    bool kept = false;
    PyGILState_STATE state{};

    ~ThreadStateKeeper()
    {
        // At thread exit (and, for the main thread, at the start of exit()): only while Python
        // runs; Py_Finalize deletes every thread state itself.
        if (!kept || !Py_IsInitialized() || python_finalizing()) return;
        PyGILState_STATE s = PyGILState_Ensure(); // this thread's kept state: takes the GIL
        PyGILState_Release(state);                // our reference (LOCKED: the GIL stays)
        PyGILState_Release(s);                    // the last one: clears, deletes, releases the GIL
    }
};
thread_local ThreadStateKeeper keeper;
} // namespace
#endif

// pythonfmu 0.7.0 (PySlaveInstance.cpp), with the change under KEEP
void py_safe_run(const std::function<void(PyGILState_STATE gilState)>& f)
{
#ifdef KEEP
    // No thread state yet: PyGILState_Ensure makes one, and its Release would delete it again.
    const bool fresh = !keeper.kept && PyGILState_GetThisThreadState() == nullptr;
#endif
    PyGILState_STATE gil_state = PyGILState_Ensure();
#ifdef KEEP
    if (fresh) {
        keeper.state = PyGILState_Ensure(); // nested: LOCKED, the counter stays above 0
        keeper.kept = true;
    }
#endif
    f(gil_state);
    PyGILState_Release(gil_state);
}

static PyObject* function;

static void call(PyGILState_STATE) // what an FMI call does: a Python method call
{
    PyObject* r = PyObject_CallFunction(function, "d", 1.0);
    if (r == nullptr) PyErr_Print();
    Py_XDECREF(r);
}

static int thread_states() // the main thread holds no state: Ensure makes one for the walk
{
    PyGILState_STATE g = PyGILState_Ensure();
    int n = 0;
    for (PyInterpreterState* i = PyInterpreterState_Head(); i; i = PyInterpreterState_Next(i))
        for (PyThreadState* t = PyInterpreterState_ThreadHead(i); t; t = PyThreadState_Next(t)) n++;
    PyGILState_Release(g);
    return n - 1;
}

int main(int argc, char** argv)
{
    const int threads = argc > 1 ? std::atoi(argv[1]) : 2, calls = argc > 2 ? std::atoi(argv[2]) : 10000;

    // pythonfmu's PyState: Py_Initialize on a thread of its own, which releases the GIL and waits
    std::mutex m;
    std::condition_variable cv;
    bool ready = false, finish = false, finalized = false;
    std::thread interpreter([&] {
        Py_Initialize();
        PyObject* globals = PyDict_New();
        PyDict_SetItemString(globals, "__builtins__", PyEval_GetBuiltins());
        PyObject* r = PyRun_String("def f(x):\n    return x + 1.0\n", Py_file_input, globals, globals);
        Py_XDECREF(r);
        function = PyDict_GetItemString(globals, "f");
        Py_INCREF(function);
        PyThreadState* main = PyEval_SaveThread();
        {
            std::unique_lock<std::mutex> lock(m);
            ready = true;
            cv.notify_all();
            cv.wait(lock, [&] { return finish; });
        }
        PyEval_RestoreThread(main);
        Py_Finalize();
        std::lock_guard<std::mutex> lock(m);
        finalized = true;
        cv.notify_all();
    });
    {
        std::unique_lock<std::mutex> lock(m);
        cv.wait(lock, [&] { return ready; });
    }

    for (int batch = 0; batch < 2; batch++) {
        std::vector<std::thread> pool;
        const auto t0 = std::chrono::steady_clock::now();
        for (int i = 0; i < threads; i++)
            pool.emplace_back([calls] { for (int k = 0; k < calls; k++) py_safe_run(call); });
        for (auto& t : pool) t.join();
        const std::chrono::duration<double, std::micro> us = std::chrono::steady_clock::now() - t0;
        std::printf("batch %d: %.2f us per call (%d threads x %d calls); thread states after: %d\n", batch,
            us.count() / (threads * calls), threads, calls, thread_states());
    }

    // a thread that makes its calls, then ends only after Py_Finalize
    bool called = false, go = false;
    std::thread late([&] {
        py_safe_run(call);
        std::unique_lock<std::mutex> lock(m);
        called = true;
        cv.notify_all();
        cv.wait(lock, [&] { return go; });
    });
    {
        std::unique_lock<std::mutex> lock(m);
        cv.wait(lock, [&] { return called; });
        finish = true;
        cv.notify_all();
        cv.wait(lock, [&] { return finalized; });
        go = true;
        cv.notify_all();
    }
    late.join();
    interpreter.join();
    std::printf("finalized; the late thread ended after Py_Finalize\n");
    return 0;
}
