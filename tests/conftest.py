"""Test-suite settings.

The one-line compile notice (``ehservo.cli._common.compiling_notice``) depends on whether
numba's cache is warm, i.e. on which tests ran before; the tests that check a command's stderr
line by line would then pass or fail with the order. It is off for the whole suite (set here,
before any test starts a subprocess, which inherits it) and on in the test of the notice itself.
"""

import os

os.environ["EHSERVO_COMPILE_NOTICE"] = "0"
