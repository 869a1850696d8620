"""`serve`'s keeper of its local worker process: starts it, and starts it again when it exits."""

from __future__ import annotations

import logging
import subprocess
import threading
import time
from collections.abc import Callable, Sequence

log = logging.getLogger("lesionmap.serve")

# Restart delays double while the worker keeps dying young, so that a worker that cannot start (a bad
# setting, a full disk) is not respawned in a tight loop; one that ran a while restarts at once.
MIN_BACKOFF_S = 1.0
MAX_BACKOFF_S = 30.0
HEALTHY_AFTER_S = 60.0
POLL_S = 0.5


class Supervisor:
    def __init__(self, argv: Sequence[str], *, min_backoff: float = MIN_BACKOFF_S,
                 max_backoff: float = MAX_BACKOFF_S, healthy_after: float = HEALTHY_AFTER_S,
                 poll: float = POLL_S, popen: Callable[..., subprocess.Popen] = subprocess.Popen) -> None:
        self.argv = list(argv)
        self.min_backoff, self.max_backoff, self.healthy_after, self.poll = min_backoff, max_backoff, healthy_after, poll
        self._popen = popen
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._proc: subprocess.Popen | None = None
        self.starts = 0
        self.exit_codes: list[int] = []
        self.delays: list[float] = []  # each restart's back-off, for the log and for tests
        # The worker is spawned from this thread and it lives until stop(): a child's PR_SET_PDEATHSIG
        # fires when the thread that forked it ends, not only when the process does.
        self._thread = threading.Thread(target=self._run, name="lesionmap-supervisor", daemon=True)

    @property
    def pid(self) -> int | None:
        proc = self._proc
        return proc.pid if proc is not None and proc.poll() is None else None

    def start(self) -> Supervisor:
        self._thread.start()
        return self

    def _spawn(self) -> subprocess.Popen | None:
        with self._lock:
            if self._stop.is_set():
                return None
            self._proc = self._popen(self.argv)
            self.starts += 1
            return self._proc

    def _run(self) -> None:
        backoff = self.min_backoff
        while True:
            try:
                proc = self._spawn()
            except OSError:
                log.exception("could not start the worker; trying again in %.0f s", backoff)
                proc = None
            if proc is None and self._stop.is_set():
                return
            started = time.monotonic()
            while proc is not None and proc.poll() is None:
                if self._stop.wait(self.poll):
                    return
            if proc is not None:
                self.exit_codes.append(proc.returncode)
                if time.monotonic() - started >= self.healthy_after:
                    backoff = self.min_backoff
                log.warning("the worker (pid %s) exited with status %s; starting it again in %.0f s",
                            proc.pid, proc.returncode, backoff)
            self.delays.append(backoff)
            if self._stop.wait(backoff):
                return
            backoff = min(backoff * 2, self.max_backoff)

    def stop(self, timeout: float = 10.0) -> None:
        with self._lock:
            self._stop.set()
            proc = self._proc
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self._thread.join(timeout=timeout)
