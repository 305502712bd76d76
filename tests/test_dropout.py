"""Dropout with 16-bit masks (mgtr_ref.model.dropout): the distribution nn.Dropout has."""
import pytest
import torch

from mgtr_ref.model.dropout import LEVELS, Dropout


def test_drops_each_element_with_probability_p_and_rescales_the_rest():
    torch.manual_seed(0)
    p, n = 0.1, 2_000_000
    x = torch.ones(n, requires_grad=True)
    y = Dropout(p).train()(x)
    kept = y != 0
    assert torch.equal(y[kept], torch.full_like(y[kept], 1 / (1 - p)))
    rate = round(p * LEVELS) / LEVELS
    sigma = (rate * (1 - rate) / (n / 4)) ** 0.5
    # Each of the four 16-bit lanes of a random word drops at the rate (a lane whose sign bit
    # never varied would drop nothing and show here).
    for lane in range(4):
        assert abs((~kept[lane::4]).double().mean().item() - rate) < 5 * sigma
    y.sum().backward()                                   # the gradient is the mask, rescaled
    assert torch.equal(x.grad, y.detach())


def test_is_seeded_typed_and_the_identity_in_eval():
    x = torch.randn(4, 50, 8, dtype=torch.bfloat16)
    layer = Dropout(0.3)
    torch.manual_seed(5)
    a = layer(x)
    torch.manual_seed(5)
    assert torch.equal(a, layer(x)) and a.dtype == torch.bfloat16 and a.shape == x.shape
    assert torch.equal(layer.eval()(x), x)
    assert torch.equal(Dropout(0.0).train()(x), x)
    with pytest.raises(ValueError, match="dropout probability"):
        Dropout(1.0)
