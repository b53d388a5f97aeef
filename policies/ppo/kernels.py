"""Compiled forward passes of the exported PPO actors, the same bits on any x86 machine.

Plain loops compiled by numba without ``fastmath``: no fused multiply-add
contraction, no reassociation, no BLAS, and ``exp`` / ``tanh`` computed here
from +, -, *, /, ``floor`` and ``ldexp`` (all exact or correctly rounded in
IEEE 754) instead of the C library, whose results may depend on the CPU's
instruction set. Every sum runs in the order the loops state, so the same
inputs give the same outputs whatever vector width the compiler picks (it may
vectorise across outputs, never across a sum). Layers run in float32 as trained
(weights as saved), all rows of a batch through a layer at once (:func:`_gemm`);
observations, frames, token distances, the softmax and the action map in
float64. A row's result does not depend on the other rows of its batch.

One call, :func:`policy_act`, takes the env's observations of all live
agents and returns their actions: re-packing into the network's layout
(:mod:`policies.ppo.repack`), the target-aligned frame
(:mod:`policies.ppo.frames`), the forward pass, the action map and bounds.

Weights live in one flat float32 array ``W``; row ``k`` of the int64 table
``T`` is ``(offset, rows, cols)`` of slot ``k`` (the ``SLOT_*`` constants;
:mod:`policies.ppo.network` builds them). Matrices are stored ``(n_in,
n_out)``, the transpose of torch's ``Linear.weight``, so the inner loop of a
layer runs over its outputs and adds the inputs' terms in input order, then
the bias.

The attention (:class:`~policies.ppo.extractor.SocialAttentionExtractor`) is
computed with its algebra folded, same value in fewer operations: the score
of key ``k`` in head ``h`` is ``(W_k,h^T q_h) . k`` plus a term the same for
every key (it cancels in the softmax); the head's output is ``W_v,h (sum_l w_l
k_l) + b_v,h`` (the weights sum to one), and the output projection is folded
into the actor's first layer when the actor is loaded
(:func:`fold_output_projection`).
Masked slots are skipped: they get no weight, whatever they hold; the null
key is always there.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

_JIT = dict(cache=True, error_model="numpy", nogil=True)
# helpers inlined at numba-IR level: no call, and no reference counting of their array arguments
_JIT_INLINE = dict(_JIT, inline="always")

RELU, TANH, IDENTITY = 0, 1, 2
ACTIVATIONS = {"relu": RELU, "tanh": TANH, "identity": IDENTITY}
KIND_ATTENTION, KIND_MLP = 0, 1
MAP_CLIP, MAP_TANH = 0, 1

# slots of the attention actor's table T (then the actor MLP's layers, weight and bias each, then the mean)
(SLOT_OWN_SCALE, SLOT_OWN_W0, SLOT_OWN_B0, SLOT_OWN_W1, SLOT_OWN_B1,
 SLOT_NBR_W0, SLOT_NBR_B0, SLOT_NBR_W1, SLOT_NBR_B1,
 SLOT_OBS_W0, SLOT_OBS_B0, SLOT_OBS_W1, SLOT_OBS_B1,
 SLOT_NULL, SLOT_WQ, SLOT_BQ, SLOT_WK, SLOT_WV, SLOT_BV) = range(19)
SLOT_LAYERS = 19
# the integer parameters I of policy_act
I_KIND, I_DIM, I_NBR, I_OBS, I_HEADS, I_LAYERS, I_ACT, I_MAP, I_NORMALIZE, I_FRAME = range(10)

_LN2_HI = 6.93147180369123816490e-01   # fdlibm's split of ln 2: k * _LN2_HI is exact for |k| < 2^11
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e+00
_F32 = np.float32
# Eigen's ptanh (float32): numerator (odd) and denominator (even) coefficients
_TANH_P = tuple(_F32(c) for c in (4.89352455891786e-03, 6.37261928875436e-04, 1.48572235717979e-05,
                                  5.12229709037114e-08, -8.60467152213735e-11, 2.00018790482477e-13,
                                  -2.76076847742355e-16))
_TANH_Q = tuple(_F32(c) for c in (4.89352518554385e-03, 2.26843463243900e-03, 1.18534705686654e-04,
                                  1.19825839466702e-06))
_EXP_DEGREE = 13   # Taylor remainder (ln2/2)^14 / 14! < 5e-18: float64 accuracy
_EXP_TAYLOR = tuple(1.0 / math.factorial(k) for k in range(_EXP_DEGREE + 1))  # 1/k!
_EXP_TAYLOR_F32 = _EXP_TAYLOR[:9]   # degree 8: remainder (ln2/2)^9 / 9! < 3e-10, below float32's 6e-8


@njit(**_JIT_INLINE)
def _exp(x, c):
    """e^x: x = k ln2 + r, |r| <= ln2 / 2, e^r by the Taylor polynomial of
    coefficients ``c`` (1/i!, Horner), times 2^k."""
    if x != x:
        return x
    if x < -745.2:
        return 0.0
    if x > 709.7:
        return np.inf
    k = math.floor(x * _INV_LN2 + 0.5)
    r = (x - k * _LN2_HI) - k * _LN2_LO
    deg = len(c) - 1
    p = c[deg]
    for i in range(deg - 1, -1, -1):
        p = p * r + c[i]
    return math.ldexp(p, int(k))


@njit(**_JIT_INLINE)
def exp(x):
    """e^x to a few ulp (degree 13)."""
    return _exp(x, _EXP_TAYLOR)


@njit(**_JIT_INLINE)
def exp_f32(x):
    """e^x to 3e-10 relative (degree 8): for results rounded to float32."""
    return _exp(x, _EXP_TAYLOR_F32)


@njit(**_JIT_INLINE)
def tanh(x):
    """tanh x = sign(x) (1 - e) / (1 + e), e = exp(-2 |x|); x - x^3/3 near 0."""
    a = abs(x)
    if a < 1e-5:
        return x - x * x * x / 3.0
    if a > 20.0:
        t = 1.0
    else:
        e = exp(-2.0 * a)
        t = (1.0 - e) / (1.0 + e)
    return t if x >= 0.0 else -t


@njit(**_JIT_INLINE)
def _mat(W, T, k):
    """Slot ``k`` of the flat weights as a ``(rows, cols)`` view."""
    off, rows, cols = T[k, 0], T[k, 1], T[k, 2]
    return W[off: off + rows * cols].reshape((rows, cols))


@njit(**_JIT_INLINE)
def _vec(W, T, k):
    """Slot ``k`` of the flat weights as a flat view."""
    off = T[k, 0]
    return W[off: off + T[k, 1] * T[k, 2]]


@njit(**_JIT_INLINE)
def tanh32(v):
    """float32 tanh: the rational approximation of Eigen's ``ptanh`` (odd degree 13
    over even degree 6, input clamped to [-9, 9]; |error| < 4e-7 against the exact
    tanh), and ``v`` itself for |v| < 4e-4. Branch free, so a layer's outputs
    run through it in vector registers."""
    c = min(max(v, _F32(-9.0)), _F32(9.0))
    c2 = c * c
    a = _TANH_P
    num = c2 * a[6] + a[5]
    for k in range(4, -1, -1):
        num = c2 * num + a[k]
    num = c * num
    b = _TANH_Q
    den = c2 * b[3] + b[2]
    den = c2 * den + b[1]
    den = c2 * den + b[0]
    r = num / den
    return v if abs(v) < _F32(4e-4) else r


@njit(**_JIT_INLINE)
def _activate(y, b, act):
    """``y = act(y + b)`` in place."""
    n_out = y.shape[0]
    if act == RELU:
        for j in range(n_out):
            v = y[j] + b[j]
            y[j] = v if v > 0.0 else _F32(0.0)
    elif act == TANH:
        for j in range(n_out):
            y[j] = tanh32(y[j] + b[j])
    else:
        for j in range(n_out):
            y[j] = y[j] + b[j]


@njit(**_JIT_INLINE)
def _gemm(X, wt, Y):
    """``Y[r, j] += sum_i X[r, i] wt[i, j]`` for every row, the terms in input order,
    eight inputs at a time for all rows before the next eight: one store of ``Y``
    per eight terms, the rows' chains of additions side by side (independent), the
    eight weight rows in cache. Skipping zero inputs would give the same bits (adding
    ``0 * w`` leaves a sum unchanged) but not more speed."""
    n_in, n_out = wt.shape
    t = 0
    while t + 8 <= n_in:
        for r in range(X.shape[0]):
            x0, x1, x2, x3 = X[r, t], X[r, t + 1], X[r, t + 2], X[r, t + 3]
            x4, x5, x6, x7 = X[r, t + 4], X[r, t + 5], X[r, t + 6], X[r, t + 7]
            for j in range(n_out):
                Y[r, j] = (((((((Y[r, j] + x0 * wt[t, j]) + x1 * wt[t + 1, j]) + x2 * wt[t + 2, j])
                             + x3 * wt[t + 3, j]) + x4 * wt[t + 4, j]) + x5 * wt[t + 5, j])
                           + x6 * wt[t + 6, j]) + x7 * wt[t + 7, j]
        t += 8
    while t < n_in:
        for r in range(X.shape[0]):
            x0 = X[r, t]
            for j in range(n_out):
                Y[r, j] = Y[r, j] + x0 * wt[t, j]
        t += 1


@njit(**_JIT_INLINE)
def _batch(X, W, T, slot, act, Y):
    """``Y[r] = act(X[r] W + b)`` for every row (weights ``slot``, bias ``slot + 1``),
    all rows at once (:func:`_gemm`)."""
    for r in range(Y.shape[0]):
        for j in range(Y.shape[1]):
            Y[r, j] = 0.0
    _gemm(X, _mat(W, T, slot), Y)
    b = _vec(W, T, slot + 1)
    for r in range(Y.shape[0]):
        _activate(Y[r], b, act)


@njit(**_JIT_INLINE)
def _token_features(x, off, d, pos_scale, vel_scale, obstacle, feat):
    """The extractor's token input from a float64 row: rel_pos / ps, rel_vel / vs,
    the scalar (social index; an obstacle's radius / ps), the distance / ps (an
    obstacle's: to its surface)."""
    sq = 0.0
    for i in range(d):
        p = x[off + i] / pos_scale
        feat[i] = p
        sq += p * p
        feat[d + i] = x[off + d + i] / vel_scale
    scalar = x[off + 2 * d]
    dist = math.sqrt(sq)
    if obstacle:
        scalar = scalar / pos_scale
        dist = dist - scalar
    feat[2 * d] = scalar
    feat[2 * d + 1] = dist


@njit(**_JIT_INLINE)
def _attention_means(X, W, T, I, F):
    """``(B, d)`` float32 mean actions of float64 rows ``X`` ``(B, size)`` in the
    network's layout: SocialAttentionExtractor, then the actor MLP."""
    f32 = np.float32
    B = X.shape[0]
    d, n_nbr, n_obs, n_heads = I[I_DIM], I[I_NBR], I[I_OBS], I[I_HEADS]
    pos_scale, vel_scale = F[0], F[1]
    E = T[SLOT_OWN_W1, 2]
    hd = E // n_heads
    own, tok = 3 * d + 2, 2 * d + 2
    n_tok = 1 + n_nbr + n_obs                 # the null key and every slot
    # own block -> q
    own_scale = _vec(W, T, SLOT_OWN_SCALE)
    x_own = np.empty((B, own), f32)
    for r in range(B):
        for i in range(own):
            x_own[r, i] = f32(X[r, i]) * own_scale[i]
    hidden = np.empty((B, E), f32)
    q = np.empty((B, E), f32)
    _batch(x_own, W, T, SLOT_OWN_W0, RELU, hidden)
    _batch(hidden, W, T, SLOT_OWN_W1, RELU, q)
    # the unmasked tokens of every row, neighbours then obstacles, each in slot order
    n_keys = np.ones(B, np.int64)             # the null key first
    groups = ((0, n_nbr, SLOT_NBR_W0), (n_nbr, n_nbr + n_obs, SLOT_OBS_W0))
    count = np.zeros(2, np.int64)
    for r in range(B):
        for g in range(2):
            lo, hi = groups[g][0], groups[g][1]
            for slot in range(lo, hi):
                if X[r, own + slot * tok + tok - 1] > 0.5:
                    count[g] += 1
    keys = np.empty((B, n_tok, E), f32)
    null = _vec(W, T, SLOT_NULL)
    for r in range(B):
        for j in range(E):
            keys[r, 0, j] = null[j]
    for g in range(2):
        lo, hi, first = groups[g]
        feats = np.empty((count[g], tok), f32)
        owner = np.empty(count[g], np.int64)
        c = 0
        for r in range(B):
            for slot in range(lo, hi):
                off = own + slot * tok
                if X[r, off + tok - 1] > 0.5:
                    _token_features(X[r], off, d, pos_scale, vel_scale, g == 1, feats[c])
                    owner[c] = r
                    c += 1
        h1 = np.empty((count[g], E), f32)
        out = np.empty((count[g], E), f32)
        _batch(feats, W, T, first, RELU, h1)
        _batch(h1, W, T, first + 2, RELU, out)
        for t in range(count[g]):
            r = owner[t]
            for j in range(E):
                keys[r, n_keys[r], j] = out[t, j]
            n_keys[r] += 1
    # u_h = W_k,h^T (W_q,h q + b_q,h): the query folded into each head's key weights.
    # Per-head blocks are laid out (head, row, ...) so every operand is C-contiguous
    # (numba vectorises loops over contiguous rows only).
    qp = np.empty((B, E), f32)
    _batch(q, W, T, SLOT_WQ, IDENTITY, qp)
    qp_h = np.empty((n_heads, B, hd), f32)
    for h in range(n_heads):
        for r in range(B):
            for k in range(hd):
                qp_h[h, r, k] = qp[r, h * hd + k]
    wk = _mat(W, T, SLOT_WK)  # torch's (out, in): rows h hd .. (h + 1) hd are head h's
    u = np.zeros((n_heads, B, E), f32)
    for h in range(n_heads):
        _gemm(qp_h[h], wk[h * hd: (h + 1) * hd], u[h])
    # per row: every key's score in every head (keys_t: the keys as columns), the
    # softmax of the scaled scores (float64) over the row's keys, the heads' weighted keys
    keys_t = np.zeros((E, n_tok), f32)
    u_r = np.empty((n_heads, E), f32)
    score = np.empty((n_heads, n_tok), f32)
    weight = np.empty((n_heads, n_tok), f32)
    e = np.empty(n_tok)
    kbar_r = np.empty((n_heads, E), f32)
    kbar = np.empty((n_heads, B, E), f32)
    scale = 1.0 / math.sqrt(hd)
    for r in range(B):
        nk = n_keys[r]
        for slot in range(nk):   # columns past nk keep an earlier row's keys: their scores are not read
            for j in range(E):
                keys_t[j, slot] = keys[r, slot, j]
        for h in range(n_heads):
            for j in range(E):
                u_r[h, j] = u[h, r, j]
        score[:, :] = 0.0
        _gemm(u_r, keys_t, score)
        for h in range(n_heads):
            top = -np.inf
            for slot in range(nk):
                top = max(top, np.float64(score[h, slot]) * scale)
            total = 0.0
            for slot in range(nk):
                e[slot] = exp_f32(np.float64(score[h, slot]) * scale - top)
                total += e[slot]
            for slot in range(nk):
                weight[h, slot] = f32(e[slot] / total)
        kbar_r[:, :] = 0.0
        _gemm(weight[:, :nk], keys[r, :nk], kbar_r)
        for h in range(n_heads):
            for j in range(E):
                kbar[h, r, j] = kbar_r[h, j]
    # feature = [q, o], o = each head's value of its weighted key (the output projection
    # is folded into the first actor layer), then the actor MLP and the mean
    wv, bv = _mat(W, T, SLOT_WV), _vec(W, T, SLOT_BV)   # wv: head h's (E, hd) in rows h E .. (h + 1) E
    o = np.zeros((n_heads, B, hd), f32)
    for h in range(n_heads):
        _gemm(kbar[h], wv[h * E: (h + 1) * E], o[h])
    feature = np.empty((B, 2 * E), f32)
    for r in range(B):
        for j in range(E):
            feature[r, j] = q[r, j]
        for h in range(n_heads):
            for k in range(hd):
                feature[r, E + h * hd + k] = o[h, r, k] + bv[h * hd + k]
    n_layers, act = I[I_LAYERS], I[I_ACT]
    cur = feature
    for layer in range(n_layers + 1):
        slot = SLOT_LAYERS + 2 * layer
        nxt = np.empty((B, T[slot, 2]), f32)
        _batch(cur, W, T, slot, act if layer < n_layers else IDENTITY, nxt)
        cur = nxt
    return cur


@njit(**_JIT)
def policy_act(obs, src, dst, vectors, R, high, noise, W, T, I, F):
    """Actions ``(B, d)`` float32 of the live agents' env observations ``obs``
    ``(B, S_env)``: entries ``src`` go to ``dst`` of a zero row of the network's
    size (``F[2]``); with ``I[I_FRAME]`` each d-vector starting at ``vectors`` is
    turned into the agent's frame ``R[b]`` ``(B, d, d)``; the network's mean
    (attention actor, or an MLP with ``I[I_LAYERS]`` layers whose first ``d``
    outputs are the mean) plus ``noise`` ``(B, d)``; then, with normalised
    actions (``I[I_NORMALIZE]``), clipped to [-1, 1] (``MAP_CLIP``) or through
    ``tanh`` (``MAP_TANH``) and times ``high`` ``(B, d)``; back to the world frame
    with ``R[b]^T``; clipped to ``[-high, high]``."""
    B = obs.shape[0]
    d = I[I_DIM]
    size = int(F[2])
    X = np.zeros((B, size))
    v = np.empty(d)
    for b in range(B):
        for i in range(src.shape[0]):
            X[b, dst[i]] = obs[b, src[i]]
        if I[I_FRAME]:
            for start in vectors:
                for i in range(d):
                    v[i] = X[b, start + i]
                for i in range(d):
                    acc = R[b, i, 0] * v[0]
                    for j in range(1, d):
                        acc = acc + R[b, i, j] * v[j]
                    X[b, start + i] = acc
    if I[I_KIND] == KIND_ATTENTION:
        mean = _attention_means(X, W, T, I, F)
    else:
        cur = X.astype(np.float32)
        for layer in range(I[I_LAYERS]):
            nxt = np.empty((B, T[2 * layer, 2]), np.float32)
            _batch(cur, W, T, 2 * layer, I[I_ACT] if layer < I[I_LAYERS] - 1 else IDENTITY, nxt)
            cur = nxt
        mean = cur
    out = np.empty((B, d), np.float32)
    u = np.empty(d)
    for b in range(B):
        for i in range(d):
            a = np.float64(mean[b, i]) + noise[b, i]
            if I[I_NORMALIZE]:
                if I[I_MAP] == MAP_TANH:
                    a = tanh(a)
                else:
                    a = min(max(a, -1.0), 1.0)
                a = a * high[b, i]
            u[i] = a
        for i in range(d):
            if I[I_FRAME]:
                acc = R[b, 0, i] * u[0]
                for j in range(1, d):
                    acc = acc + R[b, j, i] * u[j]
            else:
                acc = u[i]
            out[b, i] = min(max(acc, -high[b, i]), high[b, i])
    return out


@njit(**_JIT)
def fold_output_projection(w1, b1, wo, bo, E):
    """The first actor layer ``w1`` ``(H1, 2E)`` (torch's layout), ``b1``, reading
    ``[q, W_o o + b_o]``, as one reading ``[q, o]``: ``(w1[:, :E], w1[:, E:] W_o)``
    and ``b1 + w1[:, E:] b_o``, in float64 (summed in index order)."""
    H1 = w1.shape[0]
    w = np.empty((H1, 2 * E))
    b = np.empty(H1)
    for r in range(H1):
        for j in range(E):
            w[r, j] = w1[r, j]
        for j in range(E):
            acc = 0.0
            for k in range(E):
                acc += w1[r, E + k] * wo[k, j]
            w[r, E + j] = acc
        acc = 0.0
        for k in range(E):
            acc += w1[r, E + k] * bo[k]
        b[r] = b1[r] + acc
    return w, b
