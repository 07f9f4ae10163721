import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

from models import ConvDecoder, ConvEncoder
from models.kernels import FastConv, bias_grad, relu_backward, use_kernels

# (kind, torch's layer, in, out, kernel, input size): each path of FastConv
CONVS = [("transposed", torch.nn.ConvTranspose2d, 6, 3, 6, 9),
         ("transposed", torch.nn.ConvTranspose2d, 5, 4, 5, 5),
         ("patch_grad", torch.nn.Conv2d, 5, 7, 4, 6),  # 2x2 output: weight grad by patches
         ("point_transposed", torch.nn.ConvTranspose2d, 7, 4, 5, 1),  # 1x1 input: a matmul
         ("conv", torch.nn.Conv2d, 3, 8, 4, 10)]


def pair(kind, reference, cin, cout, kernel, relu):
    """A FastConv and torch's layer (conv, then ReLU if `relu`) with the same parameters."""
    ref = reference(cin, cout, kernel, stride=2)
    torch.nn.init.normal_(ref.bias)  # a non-zero bias, so that ReLU masks something
    ours = FastConv(reference(cin, cout, kernel, stride=2), relu)
    ours.load_state_dict(ref.state_dict())
    return ours, torch.nn.Sequential(ref, torch.nn.ReLU()) if relu else ref


def grads_of(conv: torch.nn.Module, x: torch.Tensor, target: torch.Tensor):
    out = conv(x)
    loss = (out.float() - target).square().sum()
    params = list(conv.parameters())
    return out, torch.autograd.grad(loss, [x] + params)


@pytest.mark.parametrize("kind, reference, cin, cout, kernel, size", CONVS)
@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("relu", [False, True])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32, torch.bfloat16])  # bf16: fused
def test_fast_convs_equal_torch_convs(kind, reference, cin, cout, kernel, size, channels_last,
                                      relu, dtype):
    torch.manual_seed(0)
    conv, ref = (net.to(dtype) for net in pair(kind, reference, cin, cout, kernel, relu))
    x = torch.randn(3, cin, size, size, dtype=dtype, requires_grad=True)
    if channels_last:
        for net in (conv, ref):
            net.to(memory_format=torch.channels_last)
        x = x.detach().contiguous(memory_format=torch.channels_last).requires_grad_()
    target = torch.randn_like(ref(x))
    out, grads = grads_of(conv, x, target)
    expected_out, expected_grads = grads_of(ref, x, target)
    assert ((out >= 0).all() and (out == 0).any()) if relu else (out < 0).any()
    torch.testing.assert_close(out, expected_out)
    tolerance = {torch.float64: 1e-7, torch.float32: 1e-5, torch.bfloat16: 2e-2}[dtype]
    for grad, expected in zip(grads, expected_grads):
        scale = expected.abs().max()
        torch.testing.assert_close(grad / scale, expected / scale, rtol=0, atol=tolerance)


@pytest.mark.parametrize("kind, reference, cin, cout, kernel, size", CONVS)
@pytest.mark.parametrize("relu", [False, True])
def test_fast_convs_under_bf16_autocast(kind, reference, cin, cout, kernel, size, relu):
    torch.manual_seed(0)
    conv, ref = pair(kind, reference, cin, cout, kernel, relu)
    x = torch.randn(4, cin, size, size, requires_grad=True)
    target = torch.randn_like(ref(x))
    with torch.autocast("cpu", torch.bfloat16):
        out, grads = grads_of(conv, x, target)
        expected_out, expected_grads = grads_of(ref, x, target)
    assert out.dtype == torch.bfloat16
    assert [g.dtype for g in grads] == [torch.float32] * 3  # parameters keep fp32 grads
    torch.testing.assert_close(out, expected_out, rtol=2e-2, atol=2e-2)
    for grad, expected in zip(grads, expected_grads):
        scale = expected.abs().max()
        torch.testing.assert_close(grad / scale, expected / scale, rtol=0, atol=3e-2)


@pytest.mark.parametrize("kind, reference, cin, cout, kernel, size", CONVS)
def test_flop_counter_counts_the_fused_convs(kind, reference, cin, cout, kernel, size):
    conv, ref = (net.bfloat16() for net in pair(kind, reference, cin, cout, kernel, relu=True))
    x = torch.randn(2, cin, size, size, dtype=torch.bfloat16)  # bf16: the fused kernels
    counts = []
    for net in (conv, ref):
        with FlopCounterMode(display=False) as counter:
            net(x).sum().backward()
        counts.append(counter.get_total_flops())
    assert counts[0] == counts[1] > 0


def test_relu_backward_on_flat_views_equals_the_4d_op():
    out = torch.randn(2, 5, 3, 4).relu().contiguous(memory_format=torch.channels_last)
    grad = torch.randn(2, 5, 3, 4).contiguous(memory_format=torch.channels_last)
    result = relu_backward(grad, out)
    assert result.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(result, torch.where(out > 0, grad, 0.0))
    torch.testing.assert_close(relu_backward(grad.contiguous(), out), result)


@pytest.mark.parametrize("channels, channels_last", [(3, True), (3, False), (32, True)])
def test_bias_grad_is_the_sum_over_batch_and_pixels(channels, channels_last):
    grad = torch.randn(4, channels, 8, 8, dtype=torch.float64)
    if channels_last:
        grad = grad.contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(bias_grad(grad), grad.sum((0, 2, 3)))


def models_both_ways(seed: int = 0):
    """Encoder and decoder, plain and with the fast kernels swapped in, same parameters."""
    nets = []
    for fast in (False, True):
        torch.manual_seed(seed)
        encoder, decoder = ConvEncoder(4), ConvDecoder(12, 4)
        for net in (encoder, decoder):
            net.to(memory_format=torch.channels_last)
            assert use_kernels(net, "cpu_fast" if fast else "torch", torch.device("cpu")) == fast
        nets.append((encoder, decoder))
    return nets


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_swapped_models_equal_the_plain_ones(precision):
    image = (torch.rand(6, 3, 64, 64) - 0.5).contiguous(memory_format=torch.channels_last)
    feat = torch.randn(6, 12)
    results = []
    for encoder, decoder in models_both_ways():
        with torch.autocast("cpu", torch.bfloat16, enabled=precision == "bf16"):
            loss = encoder(image).float().square().sum() + decoder(feat).float().square().sum()
        params = list(encoder.parameters()) + list(decoder.parameters())
        results.append([loss] + list(torch.autograd.grad(loss, params)))
    tolerance = 1e-5 if precision == "fp32" else 3e-2
    for ours, expected in zip(results[1], results[0]):
        scale = expected.abs().max()
        torch.testing.assert_close(ours / scale, expected / scale, rtol=0, atol=tolerance)


def test_swapped_models_keep_the_state_dict_keys_and_load_either_way():
    (plain_encoder, plain_decoder), (fast_encoder, fast_decoder) = models_both_ways()
    for plain, fast in ((plain_encoder, fast_encoder), (plain_decoder, fast_decoder)):
        assert list(plain.state_dict()) == list(fast.state_dict())
        assert any(isinstance(m, FastConv) for m in fast.modules())
        assert not any(isinstance(m, torch.nn.ReLU) for m in fast.modules())
    torch.manual_seed(1)
    other = ConvEncoder(4)  # other weights, loaded into the swapped model and back
    fast_encoder.load_state_dict(other.state_dict())
    plain_encoder.load_state_dict(fast_encoder.state_dict())
    image = torch.rand(2, 3, 64, 64) - 0.5
    torch.testing.assert_close(fast_encoder(image), other(image))
    torch.testing.assert_close(plain_encoder(image), other(image))


def test_retain_graph_allows_a_second_backward_through_the_fast_kernels():
    _, (encoder, decoder) = models_both_ways()
    loss = decoder(encoder(torch.rand(2, 3, 64, 64) - 0.5)[..., :12]).square().sum()
    first = torch.autograd.grad(loss, list(encoder.parameters()), retain_graph=True)
    second = torch.autograd.grad(loss, list(encoder.parameters()))
    for a, b in zip(first, second):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_auto_uses_the_fast_kernels_on_cpu_only():
    from models.kernels import fast_kernels_wanted
    assert fast_kernels_wanted("auto", torch.device("cpu"))
    assert not fast_kernels_wanted("auto", torch.device("cuda"))
    assert fast_kernels_wanted("cpu_fast", torch.device("cuda"))  # asked for explicitly
    assert not fast_kernels_wanted("torch", torch.device("cpu"))
    with pytest.raises(ValueError, match="kernels='x'"):
        fast_kernels_wanted("x", torch.device("cpu"))


def test_bf16_convs_without_onednn_bf16_take_the_plain_path(monkeypatch):
    """On a CPU whose oneDNN has no bf16 convolutions (AVX2 only) the fused op would raise;
    FastConv then computes the plain conv in bf16, with the same result as torch's."""
    import models.kernels as kernels
    monkeypatch.setattr(kernels, "FUSED_BF16", False)
    torch.manual_seed(0)
    conv, ref = (net.to(torch.bfloat16) for net in pair("conv", torch.nn.Conv2d, 3, 8, 4, True))
    x = torch.randn(3, 3, 10, 10, dtype=torch.bfloat16)
    torch.testing.assert_close(conv(x), ref(x))
