
import torch

from models import ActionHead, ConvDecoder, ConvEncoder, DenseHead, TanhNormal


def test_encoder_decoder_shapes():
    encoder, decoder = ConvEncoder(32), ConvDecoder(230, 32)
    image = torch.rand(2, 3, 3, 64, 64) - 0.5
    embed = encoder(image)
    assert embed.shape == (2, 3, 1024)
    assert decoder(torch.randn(2, 3, 230)).shape == (2, 3, 3, 64, 64)


def test_channels_last_gives_same_result():
    torch.manual_seed(0)
    encoder = ConvEncoder(8)
    image = torch.rand(4, 3, 64, 64)
    expected = encoder(image)
    encoder.to(memory_format=torch.channels_last)
    torch.testing.assert_close(encoder(image), expected, rtol=1e-4, atol=1e-5)


def test_decoder_channels_last_gives_same_result():
    torch.manual_seed(0)
    decoder = ConvDecoder(20, 4)
    feat = torch.randn(5, 20)
    expected = decoder(feat)
    decoder.to(memory_format=torch.channels_last)
    torch.testing.assert_close(decoder(feat), expected, rtol=1e-4, atol=1e-5)


def test_dense_head_shape():
    assert DenseHead(10, 16, 3)(torch.randn(5, 7, 10)).shape == (5, 7)


def test_action_head_initial_std_and_bounds():
    head = ActionHead(10, 3, 16, 2, init_std=5.0, min_std=1e-4, mean_scale=5.0)
    torch.nn.init.zeros_(head.net[-1].weight)
    torch.nn.init.zeros_(head.net[-1].bias)
    dist = head(torch.randn(6, 10))
    torch.testing.assert_close(dist.std, torch.full((6, 3), 5.0 + 1e-4))
    action, log_prob = dist.rsample()
    assert action.shape == (6, 3) and log_prob.shape == (6,)
    assert action.abs().max() <= 1.0
    assert torch.equal(dist.mode(), torch.zeros(6, 3))


def test_tanh_normal_log_prob_matches_change_of_variables():
    torch.manual_seed(0)
    mean, std = torch.tensor([[0.3, -0.2]]), torch.tensor([[0.5, 1.2]])
    dist = TanhNormal(mean, std)
    action, log_prob = dist.rsample()
    raw = torch.atanh(action)
    base = torch.distributions.Normal(mean, std).log_prob(raw)
    expected = (base - torch.log(1 - action.square())).sum(-1)
    torch.testing.assert_close(log_prob, expected, rtol=1e-4, atol=1e-4)


def test_tanh_normal_entropy_estimate_near_the_normal_one_for_a_small_std():
    """Near 0 tanh is the identity, so for Normal(0, 0.01) the squashed entropy is close to
    the Normal's, 0.5 log(2 pi e 1e-4) = -3.1862; the one-sample estimates average to it."""
    torch.manual_seed(0)
    dist = TanhNormal(torch.zeros(20000, 1), torch.full((20000, 1), 0.01))
    assert abs(dist.entropy().mean().item() - (-3.1862)) < 0.01


def test_sample_mode_is_near_the_mode_of_the_squashed_density():
    """Hand examples: for Normal(m, s) squashed by tanh, the density of y = tanh(x) is
    maximal where d/dx [-(x - m)^2 / 2s^2 - log(1 - tanh(x)^2)] = 0, i.e.
    x = m + 2 s^2 tanh(x)."""
    torch.manual_seed(0)
    # m = 1, s = 0.05: x* = 1 + 0.005 tanh(x*) ~ 1.0038, y* = tanh(x*) ~ 0.7634
    dist = TanhNormal(torch.full((64, 1), 1.0), torch.full((64, 1), 0.05))
    mode = dist.sample_mode(100)
    assert mode.shape == (64, 1)
    assert (mode - 0.7634).abs().max() < 0.02
    # m = 0, s = 2: x* = 8 tanh(x*) ~ 8, y* ~ 1 - 2e-7: the evaluated action is bang-bang
    dist = TanhNormal(torch.zeros(64, 1), torch.full((64, 1), 2.0))
    assert (dist.sample_mode(100).abs() > 0.99).all()
    assert dist.mode().abs().max() == 0  # tanh(mean) is another policy
