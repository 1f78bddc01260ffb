"""Shortcut-forcing targets: (t, d) grid, d_min = plain flow matching, detached two-half-step teacher, w(t)."""

from __future__ import annotations

import pytest
import torch

from dreamerad_models.shortcut import integrate, sample_step_and_time, shortcut_loss, shortcut_targets, step_counts


def _noise_of(targets, x1: torch.Tensor) -> torch.Tensor:
    """Recover x_0 from x_t = t x_1 + (1 - t) x_0 (t < 1 always)."""
    t = targets.t[:, None]
    return (targets.x_t - t * x1) / (1 - t)


@pytest.mark.parametrize("k_max", [1, 2, 8, 128])
def test_t_lies_on_the_grid_of_its_step_size(k_max):
    d, t = sample_step_and_time(4096, k_max, torch.Generator().manual_seed(0))
    assert set((1 / d).round().int().tolist()) == set(step_counts(k_max))
    steps = t / d
    assert torch.allclose(steps, steps.round(), atol=1e-4)
    assert bool((t >= 0).all()) and bool((t <= 1 - d + 1e-6).all())


def test_step_counts_must_be_a_power_of_two():
    assert step_counts(8) == (1, 2, 4, 8)
    with pytest.raises(ValueError, match="power of two"):
        step_counts(6)


def test_d_min_branch_is_plain_flow_matching_and_never_calls_the_network():
    x1 = torch.randn(64, 5)

    def velocity(x, t, d):
        raise AssertionError("the d_min branch must not query the network")

    targets = shortcut_targets(velocity, x1, k_max=1, generator=torch.Generator().manual_seed(1))
    assert bool(targets.is_flow.all()) and bool((targets.t == 0).all()) and bool((targets.d == 1).all())
    torch.testing.assert_close(targets.v_target, x1 - targets.x_t)


def test_teacher_target_is_detached_mean_of_two_half_steps():
    torch.manual_seed(0)
    net = torch.nn.Linear(7, 5)
    calls = []

    def velocity(x, t, d):
        calls.append(d.clone())
        return net(torch.cat([x, t[:, None], d[:, None]], dim=1))

    x1 = torch.randn(256, 5)
    targets = shortcut_targets(velocity, x1, k_max=8, generator=torch.Generator().manual_seed(2))
    assert not targets.v_target.requires_grad
    assert all(torch.allclose(c, targets.d / 2) for c in calls) and len(calls) == 2
    flow, boot = targets.is_flow, ~targets.is_flow
    assert bool(flow.any()) and bool(boot.any())
    torch.testing.assert_close(targets.d[flow], torch.full_like(targets.d[flow], 1 / 8))
    x0 = _noise_of(targets, x1)
    torch.testing.assert_close(targets.v_target[flow], (x1 - x0)[flow], atol=1e-5, rtol=1e-5)
    with torch.no_grad():
        half = targets.d / 2
        v1 = velocity(targets.x_t, targets.t, half)
        v2 = velocity(targets.x_t + v1 * half[:, None], targets.t + half, half)
    torch.testing.assert_close(targets.v_target[boot], ((v1 + v2) / 2)[boot])


def test_weight_is_point_nine_t_plus_point_one_and_loss_uses_it():
    x1 = torch.randn(32, 3)
    targets = shortcut_targets(lambda x, t, d: torch.zeros_like(x), x1, 4, torch.Generator().manual_seed(3))
    torch.testing.assert_close(targets.weight, 0.9 * targets.t + 0.1)
    expected = (targets.weight * targets.v_target.pow(2).mean(dim=1)).mean()
    torch.testing.assert_close(shortcut_loss(torch.zeros_like(x1), targets), expected)


@pytest.mark.parametrize("steps", [1, 2, 4])
def test_integrate_with_the_exact_velocity_lands_on_the_data(steps):
    x1, noise = torch.randn(4, 6), torch.randn(4, 6)
    out = integrate(lambda x, t, d: x1 - noise, noise, steps)
    torch.testing.assert_close(out, x1)
