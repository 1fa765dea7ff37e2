"""The flexion balance: rare knee angles weigh more in the training loss, the mean frame one."""

import numpy as np
import pytest
import torch

from aepm.flexion_balance import CAP, FlexionBalance
from aepm.model import AEPM, AEPMConfig
from aepm.train import TrainSettings, loss_weights, point_loss, window_loss


def test_rare_angles_weigh_more_and_the_mean_frame_weighs_one():
    rng = np.random.default_rng(0)
    # mostly walking's 0-60 deg, a few deep sits near 110 deg, one frame at 160
    flexion = np.concatenate([rng.uniform(0, 60, 9000), rng.normal(110, 3, 300), [160.0]])
    balance = FlexionBalance.fit(flexion, power=0.5)
    weights = balance(flexion)
    assert weights.mean() == pytest.approx(1.0, abs=1e-4)
    assert balance(np.array([110.0]))[0] > 2 * balance(np.array([30.0]))[0]
    assert weights.max() <= CAP * 1.01  # the lone frame at 160 deg is capped, not weighted by its rarity
    assert balance(np.array([160.0]))[0] == pytest.approx(weights.max())
    # a square root of the density: four times rarer (after smoothing) is about twice the weight
    uniform = FlexionBalance.fit(np.concatenate([np.linspace(0, 40, 8000), np.linspace(60, 100, 2000)]), 0.5)
    assert uniform(np.array([80.0]))[0] / uniform(np.array([20.0]))[0] == pytest.approx(2.0, rel=0.02)
    with pytest.raises(ValueError, match="positive"):
        FlexionBalance.fit(flexion, power=0.0)


def _model(point: bool) -> AEPM:
    torch.manual_seed(1)
    model = AEPM(AEPMConfig(causal=True, n_heads=2, temporal_span=7, point_estimate=point)).eval()
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.normal_(0.0, 0.3)
    return model


@pytest.mark.parametrize("best_of_n", [False, True])
def test_a_sampled_models_loss_scales_with_each_frames_weight(best_of_n):
    settings = TrainSettings(temporal_span=7, sequence_frames=30)
    model = _model(point=False)
    sequence = torch.randn(2, 30, 16, 3)
    weights = loss_weights(model.config, settings)
    plain = window_loss(model, sequence, weights, best_of_n, per_frame=True)
    ones = window_loss(model, sequence, weights, best_of_n, per_frame=True, balance=torch.ones(2, 30))
    torch.testing.assert_close(ones, plain)
    # best-of-N picks the best sample per frame, which a frame's own weight does not change
    tripled = window_loss(model, sequence, weights, best_of_n, per_frame=True, balance=torch.full((2, 30), 3.0))
    torch.testing.assert_close(tripled, 3 * plain)
    # a frame without weight: its target no longer matters
    only_early = torch.ones(2, 30)
    only_early[:, -1] = 0.0
    moved = sequence.clone()
    moved[:, -1, model.config.knee_index] += 1.0
    a = window_loss(model, sequence, weights, best_of_n, per_frame=True, balance=only_early)
    b = window_loss(model, moved, weights, best_of_n, per_frame=True, balance=only_early)
    assert not torch.isclose(a, window_loss(model, moved, weights, best_of_n, per_frame=True))
    torch.testing.assert_close(a, b)


def test_a_point_models_balance_weighs_the_squared_error_and_not_the_likelihood():
    settings = TrainSettings(temporal_span=7, sequence_frames=30)
    model = _model(point=True)
    sequence = torch.randn(2, 30, 16, 3)
    weights = loss_weights(model.config, settings)
    plain = point_loss(model, sequence, weights)
    torch.testing.assert_close(point_loss(model, sequence, weights, balance=torch.ones(2, 30)), plain)
    losses = [point_loss(model, sequence, weights, balance=torch.full((2, 30), c)) for c in (0.0, 1.0, 2.0)]
    accuracy = losses[1] - losses[0]  # the squared error's share: linear in the weight, positive
    assert accuracy > 0
    torch.testing.assert_close(losses[2] - losses[1], accuracy)
    # with no weight, only the likelihood is left, and it is not zero: σ still learns every frame's error
    assert losses[0] != 0
