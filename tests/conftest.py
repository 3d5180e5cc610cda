"""Strict numerics for every test: float64 and no implicit rank promotion; one on-disk
compile cache (`wmrjax._infra.compile_cache`) for every test process of a checkout; and
`--compile-times`, a report of the seconds JAX spent tracing, lowering and compiling."""

import os

import jax
import pytest

from wmrjax._infra.compile_cache import enable_compile_cache

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")


def pytest_configure(config):
    """Keep compiled programs in .pytest_cache/d/jax-compile (`pytest --cache-clear`
    empties it), or in $WMRJAX_CACHE_DIR where that is set: a program that another test,
    another xdist worker or the plain run before the slow one compiled is loaded, not
    compiled again. The variable is exported, so a command line that turns its cache on,
    run in-process or in a subprocess, uses this directory too: no test reads or fills
    the user's ~/.cache/wmrjax, and a fresh clone starts cold, as a newcomer's does."""
    if "WMRJAX_CACHE_DIR" not in os.environ:
        if getattr(config, "cache", None) is None:  # -p no:cacheprovider: no cache
            return
        os.environ["WMRJAX_CACHE_DIR"] = str(config.cache.mkdir("jax-compile"))
    enable_compile_cache(os.environ["WMRJAX_CACHE_DIR"])


_COMPILE_EVENTS = {  # jax.monitoring's duration events: what JAX does before a program runs
    "/jax/core/compile/jaxpr_trace_duration": "trace",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
    "/jax/core/compile/backend_compile_duration": "XLA compile",
}
_compiling = dict.fromkeys(_COMPILE_EVENTS.values(), 0.0)  # s, of the test running here now
_test_seconds = {}  # nodeid -> s of its setup, call and teardown (where the report is made)
_compile_rows = []  # (nodeid, {stage: s}) of each test reported


def pytest_addoption(parser):
    parser.addoption(
        "--compile-times",
        action="store_true",
        help="report the seconds that the tests spent tracing, lowering and compiling JAX "
        "programs in their own processes (not in the subprocesses they start): in all, "
        "and for the ten tests that spent most",
    )


def _count_compile(event, seconds, **_):
    if event in _COMPILE_EVENTS:
        _compiling[_COMPILE_EVENTS[event]] += seconds


def pytest_sessionstart(session):
    if session.config.getoption("--compile-times"):
        jax.monitoring.register_event_duration_secs_listener(_count_compile)


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    for stage in _compiling:
        _compiling[stage] = 0.0


@pytest.hookimpl(trylast=True)
def pytest_runtest_teardown(item):
    if item.config.getoption("--compile-times"):
        item.user_properties.append(("compiling", dict(_compiling)))


def pytest_runtest_logreport(report):
    """Where the reports arrive (xdist's controller too): each test's time and its JAX
    stages' seconds."""
    _test_seconds[report.nodeid] = _test_seconds.get(report.nodeid, 0.0) + report.duration
    stages = dict(report.user_properties).get("compiling")
    if report.when == "teardown" and stages is not None:
        _compile_rows.append((report.nodeid, stages))


def pytest_terminal_summary(terminalreporter, config):
    tests = sum(_test_seconds.values())
    if not config.getoption("--compile-times") or not _compile_rows or tests <= 0:
        return
    write = terminalreporter.write_line
    totals = {stage: sum(row[stage] for _, row in _compile_rows) for stage in _compiling}
    spent = sum(totals.values())
    stages = ", ".join(f"{stage} {s:.0f} s" for stage, s in totals.items())
    write(
        f"JAX before running, in the tests' own processes: {spent:.0f} s of the tests' "
        f"{tests:.0f} s ({spent / tests:.0%}): {stages}"
    )
    spending = [row for row in _compile_rows if sum(row[1].values()) > 0]
    for nodeid, row in sorted(spending, key=lambda r: -sum(r[1].values()))[:10]:
        write(f"{sum(row.values()):8.1f} s of {_test_seconds[nodeid]:6.1f} s  {nodeid}")
