"""``make_policy("ppo", env)``: a PPO checkpoint as a policy, without torch.

The shipped checkpoints are exported actors (``<name>.npz``, :mod:`policies.ppo.network`)
run by the compiled forward pass of :mod:`policies.ppo.kernels`: no torch or
stable-baselines3 is imported, and the same observations give the same
actions on any x86 machine. ``path=`` also takes an SB3 ``.zip`` saved by
``train/train_ppo.py`` (loaded with torch and SB3, then run by the same
forward pass), a TorchRL ``policy.pt`` of ``train/train_torchrl.py`` or an
RLlib checkpoint directory of ``train/train_rllib.py`` (converted on load,
torch needed; ``python -m policies.ppo.export`` writes the ``.npz`` once).
``backend="torch"`` runs an SB3 checkpoint's own torch network instead
(during training, for an in-memory ``model=``, that is the default).

A checkpoint comes with ``<name>.json``, the training config written by
``train/train_ppo.py``; the policy reads from it how actions were scaled and
how often the policy decided (``action_repeat``), and holds each action that
many env steps by default, as in training, and in which frame it saw its
observations (``frame``: ``"world"``, or ``"target"`` for the target-aligned
frames of :mod:`policies.ppo.frames`, fixed at reset).

Any layout, one checkpoint: the network's observation layout (``dim``, ``K``
neighbour and ``M`` obstacle slots) comes from the checkpoint; the env's
observation is re-packed into it (:mod:`policies.ppo.repack`: the K nearest
neighbour and M nearest obstacle tokens, masked padding where the env has
fewer), so a checkpoint runs at any ``n_agents``, ``obs_neighbors`` and
``obs_obstacles`` of its world. A checkpoint used in the other world, or on
agents of another order of dynamics (1: velocity actions, 2: acceleration
actions; config ``order``), is a ``ValueError``; so is one that never saw
obstacles (no obstacle slots, or a training record without any) in an env
that has some, unless ``allow_unseen_obstacles=True``.

Without ``path=``, :func:`default_checkpoint` picks the shipped checkpoint of the
env's world (:data:`SHIPPED`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..base import TaskPolicy
from stt_env.sensing import ObsLayout

from .frames import action_to_world, check_frame, target_rotations, to_frame, vector_starts
from .files import load_checkpoint, load_config
from .network import ActorNetwork
from .repack import repack, repack_index

CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"
#: the shipped checkpoint of each world (dim -> exported actor; the SB3 ``.zip`` it came from lies beside)
SHIPPED = {2: CHECKPOINT_DIR / "ppo_random_swap_2d.npz", 3: CHECKPOINT_DIR / "ppo_random_swap_3d.npz"}
DEFAULT_CHECKPOINT = SHIPPED[2]
#: order of dynamics of checkpoints whose config predates the ``order`` key: their world's default
WORLD_ORDER = {2: 1, 3: 2}
BACKENDS = ("numpy", "torch")


def load_actor(path: Path) -> tuple[ActorNetwork, dict, object]:
    """``(exported actor, config, SB3 model or None)`` of a checkpoint file: an
    exported ``.npz``, an SB3 ``.zip`` (torch), a TorchRL ``.pt`` or an RLlib
    checkpoint directory (converted, torch)."""
    if path.is_dir() or path.suffix == ".pt":
        from .export import from_rllib, from_torchrl

        try:
            net, config = from_rllib(path) if path.is_dir() else from_torchrl(path)
        except ImportError as err:
            raise ValueError(f"converting {path} needs torch (and ray for RLlib): {err}; or export it "
                             f"where they are installed: python -m policies.ppo.export {path} out.npz") from None
        return net, {**config, **load_config(path)} if not path.is_dir() else config, None
    if path.suffix == ".npz":
        return ActorNetwork.load(path), load_config(path), None
    if path.suffix == ".zip":
        config = load_config(path)
        model = load_checkpoint(path)
        return None, config, model
    raise ValueError(f"PPO checkpoint {path}: expected an exported .npz, an SB3 .zip, a TorchRL .pt or an "
                     "RLlib checkpoint directory")


def resolve_path(path: str | Path) -> Path:
    """``path`` as given, or with ``.npz`` / ``.zip`` added when it names neither; ``ValueError`` if absent."""
    path = Path(path)
    if path.exists():
        return path
    for suffix in (".npz", ".zip"):
        if path.suffix not in (".npz", ".zip", ".pt") and path.with_suffix(suffix).exists():
            return path.with_suffix(suffix)
    raise ValueError(f"no PPO checkpoint at {path}")


def default_checkpoint(env) -> Path:
    """The shipped checkpoint for ``env``'s world (2D or 3D)."""
    dim = int(env.unwrapped.obs_layout.dim)
    if dim not in SHIPPED:
        raise ValueError(f"no shipped PPO checkpoint for the {dim}D world; pass path= "
                         f"(shipped: {', '.join(f'{d}D' for d in sorted(SHIPPED))})")
    return SHIPPED[dim]


def network_layout(net, config: dict) -> ObsLayout:
    """The observation layout a network was trained on: an exported attention
    actor's or SB3 attention extractor's sizes, else the ``obs_layout`` of its
    training config."""
    if isinstance(net, ActorNetwork) and net.layout is not None:
        return net.layout
    fx = getattr(getattr(net, "policy", None), "features_extractor", None)
    if fx is not None and all(hasattr(fx, a) for a in ("dim", "n_neighbors", "n_obstacles")):
        return ObsLayout(int(fx.dim), int(fx.n_neighbors), int(fx.n_obstacles))
    if "obs_layout" in config:
        lay = config["obs_layout"]
        return ObsLayout(int(lay["dim"]), int(lay["n_neighbors"]), int(lay["n_obstacles"]))
    raise ValueError("cannot tell the checkpoint's observation layout: no attention extractor and "
                     "no obs_layout in its config")


def check_world(net: ObsLayout, config: dict, env) -> None:
    """ValueError unless the checkpoint's world and order of dynamics are the env's."""
    base = env.unwrapped
    if net.dim != base.obs_layout.dim:
        raise ValueError(f"checkpoint was trained in the {net.dim}D world, env is {base.obs_layout.dim}D; "
                         f"use a {base.obs_layout.dim}D checkpoint")
    trained = int(config.get("order", WORLD_ORDER[net.dim]))
    orders = {int(o) for o in np.atleast_1d(base.task.order)}
    if orders != {trained}:
        kind = {1: "velocity", 2: "acceleration"}
        raise ValueError(f"checkpoint was trained with order {trained} ({kind.get(trained)} actions), "
                         f"env agents have order {sorted(orders)}; use a checkpoint of that order")


def trained_with_obstacles(config: dict) -> bool | None:
    """Whether a training config's episodes had obstacles: ``--obstacle-mix`` with a
    positive count, or an env (``env_kwargs``) whose scenario has obstacles;
    ``None`` when the config does not say (no record)."""
    mix = config.get("obstacle_mix")
    if mix:
        return max(int(m) for m in mix) > 0
    env_kw = config.get("env_kwargs")
    if not isinstance(env_kw, dict) or "scenario" not in env_kw:
        return None
    from stt_env import scenarios

    name = env_kw["scenario"]
    own = {k: v for k, v in env_kw.items() if k in scenarios.valid_kwargs(name)}
    try:
        return scenarios.make(name, dim=config.get("dim"), rng=0, **own).obstacles.m > 0
    except (ValueError, TypeError):
        return None


def check_obstacles(net: ObsLayout, config: dict, env, where: str) -> None:
    """ValueError when ``env`` has obstacles and the checkpoint never saw any: it has
    no obstacle slots (``M = 0``), or its training record has no obstacles."""
    m = int(env.unwrapped.task.obstacles.m)
    if m == 0:
        return
    if net.n_obstacles == 0:
        why = "its observation has no obstacle tokens (trained with obs_obstacles=0)"
    elif trained_with_obstacles(config) is False:
        why = "its training episodes had no obstacles"
    else:
        return
    raise ValueError(
        f"PPO checkpoint {where} cannot see obstacles: {why}, and this env "
        f"(scenario {env.unwrapped.scenario_name!r}) has {m}; it would drive into them. Use a checkpoint "
        "trained with obstacles (train/train_ppo.py --obstacle-mix 0,4,8 --env-kw obs_obstacles=8), or "
        "pass allow_unseen_obstacles=True to run it anyway")


class PPOPolicy(TaskPolicy):
    """Parameter-shared PPO actor: one batched forward pass for all live agents.

    path: an exported ``.npz``, an SB3 ``.zip``, a TorchRL ``.pt`` or an RLlib
    checkpoint directory (default: the shipped checkpoint of the env's world).
    model: an in-memory SB3 ``PPO`` model instead of a path (used during training).
    backend: ``"numpy"`` (the compiled forward pass; default unless ``model`` is
    given) or ``"torch"`` (the SB3 model's own, for SB3 checkpoints).
    deterministic: mean action (default) or a sample (``seed`` seeds the numpy
    backend's noise).
    action_repeat: env steps each decision is held (default: the training value).
    frame: observation frame the network was trained in (default: the training value).
    config: training config of an in-memory model (``order``, ...; default ``{}``).
    allow_unseen_obstacles: run a checkpoint that never saw obstacles in an env with
    obstacles (refused by default: nothing keeps it off them).

    ``net_layout`` is the network's observation layout; ``layout`` the env's.
    """

    def __init__(self, env, path: str | Path | None = None, model=None,
                 device: str = "cpu", deterministic: bool = True, action_repeat: int | None = None,
                 normalize_actions: bool | None = None, frame: str | None = None,
                 config: dict | None = None, backend: str | None = None,
                 allow_unseen_obstacles: bool = False, seed: int | None = None):
        super().__init__(env)
        config = dict(config or {})
        if backend is not None and backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        backend = backend or ("torch" if model is not None else "numpy")
        net = None
        if model is None:
            path = resolve_path(path if path is not None else default_checkpoint(env))
            if backend == "torch" and path.suffix != ".zip":
                raise ValueError(f"backend='torch' runs SB3 .zip checkpoints; {path} is not one")
            net, loaded, model = load_actor(path)
            config = {**loaded, **config}
        if backend == "numpy" and net is None:
            from .export import from_sb3

            net = from_sb3(model)
        self.model = model if backend == "torch" else None
        self.network = net if backend == "numpy" else None
        self.path, self.config, self.backend = path, config, backend
        self.net_layout = network_layout(net if backend == "numpy" else model, config)
        check_world(self.net_layout, config, env)
        if not allow_unseen_obstacles:
            check_obstacles(self.net_layout, config, env, str(path) if path is not None else "(in memory)")
        size = self.network.obs_size if backend == "numpy" else int(np.prod(model.observation_space.shape))
        if size != self.net_layout.size:
            raise ValueError(f"checkpoint observation size {size} does not match its layout "
                             f"{self.net_layout} (size {self.net_layout.size})")
        self.deterministic = bool(deterministic)
        self._rng = np.random.default_rng(seed)
        if not self.deterministic and backend == "numpy" and self.network.log_std is None:
            raise ValueError("deterministic=False needs the actor's log_std, which this checkpoint lacks")
        self.action_repeat = int(action_repeat or config.get("action_repeat", 1))
        self.normalize_actions = bool(config.get("normalize_actions", True)
                                      if normalize_actions is None else normalize_actions)
        self.frame = check_frame(frame or config.get("frame", "world"))
        base = env.unwrapped
        self._index = {a: k for k, a in enumerate(self.agents)}
        self._high_rows = np.stack([np.asarray(base.action_space(a).high, np.float64) for a in self.agents])
        self._repack_index = repack_index(self.layout, self.net_layout)
        self._vectors = vector_starts(self.net_layout)
        n, d = self._high_rows.shape
        self._frame_rows = np.zeros((n, d, d))
        # the action each agent holds (row = agent index), and whether it holds one yet
        self._held, self._holds = np.zeros((n, d), np.float32), np.zeros(n, bool)
        self._count, self._frames = 0, {}

    def reset(self, obs: dict, infos: dict) -> None:
        super().reset(obs, infos)
        self._count, self._frames = 0, {}
        self._holds[:] = False
        self._fix_frames(obs)

    def _fix_frames(self, obs: dict) -> None:
        """Target-aligned frame of every agent not seen yet this episode (from its first
        observation), kept by agent and in ``self._frame_rows`` (row = agent index)."""
        if len(self._frames) == len(self.agents):
            return
        new = [a for a in obs if a not in self._frames]
        if self.frame == "target" and new:
            R = target_rotations(self.layout, np.stack([obs[a] for a in new]))  # own block: any layout
            self._frames.update(zip(new, R))
            self._frame_rows[[self._index[a] for a in new]] = R

    def _torch_actions(self, batch: np.ndarray) -> np.ndarray:
        """``(B, d)`` network actions of a batch in the network's layout (torch backend):
        clipped to ``[-1, 1]`` with normalised actions, raw otherwise."""
        import torch as th

        with th.no_grad():  # one forward pass for all agents
            dist = self.model.policy.get_distribution(
                th.as_tensor(batch.astype(np.float32), device=self.model.device))
            raw = dist.get_actions(deterministic=self.deterministic).cpu().numpy()
        raw = np.asarray(raw, np.float64).reshape(len(batch), -1)
        return np.clip(raw, -1.0, 1.0) if self.normalize_actions else raw

    def _decide(self, rows, obs: dict, stacked: np.ndarray) -> np.ndarray:
        """``(B, d)`` float32 world-frame actions of the agents of index ``rows`` (a list,
        or a slice of all; observations ``stacked`` in their order): one batched pass."""
        high = self._high_rows[rows]
        R = None
        if self.frame == "target":
            self._fix_frames(obs)
            R = self._frame_rows[rows]
        if self.backend == "numpy":
            noise = None
            if not self.deterministic:
                noise = np.exp(self.network.log_std) * self._rng.standard_normal(high.shape)
            return self.network.act(stacked, *self._repack_index, self._vectors, R, high, noise,
                                    self.normalize_actions)
        batch = repack(stacked.astype(np.float64), self.layout, self.net_layout)
        if R is not None:
            batch = to_frame(self.net_layout, batch, R)
        u = self._torch_actions(batch)
        u = u * high if self.normalize_actions else u
        if R is not None:
            u = action_to_world(u, R)
        return np.clip(u, -high, high).astype(np.float32)

    def act(self, obs: dict) -> dict:
        stacked = self.check(obs)  # (B, size) in the order of obs
        agents = list(obs)
        # the agents' rows of the per-agent arrays: all of them (a slice, no copy) or a list
        rows = slice(None) if agents == self.agents else [self._index[a] for a in agents]
        if self._count % self.action_repeat == 0 or not self._holds[rows].all():
            held = self._decide(rows, obs, stacked)   # a new array: the caller may keep its rows
            self._held[rows] = held
            self._holds[rows] = True
        else:
            held = self._held[rows]                   # a copy, likewise
        self._count += 1
        return dict(zip(agents, held))
