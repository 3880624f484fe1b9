"""amigo_env: ARIA mobile robots as easy to program as a Gymnasium environment."""

from __future__ import annotations

from amigo_env.envs import register_envs
from amigo_env.errors import (
    AmigoError,
    BackendClosed,
    ConfigError,
    ConnectionFailed,
    ConnectionLost,
    NotAvailableError,
    ProtocolError,
    UnknownBackendError,
)
from amigo_env.models import AMIGO_SH, MODELS, P3DX_SH, RobotModel, get_model
from amigo_env.robot import Robot
from amigo_env.state import Pose, RobotState

__version__ = "0.1.0"

register_envs()

__all__ = [
    "AMIGO_SH",
    "MODELS",
    "P3DX_SH",
    "AmigoError",
    "BackendClosed",
    "ConfigError",
    "ConnectionFailed",
    "ConnectionLost",
    "NotAvailableError",
    "Pose",
    "ProtocolError",
    "Robot",
    "RobotModel",
    "RobotState",
    "UnknownBackendError",
    "get_model",
]
