"""Bi-Hap simulation: the Shadow Dexterous Hand rotating a cube about z (MuJoCo).

Importing this package registers the Gymnasium environment ``BiHap/RotateZ-v0``.
"""
from __future__ import annotations

ENV_ID = "BiHap/RotateZ-v0"
ENV_VERSION = 0


def register_envs() -> None:
    """Register ``BiHap/RotateZ-v0`` with Gymnasium (idempotent)."""
    import gymnasium  # noqa: PLC0415 - lazy: gymnasium registers every environment

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="bihap_sim.env:BiHapRotateZEnv",
            max_episode_steps=100,
        )


try:  # registration is cheap; skip silently where gymnasium is absent (docs builds)
    register_envs()
except ImportError:  # pragma: no cover
    pass
