// pythonfmu 0.7.0's exit-time double release, without Python (see docs/interop.md):
//   g++ -O1 -o pattern pattern.cpp && valgrind ./pattern          -> Invalid read in finalizePythonInterpreter
//   g++ -O1 -DFIX -o pattern pattern.cpp && valgrind ./pattern    -> no errors
// The same order holds for a shared library that stays loaded until exit (pythonfmu's does):
// static destructors run from exit()'s handler list, __attribute__((destructor)) functions
// later, from _dl_fini.
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <thread>

extern "C" void finalizePythonInterpreter();

struct PyState {
    std::thread worker{[] {}};
    ~PyState() { if (worker.joinable()) worker.join(); }
};

namespace { std::shared_ptr<PyState> pyState{}; }  // as in PySlaveInstance.cpp

void createInstance() {  // fmi2Instantiate
    if (nullptr == pyState) {
        pyState = std::make_shared<PyState>();
#ifdef FIX  // the proposed upstream change
        static const int registered = std::atexit(finalizePythonInterpreter);
        (void)registered;
#endif
    }
}

extern "C" void finalizePythonInterpreter() { pyState = nullptr; }

namespace { __attribute__((destructor)) void onLibraryUnload() { finalizePythonInterpreter(); } }

int main() {
    createInstance();
    std::puts("instantiated; returning from main");
    return 0;
}
