"""Notebook runs (``pytest --nbmake notebooks``): bound the wait for the kernel's heartbeat thread,
and keep compiled Monte-Carlo kernels in a temporary cache folder.

jupyter_client's ``HBChannel.stop`` joins its heartbeat thread without a timeout.  When the
kernel shuts down while that thread is still awaiting its heartbeat socket, the join never
returns. The pytest worker then hangs after the notebook has already passed. This was seen
under load with jupyter_client 8.10 / pyzmq 27.3: the last cell had run and the worker sat in
``HBChannel.stop`` for over 20 minutes. The thread is a daemon and holds nothing the run still
needs, so after a bounded join a thread that is still alive is left to the interpreter's exit.
Its socket is left too, because closing a zmq socket from another thread is unsafe.
"""

import os
import shutil
import tempfile

from jupyter_client.channels import HBChannel

# compiled kernels of the notebooks go to a cache folder of this session, never the user's
_KERNEL_CACHE = tempfile.mkdtemp(prefix="stickslip-test-kernels-")
os.environ["STICKSLIP_CACHE_DIR"] = _KERNEL_CACHE
os.environ.pop("STICKSLIP_NO_CACHE", None)


def pytest_sessionfinish(session, exitstatus):
    shutil.rmtree(_KERNEL_CACHE, ignore_errors=True)


#: s; the heartbeat waits at most ``time_to_dead`` (1-3 s) between checks of its exit flag,
#: so a thread that can exit does so well within this
HEARTBEAT_JOIN_TIMEOUT = 10.0


def _stop_with_bounded_join(self):
    self._running = False
    self._exit.set()
    self.join(HEARTBEAT_JOIN_TIMEOUT)
    if not self.is_alive():
        self.close()


HBChannel.stop = _stop_with_bounded_join
