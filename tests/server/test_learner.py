"""The Double-DQN learner (paper eq. 4-7, Algorithm 2, Table I) on hand-computed values.

Stub networks stand in for the Q-network where exact Q values are needed: ``TableQ`` maps an
input tensor of sample ids [B,1] to fixed rows of a table, ``ConstQ`` returns the same row for
every input (for the acting tests, which go through preprocess on uint8 frames).
"""

import math

import numpy as np
import pydantic
import pytest
import torch
from torch import nn

from server.rl.learner import PRESETS, Batch, Learner, LearnerConfig
from server.rl.network import QNetwork, preprocess
from server.rl.schedule import greedy_probability


class TableQ(nn.Module):
    """Q(x) = table[x[:, 0]]: the input is a column of sample ids."""

    def __init__(self, table):
        super().__init__()
        self.table = nn.Parameter(torch.as_tensor(table, dtype=torch.float32))

    def forward(self, x):
        return self.table[x[:, 0].long()]


class ConstQ(nn.Module):
    """The same Q row for every input frame."""

    def __init__(self, q):
        super().__init__()
        self.q = nn.Parameter(torch.as_tensor(q, dtype=torch.float32))

    def forward(self, x):
        return self.q.expand(x.shape[0], -1)


def stub_learner(online_table, target_table, **cfg):
    cfg = LearnerConfig(**{"input_size": 16, "widths": (2, 2, 2, 2, 2), "fc": (3, 3), "gamma": 0.9, **cfg})
    lrn = Learner(cfg, net_fn=lambda: TableQ(online_table))
    lrn.target = TableQ(target_table)
    return lrn


def ids(*xs):
    return torch.tensor([[float(x)] for x in xs])


def tiny_cfg(**kw):
    return LearnerConfig(**{"input_size": 16, "widths": (2, 2, 2, 2, 2), "fc": (3, 3), "lr": 1e-3, **kw})


def frames(n, h=16, w=16, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (n, h, w, 3), dtype=np.uint8)


# ---- eq. 4: the Bellman target ----------------------------------------------------------------

def test_clip_at_both_ends():
    # s'0: both nets say [1, 0, 0]; s'1: both say [-1, -2, -3] (argmax 0 either way)
    table = [[1.0, 0.0, 0.0], [-1.0, -2.0, -3.0]]
    lrn = stub_learner(table, table)
    y = lrn.td_target(torch.tensor([0.5, -0.8]), ids(0, 1), torch.tensor([False, False]))
    # unclipped: 0.5 + 0.9*1 = 1.4 -> 1;  -0.8 + 0.9*(-1) = -1.7 -> -1
    assert torch.allclose(y, torch.tensor([1.0, -1.0]))
    lrn_nc = stub_learner(table, table, clip=False)
    y = lrn_nc.td_target(torch.tensor([0.5, -0.8]), ids(0, 1), torch.tensor([False, False]))
    assert torch.allclose(y, torch.tensor([1.4, -1.7]))
    # inside the range: untouched
    y = lrn.td_target(torch.tensor([0.05]), ids(0), torch.tensor([False]))
    assert torch.allclose(y, torch.tensor([0.95]))


def test_terminal_is_the_reward_without_bootstrap():
    table = [[5.0, 5.0, 5.0]]
    lrn = stub_learner(table, table, clip=False)
    y = lrn.td_target(torch.tensor([0.3, -1.0, 0.3]), ids(0, 0, 0), torch.tensor([True, True, False]))
    assert torch.allclose(y, torch.tensor([0.3, -1.0, 0.3 + 0.9 * 5.0]))


def test_double_vs_single_action_selection():
    online = [[0.5, 0.0, 0.0]]  # argmax_theta = 0
    target = [[0.2, 0.8, 0.0]]  # argmax_theta' = 1
    r, s2, t = torch.tensor([0.1]), ids(0), torch.tensor([False])
    y_double = stub_learner(online, target, double=True).td_target(r, s2, t)
    y_single = stub_learner(online, target, double=False).td_target(r, s2, t)
    assert y_double.item() == pytest.approx(0.1 + 0.9 * 0.2)  # a* = 0 by theta, valued by theta'
    assert y_single.item() == pytest.approx(0.1 + 0.9 * 0.8)  # plain max over theta'


def test_target_net_false_uses_the_online_net():
    online = [[0.5, 0.0, 0.0]]
    target = [[0.2, 0.8, 0.0]]
    r, s2, t = torch.tensor([0.1]), ids(0), torch.tensor([False])
    for double in (True, False):
        y = stub_learner(online, target, target_net=False, double=double).td_target(r, s2, t)
        assert y.item() == pytest.approx(0.1 + 0.9 * 0.5)


def test_target_has_no_gradient():
    lrn = stub_learner([[0.5, 0.0, 0.0]], [[0.2, 0.8, 0.0]])
    y = lrn.td_target(torch.tensor([0.1]), ids(0), torch.tensor([False]))
    assert not y.requires_grad


# ---- eq. 5-7: the loss ------------------------------------------------------------------------

def test_loss_equals_the_hand_sum():
    # ids 0,1 are s; ids 2,3 are s'
    online = [[0.1, 0.2, 0.3], [0.0, -0.4, 0.6], [0.7, 0.1, 0.0], [0.0, 0.0, 0.9]]
    target = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.3, 0.5, 0.0], [0.2, 0.0, 0.4]]
    beta = 0.01
    lrn = stub_learner(online, target, beta=beta)
    a, r, term = torch.tensor([1, 2]), torch.tensor([0.2, -0.3]), torch.tensor([False, False])
    total, td, reg, q_s = lrn.loss_from_tensors(ids(0, 1), a, r, ids(2, 3), term)
    # s'2: a* = argmax online [0.7,0.1,0] = 0 -> target 0.3 -> y = 0.2 + 0.27 = 0.47; Q(s0,1) = 0.2
    # s'3: a* = argmax online [0,0,0.9] = 2 -> target 0.4 -> y = -0.3 + 0.36 = 0.06; Q(s1,2) = 0.6
    td_hand = (0.47 - 0.2) ** 2 + (0.06 - 0.6) ** 2
    reg_hand = sum(v * v for row in online for v in row)
    assert td.item() == pytest.approx(td_hand, rel=1e-5)
    assert reg.item() == pytest.approx(reg_hand, rel=1e-5)
    assert total.item() == pytest.approx(td_hand + beta * reg_hand, rel=1e-5)
    assert torch.allclose(q_s, torch.tensor(online[:2]))


def test_l2_term_is_beta_times_sum_of_squares_on_a_tiny_net():
    cfg = tiny_cfg(beta=0.001)
    lrn = Learner(cfg)
    with torch.no_grad():
        for p in lrn.online.parameters():
            p.fill_(0.5)
    # conv1 3*2*11*11+2, conv2 2*2*25+2, conv3-5 3*(2*2*9+2); 16 -> conv1 2x2, all pools dropped
    # -> flatten 2*2*2 = 8; fc 8*3+3, 3*3+3, out 3*3+3
    n_params = (726 + 2) + (100 + 2) + 3 * (36 + 2) + (24 + 3) + (9 + 3) + (9 + 3)
    assert n_params == 995 == sum(p.numel() for p in lrn.online.parameters())
    assert lrn.online.pools == [False, False, False]
    assert lrn.regulariser().item() == pytest.approx(0.25 * n_params)
    # in the loss: total - td = beta * reg (small weights, so that td does not swamp it in float32)
    lrn = Learner(tiny_cfg(beta=0.5))
    with torch.no_grad():
        for p in lrn.online.parameters():
            p.fill_(0.01)
    b = Batch(frames(2), np.array([0, 1]), np.array([0.1, 0.2], np.float32), frames(2, seed=1),
              np.array([False, True]))
    total, td, reg = lrn.loss(b)
    assert reg.item() == pytest.approx(1e-4 * n_params, rel=1e-5)
    assert (total - td).item() == pytest.approx(0.5 * 1e-4 * n_params, rel=1e-4)


def test_loss_on_a_real_net_matches_an_independent_computation():
    lrn = Learner(tiny_cfg(beta=0.01, seed=3))
    with torch.no_grad():  # make theta' differ from theta
        for p in lrn.target.parameters():
            p.mul_(1.5)
    s, s2 = frames(4, 40, 60, seed=1), frames(4, 40, 60, seed=2)
    a = np.array([0, 1, 2, 1])
    r = np.array([0.5, -0.2, 0.9, -1.0], np.float32)
    term = np.array([False, False, False, True])
    total, td, _ = lrn.loss(Batch(s, a, r, s2, term))
    with torch.no_grad():
        x, x2 = preprocess(s, 16), preprocess(s2, 16)
        q, q2_on, q2_tg = lrn.online(x).numpy(), lrn.online(x2).numpy(), lrn.target(x2).numpy()
    y = [r[i] if term[i] else np.clip(r[i] + 0.9 * q2_tg[i, q2_on[i].argmax()], -1, 1) for i in range(4)]
    td_hand = sum((y[i] - q[i, a[i]]) ** 2 for i in range(4))
    reg_hand = sum(float((p.detach() ** 2).sum()) for p in lrn.online.parameters())
    assert td.item() == pytest.approx(td_hand, rel=1e-4)
    assert total.item() == pytest.approx(td_hand + 0.01 * reg_hand, rel=1e-4)


# ---- Algorithm 2: target sync -------------------------------------------------------------------

def params(net):
    return [p.detach().clone() for p in net.parameters()]


def same(xs, ys):
    return all(torch.equal(x, y) for x, y in zip(xs, ys, strict=True))


def test_target_sync_exactly_every_n_target_updates():
    lrn = Learner(tiny_cfg(n_target=3))
    b = Batch(frames(4), np.array([0, 1, 2, 0]), np.array([0.5, -0.5, 1.0, 0.0], np.float32),
              frames(4, seed=1), np.zeros(4, bool))
    assert same(params(lrn.target), params(lrn.online))
    synced = params(lrn.online)
    for u in range(1, 10):
        out = lrn.update(b)
        assert out["updates"] == u
        assert set(out) == {"loss", "td", "reg", "mean_max_q", "updates"}
        if u % 3 == 0:
            assert same(params(lrn.target), params(lrn.online)), u
            synced = params(lrn.online)
        else:
            assert same(params(lrn.target), synced), u
            assert not same(params(lrn.target), params(lrn.online)), u


# ---- acting ---------------------------------------------------------------------------------------

def const_learner(q):
    return Learner(tiny_cfg(), net_fn=lambda: ConstQ(q))


def test_q_values_and_greedy_respects_the_mask():
    lrn = const_learner([0.1, 0.9, 0.5])
    f = frames(1)[0]
    assert lrn.q_values(f).shape == (1, 3)
    assert lrn.q_values(frames(5, 30, 50)).shape == (5, 3)
    assert lrn.greedy(f) == 1
    assert lrn.greedy(f, {1}) == 2
    assert lrn.greedy(f, {1, 2}) == 0
    assert lrn.greedy(f, frozenset({0, 1})) == 2
    with pytest.raises(ValueError):
        lrn.greedy(f, {0, 1, 2})


def test_act_greedy_frequency_matches_p_greedy():
    lrn = const_learner([0.1, 0.9, 0.5])
    f = frames(1)[0]
    rng = np.random.default_rng(123)
    n, p = 3000, 0.3
    res = [lrn.act(f, p, rng) for _ in range(n)]
    frac_greedy = np.mean([g for _, g, _ in res])
    assert abs(frac_greedy - p) < 4 * math.sqrt(p * (1 - p) / n)
    assert all(a == 1 for a, g, _ in res if g)
    frac_1 = np.mean([a == 1 for a, _, _ in res])
    assert frac_1 == pytest.approx(p + (1 - p) / 3, abs=0.04)  # greedy + its share of random
    assert np.allclose(res[0][2], [0.1, 0.9, 0.5])
    masked = [lrn.act(f, 0.5, rng, mask={1}) for _ in range(300)]
    assert all(a != 1 for a, _, _ in masked)
    assert all(a == 2 for a, g, _ in masked if g)
    assert {a for a, g, _ in masked if not g} == {0, 2}
    assert all(lrn.act(f, 0.0, rng)[1] is False for _ in range(50))
    assert all(lrn.act(f, 1.0, rng)[:2] == (1, True) for _ in range(50))


# ---- §IV-G: the epsilon (= greedy probability) schedule ---------------------------------------------

def test_greedy_probability_schedule():
    assert greedy_probability(1, 101) == pytest.approx(0.1)
    assert greedy_probability(101, 101) == pytest.approx(0.9)
    assert greedy_probability(51, 101) == pytest.approx(0.5)
    assert greedy_probability(26, 101) == pytest.approx(0.3)
    assert greedy_probability(5000, 101) == pytest.approx(0.9)
    assert greedy_probability(0, 101) == pytest.approx(0.1)
    assert greedy_probability(1, 1) == pytest.approx(0.9)
    assert greedy_probability(7, 1) == pytest.approx(0.9)
    assert greedy_probability(2, 3, start=0.0, end=1.0) == pytest.approx(0.5)
    with pytest.raises(ValueError):
        greedy_probability(1, 0)


# ---- persistence --------------------------------------------------------------------------------

def test_save_load_round_trip(tmp_path):
    cfg = tiny_cfg(input_size=24, n_target=4)
    lrn = Learner(cfg)
    rng = np.random.default_rng(0)

    def batch():
        return Batch(rng.integers(0, 256, (6, 30, 40, 3), dtype=np.uint8), rng.integers(0, 3, 6),
                     rng.uniform(-1, 1, 6).astype(np.float32),
                     rng.integers(0, 256, (6, 30, 40, 3), dtype=np.uint8), rng.random(6) < 0.3)

    for _ in range(6):
        lrn.update(batch())
    lrn.save(tmp_path / "ck" / "agent")
    assert (tmp_path / "ck" / "agent.safetensors").exists() and (tmp_path / "ck" / "agent.json").exists()
    assert not list((tmp_path / "ck").glob("*.tmp"))
    other = Learner.load(tmp_path / "ck" / "agent")
    assert other.cfg == lrn.cfg and other.updates == lrn.updates == 6
    f = frames(3, 30, 40, seed=9)
    assert np.array_equal(other.q_values(f), lrn.q_values(f))
    assert same(params(other.target), params(lrn.target))
    assert not same(params(other.target), params(other.online))  # 6 updates, synced at 4
    s1, s2 = lrn.opt.state_dict(), other.opt.state_dict()
    assert s1["param_groups"] == s2["param_groups"]
    for k in s1["state"]:
        for key in s1["state"][k]:
            assert torch.equal(torch.as_tensor(s1["state"][k][key]), torch.as_tensor(s2["state"][k][key]))
    b = batch()
    o1, o2 = lrn.update(b), other.update(b)
    assert o1 == o2
    assert same(params(lrn.online), params(other.online))
    # a torn save (json from another save) is refused
    lrn.save(tmp_path / "other")
    (tmp_path / "ck" / "agent.json").write_text((tmp_path / "other.json").read_text())
    with pytest.raises(ValueError):
        Learner.load(tmp_path / "ck" / "agent")


def test_state_restores_torch_rng():
    lrn = Learner(tiny_cfg())
    tensors, meta = lrn.state()
    a = torch.rand(3)
    lrn.load_state(tensors, meta)
    assert torch.equal(torch.rand(3), a)


# ---- network and preprocessing ---------------------------------------------------------------

@pytest.mark.parametrize("size,pools,flat", [(64, [True, True, False], 256 * 2 * 2),
                                             (103, [True, True, True], 256 * 2 * 2),
                                             (227, [True, True, True], 256 * 6 * 6)])
def test_qnetwork_output_shape(size, pools, flat):
    net = QNetwork(size)
    assert net.pools == pools and net.n_flat == flat
    assert net(torch.zeros(2, 3, size, size)).shape == (2, 3)


def test_qnetwork_narrow_and_n_actions():
    net = QNetwork(103, n_actions=5, widths=(8, 8, 8, 8, 8), fc=(16, 8))
    assert net(torch.zeros(4, 3, 103, 103)).shape == (4, 5)
    with pytest.raises(ValueError):
        QNetwork(10)


def test_preprocess_resizes_and_standardises_per_image():
    f = frames(3, 90, 160)
    x = preprocess(f, 64)
    assert x.shape == (3, 3, 64, 64) and x.dtype == torch.float32
    m = x.reshape(3, -1)
    assert torch.allclose(m.mean(1), torch.zeros(3), atol=1e-4)
    assert torch.allclose(m.std(1, unbiased=False), torch.ones(3), atol=1e-3)
    assert preprocess(f[0], 64).shape == (1, 3, 64, 64)
    flat = preprocess(np.full((90, 160, 3), 77, np.uint8), 32)  # std floored: no division by 0
    assert torch.all(flat == 0)
    # channel order kept: a pure-red image has channel 0 above channels 1, 2
    red = np.zeros((20, 20, 3), np.uint8)
    red[..., 0] = 255
    y = preprocess(red, 20)
    assert torch.all(y[0, 0] > y[0, 1]) and torch.equal(y[0, 1], y[0, 2])


# ---- config ---------------------------------------------------------------------------------------

def test_presets_and_config():
    p = PRESETS["paper"]
    assert (p.lr, p.n_target, p.batch, p.beta, p.input_size) == (1e-6, 200, 32, 0.001, 227)
    assert p.widths == (96, 256, 384, 384, 256) and p.double and p.clip and p.target_net
    assert p.gamma == 0.9
    c = PRESETS["cpu"]
    assert c.batch == 32 and c.lr == 1e-4
    with pytest.raises(pydantic.ValidationError):
        LearnerConfig(learning_rate=1e-3)
    assert LearnerConfig(**c.model_dump(mode="json")) == c


# ---- learning happens ---------------------------------------------------------------------------

@pytest.mark.slow
def test_learning_drives_q_toward_the_reward():
    cfg = PRESETS["cpu"].model_copy(update={"input_size": 64, "batch": 8})
    lrn = Learner(cfg)
    f = np.random.default_rng(5).integers(0, 256, (2, 90, 160, 3), dtype=np.uint8)
    idx = np.array([0, 1] * 4)
    a = np.array([0, 2] * 4)
    r = np.array([0.7, -0.5] * 4, np.float32)
    b = Batch(f[idx], a, r, f[idx], np.ones(8, bool))

    def err():
        q = lrn.q_values(f)
        return max(abs(q[0, 0] - 0.7), abs(q[1, 2] + 0.5))

    before = err()
    for _ in range(300):
        lrn.update(b)
    after = err()
    assert before > 0.3
    assert after < 0.05, (before, after)


def test_expert_margin_loss_by_hand():
    # ids 0,1 are s; ids 2,3 are s' (terminal, so only the rewards enter the TD term)
    online = [[0.5, 0.7, 0.1], [0.2, 0.6, 0.3], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    lrn = stub_learner(online, online, beta=0.0, expert_margin=0.2, expert_weight=2.0)
    a, r, term = torch.tensor([0, 1]), torch.tensor([0.5, 0.6]), torch.tensor([True, True])
    # row 0, expert chose forward: max(0.5 + 0, 0.7 + 0.2, 0.1 + 0.2) - 0.5 = 0.4
    # row 1, expert chose left: max(0.2 + 0.2, 0.6 + 0, 0.3 + 0.2) - 0.6 = 0
    td_hand = (0.5 - 0.5) ** 2 + (0.6 - 0.6) ** 2
    for demo, margin in (([True, True], 0.4), ([False, True], 0.0), (None, 0.0)):
        total, td, _, _ = lrn.loss_from_tensors(ids(0, 1), a, r, ids(2, 3), term, demo)
        assert td.item() == pytest.approx(td_hand, abs=1e-6)
        assert total.item() == pytest.approx(td_hand + 2.0 * margin, abs=1e-6)
    off = stub_learner(online, online, beta=0.0)  # the paper: no margin term, whatever the rows
    assert off.loss_from_tensors(ids(0, 1), a, r, ids(2, 3), term, [True, True])[0].item() == pytest.approx(0.0, abs=1e-6)


def test_batch_demo_must_match_its_rows():
    f = frames(2)
    with pytest.raises(ValueError, match="demo has 1 rows"):
        Batch(s=f, a=np.zeros(2, np.int64), r=np.zeros(2, np.float32), s2=f, terminal=np.zeros(2, bool),
              demo=np.zeros(1, bool))


# ---- denormals (server/denormals.py) -------------------------------------------------------------

def _flushed() -> bool:
    return (torch.tensor([1e-39]) * 1.0).item() == 0.0  # a subnormal float32 survives unless flushed


def test_the_acting_thread_and_the_learner_thread_flush_denormals(tmp_path):
    """A trained net's subnormal weights made every forward pass ~7x slower; both threads that run
    the net must flush them, whoever started them."""
    import threading

    import cv2

    from server.rl.replay import ReplayStore
    from server.rl.worker import LearnerWorker

    seen = {}

    def acting():
        torch.set_flush_denormal(False)
        seen["before"] = _flushed()
        lr = Learner(tiny_cfg())
        seen["acting"] = _flushed()
        store = ReplayStore(tmp_path / "replay.sqlite")
        rng = np.random.default_rng(0)
        obs = [store.add_observation("s", cv2.imencode(".jpg", rng.integers(0, 256, (16, 16, 3), np.uint8))[1]
                                     .tobytes(), (1.0, 1.0, 1.0), 0, i) for i in range(3)]
        store.add_transitions("s", [(obs[i], 0, 0.1, obs[i + 1], False, True, False, 0, i) for i in range(2)])
        update = lr.update
        lr.update = lambda b: (seen.setdefault("learner", _flushed()), update(b))[1]
        torch.set_flush_denormal(False)  # the worker must not depend on what it inherits
        w = LearnerWorker(lr, store, "s")
        w.start()
        w.allow(1)
        w.wait_until(1)
        w.stop()

    t = threading.Thread(target=acting)
    t.start()
    t.join(60)
    assert seen == {"before": False, "acting": True, "learner": True}
