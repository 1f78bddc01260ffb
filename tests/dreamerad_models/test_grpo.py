"""GRPO's pure functions: fusion, dense aggregation, group advantages, clipped objective, Mahalanobis ranking, the
g1/g2 split, Gaussian perturbation and the BC / KL terms; every expectation derived by hand in the comments."""

from __future__ import annotations

import math

import pytest
import torch

from dreamerad_models.grpo import (
    RewardConfig,
    SamplingConfig,
    aggregate_rewards,
    bc_loss,
    clipped_actor_loss,
    fuse_rewards,
    gaussian_sample,
    group_advantages,
    kl_loss,
    log_prob,
    mahalanobis,
    sigma_table,
    vocabulary_sample,
)

NC, DAC, EP, TTC = 0, 1, 4, 5


def _logits(safe: float, task: float) -> torch.Tensor:
    """[8] logits: the four safety dimensions at ``safe``, the four task dimensions at ``task``."""
    return torch.tensor([safe] * 4 + [task] * 4, dtype=torch.float64)


def test_fusion_of_even_logits_is_five_log_halves():
    # Every probability 0.5: L = 4 log 0.5; S = log(14 * 0.5 / 14 + 1e-6) ~ log 0.5 -> r_total = 5 log 0.5.
    r = fuse_rewards(_logits(0.0, 0.0)[None])
    assert r.item() == pytest.approx(5 * math.log(0.5), abs=1e-5)
    # Unnormalised S sums the weights: log(14 * 0.5 + 1e-6) = log 7.
    r = fuse_rewards(_logits(0.0, 0.0)[None], RewardConfig(normalise_task=False))
    assert r.item() == pytest.approx(4 * math.log(0.5) + math.log(7.0), abs=1e-5)


def test_a_predicted_collision_drives_r_total_towards_minus_infinity():
    # log sigmoid(x) ~ x for x << 0: the NC logit itself sets r_total, so it falls without bound.
    values = []
    for nc_logit in (-10.0, -100.0, -1000.0):
        logits = _logits(20.0, 20.0)
        logits[NC] = nc_logit
        values.append(fuse_rewards(logits[None]).item())
    assert values[0] == pytest.approx(-10.0, abs=1e-3)
    assert values[1] == pytest.approx(-100.0, abs=1e-3) and values[2] < -999.0


def test_safety_dominates_any_task_gain():
    # Collision (NC logit -10) with perfect task terms: r ~ -10 + log 1 = -10.
    collision = _logits(20.0, 20.0)
    collision[NC] = -10.0
    # Safe but every task term poor (sigmoid(-3) = 0.047): r ~ log 0.047 = -3.05, still far above the collision.
    safe_but_slow = _logits(20.0, -3.0)
    r = fuse_rewards(torch.stack([collision, safe_but_slow]))
    assert r[0].item() == pytest.approx(-10.0, abs=1e-3)
    assert r[1].item() == pytest.approx(math.log(1 / (1 + math.exp(3.0))), abs=1e-3)
    assert r[0] < r[1]


def test_task_weights_follow_epdms():
    # Only EP passes (p ~ 1, others ~ 0): S = log(5 / 14); only LK passes: S = log(2 / 14).
    ep_only, lk_only = _logits(30.0, -30.0), _logits(30.0, -30.0)
    ep_only[EP] = 30.0
    lk_only[6] = 30.0
    r = fuse_rewards(torch.stack([ep_only, lk_only]))
    assert r[0].item() == pytest.approx(math.log(5 / 14), abs=1e-4)
    assert r[1].item() == pytest.approx(math.log(2 / 14), abs=1e-4)


def test_dense_aggregation_is_the_step_mean_and_the_ablation_takes_4_s():
    r_total = torch.arange(8, dtype=torch.float64)[None]  # 0, 1, ..., 7 -> mean 3.5, last 7
    assert aggregate_rewards(r_total).item() == pytest.approx(3.5)
    assert aggregate_rewards(r_total, RewardConfig(final_only=True)).item() == pytest.approx(7.0)


def test_group_advantages_standardise_each_group_and_zero_constant_groups():
    rewards = torch.tensor([[1.0, 2.0, 3.0, 4.0], [5.0, 5.0, 5.0, 5.0], [-3.0, 0.0, 0.0, 3.0]], dtype=torch.float64)
    a = group_advantages(rewards)
    # Row 0: mean 2.5, population std sqrt(1.25) -> (-1.5, -0.5, 0.5, 1.5) / 1.118.
    expected = torch.tensor([-1.5, -0.5, 0.5, 1.5], dtype=torch.float64) / math.sqrt(1.25)
    torch.testing.assert_close(a[0], expected)
    torch.testing.assert_close(a[1], torch.zeros(4, dtype=torch.float64))
    for row in (a[0], a[2]):
        assert row.mean().item() == pytest.approx(0.0, abs=1e-12)
        assert row.pow(2).mean().item() == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize(
    "advantage, ratio, expected",
    [
        (1.0, 1.1, -1.1),  # inside the clip: -A rho
        (1.0, 1.5, -1.2),  # A > 0 above 1 + eps: max(-1.5, -1.2) = -1.2 (clipped)
        (1.0, 0.5, -0.5),  # A > 0 below 1 - eps: max(-0.5, -0.8) = -0.5 (unclipped, pessimistic)
        (-1.0, 1.5, 1.5),  # A < 0 above 1 + eps: max(1.5, 1.2) = 1.5 (unclipped)
        (-1.0, 0.5, 0.8),  # A < 0 below 1 - eps: max(0.5, 0.8) = 0.8 (clipped)
    ],
)
def test_clipped_objective_values(advantage, ratio, expected):
    new = torch.tensor([[math.log(ratio)]], dtype=torch.float64, requires_grad=True)
    old = torch.zeros(1, 1, dtype=torch.float64)
    loss = clipped_actor_loss(new, old, torch.tensor([[advantage]], dtype=torch.float64), clip=0.2)
    assert loss.item() == pytest.approx(expected)
    loss.backward()
    # The clipped branch has no gradient; the unclipped one has d(-A rho)/d log pi = -A rho.
    clipped = expected in (-1.2, 0.8)
    assert new.grad.item() == pytest.approx(0.0 if clipped else -advantage * ratio)


def test_mahalanobis_ranks_by_sigma_not_by_euclidean_distance():
    sigma = torch.ones(8, 3)
    sigma[:, 1] = 0.5  # y twice as certain as x
    tau = torch.zeros(8, 3)
    a = torch.zeros(8, 3)
    a[-1, 1] = 1.0  # 1 m lateral at 4 s: d = 1 / 0.25 = 4
    b = torch.zeros(8, 3)
    b[-1, 0] = 1.5  # 1.5 m longitudinal at 4 s: d = 2.25 / 1 = 2.25
    d = mahalanobis(torch.stack([a, b, tau]), tau, sigma)
    torch.testing.assert_close(d, torch.tensor([4.0, 2.25, 0.0]))
    assert torch.argsort(d).tolist() == [2, 1, 0]
    # log pi = -d / 2.
    torch.testing.assert_close(log_prob(torch.stack([a, b])[None], tau[None], sigma), torch.tensor([[-2.0, -1.125]]))


def test_g1_g2_split_is_disjoint_and_g2_is_the_nearest_rest():
    distances = torch.tensor([7.0, 0.5, 3.0, 9.0, 1.0, 2.0, 8.0, 4.0, 6.0, 5.0])
    for seed in range(20):
        sample = vocabulary_sample(distances, g1=3, g2=4, temperature=4.0, generator=torch.Generator().manual_seed(seed))
        g1, g2 = set(sample.g1.tolist()), set(sample.g2.tolist())
        assert len(g1) == 3 and len(g2) == 4 and not g1 & g2
        # g2 = the four smallest distances outside g1, by hand: the ascending order minus g1, first four.
        by_distance = [1, 4, 5, 2, 7, 9, 8, 0, 6, 3]
        assert sample.g2.tolist() == [i for i in by_distance if i not in g1][:4]
        assert sample.indices.tolist() == sample.g1.tolist() + sample.g2.tolist()


def test_g1_follows_the_softmax_of_minus_distance():
    # d = (0, 50, 50, ...): softmax puts ~1 - 9 e^-50 on index 0, so one draw always picks it and g2 the next.
    distances = torch.full((10,), 50.0)
    distances[0] = 0.0
    distances[3] = 49.0
    sample = vocabulary_sample(distances, g1=1, g2=1, generator=torch.Generator().manual_seed(0))
    assert sample.g1.tolist() == [0] and sample.g2.tolist() == [3]
    # A high temperature flattens the softmax: over 400 draws every index shows up.
    seen = set()
    for seed in range(400):
        seen.update(vocabulary_sample(distances, 1, 0, temperature=1e6, generator=torch.Generator().manual_seed(seed)).g1.tolist())
    assert seen == set(range(10))


def test_too_few_candidates_for_a_group_is_an_error():
    with pytest.raises(ValueError, match="K >= g1 \\+ g2 = 8 candidates, got 5"):
        vocabulary_sample(torch.zeros(5), 4, 4)


def test_sigma_grows_linearly_with_the_horizon():
    sigma = sigma_table(SamplingConfig(sigma_x_m_per_s=0.5, sigma_y_m_per_s=0.25, sigma_heading_rad_per_s=0.1))
    torch.testing.assert_close(sigma[0], torch.tensor([0.25, 0.125, 0.05]))  # t = 0.5 s
    torch.testing.assert_close(sigma[-1], torch.tensor([2.0, 1.0, 0.4]))  # t = 4 s
    with pytest.raises(ValueError, match="SamplingConfig.temperature"):
        SamplingConfig(temperature=0.0).validate()


def test_gaussian_perturbation_has_the_policy_mean_and_sigma_spread():
    sigma = sigma_table(SamplingConfig())
    tau = torch.randn(2, 8, 3, generator=torch.Generator().manual_seed(1))
    samples = gaussian_sample(tau, sigma, 4000, torch.Generator().manual_seed(2))
    assert samples.shape == (2, 4000, 8, 3)
    z = (samples - tau[:, None]) / sigma  # standard normal per entry
    assert z.mean().abs().item() < 0.02 and abs(z.std().item() - 1.0) < 0.02


def test_bc_and_kl_terms():
    sigma = torch.full((8, 3), 2.0)
    tau, ref = torch.zeros(1, 8, 3), torch.zeros(1, 8, 3)
    ref[0, :, 0] = 1.0  # 1 m off in x at every pose
    assert bc_loss(tau, ref).item() == pytest.approx(8 / 24)  # eight |1| out of 24 entries
    assert kl_loss(tau, ref, sigma).item() == pytest.approx(0.5 * 8 * 1 / 4)  # 1/2 * 8 * 1^2 / 2^2 = 1


def test_log_ratio_guard_keeps_a_huge_ratio_finite():
    # log rho = 500 would overflow exp; clamped to 20 the loss is -A * e^20 for A = -1.
    new, old = torch.tensor([[500.0]]), torch.zeros(1, 1)
    loss = clipped_actor_loss(new, old, torch.tensor([[-1.0]]), clip=0.2, max_log_ratio=20.0)
    assert loss.item() == pytest.approx(math.exp(20.0), rel=1e-5)
