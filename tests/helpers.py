"""Small helpers for tests (importable as ``helpers`` from any test module)."""
import time


def wait_for(cond, timeout=5.0, interval=0.02):
    """Poll ``cond()`` until it is truthy; return whether it became so within ``timeout`` seconds."""
    end = time.time() + timeout
    while time.time() < end:
        if cond():
            return True
        time.sleep(interval)
    return bool(cond())
