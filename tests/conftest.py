import atexit
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

# Interpreter teardown, after the last test. At stop 32 CI printed "277 passed", then the interpreter died with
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
    if not hasattr(config, "workerinput"):  # the controlling process only
        atexit.register(_exit_with_pytest_status)


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS[:] = [int(exitstatus)]


def _exit_with_pytest_status():
    if not _EXIT_STATUS:  # pytest did not get to the end of a session: let the interpreter exit as it would
        return
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(_EXIT_STATUS[0])
