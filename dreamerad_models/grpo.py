"""GRPO with Gaussian vocabulary sampling (DreamerAD, "Reinforcement Learning with Vocabulary Sampling"): pure
functions over tensors, no model and no data access.

Shapes: ``B`` scenes, ``K`` candidates of a scene (its spatially constrained vocabulary), ``G`` group size,
``T = 8`` poses / reward steps (0.5 .. 4 s), ``D = 8`` reward dimensions in NC, DAC, DDC, TLC, EP, TTC, LK, HC order.
The policy is a deterministic trajectory ``tau_act [B, T, 3]`` made stochastic as N(tau_act, sigma^2) with a fixed
``sigma [T, 3]``:

1. ``mahalanobis``: d(x, tau_act) = sum_t sum_i (x - tau_act)^2 / sigma^2 over the scene's candidates.
2. ``vocabulary_sample``: g1 candidates drawn without replacement by softmax(-d / temperature), then the g2
   nearest candidates not drawn yet; ``gaussian_sample`` is the WorldRFT-style ablation tau = tau_act + sigma eps.
3. ``fuse_rewards``: r_total^t = L + S with L = sum_safe w_i log sigmoid(logit_i), S = log(sum_task w_j
   sigmoid(logit_j) + eps); ``aggregate_rewards``: r_final = sum_t w_t r_total^t.
4. ``group_advantages``: A = (r - mean) / std per group, zero where the group is constant.
5. ``log_prob`` = -1/2 d(tau, tau_act); ``clipped_actor_loss`` = E[max(-A rho, -A clip(rho, 1 - e, 1 + e))].
6. ``bc_loss`` = L1(tau_act, human); ``kl_loss`` = 1/2 sum (tau_act - tau_sft)^2 / sigma^2.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F

#: Reward dimensions in label order (dreamerad_data.labels.schema.METRIC_COLUMNS).
REWARD_DIMS: tuple[str, ...] = ("nc", "dac", "ddc", "tlc", "ep", "ttc", "lk", "hc")
#: NavSim's multiplicative (safety) terms.
SAFE_DIMS: tuple[str, ...] = ("nc", "dac", "ddc", "tlc")
#: NavSim's weighted-average (task) terms.
TASK_DIMS: tuple[str, ...] = ("ep", "ttc", "lk", "hc")
#: Label probabilities are clamped to [eps, 1 - eps] before the logit, so an oracle failure is a finite -9.2.
ORACLE_EPS = 1e-4
#: Reward steps (0.5 .. 4 s).
STEPS = 8


@dataclass(frozen=True)
class SamplingConfig:
    """Exploration: sigma_{t,i} = sigma_i_per_s * t [s] (grows linearly with the horizon; 2 m/s, 1 m/s, 0.1 rad/s
    give 8 m, 4 m, 0.4 rad at 4 s, the spread of the filtered vocabulary: 10 m, 5 m, 20 deg around the human end
    state), group G = g1 + g2 (G = 8 as ReCogDrive; half drawn by softmax, half the nearest neighbourhood),
    softmax temperature over -d."""

    sigma_x_m_per_s: float = 2.0
    sigma_y_m_per_s: float = 1.0
    sigma_heading_rad_per_s: float = 0.1
    g1: int = 4
    g2: int = 4
    temperature: float = 1.0

    @property
    def group_size(self) -> int:
        """G = g1 + g2."""
        return self.g1 + self.g2

    def validate(self) -> None:
        """Positive sigmas and temperature, g1, g2 >= 0 with G >= 2 (ValueError naming the field)."""
        for name in ("sigma_x_m_per_s", "sigma_y_m_per_s", "sigma_heading_rad_per_s", "temperature"):
            if not getattr(self, name) > 0:
                raise ValueError(f"SamplingConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.g1 < 0 or self.g2 < 0 or self.group_size < 2:
            raise ValueError(f"SamplingConfig needs g1, g2 >= 0 and g1 + g2 >= 2, got g1={self.g1}, g2={self.g2}")


def sigma_table(config: SamplingConfig, steps: int = STEPS, interval_s: float = 0.5) -> torch.Tensor:
    """sigma ``[T, 3]`` float32: row t (0-based) is (x, y, heading) spread at (t + 1) * interval_s."""
    time_s = interval_s * torch.arange(1, steps + 1, dtype=torch.float32)
    rates = torch.tensor([config.sigma_x_m_per_s, config.sigma_y_m_per_s, config.sigma_heading_rad_per_s])
    return time_s[:, None] * rates[None, :]


@dataclass(frozen=True)
class RewardConfig:
    """Reward fusion: w_safe = 1 (the paper), w_task = EPDMS weights (EP 5, TTC 5, LK 2, HC 2); ``normalise_task``
    divides S's sum by the task weights (14) so r_total = log(prod p_safe * weighted mean p_task) is the log of a
    PDMS-like score in (-inf, 0]; step weights w_t = 1/8 (dense) or ``final_only`` (only t = 8, the 4 s ablation)."""

    safe_weights: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    task_weights: tuple[float, ...] = (5.0, 5.0, 2.0, 2.0)
    normalise_task: bool = True
    eps: float = 1e-6
    final_only: bool = False

    def step_weights(self, steps: int = STEPS) -> torch.Tensor:
        """w_t ``[T]``: 1/T each, or (0, ..., 0, 1) when ``final_only``."""
        if self.final_only:
            return F.one_hot(torch.tensor(steps - 1), steps).float()
        return torch.full((steps,), 1.0 / steps)


@dataclass(frozen=True)
class LossConfig:
    """Policy objective: clip 0.2 (ReCogDrive); BC and KL weights 1, as the paper's L_total = L_actor + L_bc + L_kl
    sums the terms unweighted (Flow-GRPO's beta 0.04 is the ablation); ``max_log_ratio`` bounds log rho before exp
    (a numerical guard: far candidates have huge Mahalanobis distances, so one update can move log pi by
    hundreds)."""

    clip: float = 0.2
    max_log_ratio: float = 20.0
    bc_weight: float = 1.0
    kl_weight: float = 1.0


@dataclass(frozen=True)
class GroupSample:
    """Sampled candidates of one scene: ``g1 [g1]`` and ``g2 [g2]`` candidate indices (disjoint) and their
    concatenation ``indices [G]`` (g1 first)."""

    g1: torch.Tensor
    g2: torch.Tensor
    indices: torch.Tensor = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "indices", torch.cat([self.g1, self.g2]))


def mahalanobis(candidates: torch.Tensor, tau_act: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """d = sum_t sum_i (x - tau_act)^2 / sigma^2: ``candidates [..., K, T, 3]``, ``tau_act [..., T, 3]``,
    ``sigma [T, 3]`` -> ``[..., K]``."""
    diff = candidates - tau_act.unsqueeze(-3)
    return (diff.pow(2) / sigma.pow(2)).sum(dim=(-2, -1))


def vocabulary_sample(
    distances: torch.Tensor, g1: int, g2: int, temperature: float = 1.0, generator: torch.Generator | None = None
) -> GroupSample:
    """One scene's distances ``[K]`` -> g1 indices drawn without replacement with p = softmax(-d / temperature),
    then the g2 smallest-distance indices not among them; ValueError when K < g1 + g2."""
    if distances.dim() != 1:
        raise ValueError(f"distances: expected [K], got {list(distances.shape)}")
    k = distances.shape[0]
    if k < g1 + g2:
        raise ValueError(f"vocabulary sampling needs K >= g1 + g2 = {g1 + g2} candidates, got {k}")
    if g1:
        probs = torch.softmax(-distances.double() / temperature, dim=0)
        drawn = torch.multinomial(probs, g1, replacement=False, generator=generator)
    else:
        drawn = torch.zeros(0, dtype=torch.long)
    rest = torch.ones(k, dtype=torch.bool)
    rest[drawn] = False
    order = torch.argsort(distances.masked_fill(~rest, float("inf")), stable=True)
    return GroupSample(g1=drawn, g2=order[:g2])


def gaussian_sample(tau_act: torch.Tensor, sigma: torch.Tensor, group: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """WorldRFT-style exploration: ``tau_act [B, T, 3]`` -> ``[B, G, T, 3]`` = tau_act + sigma * eps, eps ~ N(0, I)."""
    eps = torch.randn((tau_act.shape[0], group, *tau_act.shape[1:]), generator=generator, dtype=tau_act.dtype)
    return tau_act.unsqueeze(1) + sigma * eps


def _indices(names: tuple[str, ...]) -> list[int]:
    return [REWARD_DIMS.index(n) for n in names]


def fuse_rewards(logits: torch.Tensor, config: RewardConfig = RewardConfig()) -> torch.Tensor:
    """Step logits ``[..., T, 8]`` (REWARD_DIMS order) -> r_total ``[..., T]`` = L + S."""
    safe_w = torch.tensor(config.safe_weights, dtype=logits.dtype)
    task_w = torch.tensor(config.task_weights, dtype=logits.dtype)
    # 1. Safety: L = sum_safe w_i log sigmoid(logit_i) (-> -inf as any safety probability -> 0).
    safe = (safe_w * F.logsigmoid(logits[..., _indices(SAFE_DIMS)])).sum(-1)
    # 2. Task: S = log(sum_task w_j sigmoid(logit_j) [/ sum w_j] + eps).
    task = (task_w * torch.sigmoid(logits[..., _indices(TASK_DIMS)])).sum(-1)
    if config.normalise_task:
        task = task / task_w.sum()
    return safe + torch.log(task + config.eps)


def aggregate_rewards(r_total: torch.Tensor, config: RewardConfig = RewardConfig()) -> torch.Tensor:
    """Dense aggregation r_final = sum_t w_t r_total^t: ``[..., T] -> [...]``."""
    return (r_total * config.step_weights(r_total.shape[-1]).to(r_total.dtype)).sum(-1)


def group_advantages(rewards: torch.Tensor, tolerance: float = 1e-6) -> torch.Tensor:
    """``rewards [B, G]`` -> (r - mean) / std per row (population std); rows with std <= tolerance -> 0."""
    mean = rewards.mean(dim=-1, keepdim=True)
    std = rewards.std(dim=-1, unbiased=False, keepdim=True)
    constant = std <= tolerance
    return torch.where(constant, torch.zeros_like(rewards), (rewards - mean) / torch.where(constant, 1.0, std))


def log_prob(samples: torch.Tensor, tau_act: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """log pi(tau) = -1/2 d(tau, tau_act) (+ const): ``samples [B, G, T, 3]``, ``tau_act [B, T, 3]`` -> ``[B, G]``."""
    return -0.5 * mahalanobis(samples, tau_act, sigma)


def clipped_actor_loss(
    log_prob_new: torch.Tensor, log_prob_old: torch.Tensor, advantages: torch.Tensor, clip: float = 0.2,
    max_log_ratio: float = 20.0,
) -> torch.Tensor:
    """E[max(-A rho, -A clip(rho, 1 - clip, 1 + clip))], rho = exp(log pi - log pi_old) with log rho clamped to
    +-max_log_ratio; all ``[B, G]`` -> scalar."""
    ratio = torch.exp(torch.clamp(log_prob_new - log_prob_old, -max_log_ratio, max_log_ratio))
    unclipped = -advantages * ratio
    clipped = -advantages * torch.clamp(ratio, 1.0 - clip, 1.0 + clip)
    return torch.maximum(unclipped, clipped).mean()


def bc_loss(tau_act: torch.Tensor, human: torch.Tensor) -> torch.Tensor:
    """L1 behaviour cloning ``[B, T, 3]`` x ``[B, T, 3]`` -> scalar mean |tau_act - human| (m and rad)."""
    return (tau_act - human).abs().mean()


def kl_loss(tau_act: torch.Tensor, tau_sft: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """KL(N(tau_act, sigma^2) || N(tau_sft, sigma^2)) = 1/2 sum_{t,i} (tau_act - tau_sft)^2 / sigma^2, batch mean."""
    return 0.5 * ((tau_act - tau_sft).pow(2) / sigma.pow(2)).sum(dim=(-2, -1)).mean()
