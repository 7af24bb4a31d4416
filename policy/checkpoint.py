"""Policy checkpoints: save and load a trained actor with what it was trained for.

A policy file holds only what inference needs (the actor's weights, its observation
normalizer, the action box) and the facts that decide whether it fits a glove: the
observation layout, the glove parameter version and the sim version it was trained on.
Loading refuses a policy trained for another observation layout, glove version or sim
version, with a message that says what differs and what to do. The training state for resuming (critics,
targets, optimisers, replay buffer, random states) lives in a separate, larger file.

Both are plain `torch.save` dictionaries read with `weights_only=True`: loading a file
never runs code from it.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policy.ddpg import Actor, DDPGCfg
from sim import ENV_ID as GRASP_ENV_ID

POLICY_FORMAT = "exoglove-policy/1"
TRAIN_STATE_FORMAT = "exoglove-train-state/1"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used here: unreadable, or made for another glove."""


def grasp_obs_layout() -> str:
    """Identity of the grasp environment's observation vector: its size, the order of the
    grasp one-hot and the normalization ranges' structure (not their values: those follow
    the glove parameters, checked by version). Changes whenever `sim.observation` does."""
    import sim.observation as so
    from glove.grasps import GRASP_TYPES

    explicit = getattr(so, "OBS_LAYOUT_VERSION", None)
    parts = [f"size={so.OBS_SIZE}", f"physical={so.N_PHYSICAL}",
             "grasps=" + ",".join(GRASP_TYPES)]
    if explicit is not None:
        parts.insert(0, f"v={explicit}")
    return "grasp:" + ";".join(parts)


def sim_version() -> str:
    """The sim's version string (`sim.SIM_VERSION` when it has one), else "unversioned"."""
    import sim

    return str(getattr(sim, "SIM_VERSION", getattr(sim, "__version__", "unversioned")))


def glove_version() -> str:
    from glove.params import default_params

    return default_params().version


def env_obs_layout(env_id: str, obs_size: int) -> str:
    """The observation layout of any env: the grasp env's own, else id and size."""
    if env_id == GRASP_ENV_ID:
        return grasp_obs_layout()
    return f"{env_id}:size={obs_size}"


@dataclass(frozen=True)
class PolicyMeta:
    """What a policy was trained for and how."""

    algorithm: str
    env_id: str
    obs_size: int
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    obs_layout: str
    glove_version: str
    sim_version: str
    ddpg: DDPGCfg
    train: dict[str, Any] = field(default_factory=dict)
    """Seed, steps, wall time, evaluation results: informative, never checked."""

    @property
    def version(self) -> str:
        """A short stable id of the weights' provenance for the runner's records."""
        return f"{self.algorithm}-{self.train.get('digest', 'unknown')}"


@dataclass
class LoadedPolicy:
    actor: Actor
    meta: PolicyMeta
    path: Path | None = None


def _digest(state: dict[str, torch.Tensor]) -> str:
    h = hashlib.sha256()
    for k in sorted(state):
        h.update(k.encode())
        h.update(state[k].detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:12]


def save_policy(path: str | Path, actor: Actor, meta: PolicyMeta) -> Path:
    """Write the actor and its metadata; returns the path. Atomic: temp file, then rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().clone() for k, v in actor.state_dict().items()}
    train = dict(meta.train)
    train["digest"] = _digest(state)
    blob = {
        "format": POLICY_FORMAT, "algorithm": meta.algorithm, "env_id": meta.env_id,
        "obs_size": meta.obs_size, "action_low": list(meta.action_low),
        "action_high": list(meta.action_high), "obs_layout": meta.obs_layout,
        "glove_version": meta.glove_version, "sim_version": meta.sim_version,
        "ddpg_cfg": meta.ddpg.to_dict(), "train": train, "actor": state,
    }
    tmp = path.with_name(path.name + ".tmp")
    torch.save(blob, tmp)
    tmp.replace(path)
    return path


def load_policy(path: str | Path, *, expect_obs_layout: str | None = None,
                expect_glove_version: str | None = None,
                expect_sim_version: str | None = None) -> LoadedPolicy:
    """Load a policy file. With `expect_*` given, refuse a policy trained for a different
    observation layout, glove parameter version or sim version (CheckpointError says
    which)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"policy checkpoint {path} does not exist")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the same error to a user
        raise CheckpointError(f"{path} is not a readable policy checkpoint: {exc}") from exc
    if not isinstance(blob, dict) or blob.get("format") != POLICY_FORMAT:
        fmt = blob.get("format") if isinstance(blob, dict) else type(blob).__name__
        raise CheckpointError(f"{path} is not an ExoGlove policy checkpoint (format {fmt!r}, "
                              f"expected {POLICY_FORMAT!r})")
    if expect_obs_layout is not None and blob["obs_layout"] != expect_obs_layout:
        raise CheckpointError(
            f"{path} was trained for observation layout {blob['obs_layout']!r}, but this "
            f"build observes {expect_obs_layout!r}; retrain it with `exoglove train`")
    if expect_glove_version is not None and blob["glove_version"] != expect_glove_version:
        raise CheckpointError(
            f"{path} was trained for glove parameters version {blob['glove_version']!r}, "
            f"but this glove is version {expect_glove_version!r}; retrain it with "
            f"`exoglove train` for this glove")
    if expect_sim_version is not None and blob["sim_version"] != expect_sim_version:
        raise CheckpointError(
            f"{path} was trained on sim version {blob['sim_version']!r}, but this build's "
            f"sim is version {expect_sim_version!r} (its grasp dynamics differ); retrain "
            f"it with `exoglove train`")
    cfg = DDPGCfg.from_dict(blob["ddpg_cfg"])
    low = np.array(blob["action_low"], dtype=np.float32)
    high = np.array(blob["action_high"], dtype=np.float32)
    actor = Actor(int(blob["obs_size"]), low, high, cfg.hidden, cfg.obs_norm, cfg.obs_clip)
    try:
        actor.load_state_dict(blob["actor"])
    except RuntimeError as exc:
        raise CheckpointError(f"{path}: weights do not match its own config: {exc}") from exc
    actor.eval().requires_grad_(False)
    meta = PolicyMeta(algorithm=str(blob["algorithm"]), env_id=str(blob["env_id"]),
                      obs_size=int(blob["obs_size"]), action_low=tuple(map(float, low)),
                      action_high=tuple(map(float, high)), obs_layout=str(blob["obs_layout"]),
                      glove_version=str(blob["glove_version"]),
                      sim_version=str(blob["sim_version"]), ddpg=cfg,
                      train=dict(blob.get("train", {})))
    return LoadedPolicy(actor, meta, path)


def load_grasp_policy(path: str | Path, glove_version_: str | None = None) -> LoadedPolicy:
    """Load a policy for this build's grasp observation and sim, and a glove parameter
    version (default: the packaged parameters')."""
    return load_policy(path, expect_obs_layout=grasp_obs_layout(),
                       expect_glove_version=glove_version_ or glove_version(),
                       expect_sim_version=sim_version())


def save_train_state(path: str | Path, state: dict[str, Any]) -> Path:
    """Write the resumable training state (tensors, numbers, strings only)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"format": TRAIN_STATE_FORMAT, **state}, tmp)
    tmp.replace(path)
    return path


def load_train_state(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001
        raise CheckpointError(f"{path} is not a readable training state: {exc}") from exc
    if not isinstance(blob, dict) or blob.get("format") != TRAIN_STATE_FORMAT:
        raise CheckpointError(f"{path} is not an ExoGlove training state")
    return blob
