"""The training backends of ``train.py``: plug-ins behind one small interface.

A backend is a name in :data:`BACKENDS` and the functions it offers, each named as
``"module:function"`` and imported only when called: this module imports no backend, and
the shared code (the command line :mod:`baselines.train_cli`, :mod:`baselines.policies`,
the run directory's modules) reaches a backend only through it. A backend's module imports
the shared code, never the other way round.

===========  ==========================================================================
``train``    ``train(args, given, argv, prefix="") -> exit status``: one run of train.py's
             parsed command line (``given``: the flags set on it), fresh or ``--resume``\\ d;
             it saves its run directory, checkpoints and final model in its own format, and
             raises ``UsageError`` or ``ValueError`` for what it refuses (the command line
             makes them one line, exit status 2)
``is_run``   ``is_run(path) -> bool``: whether a model file or run directory is this
             backend's; ``None`` for the backend that takes what no other claims (sb3)
``load``     ``load(path, task=None) -> LearnedPolicy``: the trained policy, checked against
             ``task``; it acts with ``act(obs (M, D)) -> (M, 2)``
             (:class:`baselines.policies.LearnedPolicy`)
``finished`` ``finished(total) -> test``: a seed directory's test for
             :func:`baselines.multiseed.seed_status` (``--seeds``); ``None``: no ``--seeds``
===========  ==========================================================================

Besides, what the command line needs to know of it: the ``--algo`` it trains by default,
the algorithms that only it trains (the others refuse them at once, naming it), and the
flags it has no use for (refused, not dropped).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["Backend", "BACKENDS", "function", "backend_of"]

#: the flags of the SB3 backend's ``--seeds`` and evaluation while training
_SB3_ONLY = frozenset({"seeds", "eval_every", "eval_seeds", "eval_seconds", "progress_every"})


@dataclass(frozen=True)
class Backend:
    """One backend: its name, its functions (``"module:function"``, see the module's table)
    and what the command line needs to know of it."""

    name: str
    train: str
    load: str
    is_run: str | None = None
    finished: str | None = None
    default_algo: str = "ppo"
    only_here: tuple[str, ...] = ()  # the --algo values no other backend trains
    unused_flags: frozenset[str] = frozenset()  # train.py flags it has no use for

    def call(self, what: str, *args: Any, **kwargs: Any) -> Any:
        """Call the backend's ``what`` (``"train"``, ``"load"``, ...) with ``args``."""
        spec = getattr(self, what)
        if spec is None:
            raise ValueError(f"backend {self.name!r} has no {what}")
        return function(spec)(*args, **kwargs)


#: the backends by name, in the order ``--backend`` lists them (the first is the default)
BACKENDS: dict[str, Backend] = {b.name: b for b in (
    Backend("sb3", train="baselines.training:train_from_args", load="baselines.policies:load_sb3_policy",
            finished="baselines.training:seed_finished",
            unused_flags=frozenset({"ray_address", "num_env_runners"})),
    Backend("rllib", train="baselines.rllib_backend:train_from_args",
            load="baselines.rllib_backend:load_rllib_run",
            is_run="baselines.rllib_backend:is_rllib_run",
            unused_flags=frozenset({"progress_bar", "torch_threads", "save_replay_buffer"}) | _SB3_ONLY),
    Backend("torchrl", train="baselines.torchrl_backend:train_from_args",
            load="baselines.torchrl_backend:load_torchrl_policy",
            is_run="baselines.torchrl_backend:is_torchrl_run",
            default_algo="mappo", only_here=("mappo", "ippo"),
            unused_flags=frozenset({"ray_address", "num_env_runners", "progress_bar", "tensorboard",
                                    "save_replay_buffer"}) | _SB3_ONLY),
)}


def function(spec: str) -> Callable[..., Any]:
    """The function ``"module:function"`` names, its module imported now."""
    module, _, name = spec.partition(":")
    return getattr(importlib.import_module(module), name)


def backend_of(path: str | Path) -> Backend:
    """The backend whose model file or run directory ``path`` is: the first whose ``is_run``
    says so, else the one without an ``is_run`` (sb3, whose loader names what is wrong)."""
    for b in BACKENDS.values():
        if b.is_run is not None and b.call("is_run", Path(path)):
            return b
    return next(b for b in BACKENDS.values() if b.is_run is None)
