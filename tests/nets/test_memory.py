"""Memory: the episode-start reset, the stored initial states, the sequence minibatches, the
transformer against a step-by-step reference, and the recurrent network's backward against
autograd, each on a tiny hand-made env."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from advantage.algos import ppo
from advantage.algos.onpolicy import Batch, collect_rollout, estimate_advantages
from advantage.core.optim import FlatOptimizer, gradient_step
from advantage.core.parts import configure
from advantage.core.recurrence import Recurrence
from advantage.nets.distributions import Categorical
from advantage.nets.memory import Memory, Transformer
from advantage.nets.policy import ActorCritic, Front


def learner_on_count_env(memory="lstm", num_envs=2, num_steps=8, **kw):
    # CountEnv(3, terminal): obs 0, 1, 2 then the episode terminates; every 3rd step starts one
    cfg = configure(ppo.PPOConfig,
        env="toy_envs:CountEnv", env_kwargs={"length": 3, "terminal": True}, num_envs=num_envs,
        num_steps=num_steps, batch_size=num_envs * num_steps, memory=memory, memory_size=4,
        total_steps=10_000, **kw,
    )  # fmt: skip
    learner = ppo.build(cfg)
    collect_rollout(learner, learner.rollout)
    return learner


def test_the_state_stored_at_an_episode_start_is_zero_and_the_others_carry_on():
    learner = learner_on_count_env(seq_len=1)  # sequences of one step: a state kept for every step
    rollout, net = learner.rollout, learner.agent.net
    starts = rollout.starts[:, 0].tolist()
    assert starts == [True, False, False] * 2 + [True, False]  # steps 0, 3, 6 start episodes
    norms = rollout.states.flatten(2).abs().sum(-1)  # [T, N]
    assert (norms[rollout.starts] == 0).all()  # the zero state, not the last episode's
    assert (norms[~rollout.starts] > 0).all()
    # the state stored for step t + 1 is the memory's output after step t (inside an episode)
    with torch.no_grad():
        for t in (0, 1, 3, 4):
            rec = Recurrence(rollout.states[t], rollout.starts[t : t + 1])
            net(rollout.obs[t : t + 1], rec)
            torch.testing.assert_close(rec.final, rollout.states[t + 1])


def test_replaying_the_sequences_reproduces_what_acted():
    learner = learner_on_count_env(num_envs=3, num_steps=12, seq_len=4)
    rollout, net = learner.rollout, learner.agent.net
    assert rollout.states.shape[:2] == (3, 3)  # kept where the sequences begin: steps 0, 4, 8
    advantages, returns = estimate_advantages(rollout, learner.cfg)
    batch = Batch.of(rollout, advantages, returns, torch.device("cpu"), seq_len=4)
    assert batch.units == 3 * 3 and batch.recurrence.starts.shape == (4, 9)  # 3 chunks × 3 envs
    with torch.no_grad():
        out, values = net(batch.obs, batch.recurrence)
    log_probs = net.dist.log_prob(net.dist.params(out), batch.actions)
    torch.testing.assert_close(values, batch.values_old, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(log_probs, batch.log_prob_old, rtol=1e-5, atol=1e-6)
    # a minibatch of sequences: sequence c·N + n is steps 4c … 4c+3 of env n, from its stored state
    mb = batch.select(torch.tensor([5, 1]))
    for col, (c, n) in enumerate([(1, 2), (0, 1)]):
        torch.testing.assert_close(mb.obs[:, col], rollout.obs[4 * c : 4 * c + 4, n])
        torch.testing.assert_close(mb.recurrence.state[col], rollout.states[c, n])
        rows = torch.arange(4) * 2 + col
        torch.testing.assert_close(mb.actions[rows], rollout.actions[4 * c : 4 * c + 4, n])
        torch.testing.assert_close(mb.advantages[rows], advantages[4 * c : 4 * c + 4, n])


@pytest.mark.parametrize("kind", ["lstm", "gru"])
def test_memory_resets_inside_sequences_known_answer(kind):
    """The packed segments give what stepping the RNN one step at a time, zeroing its state at
    each episode start, gives."""
    torch.manual_seed(0)
    memory = Memory(kind, 2, 3)
    x = torch.randn(5, 3, 2)  # L = 5 steps of M = 3 sequences
    state = torch.randn(3, *memory.state_shape)
    starts = torch.tensor([[False, True, False], [False, False, False], [True, False, True],
                           [False, False, True], [False, True, False]])  # fmt: skip
    rec = Recurrence(state, starts)
    out = memory.sequence(x, rec)
    rnn = memory.rnns[0]
    for col in range(3):
        h, c = state[col, 0, 0][None, None], state[col, 0, -1][None, None]
        for t in range(5):
            if starts[t, col]:
                h, c = torch.zeros_like(h), torch.zeros_like(c)
            if kind == "lstm":
                step, (h, c) = rnn(x[t : t + 1, col : col + 1], (h, c))
            else:
                step, h = rnn(x[t : t + 1, col : col + 1], h)
            torch.testing.assert_close(out[t, col], step[0, 0])
        torch.testing.assert_close(rec.final[col, 0, 0], h[0, 0])
        if kind == "lstm":
            torch.testing.assert_close(rec.final[col, 0, 1], c[0, 0])


def transformer_reference(memory: Transformer, x, state, starts):
    """Each step of each sequence on its own, by the definition: the attended steps listed one by
    one (the cache's seen steps of the episode, then the sequence's, at most W back)."""
    length, m, _ = x.shape
    context, size = memory.context, memory.size
    tower = memory.towers[0]
    outs = torch.zeros(length, m, size)
    for col in range(m):
        # (key, value per block, steps ago at t = 0) of every step the first one may see
        past = [] if starts[0, col] else [
            ([state[col, 0, w, 2 * n * size : (2 * n + 1) * size] for n in range(memory.layers)],
             [state[col, 0, w, (2 * n + 1) * size : (2 * n + 2) * size] for n in range(memory.layers)],
             context - w)
            for w in range(context) if state[col, 0, w, -1] > 0.5
        ]  # fmt: skip
        steps = []  # this sequence's steps so far in this episode: (keys, values, index)
        for t in range(length):
            if starts[t, col]:
                past, steps = [], []
            h = tower.embed(x[t, col])
            keys, values = [], []
            for n, block in enumerate(tower.blocks):
                q, k, v = block.qkv(block.norm1(h)).chunk(3)
                keys.append(k)
                values.append(v)
                seen = [(ks[n], vs[n], ago + t) for ks, vs, ago in past if ago + t <= context]
                seen += [(ks[n], vs[n], t - i) for ks, vs, i in steps if t - i <= context]
                seen.append((k, v, 0))
                heads, width = block.heads, size // block.heads
                attended = []
                for head in range(heads):
                    part = slice(head * width, (head + 1) * width)
                    scores = torch.stack([
                        q[part] @ key[part] / width**0.5 + block.bias[head, ago] for key, _, ago in seen
                    ])  # fmt: skip
                    weights = torch.softmax(scores, 0)
                    parts = [value[part] for _, value, _ in seen]
                    attended.append(sum(w * v for w, v in zip(weights, parts, strict=True)))
                h = h + block.out(torch.cat(attended))
                h = h + block.ff(block.norm2(h))
            steps.append((keys, values, t))
            outs[t, col] = tower.norm(h)
    return outs


def test_transformer_attends_to_the_last_w_steps_of_the_episode_known_answer():
    torch.manual_seed(0)
    memory = Transformer(3, 8, 1, context=3, layers=2, heads=2)
    for block in memory.towers[0].blocks:
        torch.nn.init.normal_(block.bias)  # the distances matter
    x = torch.randn(7, 4, 3)  # L = 7 steps of M = 4 sequences, longer than the window of 3
    starts = torch.zeros(7, 4, dtype=torch.bool)
    starts[0, 1] = starts[2, 2] = starts[5, 2] = starts[4, 3] = True
    # a cache of 3 steps, of which sequence 3 has seen only the last in its episode
    warm_starts = torch.tensor([[True] * 4, [False] * 4, [False] * 4, [False, False, False, True]])
    with torch.no_grad():
        warm = Recurrence(memory.initial(4), warm_starts)
        memory.sequence(torch.randn(4, 4, 3), warm)
    state = warm.final
    assert state[3, 0, :, -1].tolist() == [0.0, 0.0, 1.0] and state[0, 0, :, -1].tolist() == [1.0] * 3
    with torch.no_grad():
        rec = Recurrence(state, starts)
        out = memory.sequence(x, rec)
        torch.testing.assert_close(out, transformer_reference(memory, x, state, starts))
        # acting one step at a time carries the cache: the same outputs and the same final cache
        carried = state
        for t in range(7):
            step = Recurrence(carried * (~starts[t]).view(4, 1, 1, 1), starts[t : t + 1])
            torch.testing.assert_close(memory.sequence(x[t : t + 1], step)[0], out[t])
            carried = step.final
        torch.testing.assert_close(carried, rec.final)


def memory_of(kind: str, in_dim: int, towers: int):
    if kind == "transformer":
        return Transformer(in_dim, 4, towers, context=2, layers=2, heads=2)
    return Memory(kind, in_dim, 5, towers)


@pytest.mark.parametrize("kind", ["lstm", "gru", "transformer"])
@pytest.mark.parametrize("towers", [1, 2])
def test_a_recurrent_gradient_step_reaches_the_memory(kind, towers):
    torch.manual_seed(0)
    front = Front([], 3, memory_of(kind, 3, towers))
    net = ActorCritic(front, Categorical(2), (6,), "tanh", True)
    optim = FlatOptimizer(net, 0.0)
    obs = torch.randn(4, 3, 3)  # L = 4 steps of M = 3 sequences
    starts = torch.rand(4, 3) < 0.3
    state = torch.randn(3, *front.memory.state_shape)
    d_out, d_value = torch.randn(12, 2), torch.randn(12)

    def loss():
        out, value = net(obs, Recurrence(state, starts))
        return (out * d_out).sum() + (value * d_value).sum()

    expected = torch.autograd.grad(loss(), list(net.parameters()), allow_unused=True)
    gradient_step(optim, loss())
    for p, want in zip(net.parameters(), expected, strict=True):
        want = torch.zeros_like(p) if want is None else want
        torch.testing.assert_close(p.grad, want, rtol=1e-4, atol=1e-5)
    assert sum(p.grad.abs().sum() for p in front.memory.parameters()) > 0


def test_predict_carries_the_memory_and_episode_start_resets_it():
    learner = learner_on_count_env()
    agent = learner.agent
    obs = np.array([[0.0], [0.0]], np.float32)
    first = agent.actions(obs)
    state = agent.carry.state.clone()
    assert state.abs().sum() > 0 and not agent.carry.starts.any()
    agent.actions(obs)
    assert not torch.equal(agent.carry.state, state)  # it carried on
    agent.actions(obs, episode_start=[True, True])  # a new episode: from the zero state again
    assert torch.equal(agent.carry.state, state) and first.shape == (2,)
