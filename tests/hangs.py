"""The hang guard of the tests that plant FIFOs: a command that waits on one fails the test in
seconds instead of hanging the suite."""

import contextlib
import signal
import threading

WAIT = 20
"""Seconds: far more than any planted-file case takes; a command past it is hung."""


class Hung(BaseException):
    """A command still waiting after its deadline (a BaseException: nothing swallows it)."""


@contextlib.contextmanager
def deadline(seconds: int = WAIT):
    """``Hung`` in the main thread once ``seconds`` have passed, and again every second until
    the block is left: a SIGALRM sent to the main thread itself (a process-wide alarm may land
    in one of torch's or Ray's threads and leave a main thread blocked in ``open`` on a FIFO
    waiting for ever; and code unwinding from the first ``Hung`` may block on the FIFO again)."""

    def hung(signum, frame):
        raise Hung(f"the command waited more than {seconds} s")

    previous = signal.signal(signal.SIGALRM, hung)
    main_thread = threading.main_thread().ident
    assert main_thread is not None
    stop = threading.Event()

    def alarm():
        wait = seconds
        while not stop.wait(wait):
            signal.pthread_kill(main_thread, signal.SIGALRM)
            wait = 1

    timer = threading.Thread(target=alarm, daemon=True)
    timer.start()
    try:
        yield
    finally:
        stop.set()
        timer.join()
        signal.signal(signal.SIGALRM, previous)
