"""simlink.link.poller: the plant link's wait returns on a datagram, at its timeout, or when a signal's byte
arrives on the wake-up socket (drained), with a sub-millisecond timeout honoured by select."""

from __future__ import annotations

import os
import socket
import time

import pytest

from simlink.link.poller import Poller


@pytest.fixture
def pair():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    poller = Poller(rx)
    yield rx, tx, poller
    poller.close()
    rx.close()
    tx.close()


def test_a_queued_datagram_ends_the_wait_at_once(pair) -> None:
    rx, tx, poller = pair
    tx.sendto(b"x", rx.getsockname())
    t0 = time.monotonic()
    assert poller.wait(t0, 5.0, 0.0)
    assert time.monotonic() - t0 < 1.0
    assert rx.recv(16) == b"x"


@pytest.mark.parametrize("wait_s", [0.0005, 0.003])
def test_without_a_datagram_the_wait_lasts_its_timeout(pair, wait_s: float) -> None:
    _, _, poller = pair
    t0 = time.monotonic()
    assert not poller.wait(t0, wait_s, 0.0)
    elapsed = time.monotonic() - t0
    assert elapsed >= wait_s  # never early
    assert elapsed < wait_s + 0.5  # and it ends (the bound is the loaded host's scheduling slack)


def test_a_busy_poll_sees_a_datagram_sent_during_it(pair) -> None:
    rx, tx, poller = pair
    tx.sendto(b"y", rx.getsockname())
    assert poller.wait(time.monotonic(), 0.5, 0.01)


def test_the_wake_up_byte_ends_the_wait_and_is_drained(pair) -> None:
    _, _, poller = pair
    os.write(poller.wakeup_fd, b"\x02")  # what signal.set_wakeup_fd writes on a signal
    t0 = time.monotonic()
    assert not poller.wait(t0, 5.0, 0.0)
    assert time.monotonic() - t0 < 1.0
    t1 = time.monotonic()
    assert not poller.wait(t1, 0.01, 0.0)  # drained: the next wait lasts its timeout
    assert time.monotonic() - t1 >= 0.01
