"""The exported policy: a .npz file of plain arrays plus JSON metadata, and its numpy forward (no torch).

A file records its format, the algorithm that trained it, the observation layout and
feature versions, the action table it was trained for, and how fish map to its per-agent
streams, its stream rule: fish i uses stream i mod n_streams ('mod'), or every fish the mean of
the streams' outputs ('mean', docs/learning.md says why). Loading refuses a file made for anything else.

Networks are stacks of dense layers with ReLU between them. 'streams' holds one network per
agent (weights (S, in, out)); 'value', if present, is one network shared by all agents.
Heads: 'q' (streams give Q), 'dueling' (Q = V + A - mean(A), C2VDN), 'actor' (streams give logits).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from agents.features import FEATURE_VERSION, features, features_one
from agents.obs_filter import ObservationFilter
from simhub.actions import DELTA_ALPHA_TABLE_RAD, DELTA_P_CM, N_ACTIONS
from simhub.errors import ShoalError
from simhub.observation import OBS_FIELDS, OBS_LAYOUT_VERSION, OBS_SIZE

POLICY_FORMAT = "shoal-policy"
POLICY_FORMAT_VERSION = 1
HEADS = ("q", "dueling", "actor")
STREAM_RULES = {
    "mod": "fish i uses stream i mod n_streams",
    "mean": "every fish uses the mean of the streams' outputs",
}
"""How fish map to the per-agent streams, by name, and the sentence a policy file records (its meta 'stream_rule')."""


def action_table() -> list[list[float]]:
    """The (delta_p cm, delta_alpha rad as printed) rows of Table I this shoal uses, by action index."""
    return [[float(p), float(a)] for p, a in zip(DELTA_P_CM, DELTA_ALPHA_TABLE_RAD, strict=True)]


@dataclass
class PolicyWeights:
    """Dense layers as numpy arrays: per-agent streams [(W (S, in, out), b (S, out)), ...], optional shared value."""

    head: str
    streams: list[tuple[np.ndarray, np.ndarray]]
    value: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)

    @property
    def n_streams(self) -> int:
        """Number of per-agent streams (the number of agents trained)."""
        return self.streams[0][0].shape[0]


def ensemble_weights(members: Sequence[PolicyWeights]) -> PolicyWeights:
    """One network whose 'mean'-rule output is the mean of `members`' (independently trained, the same shapes and
    head): their streams side by side, and their shared value networks as one block-diagonal network whose last
    layer averages them, so Q = V + A - mean(A) is the mean of the members' Q exactly."""
    if not members:
        raise ShoalError("an ensemble needs at least one member")
    first = members[0]
    shapes = [[w.shape[1:] for w, _ in m.streams] + [w.shape for w, _ in m.value] for m in members]
    if any(m.head != first.head for m in members) or any(s != shapes[0] for s in shapes):
        heads = [m.head for m in members]
        raise ShoalError(f"ensemble members must share head and layer shapes, got heads {heads}, shapes {shapes}")
    streams = [
        (np.concatenate([m.streams[k][0] for m in members]), np.concatenate([m.streams[k][1] for m in members]))
        for k in range(len(first.streams))
    ]
    value = []
    for k in range(len(first.value)):
        ws, bs = [m.value[k][0] for m in members], [m.value[k][1] for m in members]
        if k == 0:  # the input is shared: the members' first layers side by side
            w = np.concatenate(ws, axis=1)
        else:  # each member's hidden units feed only its own next layer
            w = np.zeros((sum(x.shape[0] for x in ws), sum(x.shape[1] for x in ws)), dtype=ws[0].dtype)
            rows = cols = 0
            for x in ws:
                w[rows : rows + x.shape[0], cols : cols + x.shape[1]] = x
                rows, cols = rows + x.shape[0], cols + x.shape[1]
        b = np.concatenate(bs)
        if k == len(first.value) - 1:  # the last layer: the mean of the members' outputs
            w = np.mean(ws, axis=0) if k == 0 else np.concatenate(ws, axis=0) / len(members)
            b = np.mean(bs, axis=0)
        value.append((w, b))
    return PolicyWeights(first.head, streams, value)


def _dense_stack(x: np.ndarray, layers: list[tuple[np.ndarray, np.ndarray]], per_fish: bool) -> np.ndarray:
    for k, (w, b) in enumerate(layers):
        # Per fish: (..., N, 1, in) @ (N, in, out) -> (..., N, out), one small matmul per fish.
        x = (np.matmul(x[..., None, :], w)[..., 0, :] if per_fish else x @ w) + b
        if k < len(layers) - 1:
            x = np.maximum(x, 0.0)
    return x


def _fused_mean_streams(streams: list[tuple[np.ndarray, np.ndarray]]) -> list[tuple[np.ndarray, np.ndarray]]:
    """The 'mean' rule's S streams for greedy actions: the first layer side by side (as `_mean_of_streams`),
    the hidden ones per stream (S, in, out) as ever, and the last summing the streams in one matmul
    ((S * in, out) and the summed bias): the argmax of the sum is that of the mean."""
    # Biases shaped as one fish's rows ((1, out), (1, S, out)): adding them to those rows needs no broadcasting.
    fused = [(np.concatenate(list(streams[0][0]), axis=1), np.concatenate(list(streams[0][1]))[None, :])]
    fused += [(w, b[None]) for w, b in streams[1:-1]]
    w, b = streams[-1]
    return [*fused, (np.concatenate(list(w), axis=0), b.sum(axis=0)[None, :])]


def _vecmat(h: np.ndarray, w: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """(..., S, out) = h (..., S, in) times w (S, in, out), stream by stream: the gemv calls of
    `np.matmul(h[..., None, :], w)` (the same bits, measured), through numpy's vecmat where it has one."""
    if _HAS_VECMAT:
        return np.vecmat(h, w, out=out)
    product = np.matmul(h[..., None, :], w)[..., 0, :]
    if out is None:
        return product
    out[...] = product
    return out


_HAS_VECMAT = hasattr(np, "vecmat")  # numpy >= 2.2


def _one_fish_network(fused: list[tuple[np.ndarray, np.ndarray]], n_streams: int) -> Callable[[np.ndarray], int]:
    """`_fused_greedy` for one fish's (1, 13) features, into buffers made once: the same matmuls on the same shapes
    (so the same bits), every bias, ReLU and product written in place, no reshape per call.

    A fish process acts on one observation at a time with cold caches, where each numpy call, each new array and
    each attribute looked up costs time (docs/benchmarks.md, *Hot paths*): the returned function holds all it needs
    in its closure. One caller at a time: the buffers are shared."""
    (w_first, b_first), *hidden, (w_last, b_last) = fused
    h_first = np.empty((1, w_first.shape[1]))
    outs = [np.empty((1, n_streams, w.shape[-1])) for w, _ in hidden]
    ins = [h_first.reshape(1, n_streams, -1), *outs][: len(hidden)]
    layers = tuple((w, b, h_in, h) for (w, b), h_in, h in zip(hidden, ins, outs, strict=True))
    last_in = (outs[-1] if hidden else h_first).reshape(1, -1)
    q = np.empty((1, w_last.shape[1]))
    matmul, maximum, add, vecmat = np.matmul, np.maximum, np.add, _vecmat

    def greedy(x: np.ndarray) -> int:
        """The greedy action of one fish's (1, 13) float32 features (matmul casts them to float64 exactly)."""
        matmul(x, w_first, out=h_first)
        add(h_first, b_first, out=h_first)
        for w, b, h_in, h in layers:
            maximum(h_in, 0.0, out=h_in)
            vecmat(h_in, w, out=h)
            add(h, b, out=h)
        maximum(last_in, 0.0, out=last_in)
        matmul(last_in, w_last, out=q)
        add(q, b_last, out=q)
        return int(q.argmax())

    greedy.q = q  # type: ignore[attr-defined]  # the last call's Q values (tests compare their bits)
    return greedy


FUSED_MAX_FISH = 16
"""`act` on at most this many fish (a fish process asks for one) runs `_fused_mean_streams` for the 'mean'
rule: its last layer is one matmul, not S and a mean; on more, `q_values`'s network, per stream throughout."""


class NumpyPolicy:
    """A trained policy run with numpy alone: `act` maps (..., N, 11) observations to (..., N) actions."""

    takes_fish_ids: ClassVar[bool] = True
    """`act` takes the fish ids: fish i uses stream i mod n_streams."""

    def __init__(self, weights: PolicyWeights, meta: dict) -> None:
        if weights.head not in HEADS:
            raise ShoalError(f"policy head must be one of {', '.join(HEADS)}, got {weights.head!r}")
        self.weights = weights
        self.meta = meta
        self.name = meta.get("name", meta.get("algorithm", "policy"))
        self._per_fish: dict[tuple[int, ...], list[tuple[np.ndarray, np.ndarray]]] = {}
        smoothing = float(meta.get("obs_smoothing", META_DEFAULTS["obs_smoothing"]))
        self.obs_filter = ObservationFilter(smoothing) if smoothing < 1.0 else None
        """The on-board filter the policy was trained with; `act` runs it, `q_values` does not."""
        rule = meta.get("stream_rule", STREAM_RULES["mod"])
        by_sentence = {text: name for name, text in STREAM_RULES.items()}
        if rule not in by_sentence and rule not in STREAM_RULES:
            raise ShoalError(f"policy stream rule must be one of {list(STREAM_RULES.values())}, got {rule!r}")
        self.stream_rule = by_sentence.get(rule, rule)
        """'mod': fish i uses stream i mod n_streams; 'mean': every fish averages all streams (ids do not matter)."""
        self._merged: list[tuple[np.ndarray, np.ndarray]] | None = None
        self._fused = _fused_mean_streams(weights.streams) if self.stream_rule == "mean" else None
        fuses_one = self._fused is not None and self.obs_filter is None
        self._one_fish = _one_fish_network(self._fused, weights.n_streams) if fuses_one else None
        """`act_one`'s network with its buffers ('mean' rule, no on-board filter), else None: through `act`."""

    def share_weights(self, folder: Path | None = None) -> bool:
        """Run `act_one` on weights mapped from one file that every process with this policy on the host maps
        (agents.shared_weights: one copy in the caches, the same bits); False if `act_one` goes through `act`."""
        if self._one_fish is None:
            return False
        from agents.shared_weights import shared_arrays

        flat = shared_arrays([a for layer in self._fused for a in layer], folder)
        self._one_fish = _one_fish_network(list(zip(flat[::2], flat[1::2], strict=True)), self.weights.n_streams)
        return True

    @property
    def algorithm(self) -> str:
        """The algorithm that trained this policy."""
        return self.meta["algorithm"]

    def _streams_for(self, fish_ids: tuple[int, ...]) -> list[tuple[np.ndarray, np.ndarray]]:
        """Each fish's stream weights: fish i uses stream i mod n_streams."""
        if fish_ids not in self._per_fish:
            index = np.asarray(fish_ids) % self.weights.n_streams
            self._per_fish[fish_ids] = [(w[index], b[index]) for w, b in self.weights.streams]
        return self._per_fish[fish_ids]

    def _mean_of_streams(self, x: np.ndarray) -> np.ndarray:
        """(..., N, out): the mean over the S streams of each stream's output, every fish through every stream
        (the first layer as one matmul of the streams side by side, the others batched per stream).

        The same matmuls as ever (so the same bits); the ReLUs and biases in place and the mean as np.mean
        computes it, without its Python wrapper: at one fish a call's overhead is most of its cost.
        """
        layers = self.weights.streams
        if self._merged is None:
            w, b = layers[0]
            self._merged = [(np.concatenate(list(w), axis=1), np.concatenate(list(b)))]
        w0, b0 = self._merged[0]
        n_streams = self.weights.n_streams
        h = x @ w0
        h += b0
        h = h.reshape(*x.shape[:-1], n_streams, -1)  # (..., N, S, hidden)
        for w, b in layers[1:]:
            np.maximum(h, 0.0, out=h)
            h = np.matmul(h[..., None, :], w)[..., 0, :]
            h += b
        return np.add.reduce(h, axis=-2) / n_streams

    def q_values(self, obs: np.ndarray, fish_ids: np.ndarray | list[int] | None = None) -> np.ndarray:
        """(..., N, 15): Q values ('q', 'dueling') or logits ('actor') of each fish's stream.

        Fish k of the N is fish `fish_ids[k]` (default k): a fish process passes its own id.
        """
        return self._scores(obs, fish_ids, with_value=True)

    @staticmethod
    def _checked(obs: np.ndarray, fish_ids) -> tuple[np.ndarray, tuple[int, ...]]:
        """(obs as an array, the fish ids); ShoalError unless obs is (..., N, 11) with an id per fish."""
        obs = np.asarray(obs)
        if obs.ndim < 2 or obs.shape[-1] != len(OBS_FIELDS):
            raise ShoalError(f"observations must be (..., N, {len(OBS_FIELDS)}), got shape {obs.shape}")
        ids = tuple(range(obs.shape[-2])) if fish_ids is None else tuple(map(int, fish_ids))
        if len(ids) != obs.shape[-2]:
            raise ShoalError(f"fish_ids must name each of the {obs.shape[-2]} fish, got {len(ids)}")
        return obs, ids

    def _scores(self, obs: np.ndarray, fish_ids, with_value: bool) -> np.ndarray:
        obs, ids = self._checked(obs, fish_ids)
        x = features(obs).astype(np.float64)
        if self.stream_rule == "mean":
            out = self._mean_of_streams(x)
        else:
            out = _dense_stack(x, self._streams_for(ids), per_fish=True)
        if with_value and self.weights.head == "dueling":
            value = _dense_stack(x, self.weights.value, per_fish=False)
            out = value + out - out.mean(axis=-1, keepdims=True)
        return out

    def act(self, obs: np.ndarray, fish_ids: np.ndarray | list[int] | None = None) -> np.ndarray:
        """Greedy action index of each fish, after the policy's on-board filter if it has one.

        For a dueling policy the greedy action is argmax A_i: V and mean(A_i) shift every action alike.
        A few fish under the 'mean' rule go through `_fused_mean_streams` (a fish process's one fish: about
        half the numpy calls); its last layer rounds differently, its greedy actions are the same (tests).
        """
        if self.obs_filter is not None:
            obs = self.obs_filter(obs)
        obs = np.asarray(obs)
        if self._fused is not None and obs.size <= FUSED_MAX_FISH * len(OBS_FIELDS):
            obs, _ = self._checked(obs, fish_ids)
            return self._fused_greedy(features(obs))  # float32: matmul casts it to float64 exactly, as astype would
        return self._scores(obs, fish_ids, with_value=False).argmax(axis=-1)

    def act_one(self, values: Sequence[float], fish_id: int) -> int:
        """One fish's greedy action from its 11 observation values, as a fish process asks for it: the action `act`
        gives on [values], with its features from `features_one` (no numpy until the network) when the policy has
        no on-board filter and fuses its streams ('mean'), else through `act`."""
        if len(values) != OBS_SIZE:
            raise ShoalError(f"an observation has {OBS_SIZE} values, got {len(values)}")
        if self._one_fish is not None:
            return self._one_fish(features_one(values))
        return int(self.act(np.asarray(values, dtype=np.float64)[None, :], fish_ids=[fish_id])[0])

    def _fused_greedy(self, x: np.ndarray) -> np.ndarray:
        """(..., N) greedy actions of features (..., N, 13) through `_fused_mean_streams`' network."""
        (w, b), *hidden, (w_last, b_last) = self._fused
        h = x @ w
        h += b
        h = h.reshape(*x.shape[:-1], self.weights.n_streams, -1)  # (..., N, S, hidden)
        for w, b in hidden:
            np.maximum(h, 0.0, out=h)
            h = _vecmat(h, w)
            h += b
        np.maximum(h, 0.0, out=h)
        q = h.reshape(*x.shape[:-1], -1) @ w_last
        q += b_last
        return q.argmax(axis=-1)

    def reset(self) -> None:
        """Forget the filter's history (a new episode)."""
        if self.obs_filter is not None:
            self.obs_filter.reset()


def _file_meta(weights: PolicyWeights, algorithm: str, stream_rule: str) -> dict:
    """What every policy file's meta says of its format, network, observation layout and action table."""
    if stream_rule not in STREAM_RULES:
        raise ShoalError(f"stream_rule must be one of {', '.join(STREAM_RULES)}, got {stream_rule!r}")
    return {
        "format": POLICY_FORMAT,
        "format_version": POLICY_FORMAT_VERSION,
        "algorithm": algorithm,
        "head": weights.head,
        "obs_layout_version": OBS_LAYOUT_VERSION,
        "obs_fields": list(OBS_FIELDS),
        "feature_version": FEATURE_VERSION,
        "n_actions": N_ACTIONS,
        "action_table": action_table(),
        "n_streams": weights.n_streams,
        "stream_rule": STREAM_RULES[stream_rule],
    }


def save_policy(
    path: str | Path, weights: PolicyWeights, algorithm: str, extra: dict | None = None, stream_rule: str = "mod"
) -> Path:
    """Write a policy file (.npz) and return its path."""
    meta = {**_file_meta(weights, algorithm, stream_rule), **(extra or {})}
    arrays: dict[str, np.ndarray] = {"meta": np.array(json.dumps(meta))}
    for group, layers in (("streams", weights.streams), ("value", weights.value)):
        for k, (w, b) in enumerate(layers):
            arrays[f"{group}/{k}/W"] = np.asarray(w, dtype=np.float32)
            arrays[f"{group}/{k}/b"] = np.asarray(b, dtype=np.float32)
    path = Path(path)
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


ENSEMBLE_SAME_META = ("algorithm", "head", "stream_rule", "obs_smoothing", "neighbours")
"""What every member of a merged policy file must share: how the merged file is run."""
META_DEFAULTS = {"obs_smoothing": 1.0, "neighbours": "nearest"}
"""What a policy file that predates a meta key ran with: no on-board filter, the paper's two nearest fish."""


def save_ensemble(path: str | Path, members: Sequence[str | Path], extra: dict | None = None) -> Path:
    """Merge policy files (`ensemble_weights`) into one at `path`, every fish the mean of all their streams; its meta
    is the first member's with the members' names, paths and exported episodes, then `extra`; ShoalError if they
    differ in ENSEMBLE_SAME_META or their 'mean' stream rule."""
    policies = [load_policy_file(m) for m in members]
    first = policies[0].meta if policies else {}
    for m, policy in zip(members, policies, strict=True):
        for key in ENSEMBLE_SAME_META:
            was, this = (meta.get(key, META_DEFAULTS.get(key)) for meta in (first, policy.meta))
            if this != was:
                raise ShoalError(f"policy file {m} has {key} {this!r}, the first member "
                                 f"{members[0]} {was!r}: ensemble members must share it")  # fmt: skip
        if policy.stream_rule != "mean":
            raise ShoalError(f"policy file {m} has stream rule {policy.stream_rule!r}: an ensemble averages streams "
                             f"('mean')")  # fmt: skip
    weights = ensemble_weights([p.weights for p in policies])
    fixed = _file_meta(weights, first["algorithm"], "mean")  # the merged file's own, not the first member's
    meta = {k: v for k, v in first.items() if k not in fixed}
    meta["name"] = f"ensemble of {len(policies)}"
    meta["members"] = [{"name": p.name, "path": str(m), "episodes": p.meta.get("episodes")}
                       for m, p in zip(members, policies, strict=True)]  # fmt: skip
    return save_policy(path, weights, first["algorithm"], extra={**meta, **(extra or {})}, stream_rule="mean")


def _check(meta: dict, key: str, expected, path: Path, what: str) -> None:
    got = meta.get(key)
    if got != expected:
        raise ShoalError(f"policy file {path} is for {what} {got!r}; this shoal expects {expected!r}")


def load_policy_file(path: str | Path) -> NumpyPolicy:
    """Read a policy file, refusing one of another format, layout or action table."""
    path = Path(path)
    if not path.is_file():
        raise ShoalError(f"policy file {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        meta = json.loads(str(arrays.pop("meta")))
    except (OSError, ValueError, KeyError, EOFError) as exc:
        raise ShoalError(f"policy file {path} is not a shoal policy (.npz with metadata): {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != POLICY_FORMAT:
        raise ShoalError(f"policy file {path} is not a shoal policy: format {meta.get('format')!r}")
    _check(meta, "format_version", POLICY_FORMAT_VERSION, path, "policy format version")
    _check(meta, "obs_layout_version", OBS_LAYOUT_VERSION, path, "observation layout version")
    _check(meta, "feature_version", FEATURE_VERSION, path, "feature version")
    _check(meta, "n_actions", N_ACTIONS, path, "number of actions")
    table = np.asarray(meta.get("action_table", []), dtype=float)
    if table.shape != (N_ACTIONS, 2) or not np.allclose(table, action_table()):
        raise ShoalError(f"policy file {path} was trained for another action table than Table I")

    def layers(group: str) -> list[tuple[np.ndarray, np.ndarray]]:
        out, k = [], 0
        while f"{group}/{k}/W" in arrays:
            out.append((arrays[f"{group}/{k}/W"].astype(np.float64), arrays[f"{group}/{k}/b"].astype(np.float64)))
            k += 1
        return out

    streams = layers("streams")
    if not streams:
        raise ShoalError(f"policy file {path} has no network weights")
    return NumpyPolicy(PolicyWeights(meta["head"], streams, layers("value")), meta)
