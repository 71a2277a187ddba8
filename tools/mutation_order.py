"""pytest plugin for the `make mutation` runs (tools/mutation.py copies it into each staged tree).

``--mutation-skip-fixture NAME`` leaves out the tests that use fixture NAME: the few whose
module-scoped set-up (the 20 s closed loops of every controller) costs more than the rest of a
mutant's tests together; tools/mutation.py says which and why.

A mutant's tests run cheapest first, so mutmut's ``-x`` stops at the first, cheapest failure.

mutmut passes a mutant's tests as a set, in no useful order; a closed-loop test that happens to
come first costs seconds even when a millisecond test would have failed too. A test's cost is
its call duration in mutmut's stats run (mutmut-stats.json in the working folder, the mutants/
tree) plus the set-up of the module- or session-scoped fixtures it needs: the first run (the
stats run) records every test's set-up time in mutation-setup.json, and a shared fixture costs
the longest set-up among the tests that use it (the first of them paid it). Only the order
changes: the same tests run, so every verdict is the same.
"""
from __future__ import annotations

import json
from pathlib import Path

STATS = Path("mutmut-stats.json")
SETUP = Path("mutation-setup.json")
_setup_seen: dict[str, float] = {}


def _shared_fixtures(item) -> list[str]:
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return []
    return [name for name, defs in info.name2fixturedefs.items()
            if defs and defs[-1].scope != "function"]


def pytest_addoption(parser):
    parser.addoption("--mutation-skip-fixture", action="append", default=[], metavar="NAME",
                     help="deselect the tests that use this fixture (make mutation)")


def pytest_runtest_logreport(report):
    if report.when == "setup":
        _setup_seen[report.nodeid] = report.duration


def pytest_sessionfinish(session, exitstatus):
    if not SETUP.exists() and _setup_seen:
        SETUP.write_text(json.dumps(_setup_seen))


def pytest_collection_modifyitems(session, config, items):
    skip = set(config.getoption("mutation_skip_fixture"))
    if skip:
        left_out = [item for item in items if skip & set(getattr(item, "fixturenames", ()))]
        if left_out:
            config.hook.pytest_deselected(items=left_out)
            items[:] = [item for item in items if item not in left_out]
    if not (STATS.is_file() and SETUP.is_file()):
        return  # the stats run itself: nothing known yet
    call = json.loads(STATS.read_text()).get("duration_by_test", {})
    setup = json.loads(SETUP.read_text())
    fixture_cost: dict[str, float] = {}
    for item in items:
        for name in _shared_fixtures(item):
            fixture_cost[name] = max(fixture_cost.get(name, 0.0), setup.get(item.nodeid, 0.0))
    items.sort(key=lambda item: call.get(item.nodeid, 0.0)
               + sum(fixture_cost[n] for n in _shared_fixtures(item)))
