from __future__ import annotations

import math

import pytest
from pydantic import TypeAdapter, ValidationError

from simlink.disturbance import Component, Disturbance, HalfSine, OneMinusCosine, Pulse, Sinusoid


def test_shapes_inside_and_outside_their_window() -> None:
    d = Disturbance((
        Pulse(channel="z", start_s=5.0, end_s=7.0, amplitude=3.0),
        HalfSine(channel="yaw", start_s=5.0, end_s=7.0, amplitude=3.0),
        OneMinusCosine(channel="x", start_s=1.0, end_s=3.0, amplitude=2.0),
        Sinusoid(channel="y", start_s=0.0, end_s=10.0, amplitude=1.0, frequency_hz=0.5),
    ))
    assert d(4.999) == pytest.approx((0.0, math.sin(2 * math.pi * 0.5 * 4.999), 0.0, 0.0, 0.0, 0.0))
    at6 = d(6.0)
    assert at6[2] == 3.0
    assert at6[5] == pytest.approx(3.0)  # 3 sin(pi (6 - 5) / 2): the stated peak
    assert d(5.5)[5] == pytest.approx(3.0 * math.sin(math.pi * 0.25))
    assert d(2.0)[0] == pytest.approx(2.0)  # 1 - cosine peaks mid-window
    assert d(1.0)[0] == pytest.approx(0.0)
    assert d(7.0)[2] == 0.0 and d(7.0)[5] == 0.0  # end of the window is exclusive
    assert d(20.0) == (0.0,) * 6
    assert d.active_between(6.9, 7.1) and not d.active_between(10.0, 11.0)


def test_components_on_one_channel_add_up() -> None:
    d = Disturbance((Pulse(channel="z", start_s=0.0, end_s=2.0, amplitude=1.0),
                     Pulse(channel="z", start_s=1.0, end_s=3.0, amplitude=0.5)))
    assert d(0.5)[2] == 1.0 and d(1.5)[2] == 1.5 and d(2.5)[2] == 0.5


def test_validation_names_the_problem() -> None:
    adapter = TypeAdapter(Component)
    with pytest.raises(ValidationError, match="end_s"):
        adapter.validate_python({"kind": "pulse", "channel": "z", "start_s": 5.0, "end_s": 4.0, "amplitude": 1.0})
    with pytest.raises(ValidationError, match="channel"):
        adapter.validate_python({"kind": "pulse", "channel": "w", "start_s": 0.0, "end_s": 1.0, "amplitude": 1.0})
    with pytest.raises(ValidationError, match="does not match any of the expected tags"):
        adapter.validate_python({"kind": "dryden", "channel": "z", "start_s": 0.0, "end_s": 1.0, "amplitude": 1.0})
