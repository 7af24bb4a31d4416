"""The scene animator (app/animator.py): smooth while samples come, silent when idle."""

from __future__ import annotations

import time
from types import SimpleNamespace

import pytest
import viser

from app.animator import SCENE_RATE_HZ, Animator
from app.glove_scene import GloveScene
from glove.device import N_ACTUATORS, Observation
from glove.params import default_params


def _obs(stroke_m: float) -> Observation:
    return Observation(time_s=0.0, position=(stroke_m,) * (N_ACTUATORS - 1) + (0.2,),
                       force=(0.0,) * N_ACTUATORS, speed=(0.0,) * N_ACTUATORS,
                       fingertip_force_n=(0.0, 0.0))


@pytest.fixture
def animator():
    params = default_params()
    server = viser.ViserServer(host="127.0.0.1", port=8390, verbose=False)
    view = SimpleNamespace(scene=GloveScene(server.scene, params, server.atomic))
    a = Animator(params, lambda: [view])
    a.start()
    yield a
    a.close()
    server.stop()


def test_the_scene_moves_while_samples_come_and_rests_when_they_stop(animator):
    for i in range(5):        # half a second of samples at the control rate
        animator.push_pose(_obs(0.001 * i), None)
        time.sleep(0.1)
    during = animator.frames_sent
    assert during >= 0.5 * SCENE_RATE_HZ * 0.5   # interpolated between samples, not 1:1
    time.sleep(1.5)           # the last sample is a second old: the pose has settled
    settled = animator.frames_sent
    time.sleep(1.0)
    assert animator.frames_sent == settled, "an idle scene is redrawn"
    animator.refresh()        # a scene given back (replay ended) is drawn once
    time.sleep(0.3)
    assert animator.frames_sent == settled + 1
