"""What C libraries print: MuJoCo's compiler and attach warnings, PyBullet's banner, usd-core's errors."""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile


@contextlib.contextmanager
def captured_fd(fd: int):
    """Capture what C libraries print on file descriptor ``fd`` (MuJoCo's compiler warnings go to 2, PyBullet's
    banner to 1); ``buf["text"]`` holds it once the block ends."""
    buf = {"text": ""}
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    saved = os.dup(fd)
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), fd)
        try:
            yield buf
        finally:
            os.dup2(saved, fd)
            os.close(saved)
            tmp.seek(0)
            buf["text"] = tmp.read().decode(errors="replace")


def captured_stderr():
    return captured_fd(2)


def _drop(message: str) -> None:
    """MuJoCo warning handler: the text is dropped (what matters reaches Python as a warning or a counter)."""


def no_mujoco_log() -> None:
    """Keep MuJoCo from writing ``MUJOCO_LOG.TXT`` into the working directory, as its default warning
    handler does, and from printing the warning: a handler that drops the text. Attach conflicts
    still reach Python as ``warnings`` (a scene's notes); simulation warnings stay in ``data.warning``
    (the stability checks read those counts)."""
    import mujoco

    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_drop)
