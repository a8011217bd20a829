"""Suite-wide settings.

With ``PIXELPATH_NO_SKIP=1`` (set by ``.ci/run``) a skipped test or module is a failure: CI installs
every optional dependency, Chromium and the middleware, so a skip there means something that should
have been tested was not.
"""

from __future__ import annotations

import os
from collections.abc import Generator

import pytest

NO_SKIP = os.environ.get("PIXELPATH_NO_SKIP") == "1"


def _fail_skip(report: pytest.TestReport | pytest.CollectReport) -> None:
    if NO_SKIP and report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[-1] if isinstance(report.longrepr, tuple) else report.longrepr
        report.outcome = "failed"
        report.longrepr = f"skipped with PIXELPATH_NO_SKIP=1 (CI must run it): {reason}"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Generator[None]:
    outcome = yield
    _fail_skip(outcome.get_result())


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector: pytest.Collector) -> Generator[None]:
    outcome = yield
    _fail_skip(outcome.get_result())
