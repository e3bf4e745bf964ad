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

#: the pickled entries of an SB3 PPO or SAC ``model.zip`` that :func:`load_model` may replace
#: by objects of its own (built from the metadata's JSON) instead of unpickling them; which
#: ones apply depends on the algorithm (:func:`replacements`), and a pickled entry without a
#: replacement is refused
SAFE_ENTRIES = frozenset({
    "policy_class", "observation_space", "action_space", "_last_obs", "_last_original_obs",
    "_last_episode_starts", "ep_info_buffer", "ep_success_buffer", "rollout_buffer_class",
    "replay_buffer_class", "clip_range", "clip_range_vf", "lr_schedule", "learning_rate", "action_noise",
    "replay_buffer_kwargs", "rollout_buffer_kwargs", "train_freq", "policy_kwargs",
})

_CHECKPOINT = re.compile(r"model_(\d+)_steps\.zip$")


def checkpoint_steps(path: Path) -> int:
    """The step count in a checkpoint's name ``model_<steps>_steps.zip``."""
    m = _CHECKPOINT.search(Path(path).name)
    if m is None:
        raise ValueError(f"{path}: not a checkpoint name (model_<steps>_steps.zip)")
    return int(m.group(1))


def resolve_model_path(path: str | Path) -> Path:
    """The ``.zip`` a path names: the file itself, or of a run directory's ``model.zip``,
    ``interrupted.zip`` and ``checkpoints/model_*_steps.zip`` the one trained furthest (by
    its recorded step count; on a tie, in that order), so that a resumed run that was killed
    again resumes from its newest checkpoint, not from an older ``interrupted.zip``."""
    p = Path(path)
    if p.is_dir():
        base = p.parent if p.name == "checkpoints" else p
        found = [base / n for n in ("model.zip", "interrupted.zip") if (base / n).is_file()]
        found += sorted(base.glob("checkpoints/model_*_steps.zip"), key=checkpoint_steps, reverse=True)
        if not found:
            raise FileNotFoundError(f"{p}: a directory with no model.zip, interrupted.zip or "
                                    "checkpoints/model_<steps>_steps.zip")
        best, best_steps = None, -1
        for f in found:
            try:
                steps = int(_read_data(f).get("num_timesteps", 0))
            except (ValueError, TypeError):
                continue  # an unreadable candidate is passed over; the others may be fine
            if steps > best_steps:
                best, best_steps = f, steps
        if best is None:
            raise ValueError(f"{p}: none of its models can be read ({', '.join(f.name for f in found)})")
        return best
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
        scalars = ("count", "clip_obs", "epsilon")
        ok = isinstance(rms, dict) and all(_finite_number(rms.get(k)) for k in scalars)
        ok = ok and all(isinstance(rms.get(k), list) and len(rms[k]) == size
                        and all(map(_finite_number, rms[k])) for k in ("mean", "var"))
        if not ok:
            raise ValueError(f"{path}: wrong swarm_env metadata: obs_rms must hold {size} finite means and "
                             "variances and finite count, clip_obs, epsilon")
    ret = meta.get("ret_rms")
    if ret is not None and not (isinstance(ret, dict) and all(_finite_number(ret.get(k))
                                                                for k in ("mean", "var", "count"))):
        raise ValueError(f"{path}: wrong swarm_env metadata: ret_rms must hold finite mean, var, count")
    for key in ("n_worlds", "timesteps", "seed"):
        if key in meta and not (isinstance(meta[key], int) and not isinstance(meta[key], bool)):
            raise ValueError(f"{path}: wrong swarm_env metadata: {key} = {meta[key]!r} is not an integer")
    steps = data.get("num_timesteps", 0)
    if not (isinstance(steps, int) and not isinstance(steps, bool) and steps >= 0):
        raise ValueError(f"{path}: corrupt model file: num_timesteps = {steps!r}")
    return data, meta


def _finite_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _algo_class(algo: str):
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[algo]


def replacements(meta: dict[str, Any]) -> dict[str, Any]:
    """Our objects for the pickled entries a model of ``meta``'s algorithm may hold, built
    from the metadata's JSON (the environment options and the hyperparameters)."""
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
    lr = hyper.get("learning_rate", 3e-4)
    if _finite_number(lr):  # SB3 rebuilds its schedule from the number
        out["learning_rate"] = float(lr)
    kw = hyper.get("policy_kwargs")
    if isinstance(kw, str):  # the config's string: our grammar, never eval (nn.Tanh makes SB3 pickle it)
        from .training import parse_policy_kwargs

        out["policy_kwargs"] = parse_policy_kwargs(kw)
    elif kw is None or isinstance(kw, dict):
        out["policy_kwargs"] = dict(kw or {})
    if meta["algo"] == "ppo":
        from stable_baselines3.common.buffers import RolloutBuffer

        out["rollout_buffer_class"] = RolloutBuffer
        out["rollout_buffer_kwargs"] = {}
        out["clip_range"] = float(hyper.get("clip_range", 0.2))
        vf = hyper.get("clip_range_vf")
        if vf is None or _finite_number(vf):
            out["clip_range_vf"] = None if vf is None else float(vf)
    else:
        from stable_baselines3.common.buffers import ReplayBuffer

        out["replay_buffer_class"] = ReplayBuffer
        out["replay_buffer_kwargs"] = {}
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
    try:
        ours = replacements(meta)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{path}: wrong swarm_env metadata ({exc})") from None
    # every pickled entry is replaced, or the file is refused: SB3 unpickles nothing
    unknown = [k for k in pickled if k not in ours]
    if unknown:
        raise ValueError(f"{path}: refusing to unpickle {unknown}: a {meta['algo'].upper()} model this "
                         f"loader reads may pickle only {sorted(ours)} (load only files you made)")
    custom = {k: ours[k] for k in pickled}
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
