"""An exported PPO actor: its weights as arrays (``.npz``) and the compiled forward
pass of :mod:`policies.ppo.kernels`; no torch.

File format (``numpy.savez``, read with ``allow_pickle=False``): a ``meta``
entry holding a JSON object and the weights under torch's names, as saved:

* ``kind="attention"`` (our SB3 checkpoints, :class:`~policies.ppo.extractor.SocialAttentionExtractor`):
  meta ``dim``, ``n_neighbors``, ``n_obstacles``, ``embed_dim``, ``n_heads``,
  ``pos_scale``, ``vel_scale``, ``activation`` (of SB3's actor MLP); arrays
  ``own_scale``, ``own_net.{0,2}.{weight,bias}``, ``nbr_net.*`` (when
  ``n_neighbors`` > 0), ``obs_net.*`` (when ``n_obstacles`` > 0), ``null_key``,
  ``attn.in_proj_{weight,bias}``, ``attn.out_proj.{weight,bias}``,
  ``pi.<i>.{weight,bias}`` (the actor MLP's linear layers, in order),
  ``action.{weight,bias}`` (the mean action) and ``log_std``.
* ``kind="mlp"`` (TorchRL / RLlib actors): meta ``obs_size``, ``activation``,
  ``n_layers``; arrays ``mlp.<i>.{weight,bias}``, the last layer's outputs
  being the mean action (the first ``action_dim`` outputs, meta
  ``action_dim``), and ``log_std`` when known.

Both carry ``meta["action"]``: how the network's output becomes an action in
``[-1, 1]`` per axis before the agent's bound scales it: ``"clip"`` (SB3,
RLlib: the Gaussian mean clipped) or ``"tanh"`` (TorchRL's ``TanhNormal``:
``tanh`` of the location). Weights are stored as saved and run in float32
by the loops of :mod:`~policies.ppo.kernels` (same bits on any x86 machine).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from stt_env.sensing import ObsLayout

from . import kernels

FORMAT = 1
KINDS = ("attention", "mlp")
ACTION_MAPS = ("clip", "tanh")


class _Packer:
    """Slots of one flat float32 weight array and its ``(offset, rows, cols)`` table."""

    def __init__(self):
        self.parts, self.rows, self.offset = [], [], 0

    def add(self, a) -> None:
        a = np.asarray(a, np.float32)
        a2 = a.reshape(1, -1) if a.ndim < 2 else a
        self.parts.append(a2.ravel())
        self.rows.append((self.offset, a2.shape[0], a2.shape[1]))
        self.offset += a2.size

    def linear(self, weight, bias) -> None:
        """A torch ``Linear`` (weight ``(n_out, n_in)``) as ``(n_in, n_out)`` and its bias."""
        self.add(np.asarray(weight, np.float32).T)
        self.add(bias)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        W = np.ascontiguousarray(np.concatenate(self.parts) if self.parts else np.zeros(0, np.float32))
        return W, np.array(self.rows, np.int64).reshape(-1, 3)


def _layer_count(arrays: dict, prefix: str) -> int:
    n = 0
    while f"{prefix}.{n}.weight" in arrays:
        n += 1
    return n


class ActorNetwork:
    """An actor exported from a checkpoint, run by :func:`policies.ppo.kernels.policy_act`.

    ``arrays``: the weights under the names of the module docstring; ``meta``: the
    JSON object (``kind``, sizes, ``activation``, ``action``, ``source``).
    ``layout`` is the observation layout it reads (attention kind; ``None`` for
    an MLP, which reads a flat vector of ``meta["obs_size"]``).
    """

    def __init__(self, arrays: dict, meta: dict):
        meta = dict(meta)
        if meta.get("format", FORMAT) != FORMAT:
            raise ValueError(f"exported actor format {meta.get('format')!r}; this version reads {FORMAT}")
        kind = meta.get("kind")
        if kind not in KINDS:
            raise ValueError(f"exported actor kind {kind!r}; valid: {KINDS}")
        if meta.get("action", "clip") not in ACTION_MAPS:
            raise ValueError(f"exported actor action map {meta.get('action')!r}; valid: {ACTION_MAPS}")
        if meta.get("activation") not in kernels.ACTIVATIONS:
            raise ValueError(f"exported actor activation {meta.get('activation')!r}; "
                             f"valid: {sorted(kernels.ACTIVATIONS)}")
        self.meta = {"format": FORMAT, "action": "clip", **meta}
        self.arrays = {k: np.asarray(v) for k, v in arrays.items()}
        self.kind = kind
        try:
            self.W, self.T, ints, floats = self._attention() if kind == "attention" else self._mlp()
        except KeyError as err:
            raise ValueError(f"exported {kind} actor lacks the array {err.args[0]!r}") from None
        self._I = np.zeros(10, np.int64)
        self._I[[kernels.I_KIND, kernels.I_DIM, kernels.I_NBR, kernels.I_OBS, kernels.I_HEADS,
                 kernels.I_LAYERS, kernels.I_ACT]] = ints
        self._I[kernels.I_MAP] = kernels.MAP_TANH if self.meta["action"] == "tanh" else kernels.MAP_CLIP
        self._F = np.array([*floats, self.obs_size], np.float64)
        self._flag_cache: dict = {}
        self.log_std = np.asarray(self.arrays["log_std"], np.float64) if "log_std" in self.arrays else None

    # --- construction -----------------------------------------------------
    def _attention(self):
        a, m = self.arrays, self.meta
        d, K, M = int(m["dim"]), int(m["n_neighbors"]), int(m["n_obstacles"])
        E, H = int(m["embed_dim"]), int(m["n_heads"])
        if E % H:
            raise ValueError(f"embed_dim {E} is not a multiple of n_heads {H}")
        self.layout = ObsLayout(d, K, M)
        self.action_dim = int(np.asarray(a["action.weight"]).shape[0])
        tok = 2 * d + 2
        pack = _Packer()
        pack.add(a["own_scale"])
        pack.linear(a["own_net.0.weight"], a["own_net.0.bias"])
        pack.linear(a["own_net.2.weight"], a["own_net.2.bias"])
        for name, present in (("nbr_net", K > 0), ("obs_net", M > 0)):
            if present:
                pack.linear(a[f"{name}.0.weight"], a[f"{name}.0.bias"])
                pack.linear(a[f"{name}.2.weight"], a[f"{name}.2.bias"])
            else:  # never read: a layout without such slots
                pack.linear(np.zeros((E, tok)), np.zeros(E))
                pack.linear(np.zeros((E, E)), np.zeros(E))
        pack.add(np.asarray(a["null_key"]).reshape(E))
        w_in, b_in = np.asarray(a["attn.in_proj_weight"]), np.asarray(a["attn.in_proj_bias"])
        if w_in.shape != (3 * E, E):
            raise ValueError(f"attn.in_proj_weight has shape {w_in.shape}, expected {(3 * E, E)}")
        pack.linear(w_in[:E], b_in[:E])                       # W_q (in, out), b_q
        pack.add(w_in[E:2 * E])                               # W_k as torch has it (out, in)
        hd = E // H                                           # W_v per head: (E, hd) blocks, stacked
        wv = np.asarray(w_in[2 * E:], np.float32)
        pack.add(np.concatenate([wv[h * hd: (h + 1) * hd].T for h in range(H)]))
        pack.add(b_in[2 * E:])
        n_pi = _layer_count(a, "pi")
        layers = [(a[f"pi.{i}.weight"], a[f"pi.{i}.bias"]) for i in range(n_pi)]
        layers.append((a["action.weight"], a["action.bias"]))
        # the output projection folded into the layer that reads the features (float64, fixed order)
        w1, b1 = kernels.fold_output_projection(
            np.asarray(layers[0][0], np.float64), np.asarray(layers[0][1], np.float64),
            np.asarray(a["attn.out_proj.weight"], np.float64), np.asarray(a["attn.out_proj.bias"], np.float64), E)
        layers[0] = (w1, b1)
        for w, b in layers:
            pack.linear(w, b)
        W, T = pack.arrays()
        act = kernels.ACTIVATIONS[m["activation"]]
        return W, T, (kernels.KIND_ATTENTION, d, K, M, H, n_pi, act), (float(m["pos_scale"]), float(m["vel_scale"]))

    def _mlp(self):
        m = self.meta
        self.layout = None
        n = int(m["n_layers"])
        if n != _layer_count(self.arrays, "mlp"):
            raise ValueError(f"meta n_layers is {n}, the arrays hold {_layer_count(self.arrays, 'mlp')} layers")
        pack = _Packer()
        for i in range(n):
            pack.linear(self.arrays[f"mlp.{i}.weight"], self.arrays[f"mlp.{i}.bias"])
        W, T = pack.arrays()
        if int(T[0, 1]) != int(m["obs_size"]):
            raise ValueError(f"first layer reads {T[0, 1]} inputs, meta obs_size is {m['obs_size']}")
        self.action_dim = int(m["action_dim"])
        act = kernels.ACTIVATIONS[m["activation"]]
        return W, T, (kernels.KIND_MLP, self.action_dim, 0, 0, 0, n, act), (1.0, 1.0)

    # --- use --------------------------------------------------------------
    @property
    def obs_size(self) -> int:
        return self.layout.size if self.layout is not None else int(self.meta["obs_size"])

    def act(self, obs, src, dst, vectors=None, R=None, high=None, noise=None, normalize=True) -> np.ndarray:
        """``(B, action_dim)`` float32 actions of env observations ``obs`` ``(B, S_env)``
        (see :func:`policies.ppo.kernels.policy_act`): entries ``src`` of a row go to
        ``dst`` of the network's input; with ``R`` ``(B, d, d)`` the d-vectors starting
        at ``vectors`` are turned into the agents' frames and the actions back;
        ``high`` ``(B, d)`` the agents' bounds (default 1); ``noise`` added to the mean."""
        obs = np.ascontiguousarray(np.atleast_2d(obs), np.float64)
        B, d = obs.shape[0], self.action_dim
        I = self._flags(bool(normalize), R is not None)
        R = np.zeros((B, d, d)) if R is None else np.ascontiguousarray(R, np.float64)
        high = np.ones((B, d)) if high is None else np.ascontiguousarray(high, np.float64)
        noise = np.zeros((B, d)) if noise is None else np.ascontiguousarray(noise, np.float64)
        vectors = np.zeros(0, np.int64) if vectors is None else np.asarray(vectors, np.int64)
        return kernels.policy_act(obs, np.asarray(src, np.int64), np.asarray(dst, np.int64), vectors,
                                  R, high, noise, self.W, self.T, I, self._F)

    def _flags(self, normalize: bool, frame: bool) -> np.ndarray:
        """The integer parameters of :func:`~policies.ppo.kernels.policy_act` with these flags (cached)."""
        key = (normalize, frame)
        if key not in self._flag_cache:
            I = self._I.copy()
            I[kernels.I_NORMALIZE], I[kernels.I_FRAME] = normalize, frame
            self._flag_cache[key] = I
        return self._flag_cache[key]

    def mean(self, obs) -> np.ndarray:
        """``(B, action_dim)`` float32 mean actions (the network's raw output) of
        ``(B, obs_size)`` observations in its own layout."""
        obs = np.atleast_2d(np.asarray(obs, np.float64))
        if obs.shape[1] != self.obs_size:
            raise ValueError(f"observations have {obs.shape[1]} entries, the actor reads {self.obs_size}")
        idx = np.arange(self.obs_size)
        return self.act(obs, idx, idx, high=np.full((obs.shape[0], self.action_dim), np.inf), normalize=False)

    # --- files ------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write ``path`` (``.npz``): ``meta`` as JSON and the arrays, float32 as trained."""
        path = Path(path)
        np.savez(path, meta=np.array(json.dumps(self.meta, sort_keys=True)),
                 **{k: np.asarray(v) for k, v in self.arrays.items()})
        return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")

    @classmethod
    def load(cls, path: str | Path) -> "ActorNetwork":
        """Read an exported actor; ``ValueError`` naming the file when it is not one."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
            raise ValueError(f"exported PPO actor {path} could not be read ({type(err).__name__}: {err})") from None
        if "meta" not in arrays:
            raise ValueError(f"exported PPO actor {path} has no meta entry (not written by policies.ppo.export?)")
        try:
            meta = json.loads(str(arrays.pop("meta")))
        except json.JSONDecodeError as err:
            raise ValueError(f"exported PPO actor {path}: meta is not JSON ({err})") from None
        try:
            return cls(arrays, meta)
        except ValueError as err:
            raise ValueError(f"exported PPO actor {path}: {err}") from None
