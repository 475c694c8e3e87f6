"""V-trace targets, the paper's advantage recursion and the hinge loss (perchbench.learning.vtrace)."""

import math

import numpy as np
import torch

from perchbench.learning.vtrace import hinge_loss, paper_advantages, vtrace_targets

GAMMA = 0.9


def _example(done=(0.0, 0.0, 0.0)):
    # 3 steps of one trajectory (T=3, B=1); ratios pi/mu = 0.5, 2.0, 1.0
    r = torch.tensor([[1.0], [2.0], [3.0]], dtype=torch.float64)
    v = torch.tensor([[0.5], [1.0], [1.5]], dtype=torch.float64)
    boot = torch.tensor([2.0], dtype=torch.float64)
    d = torch.tensor(done, dtype=torch.float64)[:, None]
    log_rhos = torch.log(torch.tensor([[0.5], [2.0], [1.0]], dtype=torch.float64))
    return r, v, boot, d, log_rhos


def test_vtrace_hand_computed_three_steps():
    # rho = c = min(1, ratio) = (0.5, 1, 1)
    # delta = rho (r + g V' - V) = 0.5 (1 + 0.9 - 0.5), (2 + 1.35 - 1), (3 + 1.8 - 1.5) = 0.7, 2.35, 3.3
    # v2 - V2 = 3.3;  v1 - V1 = 2.35 + 0.9 * 1 * 3.3 = 5.32;  v0 - V0 = 0.7 + 0.9 * 0.5 * 5.32 = 3.094
    r, v, boot, d, lr = _example()
    vs = vtrace_targets(r, v, boot, d, lr, GAMMA, rho_bar=1.0, c_bar=1.0)
    np.testing.assert_allclose(vs[:, 0].numpy(), [3.594, 6.32, 4.8], atol=1e-12)


def test_vtrace_hand_computed_with_episode_end():
    # the episode ends at step 1: delta_1 = 2 - 1.0 = 1.0 and no trace across it
    r, v, boot, d, lr = _example(done=(0.0, 1.0, 0.0))
    vs = vtrace_targets(r, v, boot, d, lr, GAMMA)
    np.testing.assert_allclose(vs[:, 0].numpy(), [0.5 + 0.7 + 0.45 * 1.0, 1.0 + 1.0, 4.8], atol=1e-12)


def test_vtrace_truncation_levels():
    # rho_bar = c_bar = 2: rho = c = (0.5, 2, 1); delta_1 = 2 * 2.35 = 4.7
    r, v, boot, d, lr = _example()
    vs = vtrace_targets(r, v, boot, d, lr, GAMMA, rho_bar=2.0, c_bar=2.0)
    v2 = 3.3
    v1 = 4.7 + 0.9 * 2.0 * v2
    v0 = 0.7 + 0.9 * 0.5 * v1
    np.testing.assert_allclose(vs[:, 0].numpy(), [0.5 + v0, 1.0 + v1, 1.5 + v2], atol=1e-12)


def test_vtrace_reduces_to_n_step_returns_on_policy():
    g = torch.Generator().manual_seed(0)
    t_len, b = 7, 5
    r = torch.randn(t_len, b, generator=g, dtype=torch.float64)
    v = torch.randn(t_len, b, generator=g, dtype=torch.float64)
    boot = torch.randn(b, generator=g, dtype=torch.float64)
    zeros = torch.zeros(t_len, b, dtype=torch.float64)
    vs = vtrace_targets(r, v, boot, zeros, zeros, GAMMA, rho_bar=1.0, c_bar=1.0)
    for t in range(t_len):
        n_step = sum(GAMMA ** k * r[t + k] for k in range(t_len - t)) + GAMMA ** (t_len - t) * boot
        np.testing.assert_allclose(vs[t].numpy(), n_step.numpy(), atol=1e-12)


def test_paper_advantage_recursion_hand_computed():
    # TD errors (1.4, 2.35, 3.3); A_2 = 3.3; A_1 = 2.35 + c_2 A_2 = 5.65; A_0 = 1.4 + c_1 A_1 = 7.05
    r, v, boot, d, lr = _example()
    adv = paper_advantages(r, v, boot, d, lr, GAMMA, c_bar=1.0, trace_decay=1.0)
    np.testing.assert_allclose(adv[:, 0].numpy(), [7.05, 5.65, 3.3], atol=1e-12)
    adv = paper_advantages(r, v, boot, d, lr, GAMMA, c_bar=1.0, trace_decay=0.5)
    np.testing.assert_allclose(adv[:, 0].numpy(), [1.4 + 0.5 * (2.35 + 0.5 * 3.3), 2.35 + 0.5 * 3.3, 3.3], atol=1e-12)
    # the ratio of step 1 is 2.0 and is truncated at c_bar = 1 (the paper's bare ratio would be 2)
    adv = paper_advantages(r, v, boot, d, lr, GAMMA, c_bar=4.0, trace_decay=1.0)
    np.testing.assert_allclose(adv[0, 0].item(), 1.4 + 2.0 * (2.35 + 3.3), atol=1e-12)


def test_hinge_loss_and_gradient_zero_where_margin_met():
    adv = torch.tensor([2.0, -1.0, 0.5, 1.0])
    log_ratio = torch.tensor([0.1, -0.2, 0.0, 0.01], requires_grad=True)
    margin = 0.1
    # A * log ratio = 0.2, 0.2 (both >= margin: no loss, no gradient), 0, 0.01
    loss = hinge_loss(adv, log_ratio, margin)
    loss.backward()
    assert math.isclose(loss.item(), ((0.1 - 0.0) + (0.1 - 0.01)) / 4, rel_tol=1e-6)
    np.testing.assert_allclose(log_ratio.grad.numpy(), [0.0, 0.0, -0.5 / 4, -1.0 / 4], atol=1e-7)
    met = torch.tensor([0.2, -0.2], requires_grad=True)
    loss = hinge_loss(torch.tensor([1.0, -1.0]), met, margin)
    loss.backward()
    assert loss.item() == 0.0
    assert torch.all(met.grad == 0)


# ---------------------------------------------------------------- PPO baseline (perchbench.learning.ppo)
def test_gae_hand_computed_and_its_limits():
    from perchbench.learning.ppo import gae
    r, v, boot, d, _ = _example()
    # TD errors (1.4, 2.35, 3.3) as above; A_t = delta_t + gamma lambda A_{t+1}
    adv, targets = gae(r, v, boot, d, GAMMA, lam=0.5)
    a2 = 3.3
    a1 = 2.35 + 0.45 * a2
    a0 = 1.4 + 0.45 * a1
    np.testing.assert_allclose(adv[:, 0].numpy(), [a0, a1, a2], atol=1e-12)
    np.testing.assert_allclose(targets.numpy(), (adv + v).numpy(), atol=1e-12)
    # lambda = 0: the TD errors; an episode end cuts the recursion
    adv0, _ = gae(r, v, boot, d, GAMMA, lam=0.0)
    np.testing.assert_allclose(adv0[:, 0].numpy(), [1.4, 2.35, 3.3], atol=1e-12)
    adv_end, _ = gae(r, v, boot, torch.tensor([[0.0], [1.0], [0.0]], dtype=torch.float64), GAMMA, lam=1.0)
    np.testing.assert_allclose(adv_end[1, 0].item(), 2.0 - 1.0, atol=1e-12)
    # lambda = 1: the n-step return minus the baseline, on random data
    g = torch.Generator().manual_seed(1)
    t_len, b = 6, 4
    rr = torch.randn(t_len, b, generator=g, dtype=torch.float64)
    vv = torch.randn(t_len, b, generator=g, dtype=torch.float64)
    bb = torch.randn(b, generator=g, dtype=torch.float64)
    adv1, _ = gae(rr, vv, bb, torch.zeros(t_len, b, dtype=torch.float64), GAMMA, lam=1.0)
    for t in range(t_len):
        n_step = sum(GAMMA ** k * rr[t + k] for k in range(t_len - t)) + GAMMA ** (t_len - t) * bb
        np.testing.assert_allclose(adv1[t].numpy(), (n_step - vv[t]).numpy(), atol=1e-12)


def test_clipped_surrogate_value_and_gradient_zero_past_the_clip():
    from perchbench.learning.ppo import clipped_surrogate_loss
    adv = torch.tensor([1.0, -1.0, 1.0, -2.0])
    # ratios 1.5 (A > 0, past 1 + 0.2: clipped), 0.5 (A < 0, past 1 - 0.2: clipped), 1.1, 1.0
    log_ratio = torch.log(torch.tensor([1.5, 0.5, 1.1, 1.0])).requires_grad_(True)
    loss = clipped_surrogate_loss(adv, log_ratio, clip=0.2)
    expected = -(1.2 * 1.0 + 0.8 * -1.0 + 1.1 * 1.0 + 1.0 * -2.0) / 4
    assert math.isclose(loss.item(), expected, rel_tol=1e-6)
    loss.backward()
    grad = log_ratio.grad.numpy()
    assert grad[0] == 0.0 and grad[1] == 0.0
    # d/dlog r of -(r A)/4 = -r A / 4
    np.testing.assert_allclose(grad[2:], [-1.1 * 1.0 / 4, 2.0 / 4], rtol=1e-6)
