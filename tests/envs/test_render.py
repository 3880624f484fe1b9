"""Rendering: headless rgb_array frames, the human window (dummy video driver), layers."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import amigo_env  # noqa: F401  (registers the environments)


def drive(env, steps: int) -> None:
    for _ in range(steps):
        env.step(np.array([0.3, 0.4]))


@pytest.mark.parametrize("env_id", ["amigo_env/Wander-v0", "amigo_env/GoalNav-v0"])
def test_rgb_array_frames_follow_the_robot(env_id: str) -> None:
    env = gymnasium.make(env_id, render_mode="rgb_array", render_size=300)
    try:
        env.reset(seed=2)
        first = env.render()
        assert first.shape == (300, 300, 3) and first.dtype == np.uint8
        drive(env, 15)
        second = env.render()
        changed = np.any(first != second, axis=2)
        assert changed.sum() > 200  # robot, cones and path moved
        # The walls are drawn in dark pixels.
        assert (first.sum(axis=2) < 150).sum() > 500
    finally:
        env.close()


def test_render_layers_are_drawn() -> None:
    env = gymnasium.make("amigo_env/Wander-v0", render_mode="rgb_array", render_size=200)
    try:
        env.reset(seed=0)
        plain = env.render()
        calls = []

        def layer(surface, view) -> None:
            calls.append(view.scale)
            surface.fill((0, 255, 0), (0, 190, 10, 10))

        env.unwrapped.render_layers.append(layer)
        marked = env.render()
        assert calls and calls[0] > 0
        assert tuple(marked[195, 5]) == (0, 255, 0)
        assert tuple(plain[195, 5]) != (0, 255, 0)
    finally:
        env.close()


def test_human_mode_opens_a_window(monkeypatch) -> None:
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = gymnasium.make("amigo_env/Wander-v0", render_mode="human", render_size=200)
    try:
        env.reset(seed=0)
        drive(env, 3)
        assert env.render() is None
        import pygame

        assert pygame.display.get_surface().get_size() == (200, 200)
    finally:
        env.close()
    import pygame

    assert not pygame.display.get_init()


def test_render_without_mode_warns() -> None:
    env = gymnasium.make("amigo_env/Wander-v0")
    try:
        env.reset(seed=0)
        with pytest.warns(UserWarning, match="render_mode"):
            assert env.unwrapped.render() is None
    finally:
        env.close()
