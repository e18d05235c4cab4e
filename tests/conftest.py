"""Test-suite settings.

The one-line compile notice (``ehservo.cli._common.compiling_notice``) depends on whether
numba's cache is warm, i.e. on which tests ran before; the tests that check a command's stderr
line by line would then pass or fail with the order. It is off for the whole suite (set here,
before any test starts a subprocess, which inherits it) and on in the test of the notice itself.
"""

import os

os.environ["EHSERVO_COMPILE_NOTICE"] = "0"


import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

# the export tests' helpers (tests/export_support.py) import by name
sys.path.insert(0, str(Path(__file__).parent))


@pytest.fixture(scope="session")
def probe_lib(tmp_path_factory):
    """The exported kernels' C compiled once per session (tests/export_support.py)."""
    from export_support import build_probe

    return build_probe(tmp_path_factory.mktemp("probe"))


# the browser of tests/test_interactive_browser.py (pytest-playwright): Debian's chromium, which
# .ci/run installs (playwright does not download a browser of its own here); nothing it would
# fetch by itself (updates, sync, field trials) is started
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="session")
def browser_type_launch_args(browser_type_launch_args):
    return {**browser_type_launch_args, "executable_path": CHROMIUM, "args": CHROMIUM_ARGS}
