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

An SAC model's replay buffer is not in its ``.zip`` (SB3 keeps it apart, as a pickle):
:func:`save_replay_buffer` writes its arrays beside the model as ``<name>.replay_buffer.npz``
(plain arrays, read back with ``allow_pickle=False``), and :func:`load_replay_buffer` puts
them back into a resumed model, so that SAC resumes with the transitions it had.
"""

from __future__ import annotations

import ast
import io
import json
import math
import pickle
import re
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .run_log import read_progress  # noqa: F401  (its old home: kept importable from here)
from .runs import atomic_write_bytes, atomic_write_text  # (their old home: kept importable from here)

__all__ = ["META_KEY", "ALGOS", "SAFE_ENTRIES", "MAX_TIMESTEPS", "resolve_model_path", "read_meta",
           "load_model", "save_model", "atomic_write_text", "atomic_write_bytes", "checkpoint_steps",
           "newest_readable", "read_progress", "parse_policy_kwargs", "POLICY_NAMES",
           "replay_buffer_path", "save_replay_buffer", "load_replay_buffer"]

META_KEY = "swarm_env_meta"
ALGOS = ("ppo", "sac")
#: robot-step counts a model file may record: below 2**53, the integers a float64 holds exactly
#: (``progress.json`` stores them as numbers) and some 280 years at a million robot-steps a second
MAX_TIMESTEPS = 2**53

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

_CHECKPOINT = re.compile(r"model_(\d+)_steps\.(?:zip|pt)$")


def checkpoint_steps(path: Path) -> int:
    """The step count in a checkpoint's name ``model_<steps>_steps.zip`` (SB3) or
    ``model_<steps>_steps.pt`` (TorchRL)."""
    m = _CHECKPOINT.search(Path(path).name)
    if m is None:
        raise ValueError(f"{path}: not a checkpoint name (model_<steps>_steps.zip or .pt)")
    return int(m.group(1))


def newest_readable(path: Path, names: tuple[str, ...], suffix: str, steps_of: Callable[[Path], int],
                    what: str = "models") -> Path:
    """Of a run directory's ``names`` (its final and interrupted files) and
    ``checkpoints/model_<steps>_steps<suffix>``, the file trained furthest by the step count
    that ``steps_of`` reads from it (on a tie, in that order). A file ``steps_of`` refuses
    (``ValueError``) is passed over with a warning naming it and why; when none can be read,
    the ``ValueError`` gives each file's reason. Shared by the backends' ``--resume``."""
    p = Path(path)
    base = p.parent if p.name == "checkpoints" else p
    found = [base / n for n in names if (base / n).is_file()]
    found += sorted(base.glob(f"checkpoints/model_*_steps{suffix}"), key=checkpoint_steps, reverse=True)
    if not found:
        raise FileNotFoundError(f"{p}: a directory with no {', '.join(names)} or "
                                f"checkpoints/model_<steps>_steps{suffix}")
    best, best_steps, unreadable = None, -1, []
    for f in found:
        try:
            steps = steps_of(f)
        except ValueError as exc:  # passed over (with a warning below); the others may be fine
            unreadable.append(str(exc))
            continue
        if steps > best_steps:
            best, best_steps = f, steps
    if best is None:
        raise ValueError(f"{p}: none of its {what} can be read: {'; '.join(unreadable)}")
    for reason in unreadable:
        warnings.warn(f"passing over {reason}; using {best}", stacklevel=3)
    return best


def resolve_model_path(path: str | Path) -> Path:
    """The ``.zip`` a path names: the file itself, or of a run directory's ``model.zip``,
    ``interrupted.zip`` and ``checkpoints/model_*_steps.zip`` the one trained furthest (by
    its recorded step count; on a tie, in that order), so that a resumed run that was killed
    again resumes from its newest checkpoint, not from an older ``interrupted.zip``."""
    p = Path(path)
    if p.is_dir():
        return newest_readable(p, ("model.zip", "interrupted.zip"), ".zip",
                               lambda f: _num_timesteps(f, _read_data(f)))
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such model file")
    return p


def _num_timesteps(path: Path, data: dict[str, Any]) -> int:
    """The model's recorded robot-steps, an integer in ``[0, MAX_TIMESTEPS)``, or a
    ``ValueError`` naming the file."""
    steps = data.get("num_timesteps", 0)
    if not (isinstance(steps, int) and not isinstance(steps, bool)):
        raise ValueError(f"{path}: corrupt model file: num_timesteps = {steps!r} is not an integer")
    if not 0 <= steps < MAX_TIMESTEPS:
        raise ValueError(f"{path}: corrupt model file: num_timesteps = {steps!r} is out of range: "
                         f"allowed [0, 2**53)")
    return steps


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
    for key in ("n_worlds", "timesteps", "timesteps_done", "seed"):
        if key in meta and not (isinstance(meta[key], int) and not isinstance(meta[key], bool)):
            raise ValueError(f"{path}: wrong swarm_env metadata: {key} = {meta[key]!r} is not an integer")
    for key in ("timesteps", "timesteps_done"):
        if key in meta and not 0 <= meta[key] < MAX_TIMESTEPS:
            raise ValueError(f"{path}: wrong swarm_env metadata: {key} = {meta[key]!r} is out of range: "
                             "allowed [0, 2**53)")
    _num_timesteps(path, data)
    return data, meta


def _finite_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


#: the names a ``policy_kwargs`` expression may use besides literals, ``dict`` and ``list``
POLICY_NAMES = ("nn.ReLU", "nn.Tanh", "nn.ELU", "nn.LeakyReLU", "nn.SiLU", "nn.GELU", "nn.Sigmoid")


def parse_policy_kwargs(expr: str) -> dict[str, Any]:
    """Parse an rl-zoo3 ``policy_kwargs`` string such as
    ``dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)`` without ``eval``.

    The grammar: numbers, strings, ``True``/``False``/``None``, lists, tuples, ``{...}`` and
    ``dict(key=value, ...)``, and the activation names of :data:`POLICY_NAMES`. Anything else
    (a call, an attribute, an import) is a ``ValueError`` naming what was refused.
    """
    try:
        tree = ast.parse(expr, mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"policy_kwargs {expr!r}: not an expression ({exc.msg})") from None

    def refuse(node):
        raise ValueError(f"policy_kwargs {expr!r}: {ast.unparse(node)!r} is not allowed; use literals, "
                         f"dict(...), lists and {', '.join(POLICY_NAMES)}")

    def value(node):
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float, str, bool, type(None))):
            return node.value
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub) \
                and isinstance(node.operand, ast.Constant) and type(node.operand.value) in (int, float):
            return -node.operand.value
        if isinstance(node, (ast.List, ast.Tuple)):
            return [value(e) for e in node.elts]
        if isinstance(node, ast.Dict):
            if any(k is None for k in node.keys):
                refuse(node)
            keys = [value(k) for k in node.keys]
            for k, key in zip(node.keys, keys, strict=True):
                if not isinstance(key, str):  # {[1]: 2} would be "unhashable type" deep inside
                    raise ValueError(f"policy_kwargs {expr!r}: the key {ast.unparse(k)} is not a string; "
                                     "keys name SB3 policy arguments")
            return {key: value(v) for key, v in zip(keys, node.values, strict=True)}
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" \
                and not node.args and all(k.arg is not None for k in node.keywords):
            return {k.arg: value(k.value) for k in node.keywords}
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                and f"{node.value.id}.{node.attr}" in POLICY_NAMES:
            import torch.nn as nn

            return getattr(nn, node.attr)
        refuse(node)

    out = value(tree.body)
    if not isinstance(out, dict):
        raise ValueError(f"policy_kwargs {expr!r}: must be a dict, got {type(out).__name__}")
    return out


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
    except (ValueError, KeyError, TypeError, RuntimeError, OSError, EOFError, zipfile.BadZipFile,
            pickle.UnpicklingError, AttributeError, IndexError) as exc:  # e.g. random bytes in policy.pth
        raise ValueError(f"{path}: cannot be loaded as a {meta['algo'].upper()} model "
                         f"({_one_line(exc)})") from None
    return model, meta


def _one_line(exc: BaseException) -> str:
    """``exc`` as one line. torch's refusal of weights that are not plain tensors is cut to
    its reason: its advice to retry with ``weights_only=False`` would run the file's code."""
    text = " ".join(str(exc).split())
    if isinstance(exc, pickle.UnpicklingError):
        m = re.search(r"WeightsUnpickler error: (.*?)(?: Check the documentation|$)", text)
        return ("the network weights (policy.pth, ...) are corrupt or hold more than tensors: "
                f"{m.group(1) if m else text}")
    return f"{type(exc).__name__}: {text}"


def save_model(model: Any, path: Path) -> Path:
    """Save ``model`` to ``path`` atomically: write a temporary file beside it, then rename."""
    buf = io.BytesIO()
    model.save(buf)
    atomic_write_bytes(Path(path), buf.getvalue())
    return Path(path)


#: the arrays of an SB3 ``ReplayBuffer`` that :func:`save_replay_buffer` keeps
_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def replay_buffer_path(model_path: Path) -> Path:
    """Where the replay buffer of the model file ``model_path`` is kept:
    ``run/model.zip`` → ``run/model.replay_buffer.npz``."""
    model_path = Path(model_path)
    return model_path.with_name(model_path.stem + ".replay_buffer.npz")


def save_replay_buffer(model: Any, model_path: Path) -> Path:
    """Write ``model.replay_buffer``'s filled rows beside ``model_path`` (atomically), with
    the model's step count; returns the path. Saved from a callback (a checkpoint), the buffer
    lacks the transitions of the step being taken: SB3 counts a step before the callback and
    stores it after, so a resumed SAC misses those ``n_envs`` transitions."""
    import numpy as np

    buf = model.replay_buffer
    n = buf.buffer_size if buf.full else buf.pos
    arrays = {k: getattr(buf, k)[:n] for k in _BUFFER_ARRAYS if isinstance(getattr(buf, k, None), np.ndarray)}
    out = io.BytesIO()
    np.savez(out, pos=np.int64(buf.pos), full=np.bool_(buf.full), buffer_size=np.int64(buf.buffer_size),
             n_envs=np.int64(buf.n_envs), num_timesteps=np.int64(model.num_timesteps), **arrays)
    path = replay_buffer_path(model_path)
    atomic_write_bytes(path, out.getvalue())
    return path


def load_replay_buffer(model: Any, model_path: Path) -> str:
    """Fill a freshly loaded ``model.replay_buffer`` from the file beside ``model_path``.

    Returns a sentence for the user: what was loaded, or why the model resumes with an
    empty buffer (no file, a file of another step count or shape, a corrupt file); never
    raises for a bad buffer file, since the model itself is fine."""
    import numpy as np

    path = replay_buffer_path(model_path)
    if not path.is_file():
        return f"no {path.name} beside {model_path}: SAC resumes with an empty replay buffer"
    buf = model.replay_buffer
    try:
        with np.load(path, allow_pickle=False) as z:
            got = {k: z[k] for k in z.files}
        scalars = {k: int(got.pop(k)) for k in ("pos", "full", "buffer_size", "n_envs", "num_timesteps")}
        if scalars["num_timesteps"] != model.num_timesteps:
            raise ValueError(f"it is of step {scalars['num_timesteps']:,}, the model of "
                             f"{model.num_timesteps:,}")
        if (scalars["buffer_size"], scalars["n_envs"]) != (buf.buffer_size, buf.n_envs):
            raise ValueError(f"{scalars['buffer_size']} x {scalars['n_envs']} rows, the model's buffer "
                             f"{buf.buffer_size} x {buf.n_envs}")
        n = buf.buffer_size if scalars["full"] else scalars["pos"]
        for k, mine in ((k, getattr(buf, k, None)) for k in _BUFFER_ARRAYS):
            if not isinstance(mine, np.ndarray):
                continue
            if k not in got or got[k].shape != (n, *mine.shape[1:]) or got[k].dtype != mine.dtype:
                raise ValueError(f"its {k} has shape {got[k].shape if k in got else None}, "
                                 f"expected {(n, *mine.shape[1:])} {mine.dtype}")
        for k, mine in ((k, getattr(buf, k, None)) for k in _BUFFER_ARRAYS):
            if isinstance(mine, np.ndarray):
                mine[:n] = got[k]
        buf.pos, buf.full = scalars["pos"] % buf.buffer_size, bool(scalars["full"])
    except (ValueError, KeyError, OSError, EOFError, zipfile.BadZipFile) as exc:
        return f"{path}: not used ({exc}); SAC resumes with an empty replay buffer"
    return f"replay buffer of {n * buf.n_envs:,} transitions loaded from {path}"
