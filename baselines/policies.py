"""Loading trained SB3 models as policies with the same interface as the reference.

A model saved by ``train.py`` carries, in its attribute ``swarm_env_meta``, the environment
options it was trained on, the observation layout, the action level and the observation
normalisation statistics. :func:`load_policy` restores all of it and refuses a model whose
layout or action level does not match the task it is asked to act in.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.config import TaskParams
from swarm_env.observation import ObsLayout

from .backends import backend_of
from .checkpoints import META_KEY, load_model, resolve_model_path

__all__ = ["META_KEY", "LearnedPolicy", "SB3Policy", "load_policy", "layout_of", "obs_rms_dict",
           "check_compatible", "load_sb3_policy"]


def layout_of(task: TaskParams) -> dict[str, Any]:
    """The parts of the observation layout a trained policy depends on."""
    d = ObsLayout(task).describe()
    return {"size": d["size"], "slices": d["slices"], "scales": d["scales"]}


def obs_rms_dict(vec_normalize: Any) -> dict[str, Any]:
    rms = vec_normalize.obs_rms
    return {"mean": rms.mean.tolist(), "var": rms.var.tolist(), "count": float(rms.count),
            "clip_obs": float(vec_normalize.clip_obs), "epsilon": float(vec_normalize.epsilon)}


def check_compatible(meta: dict[str, Any], task: TaskParams, name: str = "model") -> None:
    """Raise ``ValueError`` unless ``meta``'s layout, action level and residual flag match ``task``."""
    if meta.get("action_level") != task.action_level:
        raise ValueError(f"{name} was trained at action level {meta.get('action_level')!r} but the "
                         f"environment's is {task.action_level!r}")
    trained = bool((meta.get("env_options") or {}).get("residual", False))
    if trained != task.residual:  # the same action means a full command or a correction
        raise ValueError(f"{name} was trained with residual={trained} but the environment has "
                         f"residual={task.residual}: its actions would mean "
                         f"{'a correction' if trained else 'the whole command'} there")
    want = layout_of(task)
    have = meta.get("layout")
    if have != want:
        diff = sorted(k for k in want["slices"] if (have or {}).get("slices", {}).get(k) != want["slices"][k])
        raise ValueError(f"{name} has an observation layout that differs from the environment's "
                         f"(size {None if have is None else have.get('size')} vs {want['size']}; "
                         f"slices differing: {diff or 'scales'})")


class LearnedPolicy:
    """What every trained policy offers besides its ``act(obs (M, D)) -> (M, 2)``:
    stable-baselines3's ``predict`` and PettingZoo's dict call."""

    def act(self, obs: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3's protocol: ``(actions, None)``; always deterministic."""
        return self.act(observation), None

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """PettingZoo loops: ``actions = policy(observations)``."""
        agents = list(observations)
        acts = self.act(np.stack([observations[a] for a in agents]))
        return {a: acts[i] for i, a in enumerate(agents)}


class SB3Policy(LearnedPolicy):
    """A trained SB3 model acting on raw environment observations.

    ``predict`` normalises the observations with the saved statistics (as the
    ``VecNormalize`` wrapper did in training) and returns deterministic actions.
    """

    def __init__(self, model: Any, meta: dict[str, Any], name: str = "model"):
        self.model = model
        self.meta = meta
        self.name = name
        self.action_level = meta["action_level"]
        self.base = None
        if meta.get("residual_over"):
            from swarm_env.config import make_task

            from .residual import base_policy

            self.base = base_policy(meta["residual_over"], make_task(**meta["env_options"]))
        rms = meta.get("obs_rms")
        if rms is not None:
            self._mean = np.asarray(rms["mean"], dtype=np.float64)
            self._std = np.sqrt(np.asarray(rms["var"], dtype=np.float64) + rms["epsilon"])
            self._clip = rms["clip_obs"]
        else:
            self._mean = None

    def normalise(self, obs: np.ndarray) -> np.ndarray:
        if self._mean is None:
            return obs
        return np.clip((obs - self._mean) / self._std, -self._clip, self._clip).astype(np.float32)

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        a, _ = self.model.predict(self.normalise(obs), deterministic=True)
        if self.base is not None:  # corrections to an analytic policy (baselines.residual)
            from .residual import combine

            return combine(self.base.act(obs), a)
        return np.clip(a, -1.0, 1.0).astype(np.float32)


def load_policy(path: str | Path, task: TaskParams | None = None, which: str = "last"):
    """Load a policy trained by ``train.py``; check it against ``task`` if given.

    ``path`` is a ``model.zip`` (SB3), a run directory (its ``model.zip``, else its newest
    checkpoint), an RLlib checkpoint directory written by ``train.py --backend rllib`` or
    its run directory (the newest of its checkpoints), or a
    TorchRL checkpoint (``.pt``) or run directory (its newest readable checkpoint) of
    ``--backend torchrl``. ``which="best"`` takes an SB3 run directory's ``best_model.zip``
    instead, the model that did best on the validation seeds while training
    (``docs/training.md``).
    Nothing is unpickled (:func:`baselines.checkpoints.load_model`). Raises
    ``FileNotFoundError`` or ``ValueError`` naming the file.
    """
    if which not in ("last", "best"):
        raise ValueError(f"which must be 'last' or 'best', got {which!r}")
    path = Path(path)
    from .multiseed import SEEDS_FILE

    if path.is_dir() and (path / SEEDS_FILE).is_file():
        raise FileNotFoundError(f"{path}: a run of several training seeds (train.py --seeds); load one of "
                                f"them, {path}/seed_<s>")
    if which == "best":
        if not path.is_dir():
            raise ValueError(f"{path}: which='best' takes a run directory (its best_model.zip)")
        if not (path / "best_model.zip").is_file():
            raise FileNotFoundError(f"{path}: no best_model.zip (a run trained with --eval-every 0, by "
                                    "another backend, or before evaluation while training)")
        path = path / "best_model.zip"
    return backend_of(path).call("load", path, task)


def load_sb3_policy(path: str | Path, task: TaskParams | None = None) -> SB3Policy:
    """The SB3 backend's ``load`` (:mod:`baselines.backends`): a ``model.zip``, or a run
    directory's furthest model, as an :class:`SB3Policy`, checked against ``task`` if given."""
    file = resolve_model_path(path)
    model, meta = load_model(file)
    name = file.parent.name if file.name in ("model.zip", "interrupted.zip") else \
        f"{file.parent.name} (best)" if file.name == "best_model.zip" else file.stem
    if task is not None:
        check_compatible(meta, task, str(file))
    return SB3Policy(model, meta, name=name)
