"""`make mutation`: mutation testing with mutmut 3 of components/, the master, the sweeps,
fmus/base.py and the HIL link, each part against its own tests.

mutmut 3 copies the code into ``mutants/`` and names each mutant by the module path it derives
from the file path (``wmr_cosim/components/plant.py`` -> ``wmr_cosim.components.plant``), which
is where our code lives. mutmut must not run in the checkout itself (its ``mutants/`` copy and
its edits of sources), so this script stages one tree per run (``build/mutation/<run>/``, runs
in RUNS below):

    wmr_cosim/            wmr_cosim/ with the data folders systems/ and studies/ (mapped into
                          the package by pyproject's ``package-dir``) moved into it, as an
                          installed wheel has them
    tests/                the folder of the run's tests (tests/components for components/,
                          tests/master for the master, ...), with tests/conftest.py
    systems/, docs/       what those tests read relative to the checkout root
    pyproject.toml        the project's [tool.pytest.ini_options] (warnings are errors there
                          too) and the run's [tool.mutmut], written from RUNS

and runs ``mutmut run`` there. mutmut puts ``mutants/`` first on ``sys.path``; setuptools'
editable finder for the checkout sits at the end of ``sys.meta_path``, so the staged (mutated)
package wins over the editable install. Every run starts from an empty ``mutants/`` so the result
is that of the current sources (mutmut's cache would keep stale copies of unmutated files).
``--modules`` mutates only some of a part's modules (the same tests, a shorter run);
``--tests`` runs only some test files of the part (a lower bound of its score: more tests can
only kill more); ``--resume`` keeps a part's tree and its verdicts and copies the current tests in (refused if a
mutated module changed since): mutmut reruns its stats for the new or changed tests and then
the mutants they reach, minutes instead of a whole part.

Afterwards it prints, and writes to build/mutation/summary.md, the killed/total per module and
the surviving mutants' names; ``mutmut show <name>`` in build/mutation/<run>/ prints one's diff.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
import tomllib
from collections import Counter
from pathlib import Path

import tomli_w

ROOT = Path(__file__).resolve().parents[1]
STAGE = ROOT / "build" / "mutation"

#: checkout data folder -> folder in the staged wmr_cosim package (pyproject's package-dir)
PACKAGE_DIRS = {"systems": "systems", "studies": "studies"}
#: Fixtures whose tests the runs leave out: test_controllers' ``runs`` simulates every controller
#: for 20 s with and without disturbance (12 s under mutmut's trampolines, for every mutant of the
#: plant or a controller that survives the cheaper tests); test_mutants_controllers.py checks the
#: same tracking and disturbance claims on short runs. The sweep tests' ``cluster_venvs`` builds
#: virtual environments from the checkout's pyproject.toml and sources (minutes, and impossible
#: in a staged tree, whose pyproject holds only the pytest and mutmut settings).
SKIP_FIXTURES = ["runs", "cluster_venvs"]
#: Test files no run needs: test_docs_command checks that ``wmr-cosim docs`` prints the checkout's
#: docs/ paths, which the staged package (its own wmr_cosim/docs) cannot; it reaches no mutated code.
LEFT_OUT = ["tests/master/test_docs_command.py"]
#: run -> (modules to mutate, tests: a folder under tests/, or files in it). mutmut runs, per
#: mutant, only the selected tests that called the mutated function. Each part has its own tests
#: (the master's would also reach components/ through the paper systems, the components' never
#: reach the master). Parts, so that one can run at a time (``make mutation MUTATION_RUNS=sweep``):
#: a run of every part takes over an hour on this 2-core machine (docs/mutation.md).
RUNS = {
    "components": (["components/plant.py", "components/controllers.py", "components/fuzzy.py",
                    "components/kinematics.py", "components/metrics.py"], ["components"]),
    # the stepping: the execution and the algorithms
    "master": (["master/execution.py", "master/algorithms/*.py"], ["master"]),
    # where values live, what is recorded and written, the run's figures, the FMU instances
    "master-data": (["master/layout.py", "master/results.py", "master/stats.py",
                     "master/instance.py"], ["master"]),
    "sweep": (["sweep/worker.py", "sweep/expand.py", "sweep/runner.py", "sweep/study.py",
               "sweep/table.py", "sweep/run_ids.py", "sweep/metrics.py"], ["sweep"]),
    # the slave classes' own tests: a built FMU bundles its own copy of base.py, which the
    # tests of built FMUs would run (mutmut's trampolines inside an FMU's resources)
    "fmus": (["fmus/base.py"], ["fmus/test_slaves.py", "fmus/test_state_properties.py",
                                "fmus/test_slave_description.py", "fmus/test_mutants_base.py",
                                "fmus/test_mutants_fast_step.py"]),
    # (not tests/fmus/test_hot_path.py: its slave classes are unwrapped, and under mutmut
    # ComponentSlave.do_step is a trampoline whose __wrapped__ is not itself, so they never get
    # the fast step there and its checks fail in the stats pass; test_mutants_fast_step.py wraps
    # its classes as thread_states.install does, which works under the trampoline too)
    # the HIL link's host side (the transport interface and the UDP transport) and its wire
    # format, against the link's tests (the real-time and C-robot tests are slow-marked and left
    # out like every slow test; the ROS 2 transport needs rclpy and its own tests)
    "hil": (["components/hil_link.py", "components/hil_udp.py", "components/hil_wire.py"],
            ["hil/test_protocol.py", "hil/test_link.py", "hil/test_sessions.py", "hil/test_fuzz.py",
             "hil/test_mutants_link.py", "hil/test_mutants_udp.py", "hil/test_mutants_wire.py"]),
}
#: read by those tests relative to the checkout root (test_docs, test_paper_systems, test_study_files,
#: the hil part's test_docs_parameter_table_is_current)
ROOT_FILES = ["systems", "studies", "docs/parameters.md", "docs/hil.md"]
#: the modules with the 90 % target (issue 30 set it for every part); others are reported
TARGET = sorted({m for modules, _ in RUNS.values() for m in modules if "*" not in m}
                | {"master/algorithms/base.py", "master/algorithms/gauss_seidel.py",
                   "master/algorithms/jacobi.py"})

IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "*.fmu")


def mutmut_config(run: str, only: list[str] | None = None, tests: list[str] | None = None) -> dict:
    """The run's [tool.mutmut]; ``only`` narrows the mutated modules to those (``--modules``),
    ``tests`` the tests to those files of the part's folder (``--tests``)."""
    modules, own_tests = RUNS[run]
    tests = tests or own_tests
    return {
        "source_paths": ["wmr_cosim"],
        "only_mutate": [f"wmr_cosim/{m}" for m in (only or modules)],
        # folders: mutmut copies a file only into a folder that exists already
        "also_copy": sorted({n.split("/")[0] for n in ROOT_FILES}) + ["mutation_order.py"],
        "pytest_add_cli_args_test_selection": [f"tests/{p}" for p in tests],
        # slow tests (the whole paper closed loop) would dominate the run for few extra kills;
        # mutation_order runs each mutant's tests cheapest first (its docstring says why)
        "pytest_add_cli_args": ["-m", "not slow", "-p", "no:cacheprovider", "-p", "mutation_order",
                                *(f"--ignore={p}" for p in LEFT_OUT),
                                *(f"--mutation-skip-fixture={f}" for f in SKIP_FIXTURES)],
    }


def stage(run: str, ignore_tests: list[str], only: list[str] | None = None,
          tests: list[str] | None = None) -> Path:
    """A fresh tree for one run (without the test files matching ignore_tests); returns its folder."""
    tree = STAGE / run
    if busy(tree):
        sys.exit(f"{tree}: processes {busy(tree)} are working there; wait for them to end")
    if tree.exists():
        shutil.rmtree(tree)
    tree.mkdir(parents=True)
    shutil.copytree(ROOT / "wmr_cosim", tree / "wmr_cosim", ignore=IGNORE)
    for src, dst in PACKAGE_DIRS.items():
        shutil.copytree(ROOT / src, tree / "wmr_cosim" / dst, ignore=IGNORE)
    (tree / "tests").mkdir()
    for name in ("__init__.py", "conftest.py"):
        shutil.copy2(ROOT / "tests" / name, tree / "tests" / name)
    sub = RUNS[run][1][0].split("/")[0]   # the folder (its conftest and helpers) of the tests
    shutil.copytree(ROOT / "tests" / sub, tree / "tests" / sub,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.fmu", *ignore_tests))
    for name in ROOT_FILES:
        src, dst = ROOT / name, tree / name
        dst.parent.mkdir(parents=True, exist_ok=True)
        (shutil.copytree(src, dst, ignore=IGNORE) if src.is_dir() else shutil.copy2(src, dst))
    shutil.copy2(ROOT / "tools" / "mutation_order.py", tree / "mutation_order.py")
    pytest_cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]
    (tree / "pyproject.toml").write_text(tomli_w.dumps(
        {"tool": {"pytest": pytest_cfg, "mutmut": mutmut_config(run, only, tests)}}))
    return tree


def busy(tree: Path) -> list[int]:
    """The processes working in ``tree`` (their working folder inside it: a mutmut run of
    this part, started by anyone): staging or resuming there would pull the tree from under
    them. Linux (/proc); elsewhere nothing is found."""
    pids = []
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            cwd = Path(os.readlink(proc / "cwd"))
        except OSError:
            continue
        if cwd == tree or tree in cwd.parents:
            pids.append(int(proc.name))
    return pids


def refresh_tests(run: str, ignore_tests: list[str]) -> Path:
    """``--resume``: the run's tree as it is (its mutants and verdicts), with the current tests
    copied in; mutmut then reruns its stats for the new or changed tests and the mutants they
    reach. Refused if a mutated module changed since the tree was staged (the verdicts would
    be of other code)."""
    import filecmp

    tree = STAGE / run
    if not (tree / "mutants").is_dir():
        sys.exit(f"{tree}: no run to resume; run without --resume")
    if busy(tree):
        sys.exit(f"{tree}: processes {busy(tree)} are working there; wait for them to end")
    only = tomllib.loads((tree / "pyproject.toml").read_text())["tool"]["mutmut"]["only_mutate"]
    for pattern in only:
        staged, current = sorted(tree.glob(pattern)), sorted(ROOT.glob(pattern))
        if ([f.relative_to(tree) for f in staged] != [f.relative_to(ROOT) for f in current]
                or not all(filecmp.cmp(a, b, shallow=False) for a, b in zip(staged, current))):
            sys.exit(f"{tree}: {pattern} changed since the run was staged; run without --resume")
    sub = RUNS[run][1][0].split("/")[0]
    shutil.rmtree(tree / "tests" / sub)
    shutil.copytree(ROOT / "tests" / sub, tree / "tests" / sub,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.fmu", *ignore_tests))
    for name in ("__init__.py", "conftest.py"):
        shutil.copy2(ROOT / "tests" / name, tree / "tests" / name)
    return tree


def results(runs) -> dict[str, dict]:
    """Status counts per mutated file (checkout path), from mutmut's .meta files."""
    from mutmut.stats import status_by_exit_code

    out: dict[str, Counter] = {}
    survivors: dict[str, list[str]] = {}
    metas = [(run, m) for run in runs
             for m in sorted((STAGE / run / "mutants" / "wmr_cosim").rglob("*.py.meta"))]
    for run, meta in metas:
        rel = meta.relative_to(STAGE / run / "mutants" / "wmr_cosim").as_posix()[: -len(".meta")]
        try:
            data = json.loads(meta.read_text())
        except json.JSONDecodeError:   # a part still running (anyone's) is writing it now
            print(f"{meta}: being written, left out of this summary", file=sys.stderr)
            continue
        codes = data.get("exit_code_by_key", {})
        if not codes:
            continue
        out[rel] = Counter(status_by_exit_code[c] for c in codes.values())
        survivors[rel] = sorted(k for k, c in codes.items()
                                if status_by_exit_code[c] not in ("killed", "timeout", "segfault", "not checked"))
    return {"counts": out, "survivors": survivors}


def summary(res, seconds: dict[str, float]) -> str:
    lines = ["mutmut run, wall time: " + (", ".join(f"{r} {s / 60:.1f} min" for r, s in seconds.items())
                                          or "(no part has finished)"),
             "",
             "| module | killed | checked | total | % of checked | survived | other |",
             "|---|---|---|---|---|---|---|"]
    for rel, c in sorted(res["counts"].items(), key=lambda kv: (kv[0] not in TARGET, kv[0])):
        total = sum(c.values())
        # a part stopped before its end leaves mutants "not checked": the % is of those checked
        checked = total - c["not checked"]
        # a mutant that hangs the tests (timeout) or crashes their process (segfault: e.g. a
        # NULL component handed to an FMU's C function) is caught too: the suite does not pass
        killed = c["killed"] + c["timeout"] + c["segfault"]
        other = {k: v for k, v in c.items() if k not in ("killed", "timeout", "segfault", "survived") and v}
        mark = " (target)" if rel in TARGET else ""
        pct = f"{100.0 * killed / checked:.1f}" if checked else "-"
        lines.append(f"| {rel}{mark} | {killed} | {checked} | {total} | {pct} | "
                     f"{c['survived']} | {', '.join(f'{k}: {v}' for k, v in other.items()) or '-'} |")
    lines += ["", "Not killed (`mutmut show <name>` in build/mutation/<run>/ prints the diff):", ""]
    for rel, names in sorted(res["survivors"].items()):
        lines += [f"- {n}" for n in names]
    return "\n".join(lines) + "\n"


def _only_modules(ap, runs: list[str], modules: list[str]) -> list[str] | None:
    """``--modules``, checked against the one part it narrows (None: the part's own list)."""
    if not modules:
        return None
    if len(runs) != 1:
        ap.error("--modules narrows one part: name exactly one (e.g. master-data)")
    from fnmatch import fnmatch
    known = RUNS[runs[0]][0]
    for m in modules:
        if not any(fnmatch(m, k) for k in known):
            ap.error(f"--modules {m} is not a module of the {runs[0]} part ({', '.join(known)})")
    return modules


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-children", type=int, default=2,
                    help="parallel mutant workers (default 2)")
    ap.add_argument("--summary-only", action="store_true",
                    help="re-print the summary of the last run without running mutmut")
    ap.add_argument("--ignore-tests", action="append", default=[], metavar="GLOB",
                    help="leave out the test files matching GLOB (e.g. 'test_mutants_*.py', "
                         "for the score without the tests written for mutation testing)")
    ap.add_argument("--modules", action="append", default=[], metavar="PATH",
                    help="mutate only these of the part's modules (e.g. master/layout.py; "
                         "one part only): a shorter run, the same tests")
    ap.add_argument("--tests", action="append", default=[], metavar="PATH",
                    help="run only these test files (under tests/, e.g. master/test_mutants_stats.py; "
                         "one part only): a lower bound of the part's score, much faster")
    ap.add_argument("--resume", action="store_true",
                    help="rerun a part's tree with the current tests only (the mutated modules "
                         "unchanged): the mutants that new or changed tests reach")
    ap.add_argument("runs", nargs="*", help=f"which runs (default all: {', '.join(RUNS)})")
    args = ap.parse_args(argv)
    runs = args.runs or list(RUNS)
    if set(runs) - set(RUNS):
        ap.error(f"unknown run(s) {sorted(set(runs) - set(RUNS))}; known: {', '.join(RUNS)}")
    only = _only_modules(ap, runs, args.modules)
    if args.tests and len(runs) != 1:
        ap.error("--tests narrows one part: name exactly one")
    seconds: dict[str, float] = {}
    if not args.summary_only:
        for run in runs:
            if args.resume:
                tree = refresh_tests(run, args.ignore_tests)
                before = float((tree / "seconds.txt").read_text()) if (tree / "seconds.txt").is_file() else 0.0
            else:
                tree, before = stage(run, args.ignore_tests, only, args.tests or None), 0.0
            t0 = time.perf_counter()
            # mutmut reads [tool.mutmut] from the staged pyproject.toml in its working folder
            rc = subprocess.call([sys.executable, "-m", "mutmut", "run",
                                  "--max-children", str(args.max_children)], cwd=tree,
                                 env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"})
            # a resumed part's time adds to its first run's
            seconds[run] = before + time.perf_counter() - t0
            (tree / "seconds.txt").write_text(f"{seconds[run]:.1f}\n")
            if rc != 0:
                print(f"mutmut run ({run}) exited {rc}", file=sys.stderr)
                return rc
    # Every part run so far (each leaves its tree): parts run one at a time add up to one summary.
    done = [r for r in RUNS if (STAGE / r / "mutants").is_dir()]
    for r in done:
        if r not in seconds and (STAGE / r / "seconds.txt").is_file():
            seconds[r] = float((STAGE / r / "seconds.txt").read_text())
    text = summary(results(done), seconds)
    (STAGE / "summary.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
