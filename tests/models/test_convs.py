import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

from models.convs import Conv2d, PatchGradConv2d, TransposedConv2d, bias_grad, relu_backward

CONVS = [(TransposedConv2d, torch.nn.ConvTranspose2d, 6, 3, 6, 9),  # (ours, torch's, in,
         (TransposedConv2d, torch.nn.ConvTranspose2d, 5, 4, 5, 5),  # out, kernel, size)
         (PatchGradConv2d, torch.nn.Conv2d, 5, 7, 4, 6), (PatchGradConv2d, torch.nn.Conv2d, 3, 4, 4, 11),
         (Conv2d, torch.nn.Conv2d, 3, 8, 4, 10)]


def pair(ours, reference, cin, cout, kernel, relu):
    """Our layer and torch's (conv, then ReLU if `relu`) with the same parameters."""
    conv = ours(cin, cout, kernel, 2, relu=relu)
    ref = reference(cin, cout, kernel, stride=2)
    ref.load_state_dict(conv.state_dict())
    return conv, torch.nn.Sequential(ref, torch.nn.ReLU()) if relu else ref


def grads_of(conv: torch.nn.Module, x: torch.Tensor, target: torch.Tensor):
    out = conv(x)
    loss = (out.float() - target).square().sum()
    params = list(conv.parameters())
    return out, torch.autograd.grad(loss, [x] + params)


@pytest.mark.parametrize("ours, reference, cin, cout, kernel, size", CONVS)
@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("relu", [False, True])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32, torch.bfloat16])  # bf16: fused
def test_fast_convs_equal_torch_convs(ours, reference, cin, cout, kernel, size, channels_last,
                                      relu, dtype):
    torch.manual_seed(0)
    conv, ref = (net.to(dtype) for net in pair(ours, reference, cin, cout, kernel, relu))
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


@pytest.mark.parametrize("ours, reference, cin, cout, kernel, size", CONVS[1:3] + CONVS[4:])
@pytest.mark.parametrize("relu", [False, True])
def test_fast_convs_under_bf16_autocast(ours, reference, cin, cout, kernel, size, relu):
    torch.manual_seed(0)
    conv, ref = pair(ours, reference, cin, cout, kernel, relu)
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


@pytest.mark.parametrize("ours, reference, cin, cout, kernel, size", CONVS[::2])
def test_flop_counter_counts_the_fused_convs(ours, reference, cin, cout, kernel, size):
    conv, ref = (net.bfloat16() for net in pair(ours, reference, cin, cout, kernel, relu=True))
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
