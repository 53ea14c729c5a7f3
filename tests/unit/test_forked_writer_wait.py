"""sitl_common.logwriter.ForkedWriter: a forked child waited for with its pidfd, and by polling its pid where the
kernel (or valgrind's emulation of it) has no pidfd_open."""

from __future__ import annotations

import os
import subprocess

import pytest

from sitl_common.logwriter import ForkedWriter


def _child(code: int, *, read_fd: int, write_fd: int) -> int:
    pid = os.fork()
    if pid == 0:  # the child: exits with ``code`` once the parent has closed the pipe's write end
        os.close(write_fd)
        os.read(read_fd, 1)
        os._exit(code)
    return pid


@pytest.mark.parametrize("pidfd", [True, False])
def test_a_forked_writer_is_waited_for_with_or_without_pidfd_open(pidfd: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    if not pidfd:
        def refused(pid: int) -> int:
            raise OSError(38, "Function not implemented")
        monkeypatch.setattr(os, "pidfd_open", refused)
    r, w = os.pipe()
    pid = _child(3, read_fd=r, write_fd=w)
    writer = ForkedWriter(pid)
    try:
        with pytest.raises(subprocess.TimeoutExpired):
            writer.wait(timeout=0.05)  # still held by the pipe
        assert writer.poll() is None
    finally:
        os.close(w)  # the child's read returns: it exits
        os.close(r)
    assert writer.wait(timeout=30.0) == 3 and writer.poll() == 3
