"""A library learner's actor as a Bi-Hap policy, read with torch alone (issue 12).

``scripts/train_sb3.py`` trains sb3-contrib TQC or Stable-Baselines3 TD3 on the upstream RotateZ
task and saves SB3 ``.zip`` models. This module turns such a model's *deterministic* actor into
the networks :class:`bihap_policy.policy.Policy` runs, so a library learner's checkpoint can be
evaluated, selected and shipped like ours, and driven by the policy node, without importing
Stable-Baselines3 at run time:

* :func:`read_sb3_zip` reads ``policy.pth`` and ``data`` straight out of the zip (a zip of
  ``torch.save`` files and JSON); the actor's hidden layers follow from the weights' shapes;
* :class:`DictFlattenInputs` builds the network input exactly as SB3's ``CombinedExtractor``
  does (``achieved_goal`` 7, ``desired_goal`` 7, ``observation`` 61, in gymnasium's sorted key
  order; no normalisation), plus the goal-relative quaternion (4) for runs trained with
  :class:`bihap_policy.sb3_inputs.GoalRelativeExtractor`;
* the deterministic action is ``tanh`` of the mean: TQC/SAC's ``latent_pi`` + ``mu`` (the
  squashed Gaussian's mode), TD3's ``mu`` (which ends in ``Tanh``). The action space is
  [-1, 1]^20, so SB3's rescaling is the identity. Both map onto :class:`bihap_policy.networks.Actor`
  (Linear/ReLU layers, one output Linear, tanh) weight for weight.

Supported: TQC, SAC and TD3 actors with ReLU (SB3's default), no gSDE, actions in [-1, 1]^20, and
the default features extractor or the goal-relative one; anything else is refused with
:class:`SB3ActorError` rather than converted into a policy that acts differently. A test compares
:class:`Policy` actions with ``model.predict(deterministic=True)``.
"""
from __future__ import annotations

import io
import json
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bihap_policy.features import GOAL_SIZE, OBS_SIZE, RELATIVE_SIZE, relative_quat

#: ``format`` of a policy file that holds an exported library actor (``Policy.load`` reads it).
SB3_ACTOR_FORMAT = "bihap-sb3-actor-v1"
#: The achieved goal inside the upstream observation (cube position 3 + quaternion 4).
ACHIEVED_GOAL = slice(54, 61)
#: Dict keys in the order SB3's ``CombinedExtractor`` concatenates them (gymnasium sorts them).
KEYS = ("achieved_goal", "desired_goal", "observation")
#: Width of SB3's flattened dict observation for this task.
FLAT_SIZE = GOAL_SIZE + GOAL_SIZE + OBS_SIZE
#: The goal-relative features extractor (``policy_kwargs`` of relative_quat runs).
_RELATIVE_CLASS = "bihap_policy.sb3_inputs.GoalRelativeExtractor"
#: SB3's default features extractor for dict observations.
_DEFAULT_EXTRACTOR = "stable_baselines3.common.torch_layers.CombinedExtractor"


class SB3ActorError(ValueError):
    """A file is not an SB3 model of a kind this module can read (the message says why)."""


class DictFlattenInputs:
    """Raw (obs 61, goal 7) -> the library actor's input: 75 values (79 with ``relative_quat``).

    Args:
        relative_quat: append ``q_g * conj(q_c)`` (:func:`bihap_policy.features.relative_quat`).
    """

    def __init__(self, relative_quat: bool = False) -> None:
        self.relative_quat = bool(relative_quat)

    @property
    def size(self) -> int:
        """Length of one input: 75, or 79 with ``relative_quat``."""
        return FLAT_SIZE + (RELATIVE_SIZE if self.relative_quat else 0)

    def __call__(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Inputs (..., :attr:`size`) as float32: [achieved goal, desired goal, observation(, rel)]."""
        obs = np.asarray(obs, dtype=np.float32)
        goal = np.asarray(goal, dtype=np.float32)
        parts = [obs[..., ACHIEVED_GOAL], goal, obs]
        if self.relative_quat:
            parts.append(relative_quat(obs, goal).astype(np.float32))
        return np.concatenate(parts, axis=-1)

    def state_dict(self) -> dict[str, Any]:
        return {"layout": list(KEYS), "relative_quat": self.relative_quat}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        self.relative_quat = bool(d.get("relative_quat", False))


def _linear_index(key: str) -> int:
    return int(key.split(".")[-2])


def actor_from_state_dict(sd: dict[str, torch.Tensor]) -> tuple[str, dict[str, np.ndarray], list[int]]:
    """``(layout, weights of networks.Actor, hidden)`` from an SB3 policy's state dict.

    layout "squashed-gaussian" (TQC / SAC): ``actor.latent_pi.{0,2,...}`` then ``actor.mu``, the
    action ``tanh(mu)``; "deterministic" (TD3): ``actor.mu.{0,2,...}``, its last Linear followed
    by Tanh. Raises :class:`SB3ActorError` for other layouts (gSDE's ``actor.log_std`` parameter
    and ``Hardtanh``-clipped mean among them).
    """
    keys = set(sd)
    latent = sorted({_linear_index(k) for k in keys if re.fullmatch(r"actor\.latent_pi\.\d+\.weight", k)})
    mu_seq = sorted({_linear_index(k) for k in keys if re.fullmatch(r"actor\.mu\.\d+\.weight", k)})
    if "actor.log_std" in keys:
        raise SB3ActorError("the actor uses gSDE (use_sde=True): its mean is clipped and its noise "
                            "state-dependent; only use_sde=False actors are read")
    if latent and "actor.mu.weight" in keys and not mu_seq:
        layout, indices = "squashed-gaussian", latent
        prefixes = [f"actor.latent_pi.{i}" for i in latent] + ["actor.mu"]
    elif mu_seq and not latent and not any(k.startswith("actor.log_std") for k in keys):
        layout, indices = "deterministic", mu_seq
        prefixes = [f"actor.mu.{i}" for i in mu_seq]
    else:
        raise SB3ActorError("no SB3 actor of a known layout in the state dict (expected actor.latent_pi.* + "
                            "actor.mu (TQC/SAC) or actor.mu.* alone (TD3))")
    if indices != list(range(0, 2 * len(indices), 2)):
        raise SB3ActorError(f"unexpected actor layer indices {indices}: only Linear/activation pairs are read")
    weights: dict[str, np.ndarray] = {}
    for j, p in enumerate(prefixes):
        for part in ("weight", "bias"):
            if f"{p}.{part}" not in sd:
                raise SB3ActorError(f"the actor's layer {p} has no {part}")
            weights[f"net.{2 * j}.{part}"] = sd[f"{p}.{part}"].detach().cpu().float().numpy()
    hidden = [int(weights[f"net.{2 * j}.weight"].shape[0]) for j in range(len(prefixes) - 1)]
    return layout, weights, hidden


def _class_path(value: Any) -> str | None:
    """``module.Name`` of a class as SB3 writes it into ``data`` (``"<class 'module.Name'>"``)."""
    if isinstance(value, str):
        m = re.fullmatch(r"<class '([\w.]+)'>", value.strip())
        return m.group(1) if m else None
    return None


def _algo(data: dict[str, Any]) -> str:
    """The algorithm's short name from the saved ``policy_class`` (``sb3_contrib.tqc.policies`` -> tqc)."""
    cls = data.get("policy_class")
    module = cls.get("__module__") if isinstance(cls, dict) else None
    if not isinstance(module, str) or not module.endswith(".policies"):
        raise SB3ActorError(f"the model's policy_class {str(cls)[:80]!r} names no SB3 algorithm")
    return module.split(".")[-2]


#: Which state-dict layout each algorithm's actor has.
LAYOUTS = {"tqc": "squashed-gaussian", "sac": "squashed-gaussian", "td3": "deterministic"}


def _check_model(data: dict[str, Any], layout: str) -> tuple[str, bool]:
    """``(algo, relative_quat)`` of a model whose ``data`` this module can convert; refuses the rest.

    Refused: another algorithm or one whose actor layout disagrees; gSDE; an activation other
    than ReLU; a features extractor other than SB3's default (``CombinedExtractor``) or
    :data:`_RELATIVE_CLASS`; an action space other than [-1, 1]^20 (SB3 would rescale).
    """
    algo = _algo(data)
    if LAYOUTS.get(algo) != layout:
        raise SB3ActorError(f"algorithm {algo!r} with a {layout} actor is not one this module reads "
                            f"({', '.join(LAYOUTS)})")
    kw = data.get("policy_kwargs") or {}
    if not isinstance(kw, dict):
        raise SB3ActorError(f"the model's policy_kwargs are not a mapping: {str(kw)[:80]!r}")
    if data.get("use_sde") or kw.get("use_sde"):
        raise SB3ActorError("the model uses gSDE (use_sde=True); only use_sde=False actors are read")
    act = kw.get("activation_fn")
    if act is not None and _class_path(act) != "torch.nn.modules.activation.ReLU":
        raise SB3ActorError(f"only ReLU actors are read; the model's activation_fn is {act}")
    ext = kw.get("features_extractor_class")
    ext_path = _class_path(ext) if ext is not None else None
    if ext is not None and ext_path not in (_DEFAULT_EXTRACTOR, _RELATIVE_CLASS):
        raise SB3ActorError(f"unsupported features extractor {ext!r}: only SB3's default and "
                            f"{_RELATIVE_CLASS} are read")
    space = data.get("action_space")
    try:
        low = np.array(str(space["low"]).strip("[]").split(), dtype=float)
        high = np.array(str(space["high"]).strip("[]").split(), dtype=float)
    except (TypeError, KeyError, ValueError) as exc:
        raise SB3ActorError(f"cannot read the model's action bounds: {exc}") from exc
    if low.shape != (20,) or high.shape != (20,) or not (np.all(low == -1.0) and np.all(high == 1.0)):
        raise SB3ActorError(f"the model's action space is not [-1, 1]^20 (low {low}, high {high}); "
                            "SB3 would rescale its actions")
    return algo, ext_path == _RELATIVE_CLASS


def is_sb3_zip(path: Path | str) -> bool:
    """Whether ``path`` is an SB3 model archive (top-level ``data`` and ``policy.pth``), whatever
    its name; torch's own ``.pt`` files are zips too, with their entries under one folder."""
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
    except (OSError, zipfile.BadZipFile):
        return False
    return {"data", "policy.pth"} <= names


def read_sb3_zip(path: Path | str) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """``(payload, config, metadata)`` of the policy file for the SB3 model at ``path``.

    payload: ``{"actor": Actor weights, "inputs": DictFlattenInputs state}``; config:
    ``{"hidden", "algo", "relative_quat", "input_size"}``; metadata: env steps, updates and the
    source model. Raises :class:`SB3ActorError` when the file is not a readable SB3 zip.
    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as z:
            sd = torch.load(io.BytesIO(z.read("policy.pth")), map_location="cpu", weights_only=True)
            data = json.loads(z.read("data"))
    except Exception as exc:  # noqa: BLE001 - any unreadable file (zip, pickle, JSON) is this error
        raise SB3ActorError(f"{path} is not a readable SB3 model zip: {exc}") from exc
    if not isinstance(sd, dict) or not isinstance(data, dict):
        raise SB3ActorError(f"{path} is not an SB3 model zip (policy.pth or data is not a mapping)")
    layout, weights, hidden = actor_from_state_dict(sd)
    algo, relative = _check_model(data, layout)
    n_in = int(weights["net.0.weight"].shape[1])
    inputs = DictFlattenInputs(relative)
    if n_in != inputs.size:
        raise SB3ActorError(f"{path}: the actor takes {n_in} inputs; the upstream RotateZ dict observation "
                            f"{'with' if relative else 'without'} the goal-relative quaternion is {inputs.size}")
    n_out = int(weights[f"net.{2 * len(hidden)}.weight"].shape[0])
    if n_out != 20:
        raise SB3ActorError(f"{path}: the actor has {n_out} outputs, the Shadow hand 20")
    config = {"hidden": hidden, "algo": algo, "relative_quat": relative, "input_size": n_in}
    meta = {"source": "sb3-model", "algo": algo, "env_steps": int(data.get("num_timesteps", 0)),
            "updates": int(data.get("_n_updates", 0)), "source_model": str(path)}
    return {"actor": weights, "inputs": inputs.state_dict()}, config, meta
