"""Gymnasium environments (registered on ``import amigo_env``)."""

from __future__ import annotations


def register_envs() -> None:
    """Register every amigo_env environment id with Gymnasium."""
