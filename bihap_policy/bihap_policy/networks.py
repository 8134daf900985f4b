"""Actor and critic MLPs: 68 inputs (72 with the goal-relative quaternion), 3 hidden ReLU layers
of 256, 20 tanh outputs (5 layers)."""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


def mlp(sizes: Sequence[int]) -> nn.Sequential:
    """Linear layers with ReLU between them (none after the last)."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Deterministic policy: normalised input (68) -> actions in [-1, 1] (20)."""

    def __init__(self, n_in: int = 68, n_out: int = 20, hidden: Sequence[int] = (256, 256, 256)) -> None:
        super().__init__()
        self.net = mlp([n_in, *hidden, n_out])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(x))


class Critic(nn.Module):
    """Q(s, g, a): normalised input (68) + action (20) -> scalar."""

    def __init__(self, n_in: int = 68, n_act: int = 20, hidden: Sequence[int] = (256, 256, 256)) -> None:
        super().__init__()
        self.net = mlp([n_in + n_act, *hidden, 1])

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        h = self.net[:-1](torch.cat([x, a], dim=-1))
        # The Q output layer always runs in float32, also under bfloat16 autocast: Q values
        # reach -100 and bfloat16's 8-bit mantissa would round them by up to 0.25.
        with torch.autocast("cpu", enabled=False):
            return self.net[-1](h.float()).squeeze(-1)
