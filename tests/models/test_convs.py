import pytest
import torch

from models.convs import PatchGradConv2d, TransposedConv2d

CONVS = [(TransposedConv2d, torch.nn.ConvTranspose2d, 6, 3, 6, 9),  # (ours, torch's, in,
          (TransposedConv2d, torch.nn.ConvTranspose2d, 5, 4, 5, 5),  # out, kernel, size)
          (PatchGradConv2d, torch.nn.Conv2d, 5, 7, 4, 6), (PatchGradConv2d, torch.nn.Conv2d, 3, 4, 4, 11)]


def grads_of(conv: torch.nn.Module, x: torch.Tensor, target: torch.Tensor):
    out = conv(x)
    loss = (out.float() - target).square().sum()
    return out, torch.autograd.grad(loss, [x, conv.weight, conv.bias])


@pytest.mark.parametrize("ours, reference, cin, cout, kernel, size", CONVS)
@pytest.mark.parametrize("channels_last", [False, True])
def test_fast_backward_convs_equal_torch_convs(ours, reference, cin, cout, kernel, size,
                                               channels_last):
    torch.manual_seed(0)
    conv = ours(cin, cout, kernel, stride=2).double()
    ref = reference(cin, cout, kernel, stride=2).double()
    ref.load_state_dict(conv.state_dict())
    x = torch.randn(3, cin, size, size, dtype=torch.float64, requires_grad=True)
    if channels_last:
        for net in (conv, ref):
            net.to(memory_format=torch.channels_last)
        x = x.detach().contiguous(memory_format=torch.channels_last).requires_grad_()
    target = torch.randn_like(ref(x))
    out, grads = grads_of(conv, x, target)
    expected_out, expected_grads = grads_of(ref, x, target)
    torch.testing.assert_close(out, expected_out)
    for grad, expected in zip(grads, expected_grads):
        torch.testing.assert_close(grad, expected)


@pytest.mark.parametrize("ours, reference, cin, cout, kernel, size", CONVS[1:3])
def test_fast_backward_convs_under_bf16_autocast(ours, reference, cin, cout, kernel, size):
    torch.manual_seed(0)
    conv, ref = ours(cin, cout, kernel, stride=2), reference(cin, cout, kernel, stride=2)
    ref.load_state_dict(conv.state_dict())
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
