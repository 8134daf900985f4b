"""Inference-only policy: actor weights + input pipeline, loaded from a checkpoint file.

Three kinds of file load: a shipped ``policy.pt`` (ours or an exported library actor), one of our
training checkpoints (``*.pt`` with ``agent``) and a library learner's SB3 ``.zip``
(``scripts/train_sb3.py``; read by :mod:`bihap_policy.sb3_actor` with torch alone).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from bihap_policy.features import InputPipeline
from bihap_policy.networks import Actor
from bihap_policy.sb3_actor import SB3_ACTOR_FORMAT, DictFlattenInputs, SB3ActorError, is_sb3_zip, read_sb3_zip

#: The shipped, trained policy (see its metadata.json).
SHIPPED_POLICY = Path(__file__).resolve().parent / "data" / "rotate_z" / "policy.pt"


class PolicyLoadError(RuntimeError):
    """A checkpoint file is missing, unreadable or not a Bi-Hap policy."""


class Inputs(Protocol):
    """Raw (obs 61, goal 7) -> the actor's float32 input (..., size)."""

    size: int

    def __call__(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray: ...

    def load_state_dict(self, d: dict) -> None: ...


@dataclass
class Policy:
    """Deterministic actor for raw (obs 61, goal 7) inputs.

    Attributes:
        actor: the actor network (eval mode).
        inputs: the input pipeline the trainer used: our normaliser (:class:`InputPipeline`) or,
            for a library learner's actor, SB3's flattened dict observation (:class:`DictFlattenInputs`).
        metadata: what the checkpoint says about itself (env id, steps, evaluation...).
    """

    actor: Actor
    inputs: Inputs
    metadata: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_payload(cls, payload: dict, hidden: tuple[int, ...], metadata: dict | None = None,
                     library: bool = False) -> "Policy":
        """Build from :meth:`DDPGAgent.actor_payload` output (``library``: from
        :func:`bihap_policy.sb3_actor.read_sb3_zip`'s)."""
        inputs: Inputs = DictFlattenInputs() if library else InputPipeline()
        inputs.load_state_dict(payload["inputs"])
        actor = Actor(inputs.size, 20, hidden)
        actor.load_state_dict({k: torch.as_tensor(v) for k, v in payload["actor"].items()})
        actor.eval()
        return cls(actor, inputs, dict(metadata or {}))

    @classmethod
    def load(cls, path: str | Path | None = None) -> "Policy":
        """Load a policy file (``policy.pt``), a training checkpoint (``*.pt`` with 'agent') or a
        library learner's SB3 model (``*.zip``)."""
        path = Path(path) if path is not None else SHIPPED_POLICY
        if not path.is_file():
            raise PolicyLoadError(f"no policy checkpoint at {path}")
        if path.suffix == ".zip" or is_sb3_zip(path):
            try:
                payload, config, meta = read_sb3_zip(path)
            except SB3ActorError as exc:
                raise PolicyLoadError(str(exc)) from exc
            return cls.from_payload(payload, tuple(config["hidden"]), {**meta, "config": config}, library=True)
        try:
            d = torch.load(path, map_location="cpu", weights_only=False)
        except Exception as exc:  # noqa: BLE001 - any unreadable file is a load error
            raise PolicyLoadError(f"cannot read policy checkpoint {path}: {exc}") from exc
        if not isinstance(d, dict) or "config" not in d:
            raise PolicyLoadError(f"{path} is not a Bi-Hap policy checkpoint")
        hidden = tuple(d["config"]["hidden"])
        library = d.get("format") == SB3_ACTOR_FORMAT
        if "agent" in d:  # a full training checkpoint
            agent = d["agent"]
            payload = {"actor": {k: v.numpy() for k, v in agent["actor"].items()}, "inputs": agent["inputs"]}
            meta = {"source": "training-checkpoint", **d.get("counters", {})}
        else:
            payload = d["payload"]
            meta = d.get("metadata", {})
        meta_file = path.with_name("metadata.json")
        if meta_file.is_file():
            meta = {**meta, **json.loads(meta_file.read_text())}
        meta.setdefault("config", d["config"])
        return cls.from_payload(payload, hidden, meta, library=library)

    @torch.no_grad()
    def act(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Actions in [-1, 1]: (20,) for one input or (N, 20) for a batch (float64)."""
        x = torch.as_tensor(self.inputs(obs, goal))
        return self.actor(x).numpy().astype(np.float64)
