import atexit
import os
import sys

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

# Interpreter teardown, after the last test. A CI run once printed "277 passed", then the interpreter died with
# SIGSEGV while tearing down (make: Error 139), so a run whose every test passed failed. The crash was not
# reproduced here (the suite's runs on this machine exit 0). The suite's process holds native state that Python
# frees in no set order at finalisation: dm-control's OpenGL contexts and render threads, ray's driver, numba's
# thread pool, torch's threads. The handler below is registered when pytest configures, before any of those are
# imported, so it runs after their own atexit handlers (atexit runs last-registered first): ray's shutdown and
# dm-control's context frees still run, under the fault handler (`make test` sets PYTHONFAULTHANDLER, which prints
# every thread's stack on a crash). It then ends the process with pytest's exit status, skipping the module
# teardown that follows atexit and the handlers registered before it (at configure only the standard library's
# logging.shutdown, whose stream and file handlers flush every record anyway).
_EXIT_STATUS: list[int] = []


def pytest_configure(config):
    # every process that runs tests: the controlling one, and each pytest-xdist worker (`make test` runs two), whose
    # interpreter holds the same native state once its tests are done
    atexit.register(_exit_with_pytest_status)


def pytest_collection_modifyitems(config, items):
    # `make test` runs the suite on two pytest-xdist workers (`--dist loadgroup`), which take the tests in this order,
    # one or two queued ahead. The `slow`-marked tests (over ~15 s each on 2 CPUs) go first, so the run does not end
    # with one worker on a long test while the other has nothing left. The `ray`-marked tests each start a local
    # Ray instance sized to the machine (2 CPUs here) and time out under load (two once hit the 300-s timeout
    # beside a training run): as one xdist group they run one after the other on one worker, beside at most one
    # other test.
    for item in items:
        if item.get_closest_marker("ray") is not None:
            item.add_marker(pytest.mark.xdist_group("ray"))
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)  # stable: else in collection order


@pytest.fixture(autouse=True)
def _same_start():
    # Each test starts on one torch thread with the global random generators (torch, numpy, random) seeded, whichever
    # worker runs it and whatever ran there before (xdist's order changes from run to run; a test may set more
    # threads, e.g. a trainer's `threads`): its numbers do not depend on the order, and two workers fill two cores.
    import random

    import numpy as np
    import torch

    torch.set_num_threads(1)
    torch.manual_seed(0)
    np.random.seed(0)
    random.seed(0)


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS[:] = [int(exitstatus)]


def _exit_with_pytest_status():
    if not _EXIT_STATUS:  # pytest did not get to the end of a session: let the interpreter exit as it would
        return
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(_EXIT_STATUS[0])
