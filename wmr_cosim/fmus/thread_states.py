"""Native FMI hosts: keep a host thread's Python thread state from one FMI call to the next.

pythonfmu 0.7.0's export library runs every FMI call between ``PyGILState_Ensure()`` and
``PyGILState_Release()``. On a thread that has no Python thread state of its own (the threads of
a native host: a C/C++ master, fmusim, libcosim's and ecos' worker threads), ``Ensure`` creates
one (and the call's first frame a 16 KiB frame-stack chunk: an mmap) and the matching
``Release``, finding its ``gilstate_counter`` back at 0, clears and deletes it (a munmap): about
20-30 us per call, where the call's own work takes 2-10 us.

:func:`install` wraps the slave class's life-cycle methods and ``do_step`` (:data:`METHODS`) so
that the first of them called on such a thread takes one ``PyGILState_Ensure()`` of its own
(``gilstate_counter`` 1 -> 2), never released on that thread. pythonfmu's ``Release`` then finds
the counter above 0: it keeps the thread state and only releases the GIL (``PyEval_SaveThread``,
the state being UNLOCKED), as on any Python thread; its next ``Ensure`` finds the state and only
takes the GIL. The GIL is still released at the end of every call.

What is checked, and when (docs/interop.md, "What a native host pays per call"):

* **Which threads.** Only a thread whose current thread state is its gilstate state with
  ``gilstate_counter == 1`` inside a pythonfmu call: pythonfmu's ``Ensure`` made it for this call
  and its ``Release`` would delete it. On a Python thread (fmpy, our master, libcosimpy's and
  ecospy's calling thread, Dask workers) the counter is 2 there (the thread's own reference and
  pythonfmu's): nothing is done. Where the counter lives in ``PyThreadState`` is measured once per
  process, not assumed (an ``Ensure``/``Release`` pair on a thread holding the GIL changes that
  int, and only that one, by one); if that fails, nothing is ever done.
* **Fast path.** A thread is checked at its first wrapped call only: a ``_thread._local`` marker
  lives in the thread state's dict, exactly as long as the kept state.
* **Threads that end.** Their kept states would stay in the interpreter's list. Whenever a new
  thread state is kept, the states kept so far whose thread (its Linux thread id) is no longer in
  ``/proc/self/task`` are cleared (on the calling thread) and deleted (there too on 3.11; from
  3.12 on, where ``PyThreadState_Delete`` also empties the *calling* thread's gilstate slot, by a
  short-lived thread of ours). A live thread is never touched: its id is listed (the sweep is
  skipped if the calling thread's own id is not: a foreign /proc), and only states kept before
  the listing are looked at. At most :data:`LIMIT` states are kept at once; a thread beyond that
  is served as pythonfmu serves it, and asks again at its next call. After a ``fork`` the states
  recorded before it are forgotten, never deleted (Python's fork handler deletes them itself; a
  native fork leaves them alone).
* **Shutdown.** ``Py_Finalize`` deletes every thread state of the interpreter, kept ones included
  (CPython's ``_PyThreadState_DeleteExcept``/``zapthreads``), whichever thread runs it (in a
  native host pythonfmu's own thread, started by the exit fix of ``fmus/build.py``'s slave
  script; in a Python host its main thread). Nothing runs at exit.

One registry per process (``sys.modules[REGISTRY]``), shared by every FMU built with this module
(one kept state per thread, one limit). Linux only (:func:`enabled`); ``WMR_COSIM_FMU_THREAD_STATES=off``
in the process's environment turns it off (pythonfmu's own behaviour, for measurements).
"""
from __future__ import annotations

import _thread
import ctypes
import os
import sys
import types

#: the name of the process-wide registry in sys.modules
REGISTRY = "_wmrfmu_thread_states_1"
#: at most this many thread states are kept at once (each: the state, its dict, a 16 KiB frame stack)
LIMIT = 256
#: the environment variable that turns keeping off ("off", "0", "no")
SWITCH = "WMR_COSIM_FMU_THREAD_STATES"
#: the FMI methods whose first call on a thread keeps its state (wrapped by install()): every host
#: thread that steps an FMU calls one of them. Not the setters and getters, called several times a
#: step: wrapping them would cost a Python host (fmpy, our master) about 0.1 us a call for nothing;
#: a thread that only ever sets and gets values is served as pythonfmu serves it
METHODS = ("setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step",
           "terminate", "_get_fmu_state", "_set_fmu_state")
_TASKS = "/proc/self/task"


def enabled() -> bool:
    """Whether thread states are kept in this process (Linux, and not switched off)."""
    return sys.platform.startswith("linux") and \
        os.environ.get(SWITCH, "").strip().lower() not in ("off", "0", "no", "false")


def _api():
    api = ctypes.PyDLL(None, handle=ctypes.pythonapi._handle)  # own function objects, same library
    for name, res, args in (("PyThreadState_Get", ctypes.c_void_p, ()),
                            ("PyGILState_GetThisThreadState", ctypes.c_void_p, ()),
                            ("PyGILState_Ensure", ctypes.c_int, ()),
                            ("PyGILState_Release", None, (ctypes.c_int,)),
                            ("PyThreadState_Clear", None, (ctypes.c_void_p,)),
                            ("PyThreadState_Delete", None, (ctypes.c_void_p,))):
        f = getattr(api, name)
        f.restype, f.argtypes = res, args
    return api


def _counter_offset(api) -> int | None:
    """Offset of ``gilstate_counter`` in this thread's PyThreadState, measured: an Ensure/Release
    pair on a thread that holds the GIL changes that int (+1, then back) and nothing else."""
    ts = api.PyThreadState_Get()
    if not ts or api.PyGILState_GetThisThreadState() != ts:
        return None  # not a gilstate thread state (a subinterpreter, a hand-made one): leave it
    n = 64  # ints: the counter comes before the 40th word in CPython 3.11-3.13
    before = ctypes.string_at(ts, 4 * n)
    state = api.PyGILState_Ensure()  # we hold the GIL: LOCKED, counter + 1
    during = ctypes.string_at(ts, 4 * n)
    api.PyGILState_Release(state)
    after = ctypes.string_at(ts, 4 * n)
    b, d, a = (memoryview(x).cast("i") for x in (before, during, after))
    changed = [i for i in range(n) if d[i] != b[i] or a[i] != b[i]]
    if len(changed) == 1 and d[changed[0]] == b[changed[0]] + 1 and 1 <= b[changed[0]] < 1 << 20:
        return 4 * changed[0]
    return None


def registry():
    """The process-wide registry (created on first use): ``kept`` {thread state address: Linux
    thread id}, ``offset`` of gilstate_counter (None: keeping disabled), ``counts`` (kept,
    deleted, refused, forgotten), ``limit``, ``pid``, ``pending`` (cleared states not yet
    deleted), ``lock`` (one sweep at a time)."""
    reg = sys.modules.get(REGISTRY)
    if reg is None:
        new = types.ModuleType(REGISTRY, "wmr-cosim FMUs: thread states kept for native host threads "
                                         "(fmus/thread_states.py)")
        new.api = _api()
        new.offset = _counter_offset(new.api) if enabled() else None
        new.kept, new.pending, new.limit, new.pid = {}, [], LIMIT, os.getpid()
        new.lock = _thread.allocate_lock()
        new.counts = {"kept": 0, "deleted": 0, "refused": 0, "forgotten": 0}
        reg = sys.modules.setdefault(REGISTRY, new)
    return reg


def _alive_threads() -> set[int] | None:
    """Linux thread ids of this process, or None if they cannot be trusted."""
    try:
        alive = {int(t) for t in os.listdir(_TASKS)}
    except (OSError, ValueError):
        return None
    return alive if _thread.get_native_id() in alive else None


#: whether PyThreadState_Delete may run on the calling thread: up to 3.11 it clears the gilstate
#: slot only if it holds that thread state; from 3.12 on it clears the calling thread's slot
#: unconditionally (unbind_gilstate_tstate), which would lose the caller's own thread state
DELETE_HERE = sys.version_info < (3, 12)
#: whether ended threads' states are deleted at all: not in a 3.12+ debug build, whose
#: unbind_gilstate_tstate asserts that the state is the deleting thread's (the limit still holds)
SWEEP = DELETE_HERE or not hasattr(sys, "gettotalrefcount")


def _delete(api, states) -> None:
    for ts in states:  # cleared already; none of them is any thread's current state
        api.PyThreadState_Delete(ts)


def sweep(reg=None) -> int:
    """Delete the kept thread states of threads that have ended; returns how many. Called with
    the GIL held (inside an FMI call); one sweep at a time (another caller skips it)."""
    reg = reg or registry()
    if not reg.lock.acquire(False):
        return 0
    try:
        if reg.pid != os.getpid():  # a forked child: those threads are gone, their states not ours
            reg.counts["forgotten"] += len(reg.kept)
            reg.kept.clear()
            reg.pending.clear()
            reg.pid = os.getpid()
            return 0
        # Only states kept before the threads are listed: os.listdir releases the GIL, and a
        # thread kept meanwhile is alive but may be missing from the list.
        kept = list(reg.kept.items())
        alive = _alive_threads() if SWEEP else None
        if alive is None:
            return 0
        dead = [ts for ts, tid in kept if tid not in alive]
        for ts in dead:
            del reg.kept[ts]
        # Clearing runs the finalizers of what the state holds (its dict): here, on a thread whose
        # own state is current and bound, as PyThreadState_Clear requires.
        for ts in dead:
            reg.api.PyThreadState_Clear(ts)
        reg.counts["deleted"] += len(dead)
        todo, reg.pending = reg.pending + dead, []
        if todo and DELETE_HERE:
            _delete(reg.api, todo)
        elif todo:  # unlinked and freed by a short-lived thread of ours (its own slot is cleared)
            try:
                _thread.start_new_thread(_delete, (reg.api, todo))
            except RuntimeError:  # no thread now: the next sweep (or Py_Finalize) deletes them
                reg.pending = todo
        return len(dead)
    finally:
        reg.lock.release()


def keep_this_thread(marker) -> bool:
    """Keep this thread's Python thread state if pythonfmu made it for the current call; set
    ``marker.kept`` (a ``_thread._local``) once the thread needs no further check. Returns
    whether a thread state was kept now. Never raises (an exception reaching pythonfmu 0.7.0
    crashes the host): on any error the thread is left as pythonfmu serves it."""
    try:
        reg = registry()
        if reg.offset is not None:
            api = reg.api
            ts = api.PyThreadState_Get()
            if api.PyGILState_GetThisThreadState() == ts and \
                    ctypes.c_int.from_address(ts + reg.offset).value == 1:
                # made by pythonfmu's PyGILState_Ensure for this call: its Release would delete it
                if len(reg.kept) < reg.limit or reg.counts["refused"] % 64 == 0:
                    sweep(reg)  # at the limit, only every 64th refusal (it lists /proc/self/task)
                if len(reg.kept) >= reg.limit:
                    reg.counts["refused"] += 1
                    return False  # no marker: the state goes with this call; the next call asks again
                api.PyGILState_Ensure()  # LOCKED (we hold the GIL); never released on this thread
                reg.kept[ts] = _thread.get_native_id()
                reg.counts["kept"] += 1
                marker.kept = True
                return True
    except Exception:  # noqa: BLE001 - see the docstring
        pass
    try:
        marker.kept = True
    except Exception:  # noqa: BLE001
        pass
    return False


def _wrap(cls, name: str, marker, keep=keep_this_thread):
    method = getattr(cls, name)

    if name == "do_step":  # called every step: no *args
        def wrapper(self, current_time, step_size):
            try:
                marker.kept
            except AttributeError:
                keep(marker)
            return method(self, current_time, step_size)
    else:
        def wrapper(self, *args):
            try:
                marker.kept
            except AttributeError:
                keep(marker)
            return method(self, *args)

    wrapper.__name__ = wrapper.__qualname__ = name
    wrapper.__doc__ = method.__doc__
    wrapper.__wrapped__ = method
    return wrapper


def install(cls) -> bool:
    """Wrap the FMI methods of slave class ``cls`` (once) so that native host threads keep their
    thread state; also check the calling thread now (pythonfmu instantiates the slave right
    after). Returns whether keeping is active in this process."""
    if not enabled() or registry().offset is None:
        return False
    if not cls.__dict__.get("_thread_states_installed", False):
        marker = _thread._local()
        for name in METHODS:
            if hasattr(cls, name):
                setattr(cls, name, _wrap(cls, name, marker))
        cls._thread_states_installed = True
        cls._thread_states_marker = marker
    marker = cls._thread_states_marker
    try:
        marker.kept
    except AttributeError:
        keep_this_thread(marker)
    return True
