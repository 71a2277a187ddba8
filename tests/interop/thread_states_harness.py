"""Exercise fmus/thread_states.py without an FMU, on any CPython (standard library only).

    python thread_states_harness.py THREAD_STATES_PY CALLS_SO [--delete-in-own-thread] [--fork]

``CALLS_SO`` is ``c_host/calls.c`` compiled: native threads that call a ctypes callback, which
wraps every call in PyGILState_Ensure/Release as pythonfmu 0.7.0 wraps every FMI call. The
callback does what our slaves' FMI methods do first (``keep_this_thread``) and records, per
call, the thread and the unique id of its Python thread state (``PyThreadState_GetID``: a new
id for every thread state ever created). Prints one JSON object of observations (the test,
``test_native_threads.py``, checks them) and then leaves through ``Py_Finalize`` with the kept
thread states still there: the exit status must be 0.
"""
from __future__ import annotations

import ctypes
import importlib.util
import json
import os
import sys


def load(path: str):
    spec = importlib.util.spec_from_file_location("thread_states_under_test", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def main() -> int:
    mod = load(sys.argv[1])
    calls = ctypes.CDLL(sys.argv[2])  # CDLL: the GIL is released while C runs, as in any host
    if "--delete-in-own-thread" in sys.argv:
        mod.DELETE_HERE = False
    api = ctypes.PyDLL(None, handle=ctypes.pythonapi._handle)
    api.PyThreadState_Get.restype = ctypes.c_void_p
    api.PyThreadState_GetID.restype, api.PyThreadState_GetID.argtypes = ctypes.c_uint64, (ctypes.c_void_p,)
    for name in ("PyInterpreterState_Head", "PyInterpreterState_Next", "PyInterpreterState_ThreadHead",
                 "PyThreadState_Next"):
        f = getattr(api, name)
        f.restype, f.argtypes = ctypes.c_void_p, (() if name == "PyInterpreterState_Head" else (ctypes.c_void_p,))

    def thread_states() -> int:
        n, i = 0, api.PyInterpreterState_Head()
        while i:
            t = api.PyInterpreterState_ThreadHead(i)
            while t:
                n, t = n + 1, api.PyThreadState_Next(t)
            i = api.PyInterpreterState_Next(i)
        return n

    import _thread

    marker = _thread._local()
    busy = [0]
    seen: list[tuple[int, int, int, bool]] = []  # (Linux thread id, call, thread state id, kept now)

    @ctypes.CFUNCTYPE(None, ctypes.c_int, ctypes.c_int)
    def fmi_call(thread, call):  # an FMI method of our slaves: the check first
        try:
            marker.kept
            kept = False
        except AttributeError:
            kept = mod.keep_this_thread(marker)
        seen.append((_thread.get_native_id(), call, api.PyThreadState_GetID(api.PyThreadState_Get()), bool(kept)))
        sum(range(busy[0]))  # some Python work: more chances for the GIL to change hands

    calls.run_threads.argtypes = (type(fmi_call), ctypes.c_int, ctypes.c_int, ctypes.c_int)
    calls.run_here.argtypes = (type(fmi_call), ctypes.c_int)
    reg = mod.registry()
    out: dict = {"python": sys.version.split()[0], "offset": reg.offset, "enabled": mod.enabled(),
                 "delete_here": mod.DELETE_HERE, "base": thread_states()}

    def phase(name: str, run) -> None:
        import time

        time.sleep(0.05)  # the threads of the phase before have ended (and are gone from /proc)
        del seen[:]
        run()
        if not mod.DELETE_HERE:  # our deleting thread: let it finish (2 s at most)
            for _ in range(400):
                if thread_states() == out["base"] + len(reg.kept):
                    break
                time.sleep(0.005)
        ids: dict[int, set[int]] = {}
        kept_id: dict[int, int] = {}
        stays = True  # once kept, a thread's state is the same for all its later calls
        for thread, _call, tid, kept in seen:
            ids.setdefault(thread, set()).add(tid)
            if thread in kept_id and tid != kept_id[thread]:
                stays = False
            if kept:
                kept_id[thread] = tid
        out[name] = {"calls": len(seen), "threads": len(ids), "kept_stays": stays,
                     "states_per_thread": sorted(len(v) for v in ids.values()),
                     "kept_now": sum(k for *_, k in seen), "thread_states": thread_states(),
                     "kept": len(reg.kept), "counts": dict(reg.counts)}

    # 1. a Python thread (the main thread) calling through C, as fmpy does: nothing is kept
    phase("python_thread", lambda: calls.run_here(fmi_call, 20))
    # 2. three native threads at once, 50 calls each: one thread state each, kept after they end
    phase("native", lambda: calls.run_threads(fmi_call, 3, 50, 1))
    # 3. three more: the first of them deletes the three dead ones' states
    phase("native_again", lambda: calls.run_threads(fmi_call, 3, 5, 1))
    # 4. 150 short-lived threads, two at a time: the states stay bounded
    phase("churn", lambda: [calls.run_threads(fmi_call, 2, 3, 1) for _ in range(75)])
    # 4b. 300 x 4 threads at once, with some work per call: threads are kept while another sweeps
    busy[0] = 300
    phase("churn_busy", lambda: [calls.run_threads(fmi_call, 4, 10, 0) for _ in range(300)])
    busy[0] = 0
    # 5. the limit: 2 states at most; 4 threads alive at once (which of them are refused, and for
    #    how many calls, depends on the order they run in: a refused thread asks again next call)
    reg.limit = 2
    phase("limit", lambda: calls.run_threads(fmi_call, 4, 4, 1))
    reg.limit = mod.LIMIT
    # 6. the main thread again: still nothing kept for it
    phase("python_thread_again", lambda: calls.run_here(fmi_call, 5))
    if "--fork" in sys.argv:
        import time

        for _ in range(400):  # only this thread left (3.12+ warns when forking with others)
            if len(os.listdir("/proc/self/task")) == 1:
                break
            time.sleep(0.005)
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: the parent's threads are gone; nothing of theirs is deleted here
            os.close(r)
            phase("child", lambda: calls.run_threads(fmi_call, 2, 3, 1))
            os.write(w, json.dumps(out["child"]).encode())
            os._exit(0)
        os.close(w)
        data = b""
        while chunk := os.read(r, 65536):
            data += chunk
        os.close(r)
        _, status = os.waitpid(pid, 0)
        out["child"] = json.loads(data or b"null")
        out["child_status"] = status
    print(json.dumps(out))
    sys.stdout.flush()
    return 0  # through Py_Finalize, kept thread states and all


if __name__ == "__main__":
    sys.exit(main())
