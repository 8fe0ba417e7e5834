"""A trained agent's deterministic policy (and, optionally, its value) as an ONNX file.

``advantage export RUN --onnx policy.onnx`` writes the graph :class:`Exported` records: the
agent's observation normalization, encoders, memory and MLP towers, then the policy's mode
(argmax, the Gaussian's mean clipped to the bounds, or SAC/TD3's tanh scaled to them), all in
plain ops (the MLP's fused in-place fast path is for training: :meth:`MLP.plain`). The batch
axis is dynamic. What goes in and comes out:

=====================  ==========================  ================================================
name                   shape                       meaning
=====================  ==========================  ================================================
``obs``                [B, ...]                    the observation as advantage stores it
                                                   (:mod:`advantage.core.spaces`): float32 vectors,
                                                   uint8 images, int64 Discrete indices (``start``
                                                   removed), int64 tokens for text (vocabulary in
                                                   the metadata); a Dict gives ``obs.KEY`` per leaf
``state``              [B, K, S, H] float32        a recurrent policy's memory before the step;
                                                   zeros at an episode's first step
``action``             [B] or [B, A]               what the env takes
``policy_out``         [B, P] float32              the actor head (logits, the Gaussian's mean, the
                                                   Q-values of DQN, SAC/TD3's pre-tanh output)
``value``              [B] float32                 with ``value=True``: V(s) (actor-critics), max_a Q
``state_out``          [B, K, S, H] float32        the memory after the step
=====================  ==========================  ================================================

A multi-agent run with a policy per agent type or per agent (``policies``) exports as one graph
that takes every policy's inputs and each row's ``group``, and runs each row's own towers; or,
with ``policy`` (``advantage export RUN --onnx F --policy NAME``), one policy alone: the
observations its agents read in (``obs.agent``, ``obs.groups.NAME`` or the shared ``obs.*``), its
action out, and none of the other policies' weights (what a deployment of one agent type runs).

The file's metadata (``advantage.*`` properties, plain JSON) names the algorithm, the env, the
inputs, the policy where it holds one alone, and each text input's vocabulary, so that
:class:`OnnxPolicy` (``advantage eval RUN --onnx FILE``) feeds it the env's observations. At
export the graph is run by onnxruntime on sample observations against the PyTorch module it came
from, and the largest difference is reported (:func:`export_onnx`).
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import logging
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor, nn

from advantage.algos.dqn import QAgent
from advantage.algos.offpolicy import ContinuousAgent
from advantage.algos.onpolicy import Agent
from advantage.algos.q_learning import TabularAgent
from advantage.core import tree
from advantage.core.recurrence import Recurrence
from advantage.core.spaces import CRITIC_KEY, GROUP_KEY, GROUPS_KEY, MASK_KEY, ObsLayout
from advantage.errors import UsageError
from advantage.nets.distributions import mask_logits
from advantage.nets.policy import Front

OPSET = 18
PARITY_BATCH = 7  # sample observations the parity check runs (not the traced batch: the axis is dynamic)
EXPORT_EXTRA = 'pip install -e ".[export]"'


def input_name(key: str) -> str:
    return f"obs.{key.replace('/', '.')}" if key else "obs"


class _Observations(nn.Module):
    """The ONNX inputs (one per leaf, stored dtypes) → the network's observation tree, with the
    running normalization of float vectors folded in as constants: clip((o − μ)/√(σ² + ε), ±c)."""

    def __init__(self, layout: ObsLayout, obs_norm: Any):
        super().__init__()
        self.keys = [leaf.key for leaf in layout.leaves]
        self.is_tree = layout.is_tree
        self.normalized = []
        self.clip = obs_norm.clip if obs_norm is not None else 0.0
        for i, key in enumerate(self.keys):
            stats = obs_norm.stats.get(key) if obs_norm is not None else None
            if stats is None:
                continue
            self.normalized.append(i)
            std = np.sqrt(stats.var + obs_norm.eps)
            self.register_buffer(f"mean{i}", torch.as_tensor(stats.mean, dtype=torch.float32))
            self.register_buffer(f"std{i}", torch.as_tensor(std, dtype=torch.float32))

    def forward(self, leaves: tuple[Tensor, ...]) -> Any:
        values = list(leaves)
        for i in self.normalized:
            mean, std = getattr(self, f"mean{i}"), getattr(self, f"std{i}")
            values[i] = ((values[i] - mean) / std).clamp(-self.clip, self.clip)
        return dict(zip(self.keys, values, strict=True)) if self.is_tree else values[0]


class _Clip(nn.Module):
    """An action clipped to a Box action space's bounds (any other space's: as it is)."""

    def __init__(self, space: gym.Space):
        super().__init__()
        self.bounded = isinstance(space, gym.spaces.Box)
        if self.bounded:
            self.register_buffer("low", torch.as_tensor(space.low, dtype=torch.float32))
            self.register_buffer("high", torch.as_tensor(space.high, dtype=torch.float32))

    def forward(self, action: Tensor) -> Tensor:
        return torch.minimum(torch.maximum(action, self.low), self.high) if self.bounded else action


class _ActorCritic(nn.Module):
    """PPO, A2C, A3C, TRPO, NPG and REINFORCE agents (:class:`advantage.algos.onpolicy.Agent`)."""

    def __init__(self, agent: Any, value: bool, layout: ObsLayout):
        """``layout``: the observations it takes, the agent's, or without a centralized critic's own
        input where the value is not exported (the policy acts without it)."""
        super().__init__()
        self.observations = _Observations(layout, agent.obs_norm)
        self.net = agent.net
        self.value = value
        self.actor_only = layout is not agent.layout
        self.clip = _Clip(agent.action_space)

    def forward(self, *inputs: Tensor) -> tuple[Tensor, ...]:
        net, n = self.net, len(self.observations.keys)
        obs = self.observations(inputs[:n])
        state_out = None
        if net.plain:
            x = obs
        elif net.recurrent:
            b = inputs[n].shape[0]
            recurrence = Recurrence(inputs[n], torch.zeros(1, b, dtype=torch.bool, device=inputs[n].device))
            x = net.front(tree.tree_map(lambda v: v.unsqueeze(0), obs), recurrence)
            state_out = recurrence.final
        elif self.actor_only:
            actors = [net.front.one(k, obs) for k in range(net.groups)]  # the actors' encoders
            x = actors[0] if net.groups == 1 else torch.stack(actors)
        else:
            x = net.front(obs)
        dist = net.dist
        if net.groups == 1:
            out = net.mask(net.body.plain(0, x if x.dim() == 2 else x[0])[:, : dist.out_dim], obs)
        else:  # every group's towers, each row's own picked (as the agent does)
            towers = [net.body.plain(k, x[k]) for k in range(len(x))]
            towers += [torch.zeros_like(towers[0])] * (2 * net.groups - len(towers))  # no critic input
            actor, critic = net.own_towers(torch.stack(towers), obs)
            out = net.mask(actor[:, : dist.out_dim], obs)
        outputs = [self.clip(_mode(dist, out)), out]
        if self.value:
            if net.groups == 1:
                critic = net.body.plain(1, x if x.dim() == 2 else x[1])
            outputs.append(critic[:, 0])
        if state_out is not None:
            outputs.append(state_out)
        return tuple(outputs)


def _mode(dist: Any, out: Tensor) -> Tensor:
    """The deterministic action of the actor's head output ``out``: the distribution's mode. gSDE's
    is its mean, the head's output itself (its σ(s), from features the export leaves out, is
    exploration's only)."""
    return out if dist.latent_dim else dist.mode(dist.params(out))


class _OnePolicy(nn.Module):
    """One policy of an agent of several (``policies``): policy k's actor and critic encoders and
    towers (k and G + k) alone, on what its agents observe; the other policies' weights are not
    in it."""

    def __init__(self, agent: Any, value: bool, layout: ObsLayout, k: int):
        super().__init__()
        net = agent.net
        self.observations = _Observations(layout, agent.obs_norm)
        own = [k, net.groups + k]
        self.front = Front([net.front.encoders[i] for i in own], net.front.width, None)
        self.body = net.body.only(own)
        self.dist = net.dist
        self.masked = net.masked
        self.value = value
        self.clip = _Clip(agent.action_space)

    def forward(self, *inputs: Tensor) -> tuple[Tensor, ...]:
        obs = self.observations(inputs)
        out = self.body.plain(0, self.front.one(0, obs))[:, : self.dist.out_dim]
        out = mask_logits(out, obs[MASK_KEY]) if self.masked else out
        outputs = [self.clip(_mode(self.dist, out)), out]
        if self.value:
            outputs.append(self.body.plain(1, self.front.one(1, obs))[:, 0])
        return tuple(outputs)


def policy_layout(layout: ObsLayout, name: str, value: bool) -> ObsLayout:
    """What policy ``name``'s agents observe, of a layout of several policies: every leaf but the
    ``group`` index and the other policies' keys of ``groups`` (and the centralized critic's input
    unless the value is exported)."""
    kept: dict[str, gym.Space] = {}
    for key, space in layout.space.spaces.items():
        if key == GROUP_KEY or (key == CRITIC_KEY and not value):
            continue
        kept[key] = gym.spaces.Dict({name: space[name]}) if key == GROUPS_KEY else space
    return ObsLayout(gym.spaces.Dict(kept))


class _QNetwork(nn.Module):
    """DQN (:class:`advantage.algos.dqn.QAgent`): the greedy action, Q(s, ·), max_a Q(s, a)."""

    def __init__(self, agent: Any, value: bool):
        super().__init__()
        self.observations = _Observations(agent.layout, None)
        self.net = agent.net
        self.value = value

    def forward(self, *inputs: Tensor) -> tuple[Tensor, ...]:
        obs = self.observations(inputs)
        q = self.net.mask(self.net.body.plain(0, obs if self.net.plain else self.net.front(obs)), obs)
        return (q.argmax(1), q, q.amax(1)) if self.value else (q.argmax(1), q)


class _Actor(nn.Module):
    """SAC, TD3 and DDPG (:class:`advantage.algos.offpolicy.ContinuousAgent`): tanh of the actor's
    output (SAC: of its mean), mapped affinely onto the action bounds."""

    def __init__(self, agent: Any):
        super().__init__()
        self.observations = _Observations(agent.layout, agent.obs_norm)
        self.actor = agent.actor
        self.encoder = agent.encoder
        self.mean = agent.mean  # the pre-tanh mean in the actor's output (SAC: its first half; gSDE: clipped)
        self.register_buffer("low", torch.as_tensor(agent.low, dtype=torch.float32))
        self.register_buffer("high", torch.as_tensor(agent.high, dtype=torch.float32))

    def forward(self, *inputs: Tensor) -> tuple[Tensor, ...]:
        obs = self.observations(inputs)
        if self.encoder is not None:
            x = self.encoder(obs)
        elif isinstance(obs, dict):
            x = torch.cat([v.reshape(v.shape[0], -1) for v in obs.values()], 1)
        else:
            x = obs
        out = self.actor.plain(0, x)
        return self.low + (torch.tanh(self.mean(out)) + 1) * 0.5 * (self.high - self.low), out


class _Table(nn.Module):
    """Tabular Q-learning: the greedy action of the state's row, its Q-values, their max."""

    def __init__(self, q: np.ndarray, value: bool):
        super().__init__()
        self.register_buffer("q", torch.as_tensor(q, dtype=torch.float32))
        self.value = value

    def forward(self, *inputs: Tensor) -> tuple[Tensor, ...]:
        q = self.q[inputs[0]]
        return (q.argmax(1), q, q.amax(1)) if self.value else (q.argmax(1), q)


@dataclass
class Exported:
    """The module to export, with what describes its inputs and outputs."""

    module: nn.Module
    layout: ObsLayout | None  # None: a tabular agent's integer states
    input_names: list[str]
    output_names: list[str]
    state_shape: tuple[int, ...] | None  # a recurrent policy's state per env

    def sample_inputs(self, batch: int, seed: int = 0) -> tuple[np.ndarray, ...]:
        """``batch`` observations drawn from the observation space (and a random state)."""
        rng = np.random.default_rng(seed)
        if self.layout is None:
            n = self.module.q.shape[0]
            return (rng.integers(0, n, size=batch, dtype=np.int64),)
        space = self.layout.space
        space.seed(seed)
        obs = self.layout.empty(batch)
        for i in range(batch):
            self.layout.write(obs, i, space.sample())
        stored = self.layout.stored(obs)
        leaves = [stored[leaf.key] for leaf in self.layout.leaves] if self.layout.is_tree else [stored]
        if self.state_shape is not None:
            leaves.append(rng.standard_normal((batch, *self.state_shape)).astype(np.float32) * 0.5)
        return tuple(leaves)


def exportable(algo: str, agent: Any, value: bool, policy: tuple[int, str] | None = None) -> Exported:
    """The plain-op module for ``agent``, on copies of its networks (the agent is left as it is);
    ``policy``: (index, name) of the one policy of several to export alone."""
    ex = _exportable(algo, agent, value, policy)
    ex.module = copy.deepcopy(ex.module).cpu().eval()
    return ex


def _exportable(algo: str, agent: Any, value: bool, policy: tuple[int, str] | None) -> Exported:

    outputs = ["action", "policy_out"] + (["value"] if value else [])
    if policy is not None:
        return _one_policy(algo, agent, value, *policy, outputs)
    if isinstance(agent, TabularAgent):
        return Exported(_Table(agent.Q, value), None, ["obs"], outputs, None)
    names = [input_name(leaf.key) for leaf in agent.layout.leaves]
    if isinstance(agent, Agent):
        state = tuple(agent.net.front.memory.state_shape) if agent.recurrent else None
        # a centralized critic's input (MAPPO) is no input of the policy alone (not of a memory's,
        # whose state holds the critic's too)
        actor_only = not value and agent.layout.critic is not None and state is None
        layout = agent.layout.actor_part() if actor_only else agent.layout
        names = [input_name(leaf.key) for leaf in layout.leaves]
        module = _ActorCritic(agent, value, layout)
        if state is not None:
            names, outputs = names + ["state"], outputs + ["state_out"]
        return Exported(module, layout, names, outputs, state)
    if isinstance(agent, QAgent):
        return Exported(_QNetwork(agent, value), agent.layout, names, outputs, None)
    if isinstance(agent, ContinuousAgent):
        if value:
            raise UsageError(
                f"{algo}'s value is a critic of state and action, which the export leaves out; "
                "export its actor alone (without --value)"
            )
        return Exported(_Actor(agent), agent.layout, names, outputs, None)
    raise UsageError(f"{algo} agents cannot be exported to ONNX")


def _one_policy(algo: str, agent: Any, value: bool, k: int, name: str, outputs: list[str]) -> Exported:
    groups = agent.net.groups if isinstance(agent, Agent) else 1
    if groups == 1:
        raise UsageError(
            f"--policy exports one policy of several (policies=type or agent), and this {algo} run "
            "has one policy: export it without --policy"
        )
    if agent.recurrent:
        raise UsageError(
            "--policy exports one policy's towers, and this run's memory steps every policy's at once: "
            "export the graph of all policies (without --policy), which takes each row's group"
        )
    layout = policy_layout(agent.layout, name, value)
    names = [input_name(leaf.key) for leaf in layout.leaves]
    return Exported(_OnePolicy(agent, value, layout, k), layout, names, outputs, None)


def _require_onnx() -> Any:
    try:
        import onnx  # the [export] extra
        import onnxruntime  # the [export] extra
    except ImportError:
        raise UsageError(f"ONNX export needs onnx and onnxruntime: {EXPORT_EXTRA}") from None
    return onnx, onnxruntime


def export_onnx(
    algo: str,
    env: str,
    agent: Any,
    path: str | Path,
    value: bool = False,
    step: int | None = None,
    policy: tuple[int, str] | None = None,
) -> float:
    """Write ``agent``'s policy to ``path`` (``policy``: (index, name) of one policy of several,
    alone) and return the parity check's largest absolute difference between onnxruntime's
    outputs and PyTorch's on sample observations (UsageError if an integer output, e.g. an
    action, differs)."""
    onnx, ort = _require_onnx()
    ex = exportable(algo, agent, value, policy)
    module = ex.module
    example = tuple(torch.from_numpy(x) for x in ex.sample_inputs(2))
    batch = torch.export.Dim("batch", min=1)
    shapes = tuple({0: batch} for _ in example)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # the exporter reports its stages on stdout and warns about packages it could use (torchvision)
    quiet = logging.getLogger("torch.onnx")
    level, quiet.level = quiet.level, logging.ERROR
    try:
        with torch.no_grad(), warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            program = torch.onnx.export(
                module,
                example,
                input_names=ex.input_names,
                output_names=ex.output_names,
                dynamic_shapes=(shapes,),
                opset_version=OPSET,
                dynamo=True,
                verbose=False,
            )
    except Exception as exc:
        raise UsageError(
            f"torch.onnx could not export this {algo} policy: {type(exc).__name__}: {exc}"
        ) from None
    finally:
        quiet.level = level
    model = program.model_proto
    meta = {
        "advantage.algo": algo,
        "advantage.env": env,
        "advantage.inputs": json.dumps(ex.input_names),
        "advantage.outputs": json.dumps(ex.output_names),
        "advantage.state_shape": json.dumps(ex.state_shape),
    }
    if step is not None:
        meta["advantage.step"] = str(step)
    if policy is not None:
        meta["advantage.policy"] = policy[1]
    if ex.layout is not None:
        for leaf in ex.layout.leaves:
            if leaf.kind == "text":
                meta[f"advantage.vocabulary.{input_name(leaf.key)}"] = json.dumps(list(leaf.vocabulary))
    for key, text in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, text
    tmp = path.with_name(path.name + ".tmp")
    onnx.save_model(model, str(tmp))
    tmp.replace(path)
    return parity(ex, path)


def parity(ex: Exported, path: Path) -> float:
    """The largest |onnxruntime − PyTorch| over the float outputs on :data:`PARITY_BATCH` sample
    observations; UsageError if an integer output (an action) differs."""
    _, ort = _require_onnx()
    inputs = ex.sample_inputs(PARITY_BATCH, seed=1)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = session.run(ex.output_names, dict(zip(ex.input_names, inputs, strict=True)))
    with torch.no_grad():
        want = [t.numpy() for t in ex.module(*(torch.from_numpy(x) for x in inputs))]
    worst = 0.0
    for name, a, b in zip(ex.output_names, got, want, strict=True):
        if a.shape != b.shape:
            raise UsageError(f"the exported '{name}' has shape {a.shape}, PyTorch's {b.shape}")
        if np.issubdtype(b.dtype, np.integer):
            if not np.array_equal(a, b):
                raise UsageError(f"the exported '{name}' differs from PyTorch's on sample observations")
        else:
            worst = max(worst, float(np.abs(a.astype(np.float64) - b).max(initial=0.0)))
    return worst


class OnnxPolicy:
    """An exported policy run by onnxruntime, as :func:`advantage.run.evaluate.evaluate_episodes`
    calls a policy: a batch of observations as the vector env holds them (→ actions), and for a
    recurrent one the episode starts, where its state is reset to zeros."""

    def __init__(self, path: str | Path, layout: ObsLayout):
        _, ort = _require_onnx()
        path = Path(path)
        if not path.is_file():
            raise UsageError(f"{path} does not exist; write it with `advantage export RUN --onnx {path}`")
        try:
            self.session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        except Exception as exc:
            raise UsageError(
                f"{path} is not an ONNX model onnxruntime can run ({type(exc).__name__})"
            ) from None
        meta = self.session.get_modelmeta().custom_metadata_map
        if "advantage.inputs" not in meta:
            raise UsageError(
                f"{path} was not written by `advantage export`; it lacks the advantage.* metadata"
            )
        if "advantage.policy" in meta:
            raise UsageError(
                f"{path} holds the policy of '{meta['advantage.policy']}' alone, and evaluation acts for "
                "every agent: evaluate the export of all policies (`advantage export RUN --onnx F`)"
            )
        self.meta = meta
        self.layout = layout
        self.inputs = json.loads(meta["advantage.inputs"])
        if layout.critic is not None and input_name(CRITIC_KEY) not in self.inputs:
            layout = self.layout = layout.actor_part()  # a policy exported without its critic's input
        state = json.loads(meta["advantage.state_shape"])
        self.state_shape = tuple(state) if state is not None else None
        expected = [input_name(leaf.key) for leaf in layout.leaves]
        if self.inputs[: len(expected)] != expected:
            raise UsageError(
                f"{path} takes inputs {self.inputs}, and this env's observations are {layout}; "
                "evaluate it on the env it was exported from"
            )
        for leaf in layout.leaves:
            saved = meta.get(f"advantage.vocabulary.{input_name(leaf.key)}")
            if leaf.kind == "text" and (saved is None or tuple(json.loads(saved)) != leaf.vocabulary):
                raise UsageError(f"{path} was exported with another vocabulary for '{leaf.key or 'obs'}'")
        self.state: np.ndarray | None = None

    @property
    def recurrent(self) -> bool:
        return self.state_shape is not None

    def __call__(self, obs: Any, episode_start: Any = None) -> np.ndarray:
        stored = self.layout.stored(obs)
        leaves = [stored[leaf.key] for leaf in self.layout.leaves] if self.layout.is_tree else [stored]
        feed = dict(zip(self.inputs, leaves, strict=False))
        if self.recurrent:
            n = len(leaves[0])
            if self.state is None or len(self.state) != n:
                self.state = np.zeros((n, *self.state_shape), dtype=np.float32)
            elif episode_start is not None:
                self.state[np.asarray(episode_start, dtype=bool)] = 0.0
            feed["state"] = self.state
            action, self.state = self.session.run(["action", "state_out"], feed)
            return action
        return self.session.run(["action"], feed)[0]
