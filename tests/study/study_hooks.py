"""Derived-output hooks for the study tests: a slow case, and a case that kills its worker.

The workers import this module by name (``study_hooks:slow``): the tests put this folder on
the path of the processes they start.
"""

import os
import signal
import time

#: The drive amplitude [V] of the case that kills its worker.
POISON_AMPLITUDE = 123.0


def slow(case):
    """Sleep (``FRICTIONSTAGE_TEST_SLOW`` seconds, default 0.1) so a test can act mid-study."""
    time.sleep(float(os.environ.get("FRICTIONSTAGE_TEST_SLOW", "0.1")))
    return 0.0


def kill_poisoned(case):
    """SIGKILL the worker when the case's amplitude is :data:`POISON_AMPLITUDE`."""
    if case.problem.drive.amplitudes[0] == POISON_AMPLITUDE:
        os.kill(os.getpid(), signal.SIGKILL)
    return 0.0
