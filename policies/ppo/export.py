"""Export a PPO checkpoint's actor to the torch-free ``.npz`` of :mod:`policies.ppo.network`.

    python -m policies.ppo.export in.zip [out.npz]          # SB3 (train/train_ppo.py)
    python -m policies.ppo.export policy.pt out.npz          # TorchRL (train/train_torchrl.py)
    python -m policies.ppo.export rllib_checkpoint/ out.npz  # RLlib (train/train_rllib.py)

Needs torch (and, for a ``.zip``, stable-baselines3). ``out`` defaults to
``in`` with the suffix ``.npz``; a JSON config is written beside it (the
training config of an SB3 checkpoint, copied; for TorchRL and RLlib the
record :func:`external_config` builds: world, layout, order, frame, action
repeat), so that ``make_policy("ppo", env, path=out)`` runs it without torch.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from .network import FORMAT, ActorNetwork

#: the SB3 modules whose weights an attention actor needs (features extractor prefix stripped)
_EXTRACTOR = "features_extractor."


def _np(t) -> np.ndarray:
    return t.detach().cpu().numpy().copy()


def _activation_name(module) -> str:
    name = type(module).__name__.lower()
    if name not in ("relu", "tanh"):
        raise ValueError(f"activation {type(module).__name__} is not supported (ReLU, Tanh)")
    return name


def _linear_chain(seq) -> tuple[list, str | None]:
    """The ``nn.Linear`` layers of a ``Linear, act, Linear, act, ...`` chain and its activation."""
    from torch import nn

    linears, acts = [], set()
    for module in seq:
        if isinstance(module, nn.Linear):
            linears.append(module)
        elif len(list(module.parameters())) == 0:
            acts.add(_activation_name(module))
        else:
            raise ValueError(f"unsupported layer {type(module).__name__} in the actor MLP")
    if len(acts) > 1:
        raise ValueError(f"mixed activations {sorted(acts)} in the actor MLP")
    return linears, (acts.pop() if acts else None)


def from_sb3(model) -> ActorNetwork:
    """The actor of an SB3 PPO ``model`` whose features extractor is
    :class:`~policies.ppo.extractor.SocialAttentionExtractor`."""
    from .extractor import SocialAttentionExtractor

    policy = model.policy
    fx = policy.features_extractor
    if not isinstance(fx, SocialAttentionExtractor):
        raise ValueError(f"features extractor {type(fx).__name__} is not SocialAttentionExtractor: "
                         "only the attention actor of train/train_ppo.py exports")
    if not getattr(policy, "share_features_extractor", True):
        raise ValueError("the actor has its own features extractor (share_features_extractor=False): "
                         "not supported")
    if getattr(policy, "squash_output", False) or getattr(policy, "use_sde", False):
        raise ValueError("squashed or state-dependent-exploration actors do not export")
    linears, act = _linear_chain(policy.mlp_extractor.policy_net)
    arrays = {k[len(_EXTRACTOR):]: _np(v) for k, v in policy.state_dict().items() if k.startswith(_EXTRACTOR)}
    for i, layer in enumerate(linears):
        arrays[f"pi.{i}.weight"], arrays[f"pi.{i}.bias"] = _np(layer.weight), _np(layer.bias)
    arrays["action.weight"], arrays["action.bias"] = _np(policy.action_net.weight), _np(policy.action_net.bias)
    arrays["log_std"] = _np(policy.log_std)
    meta = {"format": FORMAT, "kind": "attention", "source": "sb3", "dim": fx.dim,
            "n_neighbors": fx.n_neighbors, "n_obstacles": fx.n_obstacles,
            "embed_dim": int(fx.attn.embed_dim), "n_heads": int(fx.attn.num_heads),
            "pos_scale": fx.pos_scale, "vel_scale": fx.vel_scale,
            "activation": act or "identity", "action": "clip"}
    return ActorNetwork(arrays, meta)


def _mlp_network(linears, act: str, action_dim: int, source: str, action: str, log_std=None) -> ActorNetwork:
    arrays = {}
    for i, layer in enumerate(linears):
        arrays[f"mlp.{i}.weight"], arrays[f"mlp.{i}.bias"] = _np(layer.weight), _np(layer.bias)
    if log_std is not None:
        arrays["log_std"] = np.asarray(log_std, np.float32)
    meta = {"format": FORMAT, "kind": "mlp", "source": source, "obs_size": int(linears[0].in_features),
            "n_layers": len(linears), "action_dim": int(action_dim), "activation": act or "identity",
            "action": action}
    return ActorNetwork(arrays, meta)


def from_torchrl(path: str | Path) -> tuple[ActorNetwork, dict]:
    """The actor of a ``policy.pt`` of :mod:`train.train_torchrl` (a shared-parameter
    ``MultiAgentMLP`` giving the location and scale of a ``TanhNormal`` in the
    action box): ``(network, config)``. Its deterministic action is the box
    centre plus half its width times ``tanh(loc)`` (the mode of TorchRL's
    ``TanhNormal`` when ``tanh_loc`` is off), i.e. ``tanh(loc) * bound`` on the
    symmetric boxes of stt_env."""
    import torch

    saved = torch.load(str(path), map_location="cpu", weights_only=False)
    if not isinstance(saved, dict) or "actor" not in saved or "config" not in saved:
        raise ValueError(f"{path} is not a policy.pt of train/train_torchrl.py (no 'actor' and 'config')")
    state, config = saved["actor"], saved["config"]
    weights = sorted((k for k in state if k.endswith(".weight")), key=_layer_order)
    if not weights:
        raise ValueError(f"{path}: the actor state holds no linear layers")
    linears = []
    for key in weights:
        w, b = state[key], state[key[: -len("weight")] + "bias"]
        if w.ndim == 3:  # MultiAgentMLP with share_params keeps a leading agent axis of 1
            if w.shape[0] != 1:
                raise ValueError(f"{path}: {key} has {w.shape[0]} agent copies; only share_params=True exports")
            w, b = w[0], b[0]
        layer = torch.nn.Linear(w.shape[1], w.shape[0])
        layer.weight.data.copy_(w)
        layer.bias.data.copy_(b)
        linears.append(layer)
    act_dim = int(linears[-1].out_features) // 2  # NormalParamExtractor: loc, then scale
    net = _mlp_network(linears, "tanh", act_dim, "torchrl", "tanh")
    env_kw = {"scenario": config.get("scenario", "random_swap"), **(config.get("env_kw") or {})}
    if "n_agents" in config:
        env_kw["n_agents"] = config["n_agents"]
    return net, external_config(config, int(config.get("dim", 2)), env_kw, "torchrl", net.meta["obs_size"])


def _layer_order(key: str) -> tuple:
    """Sort key of parameter names by their numeric path (``...layers.0.weight`` <
    ``...layers.2.weight`` < ``...layers.10.weight``)."""
    return tuple(int(p) if p.isdigit() else p for p in key.split("."))


def from_rllib(path: str | Path, module_id: str = "shared") -> tuple[ActorNetwork, dict]:
    """The actor of an RLlib checkpoint of :mod:`train.train_rllib` (new API stack,
    default PPO ``RLModule``: an MLP encoder and a policy head giving a diagonal
    Gaussian): ``(network, config)``. Its deterministic action is the mean,
    clipped to ``[-1, 1]`` and scaled to the bound (RLlib's normalised actions)."""
    from ray.rllib.core.rl_module.rl_module import RLModule

    root = Path(path)
    module_dir = root / "learner_group" / "learner" / "rl_module" / module_id
    if not module_dir.is_dir():
        raise ValueError(f"{path} is not an RLlib algorithm checkpoint with a module {module_id!r} "
                         f"(no {module_dir})")
    module = RLModule.from_checkpoint(str(module_dir))
    encoder = getattr(module, "encoder", None)
    enc = getattr(encoder, "actor_encoder", None) or getattr(encoder, "encoder", None)  # separate or shared
    if enc is None or not hasattr(module, "pi"):
        raise ValueError(f"{path}: module {module_id!r} is not RLlib's default PPO module (encoder + pi head)")
    try:
        linears, act = _linear_chain([*enc.net.mlp, *module.pi.net.mlp])
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None
    free_log_std = bool(module.model_config.get("free_log_std", False)) if isinstance(
        getattr(module, "model_config", None), dict) else False
    if free_log_std:
        raise ValueError(f"{path}: free_log_std modules are not supported")
    act_dim = int(linears[-1].out_features) // 2  # diagonal Gaussian: mean, then log std
    net = _mlp_network(linears, act, act_dim, "rllib", "clip")
    record = root.parent / "train.json"
    if not record.exists():
        raise ValueError(f"{path}: no train.json beside the checkpoint (written by train/train_rllib.py); "
                         "it names the env the module was trained on")
    config = json.loads(record.read_text()).get("config", {})  # the env_config: dim and env keywords
    env_kw = {k: v for k, v in config.items() if k != "dim"}
    return net, external_config(config, int(config.get("dim", 2)), env_kw, "rllib", net.meta["obs_size"])


def external_config(config: dict, dim: int, env_kw: dict, source: str, obs_size: int) -> dict:
    """The JSON beside a converted TorchRL / RLlib actor: world, order of dynamics and
    observation layout of its training env (``env_kw`` in world ``dim``, rebuilt),
    world frame, one decision per step, actions normalised by the agent's bound."""
    from stt_env import nav2d_v0, nav3d_v0

    env = (nav2d_v0 if dim == 2 else nav3d_v0).parallel_env(**env_kw)
    lay = env.unwrapped.obs_layout
    if lay.size != obs_size:
        raise ValueError(f"the actor reads {obs_size} inputs, its training env ({env_kw}) observes {lay.size}")
    return {"source": source, "dim": dim, "order": int(np.atleast_1d(env.unwrapped.task.order)[0]),
            "obs_layout": {"dim": lay.dim, "n_neighbors": lay.n_neighbors, "n_obstacles": lay.n_obstacles,
                           "size": lay.size},
            "frame": "world", "action_repeat": 1, "normalize_actions": True,
            "env_kwargs": env_kw, "trained_config": config}


def export(src: str | Path, out: str | Path | None = None) -> Path:
    """Export checkpoint ``src`` (SB3 ``.zip``, TorchRL ``.pt``, RLlib checkpoint
    directory) to ``out`` (``.npz``, default beside ``src``) and its JSON config."""
    from .files import load_checkpoint, load_config

    src = Path(src)
    if not src.exists():
        raise ValueError(f"no checkpoint at {src}")
    if src.is_dir():
        net, config = from_rllib(src)
        default_out = src.with_suffix(".npz") if src.name != "checkpoint" else src.parent / "policy.npz"
    elif src.suffix == ".pt":
        net, config = from_torchrl(src)
        default_out = src.with_suffix(".npz")
    elif src.suffix == ".zip":
        net, config = from_sb3(load_checkpoint(src)), load_config(src)
        default_out = src.with_suffix(".npz")
    else:
        raise ValueError(f"{src}: not an SB3 .zip, a TorchRL .pt or an RLlib checkpoint directory")
    out = Path(out) if out is not None else default_out
    if out.suffix != ".npz":
        raise ValueError(f"output {out} must end in .npz")
    net.save(out)
    if config and out.with_suffix(".json").resolve() != src.with_suffix(".json").resolve():
        out.with_suffix(".json").write_text(json.dumps(config, indent=2, default=str) + "\n")
    return out


def main(argv: list[str] | None = None) -> Path:
    ap = argparse.ArgumentParser(prog="python -m policies.ppo.export", description=__doc__.split("\n\n")[0])
    ap.add_argument("src", help="SB3 .zip, TorchRL policy.pt or RLlib checkpoint directory")
    ap.add_argument("out", nargs="?", default=None, help="output .npz (default: beside src)")
    args = ap.parse_args(argv)
    out = export(args.src, args.out)
    print(f"wrote {out}" + (f" and {out.with_suffix('.json')}" if out.with_suffix(".json").exists() else ""))
    return out


if __name__ == "__main__":
    main()
