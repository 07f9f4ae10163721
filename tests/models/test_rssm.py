import torch

from dreamer import config as configuration
from models import RSSM, GRUCell, make_cell
from models.rssm import gaussian_kl, gaussian_log_prob


def make_rssm(deter=16, stoch=4, hidden=16, actions=2, embed=32):
    return RSSM(GRUCell(hidden, deter), actions, embed, stoch, hidden, 0.1)


def test_observe_shapes_and_std_floor():
    rssm = make_rssm()
    post, prior = rssm.observe(torch.randn(3, 7, 32), torch.randn(3, 7, 2))
    for state in (post, prior):
        assert state.mean.shape == state.std.shape == state.stoch.shape == (3, 7, 4)
        assert state.deter.shape == (3, 7, 16)
        assert state.std.min() >= 0.1
    assert rssm.feat(post).shape == (3, 7, 20)
    torch.testing.assert_close(post.deter, prior.deter)  # posterior reuses the prior's h


def test_observe_runs_in_fp32_under_bf16_autocast():
    torch.manual_seed(0)
    rssm = make_rssm()
    embed, action = torch.randn(3, 6, 32), torch.randn(3, 6, 2)
    for given in (embed, embed.bfloat16()):  # fp32, or an encoder's bf16 embedding
        torch.manual_seed(0)
        expected = rssm.observe(given.float(), action)
        torch.manual_seed(0)
        with torch.autocast("cpu", torch.bfloat16):
            got = rssm.observe(given, action)
        for state, want in zip(got, expected):  # posterior and prior
            for x, y in zip(state, want):
                assert x.dtype == torch.float32
                torch.testing.assert_close(x, y, rtol=0, atol=0)


def test_imagine_continues_observe_consistently():
    """With the same noise, imagining from a posterior state equals stepping the prior."""
    torch.manual_seed(0)
    rssm = make_rssm()
    embed, action = torch.randn(2, 5, 32), torch.randn(2, 5, 2)
    torch.manual_seed(2)
    post, _ = rssm.observe(embed[:, :3], action[:, :3])
    last = post.map(lambda x: x[:, -1])
    torch.manual_seed(1)
    imagined = rssm.imagine(action[:, 3:], last)
    torch.manual_seed(1)
    state, expected = last, []
    for t in (3, 4):
        state = rssm.img_step(state, action[:, t])
        expected.append(state.deter)
    torch.testing.assert_close(imagined.deter, torch.stack(expected, 1))
    assert imagined.stoch.shape == (2, 2, 4)
    # The deterministic path is the same function in observe and imagine: from the same
    # previous state and action, the prior's h matches observe's h at that step.
    torch.manual_seed(2)
    _, prior_full = rssm.observe(embed[:, :4], action[:, :4])
    stepped = rssm.img_step(last, action[:, 3])
    for name in ("deter", "mean", "std"):  # observe's prior (the head after the loop) too
        torch.testing.assert_close(getattr(stepped, name), getattr(prior_full, name)[:, 3])


def test_kl_and_log_prob_match_torch_distributions():
    torch.manual_seed(0)
    rssm = make_rssm()
    post, prior = rssm.observe(torch.randn(2, 3, 32), torch.randn(2, 3, 2))
    normal = torch.distributions.Normal
    expected = torch.distributions.kl_divergence(normal(post.mean, post.std),
                                                 normal(prior.mean, prior.std)).sum(-1)
    torch.testing.assert_close(gaussian_kl(post, prior), expected)
    torch.testing.assert_close(gaussian_log_prob(prior),
                               normal(prior.mean, prior.std).log_prob(prior.stoch).sum(-1))


def test_make_cell_picks_the_configured_cell():
    gru = make_cell(configuration.compose(["defaults", "debug"], "gru"), 16)
    ode = make_cell(configuration.compose(["defaults", "debug"], "ode"), 16)
    assert type(gru).__name__ == "GRUCell" and type(ode).__name__ == "ODECell"
    assert gru.size == ode.size == 16
    h = torch.zeros(3, 16)
    assert gru(torch.randn(3, 16), h).shape == ode(torch.randn(3, 16), h).shape == (3, 16)
