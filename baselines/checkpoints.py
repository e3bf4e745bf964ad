"""Saving and loading trained SB3 models: atomic saves, and loads that unpickle nothing.

A ``model.zip`` written by stable-baselines3 holds its constructor arguments in a JSON
file (``data``), and some of them, the ``:serialized:`` entries, as cloudpickle: loading
such a file with ``PPO.load`` runs whatever code those pickles hold. :func:`load_model`
reads the JSON first, refuses a file whose pickled entries are not all on an allowlist,
and gives SB3 our own objects for every entry on it (``custom_objects``), so SB3
unpickles nothing; the network weights are read by ``torch.load(weights_only=True)``. The
``swarm_env_meta`` entry that ``train.py`` adds is plain JSON: the environment options,
the observation layout, the action level and the observation-normalisation statistics,
everything needed to resume or evaluate. ``vecnormalize.pkl`` is a pickle written for
SB3's own tools only: nothing here loads it.

:func:`save_model` writes to a temporary file in the same directory and renames it
(``os.replace``), so a run killed mid-save leaves the previous file, never half of one.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import zipfile
from pathlib import Path
from typing import Any

__all__ = ["META_KEY", "ALGOS", "SAFE_ENTRIES", "resolve_model_path", "read_meta", "load_model",
           "save_model", "atomic_write_text", "checkpoint_steps"]

META_KEY = "swarm_env_meta"
ALGOS = ("ppo", "sac")

#: the pickled entries of an SB3 PPO or SAC ``model.zip`` that :func:`load_model` replaces
#: by objects of its own instead of unpickling them
SAFE_ENTRIES = frozenset({
    "policy_class", "observation_space", "action_space", "_last_obs", "_last_original_obs",
    "_last_episode_starts", "ep_info_buffer", "ep_success_buffer", "rollout_buffer_class",
    "replay_buffer_class", "clip_range", "lr_schedule", "learning_rate", "action_noise",
    "replay_buffer_kwargs", "rollout_buffer_kwargs", "train_freq",
})

_CHECKPOINT = re.compile(r"model_(\d+)_steps\.zip$")


def checkpoint_steps(path: Path) -> int:
    """The step count in a checkpoint's name ``model_<steps>_steps.zip``."""
    m = _CHECKPOINT.search(Path(path).name)
    if m is None:
        raise ValueError(f"{path}: not a checkpoint name (model_<steps>_steps.zip)")
    return int(m.group(1))


def resolve_model_path(path: str | Path) -> Path:
    """The ``.zip`` a path names: the file itself, or in a run directory its ``model.zip``,
    else its ``interrupted.zip``, else the newest of ``checkpoints/model_*_steps.zip``."""
    p = Path(path)
    if p.is_dir():
        for name in ("model.zip", "interrupted.zip"):
            if (p / name).is_file():
                return p / name
        ckpts = sorted(p.glob("checkpoints/model_*_steps.zip"), key=checkpoint_steps)
        if p.name == "checkpoints":
            ckpts = sorted(p.glob("model_*_steps.zip"), key=checkpoint_steps)
        if ckpts:
            return ckpts[-1]
        raise FileNotFoundError(f"{p}: a directory with no model.zip, interrupted.zip or "
                                "checkpoints/model_<steps>_steps.zip")
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such model file")
    return p


def _read_data(path: Path) -> dict[str, Any]:
    try:
        with zipfile.ZipFile(path) as z:
            missing = [m for m in ("data", "policy.pth") if m not in z.namelist()]
            if missing:
                raise ValueError(f"{path}: not a complete model file (no {' or '.join(missing)} in the "
                                 "archive: truncated, or not saved by stable-baselines3)")
            for name in z.namelist():  # a truncated member fails its CRC here, not later
                with z.open(name) as f:
                    while f.read(1 << 20):
                        pass
            data = json.loads(z.read("data").decode("utf-8"))
    except zipfile.BadZipFile as exc:
        raise ValueError(f"{path}: not a model file (not a valid zip archive: {exc})") from None
    except (UnicodeDecodeError, json.JSONDecodeError, zipfile.LargeZipFile, OSError, EOFError) as exc:
        raise ValueError(f"{path}: corrupt model file ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: corrupt model file (its 'data' is not a JSON object)")
    return data


def read_meta(path: str | Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(data, meta)`` of a model file, read as JSON only (nothing is unpickled).

    Raises ``ValueError`` naming the file when it is not a zip, is truncated, or carries no
    valid ``swarm_env_meta``.
    """
    path = Path(path)
    data = _read_data(path)
    meta = data.get(META_KEY)
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: carries no swarm_env metadata (was it saved by train.py?)")
    checks = {
        "algo": lambda v: v in ALGOS,
        "action_level": lambda v: v in ("torque", "velocity"),
        "env_options": lambda v: isinstance(v, dict),
        "hyperparameters": lambda v: isinstance(v, dict),
        "layout": lambda v: isinstance(v, dict) and isinstance(v.get("size"), int),
    }
    for key, ok in checks.items():
        if key not in meta or not ok(meta[key]):
            raise ValueError(f"{path}: wrong swarm_env metadata: {key} = {meta.get(key)!r}")
    rms = meta.get("obs_rms")
    if rms is not None:
        size = meta["layout"]["size"]
        if (not isinstance(rms, dict) or len(rms.get("mean", ())) != size or len(rms.get("var", ())) != size
                or not all(math.isfinite(x) for x in list(rms["mean"]) + list(rms["var"]))):
            raise ValueError(f"{path}: wrong swarm_env metadata: obs_rms does not hold {size} finite "
                             "means and variances")
    return data, meta


def _algo_class(algo: str):
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[algo]


def _replacements(meta: dict[str, Any]) -> dict[str, Any]:
    """Our objects for the pickled entries of :data:`SAFE_ENTRIES`."""
    import numpy as np
    from gymnasium import spaces

    from swarm_env.config import make_task
    from swarm_env.observation import ObsLayout

    cls = _algo_class(meta["algo"])
    hyper = meta["hyperparameters"]
    policy = hyper.get("policy", "MlpPolicy")
    if policy not in cls.policy_aliases:
        raise ValueError(f"policy {policy!r}; allowed {sorted(cls.policy_aliases)}")
    layout = ObsLayout(make_task(**meta["env_options"]))
    out: dict[str, Any] = {
        "policy_class": cls.policy_aliases[policy],
        "observation_space": spaces.Box(layout.low, layout.high, dtype=np.float32),
        "action_space": spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32),
        "_last_obs": None, "_last_original_obs": None, "_last_episode_starts": None,
        "ep_info_buffer": None, "ep_success_buffer": None, "lr_schedule": None, "action_noise": None,
    }
    if meta["algo"] == "ppo":
        from stable_baselines3.common.buffers import RolloutBuffer

        out["rollout_buffer_class"] = RolloutBuffer
        out["clip_range"] = float(hyper.get("clip_range", 0.2))
    else:
        from stable_baselines3.common.buffers import ReplayBuffer

        out["replay_buffer_class"] = ReplayBuffer
        freq = hyper.get("train_freq", 1)  # SB3 turns an int or (n, unit) into its TrainFreq
        out["train_freq"] = tuple(freq) if isinstance(freq, list) else freq
    return out


def load_model(path: str | Path, env: Any = None, **kwargs: Any):
    """Load an SB3 model saved by ``train.py`` without unpickling anything.

    Returns ``(model, meta)``. Raises ``FileNotFoundError`` or ``ValueError`` naming the file
    for a missing, truncated or corrupt file, wrong metadata, or a pickled entry outside
    :data:`SAFE_ENTRIES`.
    """
    path = resolve_model_path(path)
    data, meta = read_meta(path)
    pickled = sorted(k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v)
    unknown = [k for k in pickled if k not in SAFE_ENTRIES]
    if unknown:
        raise ValueError(f"{path}: refusing to unpickle {unknown}: only {sorted(SAFE_ENTRIES)} may be "
                         "pickled in a model this loader reads (load only files you made)")
    try:
        custom = {k: v for k, v in _replacements(meta).items() if k in pickled}
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{path}: wrong swarm_env metadata ({exc})") from None
    try:
        model = _algo_class(meta["algo"]).load(path, env=env, device="cpu", custom_objects=custom, **kwargs)
    except (ValueError, KeyError, TypeError, RuntimeError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path}: cannot be loaded as a {meta['algo'].upper()} model "
                         f"({type(exc).__name__}: {exc})") from None
    return model, meta


def save_model(model: Any, path: Path) -> Path:
    """Save ``model`` to ``path`` atomically: write a temporary file beside it, then rename."""
    buf = io.BytesIO()
    model.save(buf)
    _atomic_write_bytes(Path(path), buf.getvalue())
    return Path(path)


def _atomic_write_bytes(path: Path, payload: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(payload)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temporary file, then ``os.replace``)."""
    _atomic_write_bytes(Path(path), text.encode("utf-8"))
