"""Per-pair limits: the peak resident memory of a pair, and its interruption past --timeout-per-pair or
--max-memory, so that one runaway pair is stored as failed and the run goes on."""

from __future__ import annotations

import os
import signal
import threading

PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def rss_mb() -> float:
    """This process's resident memory in MB (its peak where /proc is missing)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * PAGE / 2**20
    except OSError:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class PairLimitExceeded(BaseException):
    """A pair ran past --timeout-per-pair or --max-memory (a BaseException, so that no library's
    `except Exception` retry loop swallows it)."""


class PeakRSS:
    """Highest resident memory of this process while the block runs (sampled every 5 ms), and the
    per-pair limits: past `timeout_s` seconds or `max_mb` megabytes the block is interrupted.

    The interruption is a signal to the main thread, so it lands between Python operations (a long
    call into compiled code finishes first); elsewhere than the main thread the limits are not applied.
    Past the time limit the signal repeats every REPEAT_S seconds until the block ends, so that an
    interruption swallowed on the way (a finaliser, a library's callback) is raised again.
    """

    REPEAT_S = 0.05

    def __init__(self, timeout_s: float | None = None, max_mb: float | None = None):
        self.timeout_s, self.max_mb = timeout_s, max_mb
        self.reason = None

    def __enter__(self):
        self.start = self.peak = rss_mb()
        self._armed = threading.current_thread() is threading.main_thread() and (self.timeout_s or self.max_mb)
        self._main = threading.main_thread().ident
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        if self._armed:
            self._old = signal.signal(signal.SIGUSR1, self._interrupt)
            self._old_alarm = signal.signal(signal.SIGALRM, self._on_alarm)
        try:  # a limit passed before the block starts raises here, where no __exit__ would disarm it
            self._thread.start()
            if self._armed and self.timeout_s:
                signal.setitimer(signal.ITIMER_REAL, self.timeout_s, self.REPEAT_S)
            return self
        except BaseException:
            self.__exit__(None, None, None)
            raise

    def _on_alarm(self, *_):
        self.reason = f"exceeded the time limit of {self.timeout_s:g} s per pair (--timeout-per-pair)"
        raise PairLimitExceeded(self.reason)

    def _interrupt(self, *_):
        raise PairLimitExceeded(self.reason)

    def _poll(self):
        while not self._stop.wait(0.005):
            self.peak = max(self.peak, rss_mb())
            if self._armed and self.max_mb and self.peak > self.max_mb and self.reason is None:
                self.reason = (f"exceeded the memory limit of {self.max_mb:g} MB per pair (--max-memory; "
                               f"resident {self.peak:.0f} MB)")
                signal.pthread_kill(self._main, signal.SIGUSR1)

    def __exit__(self, *exc):
        try:  # an interruption may still land here; the handlers are restored whatever happens
            if self._armed:
                signal.setitimer(signal.ITIMER_REAL, 0)  # first: no repeat may land after the block
            self._stop.set()
            if self._thread.is_alive():
                self._thread.join()
        finally:
            if self._armed:
                signal.signal(signal.SIGUSR1, self._old)
                signal.signal(signal.SIGALRM, self._old_alarm)
            self.peak = max(self.peak, rss_mb())
